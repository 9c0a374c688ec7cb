#pragma once
// Shared by the `qtraj` subcommands: each lives in its own cli_<name>.cpp and registers itself
// on the App with add_<name>_command(app, exit_code); the command's callback sets exit_code.
//
// Exit codes of every subcommand:
//   0  solved (OK or ACCEPTABLE)
//   1  solved with another status (infeasible, iteration or time limit, solver failure, ...)
//   2  the task or the command line is invalid
//   3  I/O or internal error (e.g. the output file cannot be written)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <ostream>
#include <string>

#include <unistd.h>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

namespace qtraj::cli {

enum ExitCode : int { kExitOk = 0, kExitNotSolved = 1, kExitInvalid = 2, kExitError = 3 };

void add_solve_command(CLI::App& app, int& exit_code);
void add_plot_command(CLI::App& app, int& exit_code);  // client/cli_plot.cpp

// --cyclonedds-config FILE, as qtraj-server takes it: sets CYCLONEDDS_URI (file:// added to a
// plain path; a URI or inline XML as it is) before any DDS participant exists. Throws
// CLI::ValidationError for a plain path that cannot be read.
inline void use_cyclonedds_config(const std::string& config) {
  if (config.empty()) return;
  const bool plain = config.find("://") == std::string::npos && config[0] != '<';
  if (plain && access(config.c_str(), R_OK) != 0)
    throw CLI::ValidationError("--cyclonedds-config", config + " cannot be read");
  const std::string uri = plain ? "file://" + config : config;
  setenv("CYCLONEDDS_URI", uri.c_str(), 1);
}

// --partition NAME (default: $QTRAJ_PARTITION): the DDS partition of the client, one that the
// server serves (qtraj-server --partitions); unset: the default partition.
inline void add_partition_option(CLI::App* cmd, std::string& partition) {
  cmd->add_option("--partition", partition,
                  "DDS partition, e.g. the vehicle's fleet (a server's --partitions; default: $QTRAJ_PARTITION, "
                  "else the default partition)")
      ->envname("QTRAJ_PARTITION");
}

// Summary lines from a trajectory file's constraint reports (docs/task-format.md, trajectory
// file): each terminal point's distance to its target, the obstacles' smallest margins.
inline void print_constraint_summary(std::ostream& o, const nlohmann::json& traj) {
  char b[256];
  if (traj.contains("terminal_points"))
    for (const auto& t : traj["terminal_points"]) {
      if (!t.contains("error_node")) continue;
      std::snprintf(b, sizeof b, "end target  %s %.3e m from (%g, %g, %g) at the node",
                    t["point"].get<std::string>().c_str(), t["error_node"].get<double>(),
                    t["target"][0].get<double>(), t["target"][1].get<double>(),
                    t["target"][2].get<double>());
      o << b << "\n";
    }
  if (traj.contains("obstacles") && !traj["obstacles"].empty()) {
    double nodes = std::numeric_limits<double>::infinity(), samples = nodes;
    for (const auto& e : traj["obstacles"]) {
      if (e.contains("min_margin_nodes")) nodes = std::min(nodes, e["min_margin_nodes"].get<double>());
      if (e.contains("min_margin_samples")) samples = std::min(samples, e["min_margin_samples"].get<double>());
    }
    if (std::isfinite(nodes)) {
      std::snprintf(b, sizeof b, "obstacles   %zu, smallest margin %.3g at the nodes, %.3g on the samples\n",
                    traj["obstacles"].size(), nodes, samples);
      o << b;
    }
  }
}

}  // namespace qtraj::cli
