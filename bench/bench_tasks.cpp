// bench_tasks: solves example tasks several times and prints, per task, the median solve time,
// iterations and objective beside the published figures (the paper's Table I, and the CasADi +
// Ipopt measurements of the reference formulation on this machine kind), and what the path-safety
// refinement costs against node-only constraints (the same solve with path_safety disabled) and
// the independent path check of the answer alone (scan_path, "check").
//
//   bench_tasks [--reps N] [--only SUBSTRING] [--method VARIANT]
//
// --method keeps the rows of one variant only: ipopt, exact, sqp, sqp-exact, sqp-exact-1,
// sqp-bfgs, cvodes, cvodes-sqp (the paper's group, whose tasks keep their own settings, has none).
//
// Groups:
//   paper      examples/paper/*.json as written (RK4, qtraj's SQP or Ipopt), vs the paper (ACADO).
//   reference  examples/reference/*.json (RK4 x4) with each method, vs CasADi with RK4.
//   reference-cvodes  the same tasks with the CVODES integrator (rtol = atol = 1e-8), vs CasADi
//              with CVODES.
// Methods: ipopt-lbfgs (the task files' setting), ipopt-exact, sqp-gn (qtraj's SQP, Gauss-Newton
// Hessian, Riccati interior-point QPs), sqp-bfgs (block-wise damped BFGS), sqp-exact (the exact
// Hessian, taped), sqp-exact-1 (the exact Hessian of one RK4 substep per interval:
// solver.hessian_substeps 1).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"

using namespace qtraj;

namespace {

struct Entry {
  std::string group;
  std::string file;
  std::string label;
  double published_s;      // published time for this task
  int published_iter;      // -1 when unknown
  std::string published;   // who published it
  std::string variant;     // "", "exact", "cvodes"
};


}  // namespace

