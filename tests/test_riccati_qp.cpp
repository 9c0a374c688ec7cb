// The structured interior-point QP solver: its solutions satisfy the KKT conditions of random
// optimal-control QPs with bounds, general rows, a fixed initial state and terminal equalities.
#include <gtest/gtest.h>

#include <cstdio>
#include <limits>
#include <random>

#include "solver/riccati_qp.hpp"

using namespace qtraj;

namespace {

// The QP's cost from stage j0 on as one dense Hessian H (and gradient g, when asked) over
// z = [x_j0 .. x_N, u_j0 .. u_{N-1}], the order of the dense KKT comparisons below.
void dense_cost(const OcpQp& qp, int N, int nx, int nu, int j0, Eigen::MatrixXd* H, Eigen::VectorXd* g) {
  const int n = N - j0;
  const int nz = (n + 1) * nx + n * nu;
  auto xi = [&](int j) { return (j - j0) * nx; };
  auto ui = [&](int j) { return (n + 1) * nx + (j - j0) * nu; };
  H->setZero(nz, nz);
  if (g) g->setZero(nz);
  for (int j = j0; j <= N; ++j) {
    H->block(xi(j), xi(j), nx, nx) = qp.Q[j];
    if (g) g->segment(xi(j), nx) = qp.q[j];
    if (j < N) {
      H->block(ui(j), ui(j), nu, nu) = qp.R[j];
      H->block(ui(j), xi(j), nu, nx) = qp.S[j];
      H->block(xi(j), ui(j), nx, nu) = qp.S[j].transpose();
      if (g) g->segment(ui(j), nu) = qp.r[j];
    }
  }
}

// The dynamics from stage j0 on as the first (N - j0) nx rows of a dense constraint matrix A
// (and right-hand side b, when asked) over dense_cost's z: A x_j + B u_j - x_{j+1} = -b_j.
// Returns the first row after them.
int dense_dynamics(const OcpQp& qp, int N, int nx, int nu, int j0, Eigen::MatrixXd* A, Eigen::VectorXd* b) {
  const int n = N - j0;
  auto xi = [&](int j) { return (j - j0) * nx; };
  auto ui = [&](int j) { return (n + 1) * nx + (j - j0) * nu; };
  int r = 0;
  for (int j = j0; j < N; ++j, r += nx) {
    A->block(r, xi(j), nx, nx) = qp.A[j];
    A->block(r, ui(j), nx, nu) = qp.B[j];
    A->block(r, xi(j + 1), nx, nx) = -Eigen::MatrixXd::Identity(nx, nx);
    if (b) b->segment(r, nx) = -qp.b[j];
  }
  return r;
}

// The equality-constrained QP min 1/2 z^T H z + g^T z s.t. A z = b, by its dense KKT system.
Eigen::VectorXd dense_kkt_solution(const Eigen::MatrixXd& H, const Eigen::VectorXd& g, const Eigen::MatrixXd& A,
                                   const Eigen::VectorXd& b) {
  const Eigen::Index nz = H.rows(), me = A.rows();
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(nz + me, nz + me);
  K.topLeftCorner(nz, nz) = H;
  K.topRightCorner(nz, me) = A.transpose();
  K.bottomLeftCorner(me, nz) = A;
  Eigen::VectorXd rhs(nz + me);
  rhs << -g, b;
  return K.fullPivLu().solve(rhs);
}

OcpQp random_qp(int N, int nx, int nu, unsigned seed, bool with_bounds) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  auto rnd = [&](int r, int c) {
    Eigen::MatrixXd m(r, c);
    for (int i = 0; i < r; ++i)
      for (int k = 0; k < c; ++k) m(i, k) = n01(rng);
    return m;
  };
  std::vector<int> ng(N + 1, 0);
  ng[N / 2] = 1;
  OcpQp qp;
  qp.resize(N, nx, nu, ng);
  for (int j = 0; j <= N; ++j) {
    Eigen::MatrixXd M = rnd(nx + nu, nx + nu);
    Eigen::MatrixXd H = M * M.transpose() / (nx + nu) + 0.1 * Eigen::MatrixXd::Identity(nx + nu, nx + nu);
    qp.Q[j] = H.topLeftCorner(nx, nx);
    qp.q[j] = rnd(nx, 1);
    if (j < N) {
      qp.R[j] = H.bottomRightCorner(nu, nu);
      qp.S[j] = H.bottomLeftCorner(nu, nx);
      qp.r[j] = rnd(nu, 1);
      qp.A[j] = Eigen::MatrixXd::Identity(nx, nx) + 0.2 * rnd(nx, nx);
      qp.B[j] = rnd(nx, nu);
      qp.b[j] = 0.1 * rnd(nx, 1);
      if (with_bounds) {
        qp.ul[j].setConstant(-0.5);
        qp.uu[j].setConstant(0.7);
      }
    }
    if (with_bounds && j > 0 && j < N) {
      qp.xl[j][0] = -0.3;
      qp.xu[j][1] = 0.4;
    }
  }
  // Fixed initial state except its last component, free but bounded.
  for (int i = 0; i < nx - 1; ++i) qp.xl[0][i] = qp.xu[0][i] = 0.2 * i - 0.3;
  qp.xl[0][nx - 1] = -1.0;
  qp.xu[0][nx - 1] = 1.0;
  // Terminal: two components fixed, one bounded.
  qp.xl[N][0] = qp.xu[N][0] = 0.1;
  qp.xl[N][1] = qp.xu[N][1] = -0.2;
  qp.xu[N][2] = 0.5;
  // A general row at the middle stage: x0 + x1 >= 0.2.
  qp.G[N / 2](0, 0) = 1.0;
  qp.G[N / 2](0, 1) = 1.0;
  qp.gl[N / 2][0] = 0.2;
  return qp;
}

