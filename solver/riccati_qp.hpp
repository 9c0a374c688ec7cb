#pragma once
// A structured interior-point QP solver for optimal-control QPs (HPIPM's method in spirit):
// primal-dual Mehrotra predictor-corrector whose Newton steps are Riccati recursions over the
// stages, O(N (nx + nu)^3) per iteration instead of a sparse factorisation of the whole KKT.
//
//   min  sum_{j<N} 1/2 [x;u]_j^T [Q S^T; S R]_j [x;u]_j + [q;r]_j^T [x;u]_j + 1/2 x_N^T Q_N x_N + q_N^T x_N
//   s.t. x_{j+1} = A_j x_j + B_j u_j + b_j                      j = 0..N-1
//        xl_j <= x_j <= xu_j,  ul_j <= u_j <= uu_j             (+-inf: no bound)
//        G_j x_j >= gl_j                                       general rows on the state
//          (elastic rows, gpen_j > 0: G_j x_j + s_j >= gl_j, s_j >= 0, + gpen_j^T s_j in the cost:
//          the l1 relaxation of an inconsistent linearisation, solved inside the same IPM with the
//          slack eliminated row by row)
//        CN x_N = dN                                           general terminal equalities
// Components with xl == xu are equalities: eliminated at stage 0, enforced at stage N through
// multipliers (a Schur complement over Riccati solutions, together with the rows of CN);
// elsewhere they stay narrow boxes.
// All memory is sized in the constructor.
#include <functional>
#include <type_traits>
#include <vector>

#include <Eigen/Dense>

namespace qtraj {

struct OcpQp {
  int N = 0, nx = 0, nu = 0;
  std::vector<Eigen::MatrixXd> A, B, S, R;  // N
  std::vector<Eigen::MatrixXd> Q, G;        // N + 1
  std::vector<Eigen::VectorXd> b, r, ul, uu;  // N
  std::vector<Eigen::VectorXd> q, xl, xu, gl; // N + 1
  std::vector<Eigen::VectorXd> gpen;          // N + 1: l1 penalty per general row, 0: hard row
  Eigen::MatrixXd CN;                        // ne x nx (ne = 0: none); rows independent of the
  Eigen::VectorXd dN;                        // fixed components of x_N
  void resize(int N, int nx, int nu, const std::vector<int>& ng);  // ng: rows of G per stage
};

struct OcpQpSolution {
  std::vector<Eigen::VectorXd> x, u;  // N + 1, N
  std::vector<Eigen::VectorXd> pi;    // N: multipliers of x_{j+1} = A x_j + B u_j + b_j
  // Multipliers (>= 0) of lower/upper bounds and general rows, per stage.
  std::vector<Eigen::VectorXd> lam_xl, lam_xu, lam_ul, lam_uu, lam_g;
  // Slacks of the general rows (0 for hard rows), per stage.
  std::vector<Eigen::VectorXd> g_slack;
  // Multipliers of CN x_N = dN (the Lagrangian has + nu_cn^T (CN x_N - dN)).
  Eigen::VectorXd nu_cn;
  int iterations = 0;
  int factorizations = 0;  // Riccati factorisations of the solve (a cold start has one more)
  bool converged = false;
};

struct RiccatiIpmOptions {
  int max_iter = 60;
  double tol = 1e-10;  // complementarity relative to its start, and primal residual
  double regularization = 1e-12;
  // Asked before each iteration when set: true stops the solve (returns false, not converged),
  // e.g. an MPC preparation that a waiting update interrupts.
  std::function<bool()> interrupted;
  // Warm start from this solver's previous converged solve when its rows (bounds, general rows)
  // are the same: its multipliers, and as primal start zero (kZero: the QP of an SQP step, whose
  // solution shrinks to zero as the SQP converges) or its solution (kPrevious); the slacks are
  // the rows' values at that start. Complementarity products below warm_mu times the last cold
  // start's mean are raised to it (the smaller factor moves), and the tests of convergence keep
  // the last cold start's scales (its complementarity and its linear KKT residual), so a warm
  // solve meets the same absolute tolerances as a cold one. The first solve, a QP with other
  // rows, and kCold start cold; a warm solve that fails is repeated from the cold start.
  enum class WarmStart { kCold, kZero, kPrevious };
  WarmStart warm_start = WarmStart::kCold;
  double warm_mu = 1e-5;
};

class RiccatiIpm {
 public:
  RiccatiIpm(int N, int nx, int nu);
  // Returns false if the iteration failed (not positive definite, no convergence).
  bool solve(const OcpQp& qp, OcpQpSolution& sol, const RiccatiIpmOptions& opt = {});
  // Feedback gains of the last solve's factorisation (qp: the QP of that solve). K[j] (nu x nx)
  // gives du_j = K[j] dx_j, the first-order change of the solution's u_j when x_j changes by
  // dx_j with the stages before j held: the time-varying LQR gain of the barrier-modified
  // Riccati recursion (the Hessian plus the barrier weights of the last interior-point iterate,
  // so a control at its bound has a gain near zero, valid only locally), corrected so that the
  // terminal equalities (fixed components of x_N, CN) stay satisfied; near the end, where the
  // remaining controls cannot meet them all, in the least-squares sense (a pseudo-inverse).
  void feedback_gains(const OcpQp& qp, std::vector<Eigen::MatrixXd>& K) const;
  // True when the kernels run at compile-time sizes (nu = 4 and nx = 16 or 17, the quadrotor's;
  // 20 or 21, with the pendulum).
  bool fixed_size_kernels() const { return kernel_ != 0; }

