// Constraints at single nodes: terminal points (a model point at a target at T) and linear
// constraints on the free parameters.
//   - the point derivatives (AD) agree with finite differences of the point positions;
//   - the task format maps terminal_state.points and parameter_constraints, and names the field
//     of each mistake;
//   - a pendulum task with a terminal load point, and one whose two time windows are kept apart by
//     a parameter constraint, are solved by Ipopt (exact Hessian, which uses the point constraint's
//     second derivatives) and by the SQP (exact and Gauss-Newton) to the same optimum; the constraints hold at the solution
//     and under the independent check.
#include <gtest/gtest.h>

#include <random>
#include <stdexcept>
#include <string>

#include "solver/model_registry.hpp"
#include "solver/node_constraints.hpp"
#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"

using namespace qtraj;

namespace {

void check_point_derivatives(const std::string& model_name, unsigned seed) {
  const ModelInfo* m = find_model(model_name);
  ASSERT_NE(m, nullptr) << model_name;
  ASSERT_TRUE(m->point_derivatives) << model_name;
  const int nx = m->nx;
  const Eigen::VectorXd p = m->default_parameters();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int trial = 0; trial < 3; ++trial) {
    Eigen::VectorXd x(nx);
    for (int i = 0; i < nx; ++i) x[i] = U(rng);
    const Eigen::Vector3d wts(U(rng), U(rng), U(rng));
    double pos[3];
    Eigen::MatrixXd jac(3, nx), H(nx, nx);
    m->point_derivatives(0, x.data(), p.data(), pos, jac.data(), wts.data(), H.data());
    std::vector<double> ref(3 * m->point_names.size());
    m->point_positions(x.data(), p.data(), ref.data());
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(pos[a], ref[a], 1e-14);
    const double h = 1e-6;
    for (int k = 0; k < nx; ++k) {
      Eigen::VectorXd xp = x, xm = x;
      xp[k] += h;
      xm[k] -= h;
      std::vector<double> pp(ref.size()), pm(ref.size());
      m->point_positions(xp.data(), p.data(), pp.data());
      m->point_positions(xm.data(), p.data(), pm.data());
      for (int a = 0; a < 3; ++a)
        EXPECT_NEAR(jac(a, k), (pp[a] - pm[a]) / (2 * h), 1e-7) << model_name << " d pos_" << a << "/dx_" << k;
      // Column k of the weighted Hessian: the weighted Jacobian's change along x_k.
      Eigen::MatrixXd jp(3, nx), jm(3, nx);
      double dummy[3];
      m->point_derivatives(0, xp.data(), p.data(), dummy, jp.data(), nullptr, nullptr);
      m->point_derivatives(0, xm.data(), p.data(), dummy, jm.data(), nullptr, nullptr);
      const Eigen::VectorXd col = ((jp - jm).transpose() * wts) / (2 * h);
      EXPECT_LT((H.col(k) - col).cwiseAbs().maxCoeff(), 1e-6) << model_name << " Hessian column " << k;
    }
    EXPECT_LT((H - H.transpose()).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// A pendulum (L = 4 m) carried from hover at the origin; the task's end condition is added below.
nlohmann::json pendulum_task() {
  return nlohmann::json::parse(R"({
    "model": "quadrotor_pendulum",
    "model_parameters": {"m_p": 0.05, "L": 4.0},
    "horizon": {"T": 5.0, "intervals": 20},
    "integrator": {"type": "rk4", "substeps": 4},
    "bounds": {"state": {"V1": [50, 300], "V2": [50, 300], "V3": [50, 300], "V4": [50, 300],
                         "roll_p": [-1.45, 1.45], "pitch_p": [-1.45, 1.45]},
               "control": {"dV1": [-314, 314], "dV2": [-314, 314], "dV3": [-314, 314], "dV4": [-314, 314]}},
    "cost": {"control": {"weights": 1e-4, "integrated": true},
             "state": {"weights": {"wx": 1, "wy": 1, "wz": 1, "droll_p": 1, "dpitch_p": 1}}},
    "solver": {"tol": 1e-9, "constr_viol_tol": 1e-9, "max_iter": 500}
  })");
}

const char* kAtRest = R"({"vx": 0, "vy": 0, "vz": 0, "wx": 0, "wy": 0, "wz": 0,
                          "droll_p": 0, "dpitch_p": 0})";

Solution solve_with(const nlohmann::json& task_json, const char* method, const char* hessian,
                    Task* task_out) {
  nlohmann::json j = task_json;
  j["solver"]["method"] = method;
  j["solver"]["hessian"] = hessian;
  Task t = parse_task(j, QTRAJ_SOURCE_DIR);
  Solution s = solve(t.problem);
  if (task_out) *task_out = t;
  return s;
}