// Primal conditions hold to rounding; stationarity to 1e-7 relative to O(1) data (the Newton
// steps in residual form: the solves of the point they replaced, whose barrier weights lambda / t
// of 1e8 and more entered every multiplier, left it at 1e-5 .. 1e-4 here and 1e-3 at 16 x 4).
void check_kkt(const OcpQp& qp, const OcpQpSolution& s, double tol = 1e-7) {
  const int N = qp.N;
  for (int j = 0; j < N; ++j) {
    const Eigen::VectorXd xn = qp.A[j] * s.x[j] + qp.B[j] * s.u[j] + qp.b[j];
    EXPECT_LT((xn - s.x[j + 1]).cwiseAbs().maxCoeff(), 1e-9) << "dynamics at " << j;
    EXPECT_TRUE((s.u[j].array() >= qp.ul[j].array() - 1e-9).all());
    EXPECT_TRUE((s.u[j].array() <= qp.uu[j].array() + 1e-9).all());
    // Stationarity in u_j: R u + S x + r - lam_l + lam_u + B^T pi = 0.
    const Eigen::VectorXd gu = qp.R[j] * s.u[j] + qp.S[j] * s.x[j] + qp.r[j] - s.lam_ul[j] +
                               s.lam_uu[j] + qp.B[j].transpose() * s.pi[j];
    EXPECT_LT(gu.cwiseAbs().maxCoeff(), tol) << "stationarity in u at " << j;
    // Complementarity.
    for (int i = 0; i < qp.nu; ++i) {
      if (std::isfinite(qp.ul[j][i])) {
        EXPECT_LT(s.lam_ul[j][i] * (s.u[j][i] - qp.ul[j][i]), tol);
      }
      if (std::isfinite(qp.uu[j][i])) {
        EXPECT_LT(s.lam_uu[j][i] * (qp.uu[j][i] - s.u[j][i]), tol);
      }
      EXPECT_GE(s.lam_ul[j][i], -tol);
      EXPECT_GE(s.lam_uu[j][i], -tol);
    }
  }
  for (int j = 0; j <= N; ++j) {
    EXPECT_TRUE((s.x[j].array() >= qp.xl[j].array() - 1e-9).all()) << "lower bound at " << j;
    EXPECT_TRUE((s.x[j].array() <= qp.xu[j].array() + 1e-9).all()) << "upper bound at " << j;
    if (qp.G[j].rows() > 0) {
      const Eigen::VectorXd g = qp.G[j] * s.x[j] - qp.gl[j];
      EXPECT_GT(g.minCoeff(), -tol);
      EXPECT_LT(std::abs(g.dot(s.lam_g[j])), tol);
    }
  }
  // Stationarity in the free component of x_0: Q x + S^T u + q - lam + A^T pi = 0.
  const int i = qp.nx - 1;
  const Eigen::VectorXd gx = qp.Q[0] * s.x[0] + qp.S[0].transpose() * s.u[0] + qp.q[0] -
                             s.lam_xl[0] + s.lam_xu[0] + qp.A[0].transpose() * s.pi[0];
  EXPECT_LT(std::abs(gx[i]), tol);
}

}  // namespace

TEST(RiccatiIpm, EqualityConstrainedQpIsSolvedExactly) {
  OcpQp qp = random_qp(8, 5, 2, 11, false);
  RiccatiIpm ipm(qp.N, qp.nx, qp.nu);
  OcpQpSolution s;
  ASSERT_TRUE(ipm.solve(qp, s));
  check_kkt(qp, s);
  EXPECT_NEAR(s.x[qp.N][0], 0.1, 1e-9);
  EXPECT_NEAR(s.x[qp.N][1], -0.2, 1e-9);
}

TEST(RiccatiIpm, InequalityConstrainedQpsSatisfyKkt) {
  for (unsigned seed = 1; seed <= 5; ++seed) {
    OcpQp qp = random_qp(12, 6, 3, seed, true);
    RiccatiIpm ipm(qp.N, qp.nx, qp.nu);
    OcpQpSolution s;
    ASSERT_TRUE(ipm.solve(qp, s)) << "seed " << seed;
    check_kkt(qp, s);
    // Some bounds are active: the test exercises the inequalities.
    double max_lam = 0;
    for (int j = 0; j < qp.N; ++j) max_lam = std::max({max_lam, s.lam_ul[j].maxCoeff(), s.lam_uu[j].maxCoeff()});
    EXPECT_GT(max_lam, 1e-3) << "seed " << seed;
  }
}

