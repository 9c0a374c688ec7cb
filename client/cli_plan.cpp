// `qtraj plan TASK -o OUT.json`: the task solved by a qtraj-server over DDS; the same
// trajectory file as `qtraj solve`, with progress while the server works.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>

#include "client/cli_common.hpp"
#include "client/cli_progress.hpp"
#include "client/qtraj_client.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj::cli {
namespace {

struct PlanCliOptions {
  std::string task_path, output_path, server;
  int domain = -1;
  std::string partition;
  double time_budget = 0.0, timeout = 0.0;
  int retries = 1, max_iterations = 0;
  bool quiet = false, no_progress = false;
};

bool read_text(const std::string& path, std::string* out) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  std::ostringstream ss;
  ss << f.rdbuf();
  *out = ss.str();
  return static_cast<bool>(f) || f.eof();
}

int run_plan(const PlanCliOptions& o) {
  std::string text;
  if (!read_text(o.task_path, &text)) {
    std::cerr << "qtraj plan: cannot read " << o.task_path << "\n";
    return kExitInvalid;
  }
  PlanOptions po;
  po.time_budget_s = o.time_budget;
  po.timeout_s = o.timeout;
  po.retries = o.retries;
  po.max_iterations = o.max_iterations;
  po.server_id = o.server;
  std::error_code ec;
  po.base_dir = std::filesystem::absolute(o.task_path, ec).parent_path().string();
  // Shown only on a terminal (client/cli_progress.hpp); the callback runs on the client's thread.
  auto progress = std::make_shared<ProgressLine>(!o.quiet && !o.no_progress);
  if (progress->enabled()) {
    po.on_progress = [progress](const PlanProgress& p) {
      char b[200];
      std::snprintf(b, sizeof b, "  iteration %4d  objective %.6e  infeasibility %.2e  %.2f s  (%s)",
                    p.iteration, p.objective, p.primal_infeasibility, p.elapsed_s, p.server_id.c_str());
      progress->show(b);
    };
  }
  PlanResult r;
  try {
    ClientOptions co;
    co.domain = o.domain;
    co.partition = o.partition;
    Client client(co);
    r = client.plan(text, po);
  } catch (const NoServerError& e) {
    std::cerr << "qtraj plan: " << e.what() << " (start one with qtraj-server; check --domain and CYCLONEDDS_URI)\n";
    return kExitError;
  } catch (const TimeoutError& e) {
    std::cerr << "qtraj plan: timeout: " << e.what() << "\n";
    return kExitError;
  } catch (const std::exception& e) {
    std::cerr << "qtraj plan: " << e.what() << "\n";
    return kExitError;
  }
  progress->clear();
  if (r.status == SolveStatus::kInvalidRequest) {
    std::cerr << "qtraj plan: invalid task " << o.task_path << ": " << r.message << "\n";
    return kExitInvalid;
  }
  if (!r.trajectory_json.empty()) {
    try {
      write_json_file(o.output_path, nlohmann::json::parse(r.trajectory_json));
    } catch (const std::exception& e) {
      std::cerr << "qtraj plan: " << e.what() << "\n";
      return kExitError;
    }
  }
  if (!o.quiet) {
    char b[512];
    std::snprintf(b, sizeof b,
                  "status      %s%s%s\niterations  %d   solve time %.3f s   queue %.3f s   round trip %.3f s\n"
                  "objective   %.6e   constraint violation %.3e\nT           %.6g s\n",
                  to_string(r.status), r.message.empty() ? "" : ": ", r.message.c_str(), r.iterations,
                  r.solve_time_s, r.queue_time_s, r.round_trip_s, r.objective, r.constraint_violation,
                  r.horizon_s);
    std::cout << "task        " << o.task_path << "\nserver      " << r.server_id << "  (request "
              << r.id.str() << ", " << r.attempts << " attempt" << (r.attempts == 1 ? "" : "s") << ")\n"
              << b;
    if (r.dense_check_rate_hz > 0) {  // the reply's own verification (PlanReply_ check fields)
      std::snprintf(b, sizeof b, "check       continuity defect %.3e", r.max_continuity_defect);
      std::cout << b;
      if (!r.obstacle_margin_nodes_m.empty()) {
        std::snprintf(b, sizeof b, ", smallest obstacle margin %.3g m at the nodes, %.3g m at %.0f Hz",
                      r.min_obstacle_margin_nodes_m, r.min_obstacle_margin_dense_m, r.dense_check_rate_hz);
        std::cout << b;
      }
      std::cout << "\n";
    }
    if (!r.trajectory_json.empty()) {
      try {
        print_constraint_summary(std::cout, nlohmann::json::parse(r.trajectory_json));
      } catch (const std::exception&) {
        // Written above already; a summary line is not worth failing the command.
      }
      std::cout << "output      " << o.output_path << "\n";
    }
    else std::cout << "output      none (no iterate)\n";
  }
  if (!is_success(r.status)) {
    std::cerr << "qtraj plan: " << to_string(r.status) << (r.message.empty() ? "" : ": " + r.message) << "\n";
    if (r.status == SolveStatus::kUnsafePath)
      std::cerr << "qtraj plan: the trajectory failed the independent check and must not be flown"
                << (r.trajectory_json.empty() ? "" : " (written for inspection: " + o.output_path + ")") << "\n";
    return r.status == SolveStatus::kBusy || r.status == SolveStatus::kInternalError ? kExitError : kExitNotSolved;
  }
  return kExitOk;
}

}  // namespace

void add_plan_command(CLI::App& app, int& exit_code) {
  auto o = std::make_shared<PlanCliOptions>();
  CLI::App* cmd = app.add_subcommand(
      "plan",
      "Solve a task file on a qtraj-server over DDS and write its trajectory file (as `solve`).\n"
      "Exit codes: 0 OK/ACCEPTABLE, 1 other solver status (UNSAFE_PATH included), 2 invalid task,\n"
      "3 no server, timeout, BUSY or error.");
  cmd->add_option("task", o->task_path, "task file (JSON, see docs/task-format.md)")->required();
  cmd->add_option("-o,--output", o->output_path, "trajectory file to write (JSON)")->required();
  cmd->add_option("--domain", o->domain, "DDS domain id (default: Cyclone's; CYCLONEDDS_URI applies)")
      ->check(CLI::Range(0, 232));
  add_partition_option(cmd, o->partition);
  cmd->add_option("--time-budget", o->time_budget, "s; the server stops there and returns TIME_LIMIT with the best iterate")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--timeout", o->timeout, "s to wait for a reply per attempt (default: budget + 30 s, or 600 s)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--retries", o->retries, "further attempts on other servers after a timeout (same request id)")
      ->check(CLI::Range(0, 16));
  cmd->add_option("--max-iterations", o->max_iterations, "NLP iteration limit (default: the task's)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--server", o->server, "send to this server id (default: the least-loaded live one)");
  cmd->add_flag("--no-progress", o->no_progress, "no live progress line (shown only on a terminal)");
  cmd->add_flag("-q,--quiet", o->quiet, "print no summary and no progress");
  cmd->callback([o, &exit_code] { exit_code = run_plan(*o); });
}

}  // namespace qtraj::cli
