#include "server/worker_pool.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <atomic>
#include <cstring>
#include <stdexcept>
#include <thread>

#include "server/worker_protocol.hpp"

extern char** environ;

namespace qtraj::server {

std::string RequestKey::str() const {
  char b[48];
  std::snprintf(b, sizeof b, "%016" PRIx64 ":%" PRId64, client, sequence);
  return b;
}

const char* to_string(JobKind k) {
  switch (k) {
    case JobKind::kPlan: return "plan";
    case JobKind::kMpcOpen: return "mpc-open";
    case JobKind::kMpcUpdate: return "mpc-update";
    case JobKind::kMpcClose: return "mpc-close";
  }
  return "?";
}

struct WorkerPool::Slot {
  int index = 0;
  pid_t pid = -1;
  int job_fd = -1, result_fd = -1, memfd = -1;
  worker::SharedControl* control = nullptr;
  worker::FrameReader reader{-1};
  // Guarded by the pool's mutex.
  std::deque<Job> mpc;
  bool busy = false;
  uint64_t running_job = 0;
  RequestKey running_key;
  JobKind running_kind = JobKind::kPlan;
  uint64_t running_owner = 0;
  int sessions = 0;
  // The running job was canceled: kept here too, since the cancel word in the shared page is
  // lost when the worker dies and is respawned (a canceled plan is then never run again).
  bool cancel_requested = false;
  // Set by cancel_running: a worker still running its job then is killed (drain deadline).
  std::atomic<int64_t> kill_at_ns{0};
  // Work for this slot arrived / stop (with the pool's mutex). One per slot: an MPC job wakes
  // only the slot that holds its session, not every slot thread (on a machine with few cores
  // each needless wake-up delays the one that matters).
  std::condition_variable cv;
  // An MPC update that submit() has written to the idle worker itself, so that the request does
  // not wait for this slot's thread to wake up before the worker has it: the slot thread only
  // reads its result (guarded by the pool's mutex).
  bool presented = false;
  Job pre_job;
  Sent pre;
};

namespace {

int high_fd(int fd) {  // moves fd above the worker's fixed numbers (3..5), close-on-exec
  const int h = fcntl(fd, F_DUPFD_CLOEXEC, 10);
  close(fd);
  return h;
}

void close_fd(int& fd) {
  if (fd >= 0) close(fd);
  fd = -1;
}

std::string describe_exit(int status) {
  if (WIFSIGNALED(status)) return std::string("killed by signal ") + strsignal(WTERMSIG(status));
  if (WIFEXITED(status)) return "exited with code " + std::to_string(WEXITSTATUS(status));
  return "ended";
}

}  // namespace

WorkerPool::WorkerPool(PoolOptions options, LogFn log) : opt_(std::move(options)), log_(std::move(log)) {
  if (opt_.workers < 1) opt_.workers = 1;
  if (opt_.reserved_mpc_workers >= opt_.workers) opt_.reserved_mpc_workers = opt_.workers - 1;
  if (opt_.reserved_mpc_workers < 0) opt_.reserved_mpc_workers = 0;
  if (opt_.per_client_queue <= 0) opt_.per_client_queue = std::max(1, opt_.plan_queue_capacity / 2);
  if (opt_.max_sessions < 1) opt_.max_sessions = 1;
  if (opt_.per_client_sessions <= 0) opt_.per_client_sessions = std::max(1, opt_.max_sessions / 2);
  if (!(opt_.session_idle_s >= 0.0)) opt_.session_idle_s = 0.0;
  for (int i = 0; i < opt_.workers; ++i) {
    auto s = std::make_unique<Slot>();
    s->index = i;
    if (!spawn(*s)) {
      for (auto& o : slots_) kill_process(*o);
      kill_process(*s);
      throw std::runtime_error("cannot start worker process " + opt_.worker_path);
    }
    slots_.push_back(std::move(s));
  }
}

WorkerPool::~WorkerPool() { stop(); }

bool WorkerPool::spawn(Slot& s) {
  int to_w[2], from_w[2];
  if (pipe2(to_w, O_CLOEXEC) != 0) return false;
  if (pipe2(from_w, O_CLOEXEC) != 0) {
    close(to_w[0]);
    close(to_w[1]);
    return false;
  }
  for (int* fd : {&to_w[0], &to_w[1], &from_w[0], &from_w[1]}) *fd = high_fd(*fd);
  int memfd = memfd_create("qtraj-worker-control", MFD_CLOEXEC);
  if (memfd >= 0) memfd = high_fd(memfd);
  void* page = MAP_FAILED;
  if (memfd >= 0 && ftruncate(memfd, sizeof(worker::SharedControl)) == 0)
    page = mmap(nullptr, sizeof(worker::SharedControl), PROT_READ | PROT_WRITE, MAP_SHARED, memfd, 0);
  auto fail = [&](const char* what) {
    log_(std::string("worker spawn: ") + what + ": " + strerror(errno));
    for (int fd : {to_w[0], to_w[1], from_w[0], from_w[1], memfd})
      if (fd >= 0) close(fd);
    if (page != MAP_FAILED) munmap(page, sizeof(worker::SharedControl));
    return false;
  };
  if (page == MAP_FAILED) return fail("shared control page");
  auto* control = new (page) worker::SharedControl;
  control->cancel_job.store(0);
  control->running_job.store(0);
  control->replies.store(0);

  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, to_w[0], worker::kJobFd);
  posix_spawn_file_actions_adddup2(&fa, from_w[1], worker::kResultFd);
  posix_spawn_file_actions_adddup2(&fa, memfd, worker::kControlFd);
  posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);  // solver chatter
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  sigset_t none, defaults;
  sigemptyset(&none);
  sigemptyset(&defaults);
  sigaddset(&defaults, SIGTERM);
  sigaddset(&defaults, SIGINT);
  sigaddset(&defaults, SIGPIPE);
  posix_spawnattr_setsigmask(&attr, &none);
  posix_spawnattr_setsigdefault(&attr, &defaults);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  std::string path = opt_.worker_path;
  std::string limit_arg = "--memory-limit-mb=" + std::to_string(std::max(0, opt_.worker_memory_mb));
  char* argv[] = {path.data(), limit_arg.data(), nullptr};
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, path.c_str(), &fa, &attr, argv, environ);
  posix_spawn_file_actions_destroy(&fa);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) {
    errno = rc;
    return fail("posix_spawn");
  }
  close(to_w[0]);
  close(from_w[1]);
  s.pid = pid;
  s.job_fd = to_w[1];
  s.result_fd = from_w[0];
  s.memfd = memfd;
  {
    std::lock_guard<std::mutex> lk(mu_);  // cancel() reads it under the lock
    s.control = control;
  }
  s.reader.reset(s.result_fd);
  worker::Frame f;
  if (s.reader.read(&f, 20000) != worker::ReadStatus::kFrame || f.type != worker::MsgType::kReady) {
    log_("worker " + std::to_string(s.index) + " (pid " + std::to_string(pid) +
         ") did not report ready");
    kill_process(s);
    return false;
  }
  return true;
}

