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
#include <iostream>
#include <thread>

#include <CLI/CLI.hpp>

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
  app.add_option("--allow-client-paths", so.allow_client_paths,
                 "true: honour a request's base_dir and let tasks read any file this user can (a private "
                 "server only); false (default): only files inside task-dir and models/urdf");
  app.add_option("--task-dir", so.task_dir, "the folder whose files tasks may name (relative paths start here)");
  std::uintmax_t max_file_bytes = qtraj::kDefaultMaxFileBytes;
  app.add_option("--max-file-bytes", max_file_bytes, "largest file a task may name (bytes)")
      ->check(CLI::Range(std::uintmax_t{1}, std::uintmax_t{1} << 32));
  app.add_flag("--log-mpc-updates", so.log_mpc_updates, "log one line per MPC update");
  CLI11_PARSE(app, argc, argv);

  if (!cyclone_config.empty()) {
    const std::string uri = cyclone_config.find("://") == std::string::npos && cyclone_config[0] != '<'
                                ? "file://" + cyclone_config
                                : cyclone_config;
    setenv("CYCLONEDDS_URI", uri.c_str(), 1);
  }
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
    Service service(so, pool);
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
    log_line(std::string("cannot start: ") + e.what());
    return 1;
  }
}
