#include "solver/riccati_qp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Eigenvalues>

namespace qtraj {

namespace {

template <int R, int C> using Mat = Eigen::Matrix<double, R, C>;
template <int R> using Vec = Eigen::Matrix<double, R, 1>;

// Views of the dynamic storage at compile-time sizes R x C (Eigen::Dynamic: the runtime size).
template <int R, int C> Eigen::Map<Mat<R, C>> view(Eigen::MatrixXd& m) {
  return Eigen::Map<Mat<R, C>>(m.data(), m.rows(), m.cols());
}
template <int R, int C> Eigen::Map<const Mat<R, C>> view(const Eigen::MatrixXd& m) {
  return Eigen::Map<const Mat<R, C>>(m.data(), m.rows(), m.cols());
}
template <int R> Eigen::Map<Vec<R>> view(Eigen::VectorXd& v) {
  return Eigen::Map<Vec<R>>(v.data(), v.size());
}
template <int R> Eigen::Map<const Vec<R>> view(const Eigen::VectorXd& v) {
  return Eigen::Map<const Vec<R>>(v.data(), v.size());
}

// Products of the kernels: coefficient-based at compile-time sizes (Lazy), else Eigen's choice by
// size (blocked GEMM / GEMV above about 20), which keeps the dynamic path's arithmetic as it was.
template <bool Lazy, typename L, typename R> auto mul(const L& l, const R& r) {
  if constexpr (Lazy) return l.lazyProduct(r);
  else return l * r;
}

// Cholesky Re = L L^T in place (the lower triangle of re becomes L, the strict upper triangle is
// cleared). False when Re is not positive definite (the same pivot test as Eigen's LLT).
template <typename M> bool cholesky_in_place(M& re) {
  if constexpr (M::RowsAtCompileTime == Eigen::Dynamic) {
    // Eigen's LLT in place (its blocked/unblocked algorithm, as before the fixed-size kernels).
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(re);
    return llt.info() == Eigen::Success;
  }
  const int n = static_cast<int>(re.rows());
  for (int k = 0; k < n; ++k) {
    double d = re(k, k);
    for (int i = 0; i < k; ++i) d -= re(k, i) * re(k, i);
    if (!(d > 0.0)) return false;
    d = std::sqrt(d);
    re(k, k) = d;
    for (int r = k + 1; r < n; ++r) {
      double v = re(r, k);
      for (int i = 0; i < k; ++i) v -= re(r, i) * re(k, i);
      re(r, k) = v / d;
      re(k, r) = 0.0;
    }
  }
  return true;
}

// X = (L L^T)^{-1} X by forward and back substitution, column by column (at these sizes cheaper
// than a blocked triangular solve, and as accurate: no explicit inverse).
template <typename ML, typename MX> void llt_solve_in_place(const ML& L, MX& X) {
  if constexpr (ML::RowsAtCompileTime == Eigen::Dynamic) {
    L.template triangularView<Eigen::Lower>().solveInPlace(X);
    L.transpose().template triangularView<Eigen::Upper>().solveInPlace(X);
    return;
  }
  const int n = static_cast<int>(L.rows());
  for (Eigen::Index c = 0; c < X.cols(); ++c) {
    for (int r = 0; r < n; ++r) {
      double v = X(r, c);
      for (int i = 0; i < r; ++i) v -= L(r, i) * X(i, c);
      X(r, c) = v / L(r, r);
    }
    for (int r = n - 1; r >= 0; --r) {
      double v = X(r, c);
      for (int i = r + 1; i < n; ++i) v -= L(i, r) * X(i, c);
      X(r, c) = v / L(r, r);
    }
  }
}

// X = L^{-1} X (forward substitution) and X = L^{-T} X (back substitution), fixed sizes.
template <typename ML, typename MX> void lower_solve_in_place(const ML& L, MX& X) {
  const int n = static_cast<int>(L.rows());
  for (Eigen::Index c = 0; c < X.cols(); ++c)
    for (int r = 0; r < n; ++r) {
      double v = X(r, c);
      for (int i = 0; i < r; ++i) v -= L(r, i) * X(i, c);
      X(r, c) = v / L(r, r);
    }
}
template <typename ML, typename MX> void upper_solve_in_place(const ML& L, MX& X) {
  const int n = static_cast<int>(L.rows());
  for (Eigen::Index c = 0; c < X.cols(); ++c)
    for (int r = n - 1; r >= 0; --r) {
      double v = X(r, c);
      for (int i = r + 1; i < n; ++i) v -= L(i, r) * X(i, c);
      X(r, c) = v / L(r, r);
    }
}

// C (M x n) = A (M x K) B (K x n), or C += A B (Acc), column-major, M and K at compile time:
// one column of C in registers, the rank-1 updates in the order of k (as Eigen's lazy product).
// SkipZeros, for a right operand with exact zeros (the dynamics' A: the quadrotor's positions'
// columns are unit vectors, its velocities' two-sparse; a free time's row is a unit row): a zero
// of B's column skips its rank-1 update, which would add nothing to finite values (the same sums
// in the same order). The factorisation's two products by A from the right: topt6 9.6 -> 9.2 ms
// (docs/performance.md).
template <int M, int K, bool Acc, bool SkipZeros = false>
void gemm_nn(const double* __restrict a, const double* __restrict b, double* __restrict c, int n) {
  // Every operand is Eigen-allocated (16-byte aligned): with M even every column is too (aligned
  // packets); with M odd (the quadrotor with its free time, 17) neither the columns nor a local
  // fixed-size matrix of odd size are.
  constexpr int kAlign = M % 2 == 0 ? Eigen::Aligned16 : Eigen::Unaligned;
  const Eigen::Map<const Mat<M, K>, kAlign> A(a);
  for (int j = 0; j < n; ++j) {
    Eigen::Map<Vec<M>, kAlign> cj(c + j * M);
    const double* bj = b + j * K;
    Vec<M> acc;
    if constexpr (SkipZeros) {
      acc = Acc ? Vec<M>(cj) : Vec<M>(Vec<M>::Zero());
      for (int k = 0; k < K; ++k)
        if (bj[k] != 0.0) acc.noalias() += A.col(k) * bj[k];
    } else {
      acc = Acc ? Vec<M>(cj + A.col(0) * bj[0]) : Vec<M>(A.col(0) * bj[0]);
      for (int k = 1; k < K; ++k) acc.noalias() += A.col(k) * bj[k];
    }
    cj = acc;
  }
}

}  // namespace

void OcpQp::resize(int N_, int nx_, int nu_, const std::vector<int>& ng) {
  N = N_;
  nx = nx_;
  nu = nu_;
  A.assign(N, Eigen::MatrixXd::Zero(nx, nx));
  B.assign(N, Eigen::MatrixXd::Zero(nx, nu));
  S.assign(N, Eigen::MatrixXd::Zero(nu, nx));
  R.assign(N, Eigen::MatrixXd::Zero(nu, nu));
  Q.assign(N + 1, Eigen::MatrixXd::Zero(nx, nx));
  b.assign(N, Eigen::VectorXd::Zero(nx));
  r.assign(N, Eigen::VectorXd::Zero(nu));
  q.assign(N + 1, Eigen::VectorXd::Zero(nx));
  const double inf = std::numeric_limits<double>::infinity();
  xl.assign(N + 1, Eigen::VectorXd::Constant(nx, -inf));
  xu.assign(N + 1, Eigen::VectorXd::Constant(nx, inf));
  ul.assign(N, Eigen::VectorXd::Constant(nu, -inf));
  uu.assign(N, Eigen::VectorXd::Constant(nu, inf));
  G.resize(N + 1);
  gl.resize(N + 1);
  for (int j = 0; j <= N; ++j) {
    const int n = j < static_cast<int>(ng.size()) ? ng[j] : 0;
    G[j] = Eigen::MatrixXd::Zero(n, nx);
    gl[j] = Eigen::VectorXd::Zero(n);
  }
  gpen.assign(N + 1, Eigen::VectorXd());
  for (int j = 0; j <= N; ++j) gpen[j] = Eigen::VectorXd::Zero(G[j].rows());
  CN.resize(0, nx);
  dN.resize(0);
}

RiccatiIpm::RiccatiIpm(int N, int nx, int nu) : N_(N), nx_(nx), nu_(nu) {
  x_.assign(N + 1, Eigen::VectorXd::Zero(nx));
  xs_ = x_;
  qt_ = x_;
  p_ = x_;
  u_.assign(N, Eigen::VectorXd::Zero(nu));
  us_ = u_;
  pi_.assign(N, Eigen::VectorXd::Zero(nx));
  pis_ = pi_;
  dpi_ = pi_;
  cq_ = x_;
  dx_ = x_;
  cr_ = u_;
  du_ = u_;
  gx_ = x_;
  gu_ = u_;
  rdyn_ = pi_;
  ox0_ = Eigen::VectorXd::Zero(nx);
  w_ = Eigen::VectorXd::Zero(nx);
  re_ = Eigen::VectorXd::Zero(nu);
  PA_.resize(nx, nx);
  Pt_.resize(nx, nx);
  PB_.resize(nx, nu);
  kernel_ = nu == 4 && (nx == 16 || nx == 17 || nx == 20 || nx == 21) ? nx : 0;
  rt_ = u_;
  k_ = u_;
  Qb_.assign(N + 1, Eigen::MatrixXd::Zero(nx, nx));
  P_ = Qb_;
  Rb_.assign(N, Eigen::MatrixXd::Zero(nu, nu));
  K_.assign(N, Eigen::MatrixXd::Zero(nu, nx));
  Se_ = K_;
  Lr_.assign(N, Eigen::MatrixXd::Zero(nu, nu));
}

double RiccatiIpm::row_value(const OcpQp& qp, const Row& w, const std::vector<Eigen::VectorXd>& x,
                             const std::vector<Eigen::VectorXd>& u) const {
  switch (w.kind) {
    case 0: return w.sign * x[w.stage][w.index];
    case 1: return w.sign * u[w.stage][w.index];
    default: {
      const Eigen::MatrixXd& G = qp.G[w.stage];
      const Eigen::VectorXd& xs = x[w.stage];
      double v = 0.0;
      for (int k = w.nz0; k < w.nz0 + w.nnz; ++k) v += G(w.index, nz_[k]) * xs[nz_[k]];
      return v;
    }
  }
}

double RiccatiIpm::row_rhs(const OcpQp& qp, const Row& w) const {
  switch (w.kind) {
    case 0: return w.sign > 0 ? qp.xl[w.stage][w.index] : -qp.xu[w.stage][w.index];
    case 1: return w.sign > 0 ? qp.ul[w.stage][w.index] : -qp.uu[w.stage][w.index];
    default: return qp.gl[w.stage][w.index];
  }
}

template <int NX, int NU> bool RiccatiIpm::factorize_fixed(const OcpQp& qp) {
  // The recursion of factorize_stages at compile-time sizes: every product C (+)= X Y with X
  // stored column-major (explicit transposes A^T, B^T, copied once per stage) so that a column
  // of C stays in registers (gemm_nn), and the symmetric forms of the Schur terms: with
  // M = L^{-1} Se, Se^T K = -M^T M; with Y = L^{-1} B^T Pm_{j+1}, the terminal rows' response
  // D = -sum_j Y^T Y. The same arithmetic as factorize_stages up to rounding.
  Mat<NX, NX> PA, PAt, At, P;
  Mat<NX, NU> PB, SeT;
  Mat<NU, NX> Bt;
  P_[N_] = Qb_[N_];
  const int nE = static_cast<int>(E_.rows());
  const bool basis = nE > 0;
  const bool x0_fixed = free0_.empty();
  if (basis) {
    Pm_ = E_.transpose();
    W_.resize(nx_, nE);
    BtW_.resize(nu_, nE);
    if (x0_fixed) D_.setZero(nE, nE);
  }
  for (int j = N_ - 1; j >= 0; --j) {
    const auto A = view<NX, NX>(qp.A[j]);
    const auto B = view<NX, NU>(qp.B[j]);
    const auto Pn = view<NX, NX>(P_[j + 1]);
    auto Se = view<NU, NX>(Se_[j]);
    auto K = view<NU, NX>(K_[j]);
    auto L = view<NU, NU>(Lr_[j]);
    At = A.transpose();
    Bt = B.transpose();
    gemm_nn<NX, NX, false, true>(Pn.data(), A.data(), PA.data(), NX);  // A's exact zeros
    gemm_nn<NX, NX, false>(Pn.data(), B.data(), PB.data(), NU);
    L = view<NU, NU>(Rb_[j]);
    gemm_nn<NU, NX, true>(Bt.data(), PB.data(), L.data(), NU);
    Se = view<NU, NX>(qp.S[j]);
    gemm_nn<NU, NX, true>(Bt.data(), PA.data(), Se.data(), NX);
    if (!cholesky_in_place(L)) return false;
    K = Se;
    lower_solve_in_place(L, K);  // K holds M = L^{-1} Se
    SeT = -K.transpose();         // -M^T
    P = view<NX, NX>(Qb_[j]);
    PAt = PA.transpose();
    gemm_nn<NX, NX, true, true>(PAt.data(), A.data(), P.data(), NX);  // (P A)^T A = A^T P A
    gemm_nn<NX, NU, true>(SeT.data(), K.data(), P.data(), NX);
    view<NX, NX>(P_[j]) = 0.5 * (P + P.transpose());
    upper_solve_in_place(L, K);  // K = L^{-T} M = Re^{-1} Se
    K = -K;
    if (!basis) continue;
    // Terminal basis: Pm_j = A^T Pm_{j+1} + Se^T Kb_j, Kb_j = -Re^{-1} B^T Pm_{j+1}.
    W_.swap(Pm_);  // W = Pm_{j+1}; Pm_ (the same size) receives Pm_j
    auto BtW = view<NU, Eigen::Dynamic>(BtW_);
    auto Kb = view<NU, Eigen::Dynamic>(Kb_[j]);
    gemm_nn<NU, NX, false>(Bt.data(), W_.data(), BtW.data(), nE);
    lower_solve_in_place(L, BtW);  // Y = L^{-1} B^T W
    if (x0_fixed) {
      if (nE == NX) {
        Mat<NX, NU> YT = -BtW.transpose();
        gemm_nn<NX, NU, true>(YT.data(), BtW.data(), D_.data(), NX);
      } else {
        D_.noalias() -= BtW.transpose() * BtW;
      }
    }
    Kb = -BtW;
    upper_solve_in_place(L, Kb);
    SeT = Se.transpose();
    gemm_nn<NX, NX, false>(At.data(), W_.data(), Pm_.data(), nE);
    gemm_nn<NX, NU, true>(SeT.data(), Kb.data(), Pm_.data(), nE);
  }
  if (basis && x0_fixed) D_ = (0.5 * (D_ + D_.transpose())).eval();
  return true;
}

template <int NX, int NU> bool RiccatiIpm::factorize_stages(const OcpQp& qp) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  // Riccati recursion P_j = Qb_j + A^T P A + Se^T K with Re = Rb + B^T P B = L L^T,
  // Se = S + B^T P A and K = -Re^{-1} Se.
  auto PA = view<NX, NX>(PA_);
  auto PB = view<NX, NU>(PB_);
  auto Pt = view<NX, NX>(Pt_);
  P_[N_] = Qb_[N_];
  for (int j = N_ - 1; j >= 0; --j) {
    const auto A = view<NX, NX>(qp.A[j]);
    const auto B = view<NX, NU>(qp.B[j]);
    const auto Pn = view<NX, NX>(P_[j + 1]);
    auto Se = view<NU, NX>(Se_[j]);
    auto K = view<NU, NX>(K_[j]);
    auto L = view<NU, NU>(Lr_[j]);
    auto P = view<NX, NX>(P_[j]);
    PA.noalias() = mul<kLazy>(Pn, A);
    PB.noalias() = mul<kLazy>(Pn, B);
    L = view<NU, NU>(Rb_[j]);
    L.noalias() += mul<kLazy>(B.transpose(), PB);
    Se = view<NU, NX>(qp.S[j]);
    Se.noalias() += mul<kLazy>(B.transpose(), PA);
    if (!cholesky_in_place(L)) return false;
    K = -Se;
    llt_solve_in_place(L, K);
    P = view<NX, NX>(Qb_[j]);
    P.noalias() += mul<kLazy>(A.transpose(), PA);
    P.noalias() += mul<kLazy>(Se.transpose(), K);
    Pt = P.transpose();
    P += Pt;
    P *= 0.5;
  }
  // Basis solutions for the terminal equality multipliers: the homogeneous problem with a unit
  // terminal gradient per equality, all at once as matrix recursions.
  // Backward: Pm_j = (A_j + B_j K_j)^T Pm_{j+1} (Pm_N = E^T), the tail's response to the
  // terminal multipliers, and Kb_j = -Re_j^{-1} B_j^T Pm_{j+1}. With x_0 fixed, the terminal
  // rows' response D = E Xb_N = sum_j Pm_{j+1}^T B_j Kb_j accumulates here, so the forward matrix recursion for Xb, Ub is needed only when
  // x_0 has free components (solve_general applies Kb to the multipliers' vector instead).
  const int nE = static_cast<int>(E_.rows());
  if (nE == 0) return true;
  Pm_ = E_.transpose();
  W_.resize(nx_, nE);
  BtW_.resize(nu_, nE);
  const bool x0_fixed = free0_.empty();
  if (x0_fixed) D_.setZero(nE, nE);
  auto D = view<Eigen::Dynamic, Eigen::Dynamic>(D_);
  for (int j = N_ - 1; j >= 0; --j) {
    W_.swap(Pm_);  // W = Pm_{j+1}; Pm_ (the same size) receives Pm_j
    const auto W = view<NX, Eigen::Dynamic>(W_);
    auto Pm = view<NX, Eigen::Dynamic>(Pm_);
    auto BtW = view<NU, Eigen::Dynamic>(BtW_);
    auto Kb = view<NU, Eigen::Dynamic>(Kb_[j]);
    const auto A = view<NX, NX>(qp.A[j]);
    const auto B = view<NX, NU>(qp.B[j]);
    const auto L = view<NU, NU>(Lr_[j]);
    const auto Se = view<NU, NX>(Se_[j]);
    BtW.noalias() = mul<kLazy>(B.transpose(), W);
    Kb = -BtW;
    llt_solve_in_place(L, Kb);
    Pm.noalias() = mul<kLazy>(A.transpose(), W);
    Pm.noalias() += mul<kLazy>(Se.transpose(), Kb);
    if (x0_fixed) D.noalias() += mul<kLazy>(BtW.transpose(), Kb);
  }
  return true;
}

