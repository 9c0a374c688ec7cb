// The task format: a valid task maps to the expected OcpProblem, every kind of bad input is a
// TaskError naming its field, and a trajectory file reads back as an initial guess.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "models/aerial_manipulator.hpp"
#include "solver/model_registry.hpp"
#include "task/task.hpp"
#include "solver/solve.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;

json minimal() { return json::parse(R"({"model": "quadrotor", "horizon": {"T": 8.0, "intervals": 20}})"); }

json with(json base, const json& patch) {
  base.merge_patch(patch);
  return base;
}

// Parses j and returns the TaskError's field ("" when it parsed).
std::string error_field(const json& j, std::string* message = nullptr) {
  try {
    parse_task(j, ".");
  } catch (const TaskError& e) {
    if (message) *message = e.what();
    return e.field;
  }
  return "";
}

std::string text_error_field(const std::string& text) {
  try {
    parse_task_text(text, ".");
  } catch (const TaskError& e) {
    return e.field;
  }
  return "";
}

class TempDir {
 public:
  TempDir() {
    path_ = std::filesystem::temp_directory_path() /
            ("qtraj_task_test_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
             "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(path_);
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  std::string dir() const { return path_.string(); }

 private:
  std::filesystem::path path_;
};

Eigen::VectorXd hover(const Task& t) {
  Eigen::VectorXd x(t.model->nx);
  t.model->hover_state(t.problem.model_parameters.data(), x.data());
  return x;
}

TEST(TaskFormat, MinimalTaskHasDefaults) {
  const Task t = parse_task(minimal(), ".");
  const OcpProblem& p = t.problem;
  ASSERT_NE(t.model, nullptr);
  EXPECT_EQ(t.name, "task");
  EXPECT_EQ(p.model, "quadrotor");
  EXPECT_EQ(p.intervals, 20);
  EXPECT_DOUBLE_EQ(p.horizon, 8.0);
  EXPECT_TRUE(p.free_parameters.empty());
  EXPECT_EQ(p.integrator.type, IntegratorType::kRk4);
  EXPECT_EQ(p.integrator.substeps, 4);
  const Eigen::VectorXd h = hover(t);
  EXPECT_NEAR(h[12], std::sqrt(0.9 * 9.81 / (4 * 6.6e-5)), 1e-9);
  EXPECT_EQ(p.initial_lower, h);
  EXPECT_EQ(p.initial_upper, h);
  EXPECT_TRUE((p.terminal_lower.array() == -kInf).all());
  EXPECT_TRUE((p.terminal_upper.array() == kInf).all());
  EXPECT_TRUE((p.state_lower.array() == -kInf).all());
  EXPECT_TRUE((p.control_upper.array() == kInf).all());
  EXPECT_EQ(p.cost.state_weights.size(), 16);
  EXPECT_EQ(p.cost.control_weights.size(), 4);
  EXPECT_TRUE(p.cost.control_weights.isZero());
  EXPECT_EQ(p.guess.x.rows(), 21);
  EXPECT_EQ(p.guess.x.cols(), 16);
  EXPECT_EQ(p.guess.u.rows(), 20);
  EXPECT_TRUE(p.guess.u.isZero());
  for (int j = 0; j <= 20; ++j) EXPECT_EQ(p.guess.x.row(j), h.transpose());
  EXPECT_DOUBLE_EQ(p.sample_rate, 100.0);
}

const char* kFullTask = R"({
  "name": "quadrotor_horizontal_10m",
  "description": "paper IV.B",
  "model": "quadrotor",
  "model_parameters": {"m": 1.0},
  "horizon": {"T": {"initial": 3.0, "bounds": [0.5, 20]}, "intervals": 10},
  "initial_state": {"values": {"roll": 0.1}},
  "terminal_state": {"position": [10, 0, 2]},
  "bounds": {"state": {"roll": [-1.5, 1.5]}, "control": {"dV1": [-314, 314]},
             "groups": [{"names": ["V1", "V2", "V3", "V4"], "range": [50, 300]},
                        {"names": ["dV2", "dV3", "dV4"], "range": [-314, null]}]},
  "cost": {"control": {"weights": 1e-6},
           "state": {"weights": {"x": 1e-3, "V1": 2}, "reference": {"x": 10}},
           "terminal": {"weights": [0.1, 0.1, 0.1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]},
           "time": 1.0},
  "obstacles": [{"center": [5, 0, 1], "radius": 2}, {"center": [1, 2, 3], "semi_axes": [1, 2, 4]},
                {"center": [0, 0, 0], "A": [[2, 0.5, 0], [0.5, 1, 0], [0, 0, 1]]}],
  "obstacle_relaxation": {"penalty": 5},
  "integrator": {"type": "cvodes", "rtol": 1e-9},
  "solver": {"tol": 1e-10, "max_iter": 100, "print_level": 5, "mu_strategy": "monotone"},
  "output": {"sample_rate": 50},
  "initial_guess": {"overrides": [{"nodes": [8, 9], "state": {"roll": 3.0}},
                                  {"nodes": "all", "control": {"dV1": 1000}}]}
})";

