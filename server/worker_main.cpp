// qtraj-worker: one solver process of qtraj-server's pool. It never touches DDS: it reads jobs
// from fd 3, writes progress and results to fd 4 and polls the cancel word in the shared page on
// fd 5 once per NLP iteration (server/worker_protocol.hpp). It owns its solver memory and its MPC
// sessions. Bad input never ends it; a crash ends only it (the server answers and respawns).
#include <execinfo.h>
#include <poll.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "server/mpc_session.hpp"
#include "server/worker_protocol.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj::worker {
namespace {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

int64_t now_ns() {  // CLOCK_MONOTONIC, as the server's stamps (JobLegs)
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
}

int64_t ns_of(Clock::time_point t) {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
}

SharedControl* g_control = nullptr;
long g_memory_limit_mb = 0;  // RLIMIT_AS of this process, MB (0: none)

struct JobContext {
  uint64_t job = 0;
  bool feedback = false;
  Clock::time_point last_progress{};
};

SolveCallbacks make_callbacks(JobContext* ctx) {
  SolveCallbacks cb;
  cb.on_iteration = [ctx](const IterationInfo& it) {
    if (g_control && g_control->cancel_job.load(std::memory_order_relaxed) == ctx->job) return false;
    if (ctx->feedback) {
      const auto now = Clock::now();
      if (now - ctx->last_progress >= std::chrono::milliseconds(50)) {
        ctx->last_progress = now;
        write_frame(kResultFd, MsgType::kProgress,
                    {{"job", ctx->job},
                     {"iteration", it.iteration},
                     {"round", it.round},
                     {"objective", it.objective},
                     {"inf_pr", it.primal_infeasibility},
                     {"inf_du", it.dual_infeasibility},
                     {"elapsed_s", it.elapsed_s}});
      }
    }
    return true;
  };
  return cb;
}

std::string out_of_memory_message() {
  return "worker: out of memory (std::bad_alloc): the task needs more than this server's worker memory limit (" +
         std::to_string(g_memory_limit_mb) + " MB, --worker-memory)";
}

json solution_header(uint64_t job, const Solution& s) {
  // solve() answers any exception of its method as INTERNAL_ERROR with what(): name the limit.
  const bool oom = s.status == SolveStatus::kInternalError && s.message == std::bad_alloc().what();
  return {{"job", job},
          {"status", static_cast<int>(s.status)},
          {"message", oom ? out_of_memory_message() : s.message},
          {"iterations", s.iterations},
          {"objective", std::isfinite(s.objective) ? s.objective : 0.0},
          {"constraint_violation",
           std::isfinite(s.constraint_violation) ? s.constraint_violation : -1.0},
          {"horizon", s.horizon},
          {"solve_time_s", s.solve_time_s}};
}

json error_header(uint64_t job, SolveStatus st, const std::string& msg) {
  return {{"job", job}, {"status", static_cast<int>(st)}, {"message", msg}};
}

void append_rows(std::string* blob, const Eigen::MatrixXd& m) {  // row-major
  const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows = m;
  append_doubles(blob, rows.data(), static_cast<size_t>(rows.size()));
}

// The plan of an MPC step: sizes in the header, states, controls and gains as raw doubles in the
// blob (worker_protocol.hpp, kResult).
void add_step(json* h, std::string* blob, const MpcStep& step) {
  const Eigen::Index nx = step.x.cols(), nu = step.u.cols(), J = step.u.rows();
  (*h)["interval_s"] = step.interval;
  (*h)["nx"] = nx;
  (*h)["nu"] = nu;
  (*h)["intervals"] = J;
  bool gains = static_cast<Eigen::Index>(step.K.size()) == J;  // J x nu x nx
  for (const auto& Kj : step.K) gains = gains && Kj.rows() == nu && Kj.cols() == nx;
  blob->clear();
  blob->reserve(static_cast<size_t>(step.x.size() + step.u.size() + (gains ? J * nu * nx : 0)) * sizeof(double));
  append_rows(blob, step.x);
  append_rows(blob, step.u);
  if (gains)
    for (const auto& Kj : step.K) append_rows(blob, Kj);
  (*h)["arrays"] = {step.x.size(), step.u.size(), gains ? J * nu * nx : 0};
  (*h)["message"] = step.message;
}

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}