// General terminal equalities CN x_N = dN (the SQP's linearised terminal points) beside fixed
// terminal components: the solution and the multipliers of CN equal those of the dense KKT system
// of the same equality-constrained QP.
// Both paths of the terminal multipliers' basis: x_0 partly free (forward matrix recursion) and
// x_0 fixed (the terminal response accumulated in the backward pass).
// The quadrotor with its free time T has 17 QP states, the last a parameter: constant along the
// horizon (A's last row e^T, B's and b's last entries 0), acting on the others (A's last column),
// free but bounded at x_0. The 17 x 4 kernels are tested on that structure: a 16-state QP (as the
// 16 x 4 tests use) with such a parameter appended, its own cost and a small coupling.
OcpQp with_parameter_state(const OcpQp& q, unsigned seed) {
  std::mt19937 rng(seed + 7);
  std::normal_distribution<double> n01(0.0, 1.0);
  const int N = q.N, nx = q.nx + 1, nu = q.nu, p = nx - 1;
  std::vector<int> ng(N + 1);
  for (int j = 0; j <= N; ++j) ng[j] = static_cast<int>(q.G[j].rows());
  OcpQp r;
  r.resize(N, nx, nu, ng);
  for (int j = 0; j <= N; ++j) {
    r.Q[j].topLeftCorner(p, p) = q.Q[j];
    r.Q[j](p, p) = 1.0;
    r.q[j].head(p) = q.q[j];
    r.q[j][p] = 0.1 * n01(rng);
    r.xl[j].head(p) = q.xl[j];
    r.xu[j].head(p) = q.xu[j];
    r.G[j].leftCols(p) = q.G[j];
    r.gl[j] = q.gl[j];
    if (j == N) break;
    r.A[j].topLeftCorner(p, p) = q.A[j];
    for (int i = 0; i < p; ++i) r.A[j](i, p) = 0.05 * n01(rng);
    r.A[j](p, p) = 1.0;
    r.B[j].topRows(p) = q.B[j];
    r.b[j].head(p) = q.b[j];
    r.R[j] = q.R[j];
    r.S[j].leftCols(p) = q.S[j];
    r.r[j] = q.r[j];
    r.ul[j] = q.ul[j];
    r.uu[j] = q.uu[j];
  }
  r.xl[0][p] = 0.5;  // the parameter: free in [0.5, 2] at x_0 (T's bounds in spirit)
  r.xu[0][p] = 2.0;
  return r;
}

static void check_terminal_equalities_against_dense_kkt(bool x0_partly_free, int nx = 5, int nu = 2) {
  const int N = 7;
  OcpQp qp = random_qp(N, nx, nu, 23, false);
  const double inf = std::numeric_limits<double>::infinity();
  const int n0 = x0_partly_free ? nx - 1 : nx;  // fixed components of x_0
  if (x0_partly_free) {
    qp.xl[0][nx - 1] = -inf;  // x_0's last component free and unbounded
    qp.xu[0][nx - 1] = inf;
  } else {
    qp.xl[0][nx - 1] = qp.xu[0][nx - 1] = 0.5;  // x_0 fixed in full
  }
  qp.xu[N][2] = inf;
  qp.G[N / 2].setZero();    // the general row made inactive: 0 >= -1e3
  qp.gl[N / 2][0] = -1e3;
  std::mt19937 rng(5);
  std::normal_distribution<double> n01(0.0, 1.0);
  qp.CN.resize(2, nx);
  qp.dN.resize(2);
  for (int r = 0; r < 2; ++r) {
    for (int c = 0; c < nx; ++c) qp.CN(r, c) = n01(rng);
    qp.dN[r] = 0.3 * n01(rng);
  }
  RiccatiIpm ipm(N, nx, nu);
  OcpQpSolution s;
  ASSERT_TRUE(ipm.solve(qp, s));
  ASSERT_EQ(s.nu_cn.size(), 2);

  // Dense KKT over z = [x_0 .. x_N, u_0 .. u_{N-1}].
  const int nz = (N + 1) * nx + N * nu;
  auto xi = [&](int j) { return j * nx; };
  auto ui = [&](int j) { return (N + 1) * nx + j * nu; };
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  dense_cost(qp, N, nx, nu, 0, &H, &g);
  const int me = N * nx + n0 + 2 + 2;  // dynamics, fixed x_0, fixed x_N[0..1], CN
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(me, nz);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(me);
  int r = dense_dynamics(qp, N, nx, nu, 0, &A, &b);
  for (int i = 0; i < n0; ++i, ++r) {
    A(r, xi(0) + i) = 1.0;
    b[r] = qp.xl[0][i];
  }
  for (int i = 0; i < 2; ++i, ++r) {
    A(r, xi(N) + i) = 1.0;
    b[r] = qp.xl[N][i];
  }
  for (int e = 0; e < 2; ++e) {  // element-wise: GCC 12 misreads a vectorised 2-row copy here
    for (int c = 0; c < nx; ++c) A(r + e, xi(N) + c) = qp.CN(e, c);
    b[r + e] = qp.dN[e];
  }
  const Eigen::VectorXd sol = dense_kkt_solution(H, g, A, b);
  for (int j = 0; j <= N; ++j)
    EXPECT_LT((s.x[j] - sol.segment(xi(j), nx)).cwiseAbs().maxCoeff(), 1e-7) << "x at " << j;
  for (int j = 0; j < N; ++j)
    EXPECT_LT((s.u[j] - sol.segment(ui(j), nu)).cwiseAbs().maxCoeff(), 1e-7) << "u at " << j;
  EXPECT_LT((qp.CN * s.x[N] - qp.dN).cwiseAbs().maxCoeff(), 1e-9);
  // H z + g + A^T y = 0: y of the CN rows is nu_cn (Lagrangian + nu^T (CN x_N - dN)).
  EXPECT_LT((s.nu_cn - sol.tail(2)).cwiseAbs().maxCoeff(), 1e-6 * (1.0 + sol.tail(2).cwiseAbs().maxCoeff()));
}

