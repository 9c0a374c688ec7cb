#pragma once
// The independent check's figures as PlanReply_ carries them (idl/qtraj.idl), taken from the
// trajectory file's "check" section (docs/task-format.md). No DDS here: the worker puts the
// section into its result header, the pool turns it into CheckFigures, the service maps them
// onto the reply.
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace qtraj::server {

struct CheckFigures {
  double rate_hz = 0.0;                 // 0: no check section
  double max_continuity_defect = 0.0;
  double min_margin_nodes_m = 0.0;      // 0 when there are no obstacles (sequences empty)
  double min_margin_dense_m = 0.0;
  std::vector<double> margin_nodes_m;   // per obstacle, the task's order
  std::vector<double> margin_dense_m;
};

// Tolerant: a missing or malformed section gives all zeros and empty sequences; a missing,
// non-numeric or non-finite figure gives 0 (the reply carries no NaN or infinity). The two
// sequences always have the same length (one entry per obstacle of the "obstacles" array).
CheckFigures check_figures_from_json(const nlohmann::json& check);

}  // namespace qtraj::server
