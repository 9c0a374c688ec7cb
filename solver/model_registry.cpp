// The registry: maps model names to their templated code (dynamics, integrators).
#include "solver/model_registry.hpp"

#include <algorithm>
#include <filesystem>
#include <mutex>
#include <stdexcept>
#include <type_traits>
#include <utility>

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
  info.static_control = [hover = info.hover_control](const double*, const double* p, double* u) {
    hover(p, u);
  };
  info.default_state_lower = Eigen::VectorXd::Constant(Model::nx, -kInf);
  info.default_state_upper = Eigen::VectorXd::Constant(Model::nx, kInf);
  info.default_control_lower = Eigen::VectorXd::Constant(Model::nu, -kInf);
  info.default_control_upper = Eigen::VectorXd::Constant(Model::nu, kInf);
  info.point_positions = [model](const double* x, const double* p, double* out) {
    model.point_positions(x, p, out);
  };
  info.dynamics = [model](const double* x, const double* u, const double* p, double t,
                          double* xdot) { model.dynamics(x, u, p, t, xdot); };
  if constexpr (Model::kHasPointKinematics) {
    static_assert(Model::nx <= kMaxDirections, "point derivatives need nx AD directions");
    info.point_derivatives = [model](int i, const double* x, const double* p, double* pos,
                                     double* jac, const double* weights, double* hess) {
      constexpr int nx = Model::nx;
      const int np = static_cast<int>(model.parameters().size());
      std::vector<Ad> pa(np), xa(nx);
      Ad pos_a[3], vel_a[3];
      for (int k = 0; k < np; ++k) pa[k] = Ad(p[k], AdVector::Zero(nx));
      for (int k = 0; k < nx; ++k) xa[k] = Ad(x[k], AdVector::Unit(nx, k));
      model.point_kinematics(i, xa.data(), pa.data(), pos_a, vel_a);
      for (int a = 0; a < 3; ++a) {
        pos[a] = pos_a[a].value();
        if (jac)
          for (int k = 0; k < nx; ++k) jac[a + 3 * k] = pos_a[a].derivatives()[k];
      }
      if (hess == nullptr || weights == nullptr) return;
      // Forward over forward: column k of the Hessian is the gradient of d pos / dx_k.
      std::vector<Ad2> p2(np), x2(nx);
      Ad2 pos2[3], vel2[3];
      for (int k = 0; k < np; ++k) p2[k] = Ad2(pa[k], Ad(0.0, AdVector::Zero(nx)));
      for (int k = 0; k < nx; ++k) {
        for (int c = 0; c < nx; ++c) x2[c] = Ad2(xa[c], Ad(c == k ? 1.0 : 0.0, AdVector::Zero(nx)));
        model.point_kinematics(i, x2.data(), p2.data(), pos2, vel2);
        for (int c = 0; c < nx; ++c) {
          double h = 0.0;
          for (int a = 0; a < 3; ++a) h += weights[a] * pos2[a].d.derivatives()[c];
          hess[c + nx * k] = h;
        }
      }
    };
  }
  return info;
}

using models::AerialManipulator;

ModelInfo describe_manipulator(const AerialManipulator& model) {
  ModelInfo info = describe(model, "aerial_manipulator",
                            "quadrotor (40 kg) carrying a UR5 arm underneath, 24 states, "
                            "rotor thrusts and joint torques as controls");
  // hover_control's balance at the arm configuration of x: the rotors carry the whole weight and
  // cancel the arm's gravity moment, the joints hold the arm.
  info.static_control = [model](const double* x, const double* p, double* u) {
    double xs[AerialManipulator::nx], b[AerialManipulator::nv];
    for (int i = 0; i < AerialManipulator::nx; ++i) xs[i] = x[i];
    for (int i = 6; i < 12; ++i) xs[i] = 0.0;
    for (int i = 18; i < 24; ++i) xs[i] = 0.0;
    model.bias_forces(xs, p, b);
    const double F = b[5] - p[AerialManipulator::kFz];
    const double d = p[AerialManipulator::kArm];
    const double k = p[AerialManipulator::kCm] / p[AerialManipulator::kCf];
    const double s13 = 0.5 * (F + b[2] / k), s24 = 0.5 * (F - b[2] / k);
    const double d13 = b[0] / d, d24 = b[1] / d;
    u[0] = 0.5 * (s13 + d13);
    u[2] = 0.5 * (s13 - d13);
    u[1] = 0.5 * (s24 + d24);
    u[3] = 0.5 * (s24 - d24);
    for (int j = 0; j < AerialManipulator::kJoints; ++j) u[4 + j] = b[6 + j];
  };
  model.state_bounds(info.default_state_lower.data(), info.default_state_upper.data());
  model.control_bounds(info.default_control_lower.data(), info.default_control_upper.data());
  info.urdf_path = model.urdf_path();
  info.arm_mount.assign(model.arm_mount().begin(), model.arm_mount().end());
  return info;
}

