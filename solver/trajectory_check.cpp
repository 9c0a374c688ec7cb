#include "solver/trajectory_check.hpp"

#include <algorithm>
#include <vector>

#include "solver/model_registry.hpp"
#include "solver/reference_integrator.hpp"

namespace qtraj {

CheckReport check_solution(const OcpProblem& ocp, const Solution& s, double rtol, double atol) {
  CheckReport r;
  std::shared_ptr<const ModelInfo> model;
  try {
    model = model_for(ocp);  // the task's own URDF and mount, when it names them
  } catch (const std::exception& e) {
    r.message = e.what();
    return r;
  }
  if (model == nullptr) {
    r.message = "unknown model " + ocp.model;
    return r;
  }
  const int J = ocp.intervals, nx = model->nx, nu = model->nu;
  if (s.x.rows() != J + 1 || s.x.cols() != nx || s.u.rows() != J || s.u.cols() != nu) {
    r.message = "the solution has the wrong dimensions";
    return r;
  }
  ReferenceSimulator sim(*model, s.model_parameters, rtol, atol);
  const double T = s.horizon;
  Eigen::VectorXd x_end(nx);
  for (int j = 0; j < J; ++j) {
    const double t0 = T * j / J, t1 = T * (j + 1) / J;
    if (!sim.simulate(s.x.row(j).transpose(), s.u.row(j).transpose(), t0, t1, {}, nullptr,
                      &x_end)) {
      r.message = "reference integration failed on interval " + std::to_string(j) + ": " +
                  sim.message();
      return r;
    }
    const Eigen::VectorXd next = s.x.row(j + 1).transpose();
    if (j == J - 1 && !ocp.terminal_points.empty()) {
      // At the node x_J (a boundary condition) and at the re-integrated end state.
      const Eigen::VectorXd xJ = next;
      for (const Eigen::VectorXd* xe : {&xJ, static_cast<const Eigen::VectorXd*>(&x_end)}) {
        std::vector<double> pts(3 * model->point_names.size());
        model->point_positions(xe->data(), s.model_parameters.data(), pts.data());
        for (const auto& t : ocp.terminal_points) {
          if (t.point < 0 || 3 * t.point + 2 >= static_cast<int>(pts.size())) {
            r.message = "a terminal point is not a point of the model";
            return r;
          }
          const double e = (Eigen::Vector3d(pts[3 * t.point], pts[3 * t.point + 1], pts[3 * t.point + 2]) - t.target).norm();
          if (xe == &xJ) r.max_boundary_violation = std::max(r.max_boundary_violation, e);
          else r.max_terminal_point_error = std::max(r.max_terminal_point_error, e);
        }
      }
    }
    const double e = (x_end - next).cwiseAbs().maxCoeff() / std::max(1.0, next.cwiseAbs().maxCoeff());
    if (e > r.max_continuity_error) {
      r.max_continuity_error = e;
      r.worst_interval = j;
    }
  }
  for (int j = 0; j <= J; ++j) {
    for (int i = 0; i < nx; ++i) {
      const double x = s.x(j, i);
      r.max_bound_violation =
          std::max({r.max_bound_violation, ocp.state_lower[i] - x, x - ocp.state_upper[i]});
      if (j == 0)
        r.max_boundary_violation = std::max(
            {r.max_boundary_violation, ocp.initial_lower[i] - x, x - ocp.initial_upper[i]});
      if (j == J)
        r.max_boundary_violation = std::max(
            {r.max_boundary_violation, ocp.terminal_lower[i] - x, x - ocp.terminal_upper[i]});
    }
    std::vector<double> pts(3 * model->point_names.size());
    const Eigen::VectorXd xj = s.x.row(j).transpose();  // rows of s.x are not contiguous
    if (!pts.empty()) model->point_positions(xj.data(), s.model_parameters.data(), pts.data());
    for (const auto& o : ocp.obstacles) {
      // The vehicle position, or the named point (positions from the model's double code).
      Eigen::Vector3d pos = xj.head<3>();
      if (o.point >= 0) {
        if (3 * o.point + 2 >= static_cast<int>(pts.size())) {
          r.message = "an obstacle acts on a point the model does not have";
          return r;
        }
        pos = Eigen::Vector3d(pts[3 * o.point], pts[3 * o.point + 1], pts[3 * o.point + 2]);
      }
      r.min_obstacle_margin =
          std::min(r.min_obstacle_margin, (pos - o.center).dot(o.A * (pos - o.center)) - 1.0);
    }
  }
  for (int j = 0; j < J; ++j)
    for (int i = 0; i < nu; ++i)
      r.max_bound_violation = std::max(
          {r.max_bound_violation, ocp.control_lower[i] - s.u(j, i), s.u(j, i) - ocp.control_upper[i]});
  if (s.free_parameters.size() == static_cast<int>(ocp.free_parameters.size()))
    for (const auto& c : ocp.parameter_constraints) {
      if (c.coefficients.size() != s.free_parameters.size()) continue;
      const double v = c.coefficients.dot(s.free_parameters);
      r.max_boundary_violation = std::max({r.max_boundary_violation, c.lower - v, v - c.upper});
    }
  r.ok = true;
  return r;
}

}  // namespace qtraj