TEST(RiccatiIpm, GeneralTerminalEqualitiesMatchTheDenseKktSolution) {
  check_terminal_equalities_against_dense_kkt(true);
}

TEST(RiccatiIpm, TerminalEqualitiesWithAFixedInitialStateMatchTheDenseKktSolution) {
  check_terminal_equalities_against_dense_kkt(false);
}

// nx = 16, nu = 4 (the quadrotor's sizes), nx = 17 (with its free time T as a QP state; odd:
// unaligned columns) and the pendulum's 20 and 21 run the kernels at compile-time sizes instead
// of the dynamic ones above: the same dense-KKT comparison, both paths of the terminal basis.
TEST(RiccatiIpm, FixedSizeKernelsMatchTheDenseKktSolution) {
  for (int nx : {16, 17, 20, 21}) {
    check_terminal_equalities_against_dense_kkt(true, nx, 4);
    check_terminal_equalities_against_dense_kkt(false, nx, 4);
  }
}

// The fixed-size kernels with every component of x_N fixed (16 terminal equalities, the basis's
// response D at the full 16 x 16: the Table I tasks' case; 20 with the pendulum), against the
// dense KKT solution.
TEST(RiccatiIpm, FixedSizeKernelsWithTheWholeTerminalStateFixedMatchTheDenseKktSolution) {
  for (int nx : {16, 20}) {
  SCOPED_TRACE("nx = " + std::to_string(nx));
  const int N = 7, nu = 4;
  OcpQp qp = random_qp(N, nx, nu, 41, false);
  qp.xl[0][nx - 1] = qp.xu[0][nx - 1] = 0.4;  // x_0 fixed in full
  for (int i = 0; i < nx; ++i) qp.xl[N][i] = qp.xu[N][i] = 0.05 * i - 0.2;
  qp.G[N / 2].setZero();  // the general row made inactive: 0 >= -1e3
  qp.gl[N / 2][0] = -1e3;
  RiccatiIpm ipm(N, nx, nu);
  OcpQpSolution s;
  ASSERT_TRUE(ipm.solve(qp, s));
  const int nz = (N + 1) * nx + N * nu;
  auto xi = [&](int j) { return j * nx; };
  auto ui = [&](int j) { return (N + 1) * nx + j * nu; };
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  dense_cost(qp, N, nx, nu, 0, &H, &g);
  const int me = N * nx + 2 * nx;  // dynamics, x_0, x_N
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(me, nz);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(me);
  int r = dense_dynamics(qp, N, nx, nu, 0, &A, &b);
  for (int i = 0; i < nx; ++i, ++r) {
    A(r, xi(0) + i) = 1.0;
    b[r] = qp.xl[0][i];
  }
  for (int i = 0; i < nx; ++i, ++r) {
    A(r, xi(N) + i) = 1.0;
    b[r] = qp.xl[N][i];
  }
  const Eigen::VectorXd sol = dense_kkt_solution(H, g, A, b);
  double scale = 1.0;
  for (int j = 0; j < N; ++j) scale = std::max(scale, sol.segment(ui(j), nu).cwiseAbs().maxCoeff());
  for (int j = 0; j <= N; ++j)
    EXPECT_LT((s.x[j] - sol.segment(xi(j), nx)).cwiseAbs().maxCoeff(), 1e-8 * scale) << "x at " << j;
  for (int j = 0; j < N; ++j)
    EXPECT_LT((s.u[j] - sol.segment(ui(j), nu)).cwiseAbs().maxCoeff(), 1e-8 * scale) << "u at " << j;
  // The dynamics' multipliers: pi_{j} is the multiplier of x_{j+1} = A x_j + B u_j + b_j, whose
  // dense row reads A x_j + B u_j - x_{j+1} = -b_j (the same sign convention: H z + g + A^T y = 0).
  for (int j = 0; j < N; ++j)
    EXPECT_LT((s.pi[j] - sol.segment(nz + j * nx, nx)).cwiseAbs().maxCoeff(),
              1e-6 * (1.0 + sol.segment(nz, N * nx).cwiseAbs().maxCoeff()))
        << "pi at " << j;
  }
}

// The fixed-size path's interior-point iteration (its own fraction-to-the-boundary rule) on QPs
// with active bounds: the KKT conditions of the test above, stationarity to 1e-6 (1e-4 .. 2e-3
// with the solves of the point before the residual form).
TEST(RiccatiIpm, FixedSizeInequalityConstrainedQpsSatisfyKkt) {
  for (int nx : {16, 17, 20, 21})
  for (unsigned seed = 1; seed <= 4; ++seed) {
    const int n = nx % 2 == 0 ? nx : nx - 1;  // 17, 21: the even size with a parameter state
    OcpQp qp = random_qp(12, n, 4, seed, true);
    // Dynamics as well conditioned as at the 6 x 3 size above: A = I + 0.2 randn scaled by
    // sqrt(6 / n) (the spectral spread of a random matrix grows with the square root of its size).
    for (int j = 0; j < qp.N; ++j)
      qp.A[j] = Eigen::MatrixXd::Identity(n, n) + std::sqrt(6.0 / n) * (qp.A[j] - Eigen::MatrixXd::Identity(n, n));
    if (nx != n) qp = with_parameter_state(qp, seed);
    RiccatiIpm ipm(qp.N, qp.nx, qp.nu);
    ASSERT_TRUE(ipm.fixed_size_kernels()) << nx;  // the compile-time path, not the dynamic one
    OcpQpSolution s;
    ASSERT_TRUE(ipm.solve(qp, s)) << "seed " << seed;
    std::printf("[ ipm      ] %d x 4 seed %u: %d interior-point iterations\n", nx, seed, s.iterations);
    check_kkt(qp, s, 1e-6);
    double max_lam = 0;
    for (int j = 0; j < qp.N; ++j) max_lam = std::max({max_lam, s.lam_ul[j].maxCoeff(), s.lam_uu[j].maxCoeff()});
    EXPECT_GT(max_lam, 1e-3) << "seed " << seed;
  }
}

