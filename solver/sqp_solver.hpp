#pragma once
// SqpSolver: sequential quadratic programming on the multiple-shooting NLP, each QP solved by the
// Riccati-structured interior-point method (solver/riccati_qp.hpp), as acados does with HPIPM.
//
// QP at the iterate w, stage j (free parameters p carried as constant extra states):
//   dx~_{j+1} = [dF/dx dF/dp; 0 I] dx~_j + [dF/du; 0] du_j + [F_j - x_{j+1}; 0]
//   bounds of the NLP shifted by the iterate; obstacles linearised at the nodes; terminal points
//   linearised at x_J (general terminal equalities of the QP); parameter rows (linear) as general
//   rows of stage 0, where the free parameters enter the augmented state.
// Hessian: Gauss-Newton (the running cost as squared residuals, 2 h J_r^T J_r at each node:
// quadratic weights, time windows and point tracking, free parameters included, from
// ShootingIntegrator::running_cost_gauss_newton; plus the node terms' weights), damped BFGS on
// each interval's block started from the Gauss-Newton blocks (ACADO's choice, as in the paper),
// or the exact Hessian of the Lagrangian (RK4 only), made positive definite block by block.
// Globalisation: backtracking on the l1 merit function f + mu (|c|_1 + |obstacle violation|_1).
// Convergence: feasible (constr_viol_tol) and either a negligible step or the KKT conditions at
// the iterate with the QP's multipliers (stationarity |H dw|_inf <= tol max(1, |grad f|_inf),
// complementarity |lam dw| <= tol max(1, |f|)). The second test matters for Gauss-Newton with
// small control weights: the Hessian is nearly flat along the controls, so the QP step stays long
// (and the line search cuts it) at the optimum; the cold MPC open of
// tests/dds/tasks/mpc_quadrotor.json never met the step test within 100 iterations.
// Real-time iteration (MPC): max_iter = 1 from a shifted previous solution.
// Diagnostics: QTRAJ_SQP_TRACE=1 in the environment prints one line per iteration to stderr
// (step length, merit weight, objective and violation before and after, QP iterations).
#include <chrono>
#include <cstdlib>
#include <functional>
#include <memory>
#include <utility>
#include <vector>

#include "solver/node_constraints.hpp"
#include "solver/objective_terms.hpp"
#include "solver/ocp_problem.hpp"
#include "solver/riccati_qp.hpp"
#include "solver/shooting_integrator.hpp"
#include "solver/solve.hpp"

namespace qtraj {

class SqpSolver {
 public:
  SqpSolver(const OcpProblem& problem, ShootingIntegrator& integrator);
  // Runs up to problem.solver.max_iter SQP iterations from the problem's guess.
  Solution solve(const SolveCallbacks& callbacks, std::chrono::steady_clock::time_point start);
  // The real-time iteration split into acados' two phases (MPC, max_iter = 1; both together
  // give what solve() gives when the initial bounds did not change in between):
  // prepare() does all of the first iteration that does not depend on the initial state: the
  // start point from the problem's guess (its x_0 clamped to the initial bounds of now: the
  // predicted state), the integration with its Jacobians, the objective's derivatives and the QP
  // (Hessian blocks, dynamics, bounds). False (with `failure` filled) where solve() would stop at
  // the start. feedback() takes the problem's initial bounds as they are then (the measured state;
  // only they may have changed) into the prepared QP's x_0 rows, solves the QP, takes the step
  // and returns as solve() does; a prepared x_0 that is not the measured one never counts as
  // converged without the step. Each preparation serves one feedback.
  bool prepare(Solution* failure);
  // The advanced step (acados' AS-RTI, Zavala and Biegler's advanced-step NMPC in spirit), after
  // prepare(): the prepared QP solved at the predicted x_0, its factorisation's tail gains kept;
  // feedback() then moves that solution to the measured x_0 along its sensitivity (one forward
  // recursion dx_{j+1} = (A_j + B_j K_j) dx_j, no QP solve), which is the QP's solution at the
  // measured x_0 as long as no inactive bound or row becomes active. It is checked against every
  // row of the QP (bounds, general rows, terminal equalities); where one would be left, the QP is
  // solved at the measured x_0 as without the advanced step. Only with a fixed x_0 and no free
  // parameters. `interrupted` (optional) is asked between the QP's iterations: true leaves the QP
  // to the feedback. Returns whether the step is held.
  bool prepare_step(const std::function<bool()>& interrupted = {});
  Solution feedback(const SolveCallbacks& callbacks, std::chrono::steady_clock::time_point start);
  // How the last feedback() found its step.
  enum class FeedbackStep { kNone, kQp, kSensitivity };
  FeedbackStep last_feedback_step() const { return last_feedback_; }
  // Feedback gains for a solution found by another method (Ipopt): one Gauss-Newton QP at the
  // solution, solved by the Riccati interior-point method, its gains (Solution::feedback_K).
  // Returns false (gains left empty) if the evaluation or the QP fails.
  bool feedback_gains_at(Solution& sol);

