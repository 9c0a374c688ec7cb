#pragma once
// Fixed-step explicit Runge-Kutta 4 on each shooting interval, with the running cost integrated as
// an extra state by the same scheme. Derivatives are those of the discrete map itself (forward AD
// through the steps), so Jacobians and Hessians are exact for what the NLP sees; the Hessian may be
// asked of fewer substeps (SolverOptions::hessian_substeps), an inexact Newton Hessian.
#include <array>
#include <stdexcept>
#include <type_traits>
#include <utility>
#include <vector>

#include "solver/autodiff.hpp"
#include "solver/hessian_tape.hpp"
#include "solver/shooting_integrator.hpp"

namespace qtraj {

// A model whose first states are a double integrator, x[0..2] positions and x[6..8] velocities
// with xdot[0..2] = x[6..8], and whose other derivatives depend on neither (the quadrotor: forces
// and torques depend on the attitude, the rates and the rotors only), declares
//   static constexpr bool kDoubleIntegratorTranslation = true;
// Then the interval map's derivatives along those six states are known in closed form (d x+/d p =
// [I; 0], d x+/d v = [h_j I; I]): the integrator runs its forward AD over the other directions
// only (14 of the quadrotor's 20), and adds the running cost's quadratic state terms along the
// six by hand.
template <class M, class = void>
struct has_double_integrator_translation : std::false_type {};
template <class M>
struct has_double_integrator_translation<M, std::void_t<decltype(M::kDoubleIntegratorTranslation)>>
    : std::bool_constant<M::kDoubleIntegratorTranslation> {};

// propagate's stage visitor by default: none.
struct NoStage {
  template <class S>
  void operator()(const S*, const S&, int, int) const {}
};

// NZ: the number of derivative directions (nx + nu + np) when known at compile time, which makes
// the AD vectors fixed-size (several times faster); -1 for run-time sizes up to kMaxDirections.
template <class Model, int NZ = -1>
class Rk4Integrator final : public ShootingIntegrator {
 public:
  static constexpr int kNx = Model::nx;
  static constexpr int kNu = Model::nu;
  static constexpr int kMaxParams = 48;
  using Der = std::conditional_t<(NZ > 0), Eigen::Matrix<double, (NZ > 0 ? NZ : 1), 1>, AdVector>;
  using Ad = Eigen::AutoDiffScalar<Der>;
  using Ad2 = Dual<Ad>;
  // Storage for the free parameters' seeds: exactly their number with fixed-size AD.
  static constexpr int kSeedParams = NZ > 0 ? (NZ - kNx - kNu > 0 ? NZ - kNx - kNu : 1) : kMaxParams;

  Rk4Integrator(const Model& model, const IntervalSetup& setup)
      : model_(model), setup_(setup), np_(static_cast<int>(setup.free_model_index.size())) {
    if (NZ > 0 && NZ != kNx + kNu + np_)
      throw std::invalid_argument("Rk4Integrator: NZ does not match nx + nu + np");
  }

  // The number of free parameters; a compile-time constant with fixed-size AD, so that the
  // compiler sees the seeding loops' bounds.
  int num_free() const { return NZ > 0 ? NZ - kNx - kNu : np_; }
  int nx() const override { return kNx; }
  int nu() const override { return kNu; }
  int np() const override { return np_; }
  std::string name() const override { return "rk4"; }
  bool supports_hessian() const override { return true; }

  bool evaluate(int j, const double* x, const double* u, const double* pf, double* x_next,
                double* cost) override {
    double c = 0.0;
    propagate<double>(j, x, u, pf, x_next, c);
    *cost = c;
    return all_finite(x_next, c);
  }

  bool evaluate_jacobian(int j, const double* x, const double* u, const double* pf, double* x_next,
                         double* cost, Eigen::Ref<Eigen::MatrixXd> jac) override {
    if constexpr (kTranslationInClosedForm) return evaluate_jacobian_reduced(j, x, u, pf, x_next, cost, jac);
    return evaluate_jacobian_all_directions(j, x, u, pf, x_next, cost, jac);
  }

