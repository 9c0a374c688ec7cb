#include "solver/sqp_solver.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>

#include <Eigen/Eigenvalues>

namespace qtraj {
namespace {

// Symmetric positive-definite projection: eigenvalues clipped at `floor`. The rows and columns
// that are zero (the inputs that enter an interval linearly: positions, velocities) stay apart:
// their eigenvalues are 0, clipped to floor on the diagonal, and the eigendecomposition runs on
// the rest only (14 of 20 rows for the quadrotor). Where the rest is already above the floor
// (a Cholesky factorisation of it shifted by the floor succeeds) it is kept as it is.
void make_positive_definite(Eigen::Ref<Eigen::MatrixXd> H, double floor) {
  const int n = static_cast<int>(H.rows());
  int idx[64];
  int m = 0;
  if (n > 64) m = -1;
  for (int i = 0; i < n && m >= 0; ++i)
    if ((H.row(i).array() != 0.0).any() || (H.col(i).array() != 0.0).any()) idx[m++] = i;
  if (m < 0) m = n;
  const bool all = m == n;
  // Stack storage up to 32 rows (no allocation per block; the quadrotor's 14, the arm's 26).
  using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 32, 32>;
  if (m > 32) {
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (H + H.transpose()));
    const Eigen::VectorXd ev = es.eigenvalues().cwiseMax(floor);
    H = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
    return;
  }
  Small A(m, m);
  if (all) A = 0.5 * (H + H.transpose());
  else
    for (int r = 0; r < m; ++r)
      for (int c = 0; c < m; ++c) A(r, c) = 0.5 * (H(idx[r], idx[c]) + H(idx[c], idx[r]));
  Small P = A;
  P.diagonal().array() -= floor;
  if (m > 0 && Eigen::LLT<Small>(P).info() != Eigen::Success) {
    Eigen::SelfAdjointEigenSolver<Small> es(A);
    const Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 32, 1> ev = es.eigenvalues().cwiseMax(floor);
    A = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
  }
  if (all) {
    H = A;
    return;
  }
  H.setZero();
  H.diagonal().setConstant(floor);
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < m; ++c) H(idx[r], idx[c]) = A(r, c);
}

}  // namespace

SqpSolver::SqpSolver(const OcpProblem& ocp, ShootingIntegrator& integ)
    : ocp_(ocp), integ_(integ), obstacles_(ocp), terminal_(ocp) {
  nx_ = integ.nx();
  nu_ = integ.nu();
  np_ = integ.np();
  J_ = ocp.intervals;
  nobs_ = static_cast<int>(ocp.obstacles.size());
  nxt_ = nx_ + np_;
  n_ = (J_ + 1) * nx_ + J_ * nu_ + np_;
  fnext_.resize(nx_, J_);
  l_.resize(J_);
  jac_.assign(J_, Eigen::MatrixXd::Zero(nx_ + 1, nx_ + nu_ + np_));
  grad_.resize(n_);
  obs_h_.resize((J_ + 1) * nobs_);
  obs_G_.assign(J_ + 1, Eigen::MatrixXd::Zero(nobs_, nx_));
  ntp_ = terminal_.rows();
  tp_c_ = Eigen::VectorXd::Zero(ntp_);
  tp_C_ = Eigen::MatrixXd::Zero(ntp_, nx_);
  nu_tp_ = Eigen::VectorXd::Zero(ntp_);
  for (size_t r = 0; r < ocp.parameter_constraints.size(); ++r) {
    if (std::isfinite(ocp.parameter_constraints[r].lower)) prow_.push_back({static_cast<int>(r), 1.0});
    if (std::isfinite(ocp.parameter_constraints[r].upper)) prow_.push_back({static_cast<int>(r), -1.0});
  }
  std::vector<int> ng(J_ + 1, nobs_);
  ng[0] += static_cast<int>(prow_.size());
  qp_.resize(J_, nxt_, nu_, ng);
  qp_.CN = Eigen::MatrixXd::Zero(ntp_, nxt_);
  qp_.dN = Eigen::VectorXd::Zero(ntp_);
  ipm_ = std::make_unique<RiccatiIpm>(J_, nxt_, nu_);
  pi_.assign(J_, Eigen::VectorXd::Zero(nx_));
  lam_obs_ = Eigen::VectorXd::Zero((J_ + 1) * nobs_);
  hess_.resize(nx_ + nu_ + np_, nx_ + nu_ + np_);
}

void SqpSolver::bfgs_update(int j, const Eigen::VectorXd& s, const Eigen::VectorXd& y) {
  Eigen::MatrixXd& B = bfgs_[j];
  const double ss = s.squaredNorm();
  if (!(ss > 1e-300)) return;
  if (!bfgs_scaled_) {  // Shanno-Phua scaling of the initial matrix at the first update
    const double sy = s.dot(y);
    if (sy > 0) B = (y.squaredNorm() / sy) * Eigen::MatrixXd::Identity(B.rows(), B.cols()) + 0.0 * B;
  }
  const Eigen::VectorXd Bs = B * s;
  const double sBs = s.dot(Bs);
  if (!(sBs > 1e-300)) return;
  const double sy = s.dot(y);
  // Powell's damping keeps B positive definite.
  Eigen::VectorXd r = y;
  if (sy < 0.2 * sBs) {
    const double theta = 0.8 * sBs / (sBs - sy);
    r = theta * y + (1.0 - theta) * Bs;
  }
  const double sr = s.dot(r);
  if (!(sr > 1e-300)) return;
  B.noalias() -= (Bs * Bs.transpose()) / sBs;
  B.noalias() += (r * r.transpose()) / sr;
}