// The server's file policy for this job ("files" in the header; none: confined to nothing).
// A confined policy always includes the repository's URDF folder (models/urdf).
FilePolicy files_of(const json& header) {
  FilePolicy p = file_policy_from_json(header.contains("files") ? header["files"] : json());
  if (p.confined) p.roots.push_back(repository_dir() + "/models/urdf");
  return p;
}

class Worker {
 public:
  void run() {
    write_frame(kResultFd, MsgType::kReady, {{"pid", static_cast<long>(getpid())}});
    FrameReader reader(kJobFd);
    Frame f;
    for (;;) {
      const ReadStatus rs = reader.read(&f, -1);
      if (rs != ReadStatus::kFrame) return;  // server gone or protocol error: exit quietly
      read_ns_ = now_ns();
      const uint64_t job = f.header.value("job", uint64_t{0});
      json reply;
      std::string blob;
      try {
        switch (f.type) {
          case MsgType::kPlan: reply = plan(job, f, &blob); break;
          case MsgType::kMpcOpen: reply = mpc_open(job, f, &blob); break;
          case MsgType::kMpcUpdate: reply = mpc_update(job, f, &blob); break;
          case MsgType::kMpcClose: reply = mpc_close(job, f); break;
          default: reply = error_header(job, SolveStatus::kInternalError, "unknown job type"); break;
        }
      } catch (const TaskError& e) {
        reply = error_header(job, SolveStatus::kInvalidRequest, e.what());
        blob.clear();
      } catch (const std::bad_alloc&) {
        reply = error_header(job, SolveStatus::kInternalError, out_of_memory_message());
        blob.clear();
      } catch (const std::exception& e) {
        reply = error_header(job, SolveStatus::kInternalError, std::string("worker: ") + e.what());
        blob.clear();
      }
      if (g_control) g_control->running_job.store(0);
      const uint32_t replies = g_control ? g_control->replies.load(std::memory_order_acquire) : 0;
      if (!write_frame(kResultFd, MsgType::kResult, reply, blob)) return;
      // The preparation waits for the server's reply to be out (SharedControl::replies), at
      // most kReplyWaitUs: started at once it shared a core with the slot thread that the
      // result had just woken, and the reply waited behind it.
      if (!to_prepare_.empty() && g_control) wait_for_change(&g_control->replies, replies, kReplyWaitUs);
      while (!to_prepare_.empty()) prepare_next();
      advance_while_idle(reader);
    }
  }

  // The reply is out: the session just answered prepares its next update (real-time iteration,
  // MpcSession::prepare: shift, prediction, linearisation, the QP built; about 0.14 ms) while the
  // vehicle flies to it. A job that arrives during the preparation waits in the pipe until it is
  // done (its legs show it: prepare_wait). (Letting a job that is already waiting go first, or
  // waiting 1 ms before it, made the bench's back-to-back updates find most sessions unprepared
  // on this loaded 2-core machine.)
  void prepare_next() {
    const std::string key = to_prepare_.front();
    to_prepare_.erase(to_prepare_.begin());
    auto it = sessions_.find(key);
    if (it == sessions_.end()) return;  // closed meanwhile
    try {
      if (it->second->prepare(false) && it->second->settings().advanced_step &&
          std::find(to_advance_.begin(), to_advance_.end(), key) == to_advance_.end())
        to_advance_.push_back(key);
    } catch (const std::exception& e) {  // the next update is then solved as a whole
      std::fprintf(stderr, "qtraj-worker: MPC preparation failed: %s\n", e.what());
    }
  }

