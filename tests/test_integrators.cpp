// Integrators against a tight-tolerance reference and closed forms; Jacobians against finite
// differences of the values.
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "models/quadrotor.hpp"
#include "models/quadrotor_pendulum.hpp"
#include "solver/cvodes_integrator.hpp"
#include "solver/model_registry.hpp"
#include "solver/reference_integrator.hpp"
#if __has_include("solver/rk4_integrator.hpp")
#include "solver/rk4_integrator.hpp"
#include "tests/model_parameters.hpp"
#define QTRAJ_TEST_RK4 1
#endif

namespace qtraj {
namespace {

using models::Quadrotor;
using models::QuadrotorPendulum;
using models::QuadrotorPendulumGrasp;

template <class Model>
ModelInfo describe(const Model& model) {
  ModelInfo info;
  info.name = "test";
  info.nx = Model::nx;
  info.nu = Model::nu;
  info.parameters = model.parameters();
  info.dynamics = [model](const double* x, const double* u, const double* p, double t,
                          double* xdot) { model.dynamics(x, u, p, t, xdot); };
  return info;
}

using test::default_parameters;
using test::parameter_index;

template <class Model>
IntervalSetup make_setup(const Model& model, int intervals, double horizon, double tol) {
  IntervalSetup s;
  s.intervals = intervals;
  s.horizon = horizon;
  s.model_parameters = default_parameters(model);
  s.integrator.type = IntegratorType::kCvodes;
  s.integrator.rtol = tol;
  s.integrator.atol = tol;
  s.integrator.max_steps = 100000;
  return s;
}

// A running cost exercising every term (state tracking, control effort).
template <class Model>
void add_running_cost(IntervalSetup& s, std::mt19937& rng) {
  std::uniform_real_distribution<double> w(0.1, 2.0), r(-1.0, 1.0);
  s.cost.state_weights = Eigen::VectorXd::Zero(Model::nx);
  s.cost.state_reference = Eigen::VectorXd::Zero(Model::nx);
  for (int i = 0; i < 12; ++i) {
    s.cost.state_weights[i] = w(rng);
    s.cost.state_reference[i] = r(rng);
  }
  s.cost.control_weights = Eigen::VectorXd::Constant(Model::nu, 1e-3);
}

template <class Model>
Eigen::VectorXd random_state(const Model& model, const Eigen::VectorXd& p, std::mt19937& rng) {
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  Eigen::VectorXd x(Model::nx);
  model.hover_state(p.data(), x.data());
  for (int i = 0; i < 3; ++i) x[i] = uni(rng);
  for (int i = 3; i < 6; ++i) x[i] = 0.4 * uni(rng);
  for (int i = 6; i < 9; ++i) x[i] = uni(rng);
  for (int i = 9; i < 12; ++i) x[i] = 0.5 * uni(rng);
  for (int i = Model::nx - 4; i < Model::nx; ++i) x[i] *= 1.0 + 0.05 * uni(rng);
  if constexpr (Model::nx == 20) {
    for (int i = 12; i < 14; ++i) x[i] = 0.5 * uni(rng);
    for (int i = 14; i < 16; ++i) x[i] = 0.5 * uni(rng);
  }
  return x;
}

Eigen::VectorXd random_control(int nu, std::mt19937& rng) {
  std::uniform_real_distribution<double> uni(-20.0, 20.0);
  Eigen::VectorXd u(nu);
  for (int k = 0; k < nu; ++k) u[k] = uni(rng);
  return u;
}

double relative_error(const Eigen::VectorXd& a, const Eigen::VectorXd& ref) {
  return (a - ref).lpNorm<Eigen::Infinity>() / std::max(1.0, ref.lpNorm<Eigen::Infinity>());
}

// ---------------------------------------------------------------------------------------------
// The compiled-in vector kernels give the library's results (all operations CVODES and ARKODE use).
constexpr int kOpsTestLength = 23;

void check_optimized_ops(bool (*install)(N_Vector)) {
  sun::Context ctx;
  ASSERT_TRUE(ctx.ok());
  const int n = kOpsTestLength, nv = 3;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uni(-2.0, 2.0);
  // lib[k] use the library's kernels, opt[k] the optimised ones; same contents.
  std::vector<sun::Vector> lib, opt;
  sun::Vector proto = sun::make_serial_vector(n, ctx);
  ASSERT_TRUE(proto);
  sun::Vector fast_proto = sun::make_serial_vector(n, ctx);
  ASSERT_TRUE(install(fast_proto.get()));
  N_VEnableFusedOps_Serial(proto.get(), SUNTRUE);
  for (int k = 0; k < 3 * nv + 3; ++k) {
    lib.emplace_back(N_VClone(proto.get()));
    opt.emplace_back(N_VClone(fast_proto.get()));
    for (int i = 0; i < n; ++i) {
      const double v = (i % 5 == 0) ? 0.5 * (k + 1) : uni(rng);  // some entries hit compare's threshold
      sun::data(lib[k])[i] = sun::data(opt[k])[i] = v;
    }
  }
  auto same = [&](int k) {
    for (int i = 0; i < n; ++i)
      if (std::abs(sun::data(lib[k])[i] - sun::data(opt[k])[i]) > 1e-14 * (1.0 + std::abs(sun::data(lib[k])[i])))
        return false;
    return true;
  };
  auto both = [&](auto op) { op(lib); op(opt); };
  auto V = [](std::vector<sun::Vector>& v, int k) { return v[k].get(); };
  both([&](auto& v) { N_VLinearSum(0.7, V(v, 0), -1.3, V(v, 1), V(v, 2)); });
  EXPECT_TRUE(same(2));
  both([&](auto& v) { N_VLinearSum(1.0, V(v, 2), 2.0, V(v, 1), V(v, 2)); });  // z aliases x
  EXPECT_TRUE(same(2));
  both([&](auto& v) { N_VProd(V(v, 0), V(v, 1), V(v, 3)); });
  EXPECT_TRUE(same(3));
  both([&](auto& v) { N_VDiv(V(v, 0), V(v, 1), V(v, 3)); });
  EXPECT_TRUE(same(3));
  both([&](auto& v) { N_VScale(-2.5, V(v, 3), V(v, 3)); });
  EXPECT_TRUE(same(3));
  both([&](auto& v) { N_VAbs(V(v, 0), V(v, 4)); });
  EXPECT_TRUE(same(4));
  both([&](auto& v) { N_VInv(V(v, 4), V(v, 5)); });
  EXPECT_TRUE(same(5));
  both([&](auto& v) { N_VAddConst(V(v, 1), 0.25, V(v, 5)); });
  EXPECT_TRUE(same(5));
  both([&](auto& v) { N_VCompare(1.0, V(v, 1), V(v, 6)); });  // v[1] has entries equal to 1
  EXPECT_TRUE(same(6));
  EXPECT_NEAR(N_VDotProd(V(lib, 0), V(lib, 1)), N_VDotProd(V(opt, 0), V(opt, 1)), 1e-13);
  EXPECT_EQ(N_VMaxNorm(V(lib, 1)), N_VMaxNorm(V(opt, 1)));
  EXPECT_NEAR(N_VWrmsNorm(V(lib, 0), V(lib, 4)), N_VWrmsNorm(V(opt, 0), V(opt, 4)), 1e-13);
  EXPECT_NEAR(N_VWSqrSumLocal(V(lib, 0), V(lib, 4)), N_VWSqrSumLocal(V(opt, 0), V(opt, 4)), 1e-12);
  double c[nv] = {0.3, -1.1, 2.0};
  auto arr = [&](std::vector<sun::Vector>& v, int first, N_Vector* out) {
    for (int k = 0; k < nv; ++k) out[k] = v[first + k].get();
  };
  both([&](auto& v) {
    N_Vector X[nv];
    arr(v, 0, X);
    N_VLinearCombination(nv, c, X, X[0]);  // z aliases X[0], as CVODES does
  });
  EXPECT_TRUE(same(0));
  both([&](auto& v) {
    N_Vector Y[nv], Z[nv];
    arr(v, 3, Y);
    arr(v, 6, Z);
    N_VScaleAddMulti(nv, c, V(v, 1), Y, Z);
  });
  for (int k = 6; k < 9; ++k) EXPECT_TRUE(same(k)) << k;
  {
    double dl[nv], dop[nv];
    N_Vector Yl[nv], Yo[nv];
    arr(lib, 3, Yl);
    arr(opt, 3, Yo);
    N_VDotProdMulti(nv, V(lib, 2), Yl, dl);
    N_VDotProdMulti(nv, V(opt, 2), Yo, dop);
    for (int k = 0; k < nv; ++k) EXPECT_NEAR(dl[k], dop[k], 1e-12);
  }
  both([&](auto& v) {
    N_Vector X[nv], Y[nv], Z[nv];
    arr(v, 0, X);
    arr(v, 3, Y);
    arr(v, 6, Z);
    N_VLinearSumVectorArray(nv, 0.5, X, -2.0, Y, Z);
    N_VScaleVectorArray(nv, c, Z, Y);
  });
  for (int k = 3; k < 9; ++k) EXPECT_TRUE(same(k)) << k;
  {
    double nl[nv], no[nv];
    N_Vector Xl[nv], Wl[nv], Xo[nv], Wo[nv];
    arr(lib, 0, Xl);
    arr(lib, 3, Wl);
    arr(opt, 0, Xo);
    arr(opt, 3, Wo);
    N_VWrmsNormVectorArray(nv, Xl, Wl, nl);
    N_VWrmsNormVectorArray(nv, Xo, Wo, no);
    for (int k = 0; k < nv; ++k) EXPECT_NEAR(nl[k], no[k], 1e-12);
  }
  both([&](auto& v) {
    // Z[j][i] = a[j] X[i] + Y[j][i] with nvec = 2, nsum = 3; then the linear combination of
    // vector arrays Z[i] = sum_j c[j] X[j][i] (Y[j][i] as X).
    N_Vector X[2] = {V(v, 0), V(v, 1)};
    N_Vector Y0[2] = {V(v, 2), V(v, 3)}, Y1[2] = {V(v, 4), V(v, 5)}, Y2[2] = {V(v, 6), V(v, 7)};
    N_Vector Z0[2] = {V(v, 8), V(v, 9)}, Z1[2] = {V(v, 10), V(v, 11)}, Z2[2] = {V(v, 2), V(v, 3)};
    N_Vector* Y[3] = {Y0, Y1, Y2};
    N_Vector* Z[3] = {Z0, Z1, Z2};
    N_VScaleAddMultiVectorArray(2, 3, c, X, Y, Z);
    N_Vector out[2] = {V(v, 4), V(v, 5)};
    N_VLinearCombinationVectorArray(2, 3, c, Z, out);
  });
  for (int k = 0; k < 3 * nv + 3; ++k) EXPECT_TRUE(same(k)) << k;
  both([&](auto& v) {
    N_Vector Y[2] = {V(v, 4), V(v, 5)};
    N_VConstVectorArray(2, 0.125, Y);
  });
  EXPECT_TRUE(same(4));
  EXPECT_TRUE(same(5));
  both([&](auto& v) { N_VConst(-3.0, V(v, 0)); });
  EXPECT_TRUE(same(0));
}

TEST(SundialsSupport, OptimizedSerialOpsMatchLibrary) {
  check_optimized_ops([](N_Vector v) { return sun::use_optimized_serial_ops(v); });
}

TEST(SundialsSupport, FixedLengthSerialOpsMatchLibrary) {
  check_optimized_ops([](N_Vector v) { return sun::use_optimized_serial_ops<kOpsTestLength>(v); });
  sun::Context ctx;
  sun::Vector wrong = sun::make_serial_vector(kOpsTestLength + 1, ctx);
  EXPECT_FALSE(sun::use_optimized_serial_ops<kOpsTestLength>(wrong.get()));
}

// ---------------------------------------------------------------------------------------------
// (a) ReferenceSimulator against a closed form.
// Level attitude, equal rotor accelerations a, a yaw rate and an external force: the attitude
// stays level (no torque, no gyroscopic coupling for w = (0, 0, wz)), yaw grows linearly and
//   vz(s) = vz0 + k ((V0 + a s)^3 - V0^3) / (3a) + (fz/m - g) s,           k = 4 Cf / m,
//   z(s)  = z0 + vz0 s + k [((V0 + a s)^4 - V0^4) / (12 a^2) - V0^3 s / (3a)] + (fz/m - g) s^2/2,
//   x(s)  = x0 + vx0 s + fx s^2 / (2m),   s = t - t0.
TEST(ReferenceSimulator, QuadrotorVerticalClimbMatchesClosedForm) {
  const Quadrotor model;
  Eigen::VectorXd p = default_parameters(model);
  p[Quadrotor::kFx] = 0.3;
  p[Quadrotor::kFy] = -0.2;
  p[Quadrotor::kFz] = 0.5;
  const double m = p[Quadrotor::kMass], g = p[Quadrotor::kGravityParam], Cf = p[Quadrotor::kCf];
  Eigen::VectorXd x0 = Eigen::VectorXd::Zero(16);
  x0 << 0.5, -0.3, 1.0, 0.0, 0.0, 0.2, 0.4, -0.1, 0.7, 0.0, 0.0, 0.8, 150.0, 150.0, 150.0, 150.0;
  const double a = 12.0;
  const Eigen::VectorXd u = Eigen::VectorXd::Constant(4, a);
  const double t0 = 0.7, t1 = 3.7;
  std::vector<double> ts;
  for (int k = 0; k <= 12; ++k) ts.push_back(t0 + 0.25 * k);

  auto exact = [&](double t) {
    const double s = t - t0, V0 = x0[12], V = V0 + a * s, k = 4.0 * Cf / m;
    const double az = p[Quadrotor::kFz] / m - g;
    Eigen::VectorXd x = x0;
    x[0] = x0[0] + x0[6] * s + p[Quadrotor::kFx] / (2.0 * m) * s * s;
    x[1] = x0[1] + x0[7] * s + p[Quadrotor::kFy] / (2.0 * m) * s * s;
    x[2] = x0[2] + x0[8] * s +
           k * ((std::pow(V, 4) - std::pow(V0, 4)) / (12.0 * a * a) - std::pow(V0, 3) * s / (3.0 * a)) +
           0.5 * az * s * s;
    x[5] = x0[5] + x0[11] * s;
    x[6] = x0[6] + p[Quadrotor::kFx] / m * s;
    x[7] = x0[7] + p[Quadrotor::kFy] / m * s;
    x[8] = x0[8] + k * (std::pow(V, 3) - std::pow(V0, 3)) / (3.0 * a) + az * s;
    for (int i = 12; i < 16; ++i) x[i] = V;
    return x;
  };

  ReferenceSimulator sim(describe(model), p);
  ASSERT_TRUE(sim.ok()) << sim.message();
  Eigen::MatrixXd samples;
  Eigen::VectorXd x_end;
  ASSERT_TRUE(sim.simulate(x0, u, t0, t1, ts, &samples, &x_end)) << sim.message();
  ASSERT_EQ(samples.rows(), static_cast<Eigen::Index>(ts.size()));
  ASSERT_EQ(samples.cols(), 16);
  for (size_t k = 0; k < ts.size(); ++k) {
    const Eigen::VectorXd ref = exact(ts[k]);
    EXPECT_LT(relative_error(samples.row(k).transpose(), ref), 1e-10) << "t = " << ts[k];
  }
  EXPECT_LT(relative_error(x_end, exact(t1)), 1e-10);
  EXPECT_EQ(samples.row(0).transpose(), x0);  // the first sample is at t0

  // Re-running on the same object gives the same answer (memory is re-initialised per call);
  // without the sample stops the steps differ, the answer only within the tolerance.
  Eigen::MatrixXd samples2;
  Eigen::VectorXd x_end2, x_end3;
  ASSERT_TRUE(sim.simulate(x0, u, t0, t1, ts, &samples2, &x_end2)) << sim.message();
  EXPECT_EQ(samples2, samples);
  EXPECT_EQ(x_end2, x_end);
  ASSERT_TRUE(sim.simulate(x0, u, t0, t1, {}, nullptr, &x_end3)) << sim.message();
  EXPECT_LT(relative_error(x_end3, exact(t1)), 1e-10);
}

TEST(ReferenceSimulator, ConvergesWithTolerance) {
  // The default tolerance agrees with a much looser one to about the looser tolerance, and the
  // loose one is measurably worse (the tolerance is really applied).
  const QuadrotorPendulum model;
  const Eigen::VectorXd p = default_parameters(model);
  std::mt19937 rng(7);
  const Eigen::VectorXd x0 = random_state(model, p, rng);
  const Eigen::VectorXd u = random_control(4, rng);
  ReferenceSimulator tight(describe(model), p), loose(describe(model), p, 1e-6, 1e-6);
  Eigen::VectorXd a, b;
  ASSERT_TRUE(tight.simulate(x0, u, 0.0, 2.0, {}, nullptr, &a)) << tight.message();
  ASSERT_TRUE(loose.simulate(x0, u, 0.0, 2.0, {}, nullptr, &b)) << loose.message();
  const double e = relative_error(b, a);
  EXPECT_LT(e, 1e-4);
  EXPECT_GT(e, 1e-12);
  EXPECT_GT(tight.last_num_steps(), loose.last_num_steps());
}

TEST(ReferenceSimulator, RejectsBadInput) {
  const Quadrotor model;
  const Eigen::VectorXd p = default_parameters(model);
  ReferenceSimulator sim(describe(model), p);
  ASSERT_TRUE(sim.ok());
  Eigen::VectorXd x0 = Eigen::VectorXd::Zero(16), u = Eigen::VectorXd::Zero(4), x_end;
  EXPECT_FALSE(sim.simulate(Eigen::VectorXd::Zero(3), u, 0.0, 1.0, {}, nullptr, &x_end));
  EXPECT_FALSE(sim.message().empty());
  EXPECT_FALSE(sim.simulate(x0, Eigen::VectorXd::Zero(2), 0.0, 1.0, {}, nullptr, &x_end));
  EXPECT_FALSE(sim.simulate(x0, u, 1.0, 0.0, {}, nullptr, &x_end));
  EXPECT_FALSE(sim.simulate(x0, u, 0.0, 1.0, {0.5, 0.2}, nullptr, &x_end));
  EXPECT_FALSE(sim.simulate(x0, u, 0.0, 1.0, {1.5}, nullptr, &x_end));
  x0[3] = std::nan("");
  EXPECT_FALSE(sim.simulate(x0, u, 0.0, 1.0, {}, nullptr, &x_end));
  // A model whose dynamics become non-finite (a "wall" at x = 1): reported, not returned.
  ModelInfo wall;
  wall.nx = 2;
  wall.nu = 1;
  wall.dynamics = [](const double* x, const double* u, const double*, double, double* xdot) {
    xdot[0] = x[1];
    xdot[1] = x[0] > 1.0 ? std::nan("") : u[0];
  };
  ReferenceSimulator wall_sim(wall, Eigen::VectorXd());
  ASSERT_TRUE(wall_sim.ok()) << wall_sim.message();
  Eigen::VectorXd w_end;
  EXPECT_FALSE(wall_sim.simulate(Eigen::Vector2d(0.0, 1.0), Eigen::VectorXd::Zero(1), 0.0, 2.0, {},
                                 nullptr, &w_end));
  EXPECT_FALSE(wall_sim.message().empty());
  ASSERT_TRUE(wall_sim.simulate(Eigen::Vector2d(0.0, 1.0), Eigen::VectorXd::Zero(1), 0.0, 0.5, {},
                                nullptr, &w_end))
      << wall_sim.message();
  EXPECT_NEAR(w_end[0], 0.5, 1e-12);
  // Still usable afterwards.
  x0.setZero();
  ASSERT_TRUE(sim.simulate(x0, u, 0.0, 1.0, {}, nullptr, &x_end)) << sim.message();
  EXPECT_NEAR(x_end[8], -p[Quadrotor::kGravityParam], 1e-10);  // free fall from rest, V = 0

  ReferenceSimulator wrong_p(describe(model), Eigen::VectorXd::Zero(3));
  EXPECT_FALSE(wrong_p.ok());
  EXPECT_FALSE(wrong_p.simulate(x0, u, 0.0, 1.0, {}, nullptr, &x_end));
}

// ---------------------------------------------------------------------------------------------
// (b) CvodesIntegrator::evaluate against the reference.
template <class Model>
void check_values_against_reference(const Model& model, IntervalSetup s, unsigned seed) {
  std::mt19937 rng(seed);
  CvodesIntegrator<Model> integ(model, s);
  ASSERT_TRUE(integ.ok()) << integ.message();
  ReferenceSimulator ref(describe(model), s.model_parameters);
  ASSERT_TRUE(ref.ok()) << ref.message();
  const double h = s.horizon / s.intervals;
  std::uniform_int_distribution<int> pick(0, s.intervals - 1);
  for (int trial = 0; trial < 10; ++trial) {
    const int j = pick(rng);
    const Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
    const Eigen::VectorXd u = random_control(Model::nu, rng);
    Eigen::VectorXd x_next(Model::nx), x_ref;
    double cost = 0.0;
    ASSERT_TRUE(integ.evaluate(j, x.data(), u.data(), nullptr, x_next.data(), &cost))
        << integ.message();
    ASSERT_TRUE(ref.simulate(x, u, j * h, (j + 1) * h, {}, nullptr, &x_ref)) << ref.message();
    EXPECT_LT(relative_error(x_next, x_ref), 1e-7) << "trial " << trial << " j = " << j;
    EXPECT_EQ(cost, 0.0);
  }
}

TEST(CvodesIntegrator, QuadrotorMatchesReference) {
  const Quadrotor model;
  check_values_against_reference(model, make_setup(model, 20, 8.0, 1e-8), 1);
}

TEST(CvodesIntegrator, PendulumMatchesReference) {
  const QuadrotorPendulum model;
  check_values_against_reference(model, make_setup(model, 20, 8.0, 1e-8), 2);
}

TEST(CvodesIntegrator, GraspMatchesReference) {
  // Intervals of 0.5 s with the grasp and release ramps inside them.
  const QuadrotorPendulumGrasp model;
  IntervalSetup s = make_setup(model, 16, 8.0, 1e-8);
  s.model_parameters[parameter_index(model, "t_grasp")] = 2.1;
  s.model_parameters[parameter_index(model, "t_release")] = 6.3;
  check_values_against_reference(model, s, 3);
}

TEST(CvodesIntegrator, TimeTransformationUsesIntervalTimes) {
  // A time-dependent model: evaluating interval j must integrate over [j h, (j + 1) h], so the
  // grasp interval differs from the one before it, and each matches the reference.
  const QuadrotorPendulumGrasp model;
  IntervalSetup s = make_setup(model, 10, 5.0, 1e-10);  // h = 0.5, grasp ramp in [2.0, 2.4]
  CvodesIntegrator<QuadrotorPendulumGrasp> integ(model, s);
  ReferenceSimulator ref(describe(model), s.model_parameters);
  Eigen::VectorXd x(20), u = Eigen::VectorXd::Zero(4);
  model.hover_state(s.model_parameters.data(), x.data());
  Eigen::VectorXd a(20), b(20), ra, rb;
  double c;
  ASSERT_TRUE(integ.evaluate(3, x.data(), u.data(), nullptr, a.data(), &c));
  ASSERT_TRUE(integ.evaluate(4, x.data(), u.data(), nullptr, b.data(), &c));
  ASSERT_TRUE(ref.simulate(x, u, 1.5, 2.0, {}, nullptr, &ra));
  ASSERT_TRUE(ref.simulate(x, u, 2.0, 2.5, {}, nullptr, &rb));
  EXPECT_LT(relative_error(a, ra), 1e-9);
  EXPECT_LT(relative_error(b, rb), 1e-9);
  EXPECT_GT((a - b).norm(), 1e-3);  // the load mass grows in interval 4: the vehicle sinks
}

// ---------------------------------------------------------------------------------------------
// (c) evaluate_jacobian against central differences of evaluate.
template <class Model>
void check_jacobian(const Model& model, const IntervalSetup& s, const Eigen::VectorXd& pf, int j,
                    unsigned seed, CvodesMethod method = CvodesMethod::kAdams) {
  std::mt19937 rng(seed);
  CvodesIntegrator<Model> integ(model, s, method);
  ASSERT_TRUE(integ.ok()) << integ.message();
  const int nx = Model::nx, nu = Model::nu, np = integ.np();
  ASSERT_EQ(np, pf.size());
  Eigen::VectorXd z(integ.nz());
  z << random_state(model, s.model_parameters, rng), random_control(nu, rng), pf;
  Eigen::MatrixXd jac(nx + 1, integ.nz());
  Eigen::VectorXd f0(nx + 1);
  ASSERT_TRUE(integ.evaluate_jacobian(j, z.data(), z.data() + nx, z.data() + nx + nu, f0.data(),
                                      &f0[nx], jac))
      << integ.message();
  // Same values as evaluate().
  Eigen::VectorXd f1(nx + 1);
  ASSERT_TRUE(integ.evaluate(j, z.data(), z.data() + nx, z.data() + nx + nu, f1.data(), &f1[nx]));
  EXPECT_LT(relative_error(f0, f1), 1e-7);
  EXPECT_GT(std::abs(f0[nx]), 0.0);

  for (int i = 0; i < integ.nz(); ++i) {
    const double d = 1e-4 * std::max(1.0, std::abs(z[i]));
    Eigen::VectorXd zp = z, zm = z, fp(nx + 1), fm(nx + 1);
    zp[i] += d;
    zm[i] -= d;
    ASSERT_TRUE(integ.evaluate(j, zp.data(), zp.data() + nx, zp.data() + nx + nu, fp.data(), &fp[nx]));
    ASSERT_TRUE(integ.evaluate(j, zm.data(), zm.data() + nx, zm.data() + nx + nu, fm.data(), &fm[nx]));
    const Eigen::VectorXd fd = (fp - fm) / (2.0 * d);
    const double err = (jac.col(i) - fd).lpNorm<Eigen::Infinity>() /
                       std::max(1.0, fd.lpNorm<Eigen::Infinity>());
    EXPECT_LT(err, 1e-5) << "column " << i << "\n jac: " << jac.col(i).transpose()
                         << "\n fd:  " << fd.transpose();
  }
}

TEST(CvodesJacobian, QuadrotorFreeHorizon) {
  const Quadrotor model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-12);
  s.free_model_index = {-1};
  std::mt19937 rng(11);
  add_running_cost<Quadrotor>(s, rng);
  check_jacobian(model, s, Eigen::VectorXd::Constant(1, 7.0), 5, 12);
}

TEST(CvodesJacobian, QuadrotorFreeHorizonBdf) {
  const Quadrotor model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-12);
  s.free_model_index = {-1};
  std::mt19937 rng(13);
  add_running_cost<Quadrotor>(s, rng);
  check_jacobian(model, s, Eigen::VectorXd::Constant(1, 7.0), 3, 14, CvodesMethod::kBdf);
}

