// bench_manipulator: solves the aerial manipulator's example tasks (examples/paper/manipulator_*)
// several times and prints the median solve time, iterations, objective, the independent check's
// continuity error and the end-effector errors, beside the paper's figures (Table I: reaching
// 6.74 s / 6 SQP iterations; section V.D: pick and place about 7 minutes / 250 SQP iterations;
// drag and crank: "several minutes", no figure).
//
//   bench_manipulator [--reps N] [--only SUBSTRING] [--method M] [--tol X] [--constr-viol-tol X]
//                     [--max-iter N] [--cvodes]
//
// --method ipopt-lbfgs | ipopt-exact | sqp-gn | sqp-bfgs | sqp-exact, --tol, --constr-viol-tol,
// --max-iter and --cvodes (rtol = atol = 1e-8) override the task files' settings.
//
// Errors are measured on the trajectory file's dense samples (reference integration from each
// node): for a terminal point, the distance to its target at T; for a time window, the end
// effector's distance to its target at the window's centre time; for a point-tracking term, the
// max distance to the reference over the active window.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

struct Entry {
  std::string file;
  std::string label;
  double paper_s;   // < 0: no published figure
  int paper_iter;
};


// "window 0.0123 m, window 0.0045 m" or "tracking max 0.0210 m"
std::string errors(const Task& task, const Solution& s) {
  const nlohmann::json out = trajectory_to_json(task, s);
  if (!out.contains("end_effector")) return "-";
  const auto& ts = out["samples"]["t"];
  const auto& ee = out["end_effector"]["samples"];
  auto at = [&](size_t k) {
    return Eigen::Vector3d(ee[k][0].get<double>(), ee[k][1].get<double>(), ee[k][2].get<double>());
  };
  std::string r;
  char buf[96];
  for (const auto& t : task.problem.terminal_points) {
    std::snprintf(buf, sizeof buf, "%sterminal point at T %.2e m", r.empty() ? "" : ", ",
                  (at(ee.size() - 1) - t.target).norm());
    r += buf;
  }
  for (const auto& w : task.problem.cost.time_windows) {
    const double tc = w.free_index >= 0 ? s.free_parameters[w.free_index] : w.center_time;
    size_t best = 0;
    for (size_t k = 1; k < ts.size(); ++k)
      if (std::abs(ts[k].get<double>() - tc) < std::abs(ts[best].get<double>() - tc)) best = k;
    std::snprintf(buf, sizeof buf, "%s%s@%.2fs %.4f m", r.empty() ? "" : ", ",
                  w.free_index >= 0 ? task.problem.free_parameters[w.free_index].name.c_str() : "t",
                  tc, (at(best) - w.target).norm());
    r += buf;
  }
  for (const auto& c : task.problem.cost.point_tracking) {
    double worst = 0.0;
    for (size_t k = 0; k < ts.size(); ++k) {
      const double t = ts[k].get<double>();
      if (t < c.active_from || t > c.active_to) continue;
      double ref[3], ref_dot[3];
      tracking_reference(c, t, ref, ref_dot);
      worst = std::max(worst, (at(k) - Eigen::Vector3d(ref[0], ref[1], ref[2])).norm());
    }
    std::snprintf(buf, sizeof buf, "%stracking max %.4f m", r.empty() ? "" : ", ", worst);
    r += buf;
  }
  return r.empty() ? "-" : r;
}

struct Overrides {
  std::string method;
  double tol = 0.0;
  double constr_viol_tol = 0.0;
  int max_iter = 0;
  bool cvodes = false;
};

// Takes the override options out of argv (the rest goes to bench::parse_args); false on a bad one.
bool parse_overrides(int& argc, char** argv, Overrides* o) {
  int n = 1;
  for (int i = 1; i < argc; ++i) {
    const bool has = i + 1 < argc;
    if (!std::strcmp(argv[i], "--method") && has) o->method = argv[++i];
    else if (!std::strcmp(argv[i], "--tol") && has) o->tol = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--constr-viol-tol") && has) o->constr_viol_tol = std::atof(argv[++i]);
    else if (!std::strcmp(argv[i], "--max-iter") && has) o->max_iter = std::atoi(argv[++i]);
    else if (!std::strcmp(argv[i], "--cvodes")) o->cvodes = true;
    else argv[n++] = argv[i];
  }
  argc = n;
  static const char* methods[] = {"", "ipopt-lbfgs", "ipopt-exact", "sqp-gn", "sqp-bfgs", "sqp-exact"};
  for (const char* m : methods)
    if (o->method == m) return true;
  std::fprintf(stderr, "bench_manipulator: unknown --method %s\n", o->method.c_str());
  return false;
}