void expect_checked(const Task& t, const Solution& s, const char* what) {
  ASSERT_TRUE(is_success(s.status)) << what << ": " << to_string(s.status) << " " << s.message;
  const CheckReport r = check_solution(t.problem, s);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_LT(r.max_continuity_error, 1e-4) << what;
  EXPECT_LT(r.max_bound_violation, 1e-7) << what;
  EXPECT_LT(r.max_boundary_violation, 1e-7) << what;
}

}  // namespace

TEST(PointDerivatives, AerialManipulatorEndEffectorMatchesFiniteDifferences) {
  check_point_derivatives("aerial_manipulator", 3);
}

TEST(PointDerivatives, PendulumLoadMatchesFiniteDifferences) {
  check_point_derivatives("quadrotor_pendulum", 4);
}

TEST(NodeConstraintsFormat, TerminalPointsAndParameterConstraintsAreMapped) {
  nlohmann::json j = pendulum_task();
  j["terminal_state"] = {{"constrain", "listed"}, {"values", nlohmann::json::parse(kAtRest)},
                         {"points", {{"load", {3.0, 0.5, -4.0}}}}};
  const Task t = parse_task(j, QTRAJ_SOURCE_DIR);
  ASSERT_EQ(t.problem.terminal_points.size(), 1u);
  EXPECT_EQ(t.problem.terminal_points[0].point, 0);
  EXPECT_EQ(t.problem.terminal_points[0].target, Eigen::Vector3d(3.0, 0.5, -4.0));
  // The guess's goal moves the base by the load's offset: the hanging load starts at (0, 0, -4).
  EXPECT_NEAR(t.problem.guess.x(20, 0), 3.0, 1e-12);
  EXPECT_NEAR(t.problem.guess.x(20, 1), 0.5, 1e-12);
  EXPECT_NEAR(t.problem.guess.x(20, 2), 0.0, 1e-12);

  nlohmann::json k = pendulum_task();
  k["free_parameters"] = nlohmann::json::parse(R"({"t1": {"initial": 1.5, "bounds": [0.5, 4.5]},
                                                   "t2": {"initial": 3.0, "bounds": [0.5, 4.5]}})");
  k["cost"]["time_windows"] = nlohmann::json::parse(R"([
      {"point": "load", "target": [1, 0, -4], "time": "t1"},
      {"point": "load", "target": [1, 0, -4], "time": "t2"}])");
  k["parameter_constraints"] = nlohmann::json::parse(R"([{"terms": {"t2": 1, "t1": -1}, "lower": 1.0}])");
  const Task u = parse_task(k, QTRAJ_SOURCE_DIR);
  ASSERT_EQ(u.problem.parameter_constraints.size(), 1u);
  EXPECT_EQ(u.problem.parameter_constraints[0].coefficients, Eigen::Vector2d(-1.0, 1.0));
  EXPECT_EQ(u.problem.parameter_constraints[0].lower, 1.0);
  EXPECT_EQ(u.problem.parameter_constraints[0].upper, kInf);

  auto error_of = [](const nlohmann::json& bad) {
    try {
      parse_task(bad, QTRAJ_SOURCE_DIR);
    } catch (const std::exception& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  nlohmann::json b1 = j;
  b1["terminal_state"]["points"] = {{"tip", {1, 2, 3}}};
  EXPECT_NE(error_of(b1).find("terminal_state.points.tip"), std::string::npos) << error_of(b1);
  nlohmann::json b2 = j;
  b2["terminal_state"].erase("constrain");  // all states fixed: no room for the point
  EXPECT_NE(error_of(b2).find("terminal_state.points"), std::string::npos) << error_of(b2);
  nlohmann::json b3 = k;
  b3["parameter_constraints"][0]["terms"] = {{"t3", 1}};
  EXPECT_NE(error_of(b3).find("parameter_constraints[0].terms.t3"), std::string::npos) << error_of(b3);
  nlohmann::json b4 = k;
  b4["parameter_constraints"][0]["lower"] = 2.0;  // the initial values give 1.5
  EXPECT_NE(error_of(b4).find("parameter_constraints[0]"), std::string::npos) << error_of(b4);
  nlohmann::json b5 = k;
  b5["parameter_constraints"][0].erase("lower");
  EXPECT_NE(error_of(b5).find("parameter_constraints[0]"), std::string::npos) << error_of(b5);
}

TEST(TerminalPoint, PendulumLoadReachesItsTargetWithIpoptAndSqp) {
  nlohmann::json j = pendulum_task();
  j["terminal_state"] = {{"constrain", "listed"}, {"values", nlohmann::json::parse(kAtRest)},
                         {"points", {{"load", {3.0, 0.5, -4.0}}}}};
  Task ti, ts, tg;
  const Solution si = solve_with(j, "ipopt", "exact", &ti);
  const Solution ss = solve_with(j, "sqp", "exact", &ts);
  const Solution sg = solve_with(j, "sqp", "gauss-newton", &tg);
  expect_checked(ti, si, "ipopt exact");
  expect_checked(ts, ss, "sqp exact");
  expect_checked(tg, sg, "sqp gauss-newton");
  for (const Solution* s : {&si, &ss, &sg}) {
    const Eigen::VectorXd xJ = s->x.row(20).transpose();
    TerminalPoints tp(ti.problem);
    Eigen::Vector3d c;
    tp.evaluate(xJ.data(), c.data());
    EXPECT_LT(c.cwiseAbs().maxCoeff(), 1e-8);
  }
  // The base did not simply stay: the load was carried 3 m.
  EXPECT_GT(si.x(20, 0), 2.0);
  EXPECT_NEAR(ss.objective, si.objective, 1e-6 * std::abs(si.objective));
  EXPECT_NEAR(sg.objective, si.objective, 1e-6 * std::abs(si.objective));
  std::printf("[ terminal ] ipopt exact %d it %.3f s, sqp exact %d it %.3f s, sqp gn %d it %.3f s, obj %.9e\n",
              si.iterations, si.solve_time_s, ss.iterations, ss.solve_time_s, sg.iterations,
              sg.solve_time_s, si.objective);
}

TEST(ParameterConstraint, KeepsTwoTimeWindowsApartWithIpoptAndSqp) {
  nlohmann::json j = pendulum_task();
  j["terminal_state"] = {{"base", "hover"}, {"position", {2.0, 0.0, 0.0}}};
  // Both windows want the load at the same place: without the constraint they would coincide.
  j["free_parameters"] = nlohmann::json::parse(R"({"t1": {"initial": 1.5, "bounds": [1.0, 4.0]},
                                                   "t2": {"initial": 3.0, "bounds": [1.0, 4.0]}})");
  j["cost"]["time_windows"] = nlohmann::json::parse(R"([
      {"point": "load", "target": [1, 0, -4], "position_weight": 10, "time": "t1"},
      {"point": "load", "target": [1, 0, -4], "position_weight": 10, "time": "t2"}])");
  j["parameter_constraints"] = nlohmann::json::parse(R"([{"terms": {"t2": 1, "t1": -1}, "lower": 1.2}])");
  Task ti, ts;
  const Solution si = solve_with(j, "ipopt", "exact", &ti);
  const Solution ss = solve_with(j, "sqp", "gauss-newton", &ts);
  expect_checked(ti, si, "ipopt exact");
  expect_checked(ts, ss, "sqp gauss-newton");
  for (const Solution* s : {&si, &ss}) {
    const double gap = s->free_parameters[1] - s->free_parameters[0];
    EXPECT_GE(gap, 1.2 - 1e-8);
    EXPECT_LT(gap, 1.2 + 1e-5);  // active: the windows would rather be closer
  }
  EXPECT_NEAR(ss.objective, si.objective, 1e-6 * std::abs(si.objective));
  EXPECT_NEAR(ss.free_parameters[0], si.free_parameters[0], 1e-4);
  std::printf("[ params   ] t1 %.6f t2 %.6f; ipopt %d it %.3f s, sqp %d it %.3f s\n",
              si.free_parameters[0], si.free_parameters[1], si.iterations, si.solve_time_s,
              ss.iterations, ss.solve_time_s);
}

