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
  template <class S>
  void propagate(int j, const S* x, const S* u, const S* pf, S* x_next, S& cost, int substeps = 0) const {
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
      rhs(z.data(), u, p.data(), pf, t, k1.data(), l1);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + 0.5 * h * k1[i];
      rhs(zs.data(), u, p.data(), pf, S(t + 0.5 * h), k2.data(), l2);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + 0.5 * h * k2[i];
      rhs(zs.data(), u, p.data(), pf, S(t + 0.5 * h), k3.data(), l3);
      for (int i = 0; i < kNx; ++i) zs[i] = z[i] + h * k3[i];
      rhs(zs.data(), u, p.data(), pf, S(t + h), k4.data(), l4);
      for (int i = 0; i < kNx; ++i) z[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
      c += (h / 6.0) * (l1 + 2.0 * l2 + 2.0 * l3 + l4);
    }
    for (int i = 0; i < kNx; ++i) x_next[i] = z[i];
    cost = c;
  }

 private:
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
