#include "solver/shooting_nlp.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

#include <IpIpoptCalculatedQuantities.hpp>
#include <IpIpoptData.hpp>

namespace qtraj {
namespace {
constexpr double kIpoptInf = 2e19;
double ipopt_bound(double v) {
  if (v == kInf) return kIpoptInf;
  if (v == -kInf) return -kIpoptInf;
  return v;
}
bool same_point(const std::vector<double>& cache, const double* w, int n) {
  return std::memcmp(cache.data(), w, sizeof(double) * n) == 0;
}
}  // namespace

ShootingNlp::ShootingNlp(const OcpProblem& ocp, ShootingIntegrator& integrator, bool relax,
                         double penalty, const SolveCallbacks& callbacks,
                         std::chrono::steady_clock::time_point start, int round,
                         int iteration_offset)
    : ocp_(ocp),
      integrator_(integrator),
      callbacks_(callbacks),
      start_(start),
      relax_(relax),
      penalty_(penalty),
      round_(round),
      iteration_offset_(iteration_offset),
      obstacles_(ocp),
      terminal_(ocp) {
  nx_ = integrator.nx();
  nu_ = integrator.nu();
  np_ = integrator.np();
  J_ = ocp.intervals;
  nobs_ = static_cast<int>(ocp.obstacles.size());
  nslack_ = (J_ + 1) * nobs_;  // present in the layout always; fixed at 0 when not relaxing
  n_ = (J_ + 1) * nx_ + J_ * nu_ + np_ + nslack_;
  ntp_ = terminal_.rows();
  npc_ = static_cast<int>(ocp.parameter_constraints.size());
  m_ = J_ * nx_ + (J_ + 1) * nobs_ + ntp_ + npc_;
  horizon_index_ = ocp.free_horizon_index();
  const int nz = nx_ + nu_ + np_;
  f_next_.resize(nx_, J_);
  l_.resize(J_);
  jac_.assign(J_, Eigen::MatrixXd::Zero(nx_ + 1, nz));
  hess_.resize(nz, nz);
  w_values_.assign(n_, 0.0);
  w_jac_.assign(n_, 0.0);
  const int nxu = nx_ + nu_;
  obs_cols_ = obstacles_.on_points() ? nx_ : 3;
  const bool full_terminal = ntp_ > 0 || obstacles_.on_points();
  nnz_jac_ = J_ * nx_ * (nz + 1) + (J_ + 1) * nobs_ * (obs_cols_ + 1) + ntp_ * nx_ + npc_ * np_;
  nnz_h_ = J_ * (nxu * (nxu + 1) / 2 + np_ * nxu) + np_ * (np_ + 1) / 2 +
           (full_terminal ? nx_ * (nx_ + 1) / 2 : 6 + (nx_ - 3));
}

Eigen::VectorXd ShootingNlp::guess_vector() const {
  Eigen::VectorXd w = Eigen::VectorXd::Zero(n_);
  for (int j = 0; j <= J_; ++j) w.segment(x_index(j), nx_) = ocp_.guess.x.row(j).transpose();
  for (int j = 0; j < J_; ++j) w.segment(u_index(j), nu_) = ocp_.guess.u.row(j).transpose();
  if (np_ > 0) w.segment(p_index(), np_) = ocp_.guess.free_parameters;
  // Slacks start where the guess violates the obstacle constraints (the paper's relaxation).
  Eigen::VectorXd h(nobs_);
  for (int j = 0; j <= J_ && nobs_ > 0; ++j) {
    obstacles_.evaluate(j, w.data() + x_index(j), h.data());
    for (int k = 0; k < nobs_; ++k) w[s_index(j, k)] = relax_ ? std::max(0.0, -h[k]) + 1e-3 : 0.0;
  }
  return w;
}

void ShootingNlp::set_start(const Eigen::VectorXd& w, const Eigen::VectorXd& lambda,
                            const Eigen::VectorXd& z_lower, const Eigen::VectorXd& z_upper) {
  w_start_ = w;
  lambda_start_ = lambda;
  zl_start_ = z_lower;
  zu_start_ = z_upper;
}

double ShootingNlp::horizon(const Number* w) const {
  return horizon_index_ >= 0 ? w[p_index() + horizon_index_] : ocp_.horizon;
}

bool ShootingNlp::get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                               IndexStyleEnum& index_style) {
  n = n_;
  m = m_;
  nnz_jac_g = nnz_jac_;
  nnz_h_lag = nnz_h_;
  index_style = C_STYLE;
  return true;
}

