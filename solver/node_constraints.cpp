#include "solver/node_constraints.hpp"

#include <algorithm>
#include <stdexcept>
#include <vector>

namespace qtraj {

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