TEST(CvodesJacobian, PendulumFreeHorizonAndMass) {
  const QuadrotorPendulum model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-12);
  s.free_model_index = {-1, parameter_index(model, "m_p")};
  std::mt19937 rng(21);
  add_running_cost<QuadrotorPendulum>(s, rng);
  TimeWindowCost w;
  w.target = Eigen::Vector3d(0.5, -0.2, -3.5);
  w.velocity_weights = Eigen::Vector3d::Constant(0.3);
  w.center_time = 2.5;
  s.cost.time_windows.push_back(w);
  Eigen::VectorXd pf(2);
  pf << 8.5, 0.07;
  check_jacobian(model, s, pf, 6, 22);
}

TEST(CvodesJacobian, GraspFreeHorizonAndGraspTime) {
  // t_grasp free (its model index taken from the model's parameter list) and the centre of a
  // time window tied to it; the interval [1.6, 2.4] contains the grasp ramp [1.9, 2.3].
  const QuadrotorPendulumGrasp model;
  IntervalSetup s = make_setup(model, 10, 8.0, 1e-12);
  const int tg = parameter_index(model, "t_grasp");
  ASSERT_GE(tg, 0);
  s.free_model_index = {-1, tg};
  std::mt19937 rng(31);
  add_running_cost<QuadrotorPendulumGrasp>(s, rng);
  TimeWindowCost w;
  w.target = Eigen::Vector3d(0.0, 0.0, -4.0);
  w.velocity_weights = Eigen::Vector3d::Constant(0.5);
  w.free_index = 1;
  s.cost.time_windows.push_back(w);
  Eigen::VectorXd pf(2);
  pf << 8.0, 1.9;
  check_jacobian(model, s, pf, 2, 32);
}

