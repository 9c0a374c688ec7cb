#pragma once
// The registry of models: the one place that maps a model's name to its templated code.
// Everything above solver/ sees models only through ModelInfo and the factories here.
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "models/model_traits.hpp"
#include "solver/ocp_problem.hpp"
#include "solver/shooting_integrator.hpp"

namespace qtraj {

struct ModelInfo {
  std::string name;
  std::string description;
  int nx = 0;
  int nu = 0;
  std::vector<std::string> state_names;
  std::vector<std::string> control_names;
  std::vector<models::ParameterInfo> parameters;
  std::vector<std::string> point_names;   // named 3-D points written to the trajectory file
  // Quasi-static state at the origin with the actuators at hover (p: full parameter vector).
  std::function<void(const double* p, double* x)> hover_state;
  // Controls that keep hover_state an equilibrium (zero rotor accelerations for the quadrotors;
  // thrusts and joint torques for the aerial manipulator).
  std::function<void(const double* p, double* u)> hover_control;
  // Controls that hold a level, at-rest state x (any configuration of the model's own joints) in
  // static equilibrium; the quasi-static guess uses them at every node. Equal to hover_control for
  // the quadrotor models; for the aerial manipulator the thrusts and joint torques that balance
  // gravity at the arm configuration of x (velocities in x are ignored).
  std::function<void(const double* x, const double* p, double* u)> static_control;
  // Default bounds (nx, nx, nu, nu entries, +-inf where unbounded) that apply to every node and
  // interval unless a task bounds that name itself: for the aerial manipulator the URDF's joint
  // position, velocity and effort limits and thrusts in [0, 200] N; unbounded for the others.
  Eigen::VectorXd default_state_lower, default_state_upper;
  Eigen::VectorXd default_control_lower, default_control_upper;
  // Aerial manipulator only (empty otherwise): the URDF the arm was read from (absolute path) and
  // the arm mount [x y z roll pitch yaw] of its root link in the base frame.
  std::string urdf_path;
  std::vector<double> arm_mount;
  // Positions of the named points, 3 per point.
  std::function<void(const double* x, const double* p, double* out)> point_positions;
  // Point i's position at (x, p) and its exact derivatives in the state, by forward AD: jac (when
  // not null) is d pos / dx, 3 x nx column-major; hess (when not null) is
  // sum_a weights[a] d2 pos_a / dx2, nx x nx column-major. Null for models without points.
  std::function<void(int i, const double* x, const double* p, double* pos, double* jac,
                     const double* weights, double* hess)>
      point_derivatives;
  // xdot = f(x, u, p, t), in double.
  std::function<void(const double* x, const double* u, const double* p, double t, double* xdot)>
      dynamics;

  int state_index(const std::string& n) const;    // -1 when unknown
  int control_index(const std::string& n) const;
  int parameter_index(const std::string& n) const;
  Eigen::VectorXd default_parameters() const;
};

const ModelInfo* find_model(const std::string& name);  // nullptr when unknown
std::vector<std::string> model_names();

// The model `problem` is about: the registry's entry for problem.model, or, when
// problem.model_options select another variant (an aerial manipulator with another URDF, mount or
// tip link), an instance built for them with AerialManipulator::load. Instances are cached (a few,
// shared; the returned pointer keeps its instance alive). Throws std::invalid_argument for an
// unknown model, options for a model that has none, or a URDF that cannot be loaded (the message is
// the loader's).
std::shared_ptr<const ModelInfo> model_for(const OcpProblem& problem);

// The source tree the default URDF lives in (paths in trajectory files are relative to it).
std::string repository_dir();

// The shooting integrator for `problem` (its model, as model_for() selects it, integrator options,
// grid and running cost). Throws std::invalid_argument as model_for().
std::unique_ptr<ShootingIntegrator> make_integrator(const OcpProblem& problem);

}  // namespace qtraj
