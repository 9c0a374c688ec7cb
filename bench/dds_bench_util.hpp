#pragma once
// Shared by the DDS benchmarks: a qtraj-server child process on its own domain (loopback
// configuration unless CYCLONEDDS_URI is set), percentiles.
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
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
  Server(int domain, const std::string& id, int workers, const std::vector<std::string>& extra = {}) {
    std::vector<std::string> args{QTRAJ_SERVER_PATH, "--domain", std::to_string(domain), "--id", id,
                                  "--workers", std::to_string(workers), "--worker-path", QTRAJ_WORKER_PATH};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    pid_ = fork();
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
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

inline double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double a = pos - i;
  return i + 1 < v.size() ? (1 - a) * v[i] + a * v[i + 1] : v[i];
}

}  // namespace qtraj::bench