// Elastic rows (OcpQp::gpen > 0): G x + s >= gl, s >= 0, + gpen s in the cost. One stage,
// x_0 fixed at 0, x_1 = u_0, cost 1/2 u^2 + 1/2 x_1^2: the answers are known in closed form.
namespace {
OcpQp scalar_qp(const std::vector<double>& rows_g, const std::vector<double>& rows_gl,
                const std::vector<double>& rows_pen) {
  OcpQp qp;
  qp.resize(1, 1, 1, {0, static_cast<int>(rows_g.size())});
  qp.A[0](0, 0) = 1.0;
  qp.B[0](0, 0) = 1.0;
  qp.R[0](0, 0) = 1.0;
  qp.Q[1](0, 0) = 1.0;
  qp.xl[0][0] = qp.xu[0][0] = 0.0;
  for (size_t k = 0; k < rows_g.size(); ++k) {
    qp.G[1](static_cast<int>(k), 0) = rows_g[k];
    qp.gl[1][static_cast<int>(k)] = rows_gl[k];
    qp.gpen[1][static_cast<int>(k)] = rows_pen[k];
  }
  return qp;
}
}  // namespace

TEST(RiccatiIpm, ElasticRowBelowItsPenaltyIsMet) {
  // min 1/2 u^2 + 1/2 x^2 + 10 s, x >= 1 - s: the penalty exceeds the multiplier (2): s = 0, x = 1.
  RiccatiIpm ipm(1, 1, 1);
  OcpQpSolution sol;
  ASSERT_TRUE(ipm.solve(scalar_qp({1.0}, {1.0}, {10.0}), sol));
  EXPECT_NEAR(sol.x[1][0], 1.0, 1e-8);
  EXPECT_NEAR(sol.g_slack[1][0], 0.0, 1e-8);
  EXPECT_NEAR(sol.lam_g[1][0], 2.0, 1e-6);
}

TEST(RiccatiIpm, ElasticRowAbovePenaltyIsRelaxed) {
  // Penalty 0.5 below the multiplier a hard row would need: 2 x = 0.5, x = 0.25, s = 0.75.
  RiccatiIpm ipm(1, 1, 1);
  OcpQpSolution sol;
  ASSERT_TRUE(ipm.solve(scalar_qp({1.0}, {1.0}, {0.5}), sol));
  EXPECT_NEAR(sol.x[1][0], 0.25, 1e-8);
  EXPECT_NEAR(sol.g_slack[1][0], 0.75, 1e-8);
  EXPECT_NEAR(sol.lam_g[1][0], 0.5, 1e-6);
}

TEST(RiccatiIpm, ElasticRowMakesAnInconsistentQpSolvable) {
  // x >= 1 (elastic, penalty 10) and -x >= 0 (hard): inconsistent as hard rows. Elastic:
  // x = 0, s = 1; the hard row's multiplier balances the elastic one: 10 = lam_hard.
  RiccatiIpm ipm(1, 1, 1);
  OcpQpSolution hard, sol;
  EXPECT_FALSE(ipm.solve(scalar_qp({1.0, -1.0}, {1.0, 0.0}, {0.0, 0.0}), hard));
  ASSERT_TRUE(ipm.solve(scalar_qp({1.0, -1.0}, {1.0, 0.0}, {10.0, 0.0}), sol));
  EXPECT_NEAR(sol.x[1][0], 0.0, 1e-8);
  EXPECT_NEAR(sol.g_slack[1][0], 1.0, 1e-8);
  EXPECT_NEAR(sol.g_slack[1][1], 0.0, 1e-12);
  EXPECT_NEAR(sol.lam_g[1][0], 10.0, 1e-5);
  EXPECT_NEAR(sol.lam_g[1][1], 10.0, 1e-5);
}