 private:
  struct Row {   // a^T [x_j; u_j] >= d
    int stage, kind, index;  // kind 0: state box, 1: control box, 2: general row
    double sign;             // +1 lower bound, -1 upper bound (boxes)
    double rho = 0.0;        // > 0: elastic row with this l1 penalty
    int nz0 = 0, nnz = 0;    // general rows: their non-zero columns, nz_[nz0 .. nz0 + nnz)
  };
  double row_value(const OcpQp& qp, const Row& w, const std::vector<Eigen::VectorXd>& x,
                   const std::vector<Eigen::VectorXd>& u) const;
  double row_rhs(const OcpQp& qp, const Row& w) const;
  bool solve_from(const OcpQp& qp, OcpQpSolution& sol, const RiccatiIpmOptions& opt, bool allow_warm,
                  bool* warm_used);
  bool factorize(const OcpQp& qp, double reg);
  // The kernels at compile-time sizes NX, NU (Eigen::Dynamic: any size), dispatched on (nx, nu):
  // coefficient-based products, no GEMM packing at these small sizes.
  template <int NX, int NU> bool factorize_stages(const OcpQp& qp);
  // The same recursion at the quadrotor's 16 x 4 only: register-column products on explicit
  // transposes, the Schur terms in symmetric form (equal to factorize_stages up to rounding).
  template <int NX, int NU> bool factorize_fixed(const OcpQp& qp);
  template <int NX, int NU>
  void backward_vectors_t(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                          const std::vector<Eigen::VectorXd>& gr, bool offsets);
  template <int NX, int NU>
  void forward_t(const OcpQp& qp, bool offsets, std::vector<Eigen::VectorXd>& x,
                 std::vector<Eigen::VectorXd>& u);
  template <int NX, int NU>
  void terminal_correction_t(const OcpQp& qp, const Eigen::VectorXd& nu,
                             std::vector<Eigen::VectorXd>& x, std::vector<Eigen::VectorXd>& u);
  template <int NX, int NU>
  void dynamics_multipliers_t(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                              const std::vector<Eigen::VectorXd>& x,
                              const std::vector<Eigen::VectorXd>& u, const Eigen::VectorXd& nu,
                              std::vector<Eigen::VectorXd>& pi);
  template <int NX, int NU> double control_residuals_t(const OcpQp& qp);
  // M = Re_j^{-1} M with the stored Cholesky factor of Re_j = Rb_j + B_j^T P_{j+1} B_j.
  void apply_re_inverse(int j, Eigen::MatrixXd& M) const;
  // The barrier-modified equality QP with the current factorisation, gradients qt_, rt_ and
  // offsets (ob_, ox0_, oe_) -> xs_, us_, pis_, nuE_.
  void solve_kkt(const OcpQp& qp);
  // Offsets of the point: the QP's own b_j, fixed x_0 and terminal right-hand sides, so that
  // solve_kkt gives the next point.
  void point_offsets(const OcpQp& qp);
  // Offsets and gradients of the step (the Newton system in residual form): the residuals of the
  // dynamics, of the fixed x_0 and of the terminal rows at the iterate, and in gx_, gu_ the
  // gradient of the Lagrangian at the iterate without the rows' multipliers, so that solve_kkt
  // gives the step (dx, du, dpi, dnu) and its rounding scales with the step, not with the point.
  void step_offsets(const OcpQp& qp);
  void solve_general(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                     const std::vector<Eigen::VectorXd>& gr, bool offsets,
                     std::vector<Eigen::VectorXd>& x, std::vector<Eigen::VectorXd>& u,
                     std::vector<Eigen::VectorXd>& pi, Eigen::VectorXd& nu);
  void backward_vectors(const OcpQp& qp, const std::vector<Eigen::VectorXd>& gq,
                        const std::vector<Eigen::VectorXd>& gr, bool offsets);
  void forward(const OcpQp& qp, bool offsets, std::vector<Eigen::VectorXd>& x,
               std::vector<Eigen::VectorXd>& u);