void WorkerPool::kill_process(Slot& s) {
  if (s.pid > 0) {
    kill(s.pid, SIGKILL);
    int st = 0;
    while (waitpid(s.pid, &st, 0) < 0 && errno == EINTR) {
    }
  }
  s.pid = -1;
  close_fd(s.job_fd);
  close_fd(s.result_fd);
  worker::SharedControl* control = nullptr;
  {
    std::lock_guard<std::mutex> lk(mu_);  // cancel() and cancel_running() write through it
    control = s.control;
    s.control = nullptr;
  }
  if (control) munmap(control, sizeof(worker::SharedControl));
  close_fd(s.memfd);
}

void WorkerPool::start(DoneFn done, ProgressFn progress) {
  done_ = std::move(done);
  progress_ = std::move(progress);
  for (int i = 0; i < static_cast<int>(slots_.size()); ++i) threads_.emplace_back([this, i] { run_slot(i); });
}

bool WorkerPool::can_take_plans(int i) const { return i >= opt_.reserved_mpc_workers; }

WorkerPool::Admit WorkerPool::submit(Job job) {
  Job superseded;
  bool have_superseded = false;
  int wake = -1;  // the slot of an MPC job; -1: a plan (any slot that takes plans)
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (stop_) return Admit::kBusy;
    job.job_id = next_job_++;
    switch (job.kind) {
      case JobKind::kPlan: {
        if (static_cast<int>(plans_.size()) >= opt_.plan_queue_capacity) return Admit::kBusy;
        int mine = 0;
        for (const auto& j : plans_) mine += j.owner == job.owner;
        if (mine >= opt_.per_client_queue) return Admit::kClientBusy;
        plans_.push_back(std::move(job));
        break;
      }
      case JobKind::kMpcOpen: {
        int queued_opens = 0, mine = 0;
        for (auto& s : slots_)
          for (auto& j : s->mpc)
            if (j.kind == JobKind::kMpcOpen) {
              ++queued_opens;
              mine += j.owner == job.owner;
            }
        if (queued_opens >= opt_.plan_queue_capacity) return Admit::kBusy;
        if (mine >= opt_.per_client_queue) return Admit::kClientBusy;
        int slot;
        auto it = sessions_.find(job.session);
        if (it != sessions_.end()) {
          slot = it->second.slot;  // re-open on the slot that holds it (the worker replaces it)
          ++it->second.pending;
          it->second.last_used = Clock::now();
        } else {
          // A new session: bounded in all and per owner (each holds memory in its worker).
          if (static_cast<int>(sessions_.size()) >= opt_.max_sessions) return Admit::kSessionsFull;
          const auto held = client_sessions_.find(job.owner);
          if (held != client_sessions_.end() && held->second >= opt_.per_client_sessions)
            return Admit::kClientSessionsFull;
          const int first = opt_.reserved_mpc_workers > 0 ? 0 : 0;
          const int last = opt_.reserved_mpc_workers > 0 ? opt_.reserved_mpc_workers : opt_.workers;
          slot = first;
          for (int i = first; i < last; ++i) {
            const auto& a = *slots_[i];
            const auto& b = *slots_[slot];
            if (a.sessions < b.sessions || (a.sessions == b.sessions && a.busy < b.busy)) slot = i;
          }
          SessionEntry& e = sessions_[job.session];
          e.slot = slot;
          e.owner = job.owner;
          e.last_used = Clock::now();
          e.pending = 1;
          ++client_sessions_[job.owner];
          ++slots_[slot]->sessions;
        }
        lost_sessions_.erase(job.session);
        expired_sessions_.erase(job.session);
        slots_[slot]->mpc.push_back(std::move(job));
        wake = slot;
        break;
      }
      case JobKind::kMpcUpdate:
      case JobKind::kMpcClose: {
        auto it = sessions_.find(job.session);
        if (it == sessions_.end()) {
          if (lost_sessions_.count(job.session)) return Admit::kLostSession;
          if (expired_sessions_.count(job.session)) return Admit::kExpiredSession;
          return Admit::kNoSession;
        }
        it->second.last_used = Clock::now();
        auto& q = slots_[it->second.slot]->mpc;
        wake = it->second.slot;
        if (job.kind == JobKind::kMpcUpdate) {
          // A newer measurement makes a queued update of the same session pointless.
          for (auto& j : q)
            if (j.kind == JobKind::kMpcUpdate && j.session == job.session) {
              superseded = std::move(j);
              j = std::move(job);
              have_superseded = true;
              break;
            }
          if (!have_superseded) {
            ++it->second.pending;
            Slot& sl = *slots_[static_cast<size_t>(wake)];
            // The slot is idle (its thread waits for work): write the update to the worker from
            // here and let the thread's wake-up overlap the solve (docs/service.md, MPC latency).
            if (q.empty() && !sl.busy && !sl.presented && sl.pid > 0 && sl.job_fd >= 0 && !cancel_all_) {
              begin(sl, job);
              try {
                sl.pre = send(sl, job);
              } catch (const std::exception&) {  // (memory) the slot thread answers it as a failed write
                sl.pre = Sent{};
                sl.pre.start = Clock::now();
              }
              sl.pre_job = std::move(job);
              sl.presented = true;
            } else {
              q.push_back(std::move(job));
            }
          }
        } else {
          q.push_back(std::move(job));
          ++it->second.pending;
        }
        break;
      }
    }
  }
  if (wake >= 0) {
    slots_[static_cast<size_t>(wake)]->cv.notify_one();
  } else {
    for (int i = 0; i < static_cast<int>(slots_.size()); ++i)
      if (can_take_plans(i)) slots_[static_cast<size_t>(i)]->cv.notify_one();
  }
  if (have_superseded) {
    JobResult r;
    r.status = SolveStatus::kBusy;
    r.message = "superseded by a newer update of the session before it started";
    done_(superseded, std::move(r));
  }
  return Admit::kQueued;
}