bool ShootingNlp::get_bounds_info(Index, Number* x_l, Number* x_u, Index, Number* g_l,
                                  Number* g_u) {
  for (int j = 0; j <= J_; ++j) {
    for (int i = 0; i < nx_; ++i) {
      double lo = ocp_.state_lower[i], hi = ocp_.state_upper[i];
      if (j == 0) {
        lo = std::max(lo, ocp_.initial_lower[i]);
        hi = std::min(hi, ocp_.initial_upper[i]);
      }
      if (j == J_) {
        lo = std::max(lo, ocp_.terminal_lower[i]);
        hi = std::min(hi, ocp_.terminal_upper[i]);
      }
      x_l[x_index(j) + i] = ipopt_bound(lo);
      x_u[x_index(j) + i] = ipopt_bound(hi);
    }
  }
  for (int j = 0; j < J_; ++j) {
    for (int i = 0; i < nu_; ++i) {
      x_l[u_index(j) + i] = ipopt_bound(ocp_.control_lower[i]);
      x_u[u_index(j) + i] = ipopt_bound(ocp_.control_upper[i]);
    }
  }
  for (int k = 0; k < np_; ++k) {
    x_l[p_index() + k] = ipopt_bound(ocp_.free_parameters[k].lower);
    x_u[p_index() + k] = ipopt_bound(ocp_.free_parameters[k].upper);
  }
  for (int s = 0; s < nslack_; ++s) {
    x_l[p_index() + np_ + s] = 0.0;
    x_u[p_index() + np_ + s] = relax_ ? kIpoptInf : 0.0;
  }
  for (int r = 0; r < J_ * nx_; ++r) g_l[r] = g_u[r] = 0.0;
  for (int r = J_ * nx_; r < tp_row(); ++r) {
    g_l[r] = 0.0;
    g_u[r] = kIpoptInf;
  }
  for (int r = tp_row(); r < pc_row(); ++r) g_l[r] = g_u[r] = 0.0;
  for (int r = 0; r < npc_; ++r) {
    g_l[pc_row() + r] = ipopt_bound(ocp_.parameter_constraints[r].lower);
    g_u[pc_row() + r] = ipopt_bound(ocp_.parameter_constraints[r].upper);
  }
  return true;
}

bool ShootingNlp::get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_L,
                                     Number* z_U, Index m, bool init_lambda, Number* lambda) {
  if (init_x) {
    const Eigen::VectorXd w = w_start_.size() == n ? w_start_ : guess_vector();
    Eigen::Map<Eigen::VectorXd>(x, n) = w;
  }
  if (init_z) {
    if (zl_start_.size() != n || zu_start_.size() != n) return false;
    Eigen::Map<Eigen::VectorXd>(z_L, n) = zl_start_;
    Eigen::Map<Eigen::VectorXd>(z_U, n) = zu_start_;
  }
  if (init_lambda) {
    if (lambda_start_.size() != m) return false;
    Eigen::Map<Eigen::VectorXd>(lambda, m) = lambda_start_;
  }
  return true;
}

