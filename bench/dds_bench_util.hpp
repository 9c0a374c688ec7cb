#pragma once
// Shared by the DDS benchmarks: a qtraj-server child process on its own domain (loopback
// configuration unless CYCLONEDDS_URI is set), percentiles.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

namespace qtraj::bench {

inline void default_to_loopback() {
  if (!std::getenv("CYCLONEDDS_URI"))
    setenv("CYCLONEDDS_URI", "file://" QTRAJ_SOURCE_DIR "/deploy/cyclonedds-loopback.xml", 1);
}

class Server {
 public:
  // log_path: the server's stderr (its log) goes to this file instead of the benchmark's.
  Server(int domain, const std::string& id, int workers, const std::vector<std::string>& extra = {},
         const std::string& log_path = {}) {
    std::vector<std::string> args{QTRAJ_SERVER_PATH, "--domain", std::to_string(domain), "--id", id,
                                  "--workers", std::to_string(workers), "--worker-path", QTRAJ_WORKER_PATH};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      if (!log_path.empty()) {
        const int fd = open(log_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
        if (fd >= 0) dup2(fd, 2);
      }
      execv(argv[0], argv.data());
      _exit(127);
    }
  }
  ~Server() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int st;
      waitpid(pid_, &st, 0);
    }
  }
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

 private:
  pid_t pid_ = -1;
};

// CLOCK_MONOTONIC in ns, the clock of the server's leg stamps (server/worker_pool.hpp JobLegs).
inline int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double a = pos - i;
  return i + 1 < v.size() ? (1 - a) * v[i] + a * v[i + 1] : v[i];
}

}  // namespace qtraj::bench
