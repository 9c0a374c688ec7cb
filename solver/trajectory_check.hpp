#pragma once
// An independent check of a solution, with an integrator that is not the solver's: every node's
// control is re-integrated from that node by ReferenceSimulator (ARKODE, Verner 8(5)6, tight
// tolerance) and must land on the next node; bounds, obstacles and boundary conditions are
// checked at the nodes; terminal points also at the end state of the re-integrated last interval.
#include <string>
#include <vector>

#include <Eigen/Core>

#include "solver/ocp_problem.hpp"
#include "solver/path_report.hpp"
#include "solver/solve.hpp"

namespace qtraj {

struct CheckReport {
  bool ok = false;                 // all integrations succeeded
  std::string message;
  // max_j ||x_ref(t_j+1) - x_j+1||_inf / max(1, ||x_j+1||_inf)
  double max_continuity_error = 0.0;
  int worst_interval = -1;
  double max_bound_violation = 0.0;     // states and controls at the nodes (>= 0)
  // Initial and terminal constraints at the nodes, terminal points at x_J (distance to the
  // target) and parameter constraints (>= 0).
  double max_boundary_violation = 0.0;
  // Distance of each terminal point to its target at the end of the re-integrated last interval
  // (so it includes the solver's integration error), m.
  double max_terminal_point_error = 0.0;
  double min_obstacle_margin = kInf;    // min over nodes and obstacles of (p-c)^T A (p-c) - 1
};

PathReport scan_path(const OcpProblem& problem, const Solution& solution, double rate = 1000.0);

CheckReport check_solution(const OcpProblem& problem, const Solution& solution,
                           double rtol = 1e-11, double atol = 1e-11);

}  // namespace qtraj