// An obstacle on the load: the pendulum's load, hanging 4 m below the quadrotor, must pass a ball
// that lies on its straight path (the quadrotor itself flies well above it; the guess's load goes
// through the ball, off its centre). Without the obstacle
// the load goes through the ball; with it, both NLP methods keep it outside at every node, and
// the independent check (which evaluates the point with the model's own kinematics) agrees.
TEST(PointObstacle, PendulumLoadAvoidsABallOnItsPath) {
  nlohmann::json j = pendulum_task();
  j["horizon"]["T"] = 6.0;
  j["terminal_state"] = {{"base", "hover"}, {"position", {6.0, 0.0, 0.0}}};
  const nlohmann::json ball = {{"center", {3.0, 0.3, -4.2}}, {"radius", 1.0}, {"point", "load"}};
  // Reference: no obstacle; the load passes through the ball's centre region.
  {
    Task t;
    const Solution s = solve_with(j, "sqp", "gauss-newton", &t);
    ASSERT_TRUE(is_success(s.status)) << s.message;
    OcpProblem with_ball = t.problem;
    Ellipsoid e;
    e.center = Eigen::Vector3d(3.0, 0.3, -4.2);
    e.A = Eigen::Matrix3d::Identity();
    e.point = 0;
    with_ball.obstacles.push_back(e);
    const CheckReport r = check_solution(with_ball, s);
    ASSERT_TRUE(r.ok) << r.message;
    EXPECT_LT(r.min_obstacle_margin, -0.5) << "the unconstrained load should cross the ball";
  }
  j["obstacles"] = nlohmann::json::array({ball});
  Task ti, ts;
  const Solution si = solve_with(j, "ipopt", "limited-memory", &ti);
  const Solution ss = solve_with(j, "sqp", "gauss-newton", &ts);
  ASSERT_EQ(ti.problem.obstacles.size(), 1u);
  EXPECT_EQ(ti.problem.obstacles[0].point, 0);
  for (const auto* p : {&si, &ss}) {
    const Task& t = p == &si ? ti : ts;
    expect_checked(t, *p, p == &si ? "ipopt limited-memory" : "sqp gauss-newton");
    const CheckReport r = check_solution(t.problem, *p);
    EXPECT_GT(r.min_obstacle_margin, -1e-7);
    EXPECT_LT(p->constraint_violation, 1e-6);
  }
  EXPECT_NEAR(ss.objective, si.objective, 1e-5 * std::abs(si.objective));
  std::printf("[ obstacle ] load ball: ipopt %d it %.3f s obj %.9e, sqp %d it %.3f s obj %.9e\n",
              si.iterations, si.solve_time_s, si.objective, ss.iterations, ss.solve_time_s, ss.objective);
}

