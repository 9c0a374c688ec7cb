#include "solver/node_constraints.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <vector>

namespace qtraj {

Obstacles::Obstacles(const OcpProblem& ocp) : ocp_(ocp) {
  for (const auto& o : ocp.obstacles) on_points_ |= o.point >= 0;
  if (!on_points_) return;
  model_ = model_for(ocp);
  nx_ = model_->nx;
  if (!model_->point_derivatives)
    throw std::invalid_argument("model '" + ocp.model + "' has no points for an obstacle to act on");
}

double Ellipsoid::min_semi_axis() const {
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(0.5 * (A + A.transpose()), Eigen::EigenvaluesOnly);
  const double lmax = eig.eigenvalues().maxCoeff();
  return lmax > 0.0 ? 1.0 / std::sqrt(lmax) : 0.0;
}

Eigen::Vector3d Obstacles::center(int j, int k) const {
  const auto& o = ocp_.obstacles[k];
  if (!o.moving()) return o.center;
  return o.center_at(ocp_.horizon * j / ocp_.intervals);
}

void Obstacles::evaluate(int j, const double* x, double* h, Eigen::MatrixXd* grad) const {
  const int n = size();
  if (grad) grad->setZero();  // sized by the caller: size() x nx
  Eigen::Matrix<double, 3, Eigen::Dynamic> jac(3, nx_);
  for (int k = 0; k < n; ++k) {
    const auto& o = ocp_.obstacles[k];
    Eigen::Vector3d pos;
    if (o.point < 0) {
      pos = Eigen::Map<const Eigen::Vector3d>(x);
    } else {
      model_->point_derivatives(o.point, x, ocp_.model_parameters.data(), pos.data(),
                                grad ? jac.data() : nullptr, nullptr, nullptr);
    }
    const Eigen::Vector3d d = pos - center(j, k);
    h[k] = d.dot(o.A * d) - 1.0 - ocp_.obstacle_margin(j, k);
    if (!grad) continue;
    const Eigen::Vector3d g = (o.A + o.A.transpose()) * d;
    if (o.point < 0) grad->row(k).head<3>() = g.transpose();
    else grad->row(k) = g.transpose() * jac;
  }
}

void Obstacles::add_hessian(int j, const double* x, const double* mult, double scale,
                            Eigen::Ref<Eigen::MatrixXd> H) const {
  Eigen::Matrix<double, 3, Eigen::Dynamic> jac(3, nx_);
  Eigen::MatrixXd hp(nx_, nx_);
  for (int k = 0; k < size(); ++k) {
    const double m = scale * mult[k];
    if (m == 0.0) continue;
    const auto& o = ocp_.obstacles[k];
    const Eigen::Matrix3d S = o.A + o.A.transpose();
    if (o.point < 0) {
      H.topLeftCorner<3, 3>() += m * S;
      continue;
    }
    // d2h = J^T S J + sum_a g_a d2 pos_a, with g = S (pos - c).
    Eigen::Vector3d pos;
    model_->point_derivatives(o.point, x, ocp_.model_parameters.data(), pos.data(), jac.data(),
                              nullptr, nullptr);
    const Eigen::Vector3d g = m * (S * (pos - center(j, k)));
    model_->point_derivatives(o.point, x, ocp_.model_parameters.data(), pos.data(), nullptr,
                              g.data(), hp.data());
    H.topLeftCorner(nx_, nx_) += m * (jac.transpose() * S * jac) + hp;
  }
}

TerminalPoints::TerminalPoints(const OcpProblem& ocp) : ocp_(ocp) {
  if (ocp.terminal_points.empty()) return;
  model_ = model_for(ocp);
  nx_ = model_->nx;
  if (!model_->point_derivatives)
    throw std::invalid_argument("model '" + ocp.model + "' has no points for a terminal point constraint");
}

void TerminalPoints::evaluate(const double* xJ, double* c, Eigen::MatrixXd* C) const {
  const bool want_jac = C != nullptr;
  if (want_jac) C->resize(rows(), nx_);
  Eigen::Matrix<double, 3, Eigen::Dynamic> jac(3, nx_);
  const double* p = ocp_.model_parameters.data();
  for (size_t k = 0; k < ocp_.terminal_points.size(); ++k) {
    const auto& t = ocp_.terminal_points[k];
    double pos[3];
    model_->point_derivatives(t.point, xJ, p, pos, want_jac ? jac.data() : nullptr, nullptr, nullptr);
    for (int a = 0; a < 3; ++a) c[3 * k + a] = pos[a] - t.target[a];
    if (want_jac) C->middleRows(3 * k, 3) = jac;
  }
}

void TerminalPoints::add_hessian(const double* xJ, const double* mult, double scale,
                                 Eigen::Ref<Eigen::MatrixXd> H) const {
  Eigen::MatrixXd h(nx_, nx_);
  const double* p = ocp_.model_parameters.data();
  for (size_t k = 0; k < ocp_.terminal_points.size(); ++k) {
    const double w[3] = {scale * mult[3 * k], scale * mult[3 * k + 1], scale * mult[3 * k + 2]};
    if (w[0] == 0.0 && w[1] == 0.0 && w[2] == 0.0) continue;
    double pos[3];
    model_->point_derivatives(ocp_.terminal_points[k].point, xJ, p, pos, nullptr, w, h.data());
    H += h;
  }
}

}  // namespace qtraj
