// `qtraj plot TRAJ.json -o FIG.png|svg|pdf`: figures of a trajectory file or an MPC run file,
// drawn by client/plot/qtraj_plot.py (matplotlib) run with python3.
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "client/cli_common.hpp"

namespace qtraj::cli {
namespace {

struct PlotOptions {
  std::string file, output;
  std::vector<std::string> compare;
  double dpi = 100.0;
};

// QTRAJ_PLOT_SCRIPT, else the installed copy (<prefix>/share/qtraj/ beside <prefix>/bin/qtraj),
// else the source tree's (this build's client/plot/).
std::string find_script() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("QTRAJ_PLOT_SCRIPT"); env && *env) return env;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = exe.parent_path().parent_path() / "share" / "qtraj" / "qtraj_plot.py";
    if (fs::is_regular_file(installed, ec)) return installed.string();
  }
#ifdef QTRAJ_PLOT_SCRIPT_SOURCE
  if (fs::is_regular_file(QTRAJ_PLOT_SCRIPT_SOURCE, ec)) return QTRAJ_PLOT_SCRIPT_SOURCE;
#endif
  return {};
}

int run_plot(const PlotOptions& o) {
  if (o.file.empty() == o.compare.empty()) {
    std::cerr << "qtraj plot: give one trajectory file, or --compare A.json B.json\n";
    return kExitInvalid;
  }
  const std::string script = find_script();
  if (script.empty()) {
    std::cerr << "qtraj plot: the plotting program qtraj_plot.py was not found (looked in "
                 "$QTRAJ_PLOT_SCRIPT, <prefix>/share/qtraj/ and the source tree's client/plot/)\n";
    return kExitError;
  }
  // $QTRAJ_PYTHON, else Debian's python3 (where python3-matplotlib is), else python3 on PATH.
  const char* env_python = std::getenv("QTRAJ_PYTHON");
  const std::string python = env_python && *env_python       ? env_python
                             : access("/usr/bin/python3", X_OK) == 0 ? "/usr/bin/python3"
                                                                      : "python3";
  std::vector<std::string> args{python, script};
  if (o.compare.empty()) args.push_back(o.file);
  else args.insert(args.end(), {"--compare", o.compare[0], o.compare[1]});
  args.insert(args.end(), {"-o", o.output, "--dpi", std::to_string(o.dpi)});
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);

  std::cout.flush();
  const pid_t pid = fork();
  if (pid < 0) {
    std::cerr << "qtraj plot: fork: " << std::strerror(errno) << "\n";
    return kExitError;
  }
  if (pid == 0) {
    execvp(argv[0], argv.data());
    const int e = errno;
    // Only async-signal-safe calls between fork and _exit.
    const char* parts[] = {"qtraj plot: cannot run ", argv[0],
                           " (install python3 and python3-matplotlib, or set QTRAJ_PYTHON): ",
                           e == ENOENT ? "not found" : "exec failed", "\n"};
    for (const char* m : parts)
      if (write(2, m, std::strlen(m)) < 0) break;
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) {
      std::cerr << "qtraj plot: waitpid: " << std::strerror(errno) << "\n";
      return kExitError;
    }
  if (WIFSIGNALED(status)) {
    std::cerr << "qtraj plot: " << python << " was killed by signal " << WTERMSIG(status) << "\n";
    return kExitError;
  }
  const int code = WEXITSTATUS(status);
  if (code == 0 || code == kExitInvalid || code == kExitError) return code;
  if (code != 127) std::cerr << "qtraj plot: " << script << " failed (exit code " << code << ")\n";
  return kExitError;
}

}  // namespace

void add_plot_command(CLI::App& app, int& exit_code) {
  auto o = std::make_shared<PlotOptions>();
  CLI::App* cmd = app.add_subcommand(
      "plot",
      "Draw a trajectory file (or an MPC run file) with matplotlib: the 3D path with its obstacles, the\n"
      "load or the end effector, states and controls against time with their bounds, obstacle margins;\n"
      "for an MPC run also the gusts and the per-update latency. Needs python3 with matplotlib.\n"
      "Exit codes: 0 written, 2 not a trajectory file or invalid option, 3 I/O error or python3/matplotlib missing.");
  cmd->add_option("file", o->file, "trajectory file (qtraj solve/plan -o) or MPC run file (qtraj mpc -o)");
  cmd->add_option("--compare", o->compare, "overlay two files: A solid, B dashed")->expected(2);
  cmd->add_option("-o,--output", o->output, "figure to write: .png, .svg or .pdf")->required();
  cmd->add_option("--dpi", o->dpi, "resolution of a PNG")->check(CLI::Range(10.0, 1000.0));
  cmd->callback([o, &exit_code] { exit_code = run_plot(*o); });
}

}  // namespace qtraj::cli
