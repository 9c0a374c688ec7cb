// Every example task solves, and its result passes the independent check: re-integrating each
// node's control from that node with the reference integrator (ARKODE Verner 8(5)6, not the
// solver's) lands on the next node; bounds hold, obstacles are cleared at the nodes, boundary
// conditions are met.
#include <gtest/gtest.h>

#include <cstdio>
#include <functional>
#include <string>

#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

struct Case {
  const char* file;
};

void solve_and_check(const std::string& rel,
                     const std::function<void(OcpProblem&)>& modify = nullptr) {
  const std::string path = std::string(QTRAJ_SOURCE_DIR) + "/examples/" + rel;
  Task task = load_task_file(path);
  if (modify) modify(task.problem);
  const Solution s = solve(task.problem);
  ASSERT_TRUE(is_success(s.status)) << rel << ": " << to_string(s.status) << " " << s.message;
  const CheckReport r = check_solution(task.problem, s);
  ASSERT_TRUE(r.ok) << r.message;
  const bool adaptive = task.problem.integrator.type == IntegratorType::kCvodes;
  std::printf("[ check    ] %-40s %-6s iter %4d  %.3f s  obj %.6e  continuity %.2e (interval %d)"
              "  bounds %.1e  obstacle margin %.3g\n",
              rel.c_str(), adaptive ? "cvodes" : "rk4", s.iterations, s.solve_time_s, s.objective,
              r.max_continuity_error, r.worst_interval, r.max_bound_violation,
              task.problem.obstacles.empty() ? 0.0 : r.min_obstacle_margin);
  EXPECT_LT(r.max_continuity_error, adaptive ? 1e-6 : 1e-4) << rel;
  EXPECT_LT(r.max_bound_violation, 1e-7) << rel;
  EXPECT_LT(r.max_boundary_violation, 1e-7) << rel;
  if (!task.problem.obstacles.empty()) {
    EXPECT_GT(r.min_obstacle_margin, -1e-7) << rel;
  }
  EXPECT_LT(s.constraint_violation, 1e-6) << rel;
  // The trajectory file is complete and consistent with the nodes.
  const nlohmann::json out = trajectory_to_json(task, s);
  ASSERT_EQ(out["nodes"]["x"].size(), static_cast<size_t>(task.problem.intervals + 1));
  ASSERT_GT(out["samples"]["t"].size(), out["nodes"]["t"].size());
  EXPECT_NEAR(out["parameters"]["T"].get<double>(), s.horizon, 1e-12);
  // Each obstacle carries its margins: at the nodes the check's own figure.
  ASSERT_EQ(out["obstacles"].size(), task.problem.obstacles.size());
  double nodes_margin = kInf;
  for (const auto& o : out["obstacles"]) {
    ASSERT_TRUE(o.contains("min_margin_nodes") && o.contains("min_margin_samples")) << rel;
    nodes_margin = std::min(nodes_margin, o["min_margin_nodes"].get<double>());
    EXPECT_LE(o["min_margin_samples"].get<double>(), o["min_margin_nodes"].get<double>() + 1e-12);
    std::printf("[ obstacle ] %-40s margin at the nodes %.3g, on the dense samples %.3g\n", rel.c_str(),
                o["min_margin_nodes"].get<double>(), o["min_margin_samples"].get<double>());
  }
  if (!task.problem.obstacles.empty()) {
    EXPECT_NEAR(nodes_margin, r.min_obstacle_margin, 1e-9) << rel;
  }
}

// Test names from example paths: "paper/pendulum_swing_up.json" -> "pendulum_swing_up".
std::string example_name(const ::testing::TestParamInfo<const char*>& info) {
  std::string n = info.param;
  n = n.substr(n.find('/') + 1);
  return n.substr(0, n.find('.'));
}

}  // namespace

class Example : public ::testing::TestWithParam<const char*> {};

TEST_P(Example, SolvesAndPassesTheIndependentCheck) { solve_and_check(GetParam()); }

// The paper's tasks on the adaptive path (CVODES with sensitivities, Ipopt L-BFGS) as the paper
// solved them (RK45, BFGS): the re-integration check is then below 1e-6.
class PaperAdaptive : public ::testing::TestWithParam<const char*> {};

TEST_P(PaperAdaptive, SolvesWithCvodesAndPassesTheTightCheck) {
  solve_and_check(GetParam(), [](OcpProblem& p) {
    p.integrator.type = IntegratorType::kCvodes;
    p.integrator.rtol = p.integrator.atol = 1e-9;
    p.solver.method = NlpMethod::kIpopt;
    p.solver.hessian = HessianApproximation::kLimitedMemory;
    p.solver.max_iter = 3000;
    if (!p.obstacles.empty()) p.relaxation.enabled = true;
  });
}