void apply(const Overrides& o, OcpProblem& p) {
  auto& s = p.solver;
  if (!o.method.empty()) {
    s.method = o.method.rfind("sqp", 0) == 0 ? NlpMethod::kSqp : NlpMethod::kIpopt;
    const std::string h = o.method.substr(o.method.find('-') + 1);
    s.hessian = h == "gn"      ? HessianApproximation::kGaussNewton
                : h == "bfgs"  ? HessianApproximation::kBfgs
                : h == "exact" ? HessianApproximation::kExact
                               : HessianApproximation::kLimitedMemory;
  }
  if (o.tol > 0.0) s.tol = o.tol;
  if (o.constr_viol_tol > 0.0) s.constr_viol_tol = o.constr_viol_tol;
  if (o.max_iter > 0) s.max_iter = o.max_iter;
  if (o.cvodes) {
    p.integrator.type = IntegratorType::kCvodes;
    p.integrator.rtol = p.integrator.atol = 1e-8;
  }
}

const char* method_name(const SolverOptions& so) {
  const bool sqp = so.method == NlpMethod::kSqp;
  switch (so.hessian) {
    case HessianApproximation::kExact: return sqp ? "sqp-exact" : "ipopt-exact";
    case HessianApproximation::kGaussNewton: return "sqp-gn";
    case HessianApproximation::kBfgs: return "sqp-bfgs";
    default: return sqp ? "sqp-?" : "ipopt-lbfgs";
  }
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 3;
  std::string only;
  Overrides overrides;
  if (!parse_overrides(argc, argv, &overrides)) return 2;
  if (!bench::parse_args(argc, argv, "bench_manipulator", &reps, &only)) return 2;
  const std::vector<Entry> entries = {
      {"paper/manipulator_reach_5m.json", "reach 5 m", 6.74, 6},
      {"paper/manipulator_pick_place.json", "pick and place", 420.0, 250},
      {"paper/manipulator_drag.json", "drag", -1.0, -1},
      {"paper/manipulator_crank.json", "crank", -1.0, -1},
  };
  std::printf("qtraj bench_manipulator: %d repetitions per task, median wall time of solve()\n", reps);
  std::printf("%-15s %-7s %-11s %9s %6s %13s %11s %-14s | %9s %5s | %s\n", "task", "integ", "method",
              "median_s", "iter", "objective", "continuity", "status", "paper_s", "iter",
              "end-effector errors");
  for (const Entry& e : entries) {
    if (!only.empty() && e.label.find(only) == std::string::npos && e.file.find(only) == std::string::npos)
      continue;
    Task task;
    try {
      task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + e.file);
    } catch (const std::exception& ex) {
      std::printf("%-15s cannot load: %s\n", e.label.c_str(), ex.what());
      continue;
    }
    apply(overrides, task.problem);
    std::vector<double> times;
    Solution s;
    for (int r = 0; r < reps; ++r) {
      s = solve(task.problem);
      times.push_back(s.solve_time_s);
    }
    const CheckReport check = check_solution(task.problem, s);
    char paper_s[32] = "-", paper_it[16] = "-";
    if (e.paper_s > 0) std::snprintf(paper_s, sizeof paper_s, "%.2f", e.paper_s);
    if (e.paper_iter > 0) std::snprintf(paper_it, sizeof paper_it, "%d", e.paper_iter);
    std::printf("%-15s %-7s %-11s %9.3f %6d %13.6e %11.2e %-14s | %9s %5s | %s\n", e.label.c_str(),
                task.problem.integrator.type == IntegratorType::kRk4 ? "rk4" : "cvodes",
                method_name(task.problem.solver),
                bench::median(times), s.iterations, s.objective,
                check.ok ? check.max_continuity_error : -1.0, to_string(s.status), paper_s, paper_it,
                is_success(s.status) ? errors(task, s).c_str() : "-");
    std::fflush(stdout);
  }
  return 0;
}