void WorkerPool::forget_session(std::map<std::string, SessionEntry>::iterator it) {
  auto c = client_sessions_.find(it->second.owner);
  if (c != client_sessions_.end() && --c->second <= 0) client_sessions_.erase(c);
  Slot& s = *slots_[static_cast<size_t>(it->second.slot)];
  if (s.sessions > 0) --s.sessions;
  sessions_.erase(it);
}

// The sets of sessions that are gone (lost, expired) only sharpen an error message: bounded, so
// that a client cycling through session ids cannot grow them without end.
void WorkerPool::remember_bounded(std::set<std::string>& set, const std::string& key) {
  if (set.size() >= 4096) set.clear();
  set.insert(key);
}

int WorkerPool::expire_idle_sessions(Clock::time_point now) {
  if (opt_.session_idle_s <= 0.0) return 0;
  const auto idle = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(opt_.session_idle_s));
  std::vector<int> wake;
  int n = 0;
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (stop_) return 0;
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (it->second.pending > 0 || now - it->second.last_used <= idle) {
        ++it;
        continue;
      }
      Job close;
      close.kind = JobKind::kMpcClose;
      close.job_id = next_job_++;
      close.session = it->first;
      close.owner = it->second.owner;
      close.expiry = true;
      close.received = now;
      const int slot = it->second.slot;
      slots_[static_cast<size_t>(slot)]->mpc.push_back(std::move(close));
      wake.push_back(slot);
      remember_bounded(expired_sessions_, it->first);
      auto gone = it++;
      forget_session(gone);  // at once: a later update is told it expired, a re-open starts anew
      ++expired_;
      ++n;
    }
  }
  for (int slot : wake) slots_[static_cast<size_t>(slot)]->cv.notify_one();
  return n;
}

