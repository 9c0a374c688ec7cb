// The running cost's least-squares form and its Gauss-Newton Hessian (running_cost_residuals,
// running_cost_gauss_newton in solver/shooting_integrator.hpp; the integrators' virtual):
//   - sum_i r_i^2 is running_cost() itself, for every kind of term;
//   - where all residuals vanish the Gauss-Newton Hessian is the exact Hessian of the node's
//     rectangle-rule cost h L(x_j, u_j, p, t_j) (finite differences of its AD gradient), free
//     parameters (T, a window's centre time, a model parameter) included;
//   - RK4 (fixed- and run-time-size AD) and CVODES return the same blocks;
//   - with quadratic weights only it is the former Gauss-Newton Hessian, 2 h diag(W, C).
#include <cmath>
#include <memory>
#include <random>
#include <string>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "models/aerial_manipulator.hpp"
#include "models/quadrotor.hpp"
#include "models/quadrotor_pendulum.hpp"
#include "solver/cvodes_integrator.hpp"
#include "solver/rk4_integrator.hpp"
#include "tests/model_parameters.hpp"

namespace qtraj {
namespace {

using models::AerialManipulator;
using models::Quadrotor;
using models::QuadrotorPendulum;

using test::default_parameters;
using test::parameter_index;

// h L(x, u, p, t_j) and its gradient over z = [x, u, p_free] by forward AD (T = p_free's horizon
// entry when free, so h and t_j depend on it).
template <class Model>
double node_cost(const Model& model, const IntervalSetup& s, int j, const Eigen::VectorXd& z,
                 Eigen::VectorXd* grad) {
  const int nx = Model::nx, nu = Model::nu, np = static_cast<int>(s.free_model_index.size());
  const int nz = nx + nu + np;
  std::vector<Ad> za(nz), pm(s.model_parameters.size());
  for (int i = 0; i < nz; ++i) za[i] = Ad(z[i], nz, i);
  Ad T;
  bind_parameters(s, za.data() + nx + nu, T, pm.data());
  const Ad h = T / static_cast<double>(s.intervals);
  const Ad t = h * static_cast<double>(j);
  const Ad c = h * running_cost(model, s, za.data(), za.data() + nx, pm.data(), za.data() + nx + nu, t);
  if (grad) {
    *grad = Eigen::VectorXd::Zero(nz);
    if (c.derivatives().size() == nz) *grad = c.derivatives();
  }
  return c.value();
}

template <class Model>
Eigen::MatrixXd fd_hessian(const Model& model, const IntervalSetup& s, int j, const Eigen::VectorXd& z) {
  const int nz = static_cast<int>(z.size());
  Eigen::MatrixXd H(nz, nz);
  Eigen::VectorXd gp, gm;
  for (int k = 0; k < nz; ++k) {
    const double e = 1e-6 * std::max(1.0, std::abs(z[k]));
    Eigen::VectorXd zp = z, zm = z;
    zp[k] += e;
    zm[k] -= e;
    node_cost(model, s, j, zp, &gp);
    node_cost(model, s, j, zm, &gm);
    H.col(k) = (gp - gm) / (2.0 * e);
  }
  return 0.5 * (H + H.transpose());
}

// Sum of squared residuals against running_cost at (x, u, p_free, t), in doubles.
template <class Model>
void expect_sum_of_squares(const Model& model, const IntervalSetup& s, const Eigen::VectorXd& x,
                           const Eigen::VectorXd& u, const Eigen::VectorXd& pf, double t) {
  double T = 0.0;
  std::vector<double> pm(s.model_parameters.size());
  bind_parameters(s, pf.data(), T, pm.data());
  const double L = running_cost(model, s, x.data(), u.data(), pm.data(), pf.data(), t);
  double sum = 0.0;
  int n = 0;
  running_cost_residuals(model, s, x.data(), u.data(), pm.data(), pf.data(), t, [&](double r) {
    sum += r * r;
    ++n;
  });
  EXPECT_GT(n, 0);
  EXPECT_GT(L, 0.0);
  EXPECT_NEAR(sum, L, 1e-12 * std::max(1.0, L)) << "t = " << t;
}

// Every kind of running-cost term on point 0, with random weights and references.
template <class Model>
void add_all_terms(IntervalSetup& s, std::mt19937& rng, int window_free_index) {
  std::uniform_real_distribution<double> w(0.1, 2.0), r(-1.0, 1.0);
  auto& c = s.cost;
  c.state_weights = Eigen::VectorXd::Zero(Model::nx);
  c.state_reference = Eigen::VectorXd::Zero(Model::nx);
  for (int i = 0; i < Model::nx; i += 2) {
    c.state_weights[i] = w(rng);
    c.state_reference[i] = r(rng);
  }
  c.control_weights = Eigen::VectorXd::Constant(Model::nu, 1e-3);
  c.control_reference = Eigen::VectorXd::Constant(Model::nu, 0.5);
  TimeWindowCost tw;
  tw.target = Eigen::Vector3d(r(rng), r(rng), r(rng) - 1.0);
  tw.position_weights = Eigen::Vector3d(w(rng), w(rng), w(rng));
  tw.velocity_weights = Eigen::Vector3d(w(rng), 0.0, w(rng));
  tw.rho = 2.0;
  tw.center_time = 1.7;
  c.time_windows.push_back(tw);
  tw.free_index = window_free_index;
  tw.target.x() += 0.5;
  c.time_windows.push_back(tw);
  PointTrackingCost line;
  line.times = {0.5, 1.5, 3.0};
  line.points = {Eigen::Vector3d(0, 0, -1), Eigen::Vector3d(1, 0, -1), Eigen::Vector3d(1, 1, -1.5)};
  line.position_weights = Eigen::Vector3d(w(rng), w(rng), w(rng));
  line.velocity_weights = Eigen::Vector3d(w(rng), w(rng), 0.0);
  line.active_from = 0.2;
  line.active_to = 3.5;
  c.point_tracking.push_back(line);
  PointTrackingCost circle;
  circle.path = PointTrackingCost::Path::kCircle;
  circle.center = Eigen::Vector3d(0.3, -0.2, -1.1);
  circle.e1 = Eigen::Vector3d::UnitX();
  circle.e2 = -Eigen::Vector3d::UnitZ();
  circle.radius = 0.2;
  circle.rate = 1.5;
  circle.phase = 0.4;
  circle.position_weights = Eigen::Vector3d::Constant(w(rng));
  circle.velocity_weights = Eigen::Vector3d::Constant(w(rng));
  circle.active_from = 1.0;
  c.point_tracking.push_back(circle);
}

// A random but physically sensible state: hover, perturbed position, attitude and rates.
template <class Model>
Eigen::VectorXd random_state(const Model& model, const Eigen::VectorXd& p, std::mt19937& rng) {
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  Eigen::VectorXd x(Model::nx);
  model.hover_state(p.data(), x.data());
  for (int i = 0; i < Model::nx; ++i) x[i] += 0.1 * uni(rng);
  return x;
}

// Zero residuals at z: every reference moved onto the current value (state and control
// references, window targets, polyline points); velocities zero where a velocity is weighted
// against zero; the circle placed through the point at t_j, its velocity unweighted.
template <class Model>
void zero_residuals(const Model& model, IntervalSetup& s, Eigen::VectorXd& x,
                    const Eigen::VectorXd& u, const Eigen::VectorXd& pf, int j) {
  auto& c = s.cost;
  double T = 0.0;
  std::vector<double> pm(s.model_parameters.size());
  bind_parameters(s, pf.data(), T, pm.data());
  const double t = j * T / s.intervals;
  // At rest: the point velocity is zero.
  model.hover_state(pm.data(), x.data());
  for (int i = 0; i < 3; ++i) x[i] += 0.3 * (i + 1);
  c.state_reference = x;
  c.control_reference = u;
  double pos[3], vel[3];
  model.point_kinematics(0, x.data(), pm.data(), pos, vel);
  const Eigen::Vector3d P(pos[0], pos[1], pos[2]);
  for (auto& w : c.time_windows) w.target = P;
  auto& line = c.point_tracking[0];
  for (auto& q : line.points) q = P;
  auto& circle = c.point_tracking[1];
  circle.velocity_weights.setZero();
  const double phi = circle.phase + circle.rate * (t - circle.active_from);
  circle.center = P - circle.radius * (std::cos(phi) * circle.e1 + std::sin(phi) * circle.e2);
  ASSERT_NEAR(Eigen::Vector3d(vel[0], vel[1], vel[2]).norm(), 0.0, 1e-12);
}

template <class Model, class Integrator>
void check_gauss_newton_is_exact_hessian_at_zero_residual(const Model& model, IntervalSetup s,
                                                          const Eigen::VectorXd& pf0, int j,
                                                          unsigned seed) {
  std::mt19937 rng(seed);
  const int nx = Model::nx, nu = Model::nu, np = static_cast<int>(pf0.size());
  const int nz = nx + nu + np;
  Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
  Eigen::VectorXd u = Eigen::VectorXd::Constant(nu, 0.7);
  zero_residuals(model, s, x, u, pf0, j);
  Eigen::VectorXd z(nz);
  z << x, u, pf0;
  Eigen::VectorXd g;
  const double l = node_cost(model, s, j, z, &g);
  ASSERT_LT(l, 1e-20);
  ASSERT_LT(g.lpNorm<Eigen::Infinity>(), 1e-10);
  Integrator integ(model, s);
  Eigen::MatrixXd H(nz, nz);
  ASSERT_TRUE(integ.running_cost_gauss_newton(j, x.data(), u.data(), pf0.data(), H));
  const Eigen::MatrixXd Hfd = fd_hessian(model, s, j, z);
  const double scale = Hfd.cwiseAbs().maxCoeff();
  ASSERT_GT(scale, 0.0);
  EXPECT_LT((H - Hfd).cwiseAbs().maxCoeff(), 1e-6 * scale)
      << "GN\n" << H.bottomRows(np) << "\nFD\n" << Hfd.bottomRows(np);
  EXPECT_GT(H.topLeftCorner(3, 3).norm(), 0.0);
  EXPECT_LT((H - H.transpose()).cwiseAbs().maxCoeff(), 1e-12 * scale);
  EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(H).eigenvalues().minCoeff(), -1e-10 * scale);
}

// The node residuals r(z) in doubles (t_j = j T / J with T from z when free).
template <class Model>
Eigen::VectorXd node_residuals(const Model& model, const IntervalSetup& s, int j, const Eigen::VectorXd& z) {
  const int nx = Model::nx, nu = Model::nu;
  double T = 0.0;
  std::vector<double> pm(s.model_parameters.size());
  bind_parameters(s, z.data() + nx + nu, T, pm.data());
  std::vector<double> r;
  running_cost_residuals(model, s, z.data(), z.data() + nx, pm.data(), z.data() + nx + nu,
                         j * T / s.intervals, [&](double v) { r.push_back(v); });
  return Eigen::Map<Eigen::VectorXd>(r.data(), static_cast<Eigen::Index>(r.size()));
}

// Away from zero residuals: H = 2 h J^T J with J by central differences of the residuals, so
// every derivative of the residuals is checked (a window's centre time and T in particular, whose
// curvature vanishes with the residuals).
template <class Model, class Integrator>
void check_against_finite_difference_jacobian(const Model& model, const IntervalSetup& s,
                                              const Eigen::VectorXd& pf, int j, unsigned seed) {
  std::mt19937 rng(seed);
  const int nx = Model::nx, nu = Model::nu, np = static_cast<int>(pf.size());
  const int nz = nx + nu + np;
  Eigen::VectorXd z(nz);
  z << random_state(model, s.model_parameters, rng), Eigen::VectorXd::Random(nu), pf;
  const Eigen::VectorXd r0 = node_residuals(model, s, j, z);
  Eigen::MatrixXd Jr(r0.size(), nz);
  for (int k = 0; k < nz; ++k) {
    const double e = 1e-6 * std::max(1.0, std::abs(z[k]));
    Eigen::VectorXd zp = z, zm = z;
    zp[k] += e;
    zm[k] -= e;
    Jr.col(k) = (node_residuals(model, s, j, zp) - node_residuals(model, s, j, zm)) / (2.0 * e);
  }
  double T = 0.0;
  std::vector<double> pm(s.model_parameters.size());
  bind_parameters(s, pf.data(), T, pm.data());
  const Eigen::MatrixXd Hfd = 2.0 * (T / s.intervals) * Jr.transpose() * Jr;
  Integrator integ(model, s);
  Eigen::MatrixXd H(nz, nz);
  ASSERT_TRUE(integ.running_cost_gauss_newton(j, z.data(), z.data() + nx, pf.data(), H));
  const double scale = Hfd.cwiseAbs().maxCoeff();
  EXPECT_LT((H - Hfd).cwiseAbs().maxCoeff(), 1e-6 * scale)
      << "GN\n" << H.bottomRows(np) << "\nFD\n" << Hfd.bottomRows(np);
  // The free parameters' curvature and their coupling with the state are there.
  for (int k = 0; k < np; ++k) {
    EXPECT_GT(H(nx + nu + k, nx + nu + k), 1e-8 * scale) << "free parameter " << k;
    EXPECT_GT(H.row(nx + nu + k).head(nx).norm(), 1e-8 * scale) << "free parameter " << k;
  }
}

std::shared_ptr<const AerialManipulator> manipulator() {
  std::string err;
  auto m = AerialManipulator::load(AerialManipulator::default_urdf_path(),
                                   AerialManipulator::default_mount(), &err);
  EXPECT_TRUE(m) << err;
  return m;
}

IntervalSetup base_setup(const Eigen::VectorXd& p, int intervals, double horizon) {
  IntervalSetup s;
  s.intervals = intervals;
  s.horizon = horizon;
  s.model_parameters = p;
  s.integrator.substeps = 2;
  s.integrator.rtol = s.integrator.atol = 1e-8;
  return s;
}

}  // namespace