// ---------------------------------------------------------------------------------------------
// (d) Running cost quadrature.
TEST(CvodesCost, TimeWindowAtRestMatchesErf) {
  // Hanging at rest (hover, u = 0) the state is constant, so the cost is exact:
  //   h sum_i w_i (x_i - r_i)^2 + q (Phi(rho (b - tc)) - Phi(rho (a - tc))),
  // q = |load - target|_W^2 and Phi the standard normal CDF.
  const QuadrotorPendulum model;
  IntervalSetup s = make_setup(model, 8, 4.0, 1e-10);
  s.cost.state_weights = Eigen::VectorXd::Zero(20);
  s.cost.state_reference = Eigen::VectorXd::Zero(20);
  s.cost.state_weights[2] = 2.0;
  s.cost.state_reference[2] = 1.5;
  s.cost.control_weights = Eigen::VectorXd::Constant(4, 1.0);
  TimeWindowCost w;
  w.target = Eigen::Vector3d(1.0, 0.5, -2.0);
  w.position_weights = Eigen::Vector3d(1.0, 2.0, 3.0);
  w.velocity_weights = Eigen::Vector3d::Constant(5.0);
  w.rho = 3.0;
  w.center_time = 1.3;
  s.cost.time_windows.push_back(w);
  CvodesIntegrator<QuadrotorPendulum> integ(model, s);
  ASSERT_TRUE(integ.ok()) << integ.message();
  Eigen::VectorXd x(20), u = Eigen::VectorXd::Zero(4), x_next(20);
  model.hover_state(s.model_parameters.data(), x.data());
  const double L = s.model_parameters[parameter_index(model, "L")];
  const Eigen::Vector3d load(0.0, 0.0, -L);
  const double q = (w.position_weights.array() * (load - w.target).array().square()).sum();
  auto Phi = [](double v) { return 0.5 * std::erfc(-v / std::sqrt(2.0)); };
  const double h = 0.5;
  for (int j = 0; j < 8; ++j) {
    double cost = 0.0;
    ASSERT_TRUE(integ.evaluate(j, x.data(), u.data(), nullptr, x_next.data(), &cost));
    const double a = j * h, b = a + h;
    const double exact = h * 2.0 * 1.5 * 1.5 +
                         q * (Phi(w.rho * (b - w.center_time)) - Phi(w.rho * (a - w.center_time)));
    EXPECT_NEAR(cost, exact, 1e-8 * std::max(1.0, exact)) << "j = " << j;
    EXPECT_LT(relative_error(x_next, x), 1e-9);
  }
}