// The obstacle rows' derivatives on a model point: gradient and multiplier-weighted Hessian
// against finite differences of the values and gradients (the manipulator's end effector).
TEST(PointObstacle, DerivativesMatchFiniteDifferences) {
  OcpProblem p;
  p.model = "aerial_manipulator";
  const ModelInfo* m = find_model(p.model);
  ASSERT_NE(m, nullptr);
  p.model_parameters = m->default_parameters();
  Ellipsoid a, b;
  a.center = Eigen::Vector3d(0.5, -0.2, -0.8);
  a.A = Eigen::Vector3d(1.0, 4.0, 0.5).asDiagonal();
  a.point = 0;
  b.center = Eigen::Vector3d(1.0, 1.0, 1.0);  // on the vehicle position
  p.obstacles = {a, b};
  const Obstacles obs(p);
  ASSERT_TRUE(obs.on_points());
  const int nx = m->nx;
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Eigen::VectorXd x(nx);
  for (int i = 0; i < nx; ++i) x[i] = U(rng);
  Eigen::Vector2d h;
  Eigen::MatrixXd G(2, nx);
  obs.evaluate(3, x.data(), h.data(), &G);
  const Eigen::Vector2d mult(0.7, -1.3);
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(nx, nx);
  obs.add_hessian(3, x.data(), mult.data(), 2.0, H);
  const double eps = 1e-6;
  for (int k = 0; k < nx; ++k) {
    Eigen::VectorXd xp = x, xm = x;
    xp[k] += eps;
    xm[k] -= eps;
    Eigen::Vector2d hp, hm;
    Eigen::MatrixXd Gp(2, nx), Gm(2, nx);
    obs.evaluate(3, xp.data(), hp.data(), &Gp);
    obs.evaluate(3, xm.data(), hm.data(), &Gm);
    EXPECT_LT((G.col(k) - (hp - hm) / (2 * eps)).cwiseAbs().maxCoeff(), 1e-6) << "gradient, x_" << k;
    const Eigen::VectorXd col = 2.0 * (Gp - Gm).transpose() * mult / (2 * eps);
    EXPECT_LT((H.col(k) - col).cwiseAbs().maxCoeff(), 1e-5) << "Hessian column " << k;
  }
  EXPECT_GT(G.row(0).tail(12).cwiseAbs().maxCoeff(), 1e-3);  // the arm's joints move the point
  EXPECT_EQ(G.row(1).tail(nx - 3).cwiseAbs().maxCoeff(), 0.0);  // the vehicle row: x, y, z only
}