bool SqpSolver::evaluate(const Eigen::VectorXd& w, bool derivatives, double* f, double* violation) {
  const double* p = w.data() + p_index();
  double obj = 0.0;
  for (int j = 0; j < J_; ++j) {
    const bool ok =
        derivatives
            ? integ_.evaluate_jacobian(j, w.data() + x_index(j), w.data() + u_index(j), p,
                                       fnext_.col(j).data(), &l_[j], jac_[j])
            : integ_.evaluate(j, w.data() + x_index(j), w.data() + u_index(j), p,
                              fnext_.col(j).data(), &l_[j]);
    if (!ok) return false;
    obj += l_[j];
  }
  if (derivatives) {
    grad_.setZero();
    for (int j = 0; j < J_; ++j) {
      const auto row = jac_[j].row(nx_);
      grad_.segment(x_index(j), nx_ + nu_) += row.head(nx_ + nu_).transpose();
      if (np_ > 0) grad_.segment(p_index(), np_) += row.tail(np_).transpose();
    }
  }
  obj += node_objective(ocp_, {nx_, nu_, np_, J_}, w.data(), derivatives ? grad_.data() : nullptr);
  double viol = 0.0;
  cont_l1_ = 0.0;
  for (int j = 0; j < J_; ++j) {
    for (int i = 0; i < nx_; ++i) {
      const double e = std::abs(fnext_(i, j) - w[x_index(j + 1) + i]);
      cont_l1_ += e;
      viol = std::max(viol, e);
    }
  }
  obs_l1_ = 0.0;
  for (int j = 0; j <= J_ && nobs_ > 0; ++j) {
    obstacles_.evaluate(j, w.data() + x_index(j), obs_h_.data() + j * nobs_, derivatives ? &obs_G_[j] : nullptr);
    for (int k = 0; k < nobs_; ++k) {
      const double h = obs_h_[j * nobs_ + k];
      obs_l1_ += std::max(0.0, -h);
      viol = std::max(viol, -h);
    }
  }
  tp_l1_ = 0.0;
  if (ntp_ > 0) {
    terminal_.evaluate(w.data() + x_index(J_), tp_c_.data(), derivatives ? &tp_C_ : nullptr);
    tp_l1_ = tp_c_.lpNorm<1>();
    viol = std::max(viol, tp_c_.cwiseAbs().maxCoeff());
  }
  double pc_inf = 0.0;
  parameter_violation(ocp_, w.data() + p_index(), &pc_l1_, &pc_inf);
  viol = std::max(viol, pc_inf);
  *f = obj;
  *violation = viol;
  return std::isfinite(obj) && std::isfinite(viol);
}

double SqpSolver::merit(double f, double mu) const {
  return f + mu * (cont_l1_ + obs_l1_ + tp_l1_ + pc_l1_);
}

void SqpSolver::update_damping(double alpha) {
  // A full step: the Gauss-Newton model is good, damp less (off once below the floor). A step the
  // line search cut: damp more, at least by the floor. Not with free parameters (T, event times),
  // whose steps the QP's trust region limits already: measured, the damping slowed the
  // time-optimal pendulum tasks there (swing-up 109 -> 2581 iterations).
  const double floor = kLmFloor * lm_scale_;
  if (!ocp_.solver.levenberg_marquardt || !(floor > 0.0) || np_ > 0) {
    lm_ = 0.0;
    return;
  }
  if (alpha >= 1.0) lm_ = lm_ <= floor ? 0.0 : lm_ / kLmFactor;
  else lm_ = std::max(floor, lm_ * kLmFactor);
}

