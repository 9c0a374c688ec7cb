// The exact Hessian of the RK4 interval maps by forward over reverse on a tape
// (solver/hessian_tape.hpp): every elementary operation against forward over forward (Dual<Ad>),
// and Rk4Integrator::evaluate_hessian against central differences of its own Jacobian on example
// tasks of every model (free parameters, time windows, point tracking, the aerial manipulator).
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <limits>
#include <memory>
#include <random>
#include <string>

#include "solver/autodiff.hpp"
#include "solver/hessian_tape.hpp"
#include "solver/model_registry.hpp"
#include "solver/sqp_solver.hpp"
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

// A point near the guess of interval j (states and controls perturbed by 5 %, free parameters
// as guessed) and random multipliers of the interval's end state.
void random_point(const OcpProblem& p, const ShootingIntegrator& rk, int j, unsigned seed, Eigen::VectorXd& z,
                  Eigen::VectorXd& lambda) {
  const int nx = rk.nx(), nu = rk.nu(), np = rk.np();
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  z.resize(nx + nu + np);
  z.head(nx) = p.guess.x.row(j).transpose();
  z.segment(nx, nu) = p.guess.u.row(j).transpose();
  if (np > 0) z.tail(np) = p.guess.free_parameters;
  for (int i = 0; i < nx + nu; ++i) z[i] += 0.05 * U(rng) * std::max(1.0, std::abs(z[i]));
  lambda.resize(nx);
  for (int i = 0; i < nx; ++i) lambda[i] = U(rng);
}

void check_task(const std::string& file) {
  const Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + file);
  OcpProblem p = task.problem;
  p.integrator.type = IntegratorType::kRk4;
  std::unique_ptr<ShootingIntegrator> rk = make_integrator(p);
  ASSERT_TRUE(rk->supports_hessian());
  const int nx = rk->nx(), nu = rk->nu(), nz = rk->nz();
  const int j = p.intervals / 3;
  Eigen::VectorXd z, lambda;
  random_point(p, *rk, j, 11, z, lambda);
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

// solver.hessian_substeps: the Hessian of an interval asked of fewer RK4 substeps is the exact
// Hessian of the interval map integrated with that many (the same matrix as an integrator built
// with those substeps), it differs from the exact Hessian of the task's own substeps, and the
// Jacobian (the constraints the NLP solves) stays the task's. Fixed T, free T (the step length
// depends on T) and time windows (the running cost depends on t).
TEST(HessianTape, FewerHessianSubstepsGiveTheExactHessianOfThatManyStepsAndLeaveTheJacobian) {
  for (const char* file : {"reference/h30.json", "reference/topt6.json", "paper/pendulum_window_running_cost.json"}) {
    const Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/" + file);
    OcpProblem own = task.problem;
    own.integrator.type = IntegratorType::kRk4;
    own.integrator.substeps = 4;
    own.integrator.interval_substeps.clear();
    own.solver.hessian_substeps = 0;  // the integrator's own (h30's file names 1)
    OcpProblem coarse = own;
    coarse.solver.hessian_substeps = 1;
    OcpProblem one_step = own;
    one_step.integrator.substeps = 1;
    auto rk_own = make_integrator(own), rk_coarse = make_integrator(coarse), rk_one = make_integrator(one_step);
    const int nx = rk_own->nx(), nu = rk_own->nu(), nz = rk_own->nz();
    const int j = own.intervals / 2;
    Eigen::VectorXd z, lambda;
    random_point(own, *rk_own, j, 5, z, lambda);
    Eigen::MatrixXd H_own(nz, nz), H_coarse(nz, nz), H_one(nz, nz);
    const double* x = z.data();
    const double* u = z.data() + nx;
    const double* p = z.data() + nx + nu;
    ASSERT_TRUE(rk_own->evaluate_hessian(j, x, u, p, lambda.data(), 0.8, H_own));
    ASSERT_TRUE(rk_coarse->evaluate_hessian(j, x, u, p, lambda.data(), 0.8, H_coarse));
    ASSERT_TRUE(rk_one->evaluate_hessian(j, x, u, p, lambda.data(), 0.8, H_one));
    const double scale = H_own.cwiseAbs().maxCoeff();
    ASSERT_GT(scale, 0.0) << file;
    EXPECT_LT((H_coarse - H_one).cwiseAbs().maxCoeff(), 1e-10 * scale) << file;
    EXPECT_GT((H_coarse - H_own).cwiseAbs().maxCoeff(), 1e-6 * scale) << file;
    Eigen::MatrixXd J_own(nx + 1, nz), J_coarse(nx + 1, nz);
    Eigen::VectorXd xn_own(nx), xn_coarse(nx);
    double c_own, c_coarse;
    ASSERT_TRUE(rk_own->evaluate_jacobian(j, x, u, p, xn_own.data(), &c_own, J_own));
    ASSERT_TRUE(rk_coarse->evaluate_jacobian(j, x, u, p, xn_coarse.data(), &c_coarse, J_coarse));
    EXPECT_EQ(J_own, J_coarse) << file;
    EXPECT_EQ(xn_own, xn_coarse) << file;
    EXPECT_EQ(c_own, c_coarse) << file;
  }
}