TEST(CvodesCost, MatchesReferenceOnAugmentedModel) {
  // The cost integrated by the reference simulator as an extra state of an augmented model.
  const QuadrotorPendulum model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-10);
  std::mt19937 rng(41);
  add_running_cost<QuadrotorPendulum>(s, rng);
  TimeWindowCost w;
  w.target = Eigen::Vector3d(0.3, 0.1, -3.0);
  w.velocity_weights = Eigen::Vector3d::Constant(0.2);
  w.center_time = 3.1;
  s.cost.time_windows.push_back(w);
  ModelInfo aug;
  aug.nx = 21;
  aug.nu = 4;
  aug.dynamics = [model, s](const double* x, const double* u, const double* p, double t,
                            double* xdot) {
    model.dynamics(x, u, p, t, xdot);
    xdot[20] = running_cost(model, s, x, u, p, static_cast<const double*>(nullptr), t);
  };
  ReferenceSimulator ref(aug, s.model_parameters);
  ASSERT_TRUE(ref.ok()) << ref.message();
  CvodesIntegrator<QuadrotorPendulum> integ(model, s);
  ASSERT_TRUE(integ.ok()) << integ.message();
  for (int j : {0, 7, 15}) {
    Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
    Eigen::VectorXd u = random_control(4, rng);
    Eigen::VectorXd x_next(20), z0(21), z1;
    z0 << x, 0.0;
    double cost = 0.0;
    ASSERT_TRUE(integ.evaluate(j, x.data(), u.data(), nullptr, x_next.data(), &cost));
    ASSERT_TRUE(ref.simulate(z0, u, j * 0.4, (j + 1) * 0.4, {}, nullptr, &z1)) << ref.message();
    EXPECT_GT(cost, 0.0);
    EXPECT_NEAR(cost, z1[20], 1e-8 * std::max(1.0, std::abs(z1[20]))) << "j = " << j;
    EXPECT_LT(relative_error(x_next, z1.head(20)), 1e-8);
  }
}

