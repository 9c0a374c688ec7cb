#pragma once
// solve(): OcpProblem -> Solution, through the multiple-shooting NLP (Ipopt or the SQP), then the
// path-safety refinement (PathSafetyOptions): the result is re-integrated by the reference
// integrator, obstacle margins at the nodes are raised where the path dips between them and the
// RK4 steps refined where the re-integration defect exceeds the task's accuracy, and the NLP is
// solved again warm-started, until the independent check passes. A converged solution that still
// fails it is returned as UNSAFE_PATH.
#include <atomic>
#include <chrono>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "solver/ocp_problem.hpp"
#include "solver/path_report.hpp"
#include "solver/status.hpp"

namespace qtraj {

struct IterationInfo {
  int iteration = 0;
  double objective = 0.0;
  double primal_infeasibility = 0.0;  // max constraint violation of the current iterate
  double dual_infeasibility = 0.0;
  double elapsed_s = 0.0;             // wall time since the solve started
  int round = 0;                      // obstacle-relaxation round (0 when not relaxing)
};

struct SolveCallbacks {
  // Called once per NLP iteration; return false to stop (status CANCELED).
  std::function<bool(const IterationInfo&)> on_iteration;
  // Polled once per iteration; when it becomes true the solve stops with CANCELED.
  const std::atomic<bool>* cancel = nullptr;
};

struct Solution {
  SolveStatus status = SolveStatus::kInternalError;
  std::string message;
  int iterations = 0;                 // NLP iterations, all relaxation rounds together
  double solve_time_s = 0.0;          // wall time
  double objective = 0.0;
  double constraint_violation = 0.0;  // max |continuity|, obstacle and bound violation
  double max_obstacle_slack = 0.0;    // 0 unless relaxation was used and did not vanish
  Eigen::MatrixXd x;                  // (J+1) x nx
  Eigen::MatrixXd u;                  // J x nu
  Eigen::VectorXd free_parameters;    // values of OcpProblem::free_parameters
  Eigen::VectorXd model_parameters;   // full model parameters with the free values substituted
  double horizon = 0.0;               // T
  // Feedback gains, J matrices nu x nx: u(t) = u_j + K_j (x(t_j) - x_j) on interval j (the
  // state part of the QP's augmented state only). From the last QP's barrier-modified Riccati
  // recursion (RiccatiIpm::feedback_gains: terminal equalities kept; a control at its bound has
  // a gain near zero, meaningful only locally). The SQP returns those of its last QP; an Ipopt
  // solution gets those of the Gauss-Newton QP at the solution. Empty when the solve failed.
  std::vector<Eigen::MatrixXd> feedback_K;
  // Multipliers of the last NLP solve (for warm starts).
  Eigen::VectorXd lambda, z_lower, z_upper;
  // The independent check of the path between the nodes (dense margins, continuity defect),
  // made by solve() when path safety is enabled and the NLP converged; path.ok false otherwise.
  PathReport path;
  // The RK4 substeps per interval and the node margins the refinement ended with (empty when
  // it changed nothing).
  std::vector<int> interval_substeps;
  Eigen::MatrixXd obstacle_margins;
};

Solution solve(const OcpProblem& problem, const SolveCallbacks& callbacks = {});

// The two stages of solve(), for a caller that runs the NLP method itself (the real-time
// iteration of solver/real_time_iteration.hpp): the checks made before any solve ("" when the
// problem is valid, else the INVALID_REQUEST message), and everything after the NLP method: the
// path-safety check and refinement of `sol` (a solution of `problem` found from `start`).
std::string problem_errors(const OcpProblem& problem);
// The coarse-grid continuation of SolverOptions::coarse_intervals (used by solve(); exposed for
// the tests). coarse_grid_problem: `fine` on `coarse_intervals` intervals (a divisor of its
// intervals), each coarse interval with the summed RK4 substeps of the fine ones it spans (the
// same step length), the guess, node margins and discrete control weights carried over.
// fine_grid_start: a coarse solution on the fine grid: each coarse control on its fine
// intervals, the fine nodes between two coarse nodes integrated from the left one with the fine
// integrator (the same RK4 steps as the coarse interval's), multipliers interpolated (costates
// linearly, control bound multipliers divided by the ratio, node constraint multipliers at the
// shared nodes). Empty x when an integration fails.
OcpProblem coarse_grid_problem(const OcpProblem& fine, int coarse_intervals);
Solution fine_grid_start(const OcpProblem& fine, const Solution& coarse_solution);

Solution path_safety_stage(const OcpProblem& problem, const SolveCallbacks& callbacks,
                           std::chrono::steady_clock::time_point start, Solution sol);

}  // namespace qtraj