 private:
  // solve() = start_point() (false: `failure` filled), then iterate() (prepared: the first QP
  // was built by prepare() and its x_0 rows set by feedback()).
  bool start_point(Solution* failure);
  Solution iterate(const SolveCallbacks& callbacks, std::chrono::steady_clock::time_point start, bool prepared);
  void clamp_initial_state(Eigen::VectorXd& w) const;  // x_0 into the initial and state bounds
  bool evaluate(const Eigen::VectorXd& w, bool derivatives, double* f, double* violation);
  double merit(double f, double mu) const;
  void update_damping(double alpha);  // Levenberg-Marquardt: lm_ after a step of length alpha
  void build_qp(const Eigen::VectorXd& w, HessianApproximation mode);
  void bfgs_update(int j, const Eigen::VectorXd& s, const Eigen::VectorXd& y);
  bool hessian_blocks(const Eigen::VectorXd& w);
  void store_gains(Solution& sol) const;
  // KKT residuals of the current iterate with the last QP's multipliers (|H dw|_inf and
  // max |lam dw| over bounds and rows), from the QP's own stationarity and complementarity.
  void kkt_residuals(double* stationarity, double* complementarity) const;

  const OcpProblem& ocp_;
  ShootingIntegrator& integ_;
  Obstacles obstacles_;
  TerminalPoints terminal_;
  int nx_, nu_, np_, J_, nobs_, nxt_;
  int ntp_ = 0;                             // terminal point rows
  int hessian_failed_ = -1;                 // build_qp: first interval whose exact Hessian is not finite
  std::vector<std::pair<int, double>> prow_;  // parameter rows of stage 0: (constraint, +1 lower / -1 upper)
  int x_index(int j) const { return j * (nx_ + nu_); }
  int u_index(int j) const { return j * (nx_ + nu_) + nx_; }
  int p_index() const { return (J_ + 1) * nx_ + J_ * nu_; }
  int n_;

  // Evaluations at the current point.
  Eigen::MatrixXd fnext_;                 // nx x J
  Eigen::VectorXd l_;                     // J
  std::vector<Eigen::MatrixXd> jac_;      // J x (nx + 1, nz)
  Eigen::VectorXd grad_;                  // n (objective gradient)
  Eigen::VectorXd obs_h_;                 // (J + 1) * nobs
  int elastic_qps_ = 0;                   // QPs solved in elastic mode (obstacle rows relaxed)
  // Levenberg-Marquardt damping of the Gauss-Newton Hessian (sqp-gn only): lm_ on the diagonal
  // of the state and control blocks, raised on a cut step and lowered on a full one; its floor
  // kLmFloor lm_scale_, lm_scale_ the largest diagonal entry of the Gauss-Newton control blocks R
  // at the last QP (0: no damping). Reset per solve (start_point), so RTI's prepare/feedback and
  // solve() build the same first QP (undamped).
  static constexpr double kLmFloor = 0.5, kLmFactor = 4.0;
  double lm_ = 0.0, lm_scale_ = 0.0;
  std::vector<Eigen::MatrixXd> obs_G_;    // J + 1: obstacle gradients dh/dx (nobs x nx)
  Eigen::VectorXd tp_c_;                  // terminal point residuals
  Eigen::MatrixXd tp_C_;                  // and their Jacobian in x_J
  double cont_l1_ = 0.0, obs_l1_ = 0.0, tp_l1_ = 0.0, pc_l1_ = 0.0;

  OcpQp qp_;
  std::unique_ptr<RiccatiIpm> ipm_;
  OcpQpSolution qps_;
  std::vector<Eigen::VectorXd> pi_;       // multipliers of the continuity constraints
  Eigen::VectorXd lam_obs_;
  Eigen::VectorXd nu_tp_;                 // multipliers of the terminal points
  Eigen::MatrixXd hess_;
  std::vector<Eigen::MatrixXd> bfgs_;    // J blocks over [x_j, u_j, p], interval part only
  std::vector<Eigen::VectorXd> gl_old_;  // interval gradients of the Lagrangian before a step
  bool bfgs_scaled_ = false;

  // The iterate between start_point() and iterate(), its objective and violation; step scratch.
  Eigen::VectorXd w_, dw_, wt_;
  double f_ = 0.0, viol_ = 0.0;
  bool prepared_ = false;
  double initial_gap_ = 0.0;  // feedback(): max distance of the prepared x_0 to the initial bounds
  // The advanced step: prepare() solved the QP (qps_ at the predicted x_0) and kept its gains.
  bool advanced_ = false;
  bool step_given_ = false;  // iterate(): qps_ already holds the first QP's solution
  FeedbackStep last_feedback_ = FeedbackStep::kNone;
  std::vector<Eigen::MatrixXd> adv_K_;  // the prepared QP's tail gains (nu x nx per stage)
  Eigen::VectorXd adv_d_, adv_dn_, adv_du_;  // scratch of the sensitivity step
  // qps_ moved along the prepared gains to x_0 rows qp_.xl[0]; false (qps_ unusable) where the
  // moved solution leaves a row of the QP by more than rounding.
  bool sensitivity_step();
  mutable Eigen::VectorXd kkt_rp_, kkt_rx_, kkt_ru_, kkt_gx_;  // kkt_residuals' scratch
};

}  // namespace qtraj
