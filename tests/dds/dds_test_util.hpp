#pragma once
// Helpers for the DDS integration tests: servers as child processes on their own domain, task
// texts, log inspection. Every test uses its own DDS domain id, so tests never see each other.
#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

extern char** environ;

namespace qtraj::test {

inline int domain_for(int test_index) {
  const char* base = std::getenv("QTRAJ_TEST_DOMAIN_BASE");
  return (base ? std::atoi(base) : 140) + test_index;
}

// How much slower than a Release build this one runs: QTRAJ_TEST_TIME_SCALE (default 1;
// scripts/run-sanitized-tests.sh sets it for ASan + UBSan). Scales the time budgets a test gives
// a solve, so a budget still lets the first iteration finish; never used to loosen what is asserted.
inline double time_scale() {
  const char* s = std::getenv("QTRAJ_TEST_TIME_SCALE");
  const double v = s ? std::atof(s) : 1.0;
  return v >= 1.0 ? v : 1.0;
}

inline std::string read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::ostringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

inline std::string task_path(const std::string& name) {
  return std::string(QTRAJ_SOURCE_DIR) + "/tests/dds/tasks/" + name;
}
inline std::string task_text(const std::string& name) { return read_file(task_path(name)); }

// A task with some entries replaced (j_patch is merged into the task, RFC 7396).
inline std::string patched_task(const std::string& name, const nlohmann::json& patch) {
  nlohmann::json j = nlohmann::json::parse(task_text(name));
  j.merge_patch(patch);
  return j.dump();
}

// A qtraj-server child process; killed (SIGKILL) on destruction if still running.
class ServerProcess {
 public:
  ServerProcess(int domain, const std::string& id, std::vector<std::string> extra = {}) : id_(id) {
    log_path_ = std::string("dds_server_") + id + "_" + std::to_string(domain) + "_" +
                std::to_string(getpid()) + ".log";
    std::vector<std::string> args{QTRAJ_SERVER_PATH, "--domain", std::to_string(domain), "--id", id,
                                  "--worker-path", QTRAJ_WORKER_PATH, "--heartbeat", "0.25"};
    for (auto& e : extra) args.push_back(e);
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    const int log_fd = open(log_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    // fork + exec (only async-signal-safe calls in between) so that the server dies with the
    // test process even when a test crashes (PR_SET_PDEATHSIG): no stray server on the domain.
    pid_ = fork();
    if (pid_ == 0) {
      prctl(PR_SET_PDEATHSIG, SIGKILL);
      dup2(log_fd, 1);
      dup2(log_fd, 2);
      execv(argv[0], argv.data());
      _exit(127);
    }
    close(log_fd);
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      int st;
      waitpid(pid_, &st, 0);
      kill_workers();
    }
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  pid_t pid() const { return pid_; }
  const std::string& id() const { return id_; }
  std::string log() const { return read_file(log_path_); }

  // The worker processes (children of the server).
  std::vector<pid_t> workers() const {
    std::vector<pid_t> v;
    std::istringstream ss(read_file("/proc/" + std::to_string(pid_) + "/task/" + std::to_string(pid_) + "/children"));
    pid_t p;
    while (ss >> p) v.push_back(p);
    return v;
  }

  // SIGKILL the server (its workers see EOF on their pipes and exit).
  void kill_hard() {
    const auto w = workers();
    ::kill(pid_, SIGKILL);
    int st;
    waitpid(pid_, &st, 0);
    for (pid_t p : w) ::kill(p, SIGKILL);
    pid_ = -1;
  }
  // SIGTERM and wait for the exit code (-1 on timeout, then SIGKILL).
  int terminate(double timeout_s = 30.0) {
    ::kill(pid_, SIGTERM);
    return wait_exit(timeout_s);
  }
  int wait_exit(double timeout_s) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    while (std::chrono::steady_clock::now() < end) {
      int st = 0;
      if (waitpid(pid_, &st, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    kill_hard();
    return -1;
  }

 private:
  void kill_workers() {}
  std::string id_, log_path_;
  pid_t pid_ = -1;
};

// The log line of a request is written just after its reply: poll for it.
inline bool log_contains(const ServerProcess& s, const std::string& what, double timeout_s = 3.0) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  do {
    if (s.log().find(what) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  } while (std::chrono::steady_clock::now() < end);
  return false;
}

inline int count_occurrences(const std::string& text, const std::string& what) {
  int n = 0;
  for (size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

}  // namespace qtraj::test