  // The advanced steps of the prepared sessions (MpcSession::prepare_step: the QP at the
  // predicted state, 0.5-0.8 ms) run only while no job waits, and only after the reply has had a
  // head start: the server's slot, its DDS write and the client share these cores, and a QP
  // started at once delayed the reply by about as long as it ran (end to end 1.2 ms instead of
  // 0.5 at 5 ms between updates). A job that arrives first, or during a QP (asked between its
  // iterations), goes first; its session's feedback then solves its own QP.
  static constexpr long kReplyHeadStartNs = 400'000;
  static constexpr long kReplyWaitUs = 1000;
  void advance_while_idle(const FrameReader& reader) {
    if (to_advance_.empty() || reader.has_input()) return;
    pollfd p{kJobFd, POLLIN, 0};
    const timespec head_start{0, kReplyHeadStartNs};
    if (::ppoll(&p, 1, &head_start, nullptr) != 0) return;  // a job (or an error: the read says)
    while (!to_advance_.empty() && !reader.has_input()) {
      const std::string key = to_advance_.front();
      to_advance_.erase(to_advance_.begin());
      auto it = sessions_.find(key);
      if (it == sessions_.end()) continue;  // closed meanwhile
      try {
        it->second->prepare_step([&reader] { return reader.has_input(); });
      } catch (const std::exception& e) {  // the feedback then solves the QP
        std::fprintf(stderr, "qtraj-worker: MPC advanced step failed: %s\n", e.what());
      }
    }
  }
  void queue_preparation(const std::string& key) {
    to_prepare_.erase(std::remove(to_prepare_.begin(), to_prepare_.end(), key), to_prepare_.end());
    to_prepare_.push_back(key);
  }

 private:
  json plan(uint64_t job, const Frame& f, std::string* blob) {
    JobContext ctx{job, f.header.value("feedback", false), {}};
    Task task = parse_task_text(f.blob, f.header.value("base_dir", std::string()), files_of(f.header));
    const double budget = f.header.value("time_budget_s", 0.0);
    const int max_iter = f.header.value("max_iterations", 0);
    if (budget > 0) task.problem.solver.max_wall_time = budget;
    if (max_iter > 0) task.problem.solver.max_iter = max_iter;
    // A result the reply cannot carry is refused before any solver time is spent on it.
    const size_t bound = f.header.value("max_reply_bytes", size_t{0});
    if (bound > 0) {
      const size_t estimate = estimate_trajectory_bytes(task);
      if (estimate > bound) {
        const double rate = task.problem.sample_rate;
        const double fit = std::floor(rate * static_cast<double>(bound) / static_cast<double>(estimate));
        throw TaskError("output.sample_rate",
                        "the trajectory file would take about " + std::to_string(estimate) + " bytes at " +
                            num(rate) + " Hz, more than this server's reply bound of " + std::to_string(bound) +
                            " bytes; set output.sample_rate to at most " + num(std::max(fit, 0.0)) +
                            " Hz (or solve it with qtraj solve)");
      }
    }
    const Solution s = solve(task.problem, make_callbacks(&ctx));
    json h = solution_header(job, s);
    h["task"] = task.name;
    if (s.x.size() > 0) {
      const json traj = trajectory_to_json(task, s);
      if (traj.contains("check")) h["check"] = traj["check"];  // PlanReply_'s check figures
      *blob = traj.dump();
    }
    if (bound > 0 && blob->size() > bound) {  // the estimate missed: never ship what cannot be sent
      h["status"] = static_cast<int>(SolveStatus::kInternalError);
      h["message"] = "the trajectory (" + std::to_string(blob->size()) + " bytes) exceeds the reply bound (" +
                     std::to_string(bound) + " bytes); lower output.sample_rate";
      blob->clear();
      h.erase("check");
    }
    return h;
  }

  json mpc_open(uint64_t job, const Frame& f, std::string* blob) {
    JobContext ctx{job, false, {}};
    const std::string key = f.header.at("session").get<std::string>();
    sessions_.erase(key);
    MpcStep first;
    auto session = std::make_unique<MpcSession>(
        f.blob, f.header.value("base_dir", std::string()), f.header.value("time_s", 0.0),
        f.header.value("state", std::vector<double>{}), f.header.value("time_budget_s", 0.0),
        f.header.value("max_iterations", 0), make_callbacks(&ctx), &first, files_of(f.header));
    json h = solution_header(job, first.solution);
    h["task"] = session->task().name;
    if (first.x.size() == 0) {  // nothing to warm-start from: the session is not kept
      h["message"] = first.message + "; the session was not opened";
      if (is_success(first.solution.status)) h["status"] = static_cast<int>(SolveStatus::kSolverFailure);
      return h;
    }
    add_step(&h, blob, first);
    queue_preparation(key);
    sessions_[key] = std::move(session);
    return h;
  }