// ---------------------------------------------------------------------------------------------
// Failures are reported, not fatal, and leave the integrator usable.
TEST(CvodesIntegrator, FailuresReturnFalseAndRecover) {
  const Quadrotor model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-8);
  s.free_model_index = {-1};
  CvodesIntegrator<Quadrotor> integ(model, s);
  ASSERT_TRUE(integ.ok()) << integ.message();
  EXPECT_EQ(integ.name(), "cvodes");
  Eigen::VectorXd x(16), u = Eigen::VectorXd::Zero(4), x_next(16);
  model.hover_state(s.model_parameters.data(), x.data());
  double T = 8.0, cost;
  Eigen::MatrixXd jac(17, 21), wrong(16, 21);
  EXPECT_FALSE(integ.evaluate(20, x.data(), u.data(), &T, x_next.data(), &cost));
  EXPECT_FALSE(integ.evaluate(-1, x.data(), u.data(), &T, x_next.data(), &cost));
  EXPECT_FALSE(integ.evaluate_jacobian(0, x.data(), u.data(), &T, x_next.data(), &cost, wrong));
  double bad_T = std::nan("");
  EXPECT_FALSE(integ.evaluate(0, x.data(), u.data(), &bad_T, x_next.data(), &cost));
  // Usable after bad input.
  ASSERT_TRUE(integ.evaluate_jacobian(0, x.data(), u.data(), &T, x_next.data(), &cost, jac))
      << integ.message();
  EXPECT_LT(relative_error(x_next, x), 1e-9);  // hover is an equilibrium

  // Too few steps allowed: CVODES fails, and the message says so.
  IntervalSetup tight = s;
  tight.integrator.max_steps = 2;
  CvodesIntegrator<Quadrotor> limited(model, tight);
  ASSERT_TRUE(limited.ok());
  std::mt19937 rng(5);
  const Eigen::VectorXd xr = random_state(model, s.model_parameters, rng);
  const Eigen::VectorXd ur = random_control(4, rng);
  EXPECT_FALSE(limited.evaluate(0, xr.data(), ur.data(), &T, x_next.data(), &cost));
  EXPECT_FALSE(limited.message().empty());

  // Invalid setups are reported by ok() / message(), and every call fails.
  IntervalSetup bad = s;
  bad.model_parameters.resize(3);
  CvodesIntegrator<Quadrotor> invalid(model, bad);
  EXPECT_FALSE(invalid.ok());
  EXPECT_FALSE(invalid.message().empty());
  EXPECT_FALSE(invalid.evaluate(0, x.data(), u.data(), &T, x_next.data(), &cost));
  bad = s;
  bad.free_model_index = {40};
  EXPECT_FALSE(CvodesIntegrator<Quadrotor>(model, bad).ok());
  bad = s;
  bad.cost.state_weights = Eigen::VectorXd::Ones(3);
  EXPECT_FALSE(CvodesIntegrator<Quadrotor>(model, bad).ok());
}