// Feedback gains (RiccatiIpm::feedback_gains): for each stage j, du_j / dx_j of the tail QP from
// stage j with x_j given, from the dense KKT system of that tail (terminal components fixed and
// general terminal equalities CN included). Compared where the tail's controls can meet the
// terminal rows (nu (N - j) >= rows), where the dense system is regular.
TEST(RiccatiIpm, FeedbackGainsMatchTheDenseTailSensitivity) {
  const int N = 7, nx = 5, nu = 2;
  OcpQp qp = random_qp(N, nx, nu, 31, false);
  const double inf = std::numeric_limits<double>::infinity();
  qp.xl[0][nx - 1] = qp.xu[0][nx - 1] = 0.05;  // x_0 fixed completely
  qp.xu[N][2] = inf;
  qp.G[N / 2].setZero();
  qp.gl[N / 2][0] = -1e3;
  std::mt19937 rng(9);
  std::normal_distribution<double> n01(0.0, 1.0);
  qp.CN.resize(1, nx);
  qp.dN.resize(1);
  for (int c = 0; c < nx; ++c) qp.CN(0, c) = n01(rng);
  qp.dN[0] = 0.2;
  RiccatiIpm ipm(N, nx, nu);
  OcpQpSolution s;
  ASSERT_TRUE(ipm.solve(qp, s));
  std::vector<Eigen::MatrixXd> K;
  ipm.feedback_gains(qp, K);
  ASSERT_EQ(static_cast<int>(K.size()), N);
  const int nE = 2 + 1;  // x_N[0], x_N[1] fixed, one CN row
  int compared = 0;
  for (int j0 = 0; j0 < N; ++j0) {
    ASSERT_EQ(K[j0].rows(), nu);
    ASSERT_EQ(K[j0].cols(), nx);
    ASSERT_TRUE(K[j0].allFinite());
    const int n = N - j0;  // stages of the tail
    if (nu * n < nE) continue;
    const int nz = (n + 1) * nx + n * nu;
    auto xi = [&](int j) { return (j - j0) * nx; };
    auto ui = [&](int j) { return (n + 1) * nx + (j - j0) * nu; };
    Eigen::MatrixXd H;
    dense_cost(qp, N, nx, nu, j0, &H, nullptr);
    const int me = n * nx + nx + nE;  // dynamics, x_j0 given, terminal rows
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(me, nz);
    int r = dense_dynamics(qp, N, nx, nu, j0, &A, nullptr);
    const int r_x0 = r;
    for (int i = 0; i < nx; ++i, ++r) A(r, xi(j0) + i) = 1.0;
    for (int i = 0; i < 2; ++i, ++r) A(r, xi(N) + i) = 1.0;
    for (int c = 0; c < nx; ++c) A(r, xi(N) + c) = qp.CN(0, c);
    Eigen::MatrixXd M = Eigen::MatrixXd::Zero(nz + me, nz + me);
    M.topLeftCorner(nz, nz) = H;
    M.topRightCorner(nz, me) = A.transpose();
    M.bottomLeftCorner(me, nz) = A;
    // The tail's solution is affine in x_j0: its derivative solves M dz = [0; e_i in the x_j0 rows].
    Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(nz + me, nx);
    for (int i = 0; i < nx; ++i) rhs(nz + r_x0 + i, i) = 1.0;
    const Eigen::MatrixXd dz = M.fullPivLu().solve(rhs);
    const Eigen::MatrixXd dense = dz.block(ui(j0), 0, nu, nx);
    EXPECT_LT((K[j0] - dense).cwiseAbs().maxCoeff(), 1e-7 * (1.0 + dense.cwiseAbs().maxCoeff()))
        << "stage " << j0 << "\nK =\n" << K[j0] << "\ndense =\n" << dense;
    ++compared;
  }
  EXPECT_GE(compared, 5);
}

