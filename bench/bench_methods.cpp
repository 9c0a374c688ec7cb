// bench_methods: every NLP method on every example and test task, to choose the default method
// (docs/task-format.md, "solver"). Per task and method: status, iterations, wall time of solve()
// (median of --reps). A method "solves" a task when the status is a success (OK, or ACCEPTABLE:
// the line search found no decrease left at a feasible point).
//
//   bench_methods [--reps N] [--only SUBSTRING] [--methods a,b,...]
//
// Tasks: examples/paper/*.json, examples/reference/*.json, tests/dds/tasks/*.json (but slow.json,
// which is built never to converge), tests/tasks/*.json. Each is run as written but for the
// method (the task's tolerances and max_iter; 3000 iterations when it names none), with a wall
// budget of 120 s per solve. Methods: sqp-gn, sqp-bfgs, ipopt-lbfgs, ipopt-exact (rk4 only).
// The last lines: per method, the tasks solved and the sum of the median times over the tasks
// that every method solved.
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"

using namespace qtraj;

int main(int argc, char** argv) {
  int reps = 1;
  std::string only, pick;
  std::vector<char*> args = bench::take_option(argc, argv, "--methods", &pick);
  if (!bench::parse_args(static_cast<int>(args.size()), args.data(), "bench_methods", &reps, &only)) return 2;
  const std::string root = QTRAJ_SOURCE_DIR;
  std::vector<std::string> files;
  for (const char* dir : {"examples/paper", "examples/reference", "tests/dds/tasks", "tests/tasks"}) {
    std::vector<std::string> here;
    for (const auto& e : std::filesystem::directory_iterator(root + "/" + dir))
      if (e.path().extension() == ".json" && e.path().filename() != "slow.json")
        here.push_back(std::string(dir) + "/" + e.path().filename().string());
    std::sort(here.begin(), here.end());
    files.insert(files.end(), here.begin(), here.end());
  }
  struct Method {
    const char* name;
    NlpMethod method;
    HessianApproximation hessian;
  };
  std::vector<Method> methods;
  for (const Method& m : std::vector<Method>{
           {"sqp-gn", NlpMethod::kSqp, HessianApproximation::kGaussNewton},
           {"sqp-bfgs", NlpMethod::kSqp, HessianApproximation::kBfgs},
           {"ipopt-lbfgs", NlpMethod::kIpopt, HessianApproximation::kLimitedMemory},
           {"ipopt-exact", NlpMethod::kIpopt, HessianApproximation::kExact}})
    if (pick.empty() || ("," + pick + ",").find("," + std::string(m.name) + ",") != std::string::npos)
      methods.push_back(m);
  std::printf("qtraj bench_methods: %d repetition(s), median wall time of solve() per task and method\n", reps);
  std::printf("%-46s", "task");
  for (const Method& m : methods) std::printf(" | %-28s", m.name);
  std::printf("\n");
  std::map<std::string, int> solved;
  std::map<std::string, double> total;
  std::vector<std::map<std::string, double>> times;
  std::vector<std::map<std::string, bool>> ok;
  for (const std::string& f : files) {
    if (!only.empty() && f.find(only) == std::string::npos) continue;
    Task task;
    try {
      task = load_task_file(root + "/" + f);
    } catch (const std::exception& e) {
      std::printf("%-46s cannot load: %s\n", f.c_str(), e.what());
      continue;
    }
    std::printf("%-46s", f.c_str());
    std::map<std::string, double> t_of;
    std::map<std::string, bool> ok_of;
    for (const Method& m : methods) {
      OcpProblem p = task.problem;
      p.solver.method = m.method;
      p.solver.hessian = m.hessian;
      p.solver.switch_to_exact_violation = 0.0;  // each column that method alone
      p.solver.hessian_substeps = 0;
      p.solver.max_wall_time = 120.0;
      if (m.hessian == HessianApproximation::kExact && p.integrator.type != IntegratorType::kRk4) {
        std::printf(" | %-28s", "- (exact needs rk4)");
        continue;
      }
      std::vector<double> ts;
      Solution s;
      for (int r = 0; r < reps; ++r) {
        s = solve(p);
        ts.push_back(s.solve_time_s);
      }
      const double t = bench::median(ts);
      char cell[64];
      std::snprintf(cell, sizeof cell, "%s %d it %.4f s", s.status == SolveStatus::kOk ? "OK" : to_string(s.status),
                    s.iterations, t);
      std::printf(" | %-28s", cell);
      std::fflush(stdout);
      if (!is_success(s.status) || std::getenv("QTRAJ_BENCH_MESSAGES"))
        std::fprintf(stderr, "%s %s: %s: %s\n", f.c_str(), m.name, to_string(s.status), s.message.c_str());
      t_of[m.name] = t;
      ok_of[m.name] = is_success(s.status);
      if (ok_of[m.name]) ++solved[m.name];
    }
    std::printf("\n");
    times.push_back(t_of);
    ok.push_back(ok_of);
  }
  std::printf("%-46s", "solved (OK or ACCEPTABLE)");
  for (const Method& m : methods) std::printf(" | %-28d", solved[m.name]);
  std::printf("\n");
  for (size_t k = 0; k < times.size(); ++k) {
    bool all = true;
    for (const Method& m : methods)
      if (m.hessian != HessianApproximation::kExact && !ok[k][m.name]) all = false;
    if (!all) continue;
    for (const Method& m : methods) total[m.name] += times[k].count(m.name) ? times[k][m.name] : 0.0;
  }
  std::printf("%-46s", "sum of times, tasks all solve but exact (s)");
  for (const Method& m : methods) std::printf(" | %-28.4f", total[m.name]);
  std::printf("\n");
  return 0;
}
