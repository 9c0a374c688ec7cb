// Generic model tests (STYLE.md rule 6): derivatives against finite differences, equilibria,
// conservation laws; and the RK4 shooting integrator's Jacobian and Hessian against finite
// differences of the discrete map.
#include <gtest/gtest.h>

#include <random>

#include "models/quadrotor.hpp"
#include "models/quadrotor_pendulum.hpp"
#include "solver/autodiff.hpp"
#include "solver/model_registry.hpp"
#include "solver/rk4_integrator.hpp"

using namespace qtraj;

namespace {

template <class Model>
Eigen::VectorXd default_params(const Model& m) {
  Eigen::VectorXd p(m.parameters().size());
  for (size_t i = 0; i < m.parameters().size(); ++i) p[i] = m.parameters()[i].default_value;
  return p;
}

template <class Model>
Eigen::VectorXd random_state(const Model& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Eigen::VectorXd p = default_params(m);
  Eigen::VectorXd x(Model::nx);
  m.hover_state(p.data(), x.data());
  for (int i = 0; i < Model::nx; ++i) {
    const std::string& n = m.state_names()[i];
    if (n[0] == 'V') x[i] += 40.0 * U(rng);
    else x[i] = U(rng);
  }
  return x;
}

// Jacobian of f(x, u, p, t) with respect to [x, u, p] by forward AD and by central differences.
template <class Model>
void check_dynamics_derivatives(const Model& m, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  constexpr int nx = Model::nx, nu = Model::nu;
  const Eigen::VectorXd p0 = default_params(m);
  const int np = static_cast<int>(p0.size());
  const int nz = nx + nu + np + 1;
  for (int trial = 0; trial < 5; ++trial) {
    Eigen::VectorXd z(nz);
    z.head(nx) = random_state(m, rng);
    for (int i = 0; i < nu; ++i) z[nx + i] = 100.0 * U(rng);
    z.segment(nx + nu, np) = p0;
    z[nz - 1] = 3.0 + U(rng);  // time
    std::vector<Ad> za(nz);
    for (int i = 0; i < nz; ++i) za[i] = Ad(z[i], nz, i);
    std::vector<Ad> fa(nx);
    m.dynamics(za.data(), za.data() + nx, za.data() + nx + nu, za[nz - 1], fa.data());
    auto f = [&](const Eigen::VectorXd& zz) {
      Eigen::VectorXd out(nx);
      m.dynamics(zz.data(), zz.data() + nx, zz.data() + nx + nu, zz[nz - 1], out.data());
      return out;
    };
    const Eigen::VectorXd f0 = f(z);
    for (int i = 0; i < nx; ++i) EXPECT_NEAR(fa[i].value(), f0[i], 1e-12 * (1 + std::abs(f0[i])));
    for (int k = 0; k < nz; ++k) {
      const double h = 1e-6 * std::max(1.0, std::abs(z[k]));
      Eigen::VectorXd zp = z, zm = z;
      zp[k] += h;
      zm[k] -= h;
      const Eigen::VectorXd fd = (f(zp) - f(zm)) / (2 * h);
      for (int i = 0; i < nx; ++i) {
        const double ad = fa[i].derivatives().size() ? fa[i].derivatives()[k] : 0.0;
        EXPECT_NEAR(ad, fd[i], 1e-5 * (1.0 + std::abs(fd[i])))
            << "d f[" << m.state_names()[i] << "] / d z[" << k << "]";
      }
    }
  }
}

}  // namespace

TEST(Models, QuadrotorDerivativesMatchFiniteDifferences) {
  check_dynamics_derivatives(models::Quadrotor(), 1);
}
TEST(Models, PendulumDerivativesMatchFiniteDifferences) {
  check_dynamics_derivatives(models::QuadrotorPendulum(), 2);
}
TEST(Models, PendulumGraspDerivativesMatchFiniteDifferences) {
  check_dynamics_derivatives(models::QuadrotorPendulumGrasp(), 3);
}

TEST(Models, HoverIsAnEquilibrium) {
  for (const std::string& name : model_names()) {
    const ModelInfo* m = find_model(name);
    ASSERT_NE(m, nullptr);
    Eigen::VectorXd p = m->default_parameters();
    Eigen::VectorXd x(m->nx), u(m->nu), xdot(m->nx);
    m->hover_state(p.data(), x.data());
    m->hover_control(p.data(), u.data());
    m->dynamics(x.data(), u.data(), p.data(), 0.0, xdot.data());
    EXPECT_LT(xdot.cwiseAbs().maxCoeff(), 1e-10) << name;
  }
  // The inverted pendulum directly above the quadrotor is an equilibrium too.
  const ModelInfo* m = find_model("quadrotor_pendulum");
  Eigen::VectorXd p = m->default_parameters();
  Eigen::VectorXd x(m->nx), u = Eigen::VectorXd::Zero(m->nu), xdot(m->nx);
  m->hover_state(p.data(), x.data());
  x[m->state_index("pitch_p")] = M_PI;
  m->dynamics(x.data(), u.data(), p.data(), 0.0, xdot.data());
  EXPECT_LT(xdot.cwiseAbs().maxCoeff(), 1e-12);
}