template <class Model>
std::unique_ptr<ShootingIntegrator> integrator_for(const Model& model, const OcpProblem& ocp) {
  const IntervalSetup setup = IntervalSetup::from_problem(ocp);
  switch (ocp.integrator.type) {
    case IntegratorType::kRk4: {
      // Fixed-size AD for the common cases (no free parameter, or T alone, or T and one more).
      constexpr int nxu = Model::nx + Model::nu;
      switch (setup.free_model_index.size()) {
        case 0: return std::make_unique<Rk4Integrator<Model, nxu>>(model, setup);
        case 1: return std::make_unique<Rk4Integrator<Model, nxu + 1>>(model, setup);
        default: return std::make_unique<Rk4Integrator<Model>>(model, setup);
      }
    }
    case IntegratorType::kCvodes:
#ifdef QTRAJ_HAVE_CVODES
    {
      auto integ = std::make_unique<CvodesIntegrator<Model>>(model, setup);
      if (!integ->ok()) throw std::invalid_argument("CVODES integrator: " + integ->message());
      return integ;
    }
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
    if (aerial_manipulator) infos.push_back(describe_manipulator(*aerial_manipulator));
  }
};

const Registry& registry() {
  static const Registry r;
  return r;
}

// Aerial manipulators built for tasks that name another URDF, mount or tip link.
struct ManipulatorVariant {
  std::string urdf, tip;
  AerialManipulator::Mount mount;
  std::shared_ptr<const AerialManipulator> model;
  std::shared_ptr<const ModelInfo> info;
};

class VariantCache {
 public:
  static constexpr size_t kCapacity = 8;
  std::shared_ptr<const ManipulatorVariant> get(const std::string& urdf,
                                                const AerialManipulator::Mount& mount,
                                                const std::string& tip) {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto it = entries_.begin(); it != entries_.end(); ++it) {
      if ((*it)->urdf == urdf && (*it)->mount == mount && (*it)->tip == tip) {
        auto hit = *it;  // most recently used last
        entries_.erase(it);
        entries_.push_back(hit);
        return hit;
      }
    }
    std::string error;
    auto model = AerialManipulator::load(urdf, mount, &error, tip);
    if (!model) throw std::invalid_argument(error);
    auto v = std::make_shared<ManipulatorVariant>();
    v->urdf = urdf;
    v->tip = tip;
    v->mount = mount;
    v->model = model;
    v->info = std::make_shared<const ModelInfo>(describe_manipulator(*model));
    if (entries_.size() >= kCapacity) entries_.erase(entries_.begin());
    entries_.push_back(v);
    return v;
  }

 private:
  std::mutex mutex_;
  std::vector<std::shared_ptr<const ManipulatorVariant>> entries_;
};

VariantCache& variant_cache() {
  static VariantCache c;
  return c;
}

std::string normal_path(const std::string& p) {
  std::error_code ec;
  const std::filesystem::path c = std::filesystem::weakly_canonical(p, ec);
  return ec ? p : c.string();
}

// The variant `ocp` selects, or null when it is the registry's default model.
std::shared_ptr<const ManipulatorVariant> manipulator_variant(const OcpProblem& ocp) {
  const ModelOptions& o = ocp.model_options;
  if (o.empty()) return nullptr;
  if (ocp.model != "aerial_manipulator")
    throw std::invalid_argument("model '" + ocp.model + "' has no model options");
  if (!o.arm_mount.empty() && o.arm_mount.size() != 6)
    throw std::invalid_argument("arm_mount: expected 6 numbers (x y z roll pitch yaw), got " +
                                std::to_string(o.arm_mount.size()));
  const std::string urdf = normal_path(o.urdf.empty() ? AerialManipulator::default_urdf_path() : o.urdf);
  AerialManipulator::Mount mount = AerialManipulator::default_mount();
  if (!o.arm_mount.empty()) std::copy(o.arm_mount.begin(), o.arm_mount.end(), mount.begin());
  const std::string tip = o.tip_link.empty() ? "tool0" : o.tip_link;
  const Registry& r = registry();
  if (r.aerial_manipulator && urdf == normal_path(r.aerial_manipulator->urdf_path()) &&
      mount == r.aerial_manipulator->arm_mount() && tip == r.aerial_manipulator->tip_link())
    return nullptr;
  return variant_cache().get(urdf, mount, tip);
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

std::shared_ptr<const ModelInfo> model_for(const OcpProblem& ocp) {
  if (auto v = manipulator_variant(ocp)) return v->info;
  const ModelInfo* m = find_model(ocp.model);
  if (!m) {
    if (ocp.model == "aerial_manipulator" && !registry().aerial_manipulator)
      throw std::invalid_argument("aerial_manipulator: " + registry().aerial_manipulator_error);
    throw std::invalid_argument("unknown model '" + ocp.model + "'");
  }
  return std::shared_ptr<const ModelInfo>(std::shared_ptr<const ModelInfo>(), m);  // static entry
}

std::string repository_dir() {
  return std::filesystem::path(AerialManipulator::default_urdf_path())
      .parent_path().parent_path().parent_path().string();
}

std::unique_ptr<ShootingIntegrator> make_integrator(const OcpProblem& ocp) {
  if (auto v = manipulator_variant(ocp)) return integrator_for(*v->model, ocp);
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