int main(int argc, char** argv) {
  int reps = 5;
  std::string only, variant;
  std::vector<char*> args = bench::take_option(argc, argv, "--method", &variant);
  if (!bench::parse_args(static_cast<int>(args.size()), args.data(), "bench_tasks", &reps, &only)) return 2;
  const std::vector<Entry> entries = {
      {"paper", "paper/quadrotor_horizontal_10m.json", "quadrotor 10 m", 0.35, 4, "paper", ""},
      {"paper", "paper/quadrotor_horizontal_30m.json", "quadrotor 30 m", 0.46, 5, "paper", ""},
      {"paper", "paper/quadrotor_vertical_10m_obstacles.json", "vertical 10 m + obstacles", 0.51, 6, "paper", ""},
      {"paper", "paper/pendulum_stabilization.json", "pendulum stabilisation", 0.78, 4, "paper", ""},
      {"paper", "paper/pendulum_inverted_horizontal_10m.json", "inverted pendulum 10 m", 0.76, 4, "paper", ""},
      {"paper", "paper/pendulum_swing_up.json", "pendulum swing-up", 1.99, 7, "paper", ""},
      {"paper", "paper/quadrotor_time_optimal_6m.json", "time-optimal 6 m", 57.0, 373, "paper", ""},
      {"paper", "paper/quadrotor_flip.json", "flip (time-optimal climb)", 0.0, -1, "-", ""},
      {"paper", "paper/pendulum_window_terminal_cost.json", "window (terminal cost)", 10.3, -1, "paper", ""},
      {"paper", "paper/pendulum_window_running_cost.json", "window (running cost)", 0.0, -1, "-", ""},
      {"paper", "paper/pendulum_pick_place.json", "pendulum pick and place", 420.0, 250, "paper (~7 min)", ""},
      {"paper", "paper/pendulum_time_optimal_swing_up.json", "time-opt pendulum swing-up", 0.0, -1, "- (video)", ""},
      {"paper", "paper/pendulum_time_optimal_inverted_10m.json", "time-opt inverted 10 m", 0.0, -1, "- (video)", ""},
      {"paper", "paper/pendulum_time_optimal_stabilization.json", "time-opt stabilisation", 0.0, -1, "- (video)", ""},
      {"paper", "paper/manipulator_time_optimal_reach_5m.json", "time-opt arm reach 5 m", 0.0, -1, "- (video)", ""},
      {"reference", "reference/h10.json", "h10", 0.032, 9, "CasADi", "ipopt"},
      {"reference", "reference/h10.json", "h10", 0.032, 9, "CasADi", "exact"},
      {"reference", "reference/h10.json", "h10", 0.032, 9, "CasADi", "sqp"},
      {"reference", "reference/h10.json", "h10", 0.032, 9, "CasADi", "sqp-exact"},
      {"reference", "reference/h10.json", "h10", 0.032, 9, "CasADi", "sqp-exact-1"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "ipopt"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "exact"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "sqp"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "sqp-exact"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "sqp-exact-1"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "sqp-bfgs"},
      {"reference", "reference/h30.json", "h30", 0.051, 14, "CasADi", "sqp-gn"},
      {"reference", "reference/v10obs.json", "v10obs", 0.113, 25, "CasADi(L-BFGS)", "ipopt"},
      {"reference", "reference/v10obs.json", "v10obs", 0.113, 25, "CasADi(L-BFGS)", "sqp"},
      {"reference", "reference/v10obs.json", "v10obs", 0.113, 25, "CasADi(L-BFGS)", "sqp-exact"},
      {"reference", "reference/v10obs.json", "v10obs", 0.113, 25, "CasADi(L-BFGS)", "sqp-exact-1"},
      {"reference", "reference/topt6.json", "topt6", 0.073, 24, "CasADi", "ipopt"},
      {"reference", "reference/topt6.json", "topt6", 0.073, 24, "CasADi", "exact"},
      {"reference", "reference/topt6.json", "topt6", 0.073, 24, "CasADi", "sqp"},
      {"reference", "reference/topt6.json", "topt6", 0.073, 24, "CasADi", "sqp-exact"},
      {"reference", "reference/topt6.json", "topt6", 0.073, 24, "CasADi", "sqp-exact-1"},
      {"reference-cvodes", "reference/h10.json", "h10", 0.95, -1, "CasADi CVODES", "cvodes"},
      {"reference-cvodes", "reference/h10.json", "h10", 0.95, -1, "CasADi CVODES", "cvodes-sqp"},
      {"reference-cvodes", "reference/h30.json", "h30", 1.22, -1, "CasADi CVODES", "cvodes"},
      {"reference-cvodes", "reference/h30.json", "h30", 1.22, -1, "CasADi CVODES", "cvodes-sqp"},
      {"reference-cvodes", "reference/v10obs.json", "v10obs", 2.22, -1, "CasADi CVODES", "cvodes"},
      {"reference-cvodes", "reference/v10obs.json", "v10obs", 2.22, -1, "CasADi CVODES", "cvodes-sqp"},
      {"reference-cvodes", "reference/topt6.json", "topt6", 4.69, -1, "CasADi CVODES", "cvodes"},
      {"reference-cvodes", "reference/topt6.json", "topt6", 4.69, -1, "CasADi CVODES", "cvodes-sqp"},
  };
  std::printf("qtraj bench_tasks: %d repetitions per task, median wall time of solve()\n", reps);
  std::printf("%-17s %-26s %-7s %-12s %10s %6s %14s %11s | %-15s %9s %5s %8s\n", "group", "task",
              "integ", "method", "median_s", "iter", "objective", "continuity", "published", "time_s",
              "iter", "speedup");
  for (const Entry& e : entries) {
    const std::string id = e.group + "/" + e.label + (e.variant.empty() ? "" : "/" + e.variant);
    if (!only.empty() && id.find(only) == std::string::npos) continue;
    if (!variant.empty() && e.variant != variant) continue;
    Task task;
    try {
      task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + e.file);
    } catch (const std::exception& ex) {
      std::printf("%-17s %-26s cannot load: %s\n", e.group.c_str(), e.label.c_str(), ex.what());
      continue;
    }
    // A variant is that method alone: the task's switch from Gauss-Newton to the exact Hessian
    // (and its substeps) is the "sqp" variant's only, "sqp-gn" is Gauss-Newton to the end.
    if (!e.variant.empty() && e.variant != "sqp") {
      task.problem.solver.switch_to_exact_violation = 0.0;
      task.problem.solver.hessian_substeps = 0;
    }
    if (e.variant == "ipopt" || e.variant == "exact" || e.variant == "cvodes") {
      task.problem.solver.method = NlpMethod::kIpopt;
      task.problem.solver.max_iter = 3000;
      task.problem.solver.hessian = e.variant == "exact" ? HessianApproximation::kExact
                                                         : HessianApproximation::kLimitedMemory;
    }
    if (e.variant.find("sqp") != std::string::npos) {
      task.problem.solver.method = NlpMethod::kSqp;
      task.problem.solver.hessian = e.variant == "sqp-bfgs"    ? HessianApproximation::kBfgs
                                    : e.variant.rfind("sqp-exact", 0) == 0 ? HessianApproximation::kExact
                                                               : HessianApproximation::kGaussNewton;
      task.problem.solver.max_iter = 500;
      // sqp-exact-1: the exact Hessian of one RK4 substep per interval (solver.hessian_substeps).
      if (e.variant == "sqp-exact-1") task.problem.solver.hessian_substeps = 1;
    }
    if (e.variant.rfind("cvodes", 0) == 0) {
      task.problem.integrator.type = IntegratorType::kCvodes;
      task.problem.integrator.rtol = task.problem.integrator.atol = 1e-8;
    }
    std::vector<double> times;
    Solution s;
    for (int r = 0; r < reps; ++r) {
      s = solve(task.problem);
      times.push_back(s.solve_time_s);
    }
    // The same task with node-only obstacle constraints and no dense check: what the
    // path-safety refinement costs.
    std::vector<double> node_only;
    OcpProblem bare = task.problem;
    bare.path_safety.enabled = false;
    for (int r = 0; r < reps; ++r) node_only.push_back(solve(bare).solve_time_s);
    const CheckReport check = check_solution(task.problem, s);
    // The independent path check of the answer alone (scan_path: the reference re-integration
    // from every node and the 1 kHz obstacle samples), as solve() ends with it.
    std::vector<double> scans;
    for (int r = 0; r < reps; ++r) {
      const auto c0 = std::chrono::steady_clock::now();
      const PathReport rep = scan_path(task.problem, s, task.problem.path_safety.rate);
      scans.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - c0).count());
      if (!rep.ok) break;
    }
    const double t = bench::median(times);
    const double t_bare = bench::median(node_only);
    const auto& so = task.problem.solver;
    const bool switches = so.method == NlpMethod::kSqp && so.hessian == HessianApproximation::kGaussNewton &&
                          so.switch_to_exact_violation > 0.0;
    const char* hess = so.hessian == HessianApproximation::kExact         ? "exact"
                       : switches                                          ? "gn>exact"
                       : so.hessian == HessianApproximation::kGaussNewton ? "gn"
                       : so.hessian == HessianApproximation::kBfgs        ? "bfgs"
                                                                          : "lbfgs";
    const std::string method = std::string(so.method == NlpMethod::kSqp ? "sqp-" : "ipopt-") + hess +
                               (so.hessian_substeps > 0 ? "-" + std::to_string(so.hessian_substeps) : "");
    std::printf("%-17s %-26s %-7s %-12s %10.4f %6d %14.8e %11.2e | %-15s %9.3f %5s %7.1fx  %s\n",
                e.group.c_str(), e.label.c_str(),
                task.problem.integrator.type == IntegratorType::kRk4 ? "rk4" : "cvodes",
                method.c_str(), t,
                s.iterations, s.objective, check.ok ? check.max_continuity_error : -1.0,
                e.published.c_str(), e.published_s,
                e.published_iter < 0 ? "-" : std::to_string(e.published_iter).c_str(),
                e.published_s > 0 ? e.published_s / t : 0.0, is_success(s.status) ? "" : to_string(s.status));
    std::printf("%-17s %-26s path safety: node-only %.4f s, overhead %+.0f %%, check %.2f ms, %d round(s), dense margin %s m, defect %.1e\n",
                "", "", t_bare, 100.0 * (t / t_bare - 1.0), 1e3 * bench::median(scans), s.path.refinement_rounds,
                s.path.obstacles.empty() ? "-" : std::to_string(s.path.min_margin_dense_m).c_str(),
                s.path.max_continuity_defect);
    if (task.problem.free_horizon_index() >= 0)
      std::printf("%-17s %-26s T* = %.6f s\n", "", "", s.horizon);
    std::fflush(stdout);
  }
  return 0;
}