bool WorkerPool::cancel(const RequestKey& key) {
  Job queued;
  {
    std::lock_guard<std::mutex> lk(mu_);
    for (auto it = plans_.begin(); it != plans_.end(); ++it)
      if (it->key == key) {
        queued = std::move(*it);
        plans_.erase(it);
        goto found_queued;
      }
    for (auto& s : slots_)
      if (s->busy && s->running_key == key) {
        s->cancel_requested = true;
        if (s->control) s->control->cancel_job.store(s->running_job);
        return true;
      }
    return false;
  }
found_queued:
  idle_cv_.notify_all();
  JobResult r;
  r.status = SolveStatus::kCanceled;
  r.message = "canceled while queued";
  done_(queued, std::move(r));
  return true;
}

void WorkerPool::cancel_running() {
  const int64_t at = std::chrono::duration_cast<std::chrono::nanoseconds>(
                         (Clock::now() + std::chrono::duration<double>(opt_.kill_grace_s)).time_since_epoch())
                         .count();
  std::lock_guard<std::mutex> lk(mu_);
  cancel_all_ = true;  // and every job that starts from now on (the queued ones)
  for (auto& s : slots_)
    if (s->busy && s->control) {
      s->control->cancel_job.store(s->running_job);
      int64_t expected = 0;
      s->kill_at_ns.compare_exchange_strong(expected, at);
    }
}

bool WorkerPool::wait_idle(double timeout_s) {
  std::unique_lock<std::mutex> lk(mu_);
  return idle_cv_.wait_for(lk, std::chrono::duration<double>(timeout_s), [this] {
    if (!plans_.empty()) return false;
    for (auto& s : slots_)
      if (s->busy || !s->mpc.empty()) return false;
    return true;
  });
}