void RiccatiIpm::apply_re_inverse(int j, Eigen::MatrixXd& M) const { llt_solve_in_place(Lr_[j], M); }

bool RiccatiIpm::factorize(const OcpQp& qp, double reg) {
  ++factorizations_;
  // Barrier-modified Hessians.
  for (int j = 0; j <= N_; ++j) {
    Qb_[j] = qp.Q[j];
    Qb_[j].diagonal().array() += reg;
    if (j < N_) {
      Rb_[j] = qp.R[j];
      Rb_[j].diagonal().array() += reg;
    }
  }
  for (size_t i = 0; i < rows_.size(); ++i) {
    const Row& w = rows_[i];
    const double s = sig_[i];
    if (w.kind == 0) Qb_[w.stage](w.index, w.index) += s;
    else if (w.kind == 1) Rb_[w.stage](w.index, w.index) += s;
    else {
      const Eigen::MatrixXd& G = qp.G[w.stage];
      Eigen::MatrixXd& Q = Qb_[w.stage];
      for (int a = w.nz0; a < w.nz0 + w.nnz; ++a) {
        const double ga = s * G(w.index, nz_[a]);
        for (int b = w.nz0; b < w.nz0 + w.nnz; ++b) Q(nz_[b], nz_[a]) += ga * G(w.index, nz_[b]);
      }
    }
  }
  bool factorized = false;
  with_kernel([&](auto nx, auto nu) {
    constexpr int NX = decltype(nx)::value, NU = decltype(nu)::value;
    if constexpr (NX == Eigen::Dynamic) factorized = this->template factorize_stages<NX, NU>(qp);
    else factorized = this->template factorize_fixed<NX, NU>(qp);
  });
  if (!factorized) return false;
  const int nE = static_cast<int>(E_.rows());
  if (!free0_.empty()) {
    const int nf = static_cast<int>(free0_.size());
    Pff_.resize(nf, nf);  // no-ops after the first factorisation (the sizes are the QP's)
    for (int a = 0; a < nf; ++a)
      for (int c = 0; c < nf; ++c) Pff_(a, c) = P_[0](free0_[a], free0_[c]);
    P0chol_.compute(Pff_);
    if (P0chol_.info() != Eigen::Success) return false;
  }
  if (nE > 0 && !free0_.empty()) {  // Pm_ is Pm_0 here
    const int nf = static_cast<int>(free0_.size());
    Xb_[0].setZero();
    rhs0_.resize(nf, nE);
    for (int a = 0; a < nf; ++a) rhs0_.row(a) = -Pm_.row(free0_[a]);
    P0chol_.solveInPlace(rhs0_);
    for (int a = 0; a < nf; ++a) Xb_[0].row(free0_[a]) = rhs0_.row(a);
    for (int j = 0; j < N_; ++j) {
      Ub_[j] = Kb_[j];
      Ub_[j].noalias() += K_[j] * Xb_[j];
      Xb_[j + 1].noalias() = qp.A[j] * Xb_[j];
      Xb_[j + 1].noalias() += qp.B[j] * Ub_[j];
    }
    D_.noalias() = E_ * Xb_[N_];
  }
  if (nE > 0) {
    Dlu_.compute(D_);
    // Dependent terminal rows (e.g. a linearised terminal point that the fixed components
    // already determine) make D singular: fail rather than divide by rounding noise.
    if (!std::isfinite(D_.sum()) || std::abs(Dlu_.determinant()) == 0.0 ||
        Dlu_.rcond() < 1e-14)
      return false;
  }
  return true;
}

