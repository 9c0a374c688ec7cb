#pragma once
// The layout of the multiple-shooting decision vector and the objective terms that live at the
// nodes rather than inside the intervals (shared by the Ipopt adapter and the SQP):
//   w = [x_0, u_0, x_1, u_1, ..., x_{J-1}, u_{J-1}, x_J, p_free, (slacks)]
#include <Eigen/Core>

#include "solver/ocp_problem.hpp"

namespace qtraj {

struct ShootingLayout {
  int nx = 0, nu = 0, np = 0, J = 0;
  int x_index(int j) const { return j * (nx + nu); }
  int u_index(int j) const { return j * (nx + nu) + nx; }
  int p_index() const { return (J + 1) * nx + J * nu; }
};

// sum_j u_j^T C u_j + sum_i W_i (x_J,i - r_i)^2 + time_weight * T at w; adds its gradient to
// `grad` (size >= p_index() + np) when grad is not null.
inline double node_objective(const OcpProblem& ocp, const ShootingLayout& L, const double* w,
                             double* grad) {
  const auto& c = ocp.cost;
  double f = 0.0;
  if (c.control_sum_weights.size() == L.nu) {
    for (int j = 0; j < L.J; ++j)
      for (int i = 0; i < L.nu; ++i) {
        const double u = w[L.u_index(j) + i];
        f += c.control_sum_weights[i] * u * u;
        if (grad) grad[L.u_index(j) + i] += 2.0 * c.control_sum_weights[i] * u;
      }
  }
  if (c.terminal_weights.size() == L.nx) {
    for (int i = 0; i < L.nx; ++i) {
      const double e = w[L.x_index(L.J) + i] - c.terminal_reference[i];
      f += c.terminal_weights[i] * e * e;
      if (grad) grad[L.x_index(L.J) + i] += 2.0 * c.terminal_weights[i] * e;
    }
  }
  const int th = ocp.free_horizon_index();
  if (c.time_weight != 0.0 && th >= 0) {
    f += c.time_weight * w[L.p_index() + th];
    if (grad) grad[L.p_index() + th] += c.time_weight;
  }
  return f;
}

}  // namespace qtraj