INSTANTIATE_TEST_SUITE_P(
    Paper, PaperAdaptive,
    ::testing::Values("paper/quadrotor_horizontal_10m.json", "paper/quadrotor_horizontal_30m.json",
                      "paper/quadrotor_vertical_10m_obstacles.json",
                      "paper/pendulum_stabilization.json",
                      "paper/pendulum_inverted_horizontal_10m.json",
                      "paper/pendulum_swing_up.json", "paper/quadrotor_time_optimal_6m.json"),
    example_name);

// The paper's l1 relaxation: the quasi-static guess goes through both obstacles; relaxed rounds
// with a growing penalty, then an exact round, end with every node outside them.
TEST(ObstacleRelaxation, GuessThroughObstaclesEndsOutside) {
  Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_vertical_10m_obstacles.json");
  OcpProblem& p = task.problem;
  int inside = 0;
  for (int j = 0; j <= p.intervals; ++j)
    for (const auto& o : p.obstacles) {
      const Eigen::Vector3d d = p.guess.x.row(j).head<3>().transpose() - o.center;
      inside += d.dot(o.A * d) < 1.0;
    }
  ASSERT_GT(inside, 0) << "the guess must go through the obstacles for this test to mean anything";
  p.solver.method = NlpMethod::kIpopt;
  p.solver.hessian = HessianApproximation::kLimitedMemory;
  p.solver.max_iter = 3000;
  p.relaxation.enabled = true;
  p.relaxation.max_rounds = 3;
  const Solution s = solve(p);
  ASSERT_TRUE(is_success(s.status)) << s.message;
  EXPECT_NE(s.message.find("relaxed round"), std::string::npos) << s.message;
  EXPECT_EQ(s.max_obstacle_slack, 0.0);  // the final round fixes the slacks at zero
  const CheckReport r = check_solution(p, s);
  ASSERT_TRUE(r.ok);
  EXPECT_GT(r.min_obstacle_margin, -1e-7);
  EXPECT_LT(r.max_continuity_error, 1e-4);
}

INSTANTIATE_TEST_SUITE_P(
    Paper, Example,
    ::testing::Values("paper/quadrotor_horizontal_10m.json", "paper/quadrotor_horizontal_30m.json",
                      "paper/quadrotor_vertical_10m_obstacles.json",
                      "paper/pendulum_stabilization.json",
                      "paper/pendulum_inverted_horizontal_10m.json",
                      "paper/pendulum_swing_up.json", "paper/quadrotor_time_optimal_6m.json",
                      // the open plan of the MPC with gusts (its closed loop: tests/dds/test_paper_mpc.cpp)
                      "paper/quadrotor_mpc_gusts.json"),
    example_name);

INSTANTIATE_TEST_SUITE_P(Reference, Example,
                         ::testing::Values("reference/h10.json", "reference/h30.json",
                                           "reference/v10obs.json", "reference/topt6.json"),
                         example_name);

// qtraj's SQP (Gauss-Newton Hessian, Riccati interior-point QPs) reaches the same optimum as Ipopt
// on the reference formulation, and its result passes the same independent check.
class SqpReference : public ::testing::TestWithParam<const char*> {};