// A double integrator whose dynamics become non-finite past a wall at x = p[0].
struct WallModel {
  static constexpr int nx = 2;
  static constexpr int nu = 1;
  static constexpr bool kHasPointKinematics = false;
  const std::vector<models::ParameterInfo>& parameters() const {
    static const std::vector<models::ParameterInfo> p{{"wall", 1.0, "m", "position of the wall"}};
    return p;
  }
  template <class S>
  void dynamics(const S* x, const S* u, const S* p, const S& /*t*/, S* xdot) const {
    xdot[0] = x[1];
    xdot[1] = x[0] > p[0] ? S(std::nan("")) : S(u[0]);
  }
};

TEST(CvodesIntegrator, SundialsFailureLeavesIntegratorUsable) {
  const WallModel model;
  IntervalSetup s;
  s.intervals = 1;
  s.horizon = 1.0;
  s.model_parameters = Eigen::VectorXd::Constant(1, 1.0);
  CvodesIntegrator<WallModel> integ(model, s);
  ASSERT_TRUE(integ.ok()) << integ.message();
  const double u = 0.5;
  Eigen::Vector2d x_next;
  Eigen::MatrixXd jac(3, 3);
  double cost;
  for (int round = 0; round < 2; ++round) {
    const Eigen::Vector2d hits(0.5, 1.0), misses(0.0, 0.2);
    EXPECT_FALSE(integ.evaluate(0, hits.data(), &u, nullptr, x_next.data(), &cost));
    EXPECT_FALSE(integ.message().empty());
    EXPECT_FALSE(integ.evaluate_jacobian(0, hits.data(), &u, nullptr, x_next.data(), &cost, jac));
    // x(1) = x0 + v0 + u / 2, v(1) = v0 + u; dx(1)/d(x0, v0, u) = (1, 1, 1/2).
    ASSERT_TRUE(integ.evaluate_jacobian(0, misses.data(), &u, nullptr, x_next.data(), &cost, jac))
        << integ.message();
    EXPECT_NEAR(x_next[0], 0.45, 1e-7);
    EXPECT_NEAR(x_next[1], 0.7, 1e-7);
    EXPECT_NEAR(jac(0, 0), 1.0, 1e-7);
    EXPECT_NEAR(jac(0, 1), 1.0, 1e-7);
    EXPECT_NEAR(jac(0, 2), 0.5, 1e-7);
    EXPECT_NEAR(jac(1, 2), 1.0, 1e-7);
    EXPECT_EQ(cost, 0.0);
  }
}