TEST(TaskFormat, FullTaskMapsToOcpProblem) {
  const Task t = parse_task_text(kFullTask, ".");
  const OcpProblem& p = t.problem;
  EXPECT_EQ(t.name, "quadrotor_horizontal_10m");
  EXPECT_DOUBLE_EQ(p.model_parameters[0], 1.0);
  EXPECT_EQ(p.intervals, 10);
  ASSERT_EQ(p.free_parameters.size(), 1u);
  EXPECT_EQ(p.free_parameters[0].name, "T");
  EXPECT_EQ(p.free_parameters[0].model_index, FreeParameter::kHorizon);
  EXPECT_EQ(p.free_horizon_index(), 0);
  EXPECT_DOUBLE_EQ(p.free_parameters[0].initial, 3.0);
  EXPECT_DOUBLE_EQ(p.free_parameters[0].lower, 0.5);
  EXPECT_DOUBLE_EQ(p.free_parameters[0].upper, 20.0);
  EXPECT_DOUBLE_EQ(p.horizon, 3.0);

  const Eigen::VectorXd h = hover(t);
  EXPECT_NEAR(h[12], std::sqrt(1.0 * 9.81 / (4 * 6.6e-5)), 1e-9);
  Eigen::VectorXd x0 = h;
  x0[3] = 0.1;
  EXPECT_EQ(p.initial_lower, x0);
  EXPECT_EQ(p.initial_upper, x0);
  Eigen::VectorXd xT = h;
  xT.head<3>() << 10, 0, 2;
  EXPECT_EQ(p.terminal_lower, xT);
  EXPECT_EQ(p.terminal_upper, xT);

  EXPECT_EQ(p.state_lower[3], -1.5);
  EXPECT_EQ(p.state_upper[3], 1.5);
  for (int i = 12; i < 16; ++i) {
    EXPECT_EQ(p.state_lower[i], 50);
    EXPECT_EQ(p.state_upper[i], 300);
  }
  EXPECT_EQ(p.state_lower[0], -kInf);
  EXPECT_EQ(p.control_lower[0], -314);
  EXPECT_EQ(p.control_upper[0], 314);
  EXPECT_EQ(p.control_lower[3], -314);
  EXPECT_EQ(p.control_upper[3], kInf);

  EXPECT_TRUE(p.cost.control_weights.isApproxToConstant(1e-6));
  EXPECT_TRUE(p.cost.control_sum_weights.isZero());
  Eigen::VectorXd sw = Eigen::VectorXd::Zero(16);
  sw[0] = 1e-3;
  sw[12] = 2;
  EXPECT_EQ(p.cost.state_weights, sw);
  EXPECT_EQ(p.cost.state_reference[0], 10);
  EXPECT_EQ(p.cost.state_reference.tail<15>(), Eigen::VectorXd::Zero(15));
  EXPECT_EQ(p.cost.terminal_weights.head<3>(), Eigen::Vector3d::Constant(0.1));
  EXPECT_DOUBLE_EQ(p.cost.time_weight, 1.0);

  ASSERT_EQ(p.obstacles.size(), 3u);
  EXPECT_TRUE(p.obstacles[0].A.isApprox(Eigen::Matrix3d::Identity() / 4));
  EXPECT_DOUBLE_EQ(p.obstacles[1].A(2, 2), 1.0 / 16);
  EXPECT_DOUBLE_EQ(p.obstacles[2].A(0, 1), 0.5);
  EXPECT_EQ(p.obstacles[1].center, Eigen::Vector3d(1, 2, 3));
  EXPECT_TRUE(p.relaxation.enabled);
  EXPECT_DOUBLE_EQ(p.relaxation.penalty, 5);

  EXPECT_EQ(p.integrator.type, IntegratorType::kCvodes);
  EXPECT_DOUBLE_EQ(p.integrator.rtol, 1e-9);
  EXPECT_DOUBLE_EQ(p.solver.tol, 1e-10);
  EXPECT_EQ(p.solver.max_iter, 100);
  EXPECT_EQ(p.solver.print_level, 5);
  EXPECT_EQ(p.solver.mu_strategy, "monotone");
  EXPECT_DOUBLE_EQ(p.sample_rate, 50);

  // Quasi-static guess: x, y, z interpolated, overrides applied, then clamped into the bounds.
  const auto& g = p.guess;
  EXPECT_EQ(g.x(0, 3), 0.1);             // node 0 clamped to the fixed initial state
  EXPECT_DOUBLE_EQ(g.x(5, 0), 5.0);
  EXPECT_DOUBLE_EQ(g.x(5, 2), 1.0);
  EXPECT_EQ(g.x(5, 12), h[12]);
  EXPECT_EQ(g.x(8, 3), 1.5);             // override 3.0 clamped to bounds.state.roll
  EXPECT_EQ(g.x(7, 3), 0.1);             // not interpolated: keeps the initial state's value
  EXPECT_EQ(g.x(10, 0), 10.0);
  EXPECT_EQ(g.u(0, 0), 314.0);           // override 1000 clamped to bounds.control.dV1
  EXPECT_EQ(g.u(0, 1), 0.0);
  ASSERT_EQ(g.free_parameters.size(), 1);
  EXPECT_EQ(g.free_parameters[0], 3.0);
}

TEST(TaskFormat, ListedTerminalAndRanges) {
  const Task t = parse_task(
      with(minimal(), json::parse(R"({"terminal_state": {"constrain": "listed", "base": "zero",
           "values": {"z": [1, 2], "vz": 0}}, "initial_state": {"constrain": "listed", "position": [0, 0, 5]}})")),
      ".");
  const OcpProblem& p = t.problem;
  EXPECT_EQ(p.terminal_lower[2], 1);
  EXPECT_EQ(p.terminal_upper[2], 2);
  EXPECT_EQ(p.terminal_lower[8], 0);
  EXPECT_EQ(p.terminal_upper[8], 0);
  EXPECT_EQ(p.terminal_lower[0], -kInf);
  EXPECT_EQ(p.initial_lower[2], 5);
  EXPECT_EQ(p.initial_lower[3], -kInf);
  // z goes from 5 to the terminal range's value (zero base clamped into [1, 2]); x stays at 0.
  EXPECT_DOUBLE_EQ(p.guess.x(20, 2), 1.0);
  EXPECT_DOUBLE_EQ(p.guess.x(10, 2), 3.0);
  EXPECT_DOUBLE_EQ(p.guess.x(20, 0), 0.0);
}

TEST(TaskFormat, CostOnlyFreeParameterForTimeWindow) {
  const Task t = parse_task(json::parse(R"({
    "model": "quadrotor_pendulum_grasp", "horizon": {"T": 8, "intervals": 20},
    "free_parameters": {"t_grasp": {"initial": 2.0, "bounds": [1.0, 3.0]},
                        "t_pick": {"initial": 2.5, "bounds": [1.0, 4.0]}},
    "cost": {"time_windows": [{"point": "load", "target": [1, 0, 0], "position_weight": 10,
                               "velocity_weight": [1, 1, 2], "rho": 2, "time": "t_pick"},
                              {"point": "load", "target": [2, 0, 0], "time": 6.0}]}})"),
                            ".");
  const OcpProblem& p = t.problem;
  ASSERT_EQ(p.free_parameters.size(), 2u);  // in name order
  EXPECT_EQ(p.free_parameters[0].name, "t_grasp");
  EXPECT_EQ(p.free_parameters[0].model_index, 14);
  EXPECT_EQ(p.free_parameters[1].name, "t_pick");
  EXPECT_EQ(p.free_parameters[1].model_index, FreeParameter::kCostOnly);
  EXPECT_EQ(p.free_horizon_index(), -1);
  ASSERT_EQ(p.cost.time_windows.size(), 2u);
  EXPECT_EQ(p.cost.time_windows[0].free_index, 1);
  EXPECT_EQ(p.cost.time_windows[0].point, 0);
  EXPECT_EQ(p.cost.time_windows[0].position_weights, Eigen::Vector3d::Constant(10));
  EXPECT_EQ(p.cost.time_windows[0].velocity_weights, Eigen::Vector3d(1, 1, 2));
  EXPECT_EQ(p.cost.time_windows[1].free_index, -1);
  EXPECT_EQ(p.cost.time_windows[1].center_time, 6.0);
  EXPECT_EQ(p.model_parameters[14], 2.0);
}

// --- bad input: one test per kind, each asserting the field -----------------------------

TEST(TaskFormatErrors, NotAnObjectOrNotJson) {
  EXPECT_EQ(error_field(json::array({1, 2})), "<task>");
  EXPECT_EQ(text_error_field("{\"model\": "), "<json>");
  EXPECT_EQ(text_error_field(R"({"model": "quadrotor", "model": "quadrotor"})"), "<json>");
}

TEST(TaskFormatErrors, UnknownModel) {
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), {{"model", "hexacopter"}}), &msg), "model");
  EXPECT_NE(msg.find("quadrotor_pendulum"), std::string::npos) << msg;  // lists the known models
  EXPECT_EQ(error_field(json::parse(R"({"horizon": {"T": 8}})")), "model");
}

TEST(TaskFormatErrors, UnknownKeys) {
  EXPECT_EQ(error_field(with(minimal(), {{"horizn", 3}})), "horizn");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"steps": 3}})"))), "horizon.steps");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"state": {"weight": 1}}})"))),
            "cost.state.weight");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"obstacles": [{"center": [0,0,0], "radius": 1, "r": 2}]})"))),
            "obstacles[0].r");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"integrator": {"type": "cvodes", "substeps": 2}})"))),
            "integrator.substeps");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"model_parameters": {"mass": 2}})"))),
            "model_parameters.mass");
}