TEST_P(SqpReference, MatchesIpoptAndPassesTheCheck) {
  const std::string path = std::string(QTRAJ_SOURCE_DIR) + "/examples/reference/" + GetParam();
  Task task = load_task_file(path);
  // Ipopt fully converged (exact Hessian; L-BFGS for v10obs, where Ipopt's exact-Hessian run
  // takes 100+ iterations).
  task.problem.solver.method = NlpMethod::kIpopt;
  task.problem.solver.max_iter = 3000;
  task.problem.solver.hessian = std::string(GetParam()) != "v10obs.json"
                                    ? HessianApproximation::kExact
                                    : HessianApproximation::kLimitedMemory;
  const Solution ref = solve(task.problem);
  ASSERT_TRUE(is_success(ref.status)) << ref.message;
  task.problem.solver.method = NlpMethod::kSqp;
  task.problem.solver.hessian = HessianApproximation::kGaussNewton;
  task.problem.solver.max_iter = 500;
  const SolverOptions as_given = task.problem.solver;  // h30 names switch_to_exact_violation
  task.problem.solver.switch_to_exact_violation = 0.0;  // Gauss-Newton to the end
  task.problem.solver.hessian_substeps = 0;
  const Solution s = solve(task.problem);
  ASSERT_TRUE(is_success(s.status)) << to_string(s.status) << " " << s.message;
  std::printf("[ sqp      ] %-12s iter %3d  %.4f s  obj %.10e   ipopt-exact: iter %3d  %.4f s  obj %.10e\n",
              GetParam(), s.iterations, s.solve_time_s, s.objective, ref.iterations, ref.solve_time_s,
              ref.objective);
  // The reference's own stop: Ipopt's L-BFGS on v10obs ends anywhere within about 1e-6 of the
  // optimum, depending on rounding (1.30402714e-3 in the x86-64-v4 build, 1.30402826e-3 in the
  // sanitizers' build), and a feasible answer below it is closer, not wrong. So: at most 1e-6
  // (relative) above the reference, and not far below it (the check asserts feasibility).
  // Then the independent check of the answer.
  auto same_optimum_and_checked = [&](const Solution& a, const char* what) {
    EXPECT_LE(a.objective, ref.objective + 1e-6 * std::abs(ref.objective)) << what;
    EXPECT_GE(a.objective, ref.objective - 1e-5 * std::abs(ref.objective)) << what;
    const CheckReport r = check_solution(task.problem, a);
    ASSERT_TRUE(r.ok) << what << ": " << r.message;
    EXPECT_LT(r.max_continuity_error, 1e-4) << what;
    EXPECT_LT(r.max_bound_violation, 1e-9) << what;
    EXPECT_LT(r.max_boundary_violation, 1e-9) << what;
    if (!task.problem.obstacles.empty()) {
      EXPECT_GT(r.min_obstacle_margin, -1e-7) << what;
    }
  };
  same_optimum_and_checked(s, "gauss-newton");
  // The exact Hessian of one RK4 substep per interval (solver.hessian_substeps 1): the same
  // optimum, checked the same way. On h30, whose small control weight leaves the Gauss-Newton
  // Hessian nearly flat, the constraints' curvature it carries cuts the iterations to at most half.
  task.problem.solver.hessian = HessianApproximation::kExact;
  task.problem.solver.hessian_substeps = 1;
  task.problem.solver.levenberg_marquardt = false;
  const Solution x1 = solve(task.problem);
  ASSERT_TRUE(is_success(x1.status)) << to_string(x1.status) << " " << x1.message;
  EXPECT_NE(x1.message.find("exact Hessian of 1 RK4 substep"), std::string::npos) << x1.message;
  std::printf("[ sqp      ] %-12s exact Hessian of 1 substep: iter %3d  %.4f s  obj %.10e\n", GetParam(),
              x1.iterations, x1.solve_time_s, x1.objective);
  same_optimum_and_checked(x1, "exact Hessian of 1 substep");
  if (std::string(GetParam()) == "h30.json") {
    EXPECT_LE(2 * x1.iterations, s.iterations);
  }
  // Gauss-Newton, then the exact Hessian of 1 substep once Gauss-Newton converges only linearly
  // on a nearly feasible iterate (solver.switch_to_exact_violation 0.1): the same optimum,
  // checked the same way. On h30 (viol 1.5, 0.39, 0.079, 0.033 with Gauss-Newton) it switches at
  // iteration 3 and takes at most a third of Gauss-Newton's iterations; on h10, where
  // Gauss-Newton cuts the violation at least tenfold an iteration, it never switches.
  task.problem.solver = as_given;
  task.problem.solver.switch_to_exact_violation = 0.1;
  task.problem.solver.hessian_substeps = 1;
  const Solution sw = solve(task.problem);
  ASSERT_TRUE(is_success(sw.status)) << to_string(sw.status) << " " << sw.message;
  std::printf("[ sqp      ] %-12s Gauss-Newton, then exact: iter %3d  %.4f s  obj %.10e  (%s)\n", GetParam(),
              sw.iterations, sw.solve_time_s, sw.objective, sw.message.c_str());
  same_optimum_and_checked(sw, "gauss-newton, then exact");
  const bool switched = sw.message.find("exact Hessian of 1 RK4 substep(s) per interval from iteration") !=
                        std::string::npos;
  if (std::string(GetParam()) == "h30.json") {
    EXPECT_TRUE(switched) << sw.message;
    EXPECT_LE(3 * sw.iterations, s.iterations);
  }
  if (std::string(GetParam()) == "h10.json") {
    EXPECT_FALSE(switched) << sw.message;
    EXPECT_EQ(sw.iterations, s.iterations);
    EXPECT_EQ(sw.objective, s.objective);
  }
}

INSTANTIATE_TEST_SUITE_P(Reference, SqpReference,
                         ::testing::Values("h10.json", "h30.json", "v10obs.json", "topt6.json"),
                         example_name);