void SqpSolver::build_qp(const Eigen::VectorXd& w, HessianApproximation mode) {
  const bool exact = mode != HessianApproximation::kGaussNewton;
  hessian_failed_ = -1;
  const auto& c = ocp_.cost;
  const double T = ocp_.free_horizon_index() >= 0 ? w[p_index() + ocp_.free_horizon_index()]
                                                  : ocp_.horizon;
  const double h = T / J_;
  const double reg = 1e-10;
  for (int j = 0; j <= J_; ++j) {
    const auto x = w.segment(x_index(j), nx_);  // a view: no copy per node
    // Bounds on the step.
    for (int i = 0; i < nx_; ++i) {
      double lo = ocp_.state_lower[i], hi = ocp_.state_upper[i];
      if (j == 0) lo = std::max(lo, ocp_.initial_lower[i]), hi = std::min(hi, ocp_.initial_upper[i]);
      if (j == J_) lo = std::max(lo, ocp_.terminal_lower[i]), hi = std::min(hi, ocp_.terminal_upper[i]);
      qp_.xl[j][i] = lo - x[i];
      qp_.xu[j][i] = hi - x[i];
      if (lo == hi) qp_.xl[j][i] = qp_.xu[j][i] = lo - x[i];
    }
    for (int k = 0; k < np_; ++k) {
      const double pk = w[p_index() + k];
      // A trust region on the free parameters (T, event times) inside the QP: no step changes one
      // by more than 30 % (they scale the whole time grid, so a linearisation far from the
      // current value is meaningless). Inside the QP, not by shortening the whole step: with a
      // linear cost in T and a Gauss-Newton Hessian (no curvature in T) the QP's step in T is
      // otherwise unbounded in effect and drags every other variable with it.
      const double cap = 0.3 * std::max(std::abs(pk), 1e-3);
      qp_.xl[j][nx_ + k] = j == 0 ? std::max(ocp_.free_parameters[k].lower - pk, -cap) : -kInf;
      qp_.xu[j][nx_ + k] = j == 0 ? std::min(ocp_.free_parameters[k].upper - pk, cap) : kInf;
    }
    // Gradient.
    qp_.q[j].head(nx_) = grad_.segment(x_index(j), nx_);
    if (np_ > 0) {
      if (j == 0) qp_.q[j].tail(np_) = grad_.segment(p_index(), np_);
      else qp_.q[j].tail(np_).setZero();
    }
    // Obstacles, linearised: h + dh/dx dx >= 0.
    for (int k = 0; k < nobs_; ++k) {
      qp_.G[j].row(k).setZero();
      qp_.G[j].row(k).head(nx_) = obs_G_[j].row(k);
      qp_.gl[j][k] = -obs_h_[j * nobs_ + k];
    }
    if (j == 0)  // parameter rows: sign * a^T (p + dp) >= sign * bound
      for (size_t r = 0; r < prow_.size(); ++r) {
        const auto& pc = ocp_.parameter_constraints[prow_[r].first];
        const double sign = prow_[r].second;
        const double value = pc.coefficients.dot(w.segment(p_index(), np_));
        qp_.G[0].row(nobs_ + r).setZero();
        qp_.G[0].row(nobs_ + r).tail(np_) = sign * pc.coefficients.transpose();
        qp_.gl[0][nobs_ + r] = sign * ((sign > 0 ? pc.lower : pc.upper) - value);
      }
    if (j == J_) {  // terminal points, linearised: C dx_J = -c
      if (ntp_ > 0) {
        qp_.CN.leftCols(nx_) = tp_C_;
        qp_.dN = -tp_c_;
      }
      break;
    }
    const Eigen::MatrixXd& Jj = jac_[j];
    auto& A = qp_.A[j];
    A.setZero();
    A.topLeftCorner(nx_, nx_) = Jj.block(0, 0, nx_, nx_);
    if (np_ > 0) {
      A.topRightCorner(nx_, np_) = Jj.block(0, nx_ + nu_, nx_, np_);
      A.bottomRightCorner(np_, np_).setIdentity();
    }
    qp_.B[j].setZero();
    qp_.B[j].topRows(nx_) = Jj.block(0, nx_, nx_, nu_);
    qp_.b[j].setZero();
    qp_.b[j].head(nx_) = fnext_.col(j) - w.segment(x_index(j + 1), nx_);
    const auto u = w.segment(u_index(j), nu_);
    for (int i = 0; i < nu_; ++i) {
      qp_.ul[j][i] = ocp_.control_lower[i] - u[i];
      qp_.uu[j][i] = ocp_.control_upper[i] - u[i];
    }
    qp_.r[j] = grad_.segment(u_index(j), nu_);
  }
  // Hessian blocks.
  for (int j = 0; j <= J_; ++j) {
    qp_.Q[j].setZero();
    if (j < J_) {
      qp_.S[j].setZero();
      qp_.R[j].setZero();
    }
  }
  // z = [x, u, p] of an interval block -> the QP's stage blocks over [x, p | u].
  auto scatter = [&](int j, const Eigen::MatrixXd& Hz) {
    const int nxu = nx_ + nu_;
    qp_.Q[j].topLeftCorner(nx_, nx_) += Hz.topLeftCorner(nx_, nx_);
    qp_.S[j].leftCols(nx_) += Hz.block(nx_, 0, nu_, nx_);
    qp_.R[j] += Hz.block(nx_, nx_, nu_, nu_);
    if (np_ > 0) {
      qp_.Q[j].topRightCorner(nx_, np_) += Hz.block(0, nxu, nx_, np_);
      qp_.Q[j].bottomLeftCorner(np_, nx_) += Hz.block(nxu, 0, np_, nx_);
      qp_.Q[j].bottomRightCorner(np_, np_) += Hz.block(nxu, nxu, np_, np_);
      qp_.S[j].rightCols(np_) += Hz.block(nx_, nxu, nu_, np_);
    }
  };
  if (!exact) {
    // The running cost's Gauss-Newton blocks from the integrator (state and control weights,
    // time windows and point tracking, free parameters included), else the quadratic weights.
    const double* p = w.data() + p_index();
    for (int j = 0; j < J_; ++j) {
      if (integ_.running_cost_gauss_newton(j, w.data() + x_index(j), w.data() + u_index(j), p, hess_)) {
        scatter(j, hess_);
      } else {
        if (c.state_weights.size() == nx_) qp_.Q[j].diagonal().head(nx_) += 2.0 * h * c.state_weights;
        if (c.control_weights.size() == nu_) qp_.R[j].diagonal() += 2.0 * h * c.control_weights;
      }
      if (c.control_sum_weights.size() == nu_) qp_.R[j].diagonal() += 2.0 * c.control_sum_weights;
    }
  } else {
    const double* p = w.data() + p_index();
    for (int j = 0; j < J_; ++j) {
      if (mode == HessianApproximation::kBfgs) hess_ = bfgs_[j];
      else if (!integ_.evaluate_hessian(j, w.data() + x_index(j), w.data() + u_index(j), p, pi_[j].data(),
                                        1.0, hess_) &&
               hessian_failed_ < 0)
        hessian_failed_ = j;  // iterate() stops: no QP on a Hessian that is not finite
      // z = [x, u, p] -> QP order [x, p | u].
      const int nxu = nx_ + nu_;
      Eigen::MatrixXd Hb(nxt_ + nu_, nxt_ + nu_);
      Hb.topLeftCorner(nx_, nx_) = hess_.topLeftCorner(nx_, nx_);
      Hb.block(0, nxt_, nx_, nu_) = hess_.block(0, nx_, nx_, nu_);
      Hb.block(nxt_, nxt_, nu_, nu_) = hess_.block(nx_, nx_, nu_, nu_);
      if (np_ > 0) {
        Hb.block(0, nx_, nx_, np_) = hess_.block(0, nxu, nx_, np_);
        Hb.block(nx_, nx_, np_, np_) = hess_.block(nxu, nxu, np_, np_);
        Hb.block(nx_, nxt_, np_, nu_) = hess_.block(nxu, nx_, np_, nu_);
      }
      Hb = Hb.selfadjointView<Eigen::Upper>();
      if (nobs_ > 0) obstacles_.add_hessian(j, w.data() + x_index(j), lam_obs_.data() + j * nobs_, -1.0, Hb);
      if (c.control_sum_weights.size() == nu_)
        Hb.block(nxt_, nxt_, nu_, nu_).diagonal() += 2.0 * c.control_sum_weights;
      make_positive_definite(Hb, 1e-8 * std::max(1e-6, Hb.diagonal().cwiseAbs().maxCoeff()));
      qp_.Q[j] = Hb.topLeftCorner(nxt_, nxt_);
      qp_.S[j] = Hb.block(nxt_, 0, nu_, nxt_);
      qp_.R[j] = Hb.block(nxt_, nxt_, nu_, nu_);
    }
    Eigen::MatrixXd HN = Eigen::MatrixXd::Zero(nx_, nx_);
    if (nobs_ > 0) obstacles_.add_hessian(J_, w.data() + x_index(J_), lam_obs_.data() + J_ * nobs_, -1.0, HN);
    if (c.terminal_weights.size() == nx_) HN.diagonal() += 2.0 * c.terminal_weights;
    if (ntp_ > 0) terminal_.add_hessian(w.data() + x_index(J_), nu_tp_.data(), 1.0, HN);
    if (nobs_ > 0 || ntp_ > 0) make_positive_definite(HN, 0.0);
    qp_.Q[J_].topLeftCorner(nx_, nx_) = HN;
  }
  if (!exact) {
    // Levenberg-Marquardt damping (Gauss-Newton only): the task's own control curvature, the
    // largest diagonal entry of the Gauss-Newton control blocks R (control and control-sum
    // weights, 2 h W or 2 W), sets the damping's floor; lm_ itself follows the line search
    // (update_damping). On the diagonal of the state part of Q (terminal node included) and of R.
    lm_scale_ = 0.0;
    for (int j = 0; j < J_; ++j)
      lm_scale_ = std::max(lm_scale_, qp_.R[j].diagonal().maxCoeff());
    if (lm_ > 0.0)
      for (int j = 0; j <= J_; ++j) {
        qp_.Q[j].diagonal().head(nx_).array() += lm_;
        if (j < J_) qp_.R[j].diagonal().array() += lm_;
      }
  }
  if (!exact && c.terminal_weights.size() == nx_)
    qp_.Q[J_].diagonal().head(nx_) += 2.0 * c.terminal_weights;
  for (int j = 0; j <= J_; ++j) {
    qp_.Q[j].diagonal().array() += reg;
    if (j < J_) qp_.R[j].diagonal().array() += reg;
  }
}

