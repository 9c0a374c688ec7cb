#pragma once
// The trajectory file "qtraj-trajectory-1" (docs/task-format.md, section "Trajectory file"):
// shooting nodes, dense samples integrated with the reference integrator, solver statistics,
// obstacles and the model's named points. The DDS service returns the same content.
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "solver/solve.hpp"
#include "task/task.hpp"

namespace qtraj {

inline constexpr const char* kTrajectoryFormat = "qtraj-trajectory-1";

// The trajectory file of `s`, a solution of task.problem.
nlohmann::json trajectory_to_json(const Task& task, const Solution& s);

// An upper estimate of the size of trajectory_to_json(task, s).dump() for any solution of the
// task (T at its largest when it is free): the dense samples dominate, about
// T * output.sample_rate * (1 + nx + nu + 3 * points) numbers. The server refuses a task whose
// estimate exceeds its reply bound before solving it.
std::size_t estimate_trajectory_bytes(const Task& task);

// Writes j (indented) to path, through a temporary file renamed into place.
// Throws std::runtime_error on I/O errors.
void write_json_file(const std::string& path, const nlohmann::json& j);

// The part of a trajectory file needed to start from it (initial guess, MPC warm start).
struct TrajectoryNodes {
  std::string model;
  std::vector<std::string> state_names;
  std::vector<std::string> control_names;
  Eigen::VectorXd t;                          // J+1, increasing
  Eigen::MatrixXd x;                          // (J+1) x nx
  Eigen::MatrixXd u;                          // J x nu
  std::map<std::string, double> parameters;   // "T" and the free parameters
};

// Reads the nodes of a trajectory file. Errors are TaskErrors with field `field` and a message
// naming the entry inside the file.
TrajectoryNodes read_trajectory_nodes(const nlohmann::json& j, const std::string& field);

}  // namespace qtraj
