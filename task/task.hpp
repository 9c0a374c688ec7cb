#pragma once
// The task: a validated description of one trajectory-optimization request, and the one place
// that knows the task file format (docs/task-format.md). A Task comes out of a JSON task file
// here, or out of an IDL request on the server side; both carry the same OcpProblem.
#include <memory>
#include <stdexcept>
#include <string>

#include <nlohmann/json.hpp>

#include "solver/model_registry.hpp"
#include "solver/ocp_problem.hpp"
#include "task/file_policy.hpp"
#include "task/mpc_settings.hpp"

namespace qtraj {

// A malformed task. `field` is the dotted path of the offending entry, e.g.
// "bounds.state.rol" or "obstacles[1].A"; "<json>" when the text is not JSON at all.
// what() is "<field>: <problem>".
struct TaskError : std::runtime_error {
  TaskError(std::string field_path, const std::string& problem)
      : std::runtime_error(field_path + ": " + problem), field(std::move(field_path)) {}
  std::string field;
};

struct Task {
  std::string name;             // "name" of the task, or the file's stem
  std::string path;             // task file, empty when the task did not come from a file
  std::string base_dir;         // relative paths inside the task (initial_guess.path) start here
  const ModelInfo* model = nullptr;  // never null in a parsed Task; points into model_instance
  // Keeps `model` alive: the registry's entry, or the variant model_options select (model_for()).
  std::shared_ptr<const ModelInfo> model_instance;
  OcpProblem problem;
  nlohmann::json json;          // the task as given
  MpcSettings mpc;              // the "mpc" section (defaults when absent)
};

// The files a task names (initial_guess.path, model_options.urdf) are read under `files`
// (task/file_policy.hpp): permissive by default (the user's own files, `qtraj solve`), confined
// in the server's workers. Every JSON text goes through parse_json_limited (depth, size).

// Reads and parses a JSON task file; base_dir is the file's directory. Throws TaskError.
Task load_task_file(const std::string& path, const FilePolicy& files = FilePolicy::permissive());
// Parses a task; relative paths are resolved against base_dir. Throws TaskError (also when j
// is not an object).
Task parse_task(const nlohmann::json& j, const std::string& base_dir,
                const FilePolicy& files = FilePolicy::permissive());
// Parses JSON text; syntax errors and the limits are TaskErrors with field "<json>".
Task parse_task_text(const std::string& text, const std::string& base_dir,
                     const FilePolicy& files = FilePolicy::permissive());

}  // namespace qtraj