namespace {

// The task's RK4 integrator, but for a Hessian that is not finite on one interval (as where
// second derivatives overflow and first ones do not).
class NonFiniteHessianOn final : public ShootingIntegrator {
 public:
  NonFiniteHessianOn(std::unique_ptr<ShootingIntegrator> in, int bad) : in_(std::move(in)), bad_(bad) {}
  int nx() const override { return in_->nx(); }
  int nu() const override { return in_->nu(); }
  int np() const override { return in_->np(); }
  std::string name() const override { return in_->name(); }
  bool supports_hessian() const override { return true; }
  bool evaluate(int j, const double* x, const double* u, const double* p, double* xn, double* c) override {
    return in_->evaluate(j, x, u, p, xn, c);
  }
  bool evaluate_jacobian(int j, const double* x, const double* u, const double* p, double* xn, double* c,
                         Eigen::Ref<Eigen::MatrixXd> jac) override {
    return in_->evaluate_jacobian(j, x, u, p, xn, c, jac);
  }
  bool evaluate_hessian(int j, const double* x, const double* u, const double* p, const double* lambda,
                        double sigma, Eigen::Ref<Eigen::MatrixXd> H) override {
    const bool ok = in_->evaluate_hessian(j, x, u, p, lambda, sigma, H);
    if (j != bad_) return ok;
    H(3, 4) = H(4, 3) = std::numeric_limits<double>::infinity();
    return false;
  }
  bool running_cost_gauss_newton(int j, const double* x, const double* u, const double* p,
                                 Eigen::Ref<Eigen::MatrixXd> H) override {
    return in_->running_cost_gauss_newton(j, x, u, p, H);
  }

 private:
  std::unique_ptr<ShootingIntegrator> in_;
  int bad_;
};

}  // namespace

// An exact Hessian that is not finite stops the SQP with SOLVER_FAILURE naming the interval, at
// its last finite iterate; no QP is solved on it. The same solve through the same wrapper with a
// Hessian that stays finite converges (the wrapper is otherwise transparent).
TEST(HessianTape, AnExactHessianThatIsNotFiniteStopsTheSqpClearly) {
  Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/reference/h10.json");
  OcpProblem& p = task.problem;
  p.solver.method = NlpMethod::kSqp;
  p.solver.hessian = HessianApproximation::kExact;
  p.solver.levenberg_marquardt = false;
  for (int bad : {7, -1}) {
    NonFiniteHessianOn integ(make_integrator(p), bad);
    SqpSolver sqp(p, integ);
    const Solution s = sqp.solve({}, std::chrono::steady_clock::now());
    if (bad < 0) {
      EXPECT_EQ(s.status, SolveStatus::kOk) << s.message;
      continue;
    }
    EXPECT_EQ(s.status, SolveStatus::kSolverFailure) << s.message;
    EXPECT_NE(s.message.find("the exact Hessian is not finite on interval 7"), std::string::npos) << s.message;
    EXPECT_EQ(s.iterations, 0);
    EXPECT_TRUE(s.x.allFinite() && s.u.allFinite());
  }
}

// Gauss-Newton, then the exact Hessian (solver.switch_to_exact_violation): an exact Hessian that
// is not finite at the switch sends the SQP back to Gauss-Newton, which converges to the same
// optimum as pure Gauss-Newton, and the message says so; with a finite Hessian it switches.
TEST(HessianTape, AnExactHessianThatIsNotFiniteAfterTheSwitchFallsBackToGaussNewton) {
  Task task = load_task_file(std::string(QTRAJ_SOURCE_DIR) + "/examples/reference/h30.json");
  OcpProblem& p = task.problem;
  ASSERT_GT(p.solver.switch_to_exact_violation, 0.0);  // the file names the switch
  OcpProblem pure = p;
  pure.solver.switch_to_exact_violation = 0.0;
  auto rk = make_integrator(pure);
  const Solution gn = SqpSolver(pure, *rk).solve({}, std::chrono::steady_clock::now());
  ASSERT_EQ(gn.status, SolveStatus::kOk) << gn.message;
  for (int bad : {7, -1}) {
    NonFiniteHessianOn integ(make_integrator(p), bad);
    const Solution s = SqpSolver(p, integ).solve({}, std::chrono::steady_clock::now());
    ASSERT_EQ(s.status, SolveStatus::kOk) << s.message;
    EXPECT_NEAR(s.objective, gn.objective, 1e-6 * gn.objective);
    if (bad < 0) {
      EXPECT_NE(s.message.find("from iteration"), std::string::npos) << s.message;
      EXPECT_LT(s.iterations, gn.iterations);
      continue;
    }
    EXPECT_EQ(s.message.find("from iteration"), std::string::npos) << s.message;
    EXPECT_NE(s.message.find("the exact Hessian is not finite on interval 7 at iteration"), std::string::npos)
        << s.message;
    EXPECT_NE(s.message.find("Gauss-Newton from there"), std::string::npos) << s.message;
    EXPECT_EQ(s.iterations, gn.iterations);  // Gauss-Newton throughout: the same iterates
  }
}
