#pragma once
// RealTimeIteration: the SQP real-time iteration of an MPC session split into acados' two phases,
// with the integrator and the SQP (QP memory, Riccati solver) kept from one update to the next.
//
//   prepare(guess, x0_predicted)   between two updates: the start point (the shifted plan with
//                                  x_0 the predicted state), integration and Jacobians, objective
//                                  derivatives, the QP (Hessian blocks, dynamics, bounds); the
//                                  checks of solve() on that problem.
//   feedback(x0_measured, ...)     when the measured state arrives: x0 into the prepared QP's
//                                  initial-state rows (the difference to the prediction enters
//                                  only their right-hand side), the QP's solution there, the full
//                                  step, the path-safety stage of solve(), the Solution as
//                                  solve() gives it.
//
// The QP's solution in the feedback (advanced step, the default): prepare() solves the QP at the
// predicted x_0 too, and feedback() moves that solution to the measured x_0 along the
// factorisation's tail gains, one forward recursion instead of 5-9 interior-point iterations. The
// QP's solution is affine in x_0 while its active set holds, so this is the QP's solution at the
// measured x_0 to the interior-point tolerance; where the moved solution would leave a bound, a
// general row (obstacle) or a terminal equality, the QP is solved at the measured x_0 instead.
// (What it cannot see: a bound active at the prediction whose multiplier would vanish at the
// measured x_0 stays active, a feasible, slightly conservative step.)
// When the measured state equals the predicted one, prepare + feedback is solve() with
// max_iter = 1 from the same guess. Only the SQP method with one iteration per update is
// split; anything else (and a state that solve()'s checks would refuse, accepts() false) goes
// through solve() as before.
#include <chrono>
#include <functional>
#include <memory>

#include <Eigen/Core>

#include "solver/ocp_problem.hpp"
#include "solver/solve.hpp"

namespace qtraj {

class ShootingIntegrator;
class SqpSolver;

class RealTimeIteration {
 public:
  // Copies `problem` (method sqp); its guess, initial bounds and time budget are replaced at each
  // prepare() and feedback(), the rest is the session's. Throws std::invalid_argument as
  // make_integrator() does, and for a problem whose method is not the SQP.
  // advanced_step: prepare() also solves the QP at the predicted state and feedback() moves
  // its solution to the measured one along the QP's sensitivity, solving the QP only where that
  // would leave one of its rows (SqpSolver::prepare); false: the QP is always solved in feedback.
  explicit RealTimeIteration(const OcpProblem& problem, bool advanced_step = true);
  ~RealTimeIteration();
  RealTimeIteration(const RealTimeIteration&) = delete;
  RealTimeIteration& operator=(const RealTimeIteration&) = delete;

  // The preparation phase at `guess` (sizes as the problem's) with x_0 = x0_predicted. False when
  // nothing could be prepared (solve()'s checks fail there, or the integration does): the next
  // update then goes through solve(). Replaces any earlier preparation.
  bool prepare(const InitialGuess& guess, const Eigen::VectorXd& x0_predicted);
  // The advanced step of the held preparation (SqpSolver::prepare_step): its QP solved at the
  // predicted state. `interrupted` (optional) is asked between the QP's iterations; true leaves
  // the QP to feedback(). False without a preparation, with advanced_step off, or when the QP was
  // not solved; true when the step is held (a second call does nothing).
  bool prepare_step(const std::function<bool()>& interrupted = {});
  bool advanced_step() const { return advanced_step_; }
  bool prepared() const { return prepared_; }
  void discard();  // drop the preparation (the next update was not the one prepared for)

  // Whether feedback(x0) answers as solve() would: a preparation is held and x0 passes solve()'s
  // checks of an initial state (size, finite, inside the state bounds).
  bool accepts(const Eigen::VectorXd& x0) const;
  // The feedback phase (accepts(x0) must hold): x_0 fixed to x0, time budget (s, 0: none),
  // callbacks as for solve(). Consumes the preparation.
  Solution feedback(const Eigen::VectorXd& x0, double time_budget_s, const SolveCallbacks& callbacks);

  const OcpProblem& problem() const { return problem_; }
  double preparation_time_s() const { return prepare_s_; }  // of the last prepare()
  // Whether the last feedback() took its step along the prepared QP's sensitivity (no QP solve).
  bool last_feedback_by_sensitivity() const;

 private:
  OcpProblem problem_;
  std::unique_ptr<ShootingIntegrator> integ_;
  std::unique_ptr<SqpSolver> sqp_;
  bool advanced_step_ = true;
  bool prepared_ = false;
  double prepare_s_ = 0.0;
};

}  // namespace qtraj
