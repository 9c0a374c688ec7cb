// Feedback gains with every plan (Solution::feedback_K, trajectory file "feedback"): a quadrotor
// plan flown from a disturbed start, simulated by the reference integrator (ARKODE Verner, not
// the solver's RK4), ends far closer to the planned final state with u = u_j + K_j (x - x_j)
// than open loop, for the SQP's gains and for those computed at an Ipopt solution.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <string>

#include "solver/reference_integrator.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

// |x(T) - x_J|_2 over the position and velocity entries (0..5) when the plan's controls are
// applied from x(0) = x_0 + dx0, each held over its interval, with or without the gains.
double final_error(const Task& task, const Solution& s, const Eigen::VectorXd& dx0, bool feedback) {
  const OcpProblem& p = task.problem;
  const int J = p.intervals;
  ReferenceSimulator sim(*task.model, s.model_parameters);
  EXPECT_TRUE(sim.ok()) << sim.message();
  Eigen::VectorXd x = s.x.row(0).transpose() + dx0, xe;
  for (int j = 0; j < J; ++j) {
    Eigen::VectorXd u = s.u.row(j).transpose();
    if (feedback) u += s.feedback_K[j] * (x - s.x.row(j).transpose());
    u = u.cwiseMax(p.control_lower).cwiseMin(p.control_upper);
    const double t0 = j * s.horizon / J, t1 = (j + 1) * s.horizon / J;
    EXPECT_TRUE(sim.simulate(x, u, t0, t1, {}, nullptr, &xe)) << sim.message();
    x = xe;
  }
  return (x - s.x.row(J).transpose()).head(6).norm();
}

Eigen::VectorXd disturbance(const Task& task) {
  Eigen::VectorXd dx = Eigen::VectorXd::Zero(task.model->nx);
  dx[task.model->state_index("y")] = 0.3;   // m
  dx[task.model->state_index("z")] = -0.2;  // m
  dx[task.model->state_index("vx")] = 0.3;  // m/s
  return dx;
}

void check_plan(const Task& task, const Solution& s, const char* label) {
  ASSERT_TRUE(is_success(s.status)) << to_string(s.status) << " " << s.message;
  const int J = task.problem.intervals, nx = task.model->nx, nu = task.model->nu;
  ASSERT_EQ(static_cast<int>(s.feedback_K.size()), J);
  for (const auto& K : s.feedback_K) {
    ASSERT_EQ(K.rows(), nu);
    ASSERT_EQ(K.cols(), nx);
    ASSERT_TRUE(K.allFinite());
  }
  const Eigen::VectorXd dx = disturbance(task);
  const double open = final_error(task, s, dx, false);
  const double closed = final_error(task, s, dx, true);
  std::printf("[ gains    ] %-12s disturbed start |dx0| = %.3f: error at T open loop %.3e, with gains %.3e (%.0fx)\n",
              label, dx.norm(), open, closed, open / std::max(closed, 1e-300));
  EXPECT_GT(open, 0.2);  // the disturbance matters without feedback
  EXPECT_LT(closed, open / 10.0);
  // Without a disturbance the gains change nothing (to the integrators' difference).
  EXPECT_LT(final_error(task, s, Eigen::VectorXd::Zero(nx), true), 1e-3);
  // The trajectory file carries them: feedback.K, [J][nu][nx].
  const nlohmann::json out = trajectory_to_json(task, s);
  ASSERT_TRUE(out.contains("feedback"));
  const auto& Kf = out["feedback"]["K"];
  ASSERT_EQ(Kf.size(), static_cast<size_t>(J));
  ASSERT_EQ(Kf[0].size(), static_cast<size_t>(nu));
  ASSERT_EQ(Kf[0][0].size(), static_cast<size_t>(nx));
  EXPECT_EQ(Kf[J - 1][nu - 1][nx - 1].get<double>(), s.feedback_K[J - 1](nu - 1, nx - 1));
}

Task h10() {
  Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/reference/h10.json");
  task.problem.path_safety.enabled = false;  // no obstacles; the check is not what is tested
  return task;
}

}  // namespace

TEST(FeedbackGains, SqpGainsTrackADisturbedStart) {
  const Task task = h10();
  check_plan(task, solve(task.problem), "sqp-gn");
}

TEST(FeedbackGains, IpoptSolutionsGetGainsToo) {
  Task task = h10();
  task.problem.solver.method = NlpMethod::kIpopt;
  task.problem.solver.hessian = HessianApproximation::kLimitedMemory;
  task.problem.solver.max_iter = 3000;
  check_plan(task, solve(task.problem), "ipopt-lbfgs");
}

TEST(FeedbackGains, NoGainsWithoutAnIterate) {
  Task task = h10();
  task.problem.model = "no-such-model";
  const Solution s = solve(task.problem);
  EXPECT_FALSE(is_success(s.status));
  EXPECT_TRUE(s.feedback_K.empty());
}