bool ShootingNlp::update_values(const Number* w) {
  if (values_valid_ && same_point(w_values_, w, n_)) return true;
  values_valid_ = false;
  const double* p = w + p_index();
  for (int j = 0; j < J_; ++j) {
    if (!integrator_.evaluate(j, w + x_index(j), w + u_index(j), p, f_next_.col(j).data(),
                              &l_[j])) {
      eval_failed_ = true;
      return false;
    }
  }
  std::memcpy(w_values_.data(), w, sizeof(double) * n_);
  values_valid_ = true;
  return true;
}

bool ShootingNlp::update_jacobians(const Number* w) {
  if (jac_valid_ && same_point(w_jac_, w, n_)) return true;
  jac_valid_ = false;
  const double* p = w + p_index();
  for (int j = 0; j < J_; ++j) {
    if (!integrator_.evaluate_jacobian(j, w + x_index(j), w + u_index(j), p,
                                       f_next_.col(j).data(), &l_[j], jac_[j])) {
      eval_failed_ = true;
      return false;
    }
  }
  std::memcpy(w_jac_.data(), w, sizeof(double) * n_);
  std::memcpy(w_values_.data(), w, sizeof(double) * n_);
  values_valid_ = jac_valid_ = true;
  return true;
}

bool ShootingNlp::eval_f(Index, const Number* w, bool, Number& obj) {
  if (!update_values(w)) return false;
  double f = l_.sum() + node_objective(ocp_, layout(), w, nullptr);
  if (relax_)
    for (int s = 0; s < nslack_; ++s) f += penalty_ * w[p_index() + np_ + s];
  obj = f;
  return std::isfinite(f);
}

bool ShootingNlp::eval_grad_f(Index n, const Number* w, bool, Number* grad) {
  if (!update_jacobians(w)) return false;
  std::fill(grad, grad + n, 0.0);
  for (int j = 0; j < J_; ++j) {
    const auto row = jac_[j].row(nx_);
    for (int i = 0; i < nx_ + nu_; ++i) grad[x_index(j) + i] += row[i];
    for (int k = 0; k < np_; ++k) grad[p_index() + k] += row[nx_ + nu_ + k];
  }
  node_objective(ocp_, layout(), w, grad);
  if (relax_)
    for (int s = 0; s < nslack_; ++s) grad[p_index() + np_ + s] += penalty_;
  return true;
}

bool ShootingNlp::eval_g(Index, const Number* w, bool, Index, Number* g) {
  if (!update_values(w)) return false;
  for (int j = 0; j < J_; ++j)
    for (int i = 0; i < nx_; ++i) g[j * nx_ + i] = f_next_(i, j) - w[x_index(j + 1) + i];
  int r = J_ * nx_;
  for (int j = 0; j <= J_ && nobs_ > 0; ++j, r += nobs_) {
    obstacles_.evaluate(j, w + x_index(j), g + r);
    for (int k = 0; k < nobs_; ++k) g[r + k] += w[s_index(j, k)];
  }
  if (ntp_ > 0) terminal_.evaluate(w + x_index(J_), g + tp_row());
  for (int r = 0; r < npc_; ++r)
    g[pc_row() + r] =
        ocp_.parameter_constraints[r].coefficients.dot(Eigen::Map<const Eigen::VectorXd>(w + p_index(), np_));
  return true;
}

