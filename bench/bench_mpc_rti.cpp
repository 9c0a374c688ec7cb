// bench_mpc_rti: the MPC session's real-time iteration in-process (no DDS, no pipe): the
// preparation and the feedback phase of each update of the paper's MPC task, closed loop on the
// model's own prediction (the plant is the plan), the gusts' task by default. Prints medians and
// p99 of each phase; asserts nothing. After each update, untimed, the independent path check
// (scan_path: ARKODE from every node, the obstacles on 1 kHz samples) of the update's window,
// which the service runs only on converged answers: the updates' statuses say MAX_ITERATIONS
// (one SQP iteration), so it prints what a vehicle flying them would fly.
//   --disturb V     the measured state is the prediction plus V m/s sideways and V/2 up (a gust's
//                   difference, so that the feedback has something to answer; default 0.02)
//   --feedback F    the task's mpc.feedback: advanced-step (its default) or qp
//
//   build/bench/bench_mpc_rti [--task tests/dds/tasks/mpc_quadrotor.json] [--updates 60] [--rounds 10]
//                             [--disturb 0.02] [--feedback advanced-step|qp]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "server/mpc_session.hpp"
#include "solver/trajectory_check.hpp"

using Clock = std::chrono::steady_clock;

static double pct(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size())))];
}

int main(int argc, char** argv) {
  std::string task = "tests/dds/tasks/mpc_quadrotor.json";
  int updates = 60, rounds = 10;
  double disturb = 0.02;
  std::string feedback;
  for (int i = 1; i < argc; i += 2) {
    const char* opt = argv[i];
    const char* val = i + 1 < argc ? argv[i + 1] : nullptr;
    if (val && !std::strcmp(opt, "--task")) task = val;
    else if (val && !std::strcmp(opt, "--updates")) updates = std::atoi(val);
    else if (val && !std::strcmp(opt, "--rounds")) rounds = std::atoi(val);
    else if (val && !std::strcmp(opt, "--disturb")) disturb = std::atof(val);
    else if (val && !std::strcmp(opt, "--feedback")) feedback = val;
    else {  // a misspelt option must not measure another task than the one asked for
      std::fprintf(stderr,
                   "bench_mpc_rti: %s: unknown, or without its value\nusage: bench_mpc_rti [--task FILE] "
                   "[--updates N] [--rounds N] [--disturb V] [--feedback advanced-step|qp]\n",
                   opt);
      return 2;
    }
  }
  if (updates < 1 || rounds < 1) {
    std::fprintf(stderr, "bench_mpc_rti: --updates and --rounds must be at least 1\n");
    return 2;
  }
  std::ifstream in(task[0] == '/' ? task : std::string(QTRAJ_SOURCE_DIR) + "/" + task);
  if (!in) {
    std::fprintf(stderr, "cannot read %s\n", task.c_str());
    return 2;
  }
  std::stringstream ss;
  ss << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(ss.str());
  if (!feedback.empty()) j["mpc"]["feedback"] = feedback;
  const std::string text = j.dump();
  std::vector<double> prep_ms, feed_ms;
  int ok = 0, prepared = 0, sensitivity = 0, total = 0;
  std::map<std::string, int> statuses;
  // The independent check of each update's window: its largest continuity defect, that of the
  // first interval (flown until the next update), the least dense obstacle margin (m).
  std::vector<double> defect_window, defect_first;
  double least_margin = qtraj::kInf;
  int checked = 0, check_failed = 0, first_inside = 0;
  for (int r = 0; r < rounds; ++r) {
    qtraj::MpcStep first;
    qtraj::MpcSession s(text, "", 0.0, {}, 0.0, 0, {}, &first);
    for (int k = 1; k <= updates; ++k) {
      const auto t0 = Clock::now();
      const bool p = s.prepare();
      const auto t1 = Clock::now();
      const double t = p ? s.prepared_time() : 0.2 * k;
      Eigen::VectorXd x0 = s.predicted_state();
      if (x0.size() > 8) {  // the quadrotor's vy, vz
        x0[7] += disturb;
        x0[8] += 0.5 * disturb;
      }
      const std::vector<double> x(x0.data(), x0.data() + x0.size());
      const auto t2 = Clock::now();
      const qtraj::MpcStep step = s.update(t, x, 0, 0.0, {});
      const auto t3 = Clock::now();
      prep_ms.push_back(1e3 * std::chrono::duration<double>(t1 - t0).count());
      feed_ms.push_back(1e3 * std::chrono::duration<double>(t3 - t2).count());
      ok += step.solution.status == qtraj::SolveStatus::kOk;
      ++statuses[qtraj::to_string(step.solution.status)];
      prepared += step.prepared;
      sensitivity += step.sensitivity;
      ++total;
      if (step.solution.x.rows() > 1) {
        const qtraj::PathReport rep = qtraj::scan_path(s.task().problem, step.solution, 1000.0);
        if (!rep.ok) {
          ++check_failed;
        } else {
          ++checked;
          defect_window.push_back(rep.max_continuity_defect);
          if (!rep.interval_defect.empty()) defect_first.push_back(rep.interval_defect[0]);
          least_margin = std::min(least_margin, rep.min_margin_dense_m);
          bool inside = false;
          for (int k = 0; k < rep.interval_min_h.cols(); ++k) inside = inside || rep.interval_min_h(0, k) < 0.0;
          first_inside += inside;
        }
      }
    }
  }
  std::printf("bench_mpc_rti %s (mpc.feedback %s, measured = predicted + %.3g m/s): %d updates (%d prepared, "
              "%d by the advanced step, %d OK)\n",
              task.c_str(), feedback.empty() ? "as the task" : feedback.c_str(), disturb, total, prepared, sensitivity, ok);
  for (const auto& [name, n] : statuses) std::printf("  status %s: %d\n", name.c_str(), n);
  std::printf("  preparation  p50 %.3f ms  p99 %.3f ms\n", pct(prep_ms, 0.5), pct(prep_ms, 0.99));
  std::printf("  feedback     p50 %.3f ms  p99 %.3f ms\n", pct(feed_ms, 0.5), pct(feed_ms, 0.99));
  std::printf("  independent check of %d windows (%d failed to integrate): continuity defect p50 %.2e max %.2e, "
              "first interval p50 %.2e max %.2e; ",
              checked, check_failed, pct(defect_window, 0.5), pct(defect_window, 1.0), pct(defect_first, 0.5),
              pct(defect_first, 1.0));
  if (least_margin < qtraj::kInf)
    std::printf("least dense obstacle margin %.4f m, first interval inside an obstacle in %d\n", least_margin,
                first_inside);
  else
    std::printf("no obstacles\n");
  return 0;
}
