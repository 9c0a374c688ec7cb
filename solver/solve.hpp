#pragma once
// solve(): OcpProblem -> Solution, through the multiple-shooting NLP and Ipopt.
#include <atomic>
#include <functional>
#include <string>

#include <Eigen/Core>

#include "solver/ocp_problem.hpp"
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
  // Multipliers of the last NLP solve (for warm starts).
  Eigen::VectorXd lambda, z_lower, z_upper;
};

Solution solve(const OcpProblem& problem, const SolveCallbacks& callbacks = {});

}  // namespace qtraj