bool ShootingNlp::eval_jac_g(Index, const Number* w, bool, Index, Index nele, Index* iRow,
                             Index* jCol, Number* values) {
  const int nz = nx_ + nu_ + np_;
  if (values == nullptr) {
    Index e = 0;
    for (int j = 0; j < J_; ++j) {
      for (int i = 0; i < nx_; ++i) {
        const int row = j * nx_ + i;
        for (int c = 0; c < nx_ + nu_; ++c, ++e) {
          iRow[e] = row;
          jCol[e] = x_index(j) + c;
        }
        for (int k = 0; k < np_; ++k, ++e) {
          iRow[e] = row;
          jCol[e] = p_index() + k;
        }
        iRow[e] = row;
        jCol[e] = x_index(j + 1) + i;
        ++e;
      }
    }
    int r = J_ * nx_;
    for (int j = 0; j <= J_; ++j)
      for (int k = 0; k < nobs_; ++k, ++r) {
        for (int a = 0; a < obs_cols_; ++a, ++e) {
          iRow[e] = r;
          jCol[e] = x_index(j) + a;
        }
        iRow[e] = r;
        jCol[e] = s_index(j, k);
        ++e;
      }
    for (int r = 0; r < ntp_; ++r)
      for (int c = 0; c < nx_; ++c, ++e) {
        iRow[e] = tp_row() + r;
        jCol[e] = x_index(J_) + c;
      }
    for (int r = 0; r < npc_; ++r)
      for (int k = 0; k < np_; ++k, ++e) {
        iRow[e] = pc_row() + r;
        jCol[e] = p_index() + k;
      }
    return e == nele;
  }
  if (!update_jacobians(w)) return false;
  Index e = 0;
  for (int j = 0; j < J_; ++j) {
    const Eigen::MatrixXd& Jj = jac_[j];
    for (int i = 0; i < nx_; ++i) {
      for (int c = 0; c < nz; ++c) values[e++] = Jj(i, c);
      values[e++] = -1.0;
    }
  }
  if (nobs_ > 0) {
    Eigen::VectorXd h(nobs_);
    Eigen::MatrixXd G(nobs_, nx_);
    for (int j = 0; j <= J_; ++j) {
      obstacles_.evaluate(j, w + x_index(j), h.data(), &G);
      for (int k = 0; k < nobs_; ++k) {
        for (int a = 0; a < obs_cols_; ++a) values[e++] = G(k, a);
        values[e++] = 1.0;
      }
    }
  }
  if (ntp_ > 0) {
    Eigen::VectorXd c(ntp_);
    Eigen::MatrixXd C(ntp_, nx_);
    terminal_.evaluate(w + x_index(J_), c.data(), &C);
    for (int r = 0; r < ntp_; ++r)
      for (int k = 0; k < nx_; ++k) values[e++] = C(r, k);
  }
  for (int r = 0; r < npc_; ++r)
    for (int k = 0; k < np_; ++k) values[e++] = ocp_.parameter_constraints[r].coefficients[k];
  return e == nele;
}