void SqpSolver::kkt_residuals(double* stationarity, double* complementarity) const {
  // Per stage [Q S^T; S R] [dx~; du] over the augmented state; the free parameters' rows are
  // summed over the stages (p is one variable carried as a state).
  double st = 0.0, cp = 0.0;
  Eigen::VectorXd &rp = kkt_rp_, &rx = kkt_rx_, &ru = kkt_ru_, &gx = kkt_gx_;  // sized once
  rp.setZero(np_);
  rx.resize(nxt_);
  ru.resize(nu_);
  for (int j = 0; j <= J_; ++j) {
    rx.noalias() = qp_.Q[j] * qps_.x[j];
    if (j < J_) {
      rx.noalias() += qp_.S[j].transpose() * qps_.u[j];
      ru.noalias() = qp_.S[j] * qps_.x[j];
      ru.noalias() += qp_.R[j] * qps_.u[j];
      st = std::max(st, ru.cwiseAbs().maxCoeff());
      cp = std::max(cp, (qps_.lam_ul[j] - qps_.lam_uu[j]).cwiseProduct(qps_.u[j]).cwiseAbs().maxCoeff());
    }
    for (int i = 0; i < nx_; ++i)  // a fixed component's multiplier takes any residual
      if (!(qp_.xl[j][i] == qp_.xu[j][i])) st = std::max(st, std::abs(rx[i]));
    if (np_ > 0) rp += rx.tail(np_);
    cp = std::max(cp, (qps_.lam_xl[j] - qps_.lam_xu[j]).cwiseProduct(qps_.x[j]).cwiseAbs().maxCoeff());
    if (qp_.G[j].rows() > 0) {
      gx.resize(qp_.G[j].rows());
      gx.noalias() = qp_.G[j] * qps_.x[j];
      cp = std::max(cp, qps_.lam_g[j].cwiseProduct(gx).cwiseAbs().maxCoeff());
    }
  }
  if (np_ > 0) st = std::max(st, rp.cwiseAbs().maxCoeff());
  *stationarity = st;
  *complementarity = cp;
}

void SqpSolver::store_gains(Solution& sol) const {
  std::vector<Eigen::MatrixXd> K;
  ipm_->feedback_gains(qp_, K);
  sol.feedback_K.resize(J_);
  for (int j = 0; j < J_; ++j) sol.feedback_K[j] = K[j].leftCols(nx_);
}

bool SqpSolver::feedback_gains_at(Solution& sol) {
  sol.feedback_K.clear();
  if (sol.x.rows() != J_ + 1 || sol.x.cols() != nx_ || sol.u.rows() != J_ || sol.u.cols() != nu_ ||
      sol.free_parameters.size() != np_)
    return false;
  Eigen::VectorXd w(n_);
  for (int j = 0; j <= J_; ++j) w.segment(x_index(j), nx_) = sol.x.row(j).transpose();
  for (int j = 0; j < J_; ++j) w.segment(u_index(j), nu_) = sol.u.row(j).transpose();
  if (np_ > 0) w.segment(p_index(), np_) = sol.free_parameters;
  double f = 0.0, viol = 0.0;
  if (!evaluate(w, true, &f, &viol)) return false;
  lm_ = 0.0;  // the gains of the undamped Gauss-Newton QP
  build_qp(w, HessianApproximation::kGaussNewton);
  OcpQpSolution qps;
  if (!ipm_->solve(qp_, qps, RiccatiIpmOptions{}) && qps.x.empty()) return false;
  store_gains(sol);
  return true;
}

Solution SqpSolver::solve(const SolveCallbacks& callbacks,
                          std::chrono::steady_clock::time_point start) {
  Solution sol;
  prepared_ = false;
  advanced_ = false;
  last_feedback_ = FeedbackStep::kNone;
  if (!start_point(&sol)) return sol;
  return iterate(callbacks, start, false);
}

bool SqpSolver::prepare(Solution* failure) {
  prepared_ = false;
  advanced_ = false;
  if (!start_point(failure)) return false;
  build_qp(w_, ocp_.solver.hessian);
  prepared_ = true;
  return true;
}

bool SqpSolver::prepare_step(const std::function<bool()>& interrupted) {
  if (!prepared_ || advanced_) return advanced_;
  if (hessian_failed_ >= 0) return false;  // feedback() reports it
  bool fixed_x0 = np_ == 0;
  for (int i = 0; i < nx_ && fixed_x0; ++i) fixed_x0 = ocp_.initial_lower[i] == ocp_.initial_upper[i];
  if (!fixed_x0 || (interrupted && interrupted())) return false;
  // The QP at the predicted x_0 and its gains. A QP that needs the elastic mode, fails or is
  // interrupted is left to the feedback, which solves it as without the advanced step.
  qps_.x.clear();
  RiccatiIpmOptions opt;
  opt.interrupted = interrupted;
  if (ipm_->solve(qp_, qps_, opt)) {
    ipm_->feedback_gains(qp_, adv_K_);
    advanced_ = true;
  }
  return advanced_;
}

