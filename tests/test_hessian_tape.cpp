// The exact Hessian of the RK4 interval maps by forward over reverse on a tape
// (solver/hessian_tape.hpp): every elementary operation against forward over forward (Dual<Ad>),
// and Rk4Integrator::evaluate_hessian against central differences of its own Jacobian on example
// tasks of every model (free parameters, time windows, point tracking, the aerial manipulator).
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <random>
#include <string>

#include "solver/autodiff.hpp"
#include "solver/hessian_tape.hpp"
#include "solver/model_registry.hpp"
#include "task/task.hpp"

using namespace qtraj;

namespace {

// f(a, b, c) with every operation TapeScalar has, in any scalar.
template <class S>
S mixed(const S& a, const S& b, const S& c) {
  using std::cos;
  using std::exp;
  using std::sin;
  using std::sqrt;
  using std::tan;
  S r = sin(a) * b / c + exp(0.5 * a) * sqrt(b) - tan(c) * cos(b - a);
  r += 2.0 / (1.0 + a * a) - (c - 3.0) * (c + 1.0);
  S q = a;
  q *= b;
  q /= (2.0 + c * c);
  q -= -b;
  return r + 3.0 * q * q;
}

}  // namespace

TEST(HessianTape, EveryOperationMatchesForwardOverForward) {
  const double z[3] = {0.3, 1.7, -0.4};
  HessianTape tape;
  tape.start(3);
  Eigen::MatrixXd H(3, 3);
  {
    ActiveTape active(tape);
    const TapeScalar a = TapeScalar::input(z[0], 0), b = TapeScalar::input(z[1], 1), c = TapeScalar::input(z[2], 2);
    const TapeScalar f = mixed(a, b, c);
    tape.hessian({{f.i, 0.7}}, H);
  }
  using Ad3 = Dual<Ad>;
  for (int k = 0; k < 3; ++k) {
    Ad3 s[3];
    for (int i = 0; i < 3; ++i) s[i] = Ad3(Ad(z[i], 3, i), Ad(i == k ? 1.0 : 0.0, AdVector::Zero(3)));
    const Ad3 f = mixed(s[0], s[1], s[2]);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(H(k, c), 0.7 * f.d.derivatives()[c], 1e-12 * (1 + std::abs(H(k, c))));
  }
}

TEST(HessianTape, ConstantsAndUnusedInputsGiveZeroRows) {
  HessianTape tape;
  tape.start(3);
  Eigen::MatrixXd H(3, 3);
  ActiveTape active(tape);
  const TapeScalar a = TapeScalar::input(2.0, 0), b = TapeScalar::input(5.0, 1);
  TapeScalar::input(1.0, 2);  // never used
  const TapeScalar f = a * a * 3.0 + b * 4.0 + TapeScalar(7.0) * TapeScalar(2.0);  // b linear
  tape.hessian({{f.i, 1.0}}, H);
  Eigen::MatrixXd expected = Eigen::MatrixXd::Zero(3, 3);
  expected(0, 0) = 6.0;
  EXPECT_EQ(H, expected);
}

namespace {

void check_task(const std::string& file) {
  const Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + file);
  OcpProblem p = task.problem;
  p.integrator.type = IntegratorType::kRk4;
  std::unique_ptr<ShootingIntegrator> rk = make_integrator(p);
  ASSERT_TRUE(rk->supports_hessian());
  const int nx = rk->nx(), nu = rk->nu(), np = rk->np(), nz = rk->nz();
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  const int j = p.intervals / 3;
  Eigen::VectorXd z(nz);
  z.head(nx) = p.guess.x.row(j).transpose();
  z.segment(nx, nu) = p.guess.u.row(j).transpose();
  if (np > 0) z.tail(np) = p.guess.free_parameters;
  for (int i = 0; i < nx + nu; ++i) z[i] += 0.05 * U(rng) * std::max(1.0, std::abs(z[i]));
  Eigen::VectorXd lambda(nx);
  for (int i = 0; i < nx; ++i) lambda[i] = U(rng);
  const double sigma = 0.8;
  Eigen::MatrixXd H(nz, nz);
  ASSERT_TRUE(rk->evaluate_hessian(j, z.data(), z.data() + nx, z.data() + nx + nu, lambda.data(), sigma, H));
  const auto t0 = std::chrono::steady_clock::now();  // the second call: the tape's memory is there
  ASSERT_TRUE(rk->evaluate_hessian(j, z.data(), z.data() + nx, z.data() + nx + nu, lambda.data(), sigma, H));
  const double us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  const auto t1 = std::chrono::steady_clock::now();
  Eigen::MatrixXd J0(nx + 1, nz);
  Eigen::VectorXd x0(nx);
  double c0;
  ASSERT_TRUE(rk->evaluate_jacobian(j, z.data(), z.data() + nx, z.data() + nx + nu, x0.data(), &c0, J0));
  const double us_jac = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t1).count();
  auto grad = [&](const Eigen::VectorXd& zz) {
    Eigen::MatrixXd J(nx + 1, nz);
    Eigen::VectorXd x1(nx);
    double c;
    EXPECT_TRUE(rk->evaluate_jacobian(j, zz.data(), zz.data() + nx, zz.data() + nx + nu, x1.data(), &c, J));
    Eigen::VectorXd w(nx + 1);
    w << lambda, sigma;
    return Eigen::VectorXd(J.transpose() * w);
  };
  double worst = 0.0;
  for (int k = 0; k < nz; ++k) {
    const double h = 1e-6 * std::max(1.0, std::abs(z[k]));
    Eigen::VectorXd zp = z, zm = z;
    zp[k] += h;
    zm[k] -= h;
    const Eigen::VectorXd fd = (grad(zp) - grad(zm)) / (2 * h);
    for (int i = 0; i < nz; ++i) {
      const double scale = 1.0 + std::abs(fd[i]) + 1e-3 * H.row(k).cwiseAbs().maxCoeff();
      worst = std::max(worst, std::abs(H(k, i) - fd[i]) / scale);
      EXPECT_NEAR(H(k, i), fd[i], 1e-4 * scale) << file << " H(" << k << "," << i << ")";
    }
  }
  EXPECT_TRUE(H.isApprox(H.transpose(), 1e-12)) << file;
  std::printf("[ hessian  ] %-45s nz %2d  one interval: Hessian %.0f us, Jacobian %.0f us; worst scaled difference %.1e\n",
              file.c_str(), nz, us, us_jac, worst);
}

}  // namespace

TEST(HessianTape, Rk4IntervalHessianMatchesDifferencesOfTheJacobian) {
  for (const char* f : {"paper/pendulum_window_running_cost.json", "paper/pendulum_pick_place.json",
                        "paper/quadrotor_time_optimal_obstacles.json", "paper/manipulator_crank.json",
                        "paper/manipulator_time_optimal_reach_5m.json"})
    check_task(f);
}