bool ShootingNlp::eval_h(Index, const Number* w, bool, Number obj_factor, Index,
                         const Number* lambda, bool, Index nele, Index* iRow, Index* jCol,
                         Number* values) {
  const int nxu = nx_ + nu_;
  const int nz = nxu + np_;
  if (values == nullptr) {
    Index e = 0;
    for (int j = 0; j < J_; ++j) {
      for (int r = 0; r < nxu; ++r)
        for (int c = 0; c <= r; ++c, ++e) {
          iRow[e] = x_index(j) + r;
          jCol[e] = x_index(j) + c;
        }
      for (int a = 0; a < np_; ++a)
        for (int c = 0; c < nxu; ++c, ++e) {
          iRow[e] = p_index() + a;
          jCol[e] = x_index(j) + c;
        }
    }
    for (int a = 0; a < np_; ++a)
      for (int c = 0; c <= a; ++c, ++e) {
        iRow[e] = p_index() + a;
        jCol[e] = p_index() + c;
      }
    const int full = ntp_ > 0 || obstacles_.on_points() ? nx_ : 3;
    for (int r = 0; r < full; ++r)
      for (int c = 0; c <= r; ++c, ++e) {
        iRow[e] = x_index(J_) + r;
        jCol[e] = x_index(J_) + c;
      }
    for (int r = full; r < nx_; ++r, ++e) iRow[e] = jCol[e] = x_index(J_) + r;
    return e == nele;
  }
  if (!integrator_.supports_hessian()) return false;
  const auto& cost = ocp_.cost;
  const double* p = w + p_index();
  Eigen::MatrixXd pp = Eigen::MatrixXd::Zero(np_, np_);
  Index e = 0;
  for (int j = 0; j < J_; ++j) {
    if (!integrator_.evaluate_hessian(j, w + x_index(j), w + u_index(j), p, lambda + j * nx_,
                                      obj_factor, hess_)) {
      eval_failed_ = true;
      return false;
    }
    if (nobs_ > 0) obstacles_.add_hessian(j, w + x_index(j), lambda + J_ * nx_ + j * nobs_, 1.0, hess_);
    if (cost.control_sum_weights.size() == nu_)
      for (int i = 0; i < nu_; ++i) hess_(nx_ + i, nx_ + i) += 2.0 * obj_factor * cost.control_sum_weights[i];
    for (int r = 0; r < nxu; ++r)
      for (int c = 0; c <= r; ++c) values[e++] = hess_(r, c);
    for (int a = 0; a < np_; ++a)
      for (int c = 0; c < nxu; ++c) values[e++] = hess_(nxu + a, c);
    pp += hess_.bottomRightCorner(np_, np_);
  }
  for (int a = 0; a < np_; ++a)
    for (int c = 0; c <= a; ++c) values[e++] = pp(a, c);
  Eigen::MatrixXd HJ = Eigen::MatrixXd::Zero(nx_, nx_);
  if (nobs_ > 0) obstacles_.add_hessian(J_, w + x_index(J_), lambda + J_ * nx_ + J_ * nobs_, 1.0, HJ);
  if (cost.terminal_weights.size() == nx_) HJ.diagonal() += 2.0 * obj_factor * cost.terminal_weights;
  if (ntp_ > 0) terminal_.add_hessian(w + x_index(J_), lambda + tp_row(), 1.0, HJ);
  const int full = ntp_ > 0 || obstacles_.on_points() ? nx_ : 3;
  for (int r = 0; r < full; ++r)
    for (int c = 0; c <= r; ++c) values[e++] = HJ(r, c);
  for (int r = full; r < nx_; ++r) values[e++] = HJ(r, r);
  (void)nz;
  return e == nele;
}

void ShootingNlp::finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x,
                                    const Number* z_L, const Number* z_U, Index m, const Number*,
                                    const Number* lambda, Number obj_value,
                                    const Ipopt::IpoptData*, Ipopt::IpoptCalculatedQuantities*) {
  status_ = status;
  w_final_ = Eigen::Map<const Eigen::VectorXd>(x, n);
  zl_final_ = Eigen::Map<const Eigen::VectorXd>(z_L, n);
  zu_final_ = Eigen::Map<const Eigen::VectorXd>(z_U, n);
  lambda_final_ = Eigen::Map<const Eigen::VectorXd>(lambda, m);
  obj_final_ = obj_value;
}

bool ShootingNlp::intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number obj_value,
                                        Number inf_pr, Number inf_du, Number, Number, Number,
                                        Number, Number, Index, const Ipopt::IpoptData*,
                                        Ipopt::IpoptCalculatedQuantities*) {
  iterations_ = iter;
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  if (callbacks_.on_iteration) {
    IterationInfo info;
    info.iteration = iteration_offset_ + iter;
    info.objective = obj_value;
    info.primal_infeasibility = inf_pr;
    info.dual_infeasibility = inf_du;
    info.elapsed_s = elapsed;
    info.round = round_;
    if (!callbacks_.on_iteration(info)) {
      stop_reason_ = StopReason::kCanceled;
      return false;
    }
  }
  if (callbacks_.cancel != nullptr && callbacks_.cancel->load(std::memory_order_relaxed)) {
    stop_reason_ = StopReason::kCanceled;
    return false;
  }
  if (ocp_.solver.max_wall_time > 0.0 && elapsed >= ocp_.solver.max_wall_time) {
    stop_reason_ = StopReason::kTimeLimit;
    return false;
  }
  return true;
}

}  // namespace qtraj
