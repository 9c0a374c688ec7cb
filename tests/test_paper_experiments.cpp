// The paper's hardest experiments (examples/paper/, issue 8): each example solves from its cold
// guess with status OK and its answer passes the independent check (re-integration by ARKODE,
// bounds, boundary conditions, and the solution's own dense path report: every obstacle's
// margin >= -1e-6 m on the 1 kHz samples), plus what the experiment is about:
//   window        the load (and the vehicle) cross the window's plane between its two edges;
//   pick_place    the load is within 1 cm of the pick (place) point while its mass ramps;
//   time_optimal  T is free and ends well below its initial value, inside its bounds.
//   time_optimal_obstacles  besides, the obstacle-free optimum of the same flight goes through the
//                 obstacles and is faster: the detour is what the obstacles cost.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "solver/model_registry.hpp"
#include "solver/shooting_integrator.hpp"
#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

std::string example_path(const std::string& file) {
  return std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/" + file;
}

struct Solved {
  Task task;
  Solution s;
  nlohmann::json out;  // the trajectory file
};

// Solves an example and asserts what every example must satisfy.
void solve_and_check(const std::string& file, Solved* r) {
  r->task = load_task_file(example_path(file));
  const OcpProblem& p = r->task.problem;
  r->s = solve(p);
  const Solution& s = r->s;
  ASSERT_EQ(s.status, SolveStatus::kOk) << file << ": " << to_string(s.status) << " " << s.message;
  const CheckReport c = check_solution(p, s);
  ASSERT_TRUE(c.ok) << c.message;
  std::printf("[ check    ] %-40s iter %4d  %.3f s  T %.4f  obj %.6e  continuity %.2e  dense margin %.3g m\n",
              file.c_str(), s.iterations, s.solve_time_s, s.horizon, s.objective, c.max_continuity_error,
              p.obstacles.empty() ? 0.0 : s.path.min_margin_dense_m);
  EXPECT_LT(c.max_continuity_error, 1e-4) << file;
  EXPECT_LT(c.max_bound_violation, 1e-7) << file;
  EXPECT_LT(c.max_boundary_violation, 1e-7) << file;
  EXPECT_LT(s.constraint_violation, 1e-6) << file;
  // The solution's own dense verification (solve() made it: path safety is on by default).
  ASSERT_TRUE(s.path.ok) << s.path.message;
  EXPECT_TRUE(s.path.safe) << file;
  if (!p.obstacles.empty()) {
    EXPECT_GT(c.min_obstacle_margin, -1e-7) << file;
    EXPECT_GE(s.path.min_margin_dense_m, -1e-6) << file;
    ASSERT_EQ(s.path.obstacles.size(), p.obstacles.size());
    for (const auto& o : s.path.obstacles) EXPECT_GE(o.min_margin_dense_m, -1e-6) << file;
  }
  r->out = trajectory_to_json(r->task, s);
}

