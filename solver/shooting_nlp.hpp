#pragma once
// ShootingNlp: the direct multiple-shooting NLP as an Ipopt TNLP.
//
// Decision vector w (C order, n entries):
//   [x_0, u_0, x_1, u_1, ..., x_{J-1}, u_{J-1}, x_J, p_free, s]
//   x_j: nx states at node j; u_j: nu controls on [t_j, t_j+1); p_free: free parameters
//   (T, event times, ...); s: one l1 slack per (node, obstacle) when obstacles are relaxed.
// Constraints g (m entries):
//   [F(x_j, u_j, p) - x_{j+1}]  j = 0..J-1  (continuity, nx each, = 0)
//   [(p_j - c_k)^T A_k (p_j - c_k) - 1 + s_jk]  j = 0..J, k obstacles (>= 0), p_j the vehicle
//                                                position (x_j[0..2]) or a model point
//   [pos_i(x_J) - target_i]                      terminal points (3 each, = 0)
//   [a_r^T p_free]                               parameter rows (in [lower_r, upper_r])
// Initial, terminal, path state bounds and control bounds are bounds on w, not constraints.
// Objective: sum_j l_j + sum_j u_j^T C u_j + terminal + time weight * T + penalty * sum(s).
// The Hessian's lower triangle is stored by interval blocks over [x_j, u_j, p_free] plus a block
// for x_J (its lower triangle when there are terminal points or point obstacles, else the
// obstacle block and the diagonal): no duplicate entries.
#include <chrono>
#include <vector>

#include <IpTNLP.hpp>

#include "solver/node_constraints.hpp"
#include "solver/objective_terms.hpp"
#include "solver/ocp_problem.hpp"
#include "solver/shooting_integrator.hpp"
#include "solver/solve.hpp"

namespace qtraj {

class ShootingNlp final : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  enum class StopReason { kNone, kCanceled, kTimeLimit };

  // `relax`: obstacle slacks are variables (>= 0) with `penalty` on their sum; otherwise fixed at 0.
  ShootingNlp(const OcpProblem& ocp, ShootingIntegrator& integrator, bool relax, double penalty,
              const SolveCallbacks& callbacks, std::chrono::steady_clock::time_point start,
              int round, int iteration_offset);

  // Layout.
  int x_index(int j) const { return j * (nx_ + nu_); }
  int u_index(int j) const { return j * (nx_ + nu_) + nx_; }
  int p_index() const { return (J_ + 1) * nx_ + J_ * nu_; }
  int s_index(int j, int k) const { return p_index() + np_ + j * nobs_ + k; }
  ShootingLayout layout() const { return {nx_, nu_, np_, J_}; }
  int num_variables() const { return n_; }
  int num_constraints() const { return m_; }

  // Starting point: the problem's guess, or `w0` when set (same layout, e.g. a previous round).
  void set_start(const Eigen::VectorXd& w, const Eigen::VectorXd& lambda,
                 const Eigen::VectorXd& z_lower, const Eigen::VectorXd& z_upper);

  // Results (valid after finalize_solution).
  const Eigen::VectorXd& w() const { return w_final_; }
  const Eigen::VectorXd& lambda() const { return lambda_final_; }
  const Eigen::VectorXd& z_lower() const { return zl_final_; }
  const Eigen::VectorXd& z_upper() const { return zu_final_; }
  double objective() const { return obj_final_; }
  Ipopt::SolverReturn solver_return() const { return status_; }
  StopReason stop_reason() const { return stop_reason_; }
  int iterations() const { return iterations_; }
  bool evaluation_failed() const { return eval_failed_; }

  // Packs the problem's guess into w.
  Eigen::VectorXd guess_vector() const;

  // TNLP interface.
  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag,
                    IndexStyleEnum& index_style) override;
  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l,
                       Number* g_u) override;
  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_L, Number* z_U,
                          Index m, bool init_lambda, Number* lambda) override;
  bool eval_f(Index n, const Number* x, bool new_x, Number& obj_value) override;
  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* grad_f) override;
  bool eval_g(Index n, const Number* x, bool new_x, Index m, Number* g) override;
  bool eval_jac_g(Index n, const Number* x, bool new_x, Index m, Index nele_jac, Index* iRow,
                  Index* jCol, Number* values) override;
  bool eval_h(Index n, const Number* x, bool new_x, Number obj_factor, Index m,
              const Number* lambda, bool new_lambda, Index nele_hess, Index* iRow, Index* jCol,
              Number* values) override;
  void finalize_solution(Ipopt::SolverReturn status, Index n, const Number* x, const Number* z_L,
                         const Number* z_U, Index m, const Number* g, const Number* lambda,
                         Number obj_value, const Ipopt::IpoptData* ip_data,
                         Ipopt::IpoptCalculatedQuantities* ip_cq) override;
  bool intermediate_callback(Ipopt::AlgorithmMode mode, Index iter, Number obj_value,
                             Number inf_pr, Number inf_du, Number mu, Number d_norm,
                             Number regularization_size, Number alpha_du, Number alpha_pr,
                             Index ls_trials, const Ipopt::IpoptData* ip_data,
                             Ipopt::IpoptCalculatedQuantities* ip_cq) override;

 private:
  bool update_values(const Number* w);     // interval values at w (cached)
  bool update_jacobians(const Number* w);  // interval Jacobians at w (cached)
  double horizon(const Number* w) const;

  const OcpProblem& ocp_;
  ShootingIntegrator& integrator_;
  const SolveCallbacks& callbacks_;
  std::chrono::steady_clock::time_point start_;
  bool relax_;
  double penalty_;
  int round_;
  int iteration_offset_;

  Obstacles obstacles_;
  TerminalPoints terminal_;
  int obs_cols_ = 3;  // Jacobian entries of an obstacle row besides its slack: 3, or nx (points)
  int nx_, nu_, np_, J_, nobs_, nslack_, n_, m_;
  int ntp_ = 0, npc_ = 0;  // terminal point rows, parameter rows
  int tp_row() const { return J_ * nx_ + (J_ + 1) * nobs_; }
  int pc_row() const { return tp_row() + ntp_; }
  int horizon_index_;  // index in p_free of T, or -1
  Index nnz_jac_ = 0, nnz_h_ = 0;

  // Scratch, sized once.
  Eigen::MatrixXd f_next_;                 // nx x J: F(x_j, u_j, p)
  Eigen::VectorXd l_;                      // J: interval costs
  std::vector<Eigen::MatrixXd> jac_;       // J blocks of (nx + 1) x nz
  Eigen::MatrixXd hess_;                   // nz x nz
  std::vector<double> w_values_, w_jac_;   // the points the caches hold
  bool values_valid_ = false, jac_valid_ = false;
  bool eval_failed_ = false;

  Eigen::VectorXd w_start_, lambda_start_, zl_start_, zu_start_;
  Eigen::VectorXd w_final_, lambda_final_, zl_final_, zu_final_;
  double obj_final_ = 0.0;
  Ipopt::SolverReturn status_ = Ipopt::INTERNAL_ERROR;
  StopReason stop_reason_ = StopReason::kNone;
  int iterations_ = 0;
};

}  // namespace qtraj
