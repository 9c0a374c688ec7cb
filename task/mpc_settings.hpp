#pragma once
// The "mpc" section of a task (docs/task-format.md): how `qtraj mpc` and the server's MPC sessions
// run the task in closed loop. Part of the task format, so that a task file and an MPC request
// give the same Task.
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace qtraj {

struct Disturbance {
  double start = 0.0;                               // s
  double end = 0.0;                                 // s
  Eigen::Vector3d force = Eigen::Vector3d::Zero();  // N, world frame, on the vehicle
};

struct MpcSettings {
  int max_iterations = 1;        // NLP iterations per update (1: a real-time iteration)
  double control_period = 0.2;   // s between updates
  double duration = 10.0;        // s of closed loop (qtraj mpc)
  bool warm_start_multipliers = true;
  // The real-time iteration's feedback (sqp, max_iterations 1): "advanced-step" (true) moves the
  // QP solved at the predicted state to the measured one along its sensitivity, solving the QP
  // only where that leaves one of its rows; "qp" (false) solves the QP at the measured state.
  bool advanced_step = true;
  std::vector<Disturbance> disturbances;  // piecewise-constant forces (wind gusts)
};

// Parses an "mpc" object. Throws TaskError ("mpc.<field>: problem").
MpcSettings parse_mpc_settings(const nlohmann::json& m);

// The force of the disturbances active at time t (N, world frame).
Eigen::Vector3d disturbance_at(const MpcSettings& s, double t);

}  // namespace qtraj
