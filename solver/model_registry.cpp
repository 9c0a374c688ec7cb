// The registry: maps model names to their templated code (dynamics, integrators).
#include "solver/model_registry.hpp"

#include <algorithm>
#include <type_traits>
#include <utility>
#include <stdexcept>

#include "models/aerial_manipulator.hpp"
#include "models/quadrotor.hpp"
#include "models/quadrotor_pendulum.hpp"
#if __has_include("solver/cvodes_integrator.hpp")
#include "solver/cvodes_integrator.hpp"
#define QTRAJ_HAVE_CVODES 1
#endif
#include "solver/rk4_integrator.hpp"

namespace qtraj {
namespace {

template <class M, class = void>
struct HasHoverControl : std::false_type {};
template <class M>
struct HasHoverControl<M, std::void_t<decltype(std::declval<const M&>().hover_control(
                              static_cast<const double*>(nullptr), static_cast<double*>(nullptr)))>>
    : std::true_type {};

template <class Model>
ModelInfo describe(const Model& model, std::string name, std::string description) {
  ModelInfo info;
  info.name = std::move(name);
  info.description = std::move(description);
  info.nx = Model::nx;
  info.nu = Model::nu;
  info.state_names = model.state_names();
  info.control_names = model.control_names();
  info.parameters = model.parameters();
  for (const auto& p : model.points()) info.point_names.push_back(p.name);
  info.hover_state = [model](const double* p, double* x) { model.hover_state(p, x); };
  if constexpr (HasHoverControl<Model>::value) {
    info.hover_control = [model](const double* p, double* u) { model.hover_control(p, u); };
  } else {
    info.hover_control = [](const double*, double* u) {
      for (int i = 0; i < Model::nu; ++i) u[i] = 0.0;
    };
  }
  info.point_positions = [model](const double* x, const double* p, double* out) {
    model.point_positions(x, p, out);
  };
  info.dynamics = [model](const double* x, const double* u, const double* p, double t,
                          double* xdot) { model.dynamics(x, u, p, t, xdot); };
  return info;
}

template <class Model>
std::unique_ptr<ShootingIntegrator> integrator_for(const Model& model, const OcpProblem& ocp) {
  const IntervalSetup setup = IntervalSetup::from_problem(ocp);
  switch (ocp.integrator.type) {
    case IntegratorType::kRk4:
      return std::make_unique<Rk4Integrator<Model>>(model, setup);
    case IntegratorType::kCvodes:
#ifdef QTRAJ_HAVE_CVODES
      return std::make_unique<CvodesIntegrator<Model>>(model, setup);
#else
      throw std::invalid_argument("the CVODES integrator is not built");
#endif
  }
  return nullptr;
}

struct Registry {
  models::Quadrotor quadrotor;
  models::QuadrotorPendulum pendulum;
  models::QuadrotorPendulumGrasp pendulum_grasp;
  // Built from a URDF at run time: the default instance reads models/urdf/ur5.urdf of the source
  // tree with the default mount. Null (and the model not registered) if that file cannot be read.
  std::shared_ptr<const models::AerialManipulator> aerial_manipulator;
  std::string aerial_manipulator_error;
  std::vector<ModelInfo> infos;

  Registry() {
    infos.push_back(describe(quadrotor, "quadrotor", "quadrotor, 16 states, rotor accelerations as controls"));
    infos.push_back(describe(pendulum, "quadrotor_pendulum",
                             "quadrotor carrying a pendulum load (rigid massless rod, point mass)"));
    infos.push_back(describe(pendulum_grasp, "quadrotor_pendulum_grasp",
                             "quadrotor with pendulum whose load mass changes (grasp and release)"));
    aerial_manipulator = models::AerialManipulator::load(
        models::AerialManipulator::default_urdf_path(), models::AerialManipulator::default_mount(),
        &aerial_manipulator_error);
    if (aerial_manipulator)
      infos.push_back(describe(*aerial_manipulator, "aerial_manipulator",
                               "quadrotor (40 kg) carrying a UR5 arm underneath, 24 states, "
                               "rotor thrusts and joint torques as controls"));
  }
};

const Registry& registry() {
  static const Registry r;
  return r;
}

}  // namespace

int ModelInfo::state_index(const std::string& n) const {
  auto it = std::find(state_names.begin(), state_names.end(), n);
  return it == state_names.end() ? -1 : static_cast<int>(it - state_names.begin());
}
int ModelInfo::control_index(const std::string& n) const {
  auto it = std::find(control_names.begin(), control_names.end(), n);
  return it == control_names.end() ? -1 : static_cast<int>(it - control_names.begin());
}
int ModelInfo::parameter_index(const std::string& n) const {
  for (size_t i = 0; i < parameters.size(); ++i)
    if (parameters[i].name == n) return static_cast<int>(i);
  return -1;
}
Eigen::VectorXd ModelInfo::default_parameters() const {
  Eigen::VectorXd p(parameters.size());
  for (size_t i = 0; i < parameters.size(); ++i) p[i] = parameters[i].default_value;
  return p;
}

const ModelInfo* find_model(const std::string& name) {
  for (const auto& m : registry().infos)
    if (m.name == name) return &m;
  return nullptr;
}

std::vector<std::string> model_names() {
  std::vector<std::string> names;
  for (const auto& m : registry().infos) names.push_back(m.name);
  return names;
}

std::unique_ptr<ShootingIntegrator> make_integrator(const OcpProblem& ocp) {
  const Registry& r = registry();
  if (ocp.model == "quadrotor") return integrator_for(r.quadrotor, ocp);
  if (ocp.model == "quadrotor_pendulum") return integrator_for(r.pendulum, ocp);
  if (ocp.model == "quadrotor_pendulum_grasp") return integrator_for(r.pendulum_grasp, ocp);
  if (ocp.model == "aerial_manipulator") {
    if (!r.aerial_manipulator)
      throw std::invalid_argument("aerial_manipulator: " + r.aerial_manipulator_error);
    return integrator_for(*r.aerial_manipulator, ocp);
  }
  throw std::invalid_argument("unknown model '" + ocp.model + "'");
}

}  // namespace qtraj