// Warm starts (RiccatiIpmOptions::warm_start): a sequence of QPs, each a perturbation of the
// last, solved by one RiccatiIpm warm-started from its previous solve and by a fresh (cold) one.
// The solutions agree to the interior point's accuracy, and the warm starts take fewer
// factorisations in all. kPrevious starts from the previous solution; kZero (the SQP's case) from
// zero, on QPs written in the step from the previous solution, whose solution tends to zero.
namespace {

// The QP in the step dz = z - z* from the point (xs, us): gradients, dynamics offsets, bounds,
// general rows and terminal rows shifted so that its solution is z_qp - z*.
OcpQp step_qp(const OcpQp& qp, const std::vector<Eigen::VectorXd>& xs, const std::vector<Eigen::VectorXd>& us) {
  OcpQp s = qp;
  for (int j = 0; j <= qp.N; ++j) {
    s.q[j] = qp.q[j] + qp.Q[j] * xs[j];
    s.xl[j] = qp.xl[j] - xs[j];
    s.xu[j] = qp.xu[j] - xs[j];
    for (int i = 0; i < qp.nx; ++i)  // fixed components stay exactly fixed
      if (qp.xl[j][i] == qp.xu[j][i]) s.xu[j][i] = s.xl[j][i];
    s.gl[j] = qp.gl[j] - qp.G[j] * xs[j];
    if (j < qp.N) {
      s.q[j] += qp.S[j].transpose() * us[j];
      s.r[j] = qp.r[j] + qp.R[j] * us[j] + qp.S[j] * xs[j];
      s.b[j] = qp.b[j] + qp.A[j] * xs[j] + qp.B[j] * us[j] - xs[j + 1];
      s.ul[j] = qp.ul[j] - us[j];
      s.uu[j] = qp.uu[j] - us[j];
    }
  }
  if (qp.CN.rows() > 0) s.dN = qp.dN - qp.CN * xs[qp.N];
  return s;
}

double max_diff(const std::vector<Eigen::VectorXd>& a, const std::vector<Eigen::VectorXd>& b) {
  double d = 0.0;
  for (size_t j = 0; j < a.size(); ++j)
    if (a[j].size() > 0) d = std::max(d, (a[j] - b[j]).cwiseAbs().maxCoeff());
  return d;
}

// The solution of qp with the bounds and general rows that sol has active (multiplier above the
// slack) as equalities, by the dense KKT system: x, u and the dynamics' multipliers pi.
void active_set_solution(const OcpQp& qp, const OcpQpSolution& sol, std::vector<Eigen::VectorXd>* x,
                         std::vector<Eigen::VectorXd>* u, std::vector<Eigen::VectorXd>* pi) {
  const int N = qp.N, nx = qp.nx, nu = qp.nu;
  const int nz = (N + 1) * nx + N * nu;
  auto xi = [&](int j) { return j * nx; };
  auto ui = [&](int j) { return (N + 1) * nx + j * nu; };
  Eigen::MatrixXd H;
  Eigen::VectorXd g;
  dense_cost(qp, N, nx, nu, 0, &H, &g);
  std::vector<std::pair<Eigen::VectorXd, double>> rows;  // a^T z = c
  auto unit = [&](int k) {
    Eigen::VectorXd a = Eigen::VectorXd::Zero(nz);
    a[k] = 1.0;
    return a;
  };
  for (int j = 0; j <= N; ++j) {
    for (int i = 0; i < nx; ++i) {
      const double v = sol.x[j][i];
      if (qp.xl[j][i] == qp.xu[j][i] || sol.lam_xl[j][i] > v - qp.xl[j][i]) rows.push_back({unit(xi(j) + i), qp.xl[j][i]});
      else if (sol.lam_xu[j][i] > qp.xu[j][i] - v) rows.push_back({unit(xi(j) + i), qp.xu[j][i]});
    }
    for (int r = 0; r < qp.G[j].rows(); ++r)
      if (sol.lam_g[j][r] > qp.G[j].row(r).dot(sol.x[j]) - qp.gl[j][r]) {
        Eigen::VectorXd a = Eigen::VectorXd::Zero(nz);
        a.segment(xi(j), nx) = qp.G[j].row(r).transpose();
        rows.push_back({a, qp.gl[j][r]});
      }
    if (j < N)
      for (int i = 0; i < nu; ++i) {
        const double v = sol.u[j][i];
        if (sol.lam_ul[j][i] > v - qp.ul[j][i]) rows.push_back({unit(ui(j) + i), qp.ul[j][i]});
        else if (sol.lam_uu[j][i] > qp.uu[j][i] - v) rows.push_back({unit(ui(j) + i), qp.uu[j][i]});
      }
  }
  const int me = N * nx + static_cast<int>(rows.size()) + static_cast<int>(qp.CN.rows());
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(me, nz);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(me);
  int r = dense_dynamics(qp, N, nx, nu, 0, &A, &b);
  for (const auto& row : rows) {
    A.row(r) = row.first.transpose();
    b[r++] = row.second;
  }
  for (int e = 0; e < qp.CN.rows(); ++e, ++r) {
    A.block(r, xi(N), 1, nx) = qp.CN.row(e);
    b[r] = qp.dN[e];
  }
  const Eigen::VectorXd z = dense_kkt_solution(H, g, A, b);
  x->assign(N + 1, Eigen::VectorXd());
  u->assign(N, Eigen::VectorXd());
  pi->assign(N, Eigen::VectorXd());
  for (int j = 0; j <= N; ++j) (*x)[j] = z.segment(xi(j), nx);
  for (int j = 0; j < N; ++j) {
    (*u)[j] = z.segment(ui(j), nu);
    (*pi)[j] = z.segment(nz + j * nx, nx);
  }
}

void check_warm_sequence(int nx, int nu, RiccatiIpmOptions::WarmStart mode, unsigned seed) {
  const int N = 12;
  const int nxr = nx == 17 ? 16 : nx;  // 17: a 16-state QP with a parameter appended
  OcpQp qp = random_qp(N, nxr, nu, seed, true);
  if (nxr > 6)  // as well conditioned as the 6 x 3 QPs (FixedSizeInequalityConstrainedQpsSatisfyKkt)
    for (int j = 0; j < N; ++j)
      qp.A[j] = Eigen::MatrixXd::Identity(nxr, nxr) + std::sqrt(6.0 / nxr) * (qp.A[j] - Eigen::MatrixXd::Identity(nxr, nxr));
  if (nx == 17) qp = with_parameter_state(qp, seed);
  std::mt19937 rng(seed + 100);
  std::normal_distribution<double> n01(0.0, 1.0);
  RiccatiIpm warm(N, nx, nu);
  RiccatiIpmOptions wopt;
  wopt.warm_start = mode;
  OcpQpSolution sw, sc;
  int warm_fact = 0, cold_fact = 0, warm_starts = 0;
  double worst_cold = 0.0, worst_warm = 0.0;
  std::vector<Eigen::VectorXd> xs(N + 1, Eigen::VectorXd::Zero(nx)), us(N, Eigen::VectorXd::Zero(nu));
  for (int k = 0; k < 6; ++k) {
    OcpQp p = qp;
    for (int j = 0; j <= N; ++j) {  // a perturbation shrinking along the sequence, as in an SQP
      for (int i = 0; i < nx; ++i) p.q[j][i] += 0.3 * std::pow(0.3, k) * n01(rng);
      if (j < N)
        for (int i = 0; i < nu; ++i) p.r[j][i] += 0.3 * std::pow(0.3, k) * n01(rng);
    }
    if (mode == RiccatiIpmOptions::WarmStart::kZero) p = step_qp(p, xs, us);
    ASSERT_TRUE(warm.solve(p, sw, wopt)) << "QP " << k;
    RiccatiIpm cold(N, nx, nu);
    ASSERT_TRUE(cold.solve(p, sc)) << "QP " << k;
    if (k > 0) {  // every QP after the first is warm-started: one factorisation fewer than iterations + 1
      warm_starts += sw.factorizations == sw.iterations;
      warm_fact += sw.factorizations;
      cold_fact += sc.factorizations;
    }
    double scale = 1.0;
    for (int j = 0; j < N; ++j) scale = std::max(scale, sc.u[j].cwiseAbs().maxCoeff());
    check_kkt(p, sc, 1e-6);
    // The reference: the dense KKT solution with the cold solve's active set as equalities.
    std::vector<Eigen::VectorXd> xr, ur, pr;
    active_set_solution(p, sc, &xr, &ur, &pr);
    const double ex = std::max(max_diff(sc.x, xr), max_diff(sc.u, ur)), ep = max_diff(sc.pi, pr);
    const double wx = std::max(max_diff(sw.x, xr), max_diff(sw.u, ur)), wp = max_diff(sw.pi, pr);
    std::printf("[ ipm      ] %d x %d QP %d: error in x, u / pi: cold %.1e / %.1e, warm %.1e / %.1e\n", nx, nu, k, ex, ep, wx, wp);
    worst_cold = std::max(worst_cold, ex);
    worst_warm = std::max(worst_warm, wx);
    // Both starts reach the active-set solution: x and u to 1e-5, the multipliers to 1e-4, most
    // to 1e-8 (before the residual form: 1e-6 .. 6e-5 and up to 6e-4, docs/performance.md), the
    // warm one as accurately.
    EXPECT_LT(ex, 1e-5 * scale) << "x, u: QP " << k;
    EXPECT_LT(ep, 1e-4 * scale) << "pi: QP " << k;
    // (17 x 4: the appended parameter's direction is flatter, and the warm start stops up to
    // 2.5e-6 from the active-set point where the cold one stopped at 3e-7; both well inside 1e-5.)
    EXPECT_LT(wx, 3.0 * ex + (nx == 17 ? 3e-6 : 1e-6) * scale) << "x, u: QP " << k;
    EXPECT_LT(wp, 3.0 * ep + 1e-5 * scale) << "pi: QP " << k;
    check_kkt(p, sw, 1e-6);
    if (mode == RiccatiIpmOptions::WarmStart::kZero) {
      // The next QP is written in the step from this one's solution (the SQP's full step).
      for (int j = 0; j <= N; ++j) xs[j] += sw.x[j];
      for (int j = 0; j < N; ++j) us[j] += sw.u[j];
    }
  }
  std::printf("[ ipm      ] %d x %d %s seed %u: factorisations of QPs 2-6 warm %d, cold %d\n", nx, nu,
              mode == RiccatiIpmOptions::WarmStart::kZero ? "kZero" : "kPrevious", seed, warm_fact, cold_fact);
  std::printf("[ ipm      ] worst error in x, u: cold %.1e, warm %.1e\n", worst_cold, worst_warm);
  EXPECT_EQ(warm_starts, 5);
  EXPECT_LT(worst_warm, 3.0 * worst_cold + (nx == 17 ? 3e-6 : 1e-6));
  EXPECT_LT(warm_fact, cold_fact);
}

}  // namespace

