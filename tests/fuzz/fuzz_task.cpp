// Fuzz target: the task parser as a server's worker runs it on a request's task_json
// (parse_task_text: parse_json_limited's size, depth and duplicate-key checks, every section's
// validation, the "mpc" section, an initial guess read from a trajectory file) and the reply
// size estimate it makes before solving. Files are confined to a temporary folder.
//
// The contract: a task is either a Task or a TaskError. Anything else escaping (another
// exception, a crash, a sanitizer report) is a finding.
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "task/task.hpp"
#include "task/trajectory_io.hpp"
#include "tests/fuzz/fuzz_support.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qtraj;
  static const FilePolicy policy = fuzz::worker_policy();
  const std::string text = fuzz::split_input(data, size);
  try {
    const Task task = parse_task_text(text, fuzz::task_dir(), policy);
    if (!task.model || task.model->nx <= 0 || task.problem.intervals <= 0) {
      std::fprintf(stderr, "fuzz_task: a parsed task without a model or intervals\n");
      std::abort();
    }
    const size_t bytes = estimate_trajectory_bytes(task);
    if (fuzz::verbose()) std::fprintf(stderr, "  task %s: %zu bytes estimated\n", task.name.c_str(), bytes);
  } catch (const TaskError& e) {
    // a refused task: the expected outcome for most inputs
    if (fuzz::verbose()) std::fprintf(stderr, "  TaskError %s\n", e.what());
  }
  return 0;
}
