#pragma once
// An independent check of a solution, with an integrator that is not the solver's: every node's
// control is re-integrated from that node by ReferenceSimulator (ARKODE, Verner 8(5)6, tight
// tolerance) and must land on the next node; bounds, obstacles and boundary conditions are
// checked at the nodes.
#include <string>

#include "solver/ocp_problem.hpp"
#include "solver/solve.hpp"

namespace qtraj {

struct CheckReport {
  bool ok = false;                 // all integrations succeeded
  std::string message;
  // max_j ||x_ref(t_j+1) - x_j+1||_inf / max(1, ||x_j+1||_inf)
  double max_continuity_error = 0.0;
  int worst_interval = -1;
  double max_bound_violation = 0.0;     // states and controls at the nodes (>= 0)
  double max_boundary_violation = 0.0;  // initial and terminal constraints (>= 0)
  double min_obstacle_margin = kInf;    // min over nodes and obstacles of (p-c)^T A (p-c) - 1
};

CheckReport check_solution(const OcpProblem& problem, const Solution& solution,
                           double rtol = 1e-11, double atol = 1e-11);

}  // namespace qtraj
