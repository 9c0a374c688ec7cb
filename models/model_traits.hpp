#pragma once
// Common vocabulary of qtraj's models.
//
// A model is a class with continuous dynamics xdot = f(x, u, p, t), templated on the scalar so
// that automatic differentiation can run the same code:
//
//   static constexpr int nx, nu;                       state and control dimensions
//   const std::vector<std::string>& state_names() const;
//   const std::vector<std::string>& control_names() const;
//   const std::vector<ParameterInfo>& parameters() const;   model parameters p, in order
//   template <class S> void dynamics(const S* x, const S* u, const S* p, const S& t, S* xdot) const;
//   void hover_state(const double* p, double* x) const;     quasi-static state at the origin
//   std::vector<PointOutput> points() const;                named 3-D points (load, end effector)
//   void point_positions(const double* x, const double* p, double* out) const;  3 per point
//
// Every model keeps the vehicle's position in x[0..2] (world frame, m): obstacles act there.
// Optional: static constexpr bool kDoubleIntegratorTranslation = true when x[6..8] are the
// velocities, xdot[0..2] = x[6..8], and no other derivative depends on x[0..2] or x[6..8] (the
// RK4 Jacobian then takes those six directions in closed form, solver/rk4_integrator.hpp).
#include <string>
#include <vector>

namespace qtraj::models {

struct ParameterInfo {
  std::string name;
  double default_value;
  std::string unit;
  std::string description;
};

struct PointOutput {
  std::string name;  // key in the trajectory file, e.g. "load" or "end_effector"
};

inline constexpr double kGravity = 9.81;  // m/s^2, the paper's value

}  // namespace qtraj::models