void WorkerPool::stop() {
  std::deque<Job> left;
  {
    std::lock_guard<std::mutex> lk(mu_);
    if (stop_ && threads_.empty()) return;
    stop_ = true;
    left.swap(plans_);
    for (auto& s : slots_) {
      for (auto& j : s->mpc) left.push_back(std::move(j));
      s->mpc.clear();
    }
  }
  for (auto& sl : slots_) sl->cv.notify_all();
  for (auto& t : threads_) t.join();
  threads_.clear();
  if (done_)
    for (auto& j : left) {
      JobResult r;
      r.status = SolveStatus::kBusy;
      r.message = "the server stopped before the request started";
      done_(j, std::move(r));
    }
  for (auto& s : slots_) {
    // Closing the job pipe ends a worker; give it a moment, then make sure.
    close_fd(s->job_fd);
    if (s->pid > 0) {
      for (int k = 0; k < 50; ++k) {
        int st = 0;
        if (waitpid(s->pid, &st, WNOHANG) == s->pid) {
          s->pid = -1;
          break;
        }
        usleep(20000);
      }
    }
    kill_process(*s);
  }
}

WorkerPool::Load WorkerPool::load() const {
  std::lock_guard<std::mutex> lk(mu_);
  Load l;
  l.workers = static_cast<int>(slots_.size());
  l.queued = static_cast<int>(plans_.size());
  for (auto& s : slots_) {
    l.busy += s->busy;
    l.queued += static_cast<int>(s->mpc.size());
  }
  l.sessions = static_cast<int>(sessions_.size());
  l.max_sessions = opt_.max_sessions;
  l.per_client_sessions = opt_.per_client_sessions;
  l.session_idle_s = opt_.session_idle_s;
  l.expired = expired_;
  l.queue_capacity = opt_.plan_queue_capacity;
  l.per_client_queue = opt_.per_client_queue;
  l.solved = solved_;
  l.restarts = restarts_;
  return l;
}

void WorkerPool::begin(Slot& s, const Job& job) {
  s.busy = true;
  s.cancel_requested = false;
  s.running_job = job.job_id;
  s.running_key = job.key;
  s.running_kind = job.kind;
  s.running_owner = job.owner;
  if (cancel_all_) {  // a drain past its deadline: start it canceled, with the same kill grace
    if (s.control) s.control->cancel_job.store(job.job_id);
    s.kill_at_ns.store(std::chrono::duration_cast<std::chrono::nanoseconds>(
                           (Clock::now() + std::chrono::duration<double>(opt_.kill_grace_s)).time_since_epoch())
                           .count());
  }
  ++solved_;
}