TEST(RunningCostResiduals, SumOfSquaresIsTheRunningCost) {
  std::mt19937 rng(3);
  {
    const QuadrotorPendulum model;
    IntervalSetup s = base_setup(default_parameters(model), 10, 4.0);
    s.free_model_index = {FreeParameter::kHorizon, FreeParameter::kCostOnly};
    add_all_terms<QuadrotorPendulum>(s, rng, 1);
    Eigen::VectorXd pf(2);
    pf << 4.0, 2.2;
    for (double t : {0.0, 0.3, 1.0, 1.9, 2.5, 3.7}) {
      const Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
      Eigen::VectorXd u = Eigen::VectorXd::Random(4);
      expect_sum_of_squares(model, s, x, u, pf, t);
    }
  }
  auto m = manipulator();
  ASSERT_TRUE(m);
  IntervalSetup s = base_setup(default_parameters(*m), 20, 8.0);
  s.free_model_index = {FreeParameter::kCostOnly};
  add_all_terms<AerialManipulator>(s, rng, 0);
  Eigen::VectorXd pf(1);
  pf << 2.5;
  for (double t : {0.0, 1.2, 2.4, 3.2, 6.0}) {
    const Eigen::VectorXd x = random_state(*m, s.model_parameters, rng);
    Eigen::VectorXd u = Eigen::VectorXd::Random(AerialManipulator::nu);
    expect_sum_of_squares(*m, s, x, u, pf, t);
  }
}