  json mpc_update(uint64_t job, const Frame& f, std::string* blob) {
    JobContext ctx{job, false, {}};
    const std::string key = f.header.at("session").get<std::string>();
    auto it = sessions_.find(key);
    if (it == sessions_.end())
      return error_header(job, SolveStatus::kInvalidRequest, "session_id: no open session");
    const double time_s = f.header.value("time_s", 0.0);
    const std::vector<double> state = f.header.value("state", std::vector<double>{});
    const int max_iterations = f.header.value("max_iterations", 0);
    const double budget = f.header.value("time_budget_s", 0.0);
    const int64_t parsed = now_ns();
    const MpcStep step = it->second->update(time_s, state, max_iterations, budget, make_callbacks(&ctx));
    const int64_t solved = now_ns();
    json h = solution_header(job, step.solution);
    h["task"] = it->second->task().name;
    add_step(&h, blob, step);
    if (step.prepared)  // only the feedback ran: when its preparation ran (JobLegs::prepare_*)
      h["prepare"] = {ns_of(step.prepare_begin), ns_of(step.prepare_end)};
    if (step.prepared) h["feedback"] = step.sensitivity ? "advanced-step" : "qp";
    h["legs"] = {read_ns_, parsed, solved, now_ns()};  // JobLegs::worker_*
    queue_preparation(key);
    return h;
  }

  json mpc_close(uint64_t job, const Frame& f) {
    const std::string key = f.header.at("session").get<std::string>();
    auto it = sessions_.find(key);
    if (it == sessions_.end())
      return error_header(job, SolveStatus::kInvalidRequest, "session_id: no open session");
    json h = error_header(job, SolveStatus::kOk,
                          "closed after " + std::to_string(it->second->updates()) + " updates");
    h["task"] = it->second->task().name;
    sessions_.erase(it);
    return h;
  }

  std::map<std::string, std::unique_ptr<MpcSession>> sessions_;
  int64_t read_ns_ = 0;  // when the current job's frame was read
  std::vector<std::string> to_prepare_;  // sessions to prepare once the reply is written
  std::vector<std::string> to_advance_;  // prepared sessions whose advanced step has not run
};

}  // namespace
}  // namespace qtraj::worker

namespace {
// A crash leaves a trace in the server's log (the worker's stderr), then ends only this process.
void on_fatal_signal(int sig) {
  static const char msg[] = "qtraj-worker: fatal signal, backtrace:\n";
  (void)!write(2, msg, sizeof msg - 1);
  void* frames[64];
  const int n = backtrace(frames, 64);
  backtrace_symbols_fd(frames, n, 2);
  signal(sig, SIG_DFL);
  raise(sig);
}
}  // namespace

int main(int argc, char** argv) {
  using namespace qtraj::worker;
  // --memory-limit-mb=N (the server's --worker-memory): the address space this process may use.
  // AddressSanitizer reserves terabytes of shadow memory up front, so no limit there.
  for (int i = 1; i < argc; ++i)
    if (std::strncmp(argv[i], "--memory-limit-mb=", 18) == 0) g_memory_limit_mb = std::atol(argv[i] + 18);
#if defined(__SANITIZE_ADDRESS__)
  g_memory_limit_mb = 0;
#endif
  if (g_memory_limit_mb > 0) {
    const rlim_t bytes = static_cast<rlim_t>(g_memory_limit_mb) << 20;
    const struct rlimit lim{bytes, bytes};
    if (setrlimit(RLIMIT_AS, &lim) != 0) std::perror("qtraj-worker: setrlimit(RLIMIT_AS)");
  }
  closefrom(kControlFd + 1);  // nothing of the server's (DDS sockets, other workers' pipes)
  for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) std::signal(sig, on_fatal_signal);
  // The server manages this process: terminal signals are for the server, which drains and then
  // closes the job pipe (the worker exits on EOF).
  std::signal(SIGINT, SIG_IGN);
  std::signal(SIGTERM, SIG_IGN);
  std::signal(SIGPIPE, SIG_IGN);
  void* page = mmap(nullptr, sizeof(SharedControl), PROT_READ | PROT_WRITE, MAP_SHARED, kControlFd, 0);
  if (page == MAP_FAILED) {
    std::fprintf(stderr, "qtraj-worker: cannot map the control page (fd %d): not started by qtraj-server?\n",
                 kControlFd);
    return 2;
  }
  g_control = static_cast<SharedControl*>(page);
  Worker w;
  w.run();
  return 0;
}