TEST(TaskFormatErrors, WrongVectorLength) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"control": {"weights": [1, 2, 3]}}})"))),
            "cost.control.weights");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_state": {"position": [0, 0]}})"))),
            "initial_state.position");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"obstacles": [{"center": [0,0,0], "A": [[1,0],[0,1]]}]})"))),
            "obstacles[0].A");
}

TEST(TaskFormatErrors, NonFiniteHugeAndNonNumbers) {
  EXPECT_EQ(text_error_field(R"({"model": "quadrotor", "horizon": {"T": 1e999}})"), "<json>");
  EXPECT_EQ(error_field(with(minimal(), {{"horizon", {{"T", std::numeric_limits<double>::infinity()}}}})),
            "horizon.T");
  EXPECT_EQ(error_field(with(minimal(), {{"horizon", {{"T", std::nan("")}}}})), "horizon.T");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"T": 1e300}})"))), "horizon.T");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"T": "8"}})"))), "horizon.T");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"bounds": {"state": {"x": [-1e200, 1]}}})"))),
            "bounds.state.x[0]");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"model_parameters": {"m": true}})"))),
            "model_parameters.m");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_state": {"values": {"x": "zero"}}})"))),
            "initial_state.values.x");
}

// (intervals + 1) x obstacles is bounded (2e5): past it a task is refused before any allocation
// in the solver, at the limit it parses.
TEST(TaskFormatErrors, TooManyObstacleRowsAreRefused) {
  auto with_obstacles = [](int intervals, int n) {
    json obs = json::array();
    for (int k = 0; k < n; ++k) obs.push_back({{"center", {100.0 + k, 0, 0}}, {"radius", 0.5}});
    return with(minimal(), {{"horizon", {{"T", 8.0}, {"intervals", intervals}}}, {"obstacles", obs}});
  };
  std::string msg;
  EXPECT_EQ(error_field(with_obstacles(500, 400), &msg), "obstacles");
  EXPECT_NE(msg.find("more than the limit of 200000"), std::string::npos) << msg;
  const Task ok = parse_task(with_obstacles(499, 400), ".");  // 500 x 400 = 2e5: at the limit
  EXPECT_EQ(ok.problem.obstacles.size(), 400u);
}

TEST(TaskFormatErrors, LowerAboveUpper) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"bounds": {"state": {"roll": [1, -1]}}})"))),
            "bounds.state.roll");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"terminal_state": {"values": {"z": [3, 2]}}})"))),
            "terminal_state.values.z");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"T": {"initial": 3, "bounds": [5, 1]}}})"))),
            "horizon.T.bounds");
}

TEST(TaskFormatErrors, GuessOutsideBoundsIsClampedNotAnError) {
  const Task t = parse_task(
      with(minimal(), json::parse(R"({"bounds": {"state": {"roll": [-1, 1]}, "control": {"dV2": [-5, 5]}},
          "initial_guess": {"overrides": [{"nodes": [3], "state": {"roll": 7}, "control": {"dV2": -50}}]}})")),
      ".");
  EXPECT_EQ(t.problem.guess.x(3, 3), 1.0);
  EXPECT_EQ(t.problem.guess.u(3, 1), -5.0);
}

TEST(TaskFormatErrors, UnknownStateOrControlName) {
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"bounds": {"state": {"rol": [-1, 1]}}})")), &msg),
            "bounds.state.rol");
  EXPECT_EQ(msg.rfind("bounds.state.rol: unknown state 'rol' (model quadrotor has x, y, z, roll", 0), 0u) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"bounds": {"control": {"V1": [-1, 1]}}})"))),
            "bounds.control.V1");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"bounds": {"groups": [{"names": ["V1", "W2"], "range": [0, 1]}]}})"))),
            "bounds.groups[0].names[1]");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"interpolate": ["x", "q"]}})"))),
            "initial_guess.interpolate[1]");
}

TEST(TaskFormatErrors, NegativeWeight) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"state": {"weights": {"x": -1}}}})"))),
            "cost.state.weights.x");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"control": {"weights": -1e-6}}})"))),
            "cost.control.weights");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"time": -1}})"))), "cost.time");
}

TEST(TaskFormatErrors, ObstacleMatrixNotSymmetricPositiveDefinite) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"obstacles": [{"center": [0,0,0], "A": [[1,0,0],[0,-1,0],[0,0,1]]}]})"))),
            "obstacles[0].A");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"obstacles": [{"center": [0,0,0], "radius": 1},
            {"center": [0,0,0], "A": [[1,0.5,0],[0,1,0],[0,0,1]]}]})"))),
            "obstacles[1].A");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"obstacles": [{"center": [0,0,0], "radius": 0}]})"))),
            "obstacles[0].radius");
}

TEST(TaskFormatErrors, Intervals) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"intervals": 0}})"))), "horizon.intervals");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"intervals": 501}})"))), "horizon.intervals");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"intervals": 2.5}})"))), "horizon.intervals");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"intervals": 1e30}})"))), "horizon.intervals");
}

TEST(TaskFormatErrors, ForbiddenSolverOption) {
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"linear_solver": "ma57"}})")), &msg),
            "solver.linear_solver");
  EXPECT_NE(msg.find("MUMPS"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"bound_push": 0.1}})"))), "solver.bound_push");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"print_level": 13}})"))), "solver.print_level");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "ipopt", "hessian": "bfgs"}})"))),
            "solver.hessian");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "sqp", "hessian": "limited-memory"}})"))),
            "solver.hessian");
}

// The default method (docs/task-format.md "solver"): the SQP with Gauss-Newton, unless the task
// asks for something only Ipopt does.
TEST(TaskFormat, DefaultMethod) {
  auto solver_of = [](const char* patch) {
    return parse_task_text(with(minimal(), json::parse(patch)).dump(), ".").problem.solver;
  };
  SolverOptions s = solver_of("{}");
  EXPECT_EQ(s.method, NlpMethod::kSqp);
  EXPECT_EQ(s.hessian, HessianApproximation::kGaussNewton);
  s = solver_of(R"({"solver": {"tol": 1e-6}})");
  EXPECT_EQ(s.method, NlpMethod::kSqp);
  s = solver_of(R"({"solver": {"hessian": "bfgs"}})");
  EXPECT_EQ(s.method, NlpMethod::kSqp);
  EXPECT_EQ(s.hessian, HessianApproximation::kBfgs);
  s = solver_of(R"({"solver": {"method": "ipopt"}})");
  EXPECT_EQ(s.method, NlpMethod::kIpopt);
  EXPECT_EQ(s.hessian, HessianApproximation::kLimitedMemory);
  for (const char* ipopt_only : {R"({"solver": {"hessian": "limited-memory"}})",
                                 R"({"solver": {"mu_strategy": "monotone"}})",
                                 R"({"solver": {"print_level": 5}})",
                                 R"({"solver": {"limited_memory_max_history": 10}})",
                                 R"({"obstacle_relaxation": {"penalty": 5}})"}) {
    s = solver_of(ipopt_only);
    EXPECT_EQ(s.method, NlpMethod::kIpopt) << ipopt_only;
    EXPECT_EQ(s.hessian, HessianApproximation::kLimitedMemory) << ipopt_only;
  }
  s = solver_of(R"({"solver": {"hessian": "exact"}})");
  EXPECT_EQ(s.method, NlpMethod::kSqp);
  EXPECT_EQ(s.hessian, HessianApproximation::kExact);
  s = solver_of(R"({"solver": {"switch_to_exact_tol": 0.03}})");
  EXPECT_EQ(s.method, NlpMethod::kIpopt);
  EXPECT_EQ(s.hessian, HessianApproximation::kLimitedMemory);
  EXPECT_DOUBLE_EQ(s.switch_to_exact_tol, 0.03);
  EXPECT_DOUBLE_EQ(solver_of("{}").switch_to_exact_tol, 0.0);
}