bool SqpSolver::sensitivity_step() {
  // The prepared solution at x_0 = qp_.xl[0] (the measured state's rows; x_0 is fixed), moved
  // along the tail gains: du_j = K_j dx_j, dx_{j+1} = A_j dx_j + B_j du_j.
  adv_d_ = qp_.xl[0] - qps_.x[0];
  for (int j = 0; j < J_; ++j) {
    adv_du_.noalias() = adv_K_[j] * adv_d_;
    adv_dn_.noalias() = qp_.A[j] * adv_d_;
    adv_dn_.noalias() += qp_.B[j] * adv_du_;
    qps_.x[j] += adv_d_;
    qps_.u[j] += adv_du_;
    adv_d_.swap(adv_dn_);
  }
  qps_.x[J_] += adv_d_;
  qps_.x[0] = qp_.xl[0];
  // Every row of the QP must still hold. Within rounding of the bound (1e-9 relative) a box
  // component is put back onto its bound; beyond it, or a general row or terminal equality
  // left, the active set has changed and the QP must be solved.
  auto box = [](Eigen::VectorXd& v, const Eigen::VectorXd& lo, const Eigen::VectorXd& hi) {
    for (Eigen::Index i = 0; i < v.size(); ++i) {
      const double tl = 1e-9 * (1.0 + std::abs(lo[i])), tu = 1e-9 * (1.0 + std::abs(hi[i]));
      if (!std::isfinite(v[i]) || v[i] < lo[i] - tl || v[i] > hi[i] + tu) return false;
      v[i] = std::clamp(v[i], lo[i], std::max(lo[i], hi[i]));
    }
    return true;
  };
  for (int j = 0; j <= J_; ++j) {
    if (!box(qps_.x[j], qp_.xl[j], qp_.xu[j])) return false;
    if (j < J_ && !box(qps_.u[j], qp_.ul[j], qp_.uu[j])) return false;
    for (Eigen::Index r = 0; r < qp_.G[j].rows(); ++r)
      if (qp_.G[j].row(r).dot(qps_.x[j]) < qp_.gl[j][r] - 1e-9 * (1.0 + std::abs(qp_.gl[j][r]))) return false;
  }
  for (Eigen::Index r = 0; r < qp_.CN.rows(); ++r)
    if (std::abs(qp_.CN.row(r).dot(qps_.x[J_]) - qp_.dN[r]) > 1e-9 * (1.0 + std::abs(qp_.dN[r]))) return false;
  return true;
}

Solution SqpSolver::feedback(const SolveCallbacks& callbacks,
                             std::chrono::steady_clock::time_point start) {
  Solution sol;
  if (!prepared_) {
    sol.status = SolveStatus::kInternalError;
    sol.message = "SQP feedback without a preparation";
    return sol;
  }
  // Only the initial state changed since the preparation: its rows of the prepared QP (x_0's
  // bounds relative to the prepared iterate) take the problem's initial bounds now. The
  // prepared iterate's distance to them decides whether it can count as converged as it is.
  initial_gap_ = 0.0;
  for (int i = 0; i < nx_; ++i) {
    const double lo = std::max(ocp_.state_lower[i], ocp_.initial_lower[i]);
    const double hi = std::min(ocp_.state_upper[i], ocp_.initial_upper[i]);
    const double x = w_[x_index(0) + i];
    qp_.xl[0][i] = lo - x;
    qp_.xu[0][i] = hi - x;
    if (lo == hi) qp_.xl[0][i] = qp_.xu[0][i] = lo - x;
    initial_gap_ = std::max({initial_gap_, lo - x, x - hi});
  }
  prepared_ = false;
  // The advanced step where every x_0 row is fixed (lo == hi) and the moved solution keeps to
  // the QP's rows; otherwise (qps_ may be half moved) the QP is solved at the measured x_0.
  step_given_ = false;
  if (advanced_) {
    bool fixed = true;
    for (int i = 0; i < nx_ && fixed; ++i) fixed = qp_.xl[0][i] == qp_.xu[0][i];
    step_given_ = fixed && sensitivity_step();
  }
  advanced_ = false;
  last_feedback_ = step_given_ ? FeedbackStep::kSensitivity : FeedbackStep::kQp;
  sol = iterate(callbacks, start, true);
  step_given_ = false;
  return sol;
}

void SqpSolver::clamp_initial_state(Eigen::VectorXd& w) const {
  for (int i = 0; i < nx_; ++i)
    w[x_index(0) + i] = std::clamp(w[x_index(0) + i], std::max(ocp_.state_lower[i], ocp_.initial_lower[i]),
                                   std::min(ocp_.state_upper[i], ocp_.initial_upper[i]));
}

bool SqpSolver::start_point(Solution* failure) {
  Solution& sol = *failure;
  const auto& opt = ocp_.solver;
  const HessianApproximation mode = opt.hessian;
  const bool exact = mode == HessianApproximation::kExact;
  // Per-solve state (a solver kept across MPC updates starts each solve as a new one would).
  elastic_qps_ = 0;
  bfgs_scaled_ = false;
  lm_ = 0.0;
  for (auto& v : pi_) v.setZero();
  lam_obs_.setZero();
  nu_tp_.setZero();
  std::vector<Eigen::MatrixXd> bfgs_start;
  if (mode == HessianApproximation::kBfgs) {
    // Start from the quadratic weights' blocks (plus a small diagonal) in [x, u, p] order,
    // rescaled at the first update; replaced below by the integrator's Gauss-Newton blocks.
    const int nz = nx_ + nu_ + np_;
    const double T = ocp_.free_horizon_index() >= 0 ? ocp_.guess.free_parameters[ocp_.free_horizon_index()]
                                                    : ocp_.horizon;
    bfgs_.assign(J_, Eigen::MatrixXd::Identity(nz, nz) * 1e-8);
    for (auto& B : bfgs_) {
      if (ocp_.cost.state_weights.size() == nx_) B.diagonal().head(nx_) += 2.0 * (T / J_) * ocp_.cost.state_weights;
      if (ocp_.cost.control_weights.size() == nu_) B.diagonal().segment(nx_, nu_) += 2.0 * (T / J_) * ocp_.cost.control_weights;
    }
    bfgs_start = bfgs_;
    gl_old_.assign(J_, Eigen::VectorXd::Zero(nz));
  }
  if (mode == HessianApproximation::kLimitedMemory) {
    sol.status = SolveStatus::kInvalidRequest;
    sol.message = "the sqp method takes a gauss-newton, bfgs or exact Hessian";
    return false;
  }
  if (exact && !integ_.supports_hessian()) {
    sol.status = SolveStatus::kInvalidRequest;
    sol.message = "the exact Hessian needs the rk4 integrator";
    return false;
  }
  // Start: the guess, clamped into the bounds.
  Eigen::VectorXd& w = w_;
  w.setZero(n_);
  for (int j = 0; j <= J_; ++j) w.segment(x_index(j), nx_) = ocp_.guess.x.row(j).transpose();
  for (int j = 0; j < J_; ++j) w.segment(u_index(j), nu_) = ocp_.guess.u.row(j).transpose();
  if (np_ > 0) w.segment(p_index(), np_) = ocp_.guess.free_parameters;
  for (int j = 0; j <= J_; ++j)
    for (int i = 0; i < nx_; ++i) {
      double lo = ocp_.state_lower[i], hi = ocp_.state_upper[i];
      if (j == 0) lo = std::max(lo, ocp_.initial_lower[i]), hi = std::min(hi, ocp_.initial_upper[i]);
      if (j == J_) lo = std::max(lo, ocp_.terminal_lower[i]), hi = std::min(hi, ocp_.terminal_upper[i]);
      w[x_index(j) + i] = std::clamp(w[x_index(j) + i], lo, hi);
    }
  for (int j = 0; j < J_; ++j)
    for (int i = 0; i < nu_; ++i)
      w[u_index(j) + i] = std::clamp(w[u_index(j) + i], ocp_.control_lower[i], ocp_.control_upper[i]);
  for (int k = 0; k < np_; ++k)
    w[p_index() + k] = std::clamp(w[p_index() + k], ocp_.free_parameters[k].lower, ocp_.free_parameters[k].upper);
  if (ocp_.guess.lambda.size() == J_ * nx_)
    for (int j = 0; j < J_; ++j) pi_[j] = ocp_.guess.lambda.segment(j * nx_, nx_);
  if (mode == HessianApproximation::kBfgs) {
    // Better: the running cost's Gauss-Newton blocks at the start (point costs and free
    // parameters included), when the integrator has them and they give the states curvature.
    // They carry the cost's scale, so the first update keeps them instead of rescaling to a
    // multiple of the identity (the manipulator's pick and place then converges in 173
    // iterations instead of none in 500). A cost on the controls alone says nothing about the
    // states' scale: then the rescaled start as before.
    bool all = true;
    for (int j = 0; j < J_ && all; ++j) {
      all = integ_.running_cost_gauss_newton(j, w.data() + x_index(j), w.data() + u_index(j),
                                             w.data() + p_index(), hess_) &&
            hess_.topLeftCorner(nx_, nx_).cwiseAbs().maxCoeff() > 0.0;
      if (all) bfgs_[j] = hess_ + 1e-8 * Eigen::MatrixXd::Identity(hess_.rows(), hess_.cols());
    }
    if (all) bfgs_scaled_ = true;
    else bfgs_ = bfgs_start;
  }

  if (!evaluate(w, true, &f_, &viol_)) {
    sol.status = SolveStatus::kSolverFailure;
    sol.message = "SQP: the integration failed at the initial guess";
    return false;
  }
  return true;
}