TEST(Models, QuadrotorTorquesFollowThePaper) {
  models::Quadrotor q;
  Eigen::VectorXd p = default_params(q);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(16), u = Eigen::VectorXd::Zero(4), xd(16);
  x.tail(4) << 200, 150, 100, 120;  // V1..V4
  q.dynamics(x.data(), u.data(), p.data(), 0.0, xd.data());
  const double d = p[q.kArm], cf = p[q.kCf], cm = p[q.kCm];
  EXPECT_NEAR(xd[9], d * cf * (200. * 200 - 100. * 100) / p[q.kJxx], 1e-12);
  EXPECT_NEAR(xd[10], d * cf * (150. * 150 - 120. * 120) / p[q.kJyy], 1e-12);
  EXPECT_NEAR(xd[11], cm * (200. * 200 - 150. * 150 + 100. * 100 - 120. * 120) / p[q.kJzz], 1e-12);
  // A positive roll tilts the thrust towards -y (R = Rz Ry Rx).
  x.tail(4).setConstant(200);
  x[3] = 0.2;
  q.dynamics(x.data(), u.data(), p.data(), 0.0, xd.data());
  EXPECT_LT(xd[7], 0.0);
  EXPECT_NEAR(xd[7], -std::sin(0.2) * 4 * cf * 200 * 200 / p[q.kMass], 1e-12);
}

// With the rotors stopped the pendulum system flies freely: energy and horizontal momentum of
// the two masses are conserved. Integrated with many small RK4 steps.
TEST(Models, PendulumFreeFlightConservesEnergyAndMomentum) {
  models::QuadrotorPendulum m;
  Eigen::VectorXd p = default_params(m);
  p[m.kLoadMass] = 0.7;  // a heavy load makes the coupling strong
  Eigen::VectorXd x = Eigen::VectorXd::Zero(20);
  x[6] = 1.0;
  x[8] = 2.0;
  x[12] = 0.4;
  x[13] = -0.8;
  x[14] = 1.5;
  x[15] = -2.0;
  const double mq = p[models::Quadrotor::kMass], mp = p[m.kLoadMass], g = p[models::Quadrotor::kGravityParam];
  auto invariants = [&](const Eigen::VectorXd& s) {
    double pos[3], vel[3];
    m.point_kinematics(0, s.data(), p.data(), pos, vel);
    Eigen::Vector3d vq = s.segment<3>(6), vl(vel[0], vel[1], vel[2]);
    const double E = 0.5 * mq * vq.squaredNorm() + 0.5 * mp * vl.squaredNorm() + mq * g * s[2] +
                     mp * g * pos[2];
    const Eigen::Vector3d P = mq * vq + mp * vl;
    return std::make_pair(E, Eigen::Vector2d(P[0], P[1]));
  };
  const auto [E0, P0] = invariants(x);
  Eigen::VectorXd u = Eigen::VectorXd::Zero(4);
  const double h = 1e-3;
  for (int s = 0; s < 3000; ++s) {
    Eigen::VectorXd k1(20), k2(20), k3(20), k4(20);
    auto f = [&](const Eigen::VectorXd& y, Eigen::VectorXd& out) {
      m.dynamics(y.data(), u.data(), p.data(), 0.0, out.data());
    };
    f(x, k1);
    f(x + 0.5 * h * k1, k2);
    f(x + 0.5 * h * k2, k3);
    f(x + h * k3, k4);
    x += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
  }
  const auto [E1, P1] = invariants(x);
  EXPECT_NEAR(E1, E0, 1e-8 * std::abs(E0));
  EXPECT_NEAR((P1 - P0).norm(), 0.0, 1e-9);
}

TEST(Models, GraspLoadMassIsTheTrapezoid) {
  models::QuadrotorPendulumGrasp m;
  Eigen::VectorXd p = default_params(m);
  p[m.kTGrasp] = 2.0;
  p[m.kTRelease] = 6.0;
  p[m.kRamp] = 0.4;
  const double mp = p[m.kLoadMass], mo = p[m.kObjectMass];
  EXPECT_DOUBLE_EQ(m.load_mass(p.data(), 1.0), mp);
  EXPECT_NEAR(m.load_mass(p.data(), 2.2), mp + 0.5 * mo, 1e-12);  // FMA rounds it 5 ulp apart
  EXPECT_DOUBLE_EQ(m.load_mass(p.data(), 4.0), mp + mo);
  EXPECT_NEAR(m.load_mass(p.data(), 6.3), mp + 0.25 * mo, 1e-12);
  EXPECT_DOUBLE_EQ(m.load_mass(p.data(), 7.0), mp);
}