  int N_, nx_, nu_;
  std::vector<Row> rows_;
  std::vector<int> fixed0_, free0_, fixedN_;
  Eigen::MatrixXd E_;    // terminal equality rows: unit rows of fixedN_, then CN
  Eigen::VectorXd eN_;   // their right-hand sides
  Eigen::VectorXd t_, lam_, sig_, dt_, dlam_, tz_, rp_, rc_, v_, a0_;
  // Elastic rows: slack s >= 0 and its multiplier ls = rho - lam >= 0 (zero on hard rows).
  Eigen::VectorXd s_, ls_, ds_, rcs_;
  std::vector<Eigen::VectorXd> x_, u_, xs_, us_, qt_, rt_, p_, k_, pi_, pis_;
  std::vector<Eigen::VectorXd> cq_, cr_, dx_, du_, dpi_;  // refinement
  // Offsets of the equality rows in solve_kkt (point_offsets / step_offsets).
  const std::vector<Eigen::VectorXd>* ob_ = nullptr;
  Eigen::VectorXd ox0_, oe_;
  std::vector<Eigen::VectorXd> rdyn_, gx_, gu_;  // the step's offsets and base gradients
  Eigen::VectorXd w_, re_, dnu_;
  int kernel_ = 0;  // the compile-time nx of the kernels, with nu = 4: the quadrotor's 16, 17
                    // (with its free time T, a QP state), the pendulum's 20, 21; 0: dynamic sizes
  // Calls f(std::integral_constant<int, NX>, std::integral_constant<int, NU>) with the kernel's
  // compile-time sizes (Eigen::Dynamic for kernel_ 0).
  template <class F> void with_kernel(F&& f) const {
    using D = std::integral_constant<int, Eigen::Dynamic>;
    using U = std::integral_constant<int, 4>;
    switch (kernel_) {
      case 16: f(std::integral_constant<int, 16>{}, U{}); break;
      case 17: f(std::integral_constant<int, 17>{}, U{}); break;
      case 20: f(std::integral_constant<int, 20>{}, U{}); break;
      case 21: f(std::integral_constant<int, 21>{}, U{}); break;
      default: f(D{}, D{}); break;
    }
  }
  Eigen::MatrixXd PA_, PB_, Pt_;      // factorisation scratch
  Eigen::MatrixXd Pm_, W_, BtW_;      // terminal basis scratch (nx x nE, nu x nE)
  std::vector<Eigen::MatrixXd> Qb_, Rb_, P_, K_, Se_;
  std::vector<int> nz_;  // the general rows' non-zero columns (an obstacle row: the position's)
  std::vector<Eigen::MatrixXd> Lr_;   // Cholesky factors (lower) of Re_j = L L^T
  Eigen::LLT<Eigen::MatrixXd> P0chol_;
  Eigen::MatrixXd D_;
  Eigen::PartialPivLU<Eigen::MatrixXd> Dlu_;
  std::vector<Eigen::MatrixXd> Xb_, Ub_, Kb_;  // basis solutions for the terminal multipliers
  Eigen::MatrixXd Pff_, rhs0_;                 // x_0's free block of P_0, and its basis right-hand side
  Eigen::VectorXd xf0_, resE_;                 // forward(): x_0's free part; the terminal rows' residual
  Eigen::VectorXd ds_aff_, dls_aff_, d_, dt_aff_, dlam_aff_;  // solve_from()'s affine step scratch
  Eigen::VectorXd nuE_, nu_iter_;  // terminal multipliers: last solve, iterate
  // The last converged solve, for a warm start.
  bool warm_valid_ = false;
  int factorizations_ = 0;
  std::vector<Row> warm_rows_;
  int warm_nE_ = 0;
  Eigen::VectorXd warm_lam_, warm_s_, warm_nu_;
  std::vector<Eigen::VectorXd> warm_x_, warm_u_, warm_pi_;
  double warm_mu0_ = 1.0, warm_res0_ = 1.0;
};

}  // namespace qtraj