// switch_to_exact_tol: Ipopt's L-BFGS, then its exact Hessian (RK4 only).
TEST(TaskFormatErrors, SwitchToExactNeedsIpoptLimitedMemoryAndRk4) {
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"switch_to_exact_tol": 0}})"))),
            "solver.switch_to_exact_tol");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "sqp", "switch_to_exact_tol": 0.1}})")), &msg),
            "solver.switch_to_exact_tol");
  EXPECT_NE(msg.find("limited-memory"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian": "exact", "method": "ipopt", "switch_to_exact_tol": 0.1}})"))),
            "solver.switch_to_exact_tol");
  EXPECT_EQ(error_field(with(minimal(), json::parse(
                R"({"integrator": {"type": "cvodes"}, "solver": {"switch_to_exact_tol": 0.1}})"))),
            "solver.switch_to_exact_tol");
}

// solver.hessian_substeps: the exact Hessian's RK4 substeps, 1..integrator.substeps, with an exact
// Hessian (or Ipopt's switch to it) and rk4 only.
TEST(TaskFormatErrors, HessianSubstepsNeedAnExactHessianAndStayWithinTheIntegratorsSubsteps) {
  auto solver_of = [](const char* patch) { return parse_task(with(minimal(), json::parse(patch)), ".").problem.solver; };
  EXPECT_EQ(solver_of("{}").hessian_substeps, 0);
  SolverOptions s = solver_of(R"({"solver": {"hessian": "exact", "hessian_substeps": 1}})");
  EXPECT_EQ(s.hessian_substeps, 1);
  EXPECT_EQ(s.method, NlpMethod::kSqp);
  EXPECT_EQ(s.hessian, HessianApproximation::kExact);
  s = solver_of(R"({"integrator": {"type": "rk4", "substeps": 4}, "solver": {"method": "ipopt", "hessian": "exact", "hessian_substeps": 4}})");
  EXPECT_EQ(s.hessian_substeps, 4);
  EXPECT_EQ(solver_of(R"({"solver": {"switch_to_exact_tol": 0.1, "hessian_substeps": 2}})").hessian_substeps, 2);
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian_substeps": 1}})")), &msg),
            "solver.hessian_substeps");
  EXPECT_NE(msg.find("exact"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian": "gauss-newton", "hessian_substeps": 1}})"))),
            "solver.hessian_substeps");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian": "exact", "hessian_substeps": 0}})"))),
            "solver.hessian_substeps");
  EXPECT_EQ(error_field(with(minimal(), json::parse(
                R"({"integrator": {"type": "rk4", "substeps": 2}, "solver": {"hessian": "exact", "hessian_substeps": 3}})")), &msg),
            "solver.hessian_substeps");
  EXPECT_NE(msg.find("1..2"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian": "exact", "hessian_substeps": 1.5}})"))),
            "solver.hessian_substeps");
  EXPECT_EQ(error_field(with(minimal(), json::parse(
                R"({"integrator": {"type": "cvodes"}, "solver": {"method": "ipopt", "hessian_substeps": 1}})"))),
            "solver.hessian_substeps");
}

// solver.switch_to_exact_violation: the sqp method's Gauss-Newton Hessian, then the exact one
// (rk4 only); it admits hessian_substeps for the exact phase.
TEST(TaskFormatErrors, SwitchToExactViolationNeedsTheSqpGaussNewtonHessianOnRk4) {
  auto solver_of = [](const char* patch) { return parse_task(with(minimal(), json::parse(patch)), ".").problem.solver; };
  EXPECT_EQ(solver_of("{}").switch_to_exact_violation, 0.0);
  SolverOptions s = solver_of(R"({"solver": {"switch_to_exact_violation": 0.1, "hessian_substeps": 1}})");
  EXPECT_EQ(s.method, NlpMethod::kSqp);  // the default method stays the sqp
  EXPECT_EQ(s.hessian, HessianApproximation::kGaussNewton);
  EXPECT_DOUBLE_EQ(s.switch_to_exact_violation, 0.1);
  EXPECT_EQ(s.hessian_substeps, 1);
  std::string msg;
  for (const char* bad : {R"({"solver": {"switch_to_exact_violation": 0}})",
                          R"({"solver": {"switch_to_exact_violation": -0.1}})",
                          R"({"solver": {"switch_to_exact_violation": "0.1"}})",
                          R"({"solver": {"method": "ipopt", "switch_to_exact_violation": 0.1}})",
                          R"({"solver": {"hessian": "exact", "switch_to_exact_violation": 0.1}})",
                          R"({"solver": {"method": "sqp", "hessian": "bfgs", "switch_to_exact_violation": 0.1}})",
                          R"({"integrator": {"type": "cvodes"}, "solver": {"method": "sqp", "switch_to_exact_violation": 0.1}})"}) {
    EXPECT_EQ(error_field(with(minimal(), json::parse(bad)), &msg), "solver.switch_to_exact_violation") << bad;
  }
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "ipopt", "switch_to_exact_violation": 0.1}})")), &msg),
            "solver.switch_to_exact_violation");
  EXPECT_NE(msg.find("gauss-newton"), std::string::npos) << msg;
  // The same rules for a problem built in code (solve() refuses what problem_errors names).
  OcpProblem p = parse_task(minimal(), ".").problem;
  p.solver.switch_to_exact_violation = 0.1;
  EXPECT_EQ(problem_errors(p), "");
  p.solver.method = NlpMethod::kIpopt;  // ignored by Ipopt (a retry of an sqp task by Ipopt)
  p.solver.hessian = HessianApproximation::kExact;
  EXPECT_EQ(problem_errors(p), "");
  p.solver.method = NlpMethod::kSqp;
  p.solver.hessian = HessianApproximation::kGaussNewton;
  p.solver.switch_to_exact_violation = std::nan("");
  EXPECT_NE(problem_errors(p).find("switch_to_exact_violation"), std::string::npos);
  p.solver.switch_to_exact_violation = -1.0;
  EXPECT_NE(problem_errors(p).find("switch_to_exact_violation"), std::string::npos);
}