TEST(RunningCostGaussNewton, ExactHessianAtZeroResidualPendulum) {
  // Free T, a window's centre time and the rod length L (moves the load point).
  const QuadrotorPendulum model;
  IntervalSetup s = base_setup(default_parameters(model), 10, 4.0);
  s.free_model_index = {FreeParameter::kHorizon, FreeParameter::kCostOnly, parameter_index(model, "L")};
  ASSERT_GE(s.free_model_index[2], 0);
  std::mt19937 rng(5);
  add_all_terms<QuadrotorPendulum>(s, rng, 1);
  Eigen::VectorXd pf(3);
  pf << 4.0, 2.3, 3.5;
  for (int j : {3, 5}) {
    check_gauss_newton_is_exact_hessian_at_zero_residual<QuadrotorPendulum, Rk4Integrator<QuadrotorPendulum>>(
        model, s, pf, j, 11 + j);
    check_gauss_newton_is_exact_hessian_at_zero_residual<QuadrotorPendulum, Rk4Integrator<QuadrotorPendulum, 27>>(
        model, s, pf, j, 11 + j);
    check_gauss_newton_is_exact_hessian_at_zero_residual<QuadrotorPendulum, CvodesIntegrator<QuadrotorPendulum>>(
        model, s, pf, j, 11 + j);
  }
}

