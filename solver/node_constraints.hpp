#pragma once
// Constraints that live at single nodes, beside the bounds, shared by the Ipopt adapter, the SQP
// and the checks:
//   obstacles           h_k(x_j) = (p - c_k(t_j))^T A_k (p - c_k(t_j)) - 1 >= margin_jk, p the
//                       vehicle position or a model point (every node; the margins are raised
//                       where the path dips between nodes, see PathSafetyOptions)
//   terminal points     pos_i(x_J) - target_i = 0          (3 rows each, nonlinear in x_J)
//   parameter rows      lower <= a^T p_free <= upper        (linear)
// See TerminalPointConstraint and ParameterConstraint in solver/ocp_problem.hpp.
#include <algorithm>
#include <memory>

#include <Eigen/Core>

#include "solver/model_registry.hpp"
#include "solver/ocp_problem.hpp"

namespace qtraj {

class Obstacles {
 public:
  // Throws std::invalid_argument when an obstacle names a point and the model has none.
  explicit Obstacles(const OcpProblem& ocp);
  int size() const { return static_cast<int>(ocp_.obstacles.size()); }
  // Some obstacle acts on a model point: its gradient spans all of x, not just x[0..2].
  bool on_points() const { return on_points_; }
  // h (size()) at node j's state x, h_k = (p - c_k(t_j))^T A_k (p - c_k(t_j)) - 1 - margin_jk
  // (OcpProblem::obstacle_margins), and grad = dh/dx when grad is not null (sized by the caller,
  // size() x nx). Moving centres are taken at t_j = j T / J (T fixed: check_problem refuses
  // moving obstacles with a free horizon).
  void evaluate(int j, const double* x, double* h, Eigen::MatrixXd* grad = nullptr) const;
  // H += scale * sum_k mult[k] d2 h_k / dx2 at node j (nx x nx; only the top-left 3 x 3 block
  // without point obstacles).
  void add_hessian(int j, const double* x, const double* mult, double scale,
                   Eigen::Ref<Eigen::MatrixXd> H) const;
  // The centre of obstacle k at node j.
  Eigen::Vector3d center(int j, int k) const;

 private:
  const OcpProblem& ocp_;
  std::shared_ptr<const ModelInfo> model_;
  int nx_ = 0;
  bool on_points_ = false;
};

class TerminalPoints {
 public:
  // Throws std::invalid_argument when the problem has terminal points and the model has no point
  // derivatives.
  explicit TerminalPoints(const OcpProblem& ocp);
  int rows() const { return 3 * static_cast<int>(ocp_.terminal_points.size()); }
  int nx() const { return nx_; }
  // c = pos(x_J) - target (rows()), and C = dc/dx_J (rows() x nx) when C is not null.
  void evaluate(const double* xJ, double* c, Eigen::MatrixXd* C = nullptr) const;
  // H += scale * sum_r mult[r] d2 c_r / dx_J^2 (nx x nx).
  void add_hessian(const double* xJ, const double* mult, double scale,
                   Eigen::Ref<Eigen::MatrixXd> H) const;

 private:
  const OcpProblem& ocp_;
  std::shared_ptr<const ModelInfo> model_;
  int nx_ = 0;
};

// max(0, lower - a^T p, a^T p - upper) of every parameter row, summed (l1) or its max (inf).
inline void parameter_violation(const OcpProblem& ocp, const double* p_free, double* l1,
                                double* linf) {
  *l1 = 0.0;
  *linf = 0.0;
  const int np = static_cast<int>(ocp.free_parameters.size());
  for (const auto& c : ocp.parameter_constraints) {
    double v = 0.0;
    for (int k = 0; k < np; ++k) v += c.coefficients[k] * p_free[k];
    const double e = std::max({0.0, c.lower - v, v - c.upper});
    *l1 += e;
    *linf = std::max(*linf, e);
  }
}

}  // namespace qtraj