// solver.coarse_intervals: a divisor of horizon.intervals below it, with switch_to_exact_tol only.
TEST(TaskFormatErrors, CoarseIntervalsDivideTheGridAndNeedTheSwitch) {
  auto solver_of = [](const char* patch) { return parse_task(with(minimal(), json::parse(patch)), ".").problem.solver; };
  EXPECT_EQ(solver_of("{}").coarse_intervals, 0);
  const SolverOptions s = solver_of(R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 10}})");
  EXPECT_EQ(s.coarse_intervals, 10);
  EXPECT_EQ(s.method, NlpMethod::kIpopt);
  EXPECT_EQ(solver_of(R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 5}})").coarse_intervals, 5);
  std::string msg;
  for (const char* bad : {R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 3}})",   // 20 % 3
                          R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 20}})",  // not coarser
                          R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 40}})",
                          R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 0}})",
                          R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 2.5}})",
                          R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": "10"}})"}) {
    EXPECT_EQ(error_field(with(minimal(), json::parse(bad)), &msg), "solver.coarse_intervals") << bad;
  }
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"switch_to_exact_tol": 0.03, "coarse_intervals": 3}})")), &msg),
            "solver.coarse_intervals");
  EXPECT_NE(msg.find("divisor"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "ipopt", "coarse_intervals": 10}})")), &msg),
            "solver.coarse_intervals");
  EXPECT_NE(msg.find("switch_to_exact_tol"), std::string::npos) << msg;
  // The solver's own check for problems that do not come from a task file.
  OcpProblem p = parse_task(with(minimal(), json::parse(R"({"solver": {"switch_to_exact_tol": 0.03}})")), ".").problem;
  p.solver.coarse_intervals = 7;
  EXPECT_NE(problem_errors(p).find("coarse_intervals"), std::string::npos);
  p.solver.coarse_intervals = 10;
  EXPECT_EQ(problem_errors(p), "");
}

// solver.damping: Gauss-Newton SQP only; off unless named.
TEST(TaskFormatErrors, DampingNeedsTheGaussNewtonSqp) {
  std::string msg;
  EXPECT_FALSE(parse_task(minimal(), ".").problem.solver.levenberg_marquardt);
  EXPECT_TRUE(parse_task(with(minimal(), json::parse(R"({"solver": {"damping": "levenberg-marquardt"}})")), ".")
                  .problem.solver.levenberg_marquardt);
  EXPECT_FALSE(parse_task(with(minimal(), json::parse(R"({"solver": {"damping": "none"}})")), ".")
                   .problem.solver.levenberg_marquardt);
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"method": "ipopt", "damping": "levenberg-marquardt"}})")), &msg),
            "solver.damping");
  EXPECT_NE(msg.find("gauss-newton"), std::string::npos) << msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"hessian": "bfgs", "damping": "levenberg-marquardt"}})"))),
            "solver.damping");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"solver": {"damping": "trust-region"}})"))), "solver.damping");
}

// The switch gives the same optimum as L-BFGS alone, and says so in the message.
TEST(SolverOptions, SwitchToExactReachesTheSameOptimum) {
  Task t = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/pendulum_swing_up.json");
  t.problem.solver.method = NlpMethod::kIpopt;
  t.problem.solver.hessian = HessianApproximation::kLimitedMemory;
  t.problem.solver.tol = 1e-8;
  const Solution lbfgs = solve(t.problem);
  t.problem.solver.switch_to_exact_tol = 1e-2;
  const Solution both = solve(t.problem);
  ASSERT_EQ(lbfgs.status, SolveStatus::kOk) << lbfgs.message;
  ASSERT_EQ(both.status, SolveStatus::kOk) << both.message;
  std::printf("[ switch   ] pendulum_swing_up: L-BFGS %d iterations, objective %.10g; switched %d, %.10g (%s)\n",
              lbfgs.iterations, lbfgs.objective, both.iterations, both.objective, both.message.c_str());
  EXPECT_NEAR(both.objective, lbfgs.objective, 1e-4 * std::abs(lbfgs.objective));
  EXPECT_NE(both.message.find("then the exact Hessian"), std::string::npos) << both.message;
}

TEST(TaskFormatErrors, InconsistentProblems) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"time": 1}})"))), "cost.time");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"model_parameters": {"m": 0}})"))), "model_parameters");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_state": {"values": {"roll": 2}},
                                                        "bounds": {"state": {"roll": [-1, 1]}}})"))),
            "initial_state.values.roll");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"horizon": {"T": {"initial": 30, "bounds": [1, 20]}}})"))),
            "horizon.T.initial");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"free_parameters": {"T": {"initial": 3, "bounds": [1, 5]}}})"))),
            "free_parameters.T");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"free_parameters": {"t_pick": {"initial": 3, "bounds": [1, 5]}}})"))),
            "free_parameters.t_pick");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"time_windows": [{"point": "load", "target": [0,0,0], "time": 1}]}})"))),
            "cost.time_windows[0].point");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"output": {"sample_rate": 0}})"))), "output.sample_rate");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"integrator": {"type": "cvodes"}, "solver": {"hessian": "exact"}})"))),
            "solver.hessian");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"terminal_state": {"constrain": "none", "position": [1, 2, 3]}})"))),
            "terminal_state.position");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"overrides": [{"nodes": [20], "control": {"dV1": 1}}]}})"))),
            "initial_guess.overrides[0].nodes[0]");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"overrides": [{"nodes": [21], "state": {"x": 1}}]}})"))),
            "initial_guess.overrides[0].nodes[0]");
}

TEST(TaskFormatErrors, MissingFiles) {
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"type": "trajectory", "path": "no_such_file.json"}})"))),
            "initial_guess.path");
  try {
    load_task_file("/nonexistent/dir/task.json");
    FAIL() << "no error";
  } catch (const TaskError& e) {
    EXPECT_EQ(e.field, "<file>");
  }
}

// Every leaf of a full task replaced by values of the wrong kind: a TaskError or a valid task,
// never another exception.
TEST(TaskFormatErrors, MutatedLeavesNeverThrowAnythingElse) {
  const json full = json::parse(kFullTask);
  const json flat = full.flatten();
  const std::vector<json> bad{nullptr, "s", -1, 0, 1e-300, 1e300, json::array(), json::object(),
                              true, json::array({1, 2}), 600, -1e12};
  int errors = 0, parsed = 0;
  for (auto it = flat.begin(); it != flat.end(); ++it) {
    for (const json& b : bad) {
      json f = flat;
      f[it.key()] = b;
      json mutated;
      try {
        mutated = f.unflatten();
      } catch (const json::exception&) {
        continue;  // not representable
      }
      try {
        parse_task(mutated, ".");
        ++parsed;
      } catch (const TaskError& e) {
        ++errors;
        EXPECT_FALSE(e.field.empty());
      } catch (const std::exception& e) {
        ADD_FAILURE() << it.key() << " = " << b.dump() << ": " << e.what();
      }
    }
  }
  EXPECT_GT(errors, 100);
  EXPECT_GT(parsed, 0);
}

// --- trajectory file round trip ---------------------------------------------------------

Solution hand_made_solution(const Task& t) {
  const OcpProblem& p = t.problem;
  Solution s;
  s.status = SolveStatus::kOk;
  s.message = "hand made";
  s.iterations = 7;
  s.x = p.guess.x;
  s.u = Eigen::MatrixXd::Zero(p.intervals, t.model->nu);
  for (int j = 1; j <= p.intervals; ++j)
    for (int i = 0; i < 12; ++i) s.x(j, i) += 0.01 * std::sin(1.0 + j + 3.0 * i);
  for (int j = 0; j < p.intervals; ++j)
    for (int k = 0; k < t.model->nu; ++k) s.u(j, k) = 0.5 * std::cos(j + 2.0 * k);
  s.free_parameters = p.guess.free_parameters;
  s.free_parameters[0] = 4.25;
  s.horizon = 4.25;
  s.model_parameters = p.model_parameters;
  return s;
}