// ---------------------------------------------------------------------------------------------
#ifdef QTRAJ_TEST_RK4
TEST(Rk4Integrator, FourthOrderAgainstReference) {
  const QuadrotorPendulum model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-8);
  std::mt19937 rng(51);
  const Eigen::VectorXd x = random_state(model, s.model_parameters, rng);
  const Eigen::VectorXd u = random_control(4, rng);
  ReferenceSimulator ref(describe(model), s.model_parameters);
  Eigen::VectorXd x_ref;
  const int j = 4;
  ASSERT_TRUE(ref.simulate(x, u, j * 0.4, (j + 1) * 0.4, {}, nullptr, &x_ref)) << ref.message();
  std::vector<double> err;
  for (int M : {2, 4, 8, 16}) {
    s.integrator.substeps = M;
    Rk4Integrator<QuadrotorPendulum> rk4(model, s);
    Eigen::VectorXd x_next(20);
    double cost;
    ASSERT_TRUE(rk4.evaluate(j, x.data(), u.data(), nullptr, x_next.data(), &cost));
    err.push_back((x_next - x_ref).lpNorm<Eigen::Infinity>());
  }
  for (size_t k = 1; k < err.size(); ++k) {
    const double ratio = err[k - 1] / err[k];
    EXPECT_GT(ratio, 12.0) << "M = " << (1 << k) << " -> " << (2 << k) << ", errors "
                           << err[k - 1] << " " << err[k];
    EXPECT_LT(ratio, 20.0) << "M = " << (1 << k) << " -> " << (2 << k) << ", errors "
                           << err[k - 1] << " " << err[k];
  }
}