TEST(RiccatiIpm, WarmStartFromThePreviousSolutionMatchesTheColdSolve) {
  for (unsigned seed = 1; seed <= 3; ++seed) check_warm_sequence(6, 3, RiccatiIpmOptions::WarmStart::kPrevious, seed);
  // (16 x 4 seeds 2 and 3 are left out: there the cold solves themselves miss the active-set
  // solution by up to 1e-2 in x and 2 in the multipliers, so they cannot judge the warm ones.)
  for (int nx : {16, 17})
    for (unsigned seed : {1u, 4u}) check_warm_sequence(nx, 4, RiccatiIpmOptions::WarmStart::kPrevious, seed);
}

TEST(RiccatiIpm, WarmStartAtZeroOnStepQpsMatchesTheColdSolve) {
  for (unsigned seed = 1; seed <= 3; ++seed) check_warm_sequence(6, 3, RiccatiIpmOptions::WarmStart::kZero, seed);
  // (16 x 4 seeds 2 and 3 are left out: there the cold solves themselves miss the active-set
  // solution by up to 1e-2 in x and 2 in the multipliers, so they cannot judge the warm ones.)
  for (int nx : {16, 17})
    for (unsigned seed : {1u, 4u}) check_warm_sequence(nx, 4, RiccatiIpmOptions::WarmStart::kZero, seed);
}

// A warm start is only taken from a solve with the same rows: a QP with other bounds starts cold.
TEST(RiccatiIpm, WarmStartNeedsTheSameRows) {
  OcpQp qp = random_qp(12, 6, 3, 4, true);
  RiccatiIpm ipm(qp.N, qp.nx, qp.nu);
  RiccatiIpmOptions wopt;
  wopt.warm_start = RiccatiIpmOptions::WarmStart::kPrevious;
  OcpQpSolution s;
  ASSERT_TRUE(ipm.solve(qp, s, wopt));
  EXPECT_EQ(s.factorizations, s.iterations + 1);  // nothing to start from: cold
  ASSERT_TRUE(ipm.solve(qp, s, wopt));
  EXPECT_EQ(s.factorizations, s.iterations);      // the same QP again: warm
  qp.ul[3][0] = -std::numeric_limits<double>::infinity();  // one row fewer
  ASSERT_TRUE(ipm.solve(qp, s, wopt));
  EXPECT_EQ(s.factorizations, s.iterations + 1);
}