void RiccatiIpm::feedback_gains(const OcpQp& qp, std::vector<Eigen::MatrixXd>& K) const {
  // Tail problem from stage j with x_j given: u_i = k_i + K_i x_i + Kb_i nu, nu the terminal
  // multipliers. Pm_j = (A + B K)^T Pm_{j+1}, Pm_N = E^T maps x_j to E x_N; the terminal rows'
  // response to nu is D_j = sum_{i >= j} Pm_{i+1}^T B_i Kb_i = -(positive semidefinite). So
  // nu = -D_j^{-1} Pm_j^T dx_j and K_full = K_j - Kb_j D_j^{-1} Pm_j^T.
  K.assign(N_, Eigen::MatrixXd::Zero(nu_, nx_));
  const int nE = static_cast<int>(E_.rows());
  Eigen::MatrixXd Pm = E_.transpose(), W, Kb, M = Eigen::MatrixXd::Zero(nE, nE), Ms;
  Eigen::LLT<Eigen::MatrixXd> llt(nE);
  for (int j = N_ - 1; j >= 0; --j) {
    K[j] = K_[j];
    if (nE == 0) continue;
    W = Pm;
    Kb = qp.B[j].transpose() * W;
    apply_re_inverse(j, Kb);
    Kb = -Kb;
    M.noalias() -= W.transpose() * qp.B[j] * Kb;  // M = -D_j
    Pm = qp.A[j].transpose() * W;
    Pm.noalias() += Se_[j].transpose() * Kb;
    // M is positive semidefinite; where the tail controls every terminal row (all stages but the
    // last few) it is well conditioned and its Cholesky factor gives M^-1 at a tenth of the
    // eigendecomposition's cost. An estimated condition number beyond 1e8 (eigenvalues within
    // a factor nE of the pseudo-inverse's cut, 1e-10 of the largest) takes the pseudo-inverse.
    Ms = 0.5 * (M + M.transpose());
    llt.compute(Ms);
    if (llt.info() == Eigen::Success && llt.rcond() > 1e-8) {
      K[j].noalias() += Kb * llt.solve(Pm.transpose());
      continue;
    }
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Ms);
    const Eigen::VectorXd& ev = es.eigenvalues();
    const double cut = 1e-10 * std::max(ev.cwiseAbs().maxCoeff(), 1e-300);
    Eigen::VectorXd inv(nE);
    for (int e = 0; e < nE; ++e) inv[e] = ev[e] > cut ? 1.0 / ev[e] : 0.0;
    const Eigen::MatrixXd Mpinv = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
    K[j].noalias() += Kb * (Mpinv * Pm.transpose());
  }
}