TEST(TrajectoryFile, RoundTripAsInitialGuess) {
  TempDir dir;
  const json task_json = with(minimal(), json::parse(R"({"horizon": {"T": {"initial": 3, "bounds": [1, 10]}},
      "obstacles": [{"center": [1, 2, 3], "radius": 0.5}], "output": {"sample_rate": 10}})"));
  const Task t = parse_task(task_json, dir.dir());
  const Solution s = hand_made_solution(t);
  const json traj = trajectory_to_json(t, s);

  EXPECT_EQ(traj["format"], "qtraj-trajectory-1");
  EXPECT_EQ(traj["model"], "quadrotor");
  EXPECT_EQ(traj["model_parameters"]["gravity"], 9.81);
  EXPECT_EQ(traj["parameters"]["T"], 4.25);
  EXPECT_EQ(traj["solver"]["status"], "OK");
  EXPECT_EQ(traj["solver"]["integrator"], "rk4");
  EXPECT_EQ(traj["nodes"]["t"].size(), 21u);
  EXPECT_EQ(traj["nodes"]["t"].back(), 4.25);
  EXPECT_EQ(traj["nodes"]["u"].size(), 20u);
  EXPECT_EQ(traj["obstacles"][0]["A"][0][0], 4.0);
  ASSERT_FALSE(traj["samples"].contains("error")) << traj["samples"]["error"];
  // 10 Hz over 4.25 s: t = 0, 0.1, ..., 4.2 and the final node 4.25.
  ASSERT_EQ(traj["samples"]["t"].size(), 44u);
  EXPECT_EQ(traj["samples"]["t"].back(), 4.25);
  EXPECT_EQ(traj["samples"]["x"][0], traj["nodes"]["x"][0]);
  EXPECT_EQ(traj["samples"]["x"].back(), traj["nodes"]["x"].back());
  EXPECT_EQ(traj["samples"]["u"][0], traj["nodes"]["u"][0]);
  for (const auto& x : traj["samples"]["x"]) ASSERT_EQ(x.size(), 16u);

  const std::string path = dir.file("previous.json");
  write_json_file(path, traj);
  const Task again = parse_task(
      with(task_json, json::parse(R"({"initial_guess": {"type": "trajectory", "path": "previous.json"}})")),
      dir.dir());
  EXPECT_EQ(again.problem.guess.x, s.x);
  EXPECT_EQ(again.problem.guess.u, s.u);
  EXPECT_EQ(again.problem.guess.free_parameters[0], 4.25);

  // Another node count: interpolated in normalised time.
  const Task coarse = parse_task(
      with(task_json, json::parse(R"({"horizon": {"intervals": 10}, "initial_guess": {"type": "trajectory", "path": "previous.json"}})")),
      dir.dir());
  ASSERT_EQ(coarse.problem.guess.x.rows(), 11);
  for (int j = 1; j < 10; ++j)
    EXPECT_TRUE(coarse.problem.guess.x.row(j).isApprox(s.x.row(2 * j), 1e-12)) << j;
  EXPECT_TRUE(coarse.problem.guess.u.row(3).isApprox(0.5 * (s.u.row(6) + s.u.row(7)), 1e-12));
}

TEST(TrajectoryFile, PointsAreWritten) {
  const Task t = parse_task(json::parse(R"({"model": "quadrotor_pendulum", "horizon": {"T": 1, "intervals": 4}})"), ".");
  Solution s;
  s.x = t.problem.guess.x;
  s.u = t.problem.guess.u;
  s.horizon = 1;
  s.model_parameters = t.problem.model_parameters;
  const json traj = trajectory_to_json(t, s);
  ASSERT_TRUE(traj.contains("load"));
  ASSERT_EQ(traj["load"]["nodes"].size(), 5u);
  EXPECT_DOUBLE_EQ(traj["load"]["nodes"][0][2].get<double>(), -4.0);  // hanging 4 m below
  EXPECT_EQ(traj["load"]["samples"].size(), traj["samples"]["t"].size());
  EXPECT_EQ(traj["samples"]["t"].size(), 101u);
}

TEST(TrajectoryFile, BoundsAreWritten) {
  const Task t = parse_task(json::parse(R"({"model": "quadrotor", "horizon": {"T": 1, "intervals": 4},
      "bounds": {"state": {"V1": [50, 300], "pitch": [-1.4, 1.4]}, "control": {"dV2": [-314, 314]}}})"), ".");
  Solution s;
  s.x = t.problem.guess.x;
  s.u = t.problem.guess.u;
  s.horizon = 1;
  const json traj = trajectory_to_json(t, s);
  ASSERT_TRUE(traj.contains("bounds"));
  const json& b = traj["bounds"];
  ASSERT_EQ(b["state_lower"].size(), 16u);
  ASSERT_EQ(b["state_upper"].size(), 16u);
  ASSERT_EQ(b["control_lower"].size(), 4u);
  ASSERT_EQ(b["control_upper"].size(), 4u);
  EXPECT_TRUE(b["state_lower"][0].is_null());  // x: unbounded, written as null
  EXPECT_TRUE(b["state_upper"][0].is_null());
  EXPECT_EQ(b["state_lower"][4], -1.4);        // pitch
  EXPECT_EQ(b["state_upper"][4], 1.4);
  EXPECT_EQ(b["state_lower"][12], 50.0);       // V1
  EXPECT_EQ(b["state_upper"][12], 300.0);
  EXPECT_EQ(b["control_lower"][1], -314.0);    // dV2
  EXPECT_EQ(b["control_upper"][1], 314.0);
}

TEST(TrajectoryFile, GuessFromAnotherModelIsRejected) {
  TempDir dir;
  const Task p = parse_task(json::parse(R"({"model": "quadrotor_pendulum", "horizon": {"T": 1, "intervals": 4}})"), ".");
  Solution s;
  s.x = p.problem.guess.x;
  s.u = p.problem.guess.u;
  s.horizon = 1;
  write_json_file(dir.file("pendulum.json"), trajectory_to_json(p, s));
  std::string msg;
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"type": "trajectory", "path": ")" +
                                                    dir.file("pendulum.json") + "\"}}")),
                        &msg),
            "initial_guess.path");
  EXPECT_NE(msg.find("model quadrotor_pendulum"), std::string::npos) << msg;
  // A file that is not a trajectory.
  std::ofstream(dir.file("junk.json")) << R"({"format": "something else"})";
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"initial_guess": {"type": "trajectory", "path": ")" +
                                                    dir.file("junk.json") + "\"}}"))),
            "initial_guess.path");
}

TEST(TaskFile, NameDefaultsToFileStem) {
  TempDir dir;
  const std::string path = dir.file("hover_test.json");
  std::ofstream(path) << minimal().dump();
  const Task t = load_task_file(path);
  EXPECT_EQ(t.name, "hover_test");
  EXPECT_EQ(t.path, path);
  EXPECT_EQ(t.base_dir, dir.dir());
}

// --- the aerial manipulator: model options, default bounds, guess controls, new cost terms ---

json manipulator() {
  return json::parse(R"({"model": "aerial_manipulator", "horizon": {"T": 2, "intervals": 4}})");
}

