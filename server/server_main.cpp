// qtraj-server: the DDS trajectory-optimization service (docs/service.md).
//
//   qtraj-server [--config FILE] [--domain N] [--workers N] [--queue N] ...
//
// Order matters: signals are blocked and the worker processes are spawned before the first DDS
// entity exists, so no process is ever forked from a process running DDS threads (respawns use
// posix_spawn, which execs at once). SIGTERM / SIGINT drain: no new work, in-flight requests
// answered, then exit; a second signal cancels the running solves.
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <dds/dds.h>

#include "server/service.hpp"
#include "server/worker_pool.hpp"

namespace {

std::string executable_dir() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return ".";
  std::string p(buf, static_cast<size_t>(n));
  const auto slash = p.rfind('/');
  return slash == std::string::npos ? "." : p.substr(0, slash);
}

// The interfaces and addresses Cyclone binds. Cyclone 0.10's API does not expose them (the
// participant's builtin-topic sample has no locators), but its configuration trace says them at
// domain creation: the "config" trace category is switched on for this process (a fragment
// appended to CYCLONEDDS_URI, trace file /dev/null) and a trace sink keeps the lines about
// interfaces, addresses and ports while the participant is created. A configuration with its
// own Tracing section is left alone (its trace file has them).
class BoundInterfaces {
 public:
  static void enable_trace() {
    const char* env = std::getenv("CYCLONEDDS_URI");
    std::string uri = env ? env : "";
    if (has_own_tracing(uri)) return;
    uri += (uri.empty() ? "" : ",") +
           std::string("<Tracing><Category>config</Category><OutputFile>/dev/null</OutputFile></Tracing>");
    setenv("CYCLONEDDS_URI", uri.c_str(), 1);
    enabled_ = true;
  }
  void start() {
    if (enabled_) dds_set_trace_sink(&BoundInterfaces::sink, this);
    started_ = enabled_;
  }
  ~BoundInterfaces() {
    if (started_) dds_set_trace_sink(nullptr, nullptr);
  }
  // Stops collecting and logs what was bound.
  void stop_and_log(const std::function<void(const std::string&)>& log) {
    if (!enabled_) {
      log("dds interfaces: the configuration has its own Tracing section: see its trace file");
      return;
    }
    dds_set_trace_sink(nullptr, nullptr);
    started_ = false;
    std::lock_guard<std::mutex> lk(mu_);
    if (lines_.empty()) log("dds interfaces: Cyclone reported none");
    for (const auto& l : lines_) log("dds " + l);
  }

 private:
  // A Tracing section in CYCLONEDDS_URI, inline or in one of its files.
  static bool has_own_tracing(const std::string& uri) {
    if (uri.find("Tracing") != std::string::npos) return true;
    size_t pos = 0;
    while (pos < uri.size()) {
      size_t end = uri.find(',', pos);
      if (end == std::string::npos) end = uri.size();
      std::string item = uri.substr(pos, end - pos);
      pos = end + 1;
      if (item.empty() || item[0] == '<') continue;
      if (item.rfind("file://", 0) == 0) item = item.substr(7);
      std::ifstream in(item);
      const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      if (text.find("<Tracing") != std::string::npos) return true;
    }
    return false;
  }
  static void sink(void* self, const dds_log_data_t* d) {
    // "Multicast Ports" only when multicast is in use.
    static const char* const keep[] = {"interfaces:", "selected interfaces:", "selected interface ",
                                       "using network interface", "ownip:", "Unicast Ports:",
                                       "Multicast Ports:"};
    std::string m(d->message, d->size);
    while (!m.empty() && (m.back() == '\n' || m.back() == ' ')) m.pop_back();
    for (const char* k : keep)
      if (m.rfind(k, 0) == 0) {
        auto* b = static_cast<BoundInterfaces*>(self);
        std::lock_guard<std::mutex> lk(b->mu_);
        b->lines_.push_back(m);
        return;
      }
  }
  static inline bool enabled_ = false;
  bool started_ = false;
  std::mutex mu_;
  std::vector<std::string> lines_;
};

}  // namespace

