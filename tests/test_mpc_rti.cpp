// The real-time iteration of an MPC session split into preparation and feedback
// (MpcSession::prepare, solver/real_time_iteration.hpp): the same plan as the whole update when
// the measured state is the predicted one, the measured state taken when it is not, the whole
// update when the time was not the one prepared for, and the closed loop of the paper's MPC test
// under its gusts (the SUNDIALS reference integrator as the plant) reaching the goal.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "server/mpc_session.hpp"
#include "solver/reference_integrator.hpp"

namespace qtraj {
namespace {

using Clock = std::chrono::steady_clock;

std::string task_text(const std::string& path = "tests/dds/tasks/mpc_quadrotor.json") {
  std::ifstream in(std::string(QTRAJ_SOURCE_DIR) + "/" + path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::unique_ptr<MpcSession> open(const std::string& text, MpcStep* first) {
  return std::make_unique<MpcSession>(text, "", 0.0, std::vector<double>{}, 0.0, 0, SolveCallbacks{}, first);
}

std::vector<double> vec(const Eigen::VectorXd& x) { return std::vector<double>(x.data(), x.data() + x.size()); }

double max_abs(const Eigen::MatrixXd& m) { return m.size() > 0 ? m.cwiseAbs().maxCoeff() : 0.0; }

// Largest difference between two steps' plans and gains, relative to the plans' scale.
double plan_difference(const MpcStep& a, const MpcStep& b) {
  double d = std::max(max_abs(a.x - b.x) / std::max(1.0, max_abs(b.x)), max_abs(a.u - b.u) / std::max(1.0, max_abs(b.u)));
  if (a.K.size() != b.K.size()) return 1e300;
  for (size_t j = 0; j < a.K.size(); ++j) d = std::max(d, max_abs(a.K[j] - b.K[j]) / std::max(1.0, max_abs(b.K[j])));
  return d;
}

// The paper's MPC test, and the same past two obstacles (the dense path check on OK answers).
class MpcRtiTasks : public ::testing::TestWithParam<const char*> {};

TEST_P(MpcRtiTasks, FeedbackAtThePredictedStateGivesTheWholeUpdatesPlan) {
  const std::string text = task_text(GetParam());
  MpcStep first_a, first_b;
  auto split = open(text, &first_a);
  auto whole = open(text, &first_b);
  ASSERT_EQ(first_a.solution.status, SolveStatus::kOk) << first_a.message;
  ASSERT_EQ(plan_difference(first_a, first_b), 0.0);  // the same cold solve
  int ok = 0;
  const int updates = 60;  // 12 s: to the goal and hovering there (converged, OK, path-checked)
  for (int k = 1; k <= updates; ++k) {
    ASSERT_TRUE(split->prepare()) << "update " << k;
    const double t = split->prepared_time();
    EXPECT_NEAR(t, 0.2 * k, 1e-9);  // the task's control period, then the last one observed
    const Eigen::VectorXd x0 = split->predicted_state();
    ASSERT_EQ(x0.size(), 16);
    const auto t0 = Clock::now();
    const MpcStep a = split->update(t, vec(x0), 0, 0.0, {});
    const double feedback_ms = 1e3 * std::chrono::duration<double>(Clock::now() - t0).count();
    const auto t1 = Clock::now();
    const MpcStep b = whole->update(t, vec(x0), 0, 0.0, {});  // not prepared: the whole update
    const double whole_ms = 1e3 * std::chrono::duration<double>(Clock::now() - t1).count();
    EXPECT_TRUE(a.prepared);
    EXPECT_FALSE(b.prepared);
    EXPECT_EQ(a.solution.status, b.solution.status) << a.message << " | " << b.message;
    EXPECT_EQ(a.solution.path.ok, b.solution.path.ok);  // the dense check ran on both or neither
    ok += a.solution.status == SolveStatus::kOk;
    EXPECT_EQ(a.solution.iterations, b.solution.iterations);
    EXPECT_EQ(a.K.size(), 20u);
    EXPECT_LE(plan_difference(a, b), 1e-9) << "update " << k;
    EXPECT_NEAR(a.solution.objective, b.solution.objective, 1e-9 * std::max(1.0, std::abs(b.solution.objective)));
    EXPECT_LE(max_abs(a.x.row(0).transpose() - x0), 0.0);  // x_0 is the measured state exactly
    if (k <= 3 || k % 10 == 0)
      std::printf("update %d at t = %.1f s: %s, preparation %.3f ms, feedback %.3f ms (solver %.3f ms); whole update %.3f ms\n",
                k, t, to_string(a.solution.status), 1e3 * std::chrono::duration<double>(a.prepare_end - a.prepare_begin).count(),
                feedback_ms, 1e3 * a.solution.solve_time_s, whole_ms);
  }
  std::printf("%s: %d of %d updates OK (path-checked)\n", GetParam(), ok, updates);
}

INSTANTIATE_TEST_SUITE_P(MpcRti, MpcRtiTasks,
                         ::testing::Values("tests/dds/tasks/mpc_quadrotor.json",
                                           "examples/paper/quadrotor_mpc_obstacles.json"));

// Hovering at the goal with updates one interval apart, the shifted plan is already the
// solution: the feedback converges (OK) and is path-checked densely, as the whole update is.
TEST(MpcRti, AConvergedFeedbackIsPathCheckedAsTheWholeUpdate) {
  nlohmann::json j = nlohmann::json::parse(task_text("examples/paper/quadrotor_mpc_obstacles.json"));
  j["initial_state"]["position"] = j["terminal_state"]["position"];
  j["mpc"]["control_period"] = j["horizon"]["T"].get<double>() / j["horizon"]["intervals"].get<double>();
  MpcStep first_a, first_b;
  auto split = open(j.dump(), &first_a);
  auto whole = open(j.dump(), &first_b);
  ASSERT_EQ(first_a.solution.status, SolveStatus::kOk) << first_a.message;
  int ok = 0;
  for (int k = 1; k <= 5; ++k) {
    ASSERT_TRUE(split->prepare());
    const Eigen::VectorXd x0 = split->predicted_state();
    const MpcStep a = split->update(split->prepared_time(), vec(x0), 0, 0.0, {});
    const MpcStep b = whole->update(split->prepared_time(), vec(x0), 0, 0.0, {});
    ASSERT_TRUE(a.prepared);
    EXPECT_EQ(a.solution.status, b.solution.status) << a.message << " | " << b.message;
    EXPECT_LE(plan_difference(a, b), 1e-9);
    EXPECT_EQ(a.solution.path.ok, b.solution.path.ok);
    EXPECT_EQ(a.solution.path.safe, b.solution.path.safe);
    EXPECT_EQ(a.solution.path.obstacles.size(), b.solution.path.obstacles.size());
    if (a.solution.status == SolveStatus::kOk) {
      ++ok;
      EXPECT_TRUE(a.solution.path.ok && a.solution.path.safe);  // the dense check ran and passed
      EXPECT_EQ(a.solution.path.obstacles.size(), 2u);
      EXPECT_NEAR(a.solution.path.min_margin_dense_m, b.solution.path.min_margin_dense_m, 1e-9);
    }
  }
  std::printf("hovering at the goal: %d of 5 feedbacks OK and path-checked\n", ok);
  EXPECT_GE(ok, 1);
}

// Without obstacles too: an update that says OK (a converged feedback, or a converged update of
// several iterations) has had the independent re-integration of its window, its defect within the
// task's accuracy. (Before, MpcSession checked updates only when the task had obstacles.)
TEST(MpcRti, AnOkUpdateWithoutObstaclesIsPathCheckedToo) {
  nlohmann::json j = nlohmann::json::parse(task_text());
  ASSERT_TRUE(j.value("obstacles", nlohmann::json::array()).empty());
  j["initial_state"]["position"] = j["terminal_state"]["position"];
  j["mpc"]["control_period"] = j["horizon"]["T"].get<double>() / j["horizon"]["intervals"].get<double>();
  MpcStep first;
  auto s = open(j.dump(), &first);
  ASSERT_EQ(first.solution.status, SolveStatus::kOk) << first.message;
  const double accuracy = s->task().problem.path_safety.accuracy;
  int ok = 0;
  for (int k = 1; k <= 5; ++k) {
    const bool prepared = s->prepare();
    const double t = prepared ? s->prepared_time() : 0.4 * k;
    const MpcStep a = s->update(t, vec(s->predicted_state()), k == 5 ? 20 : 0, 0.0, {});
    if (a.solution.status != SolveStatus::kOk) continue;
    ++ok;
    EXPECT_TRUE(a.solution.path.ok) << a.solution.path.message;  // the check ran
    EXPECT_TRUE(a.solution.path.safe);
    EXPECT_EQ(a.solution.path.interval_defect.size(), static_cast<size_t>(s->task().problem.intervals));
    EXPECT_LE(a.solution.path.max_continuity_defect, accuracy);
  }
  std::printf("hovering at the goal without obstacles: %d of 5 updates OK and path-checked\n", ok);
  EXPECT_GE(ok, 1);
}

TEST(MpcRti, FeedbackTakesTheMeasuredStateNotThePrediction) {
  const std::string text = task_text();
  MpcStep first;
  auto split = open(text, &first);
  auto whole = open(text, &first);
  auto unperturbed = open(text, &first);
  for (auto* s : {split.get(), unperturbed.get()}) ASSERT_TRUE(s->prepare());
  const double t = split->prepared_time();
  const Eigen::VectorXd predicted = split->predicted_state();
  // A gust's worth of difference: 5 cm sideways, 0.2 m/s sideways and upwards.
  Eigen::VectorXd measured = predicted;
  measured[1] += 0.05;
  measured[7] += 0.2;
  measured[8] += 0.2;
  const MpcStep a = split->update(t, vec(measured), 0, 0.0, {});
  const MpcStep b = whole->update(t, vec(measured), 0, 0.0, {});  // not prepared: the whole update
  const MpcStep c = unperturbed->update(t, vec(predicted), 0, 0.0, {});
  ASSERT_TRUE(a.prepared);
  ASSERT_FALSE(b.prepared);
  ASSERT_TRUE(c.prepared);
  EXPECT_LE(max_abs(a.x.row(0).transpose() - measured), 0.0);
  EXPECT_EQ(a.solution.status, SolveStatus::kMaxIterations) << a.message;  // the prediction was off
  // The controls answer the difference as the whole update (linearised at the measured state)
  // does, to first order: the response to the disturbance, not the undisturbed plan.
  const double response = max_abs(b.u - c.u);
  const double error = max_abs(a.u - b.u);
  std::printf("controls: response to the difference %.4g, split vs whole %.4g\n", response,
              error);
  EXPECT_GT(response, 1e-3);
  EXPECT_LT(error, 0.1 * response);
  EXPECT_LT(max_abs(a.x - b.x), 0.1 * max_abs(b.x - c.x));
}

// The advanced step (mpc.feedback "advanced-step", the default): the QP solved at the predicted
// state in the preparation, moved to the measured state along its sensitivity, is the QP's
// solution there while the active set holds; where it would leave a bound the QP is solved.
TEST(MpcRti, TheAdvancedStepIsTheQpSolutionAtTheMeasuredState) {
  nlohmann::json j = nlohmann::json::parse(task_text());
  j["mpc"]["feedback"] = "qp";
  const std::string qp_text = j.dump();
  j["mpc"]["feedback"] = "advanced-step";
  const std::string adv_text = j.dump();
  MpcStep first;
  auto adv = open(adv_text, &first);
  auto qp = open(qp_text, &first);
  auto unperturbed = open(qp_text, &first);
  for (auto* s : {adv.get(), qp.get(), unperturbed.get()}) ASSERT_TRUE(s->prepare());
  const double t = adv->prepared_time();
  const Eigen::VectorXd predicted = adv->predicted_state();
  ASSERT_LE(max_abs(predicted - qp->predicted_state()), 0.0);
  // A small gust's difference: 1 cm and 2 cm/s sideways, 1 cm/s up.
  Eigen::VectorXd measured = predicted;
  measured[1] += 0.01;
  measured[7] += 0.02;
  measured[8] += 0.01;
  const MpcStep a = adv->update(t, vec(measured), 0, 0.0, {});
  const MpcStep b = qp->update(t, vec(measured), 0, 0.0, {});
  const MpcStep c = unperturbed->update(t, vec(predicted), 0, 0.0, {});
  ASSERT_TRUE(a.prepared && b.prepared && c.prepared);
  EXPECT_TRUE(a.sensitivity) << a.message;
  EXPECT_FALSE(b.sensitivity);
  EXPECT_NE(a.message.find("advanced step"), std::string::npos) << a.message;
  EXPECT_EQ(a.solution.status, b.solution.status);
  EXPECT_LE(max_abs(a.x.row(0).transpose() - measured), 0.0);
  // The controls' weights (1e-6) leave the QP nearly flat along them: two interior-point
  // answers of it agree to about 1e-4 of a control's response, not to rounding. So: the advanced
  // step's plan is the QP's to 1e-3 of the response to the difference (a step along a wrong or no
  // sensitivity is off by the whole response), the objective to 1e-6.
  const double response_u = max_abs(b.u - c.u), response_x = max_abs(b.x - c.x);
  double gains = 0.0;
  ASSERT_EQ(a.K.size(), b.K.size());
  for (size_t k = 0; k < a.K.size(); ++k) gains = std::max(gains, max_abs(a.K[k] - b.K[k]) / max_abs(b.K[k]));
  std::printf("small difference: response of the controls %.4g, of the states %.4g; advanced step vs QP solve: "
              "controls %.3g, states %.3g, gains %.3g (relative)\n",
              response_u, response_x, max_abs(a.u - b.u), max_abs(a.x - b.x), gains);
  EXPECT_GT(response_u, 1e-2);  // the difference matters
  EXPECT_GT(response_x, 1e-3);
  EXPECT_LT(max_abs(a.u - b.u), 1e-3 * response_u);
  EXPECT_LT(max_abs(a.x - b.x), 1e-3 * response_x);
  EXPECT_LT(gains, 1e-2);  // the prepared gains, a neighbouring QP's
  EXPECT_NEAR(a.solution.objective, b.solution.objective, 1e-6 * std::max(1.0, std::abs(b.solution.objective)));

  // A rotor speed measured at its upper bound: the prediction's plan keeps it inside, moved to
  // the measured state it would leave the bound, so the QP is solved, exactly as the "qp" session.
  adv = open(adv_text, &first);  // the same history for both
  qp = open(qp_text, &first);
  const OcpProblem& p = adv->task().problem;
  const int v1 = adv->task().model->state_index("V1");
  ASSERT_GE(v1, 0);
  ASSERT_TRUE(std::isfinite(p.state_upper[v1]));
  for (auto* s : {adv.get(), qp.get()}) ASSERT_TRUE(s->prepare());
  Eigen::VectorXd at_bound = adv->predicted_state();
  at_bound[v1] = p.state_upper[v1];
  const MpcStep d = adv->update(adv->prepared_time(), vec(at_bound), 0, 0.0, {});
  const MpcStep e = qp->update(qp->prepared_time(), vec(at_bound), 0, 0.0, {});
  ASSERT_TRUE(d.prepared && e.prepared);
  EXPECT_FALSE(d.sensitivity) << d.message;
  EXPECT_EQ(plan_difference(d, e), 0.0);
  for (int r = 0; r < d.x.rows(); ++r)
    for (int i = 0; i < d.x.cols(); ++i) {
      EXPECT_GE(d.x(r, i), p.state_lower[i]);
      EXPECT_LE(d.x(r, i), p.state_upper[i]);
    }
  for (int r = 0; r < d.u.rows(); ++r)
    for (int i = 0; i < d.u.cols(); ++i) {
      EXPECT_GE(d.u(r, i), p.control_lower[i]);
      EXPECT_LE(d.u(r, i), p.control_upper[i]);
    }
}

// The worker asks its job pipe during the preparation's QP: a waiting job stops it, and the
// update it was for solves its QP in the feedback (the same plan as the "qp" session's).
TEST(MpcRti, AnInterruptedPreparationLeavesTheQpToTheFeedback) {
  nlohmann::json j = nlohmann::json::parse(task_text());
  j["mpc"]["feedback"] = "qp";
  MpcStep first;
  auto qp = open(j.dump(), &first);
  for (int stop_at : {1, 3}) {  // before the QP, and after two of its iterations
    auto adv = open(task_text(), &first);
    int asked = 0;
    ASSERT_TRUE(adv->prepare(false));  // as the worker: the linearisation, then the QP when idle
    EXPECT_FALSE(adv->prepare_step([&] { return ++asked >= stop_at; }));
    EXPECT_EQ(asked, stop_at);  // asked until it said stop, not after
    ASSERT_TRUE(qp->prepare());
    Eigen::VectorXd measured = adv->predicted_state();
    measured[7] += 0.02;
    const MpcStep a = adv->update(adv->prepared_time(), vec(measured), 0, 0.0, {});
    const MpcStep b = qp->update(qp->prepared_time(), vec(measured), 0, 0.0, {});
    EXPECT_TRUE(a.prepared);
    EXPECT_FALSE(a.sensitivity) << a.message;
    EXPECT_EQ(plan_difference(a, b), 0.0);
    qp = open(j.dump(), &first);
  }
  // Not interrupted, the step is held once, and after the update's feedback nothing is left.
  auto adv = open(task_text(), &first);
  ASSERT_TRUE(adv->prepare(false));
  EXPECT_TRUE(adv->prepare_step([] { return false; }));
  EXPECT_TRUE(adv->prepare_step());
  Eigen::VectorXd measured = adv->predicted_state();
  measured[7] += 0.02;
  EXPECT_TRUE(adv->update(adv->prepared_time(), vec(measured), 0, 0.0, {}).sensitivity);
  EXPECT_FALSE(adv->prepare_step());  // the preparation was consumed
}

TEST(MpcRti, TheFeedbackOptionIsParsedAndCheckedByName) {
  EXPECT_TRUE(parse_mpc_settings(nlohmann::json::object()).advanced_step);  // the default
  EXPECT_TRUE(parse_mpc_settings({{"feedback", "advanced-step"}}).advanced_step);
  EXPECT_FALSE(parse_mpc_settings({{"feedback", "qp"}}).advanced_step);
  for (const nlohmann::json& bad : {nlohmann::json("QP"), nlohmann::json(true), nlohmann::json(1)}) {
    try {
      parse_mpc_settings({{"feedback", bad}});
      ADD_FAILURE() << "accepted mpc.feedback " << bad.dump();
    } catch (const TaskError& e) {
      EXPECT_NE(std::string(e.what()).find("mpc.feedback"), std::string::npos) << e.what();
    }
  }
}

TEST(MpcRti, AnUpdateAtAnotherTimeOrWithMoreIterationsIsSolvedWhole) {
  const std::string text = task_text();
  MpcStep first;
  auto split = open(text, &first);
  auto whole = open(text, &first);
  ASSERT_TRUE(split->prepare());
  const Eigen::VectorXd x0 = split->predicted_state();
  const double t = split->prepared_time() + 0.05;  // a late update
  const MpcStep a = split->update(t, vec(x0), 0, 0.0, {});
  const MpcStep b = whole->update(t, vec(x0), 0, 0.0, {});
  EXPECT_FALSE(a.prepared);
  EXPECT_EQ(plan_difference(a, b), 0.0);  // exactly today's path
  ASSERT_TRUE(split->prepare());
  const MpcStep more = split->update(split->prepared_time(), vec(split->predicted_state()), 3, 0.0, {});
  EXPECT_FALSE(more.prepared);
  EXPECT_LE(more.solution.iterations, 3);
  // A state outside the task's bounds (within the band the session allows) is solve()'s
  // INVALID_REQUEST as before, not a feedback.
  ASSERT_TRUE(split->prepare());
  const OcpProblem& p = split->task().problem;
  Eigen::VectorXd outside = split->predicted_state();
  int bounded = -1;
  for (int i = 0; i < outside.size() && bounded < 0; ++i)
    if (std::isfinite(p.state_upper[i])) bounded = i;
  ASSERT_GE(bounded, 0);
  outside[bounded] = p.state_upper[bounded] + 0.5;
  const MpcStep refused = split->update(split->prepared_time(), vec(outside), 0, 0.0, {});
  EXPECT_FALSE(refused.prepared);
  EXPECT_EQ(refused.solution.status, SolveStatus::kInvalidRequest) << refused.message;
}

TEST(MpcRti, IpoptSessionsAreNotPrepared) {
  nlohmann::json j = nlohmann::json::parse(task_text());
  j["solver"] = {{"method", "ipopt"}, {"hessian", "exact"}};
  MpcStep first;
  auto s = open(j.dump(), &first);
  ASSERT_TRUE(first.x.size() > 0) << first.message;
  EXPECT_FALSE(s->prepare());
  EXPECT_FALSE(s->prepared());
}

// The paper's MPC test in closed loop with the reference integrator as the plant and the task's
// gusts unknown to the controller: every update after the first runs only its feedback.
struct Loop {
  double final_error_m = 0.0;
  int updates = 0, prepared = 0, sensitivity = 0, ok = 0, max_iterations = 0, other = 0;
  double max_x0_error = 0.0;
  std::vector<double> feedback_ms, prepare_ms;
  std::vector<Eigen::Vector3d> positions;  // executed, at each update's time
};

double largest_distance(const Loop& a, const Loop& b) {
  double d = 0.0;
  for (size_t k = 0; k < std::min(a.positions.size(), b.positions.size()); ++k)
    d = std::max(d, (a.positions[k] - b.positions[k]).norm());
  return d;
}

Loop closed_loop(bool split, double gust_scale) {
  const std::string text = task_text();
  nlohmann::json j = nlohmann::json::parse(text);
  const MpcSettings s = take_mpc_section(&j);
  MpcStep first;
  auto session = open(text, &first);
  const ModelInfo& m = *session->task().model;
  const OcpProblem& p = session->task().problem;
  const int ix = m.parameter_index("fx_ext");
  std::map<std::tuple<double, double, double>, std::unique_ptr<ReferenceSimulator>> sims;
  Loop out;
  Eigen::VectorXd x = p.initial_lower;
  MpcStep plan = first;
  double t_plan = 0.0;
  const int steps = static_cast<int>(std::floor(s.duration / s.control_period + 1e-9));
  for (int k = 0; k < steps; ++k) {
    const double t = k * s.control_period;
    out.positions.push_back(x.head<3>());
    if (k > 0) {
      const auto t0 = Clock::now();
      MpcStep up = session->update(t, vec(x), 0, 0.0, {});
      out.feedback_ms.push_back(1e3 * std::chrono::duration<double>(Clock::now() - t0).count());
      ++out.updates;
      out.prepared += up.prepared;
      out.sensitivity += up.sensitivity;
      if (up.prepared) out.prepare_ms.push_back(1e3 * std::chrono::duration<double>(up.prepare_end - up.prepare_begin).count());
      const SolveStatus st = up.solution.status;
      (st == SolveStatus::kOk ? out.ok : st == SolveStatus::kMaxIterations ? out.max_iterations : out.other)++;
      out.max_x0_error = std::max(out.max_x0_error, max_abs(up.x.row(0).transpose() - x));
      plan = std::move(up);
      t_plan = t;
    }
    if (split) session->prepare();  // as the worker does once the reply is out
    const int jn = std::clamp(static_cast<int>(std::floor((t - t_plan) / plan.interval + 1e-9)), 0,
                              static_cast<int>(plan.u.rows()) - 1);
    const Eigen::VectorXd u = plan.u.row(jn).transpose();
    std::vector<double> cuts{t, t + s.control_period};
    for (const auto& d : s.disturbances)
      for (double c : {d.start, d.end})
        if (c > t + 1e-9 && c < t + s.control_period - 1e-9) cuts.push_back(c);
    std::sort(cuts.begin(), cuts.end());
    for (size_t c = 0; c + 1 < cuts.size(); ++c) {
      const Eigen::Vector3d force = gust_scale * disturbance_at(s, 0.5 * (cuts[c] + cuts[c + 1]));
      auto& sim = sims[std::make_tuple(force[0], force[1], force[2])];
      if (!sim) {
        Eigen::VectorXd par = p.model_parameters;
        par.segment<3>(ix) += force;
        sim = std::make_unique<ReferenceSimulator>(m, par, 1e-9, 1e-9);
      }
      Eigen::VectorXd xe;
      EXPECT_TRUE(sim->simulate(x, u, cuts[c], cuts[c + 1], {}, nullptr, &xe)) << sim->message();
      x = xe;
    }
  }
  double e = 0.0;
  for (int i = 0; i < 3; ++i) e += std::pow(x[i] - p.terminal_lower[i], 2);
  out.final_error_m = std::sqrt(e);
  return out;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

TEST(MpcRti, ClosedLoopUnderGustsReachesTheGoalWithFeedbackOnly) {
  nlohmann::json j = nlohmann::json::parse(task_text());
  ASSERT_GE(take_mpc_section(&j).disturbances.size(), 1u);
  const Loop calm = closed_loop(false, 0.0);
  for (double gust : {1.0, 2.0}) {
    const Loop split = closed_loop(true, gust);
    const Loop whole = closed_loop(false, gust);
    const double push = largest_distance(whole, calm), apart = largest_distance(split, whole);
    std::printf("gusts x%.0f: the executed path %.4f m from the calm one at most; split vs whole %.2e m\n", gust, push,
                apart);
    std::printf("gusts x%.0f: split: %d updates, %d feedback only (%d by the advanced step; OK %d, MAX_ITERATIONS %d, other %d), final error "
                "%.4f m, feedback p50 %.3f ms, preparation p50 %.3f ms; whole: final error %.4f m, update p50 %.3f ms\n",
                gust, split.updates, split.prepared, split.sensitivity, split.ok, split.max_iterations, split.other, split.final_error_m,
                median(split.feedback_ms), median(split.prepare_ms), whole.final_error_m, median(whole.feedback_ms));
    // The split loop flies the whole loop's path: the feedback answers the gusts as the whole
    // update does (one that ignored the measured state would lag them by an update).
    EXPECT_LT(apart, 0.02 * push);
    EXPECT_EQ(split.prepared, split.updates);  // each update found its preparation
    EXPECT_EQ(whole.prepared, 0);
    EXPECT_EQ(split.other, 0);
    EXPECT_LE(split.max_x0_error, 0.0);  // every plan starts at the measured state
    EXPECT_LT(split.final_error_m, 0.05);  // as tests/dds/test_paper_mpc.cpp asks of the loop
    EXPECT_LT(whole.final_error_m, 0.05);
  }
}

}  // namespace
}  // namespace qtraj