// The quadrotor declares its translation a double integrator (models/quadrotor.hpp): the RK4
// Jacobian then runs forward AD over 14 of its 20 directions and writes the six others in closed
// form (solver/rk4_integrator.hpp). First the property itself, on the model: the derivatives but
// xdot[0..2] = x[6..8] do not move when the positions and velocities do.
TEST(Rk4Jacobian, QuadrotorTranslationIsADoubleIntegrator) {
  static_assert(has_double_integrator_translation<Quadrotor>::value);
  static_assert(!has_double_integrator_translation<QuadrotorPendulum>::value);
  const Quadrotor model;
  const Eigen::VectorXd p = default_parameters(model);
  std::mt19937 rng(71);
  std::uniform_real_distribution<double> uni(-3.0, 3.0);
  for (int trial = 0; trial < 20; ++trial) {
    Eigen::VectorXd x = random_state(model, p, rng), y = x;
    for (int i : {0, 1, 2, 6, 7, 8}) y[i] += uni(rng);
    const Eigen::VectorXd u = random_control(4, rng);
    Eigen::VectorXd fx(16), fy(16);
    model.dynamics(x.data(), u.data(), p.data(), 0.3, fx.data());
    model.dynamics(y.data(), u.data(), p.data(), 0.3, fy.data());
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(fx[i], x[6 + i]);
      EXPECT_EQ(fy[i], y[6 + i]);
    }
    EXPECT_EQ(fx.tail(13), fy.tail(13)) << "trial " << trial;
  }
}

// Then the Jacobian: the same as forward AD over every direction (to rounding) and as central
// differences, with a running cost on every state (positions and velocities included, which the
// closed form carries by hand), with and without a free horizon, with an interval of its own
// substeps.
template <int NZ>
void check_reduced_jacobian(const IntervalSetup& s, const Eigen::VectorXd& pf, unsigned seed) {
  const Quadrotor model;
  Rk4Integrator<Quadrotor, NZ> rk(model, s);
  std::mt19937 rng(seed);
  constexpr int nx = 16, nu = 4, nz = NZ;
  for (int j : {0, 3, 7}) {
    Eigen::VectorXd z(nz);
    z << random_state(model, s.model_parameters, rng), random_control(nu, rng), pf;
    Eigen::MatrixXd J(nx + 1, nz), Jall(nx + 1, nz);
    Eigen::VectorXd xn(nx), xall(nx);
    double c = 0.0, call = 0.0;
    ASSERT_TRUE(rk.evaluate_jacobian(j, z.data(), z.data() + nx, z.data() + nx + nu, xn.data(), &c, J));
    ASSERT_TRUE(rk.evaluate_jacobian_all_directions(j, z.data(), z.data() + nx, z.data() + nx + nu,
                                                    xall.data(), &call, Jall));
    EXPECT_LT((xn - xall).cwiseAbs().maxCoeff(), 1e-13 * (1.0 + xall.cwiseAbs().maxCoeff()));
    EXPECT_NEAR(c, call, 1e-13 * (1.0 + std::abs(call)));
    const double scale = std::max(1.0, Jall.cwiseAbs().maxCoeff());
    EXPECT_LT((J - Jall).cwiseAbs().maxCoeff(), 1e-12 * scale) << "interval " << j << "\nreduced\n"
                                                               << J << "\nall\n" << Jall;
    // The cost row along the positions and velocities is not zero here: the hand-written part ran.
    EXPECT_GT(J.row(nx).segment(0, 3).cwiseAbs().maxCoeff(), 1e-6);
    EXPECT_GT(J.row(nx).segment(6, 3).cwiseAbs().maxCoeff(), 1e-6);
    for (int k = 0; k < nz; ++k) {
      const double d = 1e-6 * std::max(1.0, std::abs(z[k]));
      Eigen::VectorXd zp = z, zm = z, fp(nx + 1), fm(nx + 1);
      zp[k] += d;
      zm[k] -= d;
      ASSERT_TRUE(rk.evaluate(j, zp.data(), zp.data() + nx, zp.data() + nx + nu, fp.data(), &fp[nx]));
      ASSERT_TRUE(rk.evaluate(j, zm.data(), zm.data() + nx, zm.data() + nx + nu, fm.data(), &fm[nx]));
      const Eigen::VectorXd fd = (fp - fm) / (2.0 * d);
      EXPECT_LT((J.col(k) - fd).lpNorm<Eigen::Infinity>() / std::max(1.0, fd.lpNorm<Eigen::Infinity>()), 1e-6)
          << "interval " << j << " column " << k << "\n jac: " << J.col(k).transpose()
          << "\n fd:  " << fd.transpose();
    }
  }
}

TEST(Rk4Jacobian, QuadrotorClosedFormTranslationMatchesFullAdAndFiniteDifferences) {
  const Quadrotor model;
  IntervalSetup s = make_setup(model, 20, 8.0, 1e-8);
  s.integrator.type = IntegratorType::kRk4;
  s.integrator.substeps = 4;
  s.integrator.interval_substeps = std::vector<int>(20, 4);
  s.integrator.interval_substeps[3] = 7;
  std::mt19937 rng(73);
  add_running_cost<Quadrotor>(s, rng);
  std::uniform_real_distribution<double> w(0.1, 2.0), r(-1.0, 1.0);
  for (int i = 12; i < 16; ++i) {  // every state weighted
    s.cost.state_weights[i] = 1e-4 * w(rng);
    s.cost.state_reference[i] = 400.0 + 10.0 * r(rng);
  }
  check_reduced_jacobian<20>(s, Eigen::VectorXd(0), 74);
  s.free_model_index = {FreeParameter::kHorizon};
  check_reduced_jacobian<21>(s, Eigen::VectorXd::Constant(1, 6.5), 75);
  s.integrator.interval_substeps.clear();  // uniform substeps: the times as h (j M + s)
  check_reduced_jacobian<21>(s, Eigen::VectorXd::Constant(1, 6.5), 76);
}
#endif

}  // namespace
}  // namespace qtraj