Solution SqpSolver::iterate(const SolveCallbacks& callbacks, std::chrono::steady_clock::time_point start,
                            bool prepared) {
  Solution sol;
  const auto& opt = ocp_.solver;
  HessianApproximation mode = opt.hessian;
  bool exact = mode == HessianApproximation::kExact;
  // SolverOptions::switch_to_exact_violation: Gauss-Newton until it converges only linearly on a
  // nearly feasible iterate, the exact Hessian from there (switched_at: that iteration, or -1).
  const bool may_switch = mode == HessianApproximation::kGaussNewton && opt.switch_to_exact_violation > 0.0 &&
                          integ_.supports_hessian();
  int switched_at = -1;
  bool switch_spent = false;
  double previous_viol = 0.0;  // the violation at iteration previous_it
  int previous_it = -1;
  Eigen::VectorXd& w = w_;
  double &f = f_, &viol = viol_, mu = 0.0;
  bool converged = false;
  SolveStatus stop = SolveStatus::kMaxIterations;
  int it = 0;
  RiccatiIpmOptions qp_opt;
  Eigen::VectorXd &dw = dw_, &wt = wt_;
  dw.resize(n_);
  wt.resize(n_);
  std::string note;
  int full_steps = 2;  // the line search's last steps not cut, in a row (as if two before the first)
  Eigen::VectorXd wpi(nx_ + 1);  // BFGS: [pi_j; 1]
  for (; it < opt.max_iter; ++it) {
    const bool use_prepared = prepared && it == 0;  // the QP was built by prepare()
    if (may_switch && !switch_spent && previous_it == it - 1 && it > 0 &&
        viol <= opt.switch_to_exact_violation && viol > 0.25 * previous_viol) {
      mode = HessianApproximation::kExact;
      exact = true;
      lm_ = 0.0;  // the damping is Gauss-Newton's
      switched_at = it;
      switch_spent = true;
    }
    if (previous_it != it) {  // not the same iterate again (an undamped QP, below)
      previous_viol = viol;
      previous_it = it;
    }
    if (!use_prepared) build_qp(w, mode);
    if (hessian_failed_ >= 0 && switched_at >= 0) {
      // Switched, but the second derivatives overflow here: Gauss-Newton again, to the end.
      mode = HessianApproximation::kGaussNewton;
      exact = false;
      note = "the exact Hessian is not finite on interval " + std::to_string(hessian_failed_) +
             " at iteration " + std::to_string(it) + ": Gauss-Newton from there";
      switched_at = -1;
      build_qp(w, mode);
    }
    if (hessian_failed_ >= 0) {
      // Second derivatives that overflow where the values and first derivatives are finite
      // (e.g. 1 / cos(pitch)^3 near pitch = +-pi/2): a clear failure at the last iterate, never
      // a QP on them.
      stop = SolveStatus::kSolverFailure;
      note = "the exact Hessian is not finite on interval " + std::to_string(hessian_failed_) +
             " (the gauss-newton Hessian needs no second derivatives)";
      break;
    }
    // The advanced step's first QP solution is given (feedback()); its gains are the prepared ones.
    const bool given = use_prepared && step_given_;
    // A hard failure (factorisation) leaves the solution untouched: clear it first, so that a
    // previous iteration's step is never taken again. (Not converged but finite: still used.)
    if (!given) qps_.x.clear();
    // From the second QP on, the interior point starts from the last QP's multipliers
    // (RiccatiIpmOptions::warm_start), at every size (docs/performance.md: the pendulum's and
    // the arm's solves 5-46 % faster than cold, the paper tasks' statuses unchanged).
    qp_opt.warm_start = it > 0 ? RiccatiIpmOptions::WarmStart::kZero : RiccatiIpmOptions::WarmStart::kCold;
    bool qp_converged = given || ipm_->solve(qp_, qps_, qp_opt);
    if (!qp_converged && nobs_ > 0) {
      // Elastic mode: the linearised obstacle rows cannot all be met (a guess through an
      // obstacle, a node deep inside one): relax them with l1 slacks inside the QP, penalised
      // well above the merit function's weight, so the step reduces their violation as far as
      // the linearisation allows instead of stopping.
      const double rho = 10.0 * mu + 1e3 * std::max(1.0, std::abs(f));
      for (int j = 0; j <= J_; ++j) qp_.gpen[j].head(nobs_).setConstant(rho);
      OcpQpSolution elastic;
      if (ipm_->solve(qp_, elastic, qp_opt)) {
        qps_ = std::move(elastic);
        qp_converged = true;
        ++elastic_qps_;
      }
      for (int j = 0; j <= J_; ++j) qp_.gpen[j].setZero();
    }
    if (!qp_converged && qps_.x.empty()) {
      stop = SolveStatus::kSolverFailure;
      note = "the QP solver failed";
      if (obs_l1_ > 0.0)  // a node inside an obstacle, e.g. at its centre where h has no gradient
        note += " (a node lies inside an obstacle and its linearisation cannot be met; start "
                "from a guess outside the obstacles, or use the ipopt method with "
                "obstacle_relaxation)";
      break;
    }
    for (int j = 0; j <= J_; ++j) dw.segment(x_index(j), nx_) = qps_.x[j].head(nx_);
    for (int j = 0; j < J_; ++j) dw.segment(u_index(j), nu_) = qps_.u[j];
    if (np_ > 0) dw.segment(p_index(), np_) = qps_.x[0].tail(np_);
    double mult = 0.0;
    for (int j = 0; j < J_; ++j) mult = std::max(mult, qps_.pi[j].head(nx_).cwiseAbs().maxCoeff());
    for (int j = 0; j <= J_; ++j)
      if (qps_.lam_g[j].size() > 0) mult = std::max(mult, qps_.lam_g[j].cwiseAbs().maxCoeff());
    if (ntp_ > 0) mult = std::max(mult, qps_.nu_cn.cwiseAbs().maxCoeff());
    mu = std::max(mu, 1.1 * mult + 1e-12);
    // Converged: feasible and the step is negligible relative to the iterate.
    double rel_step = 0.0;
    for (int i = 0; i < n_; ++i) rel_step = std::max(rel_step, std::abs(dw[i]) / (1.0 + std::abs(w[i])));
    // Converged: feasible, and the step changes neither the iterate nor (to first order) the
    // objective any more.
    const double gdw = std::abs(grad_.dot(dw));
    // Or the KKT conditions hold at w with the QP's multipliers: the QP's stationarity
    // H dw + grad + A^T pi - lam = 0 makes the NLP's Lagrangian gradient at w equal to -H dw, and
    // its complementarity lam (w + dw - bound) = 0 leaves lam dw. A Hessian with little curvature
    // in some directions (Gauss-Newton with small control weights and no constraint curvature)
    // keeps the step long in them though w is optimal: the step test alone never fires there.
    double stat = 0.0, comp = 0.0;
    kkt_residuals(&stat, &comp);
    const double gscale = std::max(1.0, grad_.cwiseAbs().maxCoeff());
    const bool kkt = stat <= opt.tol * gscale && comp <= opt.tol * std::max(1.0, std::abs(f));
    static const bool trace_kkt = std::getenv("QTRAJ_SQP_TRACE") != nullptr;
    if (trace_kkt)
      std::fprintf(stderr, "it %d viol %.3e rel_step %.3e |g dw| %.3e stationarity %.3e complementarity %.3e\n",
                   it, viol, rel_step, gdw, stat, comp);
    // A prepared iterate whose x_0 is not the measured state is no point of this problem: the
    // step (which moves x_0 there) is always taken.
    if (viol <= opt.constr_viol_tol && !(use_prepared && initial_gap_ > 0.0)) {
      const bool short_step =
          rel_step <= 1e2 * opt.tol || (rel_step <= 1e-4 && gdw <= opt.tol * std::max(std::abs(f), 1e-300));
      if (short_step && !kkt && lm_ > 0.0) {
        // A damped step is short because of the damping: the step tests judge the undamped
        // step, so the same iterate's QP again without damping (not counted as an iteration).
        lm_ = 0.0;
        --it;
        continue;
      }
      if (short_step || kkt) {
        converged = true;
        break;
      }
    }
    if (mode == HessianApproximation::kBfgs)
      for (int j = 0; j < J_; ++j) {
        wpi << qps_.pi[j].head(nx_), 1.0;
        gl_old_[j].noalias() = jac_[j].transpose() * wpi;
      }
    // Line search on the l1 merit function (skipped for real-time iterations).
    const double infeas = cont_l1_ + obs_l1_ + tp_l1_ + pc_l1_;
    const double phi0 = merit(f, mu);
    const double D = grad_.dot(dw) - mu * infeas;
    // The free parameters (T, event times) scale the whole time grid: a linearisation far from
    // the current value is meaningless, so no step changes one by more than 30 %.
    double alpha = 1.0, ft = 0.0, vt = 0.0;
    for (int k = 0; k < np_; ++k) {
      const double pk = w[p_index() + k], dk = std::abs(dw[p_index() + k]);
      const double cap = 0.3 * std::max(std::abs(pk), 1e-3);
      if (dk > cap) alpha = std::min(alpha, cap / dk);
    }
    const double alpha_cap = alpha;  // the free parameters' cap: the longest step tried
    bool accepted = false;
    // The last iteration (a real-time iteration in MPC) needs no derivatives at its end point.
    const bool last_iteration = it + 1 >= opt.max_iter;
    // The first trial is evaluated with its derivatives when the last two steps were taken in
    // full: accepted again (every step of h10), it spares the values-only pass; rejected, its
    // derivatives are computed again at the point the search accepts (jac_ and grad_ are read
    // only after that). After one full step only, a run of cut and full steps (v10obs) would
    // waste the derivatives of every other trial.
    bool held = false;
    for (int ls = 0; ls < 16; ++ls) {
      wt = w + alpha * dw;
      if (use_prepared) clamp_initial_state(wt);  // x_0 = the measured state exactly, not to rounding
      // Values only but for that first trial: a rejected trial costs no derivatives (they follow
      // once a point is accepted).
      const bool speculate = ls == 0 && full_steps >= 2 && !last_iteration;
      bool ok = speculate && evaluate(wt, true, &ft, &vt);
      held = ok;
      if (!ok) ok = evaluate(wt, false, &ft, &vt);  // also where only the derivatives failed
      // Armijo on the merit function, or (a filter's second door) a clear gain in feasibility
      // for a negligible loss in the objective, which rounding in the merit can otherwise refuse.
      const bool armijo = merit(ft, mu) <= phi0 + 1e-4 * alpha * std::min(D, 0.0);
      const bool feasibility = vt <= 0.5 * viol && ft <= f + 1e-6 * std::abs(f) + 1e-12;
      if (ok && (opt.max_iter == 1 || armijo || feasibility)) {
        accepted = true;
        break;
      }
      held = false;
      if (trace_kkt)  // QTRAJ_SQP_TRACE: each rejected trial, its merit and infeasibility terms
        std::fprintf(stderr, "   reject alpha %.3g f %.6e viol %.3e merit %.6e phi0 %.6e D %.3e cont %.3e obs %.3e\n",
                     alpha, ft, vt, merit(ft, mu), phi0, D, cont_l1_, obs_l1_);
      alpha *= 0.5;
    }
    full_steps = accepted && alpha == alpha_cap ? full_steps + 1 : 0;
    if (!accepted) {
      // No decrease left to find: feasible points stop as ACCEPTABLE, others fail.
      // (An inexact Jacobian, e.g. CVODES sensitivities at the integrator's tolerance, ends here.)
      stop = viol <= std::max(opt.constr_viol_tol, opt.acceptable_tol) ? SolveStatus::kAcceptable
                                                                         : SolveStatus::kSolverFailure;
      note = "the line search found no decrease";
      if (use_prepared && initial_gap_ > 0.0) {  // w is still the prepared point, x_0 not measured
        stop = SolveStatus::kSolverFailure;
        clamp_initial_state(w);
      }
      evaluate(w, true, &f, &viol);
      break;
    }
    static const bool trace = std::getenv("QTRAJ_SQP_TRACE") != nullptr;
    if (trace)
      std::fprintf(stderr, "it %d alpha %.3g mu %.3g f %.6e viol %.3e -> %.6e %.3e qp %d\n", it, alpha, mu, f, viol, ft, vt, qps_.iterations);
    if (mode == HessianApproximation::kGaussNewton) update_damping(alpha / alpha_cap);
    w = wt;
    f = ft;
    viol = vt;
    if (!last_iteration && !held && !evaluate(w, true, &f, &viol)) {
      // The values integrated but the derivatives did not (e.g. CVODES sensitivities): no QP
      // can be built at the accepted point.
      stop = SolveStatus::kSolverFailure;
      note = "the derivatives failed at an accepted point";
      ++it;
      break;
    }
    if (mode == HessianApproximation::kBfgs && !last_iteration) {
      Eigen::VectorXd sj(nx_ + nu_ + np_), yj(nx_ + nu_ + np_);
      for (int j = 0; j < J_; ++j) {
        wpi << qps_.pi[j].head(nx_), 1.0;
        yj.noalias() = jac_[j].transpose() * wpi;
        yj -= gl_old_[j];
        sj.head(nx_ + nu_) = alpha * dw.segment(x_index(j), nx_ + nu_);
        if (np_ > 0) sj.tail(np_) = alpha * dw.segment(p_index(), np_);
        bfgs_update(j, sj, yj);
      }
      bfgs_scaled_ = true;
    }
    for (int j = 0; j < J_; ++j) pi_[j] = qps_.pi[j].head(nx_);
    for (int j = 0; j <= J_; ++j)
      for (int k = 0; k < nobs_; ++k) lam_obs_[j * nobs_ + k] = qps_.lam_g[j][k];
    if (ntp_ > 0) nu_tp_ = qps_.nu_cn;
    const double elapsed =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (callbacks.on_iteration) {
      IterationInfo info;
      info.iteration = it + 1;
      info.objective = f;
      info.primal_infeasibility = viol;
      info.elapsed_s = elapsed;
      if (!callbacks.on_iteration(info)) {
        stop = SolveStatus::kCanceled;
        ++it;
        break;
      }
    }
    if (callbacks.cancel != nullptr && callbacks.cancel->load(std::memory_order_relaxed)) {
      stop = SolveStatus::kCanceled;
      ++it;
      break;
    }
    if (opt.max_wall_time > 0.0 && elapsed >= opt.max_wall_time) {
      stop = SolveStatus::kTimeLimit;
      ++it;
      break;
    }
  }
  sol.status = converged ? SolveStatus::kOk : stop;
  sol.iterations = it;
  sol.objective = f;
  sol.x.resize(J_ + 1, nx_);
  sol.u.resize(J_, nu_);
  for (int j = 0; j <= J_; ++j) sol.x.row(j) = w.segment(x_index(j), nx_).transpose();
  for (int j = 0; j < J_; ++j) sol.u.row(j) = w.segment(u_index(j), nu_).transpose();
  sol.free_parameters = w.segment(p_index(), np_);
  sol.model_parameters = ocp_.model_parameters;
  sol.horizon = ocp_.horizon;
  for (int k = 0; k < np_; ++k) {
    const int mi = ocp_.free_parameters[k].model_index;
    if (mi == FreeParameter::kHorizon) sol.horizon = sol.free_parameters[k];
    else if (mi >= 0) sol.model_parameters[mi] = sol.free_parameters[k];
  }
  sol.constraint_violation = viol;  // bounds hold by construction (steps stay inside them)
  sol.lambda.resize(J_ * nx_);
  for (int j = 0; j < J_; ++j) sol.lambda.segment(j * nx_, nx_) = pi_[j];
  if (step_given_ && it <= 1) {  // one iteration on the advanced step: the prepared gains
    sol.feedback_K.resize(J_);
    for (int j = 0; j < J_; ++j) sol.feedback_K[j] = adv_K_[j].leftCols(nx_);
  } else if (!qps_.x.empty()) {
    store_gains(sol);  // the last QP's factorisation
  }
  const std::string exact_name = opt.hessian_substeps > 0 ? "exact Hessian of " + std::to_string(opt.hessian_substeps) +
                                                               " RK4 substep(s) per interval"
                                                         : std::string("exact Hessian");
  sol.message = std::string("SQP (") +
                (switched_at >= 0 ? "Gauss-Newton, " + exact_name + " from iteration " + std::to_string(switched_at)
                 : !exact         ? (mode == HessianApproximation::kBfgs ? "block BFGS" : "Gauss-Newton")
                                  : exact_name) +
                ", Riccati interior-point QP)" + (note.empty() ? "" : ": " + note) +
                (elastic_qps_ > 0 ? "; elastic mode in " + std::to_string(elastic_qps_) + " QP(s)" : "") +
                (step_given_ ? "; feedback by the prepared QP's sensitivity (advanced step)" : "");
  return sol;
}

}  // namespace qtraj
