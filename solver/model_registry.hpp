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
  // Positions of the named points, 3 per point.
  std::function<void(const double* x, const double* p, double* out)> point_positions;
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

// The shooting integrator for `problem` (its model, integrator options, grid and running cost).
std::unique_ptr<ShootingIntegrator> make_integrator(const OcpProblem& problem);

}  // namespace qtraj