// The RK4 map's Jacobian and Hessian against central differences, with a running cost, a free T
// and a free model parameter.
TEST(Rk4Integrator, JacobianAndHessianMatchFiniteDifferences) {
  const ModelInfo* info = find_model("quadrotor_pendulum_grasp");
  ASSERT_NE(info, nullptr);
  OcpProblem ocp;
  ocp.model = info->name;
  ocp.model_parameters = info->default_parameters();
  ocp.intervals = 10;
  ocp.integrator.substeps = 3;
  ocp.free_parameters.push_back({"T", FreeParameter::kHorizon, 6.0, 1.0, 10.0});
  ocp.free_parameters.push_back({"t_grasp", info->parameter_index("t_grasp"), 2.0, 0.0, 5.0});
  ocp.cost.state_weights = Eigen::VectorXd::Zero(info->nx);
  ocp.cost.state_reference = Eigen::VectorXd::Zero(info->nx);
  ocp.cost.state_weights[0] = 0.3;
  ocp.cost.state_weights[13] = 0.7;
  ocp.cost.state_reference[0] = 1.0;
  ocp.cost.control_weights = Eigen::VectorXd::Constant(info->nu, 1e-3);
  models::QuadrotorPendulumGrasp model;
  Rk4Integrator<models::QuadrotorPendulumGrasp> rk(model, IntervalSetup::from_problem(ocp));
  const int nx = rk.nx(), nu = rk.nu(), nz = rk.nz();
  ASSERT_EQ(rk.np(), 2);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-1, 1);
  Eigen::VectorXd z(nz);
  z.head(nx) = random_state(model, rng);
  for (int i = 0; i < nu; ++i) z[nx + i] = 50 * U(rng);
  z[nx + nu] = 6.0;
  z[nx + nu + 1] = 1.95;  // the ramp kinks (1.95, 2.35) lie inside interval 3, away from RK stage times
  const int j = 3;
  auto eval = [&](const Eigen::VectorXd& zz) {
    Eigen::VectorXd out(nx + 1);
    double c;
    EXPECT_TRUE(rk.evaluate(j, zz.data(), zz.data() + nx, zz.data() + nx + nu, out.data(), &c));
    out[nx] = c;
    return out;
  };
  Eigen::MatrixXd jac(nx + 1, nz);
  Eigen::VectorXd xn(nx);
  double c;
  ASSERT_TRUE(rk.evaluate_jacobian(j, z.data(), z.data() + nx, z.data() + nx + nu, xn.data(), &c, jac));
  for (int k = 0; k < nz; ++k) {
    const double h = 1e-6 * std::max(1.0, std::abs(z[k]));
    Eigen::VectorXd zp = z, zm = z;
    zp[k] += h;
    zm[k] -= h;
    const Eigen::VectorXd fd = (eval(zp) - eval(zm)) / (2 * h);
    for (int i = 0; i <= nx; ++i)
      EXPECT_NEAR(jac(i, k), fd[i], 2e-5 * (1 + std::abs(fd[i]))) << "row " << i << " col " << k;
  }
  Eigen::VectorXd lambda(nx);
  for (int i = 0; i < nx; ++i) lambda[i] = U(rng);
  const double sigma = 0.8;
  Eigen::MatrixXd H(nz, nz);
  ASSERT_TRUE(rk.evaluate_hessian(j, z.data(), z.data() + nx, z.data() + nx + nu, lambda.data(), sigma, H));
  auto grad = [&](const Eigen::VectorXd& zz) {
    Eigen::MatrixXd J(nx + 1, nz);
    Eigen::VectorXd x1(nx);
    double cc;
    EXPECT_TRUE(rk.evaluate_jacobian(j, zz.data(), zz.data() + nx, zz.data() + nx + nu, x1.data(), &cc, J));
    Eigen::VectorXd w(nx + 1);
    w << lambda, sigma;
    return Eigen::VectorXd(J.transpose() * w);
  };
  for (int k = 0; k < nz; ++k) {
    const double h = 1e-6 * std::max(1.0, std::abs(z[k]));
    Eigen::VectorXd zp = z, zm = z;
    zp[k] += h;
    zm[k] -= h;
    const Eigen::VectorXd fd = (grad(zp) - grad(zm)) / (2 * h);
    for (int i = 0; i < nz; ++i)
      EXPECT_NEAR(H(k, i), fd[i], 1e-4 * (1 + std::abs(fd[i]))) << "H(" << k << "," << i << ")";
  }
}