void WorkerPool::run_slot(int i) {
  Slot& s = *slots_[i];
  for (;;) {
    Job job;
    bool presented = false;
    {
      std::unique_lock<std::mutex> lk(mu_);
      s.cv.wait(lk, [&] { return stop_ || s.presented || !s.mpc.empty() || (can_take_plans(i) && !plans_.empty()); });
      if (s.presented) {  // already with the worker: read its result (even when stopping)
        job = std::move(s.pre_job);
        s.pre_job = Job();
        s.presented = false;
        presented = true;
      } else if (stop_) {
        return;
      } else if (!s.mpc.empty()) {
        job = std::move(s.mpc.front());
        s.mpc.pop_front();
      } else {
        // Fair between clients: the oldest plan of the owner with the fewest plans running and,
        // among those, the one served longest ago, so that a flooder's backlog does not go
        // first again (round robin between owners).
        std::map<uint64_t, int> running;
        for (const auto& o : slots_)
          if (o->busy && o->running_kind == JobKind::kPlan) ++running[o->running_owner];
        auto rank = [&](const Job& j) {
          auto it = last_start_.find(j.owner);
          return std::make_pair(running[j.owner], it == last_start_.end() ? uint64_t{0} : it->second);
        };
        auto pick = plans_.begin();
        for (auto it = plans_.begin(); it != plans_.end(); ++it)
          if (rank(*it) < rank(*pick)) pick = it;
        if (last_start_.size() > 4096) last_start_.clear();
        last_start_[pick->owner] = ++starts_;
        job = std::move(*pick);
        plans_.erase(pick);
      }
      if (!presented) begin(s, job);
    }
    JobResult r;
    bool lost = false;
    if ((job.kind == JobKind::kMpcUpdate || job.kind == JobKind::kMpcClose) && !job.expiry) {
      std::lock_guard<std::mutex> lk(mu_);
      lost = sessions_.count(job.session) == 0;  // its worker crashed while this was queued
    }
    if (lost) {
      r.status = SolveStatus::kInternalError;
      r.message = "session_id: the session was lost when its worker process crashed; open it again";
    } else {
      r = execute(s, job, presented ? &s.pre : nullptr);
      // A plan whose worker was killed from outside (an operator, the OOM killer) is not the
      // plan's fault as a crash would be: run it once more on the respawned worker, within what
      // is left of its budget, so that the client gets an answer rather than INTERNAL_ERROR.
      // MPC jobs are not rerun: their session state died with the worker.
      bool draining = false, canceled = false;
      {
        std::lock_guard<std::mutex> lk(mu_);
        draining = cancel_all_;
        canceled = s.cancel_requested;
      }
      if (job.kind == JobKind::kPlan && r.worker_killed_externally && canceled) {
        r.status = SolveStatus::kCanceled;
        r.message = "canceled; its worker was killed (SIGKILL) before it stopped, so no iterate is available";
      } else if (job.kind == JobKind::kPlan && r.worker_killed_externally && !draining) {
        Job again = job;
        bool rerun = true;
        if (job.time_budget_s > 0) {  // the budget counts solving time, as the first run's did
          again.time_budget_s = job.time_budget_s - r.solve_time_s;
          rerun = again.time_budget_s > 0.05;
        }
        if (rerun) {
          log_("worker " + std::to_string(i) + ": running " + job.key.str() +
               " again on the respawned worker (its worker was killed from outside)");
          const double first_solve_s = r.solve_time_s;
          r = execute(s, again);
          r.reruns = 1;
          r.message += r.message.empty() ? "" : "; ";
          r.message += is_success(r.status)
                           ? "solved on a respawned worker after the first was killed (SIGKILL) mid-solve"
                           : "run again on a respawned worker after the first was killed (SIGKILL) mid-solve";
          r.solve_time_s += first_solve_s;
          r.queue_time_s = std::chrono::duration<double>(Clock::now() - job.received).count() - r.solve_time_s;
        }
      }
    }
    r.worker = i;
    {
      std::lock_guard<std::mutex> lk(mu_);
      auto it = sessions_.find(job.session);
      if (job.kind != JobKind::kPlan && !job.expiry && it != sessions_.end() && it->second.slot == i) {
        if (job.kind == JobKind::kMpcClose || (job.kind == JobKind::kMpcOpen && r.controls.empty())) {
          forget_session(it);
        } else {
          if (it->second.pending > 0) --it->second.pending;
          it->second.last_used = Clock::now();
        }
      }
    }
    done_(job, std::move(r));
    if (s.control) worker::advance_and_wake(&s.control->replies);  // the worker may prepare now
    {
      std::lock_guard<std::mutex> lk(mu_);
      s.busy = false;
      s.running_job = 0;
      s.kill_at_ns.store(0);
    }
    idle_cv_.notify_all();
  }
}