  // The Jacobian by forward AD along every direction (what evaluate_jacobian does for models
  // without the double-integrator translation; the reference of the reduced one in the tests).
  bool evaluate_jacobian_all_directions(int j, const double* x, const double* u, const double* pf,
                                        double* x_next, double* cost, Eigen::Ref<Eigen::MatrixXd> jac) {
    const int nz = NZ > 0 ? NZ : kNx + kNu + np_;
    std::array<Ad, kNx> xa;
    std::array<Ad, kNu> ua;
    std::array<Ad, kSeedParams> pa;
    pa.fill(Ad(0.0));
    for (int i = 0; i < kNx; ++i) xa[i] = Ad(x[i], nz, i);
    for (int i = 0; i < kNu; ++i) ua[i] = Ad(u[i], nz, kNx + i);
    for (int i = 0; i < num_free(); ++i) pa[i] = Ad(pf[i], nz, kNx + kNu + i);
    std::array<Ad, kNx> xn;
    Ad c;
    propagate<Ad>(j, xa.data(), ua.data(), pa.data(), xn.data(), c);
    for (int i = 0; i < kNx; ++i) {
      x_next[i] = xn[i].value();
      copy_derivatives(xn[i], nz, jac.row(i));
    }
    *cost = c.value();
    copy_derivatives(c, nz, jac.row(kNx));
    return all_finite(x_next, *cost) && jac.allFinite();
  }

  // Forward over reverse on a tape (solver/hessian_tape.hpp): one recording of the interval in
  // TapeScalar, one reverse sweep with second-order adjoints. (Forward over forward, nz passes in
  // Dual<Ad>, gave the same matrix about 15 times slower: evaluate_hessian_forward_forward, kept
  // for the tests.)
  bool evaluate_hessian(int j, const double* x, const double* u, const double* pf,
                        const double* lambda, double sigma, Eigen::Ref<Eigen::MatrixXd> H) override {
    const int nz = NZ > 0 ? NZ : kNx + kNu + np_;
    tape_.start(nz);
    ActiveTape active(tape_);
    std::array<TapeScalar, kNx> xa;
    std::array<TapeScalar, kNu> ua;
    std::array<TapeScalar, kSeedParams> pa;
    for (int i = 0; i < kNx; ++i) xa[i] = TapeScalar::input(x[i], i);
    for (int i = 0; i < kNu; ++i) ua[i] = TapeScalar::input(u[i], kNx + i);
    for (int i = 0; i < num_free(); ++i) pa[i] = TapeScalar::input(pf[i], kNx + kNu + i);
    std::array<TapeScalar, kNx> xn;
    TapeScalar c;
    propagate<TapeScalar>(j, xa.data(), ua.data(), pa.data(), xn.data(), c, hessian_substeps(j));
    seeds_.clear();
    for (int i = 0; i < kNx; ++i)
      if (lambda[i] != 0.0) seeds_.emplace_back(xn[i].i, lambda[i]);
    if (sigma != 0.0) seeds_.emplace_back(c.i, sigma);
    tape_.hessian(seeds_, H);
    // Symmetrise away round-off.
    H = 0.5 * (H + H.transpose()).eval();
    return H.allFinite();
  }

  // The same matrix by forward over forward: one pass per direction e_k gives row k of every
  // output's Hessian (the reference for the tape in the tests).
  bool evaluate_hessian_forward_forward(int j, const double* x, const double* u, const double* pf,
                                        const double* lambda, double sigma, Eigen::Ref<Eigen::MatrixXd> H) {
    const int nz = NZ > 0 ? NZ : kNx + kNu + np_;
    std::array<Ad2, kNx> xa;
    std::array<Ad2, kNu> ua;
    std::array<Ad2, kSeedParams> pa;
    pa.fill(Ad2(0.0));
    std::array<Ad2, kNx> xn;
    for (int k = 0; k < nz; ++k) {
      auto seed = [&](double v, int idx) {
        return Ad2(Ad(v, nz, idx), Ad(idx == k ? 1.0 : 0.0, Der::Zero(nz)));
      };
      for (int i = 0; i < kNx; ++i) xa[i] = seed(x[i], i);
      for (int i = 0; i < kNu; ++i) ua[i] = seed(u[i], kNx + i);
      for (int i = 0; i < num_free(); ++i) pa[i] = seed(pf[i], kNx + kNu + i);
      Ad2 c;
      propagate<Ad2>(j, xa.data(), ua.data(), pa.data(), xn.data(), c, hessian_substeps(j));
      Der row = Der::Zero(nz);
      for (int i = 0; i < kNx; ++i) {
        if (lambda[i] != 0.0 && xn[i].d.derivatives().size() == nz)
          row += lambda[i] * xn[i].d.derivatives();
      }
      if (sigma != 0.0 && c.d.derivatives().size() == nz) row += sigma * c.d.derivatives();
      H.row(k) = row.transpose();
    }
    // Symmetrise away round-off.
    H = 0.5 * (H + H.transpose()).eval();
    return H.allFinite();
  }