void RiccatiIpm::backward_vectors(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                                  const std::vector<Eigen::VectorXd>& gr, bool offsets) {
  with_kernel([&](auto nx, auto nu) {
    this->template backward_vectors_t<decltype(nx)::value, decltype(nu)::value>(qp, gq, gr, offsets);
  });
}

template <int NX, int NU>
void RiccatiIpm::backward_vectors_t(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                                    const std::vector<Eigen::VectorXd>& gr, bool offsets) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  auto w = view<NX>(w_);
  auto re = view<NU>(re_);
  p_[N_] = gq[N_];
  for (int j = N_ - 1; j >= 0; --j) {
    const auto A = view<NX, NX>(qp.A[j]);
    const auto B = view<NX, NU>(qp.B[j]);
    const auto L = view<NU, NU>(Lr_[j]);
    const auto Se = view<NU, NX>(Se_[j]);
    auto k = view<NU>(k_[j]);
    auto p = view<NX>(p_[j]);
    w = view<NX>(p_[j + 1]);
    if (offsets) w.noalias() += mul<kLazy>(view<NX, NX>(P_[j + 1]), view<NX>((*ob_)[j]));
    re = view<NU>(gr[j]);
    re.noalias() += mul<kLazy>(B.transpose(), w);
    llt_solve_in_place(L, re);
    k = -re;
    p = view<NX>(gq[j]);
    p.noalias() += mul<kLazy>(A.transpose(), w);
    p.noalias() += mul<kLazy>(Se.transpose(), k);
  }
}

void RiccatiIpm::forward(const OcpQp& qp, bool offsets, std::vector<Eigen::VectorXd>& x,
                         std::vector<Eigen::VectorXd>& u) {
  x[0].setZero();
  if (offsets)
    for (int i : fixed0_) x[0][i] = ox0_[i];
  if (!free0_.empty()) {
    Eigen::VectorXd& rhs = xf0_;
    rhs.resize(free0_.size());
    for (size_t a = 0; a < free0_.size(); ++a) {
      double s = p_[0][free0_[a]];
      for (int i : fixed0_) s += P_[0](free0_[a], i) * x[0][i];
      rhs[a] = -s;
    }
    P0chol_.solveInPlace(rhs);
    for (size_t a = 0; a < free0_.size(); ++a) x[0][free0_[a]] = rhs[a];
  }
  with_kernel([&](auto nx, auto nu) {
    this->template forward_t<decltype(nx)::value, decltype(nu)::value>(qp, offsets, x, u);
  });
}

template <int NX, int NU>
void RiccatiIpm::forward_t(const OcpQp& qp, bool offsets, std::vector<Eigen::VectorXd>& x,
                           std::vector<Eigen::VectorXd>& u) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  for (int j = 0; j < N_; ++j) {
    const auto xj = view<NX>(x[j]);
    auto uj = view<NU>(u[j]);
    auto xn = view<NX>(x[j + 1]);
    uj = view<NU>(k_[j]);
    uj.noalias() += mul<kLazy>(view<NU, NX>(K_[j]), xj);
    xn.noalias() = mul<kLazy>(view<NX, NX>(qp.A[j]), xj);
    xn.noalias() += mul<kLazy>(view<NX, NU>(qp.B[j]), uj);
    if (offsets) xn += view<NX>((*ob_)[j]);
  }
}