TEST(ManipulatorTask, DefaultBoundsComeFromTheUrdfAndCanBeReplaced) {
  const Task t = parse_task(manipulator(), ".");
  const auto& p = t.problem;
  const int f1 = t.model->control_index("f1"), tau1 = t.model->control_index("tau1");
  const int tau4 = t.model->control_index("tau4"), q3 = t.model->state_index("q3");
  const int dq1 = t.model->state_index("dq1"), x = t.model->state_index("x");
  EXPECT_EQ(p.control_lower[f1], 0.0);
  EXPECT_EQ(p.control_upper[f1], 200.0);
  EXPECT_EQ(p.control_upper[tau1], 150.0);   // shoulder_pan_joint effort
  EXPECT_EQ(p.control_lower[tau4], -28.0);   // wrist_1_joint effort
  EXPECT_NEAR(p.state_upper[q3], M_PI, 1e-12);  // elbow_joint
  EXPECT_NEAR(p.state_lower[dq1], -M_PI, 1e-12);
  EXPECT_EQ(p.state_lower[x], -kInf);
  const Task u = parse_task(with(manipulator(), json::parse(
      R"({"bounds": {"state": {"q3": [-1, 1]}, "control": {"f1": [null, null]}}})")), ".");
  EXPECT_EQ(u.problem.state_upper[q3], 1.0);
  EXPECT_EQ(u.problem.control_lower[f1], -kInf);
  EXPECT_EQ(u.problem.control_upper[tau1], 150.0);
  // The quadrotor keeps no default bounds.
  const Task q = parse_task(minimal(), ".");
  EXPECT_TRUE((q.problem.control_lower.array() == -kInf).all());
}

TEST(ManipulatorTask, QuasiStaticGuessHoldsEachNodeStatic) {
  const Task t = parse_task(with(manipulator(), json::parse(R"({
      "initial_state": {"values": {"q2": -1.5707963267948966}},
      "initial_guess": {"interpolate": ["x", "q2"], "goal": {"x": 2}}})")), ".");
  const auto& g = t.problem.guess;
  const Eigen::VectorXd p = t.problem.model_parameters;
  double thrust = 0;
  for (int k = 0; k < 4; ++k) thrust += g.u(0, k);
  const double weight = models::AerialManipulator().total_mass(p.data()) * p[t.model->parameter_index("gravity")];
  EXPECT_NEAR(thrust, weight, 1e-9 * weight);
  EXPECT_GT(g.u.leftCols(4).minCoeff(), 50.0);
  EXPECT_NEAR(g.x(4, t.model->state_index("x")), 2.0, 1e-12);
  // Each interval's control makes its start node an equilibrium (zero acceleration).
  for (int j = 0; j < 4; ++j) {
    Eigen::VectorXd xdot(24);
    const Eigen::VectorXd xj = g.x.row(j).transpose(), uj = g.u.row(j).transpose();
    t.model->dynamics(xj.data(), uj.data(), p.data(), 0.0, xdot.data());
    EXPECT_LT(xdot.segment(6, 6).cwiseAbs().maxCoeff(), 1e-9) << j;
    EXPECT_LT(xdot.tail(6).cwiseAbs().maxCoeff(), 1e-9) << j;
  }
  // At the hover state the static control is ModelInfo::hover_control.
  const Task h = parse_task(manipulator(), ".");
  Eigen::VectorXd uh(10);
  h.model->hover_control(h.problem.model_parameters.data(), uh.data());
  EXPECT_TRUE(h.problem.guess.u.row(0).transpose().isApprox(uh, 1e-12));
  EXPECT_EQ(error_field(with(manipulator(), json::parse(R"({"initial_guess": {"goal": {"roll": 1}}})"))),
            "initial_guess.goal.roll");
}

TEST(ManipulatorTask, ModelOptionsSelectAnotherArm) {
  TempDir dir;
  const std::string urdf = std::string(QTRAJ_SOURCE_DIR) + "/models/urdf/ur5.urdf";
  // The default options select the registered model.
  const Task d = parse_task(with(manipulator(), {{"model_options", {{"urdf", urdf}}}}), ".");
  EXPECT_EQ(d.model, find_model("aerial_manipulator"));
  // Another mount: another model instance, its own dynamics, named in the trajectory file.
  const Task m = parse_task(with(manipulator(), json::parse(R"({"model_options": {"arm_mount": [0.1, 0, -0.2, 3.141592653589793, 0, 0]}})")), ".");
  ASSERT_NE(m.model, find_model("aerial_manipulator"));
  ASSERT_EQ(m.problem.model_options.arm_mount.size(), 6u);
  EXPECT_EQ(m.problem.model_options.arm_mount[0], 0.1);
  double pd[3], pm[3];
  const Eigen::VectorXd x = Eigen::VectorXd::Zero(24);
  d.model->point_positions(x.data(), d.problem.model_parameters.data(), pd);
  m.model->point_positions(x.data(), m.problem.model_parameters.data(), pm);
  EXPECT_NEAR(pm[0] - pd[0], 0.1, 1e-12);
  EXPECT_GT(m.problem.guess.u(0, 3) - d.problem.guess.u(0, 3), 1.0);  // a longer moment to balance
  auto integ = make_integrator(m.problem);
  Eigen::VectorXd xn(24);
  double c = 0;
  const Eigen::VectorXd x0 = m.problem.guess.x.row(0).transpose(), u0 = m.problem.guess.u.row(0).transpose();
  ASSERT_TRUE(integ->evaluate(0, x0.data(), u0.data(), nullptr, xn.data(), &c));
  EXPECT_LT((xn - x0).cwiseAbs().maxCoeff(), 1e-9);  // the variant's static control holds it
  Solution s;
  s.x = m.problem.guess.x;
  s.u = m.problem.guess.u;
  s.horizon = 2;
  s.model_parameters = m.problem.model_parameters;
  const json traj = trajectory_to_json(m, s);
  EXPECT_EQ(traj["model_parameters"]["urdf"], "models/urdf/ur5.urdf");
  EXPECT_EQ(traj["model_parameters"]["arm_mount"][0], 0.1);
  ASSERT_EQ(traj["end_effector"]["nodes"].size(), 5u);
  EXPECT_NEAR(traj["end_effector"]["nodes"][0][0].get<double>(), pm[0], 1e-12);
  EXPECT_LT(traj["end_effector"]["nodes"][4][2].get<double>(), 0.0);
  // A URDF relative to the task file's directory; bad files are errors on model_options.urdf.
  {
    std::ofstream(dir.file("arm.urdf")) << std::ifstream(urdf).rdbuf();
    std::ofstream(dir.file("two.urdf")) << R"(<robot name="r"><link name="a"/><link name="b"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
      <limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>)";
    std::ofstream(dir.file("bad.urdf")) << "not xml";
    const Task r = parse_task(with(manipulator(), {{"model_options", {{"urdf", "arm.urdf"}}}}), dir.dir());
    EXPECT_EQ(r.problem.model_options.urdf, dir.file("arm.urdf"));
    std::string msg;
    for (const char* f : {"two.urdf", "bad.urdf", "missing.urdf"}) {
      try {
        parse_task(with(manipulator(), {{"model_options", {{"urdf", f}}}}), dir.dir());
        ADD_FAILURE() << f << " was accepted";
      } catch (const TaskError& e) {
        EXPECT_EQ(e.field, "model_options.urdf") << f;
        msg = e.what();
      }
    }
    std::string m2;
    EXPECT_EQ(error_field(with(manipulator(), {{"model_options", {{"urdf", dir.file("two.urdf")}}}}), &m2), "model_options.urdf");
    EXPECT_NE(m2.find("1 moving joints"), std::string::npos) << m2;
  }
  EXPECT_EQ(error_field(with(manipulator(), {{"model_options", {{"tip_link", "nowhere"}}}})), "model_options.tip_link");
  EXPECT_EQ(error_field(with(manipulator(), {{"model_options", {{"arm_mount", {0, 0, 0}}}}})), "model_options.arm_mount");
  EXPECT_EQ(error_field(with(manipulator(), {{"model_options", {{"arm", 1}}}})), "model_options.arm");
  EXPECT_EQ(error_field(with(minimal(), {{"model_options", {{"urdf", urdf}}}})), "model_options");
}