WorkerPool::Sent WorkerPool::send(Slot& s, const Job& job) {
  using nlohmann::json;
  Sent sent;
  sent.start = Clock::now();
  sent.queue_time_s = std::chrono::duration<double>(sent.start - job.received).count();
  sent.started_ns = steady_ns(sent.start);
  json h{{"job", job.job_id}, {"max_iterations", job.max_iterations},
         {"time_budget_s", job.time_budget_s}};
  worker::MsgType type = worker::MsgType::kPlan;
  const std::string* blob = nullptr;
  switch (job.kind) {
    case JobKind::kPlan:
      type = worker::MsgType::kPlan;
      h["feedback"] = job.want_feedback;
      h["base_dir"] = job.base_dir;
      h["files"] = to_json(opt_.files);
      h["max_reply_bytes"] = opt_.max_reply_bytes;
      blob = &job.task_text;
      break;
    case JobKind::kMpcOpen:
      type = worker::MsgType::kMpcOpen;
      h["session"] = job.session;
      h["time_s"] = job.time_s;
      h["state"] = job.state;
      h["base_dir"] = job.base_dir;
      h["files"] = to_json(opt_.files);
      blob = &job.task_text;
      break;
    case JobKind::kMpcUpdate:
      type = worker::MsgType::kMpcUpdate;
      h["session"] = job.session;
      h["time_s"] = job.time_s;
      h["state"] = job.state;
      break;
    case JobKind::kMpcClose:
      type = worker::MsgType::kMpcClose;
      h["session"] = job.session;
      break;
  }
  sent.ok = worker::write_frame(s.job_fd, type, h, blob ? *blob : std::string());
  sent.sent_ns = steady_ns();
  return sent;
}