template <int NX, int NU>
void RiccatiIpm::terminal_correction_t(const OcpQp& qp, const Eigen::VectorXd& nu,
                                       std::vector<Eigen::VectorXd>& x,
                                       std::vector<Eigen::VectorXd>& u) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  // The multipliers' part of the solution by a forward vector recursion from dx_0 = 0:
  // du_j = Kb_j nu + K_j dx_j, dx_{j+1} = A_j dx_j + B_j du_j.
  thread_local Eigen::VectorXd dxv, duv, dxnv;  // scratch: allocated once per thread and size
  dxv.setZero(nx_);
  duv.resize(nu_);
  dxnv.resize(nx_);
  auto dxj = view<NX>(dxv);
  auto duj = view<NU>(duv);
  auto dxn = view<NX>(dxnv);
  for (int j = 0; j < N_; ++j) {
    duj.noalias() = mul<kLazy>(view<NU, Eigen::Dynamic>(Kb_[j]), nu);
    duj.noalias() += mul<kLazy>(view<NU, NX>(K_[j]), dxj);
    view<NX>(x[j]) += dxj;
    view<NU>(u[j]) += duj;
    dxn.noalias() = mul<kLazy>(view<NX, NX>(qp.A[j]), dxj);
    dxn.noalias() += mul<kLazy>(view<NX, NU>(qp.B[j]), duj);
    dxj = dxn;
  }
  view<NX>(x[N_]) += dxj;
}

template <int NX, int NU>
void RiccatiIpm::dynamics_multipliers_t(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                                        const std::vector<Eigen::VectorXd>& x,
                                        const std::vector<Eigen::VectorXd>& u,
                                        const Eigen::VectorXd& nu, std::vector<Eigen::VectorXd>& pi) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  // From the stationarity of the barrier-modified problem in x_j, j = N..1.
  auto w = view<NX>(w_);
  for (int j = N_; j >= 1; --j) {
    w.noalias() = mul<kLazy>(view<NX, NX>(Qb_[j]), view<NX>(x[j]));
    w += view<NX>(gq[j]);
    if (j < N_) {
      w.noalias() += mul<kLazy>(view<NU, NX>(qp.S[j]).transpose(), view<NU>(u[j]));
      w.noalias() += mul<kLazy>(view<NX, NX>(qp.A[j]).transpose(), view<NX>(pi[j]));
    } else {
      w_.noalias() += E_.transpose() * nu;
    }
    pi[j - 1] = w_;
  }
}

template <int NX, int NU> double RiccatiIpm::control_residuals_t(const OcpQp& qp) {
  constexpr bool kLazy = NX != Eigen::Dynamic;
  // cr_j = Rb_j u_j + S_j x_j + rt_j + B_j^T pi_j, the stationarity in u of the last solve.
  double worst = 0.0;
  for (int j = 0; j < N_; ++j) {
    auto cr = view<NU>(cr_[j]);
    cr.noalias() = mul<kLazy>(view<NU, NU>(Rb_[j]), view<NU>(us_[j]));
    cr.noalias() += mul<kLazy>(view<NU, NX>(qp.S[j]), view<NX>(xs_[j]));
    cr += view<NU>(rt_[j]);
    cr.noalias() += mul<kLazy>(view<NX, NU>(qp.B[j]).transpose(), view<NX>(pis_[j]));
    worst = std::max(worst, cr.cwiseAbs().maxCoeff());
  }
  return worst;
}

void RiccatiIpm::solve_general(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                               const std::vector<Eigen::VectorXd>& gr, bool offsets,
                               std::vector<Eigen::VectorXd>& x, std::vector<Eigen::VectorXd>& u,
                               std::vector<Eigen::VectorXd>& pi, Eigen::VectorXd& nu) {
  backward_vectors(qp, gq, gr, offsets);
  forward(qp, offsets, x, u);
  const int nE = static_cast<int>(E_.rows());
  nu.setZero(nE);
  if (nE > 0) {
    Eigen::VectorXd& res = resE_;
    res.resize(nE);
    res.noalias() = -(E_ * x[N_]);
    if (offsets) res += oe_;
    nu = Dlu_.solve(res);
    if (free0_.empty()) {
      with_kernel([&](auto nx, auto nu_) {
        this->template terminal_correction_t<decltype(nx)::value, decltype(nu_)::value>(qp, nu, x, u);
      });
    } else {
      for (int j = 0; j <= N_; ++j) x[j].noalias() += Xb_[j] * nu;
      for (int j = 0; j < N_; ++j) u[j].noalias() += Ub_[j] * nu;
    }
  }
  // Multipliers of the dynamics from the stationarity of the barrier-modified problem in x.
  with_kernel([&](auto nx, auto nu_) {
    this->template dynamics_multipliers_t<decltype(nx)::value, decltype(nu_)::value>(qp, gq, x, u, nu, pi);
  });
}

void RiccatiIpm::point_offsets(const OcpQp& qp) {
  ob_ = &qp.b;
  for (int i : fixed0_) ox0_[i] = qp.xl[0][i];
  oe_ = eN_;
}

void RiccatiIpm::step_offsets(const OcpQp& qp) {
  // Lagrangian L = cost + sum_j pi_j^T (A_j x_j + B_j u_j + b_j - x_{j+1}) + nu^T (E x_N - eN)
  // - sum_i lam_i (a_i^T z - d_i): gx_, gu_ are its gradient less the rows' part.
  for (int j = 0; j <= N_; ++j) {
    gx_[j].noalias() = qp.Q[j] * x_[j];
    gx_[j] += qp.q[j];
    if (j < N_) {
      gx_[j].noalias() += qp.S[j].transpose() * u_[j];
      gx_[j].noalias() += qp.A[j].transpose() * pi_[j];
      gu_[j].noalias() = qp.R[j] * u_[j];
      gu_[j].noalias() += qp.S[j] * x_[j];
      gu_[j] += qp.r[j];
      gu_[j].noalias() += qp.B[j].transpose() * pi_[j];
      rdyn_[j].noalias() = qp.A[j] * x_[j];
      rdyn_[j].noalias() += qp.B[j] * u_[j];
      rdyn_[j] += qp.b[j];
      rdyn_[j] -= x_[j + 1];
    } else if (E_.rows() > 0) {
      gx_[j].noalias() += E_.transpose() * nu_iter_;
    }
    if (j > 0) gx_[j] -= pi_[j - 1];
  }
  ob_ = &rdyn_;
  for (int i : fixed0_) ox0_[i] = qp.xl[0][i] - x_[0][i];
  oe_ = eN_;
  if (E_.rows() > 0) oe_.noalias() -= E_ * x_[N_];
}

