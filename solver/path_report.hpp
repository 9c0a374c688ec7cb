#pragma once
// PathReport: the independent check of the path between the nodes (solver/trajectory_check.hpp,
// scan_path), carried by every Solution that solve() returns.
#include <string>
#include <vector>

#include <Eigen/Core>

#include "solver/ocp_problem.hpp"

namespace qtraj {

// What the independent re-integration says of the path between the nodes: every interval is
// re-integrated from its node with its control by ReferenceSimulator and sampled at least at
// `rate` Hz (the interval split into equal steps of at most 1 / rate, both ends included, the end
// being the re-integrated state, not the next node). Margins in metres: (sqrt(q) - 1) r_min with
// q = (p - c(t))^T A (p - c(t)) and r_min the smallest semi-axis, a lower bound on the distance to
// the ellipsoid (exact for spheres); negative inside.
struct ObstaclePathFigures {
  double min_margin_nodes_m = kInf;   // over the nodes
  double min_margin_dense_m = kInf;   // over the dense samples
  double worst_time_s = 0.0;          // where the dense minimum is
};

// The tolerance (rtol = atol) of the path check's re-integration for a task that promises a
// continuity defect of at most `accuracy`: three orders of magnitude below the promise, and never
// looser than 1e-9, so that the defects it reports (1e-9 .. 1e-7 on gentle flights) keep their
// leading digits; never tighter than 1e-12 (rounding). At the default accuracy 1e-4 this is 1e-9:
// about half the Verner 8 steps of the 1e-11 it was, the largest part of a small task's solve.
inline double path_check_tolerance(double accuracy) {
  const double t = 1e-3 * accuracy;
  return t > 1e-9 ? 1e-9 : (t < 1e-12 || !(t == t) ? 1e-12 : t);
}

struct PathReport {
  bool ok = false;                    // all integrations succeeded
  std::string message;
  double rate = 1000.0;               // Hz
  double rtol = 0.0;                  // the re-integration's tolerance (path_check_tolerance)
  // max_j |x_ref(t_j+1) - x_j+1|_inf / max(1, |x_j+1|_inf), and per interval (J)
  double max_continuity_defect = 0.0;
  std::vector<double> interval_defect;
  std::vector<ObstaclePathFigures> obstacles;  // one per OcpProblem::obstacles entry
  // Per interval and obstacle (J x K): the smallest q - 1 over the interval's samples; per node
  // and obstacle ((J+1) x K): q - 1 at the node.
  Eigen::MatrixXd interval_min_h;
  Eigen::MatrixXd node_h;
  double min_margin_nodes_m = kInf;   // over all obstacles
  double min_margin_dense_m = kInf;
  int refinement_rounds = 0;          // set by solve(): re-solves the refinement made
  double accuracy = 0.0;              // the accuracy the task asked for (PathSafetyOptions)
  bool safe = false;                  // ok, dense margins >= -tolerance, defect <= accuracy
};

}  // namespace qtraj
