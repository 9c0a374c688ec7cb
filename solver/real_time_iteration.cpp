#include "solver/real_time_iteration.hpp"

#include <algorithm>
#include <stdexcept>

#include "solver/model_registry.hpp"
#include "solver/sqp_solver.hpp"

namespace qtraj {
namespace {
using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
}  // namespace

RealTimeIteration::RealTimeIteration(const OcpProblem& problem, bool advanced_step)
    : problem_(problem), advanced_step_(advanced_step) {
  if (problem_.solver.method != NlpMethod::kSqp)
    throw std::invalid_argument("the real-time iteration split needs the sqp method");
  problem_.solver.max_iter = 1;
  integ_ = make_integrator(problem_);
  sqp_ = std::make_unique<SqpSolver>(problem_, *integ_);
}

RealTimeIteration::~RealTimeIteration() = default;

bool RealTimeIteration::prepare(const InitialGuess& guess, const Eigen::VectorXd& x0_predicted) {
  const auto t0 = Clock::now();
  discard();
  const int nx = integ_->nx();
  bool ok = x0_predicted.size() == nx && x0_predicted.allFinite();
  if (ok) {
    // Assignments of equal sizes: no allocation once the first update has run.
    problem_.guess = guess;
    problem_.initial_lower = x0_predicted;
    problem_.initial_upper = x0_predicted;
    problem_.solver.max_iter = 1;
    problem_.solver.max_wall_time = 0.0;
    ok = problem_errors(problem_).empty();  // what solve() would refuse is left to solve()
  }
  Solution failure;
  prepared_ = ok && sqp_->prepare(&failure);
  prepare_s_ = since(t0);
  return prepared_;
}

void RealTimeIteration::discard() { prepared_ = false; }

bool RealTimeIteration::prepare_step(const std::function<bool()>& interrupted) {
  if (!prepared_ || !advanced_step_) return false;
  const auto t0 = Clock::now();
  const bool held = sqp_->prepare_step(interrupted);
  prepare_s_ += since(t0);
  return held;
}

bool RealTimeIteration::last_feedback_by_sensitivity() const {
  return sqp_->last_feedback_step() == SqpSolver::FeedbackStep::kSensitivity;
}

bool RealTimeIteration::accepts(const Eigen::VectorXd& x0) const {
  if (!prepared_ || x0.size() != integ_->nx() || !x0.allFinite()) return false;
  for (Eigen::Index i = 0; i < x0.size(); ++i)  // solve()'s "initial state ... outside its bounds"
    if (std::max(x0[i], problem_.state_lower[i]) > std::min(x0[i], problem_.state_upper[i])) return false;
  return true;
}

Solution RealTimeIteration::feedback(const Eigen::VectorXd& x0, double time_budget_s,
                                     const SolveCallbacks& callbacks) {
  const auto start = Clock::now();
  Solution sol;
  if (!accepts(x0)) {
    sol.status = SolveStatus::kInternalError;
    sol.message = "real-time iteration: feedback without a preparation for this state";
    return sol;
  }
  // The problem as solve() would be given it for this update.
  problem_.initial_lower = x0;
  problem_.initial_upper = x0;
  problem_.guess.x.row(0) = x0.transpose();
  problem_.solver.max_wall_time = time_budget_s > 0.0 ? time_budget_s : 0.0;
  prepared_ = false;
  try {
    sol = sqp_->feedback(callbacks, start);
  } catch (const std::exception& e) {  // as solve() answers an exception of the method
    sol = Solution{};
    sol.status = SolveStatus::kInternalError;
    sol.message = e.what();
  }
  sol.solve_time_s = since(start);
  return path_safety_stage(problem_, callbacks, start, std::move(sol));
}

}  // namespace qtraj
