#include "solver/trajectory_check.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "solver/model_registry.hpp"
#include "solver/reference_integrator.hpp"

namespace qtraj {

PathReport scan_path(const OcpProblem& ocp, const Solution& s, double rate) {
  PathReport r;
  r.rate = rate;
  r.accuracy = ocp.path_safety.accuracy;
  r.rtol = path_check_tolerance(r.accuracy);
  std::shared_ptr<const ModelInfo> model;
  try {
    model = model_for(ocp);
  } catch (const std::exception& e) {
    r.message = e.what();
    return r;
  }
  if (model == nullptr) {
    r.message = "unknown model " + ocp.model;
    return r;
  }
  const int J = ocp.intervals, nx = model->nx, nu = model->nu;
  const int K = static_cast<int>(ocp.obstacles.size());
  if (s.x.rows() != J + 1 || s.x.cols() != nx || s.u.rows() != J || s.u.cols() != nu ||
      s.model_parameters.size() != static_cast<int>(model->parameters.size()) || !(s.horizon > 0.0) ||
      !(rate > 0.0)) {
    r.message = "the solution has the wrong dimensions";
    return r;
  }
  const int npts = static_cast<int>(model->point_names.size());
  for (const auto& o : ocp.obstacles)
    if (o.point >= npts) {
      r.message = "an obstacle acts on a point the model does not have";
      return r;
    }
  r.obstacles.assign(K, ObstaclePathFigures{});
  r.interval_defect.assign(J, 0.0);
  r.interval_min_h = Eigen::MatrixXd::Constant(J, K, kInf);
  r.node_h = Eigen::MatrixXd::Zero(J + 1, K);
  std::vector<double> r_min(K);
  for (int k = 0; k < K; ++k) r_min[k] = ocp.obstacles[k].min_semi_axis();
  std::vector<double> pts(3 * npts);
  // q - 1 of obstacle k for state x (nx values) at time t (pts: the model's points at x), and the
  // metric margin for it, which grows with q: the least margin is where q is least.
  auto excess = [&](const double* x, double t, int k) {
    const auto& o = ocp.obstacles[k];
    Eigen::Vector3d pos(x[0], x[1], x[2]);
    if (o.point >= 0) pos = Eigen::Vector3d(pts[3 * o.point], pts[3 * o.point + 1], pts[3 * o.point + 2]);
    const Eigen::Vector3d d = pos - o.center_at(t);
    const double h = d.dot(o.A * d) - 1.0;
    return std::isnan(h) ? -1.0 : h;  // a point that cannot be placed counts as at the centre
  };
  auto metric = [&](double h, int k) { return (std::sqrt(std::max(0.0, h + 1.0)) - 1.0) * r_min[k]; };
  const double T = s.horizon;
  Eigen::VectorXd x_end(nx), xj(nx), uj(nu), xi(nx);
  for (int j = 0; j <= J && K > 0; ++j) {
    xj = s.x.row(j).transpose();
    if (npts > 0) model->point_positions(xj.data(), s.model_parameters.data(), pts.data());
    for (int k = 0; k < K; ++k) {
      const double h = excess(xj.data(), T * j / J, k);
      r.node_h(j, k) = h;
      r.obstacles[k].min_margin_nodes_m = std::min(r.obstacles[k].min_margin_nodes_m, metric(h, k));
    }
  }
  ReferenceSimulator sim(*model, s.model_parameters, r.rtol, r.rtol);
  sim.set_dense_output(true);  // the 1 kHz samples from the steps' dense output
  std::vector<double> times;
  Eigen::MatrixXd xs;
  std::vector<double> dense_min_h(K, kInf);  // the least q - 1 of each obstacle over the samples
  for (int j = 0; j < J; ++j) {
    const double t0 = T * j / J, t1 = T * (j + 1) / J;
    times.clear();
    if (K > 0) {
      const int n = std::max(1, static_cast<int>(std::ceil((t1 - t0) * rate - 1e-9)));
      for (int i = 0; i <= n; ++i) times.push_back(i == n ? t1 : t0 + (t1 - t0) * i / n);
    }
    xj = s.x.row(j).transpose();
    uj = s.u.row(j).transpose();
    // The first step: the one the previous interval's error control would have taken next (a
    // third fewer steps than ARKODE's estimate from scratch on the reference tasks).
    if (!sim.simulate(xj, uj, t0, t1, times, K > 0 ? &xs : nullptr, &x_end, j > 0 ? sim.next_step() : 0.0)) {
      r.message = "reference integration failed on interval " + std::to_string(j) + ": " + sim.message();
      return r;
    }
    const auto next = s.x.row(j + 1).transpose();
    const double e = (x_end - next).cwiseAbs().maxCoeff() / std::max(1.0, next.cwiseAbs().maxCoeff());
    r.interval_defect[j] = e;
    r.max_continuity_defect = std::max(r.max_continuity_defect, e);
    for (int i = 0; i < static_cast<int>(times.size()); ++i) {
      xi = xs.row(i).transpose();
      if (npts > 0) model->point_positions(xi.data(), s.model_parameters.data(), pts.data());
      for (int k = 0; k < K; ++k) {
        const double h = excess(xi.data(), times[i], k);
        r.interval_min_h(j, k) = std::min(r.interval_min_h(j, k), h);
        if (h < dense_min_h[k]) {
          dense_min_h[k] = h;
          r.obstacles[k].worst_time_s = times[i];
        }
      }
    }
  }
  for (int k = 0; k < K; ++k)
    if (dense_min_h[k] < kInf) r.obstacles[k].min_margin_dense_m = metric(dense_min_h[k], k);
  for (const auto& o : r.obstacles) {
    r.min_margin_nodes_m = std::min(r.min_margin_nodes_m, o.min_margin_nodes_m);
    r.min_margin_dense_m = std::min(r.min_margin_dense_m, o.min_margin_dense_m);
  }
  r.ok = true;
  r.safe = r.min_margin_dense_m >= -ocp.path_safety.tolerance && r.max_continuity_defect <= ocp.path_safety.accuracy;
  return r;
}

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
      const Eigen::Vector3d c = o.center_at(T * j / J);
      r.min_obstacle_margin = std::min(r.min_obstacle_margin, (pos - c).dot(o.A * (pos - c)) - 1.0);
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