JobResult WorkerPool::execute(Slot& s, const Job& job, const Sent* presented) {
  JobResult r;
  if (!presented && s.pid <= 0 && !spawn(s)) {
    r.queue_time_s = std::chrono::duration<double>(Clock::now() - job.received).count();
    r.message = "no worker process available (respawn failed)";
    return r;
  }
  const Sent sent_now = presented ? *presented : send(s, job);
  const bool sent = sent_now.ok;
  const auto start = sent_now.start;
  r.queue_time_s = sent_now.queue_time_s;
  r.legs.started = sent_now.started_ns;
  r.legs.sent = sent_now.sent_ns;
  const bool limited = job.time_budget_s > 0;
  const auto deadline = deadline_after(start, job.time_budget_s + opt_.kill_grace_s);
  bool killed_for_time = false, killed_for_drain = false;
  worker::Frame f;
  while (sent) {
    const worker::ReadStatus rs = s.reader.read(&f, 100);
    r.legs.result_read = steady_ns();
    if (rs == worker::ReadStatus::kTimeout) {
      {
        // A cancel that came while the page was being replaced (a respawn) reaches the worker.
        std::lock_guard<std::mutex> lk(mu_);
        if (s.cancel_requested && s.control && s.control->cancel_job.load() != job.job_id)
          s.control->cancel_job.store(job.job_id);
      }
      const auto now = Clock::now();
      const int64_t kill_at = s.kill_at_ns.load();
      if (limited && now > deadline) {
        killed_for_time = true;
        kill(s.pid, SIGKILL);
      } else if (kill_at != 0 && now.time_since_epoch() > std::chrono::nanoseconds(kill_at)) {
        killed_for_drain = true;
        kill(s.pid, SIGKILL);
      }
      continue;
    }
    if (rs != worker::ReadStatus::kFrame) break;
    if (f.type == worker::MsgType::kProgress) {
      if (f.header.value("job", uint64_t{0}) != job.job_id || !progress_) continue;
      Progress p;
      p.iteration = f.header.value("iteration", 0);
      p.round = f.header.value("round", 0);
      p.objective = f.header.value("objective", 0.0);
      p.inf_pr = f.header.value("inf_pr", 0.0);
      p.inf_du = f.header.value("inf_du", 0.0);
      p.elapsed_s = f.header.value("elapsed_s", 0.0);
      progress_(job, p);
      continue;
    }
    if (f.type != worker::MsgType::kResult || f.header.value("job", uint64_t{0}) != job.job_id) continue;
    const int st = f.header.value("status", static_cast<int>(SolveStatus::kInternalError));
    r.status = status_from_int(st);
    r.message = f.header.value("message", std::string());
    r.task = f.header.value("task", std::string());
    r.iterations = f.header.value("iterations", 0);
    r.objective = f.header.value("objective", 0.0);
    r.constraint_violation = f.header.value("constraint_violation", 0.0);
    r.horizon = f.header.value("horizon", 0.0);
    r.solve_time_s = f.header.value("solve_time_s", 0.0);
    r.interval_s = f.header.value("interval_s", 0.0);
    r.nx = f.header.value("nx", 0);
    r.nu = f.header.value("nu", 0);
    r.intervals = f.header.value("intervals", 0);
    if (job.kind == JobKind::kPlan) {
      if (f.header.contains("check")) r.check = check_figures_from_json(f.header["check"]);
      r.trajectory_json = std::move(f.blob);
    } else {
      worker::PlanArrays plan;
      if (worker::take_plan_arrays(f.header, f.blob, r.nx, r.nu, r.intervals, &plan)) {
        r.states = std::move(plan.states);
        r.controls = std::move(plan.controls);
        r.feedback_gains = std::move(plan.feedback_gains);
      } else {
        r.status = SolveStatus::kInternalError;
        r.message = "the worker's MPC plan does not match its sizes (pipe protocol); " + r.message;
      }
    }
    if (f.header.contains("legs") && f.header["legs"].is_array() && f.header["legs"].size() == 4) {
      const auto& w = f.header["legs"];
      r.legs.worker_read = w[0].get<int64_t>();
      r.legs.worker_parsed = w[1].get<int64_t>();
      r.legs.worker_solved = w[2].get<int64_t>();
      r.legs.worker_built = w[3].get<int64_t>();
    }
    if (f.header.contains("prepare") && f.header["prepare"].is_array() && f.header["prepare"].size() == 2) {
      r.legs.prepare_begin = f.header["prepare"][0].get<int64_t>();
      r.legs.prepare_end = f.header["prepare"][1].get<int64_t>();
    }
    if (f.header.contains("feedback") && f.header["feedback"].is_string())
      r.legs.feedback = f.header["feedback"].get<std::string>();
    r.legs.solve_s = r.solve_time_s;
    r.legs.result_parsed = steady_ns();
    return r;
  }
  // The worker died (crash, or killed by the watchdog) or broke the protocol: answer, respawn.
  int status = 0;
  std::string how = "broke the pipe protocol";
  bool killed_by_pool = killed_for_time || killed_for_drain;
  if (s.pid > 0) {
    // Did it die on its own (or by someone else's signal)? Give an exiting process a moment to
    // become a zombie before the pool kills it, so the pool's own SIGKILL is told apart.
    pid_t w = 0;
    for (int k = 0; k < 20 && (w = waitpid(s.pid, &status, WNOHANG)) == 0; ++k)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    if (w == 0) {  // alive: it broke the protocol
      kill(s.pid, SIGKILL);
      killed_by_pool = true;
      while (waitpid(s.pid, &status, 0) < 0 && errno == EINTR) {
      }
    }
    how = describe_exit(status);
    r.worker_killed_externally = !killed_by_pool && WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL;
    s.pid = -1;
  }
  kill_process(s);
  std::vector<std::string> lost;
  {
    std::lock_guard<std::mutex> lk(mu_);
    ++restarts_;
    for (auto it = sessions_.begin(); it != sessions_.end();) {
      if (it->second.slot == s.index) {
        lost.push_back(it->first);
        remember_bounded(lost_sessions_, it->first);
        auto gone = it++;
        forget_session(gone);
      } else {
        ++it;
      }
    }
    s.sessions = 0;
  }
  if (killed_for_drain && !killed_for_time) {
    r.status = SolveStatus::kCanceled;
    r.message = "canceled (the server is shutting down) and its worker did not stop within the kill grace (" +
                std::to_string(opt_.kill_grace_s) + " s); it was killed and no iterate is available";
  } else if (killed_for_time) {
    r.status = SolveStatus::kTimeLimit;
    r.message = "the solve did not stop within its time budget (" + std::to_string(job.time_budget_s) +
                " s) plus the kill grace; its worker was killed and no iterate is available";
  } else {
    r.status = SolveStatus::kInternalError;
    r.message = "the worker process " + how + " during the solve; it was restarted";
  }
  r.solve_time_s = std::chrono::duration<double>(Clock::now() - start).count();
  log_("worker " + std::to_string(s.index) + " " + how + " running " + to_string(job.kind) + " " +
       job.key.str() + "; " + std::to_string(lost.size()) + " MPC session(s) lost; respawning");
  if (!spawn(s)) log_("worker " + std::to_string(s.index) + " could not be respawned; will retry");
  return r;
}

}  // namespace qtraj::server