TEST(ManipulatorTask, PointTrackingAndControlReference) {
  const Task t = parse_task(with(manipulator(), json::parse(R"({"cost": {
      "control": {"weights": 0.01, "reference": "static"},
      "point_tracking": [
        {"point": "end_effector", "polyline": {"t": [0.5, 1.5], "points": [[0, 0, -1], [1, 0, -1]]},
         "position_weight": 10, "velocity_weight": [1, 1, 0], "active": [0.5, 1.5]},
        {"point": "end_effector", "circle": {"center": [0, 0, -1], "radius": 0.5, "axis": [0, 1, 0],
         "rate": 2, "phase": 0.5}, "active": [1, null]}]}})")), ".");
  const auto& c = t.problem.cost;
  ASSERT_EQ(c.point_tracking.size(), 2u);
  EXPECT_TRUE(c.control_reference.isApprox(t.problem.guess.u.row(0).transpose(), 1e-12));
  const PointTrackingCost& line = c.point_tracking[0];
  EXPECT_EQ(line.path, PointTrackingCost::Path::kPolyline);
  EXPECT_EQ(line.velocity_weights[2], 0.0);
  double r[3], rd[3];
  tracking_reference(line, 1.0, r, rd);
  EXPECT_NEAR(r[0], 0.5, 1e-15);
  EXPECT_NEAR(rd[0], 1.0, 1e-15);
  tracking_reference(line, 2.0, r, rd);
  EXPECT_EQ(r[0], 1.0);
  EXPECT_EQ(rd[0], 0.0);
  const PointTrackingCost& circle = c.point_tracking[1];
  EXPECT_EQ(circle.active_from, 1.0);
  EXPECT_EQ(circle.active_to, kInf);
  // phi = 0.5 + 2 (t - 1); e1 = x, e2 = y x x = -z.
  tracking_reference(circle, 1.25, r, rd);
  EXPECT_NEAR(r[0], 0.5 * std::cos(1.0), 1e-15);
  EXPECT_NEAR(r[2], -1.0 - 0.5 * std::sin(1.0), 1e-15);
  EXPECT_NEAR(rd[0], -0.5 * 2 * std::sin(1.0), 1e-15);
  // The interval cost and its derivatives (AD through running_cost) agree with finite differences.
  auto integ = make_integrator(t.problem);
  const int nz = 34;
  Eigen::VectorXd z(nz);
  z << t.problem.guess.x.row(1).transpose(), t.problem.guess.u.row(1).transpose();
  for (int i = 12; i < 24; ++i) z[i] += 0.1 * std::sin(3.0 * i);
  Eigen::MatrixXd jac(25, nz);
  Eigen::VectorXd xn(24), xp(24), xm(24);
  double l, lp, lm;
  ASSERT_TRUE(integ->evaluate_jacobian(2, z.data(), z.data() + 24, nullptr, xn.data(), &l, jac));
  EXPECT_GT(l, 0.0);
  for (int k = 0; k < nz; ++k) {
    Eigen::VectorXd a = z, b = z;
    const double h = 1e-6 * std::max(1.0, std::abs(z[k]));
    a[k] += h;
    b[k] -= h;
    integ->evaluate(2, a.data(), a.data() + 24, nullptr, xp.data(), &lp);
    integ->evaluate(2, b.data(), b.data() + 24, nullptr, xm.data(), &lm);
    EXPECT_NEAR(jac(24, k), (lp - lm) / (2 * h), 1e-6 * (1 + std::abs(jac(24, k)))) << k;
  }
  // Errors name their fields.
  auto bad = [&](const char* term) {
    return error_field(with(manipulator(), {{"cost", {{"point_tracking", {json::parse(term)}}}}}));
  };
  EXPECT_EQ(bad(R"({"point": "end_effector"})"), "cost.point_tracking[0]");
  EXPECT_EQ(bad(R"({"point": "tip", "polyline": {"t": [0], "points": [[0, 0, 0]]}})"), "cost.point_tracking[0].point");
  EXPECT_EQ(bad(R"({"point": "end_effector", "polyline": {"t": [1, 1], "points": [[0, 0, 0], [1, 0, 0]]}})"),
            "cost.point_tracking[0].polyline.t[1]");
  EXPECT_EQ(bad(R"({"point": "end_effector", "polyline": {"t": [1], "points": []}})"),
            "cost.point_tracking[0].polyline.points");
  EXPECT_EQ(bad(R"({"point": "end_effector", "circle": {"center": [0, 0, 0], "radius": 1, "axis": [0, 0, 0], "rate": 1}})"),
            "cost.point_tracking[0].circle.axis");
  EXPECT_EQ(bad(R"({"point": "end_effector", "circle": {"center": [0, 0, 0], "axis": [0, 0, 1], "rate": 1}})"),
            "cost.point_tracking[0].circle.radius");
  EXPECT_EQ(error_field(with(minimal(), json::parse(R"({"cost": {"point_tracking": [{"point": "end_effector", "polyline": {"t": [0], "points": [[0, 0, 0]]}}]}})"))),
            "cost.point_tracking[0].point");
  EXPECT_EQ(error_field(with(manipulator(), json::parse(R"({"cost": {"control": {"weights": 1, "integrated": false, "reference": "static"}}})"))),
            "cost.control.reference");
  EXPECT_EQ(error_field(with(manipulator(), json::parse(R"({"cost": {"control": {"weights": 1, "reference": [1, 2]}}})"))),
            "cost.control.reference");
}

// Only the task's checked solver options reach Ipopt: an ipopt.opt in the working directory
// (Ipopt reads it by default) is ignored. Here it would stop the solve after one iteration.
TEST(SolverOptions, IpoptOptionsFileInTheWorkingDirectoryIsIgnored) {
  TempDir dir;
  {
    std::ofstream f(dir.file("ipopt.opt"));
    f << "max_iter 1\n";
  }
  Task t = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/reference/h10.json");
  t.problem.solver.method = NlpMethod::kIpopt;
  t.problem.solver.hessian = HessianApproximation::kLimitedMemory;
  const std::filesystem::path here = std::filesystem::current_path();
  std::filesystem::current_path(dir.dir());
  const Solution s = solve(t.problem);
  std::filesystem::current_path(here);
  EXPECT_EQ(s.status, SolveStatus::kOk) << to_string(s.status) << " " << s.message;
  EXPECT_GT(s.iterations, 1);
}

}  // namespace
}  // namespace qtraj