TEST(RunningCostGaussNewton, ExactHessianAtZeroResidualManipulator) {
  // The pick-and-place shape: two windows, one with a free centre time, plus T free.
  auto m = manipulator();
  ASSERT_TRUE(m);
  IntervalSetup s = base_setup(default_parameters(*m), 20, 8.0);
  s.free_model_index = {FreeParameter::kHorizon, FreeParameter::kCostOnly};
  std::mt19937 rng(7);
  add_all_terms<AerialManipulator>(s, rng, 1);
  Eigen::VectorXd pf(2);
  pf << 8.0, 2.9;
  check_gauss_newton_is_exact_hessian_at_zero_residual<AerialManipulator, Rk4Integrator<AerialManipulator>>(
      *m, s, pf, 6, 13);
  check_gauss_newton_is_exact_hessian_at_zero_residual<AerialManipulator,
                                                       Rk4Integrator<AerialManipulator, 36>>(*m, s, pf, 7, 13);
}

TEST(RunningCostGaussNewton, JacobianAgainstFiniteDifferences) {
  {
    const QuadrotorPendulum model;
    IntervalSetup s = base_setup(default_parameters(model), 10, 4.0);
    s.free_model_index = {FreeParameter::kHorizon, FreeParameter::kCostOnly, parameter_index(model, "L")};
    std::mt19937 rng(15);
    add_all_terms<QuadrotorPendulum>(s, rng, 1);
    Eigen::VectorXd pf(3);
    pf << 4.0, 2.3, 3.5;
    check_against_finite_difference_jacobian<QuadrotorPendulum, Rk4Integrator<QuadrotorPendulum, 27>>(
        model, s, pf, 4, 17);
    check_against_finite_difference_jacobian<QuadrotorPendulum, CvodesIntegrator<QuadrotorPendulum>>(
        model, s, pf, 6, 19);
  }
  auto m = manipulator();
  ASSERT_TRUE(m);
  IntervalSetup s = base_setup(default_parameters(*m), 20, 8.0);
  s.free_model_index = {FreeParameter::kCostOnly, FreeParameter::kCostOnly};
  std::mt19937 rng(21);
  add_all_terms<AerialManipulator>(s, rng, 0);
  s.cost.time_windows[0].free_index = 1;
  Eigen::VectorXd pf(2);
  pf << 2.9, 2.0;
  check_against_finite_difference_jacobian<AerialManipulator, Rk4Integrator<AerialManipulator>>(
      *m, s, pf, 6, 23);
}