void RiccatiIpm::solve_kkt(const OcpQp& qp) {
  solve_general(qp, qt_, rt_, true, xs_, us_, pis_, nuE_);
  // Iterative refinement: the residual of the stationarity in u (and in the free part of x_0),
  // which large barrier weights make inexact, is solved for once more and subtracted.
  double scale = 0.0;
  for (int j = 0; j < N_; ++j) scale = std::max(scale, rt_[j].cwiseAbs().maxCoeff());
  for (int pass = 0; pass < 1; ++pass) {
    double worst = 0.0;
    with_kernel([&](auto nx, auto nu) {
      worst = this->template control_residuals_t<decltype(nx)::value, decltype(nu)::value>(qp);
    });
    for (int j = 0; j <= N_; ++j) cq_[j].setZero();
    if (!free0_.empty()) {
      w_.noalias() = Qb_[0] * xs_[0];
      w_ += qt_[0];
      w_.noalias() += qp.S[0].transpose() * us_[0];
      w_.noalias() += qp.A[0].transpose() * pis_[0];
      for (int i : free0_) {
        cq_[0][i] = w_[i];
        worst = std::max(worst, std::abs(w_[i]));
      }
    }
    if (!(worst > 1e-10 * (scale + 1e-300))) break;
    solve_general(qp, cq_, cr_, false, dx_, du_, dpi_, dnu_);
    for (int j = 0; j <= N_; ++j) xs_[j] -= dx_[j];
    for (int j = 0; j < N_; ++j) {
      us_[j] -= du_[j];
      pis_[j] -= dpi_[j];
    }
    nuE_ -= dnu_;
  }
}

bool RiccatiIpm::solve(const OcpQp& qp, OcpQpSolution& sol, const RiccatiIpmOptions& opt) {
  factorizations_ = 0;
  bool warm_used = false;
  bool ok = solve_from(qp, sol, opt, true, &warm_used);
  if (!ok && warm_used) ok = solve_from(qp, sol, opt, false, &warm_used);  // the cold start decides
  sol.factorizations = factorizations_;
  return ok;
}