int main(int argc, char** argv) {
  using namespace qtraj::server;
  CLI::App app{"qtraj-server: trajectory optimization over DDS (plan, MPC sessions, status)"};
  ServiceOptions so;
  PoolOptions po;
  po.workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::string cyclone_config;
  app.set_config("--config", "", "server configuration file (key = value lines; see deploy/qtraj-server.conf)");
  app.add_option("--domain", so.domain, "DDS domain id (default: Cyclone's default domain)")->check(CLI::Range(0, 232));
  app.add_option("--cyclonedds-config", cyclone_config,
                 "Cyclone DDS configuration file (sets CYCLONEDDS_URI; default: the environment's)");
  app.add_option("--id", so.server_id, "server id on the domain (default: hostname:pid:random)");
  app.add_option("--workers", po.workers, "solver worker processes (default: one per core)")->check(CLI::Range(1, 256));
  app.add_option("--queue", po.plan_queue_capacity, "bound of the plan queue; beyond it requests get BUSY")
      ->check(CLI::Range(0, 100000));
  app.add_option("--reserved-mpc-workers", po.reserved_mpc_workers,
                 "workers that take MPC sessions only (0: all workers take both)")
      ->check(CLI::Range(0, 256));
  app.add_option("--worker-path", po.worker_path, "the qtraj-worker executable (default: next to qtraj-server)");
  app.add_option("--default-time-budget", so.default_time_budget_s, "s, budget of a plan that sets none (0: none)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--max-time-budget", so.max_time_budget_s, "s, cap on any plan's budget (0: no cap)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--mpc-update-budget", so.mpc_update_budget_s, "s, default budget of one MPC update")
      ->check(CLI::PositiveNumber);
  app.add_option("--kill-grace", po.kill_grace_s, "s beyond a job's budget before its worker is killed")
      ->check(CLI::PositiveNumber);
  app.add_option("--heartbeat", so.heartbeat_period_s, "s between status heartbeats")->check(CLI::Range(0.05, 60.0));
  app.add_option("--drain-timeout", so.drain_timeout_s, "s to wait for in-flight work on SIGTERM, then cancel")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--reply-cache", so.reply_cache_entries, "recent replies kept for repeated request ids")
      ->check(CLI::Range(0, 1000000));
  app.add_option("--reply-cache-bytes", so.reply_cache_bytes, "bytes of recent replies kept at most")
      ->check(CLI::Range(size_t{0}, size_t{1} << 40));
  app.add_option("--max-reply-bytes", so.max_reply_bytes,
                 "largest trajectory a plan reply carries (0: 8 MiB, the IDL's bound); larger ones are refused before solving")
      ->check(CLI::Range(size_t{0}, size_t{1} << 40));
  app.add_option("--client-queue", po.per_client_queue,
                 "queued requests of one client at most; beyond it BUSY (0: half the queue)")
      ->check(CLI::Range(0, 100000));
  app.add_option("--worker-memory", po.worker_memory_mb,
                 "MB of address space per worker process (RLIMIT_AS); a task needing more gets INTERNAL_ERROR (0: no limit)")
      ->check(CLI::Range(0, 1 << 24));
  app.add_option("--max-sessions", po.max_sessions,
                 "MPC sessions the server holds at most (each costs worker memory); beyond it BUSY")
      ->check(CLI::Range(1, 1000000));
  app.add_option("--client-sessions", po.per_client_sessions,
                 "MPC sessions one client holds at most; beyond it BUSY (0: half of --max-sessions)")
      ->check(CLI::Range(0, 1000000));
  app.add_option("--session-idle-timeout", po.session_idle_s,
                 "s without a request before an MPC session is closed (0: never)")
      ->check(CLI::Range(0.0, 1e7));
  app.add_option("--allow-client-paths", so.allow_client_paths,
                 "true: honour a request's base_dir and let tasks read any file this user can (a private "
                 "server only); false (default): only files inside task-dir and models/urdf");
  app.add_option("--task-dir", so.task_dir, "the folder whose files tasks may name (relative paths start here)");
  std::uintmax_t max_file_bytes = qtraj::kDefaultMaxFileBytes;
  app.add_option("--max-file-bytes", max_file_bytes, "largest file a task may name (bytes)")
      ->check(CLI::Range(std::uintmax_t{1}, std::uintmax_t{1} << 32));
  app.add_flag("--log-mpc-updates", so.log_mpc_updates, "log one line per MPC update");
  app.add_option("--partitions", so.partitions,
                 "serve these DDS partitions (comma-separated, e.g. fleet_a,fleet_b) instead of the default "
                 "partition; each request is answered in its own, and a task's fleet.name must be its partition")
      ->delimiter(',');
  app.add_flag("--default-partition", so.default_partition,
               "with --partitions: serve the default partition (clients without --partition) too");
  CLI11_PARSE(app, argc, argv);
  try {
    served_partitions(so);
  } catch (const std::invalid_argument& e) {
    std::cerr << "qtraj-server: " << e.what() << "\n";
    return 2;
  }

  if (!cyclone_config.empty()) {
    if (cyclone_config.find("://") == std::string::npos && cyclone_config[0] != '<' &&
        access(cyclone_config.c_str(), R_OK) != 0) {
      std::cerr << "qtraj-server: cyclonedds-config " << cyclone_config << " cannot be read\n";
      return 2;
    }
    const std::string uri = cyclone_config.find("://") == std::string::npos && cyclone_config[0] != '<'
                                ? "file://" + cyclone_config
                                : cyclone_config;
    setenv("CYCLONEDDS_URI", uri.c_str(), 1);
  }
  {
    const char* uri = std::getenv("CYCLONEDDS_URI");
    log_line(std::string("dds configuration: CYCLONEDDS_URI=") + (uri && *uri ? uri : "(unset: Cyclone's defaults)"));
  }
  BoundInterfaces::enable_trace();
  if (po.worker_path.empty()) po.worker_path = executable_dir() + "/qtraj-worker";
  if (!so.task_dir.empty()) {
    std::error_code ec;
    const auto dir = std::filesystem::canonical(so.task_dir, ec);
    if (ec || !std::filesystem::is_directory(dir, ec)) {
      std::cerr << "qtraj-server: task-dir " << so.task_dir << " is not a directory\n";
      return 2;
    }
    so.task_dir = dir.string();
  }
  po.files = so.allow_client_paths ? qtraj::FilePolicy::permissive()
                                   : qtraj::FilePolicy::confined_to(
                                         so.task_dir.empty() ? std::vector<std::string>{}
                                                             : std::vector<std::string>{so.task_dir});
  po.files.max_file_bytes = max_file_bytes;
  po.max_reply_bytes = plan_reply_bound(so);
  if (access(po.worker_path.c_str(), X_OK) != 0) {
    std::cerr << "qtraj-server: worker executable " << po.worker_path << " not found or not executable\n";
    return 2;
  }

  // Block the terminal signals in every thread; one thread takes them with sigtimedwait.
  sigset_t sigs;
  sigemptyset(&sigs);
  sigaddset(&sigs, SIGTERM);
  sigaddset(&sigs, SIGINT);
  pthread_sigmask(SIG_BLOCK, &sigs, nullptr);
  signal(SIGPIPE, SIG_IGN);  // a dead worker's pipe must not end the server

  try {
    WorkerPool pool(po, [](const std::string& m) { log_line(m); });  // before any DDS entity
    BoundInterfaces bound;
    bound.start();
    Service service(so, pool);
    bound.stop_and_log([](const std::string& m) { log_line(m); });
    std::atomic<bool> done{false};
    std::thread signals([&] {
      timespec tick{0, 200 * 1000 * 1000};
      while (!done.load()) {
        const int sig = sigtimedwait(&sigs, nullptr, &tick);
        if (sig > 0) {
          log_line(std::string("received ") + strsignal(sig));
          service.request_drain();
        }
      }
    });
    int rc = 1;
    try {
      rc = service.run();
    } catch (const std::exception& e) {
      log_line(std::string("fatal: ") + e.what());
    }
    done.store(true);
    signals.join();
    return rc;
  } catch (const std::exception& e) {
    const std::string what = e.what();
    log_line("cannot start: " + what +
             (what.find("dds_create_participant") != std::string::npos
                  ? " (Cyclone's message above says why: an interface that does not exist, a configuration "
                    "that cannot be read; docs/deployment.md, Troubleshooting)"
                  : ""));
    return 1;
  }
}
