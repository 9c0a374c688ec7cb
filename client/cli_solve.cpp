// `qtraj solve TASK -o OUT.json`: parse the task, solve in-process, write the trajectory file.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include "client/cli_common.hpp"
#include "client/cli_progress.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj::cli {
namespace {

struct SolveOptions {
  std::string task_path;
  std::string output_path;
  int print_level = -1;  // -1: the task's solver.print_level
  bool quiet = false, no_progress = false;
};

// Max distance of x_J to the terminal constraint set, over the constrained components.
double terminal_error(const OcpProblem& p, const Eigen::VectorXd& xJ, int* constrained) {
  double e = 0.0;
  *constrained = 0;
  for (int i = 0; i < xJ.size() && i < p.terminal_lower.size(); ++i) {
    const double lo = p.terminal_lower[i], hi = p.terminal_upper[i];
    if (!std::isfinite(lo) && !std::isfinite(hi)) continue;
    ++*constrained;
    e = std::max(e, std::max(lo - xJ[i], xJ[i] - hi));
  }
  return std::max(e, 0.0);
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

void print_summary(const Task& task, const Solution& s, const nlohmann::json& traj,
                   const std::string& out_path) {
  const OcpProblem& p = task.problem;
  const ModelInfo& m = *task.model;
  std::ostream& o = std::cout;
  o << "task        " << task.name << (task.path.empty() ? "" : "  (" + task.path + ")") << "\n";
  o << "model       " << m.name << ": " << m.nx << " states, " << m.nu << " controls; "
    << p.intervals << " intervals, "
    << (p.integrator.type == IntegratorType::kRk4
            ? "rk4 x" + std::to_string(p.integrator.substeps)
            : "cvodes rtol " + fmt("%.0e", p.integrator.rtol))
    << "\n";
  o << "status      " << to_string(s.status) << (s.message.empty() ? "" : ": " + s.message) << "\n";
  o << "iterations  " << s.iterations << "   solve time " << fmt("%.3f", s.solve_time_s) << " s\n";
  o << "objective   " << fmt("%.6e", s.objective) << "   constraint violation "
    << fmt("%.3e", s.constraint_violation);
  if (s.max_obstacle_slack > 0) o << "   obstacle slack " << fmt("%.3e", s.max_obstacle_slack);
  o << "\n";
  if (s.x.rows() == p.intervals + 1 && s.x.cols() == m.nx) {
    const Eigen::VectorXd xJ = s.x.row(s.x.rows() - 1).transpose();
    int n = 0;
    const double e = terminal_error(p, xJ, &n);
    o << "final error ";
    if (n > 0)
      o << fmt("%.3e", e) << " (max |x_J - target| over " << n << " constrained components)\n";
    else
      o << "- (no terminal constraint)\n";
    o << "end point   x y z = (" << fmt("%.4f", xJ[0]) << ", " << fmt("%.4f", xJ[1]) << ", "
      << fmt("%.4f", xJ[2]) << ")";
    for (const auto& name : m.point_names) {
      const auto& nodes = traj[name]["nodes"];
      if (nodes.empty()) continue;
      const auto& q = nodes.back();
      o << "; " << name << " = (" << fmt("%.4f", q[0].get<double>()) << ", "
        << fmt("%.4f", q[1].get<double>()) << ", " << fmt("%.4f", q[2].get<double>()) << ")";
    }
    o << "\n";
  }
  print_constraint_summary(o, traj);
  const int h = p.free_horizon_index();
  const double T = traj["parameters"]["T"].get<double>();
  o << "T           " << fmt("%.6g", T) << " s";
  if (h >= 0)
    o << " (free in [" << fmt("%g", p.free_parameters[h].lower) << ", "
      << fmt("%g", p.free_parameters[h].upper) << "])";
  else
    o << " (fixed)";
  o << "\n";
  for (size_t i = 0; i < p.free_parameters.size(); ++i) {
    const auto& f = p.free_parameters[i];
    if (f.model_index == FreeParameter::kHorizon) continue;
    const double v = i < static_cast<size_t>(s.free_parameters.size()) ? s.free_parameters[i] : f.initial;
    o << "free        " << f.name << " = " << fmt("%.6g", v) << " in [" << fmt("%g", f.lower)
      << ", " << fmt("%g", f.upper) << "]\n";
  }
  o << "output      " << out_path << " (" << traj["samples"]["t"].size() << " samples at "
    << fmt("%g", p.sample_rate) << " Hz)";
  if (traj["samples"].contains("error"))
    o << "  WARNING: sampling stopped: " << traj["samples"]["error"].get<std::string>();
  o << "\n";
}

int run_solve(const SolveOptions& opt) {
  Task task;
  try {
    task = load_task_file(opt.task_path);
  } catch (const TaskError& e) {
    std::cerr << "qtraj solve: invalid task " << opt.task_path << ": " << e.what() << "\n";
    return kExitInvalid;
  }
  if (opt.print_level >= 0) task.problem.solver.print_level = opt.print_level;

  Solution s;
  nlohmann::json traj;
  try {
    ProgressLine progress(!opt.quiet && !opt.no_progress);
    SolveCallbacks cb;
    if (progress.enabled())
      cb.on_iteration = [&progress](const IterationInfo& it) {
        char b[160];
        std::snprintf(b, sizeof b, "  iteration %4d  objective %.6e  infeasibility %.2e  %.2f s%s", it.iteration,
                      it.objective, it.primal_infeasibility, it.elapsed_s,
                      it.round > 0 ? ("  (relaxation round " + std::to_string(it.round) + ")").c_str() : "");
        progress.show(b);
        return true;
      };
    s = solve(task.problem, cb);
    progress.clear();
    traj = trajectory_to_json(task, s);
  } catch (const std::exception& e) {
    std::cerr << "qtraj solve: internal error: " << e.what() << "\n";
    return kExitError;
  }
  try {
    write_json_file(opt.output_path, traj);
  } catch (const std::exception& e) {
    std::cerr << "qtraj solve: " << e.what() << "\n";
    return kExitError;
  }
  if (!opt.quiet) print_summary(task, s, traj, opt.output_path);
  if (!is_success(s.status)) {
    std::cerr << "qtraj solve: " << to_string(s.status) << (s.message.empty() ? "" : ": " + s.message)
              << "\n";
    return kExitNotSolved;
  }
  return kExitOk;
}

}  // namespace

void add_solve_command(CLI::App& app, int& exit_code) {
  auto opt = std::make_shared<SolveOptions>();
  CLI::App* cmd = app.add_subcommand(
      "solve",
      "Solve a task file in-process and write its trajectory file.\n"
      "Exit codes: 0 OK/ACCEPTABLE, 1 other solver status, 2 invalid task, 3 I/O or internal error.");
  cmd->add_option("task", opt->task_path, "task file (JSON, see docs/task-format.md)")->required();
  cmd->add_option("-o,--output", opt->output_path, "trajectory file to write (JSON)")->required();
  cmd->add_option("--print-level", opt->print_level, "Ipopt print level, overrides the task's solver.print_level")
      ->check(CLI::Range(0, 12));
  cmd->add_flag("--no-progress", opt->no_progress, "no live progress line (shown only on a terminal)");
  cmd->add_flag("-q,--quiet", opt->quiet, "print no summary and no progress");
  cmd->callback([opt, &exit_code] { exit_code = run_solve(*opt); });
}

}  // namespace qtraj::cli