TEST(RunningCostGaussNewton, IntegratorsAgreeAwayFromZeroResidual) {
  // Away from zero residuals the GN Hessian is not the exact one, but every integrator returns
  // the same 2 h J^T J.
  const QuadrotorPendulum model;
  IntervalSetup s = base_setup(default_parameters(model), 10, 4.0);
  s.free_model_index = {FreeParameter::kHorizon, FreeParameter::kCostOnly};
  std::mt19937 rng(9);
  add_all_terms<QuadrotorPendulum>(s, rng, 1);
  Eigen::VectorXd pf(2);
  pf << 4.0, 2.3;
  Rk4Integrator<QuadrotorPendulum> dyn(model, s);
  Rk4Integrator<QuadrotorPendulum, 26> fixed(model, s);
  CvodesIntegrator<QuadrotorPendulum> cv(model, s);
  ASSERT_TRUE(cv.ok()) << cv.message();
  Eigen::MatrixXd H1(26, 26), H2(26, 26), H3(26, 26);
  const Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
  const Eigen::VectorXd u = Eigen::VectorXd::Random(4);
  ASSERT_TRUE(dyn.running_cost_gauss_newton(4, x.data(), u.data(), pf.data(), H1));
  ASSERT_TRUE(fixed.running_cost_gauss_newton(4, x.data(), u.data(), pf.data(), H2));
  ASSERT_TRUE(cv.running_cost_gauss_newton(4, x.data(), u.data(), pf.data(), H3));
  EXPECT_LT((H1 - H2).cwiseAbs().maxCoeff(), 1e-12 * H1.cwiseAbs().maxCoeff());
  EXPECT_LT((H1 - H3).cwiseAbs().maxCoeff(), 1e-12 * H1.cwiseAbs().maxCoeff());
  // Wrong sizes are refused.
  Eigen::MatrixXd bad(25, 25);
  EXPECT_FALSE(dyn.running_cost_gauss_newton(4, x.data(), u.data(), pf.data(), bad));
}

TEST(RunningCostGaussNewton, QuadraticWeightsGiveTheDiagonalBlocks) {
  // The quadrotor (no point kinematics): 2 h diag(W) on x, 2 h diag(C) on u, nothing on T.
  const Quadrotor model;
  IntervalSetup s = base_setup(default_parameters(model), 20, 8.0);
  s.free_model_index = {FreeParameter::kHorizon};
  s.cost.state_weights = Eigen::VectorXd::LinSpaced(16, 0.0, 3.0);
  s.cost.state_reference = Eigen::VectorXd::Constant(16, 0.25);
  s.cost.control_weights = Eigen::VectorXd::Constant(4, 0.01);
  Rk4Integrator<Quadrotor, 21> integ(model, s);
  Eigen::VectorXd x = Eigen::VectorXd::Random(16), u = Eigen::VectorXd::Random(4), pf(1);
  pf << 6.0;
  Eigen::MatrixXd H(21, 21);
  ASSERT_TRUE(integ.running_cost_gauss_newton(3, x.data(), u.data(), pf.data(), H));
  Eigen::VectorXd d(21);
  d << s.cost.state_weights, s.cost.control_weights, 0.0;
  const Eigen::MatrixXd expected = (2.0 * 6.0 / 20 * d).asDiagonal();
  EXPECT_LT((H - expected).cwiseAbs().maxCoeff(), 1e-14);
}

}  // namespace qtraj