// Position of a point (the vehicle's x y z or a model point) on the trajectory file's samples.
std::vector<Eigen::Vector3d> sampled(const nlohmann::json& out, const std::string& point) {
  std::vector<Eigen::Vector3d> v;
  if (point.empty()) {
    for (const auto& x : out["samples"]["x"]) v.emplace_back(x[0].get<double>(), x[1].get<double>(), x[2].get<double>());
  } else {
    for (const auto& x : out[point]["samples"]) v.emplace_back(x[0].get<double>(), x[1].get<double>(), x[2].get<double>());
  }
  return v;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The window (paper V.C.3): the window's plane is x = the edges' centre x; the opening lies
// between the lower end of the top edge and the upper end of the bottom edge.
class Window : public ::testing::TestWithParam<const char*> {};

TEST_P(Window, LoadAndVehiclePassThroughTheOpening) {
  Solved r;
  ASSERT_NO_FATAL_FAILURE(solve_and_check(GetParam(), &r));
  const OcpProblem& p = r.task.problem;
  // Edges: obstacles named "top edge ..." and "bottom edge ...", axis-aligned, on both the
  // vehicle and the load.
  double plane = 0.0, top = 0.0, bottom = 0.0;
  int on_load = 0;
  for (const auto& o : p.obstacles) {
    const double c = 1.0 / std::sqrt(o.A(2, 2));  // vertical semi-axis
    plane = o.center.x();
    if (o.label.find("top") != std::string::npos) top = o.center.z() - c;
    if (o.label.find("bottom") != std::string::npos) bottom = o.center.z() + c;
    on_load += o.point >= 0;
  }
  ASSERT_EQ(p.obstacles.size(), 4u);
  ASSERT_EQ(on_load, 2);
  ASSERT_GT(top, bottom);
  const std::vector<double> t = r.out["samples"]["t"].get<std::vector<double>>();
  for (const std::string point : {"", "load"}) {
    const std::vector<Eigen::Vector3d> q = sampled(r.out, point);
    ASSERT_EQ(q.size(), t.size());
    // Start before the window, end beyond it; every crossing of the plane inside the opening.
    EXPECT_LT(q.front().x(), plane) << point;
    EXPECT_GT(q.back().x(), plane) << (point.empty() ? "vehicle" : point) << " ends before the window";
    int crossings = 0;
    for (size_t k = 1; k < q.size(); ++k) {
      const double a = q[k - 1].x() - plane, b = q[k].x() - plane;
      if ((a < 0) == (b < 0)) continue;
      const double f = a / (a - b);
      const double z = q[k - 1].z() + f * (q[k].z() - q[k - 1].z());
      ++crossings;
      std::printf("[ window   ] %-40s %-7s crosses x = %.2f at t = %.3f s, z = %.3f (opening %.2f .. %.2f)\n",
                  GetParam(), point.empty() ? "vehicle" : point.c_str(), plane, t[k - 1] + f * (t[k] - t[k - 1]), z,
                  bottom, top);
      EXPECT_GT(z, bottom) << point << " at t = " << t[k];
      EXPECT_LT(z, top) << point << " at t = " << t[k];
    }
    EXPECT_GE(crossings, 1);
  }
  // Figures 5 and 6: with the terminal cost alone the vehicle first backs up to swing the load
  // (back and forth); with the running cost added going back is costly and it swings the load
  // side to side while going forward.
  double x_min = kInf, y_max = 0.0;
  for (const Eigen::Vector3d& q : sampled(r.out, "")) {
    x_min = std::min(x_min, q.x());
    y_max = std::max(y_max, std::abs(q.y()));
  }
  std::printf("[ window   ] %-40s vehicle: smallest x %.2f m, largest |y| %.2f m\n", GetParam(), x_min, y_max);
  if (std::string(GetParam()).find("terminal") != std::string::npos) {
    EXPECT_LT(x_min, -1.0);
  } else {
    EXPECT_GT(x_min, -0.1);
    EXPECT_GT(y_max, 0.5);
  }
}

// The coarse-grid continuation's start (solver.coarse_intervals): the coarse controls on their
// fine intervals, and the fine nodes between two coarse nodes integrated from the left one take
// the coarse interval's own RK4 steps, so the fine grid re-integrates from the coarse solution:
// no defect inside a coarse interval, and at the coarse nodes the coarse solution's own.
TEST(PaperWindowCoarseGrid, FineStartReintegratesTheCoarseSolution) {
  const Task task = load_task_file(example_path("pendulum_window_terminal_cost.json"));
  const OcpProblem& fine = task.problem;
  ASSERT_EQ(fine.solver.coarse_intervals, 20);  // the example uses it
  const int J = fine.intervals, Jc = 20, f = J / Jc;
  const OcpProblem coarse = coarse_grid_problem(fine, Jc);
  ASSERT_EQ(coarse.intervals, Jc);
  EXPECT_EQ(coarse.integrator.substeps, f * fine.integrator.substeps);
  EXPECT_EQ(coarse.solver.coarse_intervals, 0);
  ASSERT_EQ(coarse.guess.x.rows(), Jc + 1);
  EXPECT_EQ(problem_errors(coarse), "");
  // A coarse trajectory that is not a solution: the guess's nodes, controls varying inside their
  // bounds, continuity broken at every node (as an L-BFGS point at the switching tolerance).
  Solution cs;
  cs.x = coarse.guess.x;
  cs.u.resize(Jc, coarse.guess.u.cols());
  for (int i = 0; i < Jc; ++i)
    for (int k = 0; k < cs.u.cols(); ++k) cs.u(i, k) = 40.0 * std::sin(0.7 * i + 1.3 * k);
  cs.free_parameters = coarse.guess.free_parameters;
  cs.model_parameters = coarse.model_parameters;
  cs.horizon = coarse.horizon;
  cs.status = SolveStatus::kOk;
  const Solution s = fine_grid_start(fine, cs);
  ASSERT_EQ(s.x.rows(), J + 1);
  ASSERT_EQ(s.u.rows(), J);
  std::unique_ptr<ShootingIntegrator> fine_integ = make_integrator(fine), coarse_integ = make_integrator(coarse);
  const int nx = static_cast<int>(s.x.cols());
  Eigen::VectorXd xn(nx), xc(nx);
  double c = 0.0, inner = 0.0, at_coarse_nodes = 0.0, coarse_defect = 0.0;
  for (int j = 0; j < J; ++j) {
    EXPECT_EQ((s.u.row(j) - cs.u.row(j / f)).cwiseAbs().maxCoeff(), 0.0) << j;
    const Eigen::VectorXd xj = s.x.row(j).transpose(), uj = s.u.row(j).transpose();
    ASSERT_TRUE(fine_integ->evaluate(j, xj.data(), uj.data(), s.free_parameters.data(), xn.data(), &c));
    const double d = (xn - s.x.row(j + 1).transpose()).cwiseAbs().maxCoeff() / std::max(1.0, xn.cwiseAbs().maxCoeff());
    if ((j + 1) % f != 0) {
      inner = std::max(inner, d);
      continue;
    }
    const int i = j / f;
    EXPECT_EQ((s.x.row(j + 1) - cs.x.row(i + 1)).cwiseAbs().maxCoeff(), 0.0) << "coarse node " << i + 1;
    const Eigen::VectorXd xi = cs.x.row(i).transpose(), ui = cs.u.row(i).transpose();
    ASSERT_TRUE(coarse_integ->evaluate(i, xi.data(), ui.data(), cs.free_parameters.data(), xc.data(), &c));
    // The chain of fine intervals ends where the coarse interval does.
    at_coarse_nodes = std::max(at_coarse_nodes, (xn - xc).cwiseAbs().maxCoeff() / std::max(1.0, xc.cwiseAbs().maxCoeff()));
    coarse_defect = std::max(coarse_defect, (xc - cs.x.row(i + 1).transpose()).cwiseAbs().maxCoeff());
  }
  std::printf("[ coarse   ] fine defect inside coarse intervals %.2e, fine vs coarse end of interval %.2e "
              "(coarse defect %.2e)\n", inner, at_coarse_nodes, coarse_defect);
  EXPECT_LT(inner, 1e-12);
  EXPECT_LT(at_coarse_nodes, 1e-10);
  EXPECT_GT(coarse_defect, 1e-3);  // the test's trajectory is far from continuous: the check has teeth
}

// The window task with the option, as solve() runs it, against the same task on its own grid:
// both OK and safe (the Window tests above check the shape); the figures are printed.
TEST(PaperWindowCoarseGrid, TerminalTaskWithAndWithoutTheCoarseGrid) {
  Task task = load_task_file(example_path("pendulum_window_terminal_cost.json"));
  ASSERT_EQ(task.problem.solver.coarse_intervals, 20);
  const Solution with = solve(task.problem);
  EXPECT_EQ(with.status, SolveStatus::kOk) << with.message;
  EXPECT_NE(with.message.find("on 20 intervals"), std::string::npos) << with.message;
  EXPECT_TRUE(with.path.ok && with.path.safe);
  EXPECT_TRUE(check_solution(task.problem, with).ok);
  task.problem.solver.coarse_intervals = 0;
  const Solution without = solve(task.problem);
  // On the task's own grid the window is chaotic in its rounding (L-BFGS, then refinement
  // rounds): OK with the portable SSE2 code, UNSAFE_PATH with AVX2 + FMA, which is why the example
  // sets the coarse grid. Either way the answer is honest: OK only on a safe path, else
  // UNSAFE_PATH saying which obstacle is entered where.
  if (without.status == SolveStatus::kOk) {
    EXPECT_TRUE(without.path.ok && without.path.safe);
    EXPECT_TRUE(check_solution(task.problem, without).ok);
  } else {
    EXPECT_EQ(without.status, SolveStatus::kUnsafePath) << without.message;
    EXPECT_FALSE(without.path.safe);
    EXPECT_NE(without.message.find("entered by"), std::string::npos) << without.message;
  }
  EXPECT_EQ(without.message.find("on 20 intervals"), std::string::npos) << without.message;
  std::printf("[ coarse   ] with coarse_intervals 20: %d iterations, %.3f s, objective %.6f, dense margin %.4f m\n"
              "[ coarse   ] on the task's grid only:  %d iterations, %.3f s, objective %.6f, dense margin %.4f m\n",
              with.iterations, with.solve_time_s, with.objective, with.path.min_margin_dense_m, without.iterations,
              without.solve_time_s, without.objective, without.path.min_margin_dense_m);
}

INSTANTIATE_TEST_SUITE_P(Paper, Window,
                         ::testing::Values("pendulum_window_terminal_cost.json",
                                           "pendulum_window_running_cost.json"),
                         [](const ::testing::TestParamInfo<const char*>& i) {
                           std::string n = i.param;
                           return n.substr(0, n.find('.'));
                         });

// ---------------------------------------------------------------------------------------------
// Pick and place with the grasp model (paper V.D).
TEST(PendulumPickPlace, LoadWithinOneCentimetreWhileItsMassRamps) {
  Solved r;
  ASSERT_NO_FATAL_FAILURE(solve_and_check("pendulum_pick_place.json", &r));
  const OcpProblem& p = r.task.problem;
  const nlohmann::json& mpar = r.out["model_parameters"];
  const double mp = mpar["m_p"].get<double>(), mo = mpar["m_object"].get<double>();
  const double tg = mpar["t_grasp"].get<double>(), tr = mpar["t_release"].get<double>();
  const double ramp = mpar["ramp"].get<double>();
  // The paper's trapezoid: 0.05 -> 0.6 -> 0.05 kg, slopes one interval wide, 60 nodes over 8 s.
  EXPECT_EQ(p.intervals, 60);
  EXPECT_DOUBLE_EQ(p.horizon, 8.0);
  EXPECT_DOUBLE_EQ(mp, 0.05);
  EXPECT_DOUBLE_EQ(mp + mo, 0.6);
  EXPECT_NEAR(ramp, p.horizon / p.intervals, 1e-12);
  ASSERT_EQ(p.cost.time_windows.size(), 2u);
  const std::vector<double> t = r.out["samples"]["t"].get<std::vector<double>>();
  const std::vector<Eigen::Vector3d> load = sampled(r.out, "load");
  const double starts[2] = {tg, tr};
  for (int w = 0; w < 2; ++w) {
    const Eigen::Vector3d target = p.cost.time_windows[w].target;
    double worst = 0.0;
    int n = 0;
    for (size_t k = 0; k < t.size(); ++k)
      if (t[k] >= starts[w] - 1e-9 && t[k] <= starts[w] + ramp + 1e-9) {
        worst = std::max(worst, (load[k] - target).norm());
        ++n;
      }
    std::printf("[ pick     ] %s: load within %.2f mm of (%.2f, %.2f, %.2f) over [%.3f, %.3f] s (%d samples)\n",
                w == 0 ? "pick " : "place", 1e3 * worst, target.x(), target.y(), target.z(), starts[w],
                starts[w] + ramp, n);
    EXPECT_GE(n, 10);
    EXPECT_LE(worst, 0.01) << (w == 0 ? "pick" : "place");
  }
}

// ---------------------------------------------------------------------------------------------
// Time-optimal flights (Table I tasks with T free).
class TimeOptimal : public ::testing::TestWithParam<const char*> {};

TEST_P(TimeOptimal, FreeHorizonShrinksAndPassesTheCheck) {
  Solved r;
  ASSERT_NO_FATAL_FAILURE(solve_and_check(GetParam(), &r));
  const OcpProblem& p = r.task.problem;
  ASSERT_EQ(p.free_horizon_index(), 0);
  const FreeParameter& T = p.free_parameters[0];
  EXPECT_GT(p.cost.time_weight, 0.0);
  // T ends well below its start and strictly inside its bounds (the bound is not what stops it).
  EXPECT_LT(r.s.horizon, 0.9 * p.horizon) << GetParam();
  EXPECT_GT(r.s.horizon, T.lower + 1e-3) << GetParam();
  EXPECT_LT(r.s.horizon, T.upper - 1e-3) << GetParam();
  EXPECT_NEAR(r.out["parameters"]["T"].get<double>(), r.s.horizon, 1e-12);
}

INSTANTIATE_TEST_SUITE_P(Paper, TimeOptimal,
                         ::testing::Values("pendulum_time_optimal_swing_up.json",
                                           "pendulum_time_optimal_inverted_10m.json",
                                           "pendulum_time_optimal_stabilization.json",
                                           "manipulator_time_optimal_reach_5m.json"),
                         [](const ::testing::TestParamInfo<const char*>& i) {
                           std::string n = i.param;
                           return n.substr(0, n.find('.'));
                         });

// The Gauss-Newton SQP on the pendulum's time-optimal swing-up, from the same cold guess: the
// cost T is linear and Gauss-Newton gives it no curvature, so before the QP bounded the step in T
// (a trust region of 30 % inside the QP) its steps in T were unbounded in effect and the QP
// failed in the 6th iteration. Now it converges, and to a swing-up no slower than Ipopt's (the
// example's method) within 2 %.
TEST(TimeOptimalSqp, PendulumSwingUpConvergesWithGaussNewton) {
  const Task task = load_task_file(example_path("pendulum_time_optimal_swing_up.json"));
  const Solution ipopt = solve(task.problem);
  ASSERT_EQ(ipopt.status, SolveStatus::kOk) << ipopt.message;
  OcpProblem p = task.problem;
  p.solver.method = NlpMethod::kSqp;
  p.solver.hessian = HessianApproximation::kGaussNewton;
  p.solver.max_iter = 300;
  const Solution s = solve(p);
  ASSERT_EQ(s.status, SolveStatus::kOk) << to_string(s.status) << " " << s.message;
  const CheckReport c = check_solution(p, s);
  ASSERT_TRUE(c.ok) << c.message;
  EXPECT_LT(c.max_continuity_error, 1e-4);
  EXPECT_TRUE(s.path.safe);
  std::printf("[ topt-sqp ] pendulum swing-up: sqp-gn T %.4f s in %d iterations (%.3f s); ipopt T %.4f s "
              "in %d (%.3f s)\n", s.horizon, s.iterations, s.solve_time_s, ipopt.horizon, ipopt.iterations,
              ipopt.solve_time_s);
  EXPECT_LT(s.horizon, 0.9 * task.problem.horizon);
  EXPECT_LE(s.horizon, 1.02 * ipopt.horizon);
}

// The Levenberg-Marquardt damping of the Gauss-Newton SQP (solver/sqp_solver.cpp): the vertical
// 10 m flight past the obstacles (its example names sqp gauss-newton) has only a small control
// weight (R = 2e-6 on the diagonal, no state cost), so the undamped Gauss-Newton QP's step is
// long along the flat directions and the line search cut it for 57 iterations; damped (floor
// half the largest R entry, raised on a cut step, lowered on a full one) it converges in 26.
// The bound 40 lies well below the undamped count; the answer passes the independent check.
TEST(GaussNewtonSqp, DampingConvergesOnTheVerticalFlightPastObstacles) {
  Solved r;
  ASSERT_NO_FATAL_FAILURE(solve_and_check("quadrotor_vertical_10m_obstacles.json", &r));
  ASSERT_EQ(r.task.problem.solver.method, NlpMethod::kSqp);
  ASSERT_EQ(r.task.problem.solver.hessian, HessianApproximation::kGaussNewton);
  ASSERT_TRUE(r.task.problem.solver.levenberg_marquardt);  // the example's solver.damping
  OcpProblem undamped = r.task.problem;
  undamped.solver.levenberg_marquardt = false;
  const Solution u = solve(undamped);
  ASSERT_EQ(u.status, SolveStatus::kOk) << u.message;
  std::printf("[ sqp-lm   ] vertical 10 m past obstacles: %d SQP iterations damped, %d undamped; objectives "
              "%.9e, %.9e\n", r.s.iterations, u.iterations, r.s.objective, u.objective);
  EXPECT_LE(r.s.iterations, 40);
  EXPECT_LT(r.s.iterations, u.iterations);
  EXPECT_NEAR(r.s.objective, u.objective, 1e-6 * std::abs(u.objective));  // the same optimum
  ASSERT_GE(r.task.problem.obstacles.size(), 1u);
}

// ---------------------------------------------------------------------------------------------
// Time-optimal flight through obstacles (paper V.C.1; video only in the paper): the V.B.1 6 m
// displacement with spheres on the straight line. Reference: the same task without obstacles.
TEST(TimeOptimalObstacles, DetourAroundTheSpheresIsSafeAndCostsTime) {
  Solved r;
  ASSERT_NO_FATAL_FAILURE(solve_and_check("quadrotor_time_optimal_obstacles.json", &r));
  const OcpProblem& p = r.task.problem;
  ASSERT_EQ(p.free_horizon_index(), 0);
  ASSERT_GE(p.obstacles.size(), 1u);
  const FreeParameter& T = p.free_parameters[0];
  EXPECT_LT(r.s.horizon, 0.9 * p.horizon);
  EXPECT_GT(r.s.horizon, T.lower + 1e-3);
  EXPECT_LT(r.s.horizon, T.upper - 1e-3);
  OcpProblem free = p;
  free.obstacles.clear();
  free.obstacle_margins.resize(0, 0);
  const Solution f = solve(free);
  ASSERT_EQ(f.status, SolveStatus::kOk) << f.message;
  // The obstacles matter: the obstacle-free optimum's dense path enters them.
  const PathReport through = scan_path(p, f);
  ASSERT_TRUE(through.ok) << through.message;
  std::printf("[ topt-obs ] T %.4f s past the obstacles (%d refinement rounds, dense margin %.3g m); "
              "T %.4f s without them, whose path is %.3g m deep in them\n",
              r.s.horizon, r.s.path.refinement_rounds, r.s.path.min_margin_dense_m, f.horizon,
              -through.min_margin_dense_m);
  EXPECT_LT(through.min_margin_dense_m, -0.05);
  // ...and the detour costs time.
  EXPECT_GT(r.s.horizon, f.horizon + 1e-3);
}