bool RiccatiIpm::solve_from(const OcpQp& qp, OcpQpSolution& sol, const RiccatiIpmOptions& opt,
                            bool allow_warm, bool* warm_used) {
  // Inequality rows and equality sets.
  rows_.clear();
  nz_.clear();
  fixed0_.clear();
  free0_.clear();
  fixedN_.clear();
  for (int j = 0; j <= N_; ++j) {
    for (int i = 0; i < nx_; ++i) {
      const double lo = qp.xl[j][i], hi = qp.xu[j][i];
      const bool eq = std::isfinite(lo) && lo == hi;
      if (j == 0 && eq) { fixed0_.push_back(i); continue; }
      if (j == 0) free0_.push_back(i);
      if (j == N_ && eq && N_ > 0) { fixedN_.push_back(i); continue; }
      if (std::isfinite(lo)) rows_.push_back({j, 0, i, 1.0});
      if (std::isfinite(hi)) rows_.push_back({j, 0, i, -1.0});
    }
    if (j < N_)
      for (int i = 0; i < nu_; ++i) {
        if (std::isfinite(qp.ul[j][i])) rows_.push_back({j, 1, i, 1.0});
        if (std::isfinite(qp.uu[j][i])) rows_.push_back({j, 1, i, -1.0});
      }
    for (int g = 0; g < qp.G[j].rows(); ++g) {
      const double rho = g < qp.gpen[j].size() && qp.gpen[j][g] > 0.0 ? qp.gpen[j][g] : 0.0;
      // Its non-zero columns: an obstacle's row acts on 3 positions (or a point's few states),
      // so its products below run over those only. A NaN entry counts as non-zero.
      const int nz0 = static_cast<int>(nz_.size());
      for (int c = 0; c < nx_; ++c)
        if (!(qp.G[j](g, c) == 0.0)) nz_.push_back(c);
      rows_.push_back({j, 2, g, 1.0, rho, nz0, static_cast<int>(nz_.size()) - nz0});
    }
  }
  const int m = static_cast<int>(rows_.size());
  if (N_ == 0 && qp.CN.rows() > 0) return false;  // terminal rows need a stage to act on
  const int ncn = N_ > 0 ? static_cast<int>(qp.CN.rows()) : 0;
  const int nE = static_cast<int>(fixedN_.size()) + ncn;
  E_.setZero(nE, nx_);
  eN_.resize(nE);
  for (size_t e = 0; e < fixedN_.size(); ++e) {
    E_(e, fixedN_[e]) = 1.0;
    eN_[e] = qp.xl[N_][fixedN_[e]];
  }
  if (ncn > 0) {
    E_.bottomRows(ncn) = qp.CN;
    eN_.tail(ncn) = qp.dN;
  }
  // Sized here only, and N_, nx_, nu_ are the solver's: allocated again only when the number of
  // terminal rows changes (an SQP's QPs share it), else zeroed in place.
  if (Xb_.empty() || Xb_[0].cols() != nE) {
    Xb_.assign(N_ + 1, Eigen::MatrixXd::Zero(nx_, nE));
    Ub_.assign(N_, Eigen::MatrixXd::Zero(nu_, nE));
    Kb_ = Ub_;
  } else {
    for (auto& m : Xb_) m.setZero();
    for (auto& m : Ub_) m.setZero();
    for (auto& m : Kb_) m.setZero();
  }
  D_.resize(nE, nE);
  t_.resize(m); lam_.resize(m); sig_.resize(m); dt_.resize(m); dlam_.resize(m);
  tz_.resize(m); rp_.resize(m); rc_.resize(m); v_.resize(m); a0_.resize(m);
  s_.setZero(m); ls_.setZero(m); ds_.setZero(m); rcs_.setZero(m);
  int m_soft = 0;
  for (const Row& w : rows_) m_soft += w.rho > 0.0;
  auto soft = [&](int i) { return rows_[i].rho > 0.0; };
  Eigen::VectorXd &ds_aff = ds_aff_, &dls_aff = dls_aff_, &d = d_, &dt_aff = dt_aff_, &dlam_aff = dlam_aff_;
  ds_aff.resize(m);  // members: no-ops after the first solve of a shape
  dls_aff.resize(m);
  d.resize(m);
  dt_aff.resize(m);
  dlam_aff.resize(m);
  for (int i = 0; i < m; ++i) d[i] = row_rhs(qp, rows_[i]);

  // Warm start: the previous solve's multipliers on the same rows (its slacks at the new primal
  // start), complementarity products pushed up to warm_mu; else the cold start below.
  bool warm = allow_warm && opt.warm_start != RiccatiIpmOptions::WarmStart::kCold && warm_valid_ && m > 0 &&
              static_cast<int>(warm_rows_.size()) == m && warm_nE_ == nE;
  for (int i = 0; warm && i < m; ++i) {
    const Row &a = rows_[i], &b = warm_rows_[i];
    warm = a.stage == b.stage && a.kind == b.kind && a.index == b.index && a.sign == b.sign &&
           (a.rho > 0.0) == (b.rho > 0.0);
  }
  *warm_used = warm;
  warm_valid_ = false;  // until this solve converges
  // qt_, rt_ = the base gradients (the QP's q, r, or gx_, gu_ for a step) less the rows times vv.
  auto set_gradients_from = [&](const Eigen::VectorXd& vv, const std::vector<Eigen::VectorXd>& bx,
                                const std::vector<Eigen::VectorXd>& bu) {
    for (int j = 0; j <= N_; ++j) qt_[j] = bx[j];
    for (int j = 0; j < N_; ++j) rt_[j] = bu[j];
    for (int i = 0; i < m; ++i) {
      const Row& w = rows_[i];
      if (w.kind == 0) qt_[w.stage][w.index] -= w.sign * vv[i];
      else if (w.kind == 1) rt_[w.stage][w.index] -= w.sign * vv[i];
      else
        for (int k = w.nz0; k < w.nz0 + w.nnz; ++k) qt_[w.stage][nz_[k]] -= vv[i] * qp.G[w.stage](w.index, nz_[k]);
    }
  };
  auto set_gradients = [&](const Eigen::VectorXd& vv) { set_gradients_from(vv, qp.q, qp.r); };
  // The largest residual of the QP's linear KKT conditions at the iterate (x_, u_, pi_, nu_iter_,
  // lam_): stationarity in u_j, in x_j (x_0: its free components), the dynamics, the fixed x_0
  // and the terminal rows. qt_, rt_ receive the gradients less the rows' multipliers.
  auto linear_residual = [&]() {
    step_offsets(qp);
    set_gradients_from(lam_, gx_, gu_);
    double r = 0.0;
    for (int j = 0; j <= N_; ++j) {
      if (j > 0) r = std::max(r, qt_[j].cwiseAbs().maxCoeff());
      if (j < N_) r = std::max({r, rt_[j].cwiseAbs().maxCoeff(), rdyn_[j].cwiseAbs().maxCoeff()});
    }
    for (int i : free0_) r = std::max(r, std::abs(qt_[0][i]));
    for (int i : fixed0_) r = std::max(r, std::abs(ox0_[i]));
    if (nE > 0) r = std::max(r, oe_.cwiseAbs().maxCoeff());
    return r;
  };
  double mu0 = -1.0;
  double res_scale = 1.0;  // residual of the stationarity and dynamics, relative to the cold start
  double cold_res0 = -1.0;
  if (warm) {
    if (opt.warm_start == RiccatiIpmOptions::WarmStart::kZero) {
      for (int j = 0; j <= N_; ++j) x_[j].setZero();
      for (int j = 0; j < N_; ++j) u_[j].setZero();
    } else {
      x_ = warm_x_;
      u_ = warm_u_;
    }
    const double mu_w = opt.warm_mu * warm_mu0_;
    for (int i = 0; i < m; ++i) {
      double ti = row_value(qp, rows_[i], x_, u_) - d[i];
      double li = warm_lam_[i];
      if (soft(i)) {
        s_[i] = std::max(warm_s_[i], std::sqrt(mu_w));
        ti += s_[i];
        li = std::min(li, 0.99 * rows_[i].rho);  // ls = rho - lam stays positive
      }
      ti = std::max(ti, 0.0);
      li = std::max(li, 0.0);
      if (ti * li < mu_w) {
        // The smaller factor moves: an active row keeps its multiplier, an inactive its slack.
        if (ti >= li && ti > std::sqrt(mu_w)) li = mu_w / ti;
        else if (li > ti && li > std::sqrt(mu_w)) ti = mu_w / li;
        else ti = li = std::sqrt(mu_w);
      }
      t_[i] = ti;
      lam_[i] = li;
      if (soft(i)) ls_[i] = rows_[i].rho - li;
    }
    pi_ = warm_pi_;
    nu_iter_ = warm_nu_;
    mu0 = warm_mu0_;
    res_scale = linear_residual() / warm_res0_;
  } else {
    // Start: the equality-constrained solution with unit barrier weights, slacks pushed inside.
    for (int j = 0; j <= N_; ++j) x_[j].setZero();
    for (int j = 0; j < N_; ++j) u_[j].setZero();
    lam_.setOnes();
    t_.setOnes();
    sig_ = lam_.cwiseQuotient(t_);
    if (m > 0) {
      // Target the middle of the bounds: v = sigma * d reproduces min 1/2 z'Hz + g'z + 1/2 sum (a'z - d)^2.
      if (!factorize(qp, opt.regularization)) return false;
      for (int i = 0; i < m; ++i) v_[i] = sig_[i] * d[i];
      set_gradients(v_);
      point_offsets(qp);
      solve_kkt(qp);
      x_ = xs_;
      u_ = us_;
      for (int i = 0; i < m; ++i) {
        const double s = row_value(qp, rows_[i], x_, u_) - d[i];
        t_[i] = std::max(std::abs(s), 1.0);
        if (soft(i)) {
          // Elastic: the slack starts at what the row misses, plus one.
          s_[i] = std::max(1.0, 1.0 - s);
          t_[i] = std::max(std::abs(s + s_[i]), 1.0);
        }
      }
      lam_.setOnes();
      for (int i = 0; i < m; ++i)
        if (soft(i)) {
          lam_[i] = 0.5 * std::min(1.0, rows_[i].rho);
          ls_[i] = rows_[i].rho - lam_[i];
        }
    }
    nu_iter_ = nuE_;
    pi_ = pis_;
    if (m == 0) nu_iter_.setZero(nE);
    // The reference of the residual test for later warm starts.
    if (m > 0) cold_res0 = linear_residual();
  }
  sol.converged = false;
  int it = 0;
  for (; it < opt.max_iter; ++it) {
    if (opt.interrupted && opt.interrupted()) {
      sol.iterations = it;
      return false;
    }
    for (int i = 0; i < m; ++i) {
      a0_[i] = row_value(qp, rows_[i], x_, u_);
      rp_[i] = a0_[i] - d[i] + s_[i] - t_[i];
    }
    const double mu = m > 0 ? (t_.dot(lam_) + s_.dot(ls_)) / (m + m_soft) : 0.0;
    if (mu0 < 0) mu0 = std::max(mu, 1e-300);
    const double rp_norm = m > 0 ? rp_.cwiseAbs().maxCoeff() : 0.0;
    if (it > 0 && mu <= opt.tol * mu0 && rp_norm <= opt.tol && res_scale <= opt.tol) {
      sol.converged = true;
      break;
    }
    if (m == 0 && it > 0) {
      sol.converged = true;
      break;
    }
    // Hard rows: sigma = lam / t. Elastic rows (slack s, its multiplier ls = rho - lam kept
    // exactly, so dls = -dlam): eliminating ds and dt gives sigma = 1 / (t / lam + s / ls).
    for (int i = 0; i < m; ++i)
      sig_[i] = soft(i) ? 1.0 / (t_[i] / lam_[i] + s_[i] / ls_[i]) : lam_[i] / t_[i];
    if (!factorize(qp, opt.regularization)) return false;
    // The Newton step in residual form (step_offsets): with dt = a^T dz + rp and dlam = -(rc +
    // lam dt) / t, the step solves the barrier-modified equality QP whose gradient is the
    // Lagrangian's at the iterate less the rows times v = lam - (rc + lam rp) / t, rc = lam t -
    // target (elastic rows: v = lam + sigma (rcs / ls - rc / lam - rp), rcs = s ls - target), and
    // whose offsets are the equality rows' residuals. Its rounding error scales with the step,
    // so the KKT residuals keep falling to the end (the solve of the point instead carried the
    // error of its large barrier weights lambda / t into every multiplier, ~1e-5 on O(1) data).
    step_offsets(qp);
    auto step = [&](const Eigen::VectorXd& rc, const Eigen::VectorXd& rcs) {
      for (int i = 0; i < m; ++i)
        v_[i] = soft(i) ? lam_[i] + sig_[i] * (rcs[i] / ls_[i] - rc[i] / lam_[i] - rp_[i])
                        : lam_[i] - (rc[i] + lam_[i] * rp_[i]) / t_[i];
      set_gradients_from(v_, gx_, gu_);
      solve_kkt(qp);
      for (int i = 0; i < m; ++i) {
        const double adz = row_value(qp, rows_[i], xs_, us_);
        if (soft(i)) {
          dlam_[i] = sig_[i] * (rcs[i] / ls_[i] - rc[i] / lam_[i] - rp_[i] - adz);
          dt_[i] = -(rc[i] + t_[i] * dlam_[i]) / lam_[i];
          ds_[i] = (-rcs[i] + s_[i] * dlam_[i]) / ls_[i];
        } else {
          dt_[i] = adz + rp_[i];
          dlam_[i] = -(rc[i] + lam_[i] * dt_[i]) / t_[i];
        }
      }
    };
    // The largest step keeping t, lam (and s, ls) nonnegative, at most a_cap.
    auto max_step = [&](const Eigen::VectorXd& dt, const Eigen::VectorXd& dl, const Eigen::VectorXd& ds,
                        double a_cap) {
      double a = a_cap;
      for (int i = 0; i < m; ++i) {
        if (dt[i] < 0) a = std::min(a, -t_[i] / dt[i]);
        if (dl[i] < 0) a = std::min(a, -lam_[i] / dl[i]);
        if (soft(i)) {
          if (ds[i] < 0) a = std::min(a, -s_[i] / ds[i]);
          if (dl[i] > 0) a = std::min(a, ls_[i] / dl[i]);  // dls = -dlam
        }
      }
      return a;
    };
    if (m == 0) {
      set_gradients(v_);
      point_offsets(qp);
      solve_kkt(qp);
      x_ = xs_;
      u_ = us_;
      nu_iter_ = nuE_;
      pi_ = pis_;
      res_scale = 0.0;
      continue;
    }
    // Predictor (affine scaling).
    for (int i = 0; i < m; ++i) {
      rc_[i] = lam_[i] * t_[i];
      rcs_[i] = s_[i] * ls_[i];
    }
    step(rc_, rcs_);
    dt_aff = dt_;
    dlam_aff = dlam_;
    ds_aff = ds_;
    dls_aff = -dlam_;
    for (int i = 0; i < m; ++i)
      if (!soft(i)) dls_aff[i] = 0.0;
    const double a_aff = max_step(dt_aff, dlam_aff, ds_aff, 1.0);
    const double mu_aff = ((t_ + a_aff * dt_aff).dot(lam_ + a_aff * dlam_aff) +
                           (s_ + a_aff * ds_aff).dot(ls_ + a_aff * dls_aff)) / (m + m_soft);
    // Mehrotra's centring, but never aiming below a tenth of the target complementarity: large
    // barrier weights lambda / t past that only cost accuracy in the multipliers.
    const double sigma = std::max(std::pow(std::max(0.0, mu_aff / std::max(mu, 1e-300)), 3),
                                  std::min(1.0, 0.1 * opt.tol * mu0 / std::max(mu, 1e-300)));
    // Corrector.
    for (int i = 0; i < m; ++i) {
      rc_[i] = lam_[i] * t_[i] + dt_aff[i] * dlam_aff[i] - sigma * mu;
      rcs_[i] = soft(i) ? s_[i] * ls_[i] + ds_aff[i] * dls_aff[i] - sigma * mu : 0.0;
    }
    step(rc_, rcs_);
    // Fraction to the boundary: tau = max(0.995, min(0.9999, 1 - 10 mu / mu0)) of the largest
    // step, closer to the boundary as the complementarity falls (Ipopt's rule in spirit), so that
    // a step near the solution removes more than 99.5 % of the residuals: 6.8 -> 5.8
    // factorisations per QP on h10 (at every size; docs/performance.md).
    const double tau = std::max(0.995, std::min(0.9999, 1.0 - 10.0 * mu / mu0));
    const double alpha = tau * max_step(dt_, dlam_, ds_, 1.0);
    for (int j = 0; j <= N_; ++j) x_[j] += alpha * xs_[j];
    for (int j = 0; j < N_; ++j) u_[j] += alpha * us_[j];
    t_ += alpha * dt_;
    lam_ += alpha * dlam_;
    for (int i = 0; i < m; ++i)
      if (soft(i)) {
        s_[i] += alpha * ds_[i];
        ls_[i] = rows_[i].rho - lam_[i];
      }
    nu_iter_ += alpha * nuE_;
    for (int j = 0; j < N_; ++j) pi_[j] += alpha * pis_[j];
    res_scale *= (1.0 - alpha);
    if (!std::isfinite(t_.sum()) || !std::isfinite(lam_.sum())) return false;
  }
  sol.iterations = it;
  sol.x = x_;
  sol.u = u_;
  sol.lam_xl.assign(N_ + 1, Eigen::VectorXd::Zero(nx_));
  sol.lam_xu = sol.lam_xl;
  sol.lam_ul.assign(N_, Eigen::VectorXd::Zero(nu_));
  sol.lam_uu = sol.lam_ul;
  sol.lam_g.resize(N_ + 1);
  sol.g_slack.resize(N_ + 1);
  for (int j = 0; j <= N_; ++j) {
    sol.lam_g[j] = Eigen::VectorXd::Zero(qp.G[j].rows());
    sol.g_slack[j] = Eigen::VectorXd::Zero(qp.G[j].rows());
  }
  for (int i = 0; i < m; ++i) {
    const Row& w = rows_[i];
    if (w.kind == 0) (w.sign > 0 ? sol.lam_xl : sol.lam_xu)[w.stage][w.index] = lam_[i];
    else if (w.kind == 1) (w.sign > 0 ? sol.lam_ul : sol.lam_uu)[w.stage][w.index] = lam_[i];
    else {
      sol.lam_g[w.stage][w.index] = lam_[i];
      sol.g_slack[w.stage][w.index] = s_[i];
    }
  }
  sol.pi = pi_;
  sol.nu_cn = nu_iter_.tail(ncn);
  warm_valid_ = sol.converged && m > 0;
  if (warm_valid_) {
    warm_rows_ = rows_;
    warm_nE_ = nE;
    warm_lam_ = lam_;
    warm_s_ = s_;
    warm_x_ = x_;
    warm_u_ = u_;
    warm_pi_ = pi_;
    warm_nu_ = nu_iter_;
    warm_mu0_ = mu0;
    if (cold_res0 >= 0.0) warm_res0_ = std::max(cold_res0, 1e-300);
  }
  return sol.converged;
}

}  // namespace qtraj