  bool running_cost_gauss_newton(int j, const double* x, const double* u, const double* pf,
                                 Eigen::Ref<Eigen::MatrixXd> H) override {
    return qtraj::running_cost_gauss_newton<Ad>(model_, setup_, j, x, u, pf, H);
  }

  // The discrete map in any scalar: RK4 on [x; c] with M substeps over [t_j, t_j+1].
  // substeps > 0: that many steps instead of the interval's own (the Hessian's, hessian_substeps).
  // stage(z, h, s, k) sees the state of stage k (0..3) of substep s, h the substep.
  template <class S, class Stage = NoStage>
  void propagate(int j, const S* x, const S* u, const S* pf, S* x_next, S& cost, int substeps = 0,
                 Stage&& stage = Stage{}) const {
    std::array<S, kMaxParams> p;
    S T;
    bind_parameters(setup_, pf, T, p.data());
    const int M = substeps > 0 ? substeps : setup_.integrator.substeps_of(j);
    const S hj = T / static_cast<double>(setup_.intervals);
    const bool uniform = setup_.integrator.interval_substeps.empty() && substeps <= 0;
    const S h = uniform ? S(T / static_cast<double>(setup_.intervals * M)) : S(hj / static_cast<double>(M));
    std::array<S, kNx> z, zs, k1, k2, k3, k4;
    S c = S(0.0 * h), l1, l2, l3, l4;
    for (int i = 0; i < kNx; ++i) z[i] = x[i];
    for (int s = 0; s < M; ++s) {
      // Uniform substeps: the time exactly as h (j M + s), as before per-interval steps existed.
      const S t = uniform ? S(h * static_cast<double>(j * M + s))
                          : S(hj * static_cast<double>(j) + h * static_cast<double>(s));
      stage(z.data(), h, s, 0);
      rhs(z.data(), u, p.data(), pf, t, k1.data(), l1);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + 0.5 * h * k1[i];
      stage(zs.data(), h, s, 1);
      rhs(zs.data(), u, p.data(), pf, S(t + 0.5 * h), k2.data(), l2);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + 0.5 * h * k2[i];
      stage(zs.data(), h, s, 2);
      rhs(zs.data(), u, p.data(), pf, S(t + 0.5 * h), k3.data(), l3);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + h * k3[i];
      stage(zs.data(), h, s, 3);
      rhs(zs.data(), u, p.data(), pf, S(t + h), k4.data(), l4);
      for (int i = 0; i < kNx; ++i) z[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
      c += (h / 6.0) * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
    }
    for (int i = 0; i < kNx; ++i) x_next[i] = z[i];
    cost = c;
  }

 private:
  // The reduced forward AD (has_double_integrator_translation above): fixed-size directions only,
  // and only where the running cost's dependence on positions and velocities is its quadratic
  // state terms (no point kinematics).
  static constexpr bool kTranslationInClosedForm =
      NZ > 6 && has_double_integrator_translation<Model>::value && !Model::kHasPointKinematics && kNx >= 9;
  // Padded to a multiple of 8 (an AVX-512 register of doubles): 14 directions take as many
  // vector operations as 20 would, 16 take two thirds.
  static constexpr int kNzrUsed = NZ > 6 ? NZ - 6 : 1;
  static constexpr int kNzr = (kNzrUsed + 7) / 8 * 8;
  using AdR = Eigen::AutoDiffScalar<Eigen::Matrix<double, kNzr, 1>>;
  // The reduced direction of state i; -1 for the positions and velocities.
  static constexpr int reduced_direction(int i) { return i < 3 ? -1 : i < 6 ? i - 3 : i < 9 ? -1 : i - 6; }

  // The running cost's derivative along the six closed-form directions, stage by stage: at a stage
  // at tau from the interval's start, d p / d p0 = I, d p / d v0 = tau I, d v / d v0 = I, so the
  // state term w_i (x_i - r_i)^2 contributes 2 w_i (x_i - r_i) times those, weighted as RK4
  // weights the stage's running cost (h / 6 {1, 2, 2, 1}).
  struct TranslationCostGradient {
    const CostTerms* cost;
    double dp[3] = {0.0, 0.0, 0.0}, dv[3] = {0.0, 0.0, 0.0};
    template <class S>
    void operator()(const S* z, const S& h, int s, int k) {
      static constexpr double kWeight[4] = {1.0, 2.0, 2.0, 1.0}, kOffset[4] = {0.0, 0.5, 0.5, 1.0};
      const Eigen::VectorXd& w = cost->state_weights;
      const Eigen::VectorXd& r = cost->state_reference;
      const double hv = h.value(), q = hv / 6.0 * kWeight[k], tau = hv * (s + kOffset[k]);
      for (int a = 0; a < 3; ++a) {
        const double gp = a < w.size() && w[a] != 0.0 ? 2.0 * w[a] * (z[a].value() - r[a]) : 0.0;
        const double gv = 6 + a < w.size() && w[6 + a] != 0.0 ? 2.0 * w[6 + a] * (z[6 + a].value() - r[6 + a]) : 0.0;
        dp[a] += q * gp;
        dv[a] += q * (gp * tau + gv);
      }
    }
  };

  bool evaluate_jacobian_reduced(int j, const double* x, const double* u, const double* pf, double* x_next,
                                 double* cost, Eigen::Ref<Eigen::MatrixXd> jac) {
    constexpr int nz = NZ, nzr = kNzr;
    static_assert(nzr >= NZ - 6, "the reduced directions fit");
    std::array<AdR, kNx> xa;
    std::array<AdR, kNu> ua;
    std::array<AdR, kSeedParams> pa;
    pa.fill(AdR(0.0));
    for (int i = 0; i < kNx; ++i) {
      const int d = reduced_direction(i);
      xa[i] = d < 0 ? AdR(x[i]) : AdR(x[i], nzr, d);
    }
    for (int i = 0; i < kNu; ++i) ua[i] = AdR(u[i], nzr, kNx - 6 + i);
    for (int i = 0; i < num_free(); ++i) pa[i] = AdR(pf[i], nzr, kNx - 6 + kNu + i);
    std::array<AdR, kNx> xn;
    AdR c;
    TranslationCostGradient g{&setup_.cost};
    propagate<AdR>(j, xa.data(), ua.data(), pa.data(), xn.data(), c, 0, g);
    // The interval's length, as propagate takes it (T / J, T possibly a free parameter).
    std::array<double, kMaxParams> pm;
    double T = 0.0;
    bind_parameters(setup_, pf, T, pm.data());
    const double hj = T / static_cast<double>(setup_.intervals);
    for (int i = 0; i <= kNx; ++i) {
      const AdR& y = i < kNx ? xn[i] : c;
      if (i < kNx) x_next[i] = y.value();
      auto row = jac.row(i);  // fixed-size AD: every output has all nzr derivatives
      for (int a = 0; a < kNx; ++a) {
        const int d = reduced_direction(a);
        if (d >= 0) row[a] = y.derivatives()[d];
      }
      row.segment(kNx, nz - kNx) = y.derivatives().segment(kNx - 6, nz - kNx).transpose();
      for (int a = 0; a < 3; ++a) {
        if (i < kNx) {
          row[a] = i == a ? 1.0 : 0.0;
          row[6 + a] = i == a ? hj : i == 6 + a ? 1.0 : 0.0;
        } else {
          row[a] = g.dp[a];
          row[6 + a] = g.dv[a];
        }
      }
    }
    *cost = c.value();
    return all_finite(x_next, *cost) && jac.allFinite();
  }

  // The substeps of interval j's Hessian: hessian_substeps where set and below the interval's own
  // (0: the interval's own, the exact Hessian of the discrete map).
  int hessian_substeps(int j) const {
    const int own = setup_.integrator.substeps_of(j);
    return setup_.hessian_substeps > 0 && setup_.hessian_substeps < own ? setup_.hessian_substeps : 0;
  }

  template <class S>
  void rhs(const S* x, const S* u, const S* p, const S* pf, const S& t, S* xdot, S& ldot) const {
    model_.dynamics(x, u, p, t, xdot);
    ldot = running_cost(model_, setup_, x, u, p, pf, t);
  }

  template <class Row>
  static void copy_derivatives(const Ad& a, int nz, Row&& row) {
    if (a.derivatives().size() == nz) row = a.derivatives().transpose();
    else row.setZero();
  }
  static bool all_finite(const double* x, double c) {
    for (int i = 0; i < kNx; ++i)
      if (!std::isfinite(x[i])) return false;
    return std::isfinite(c);
  }

  Model model_;
  IntervalSetup setup_;
  int np_;
  HessianTape tape_;  // scratch of evaluate_hessian
  std::vector<std::pair<int, double>> seeds_;
};

}  // namespace qtraj
