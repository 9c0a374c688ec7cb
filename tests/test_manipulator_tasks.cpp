// The aerial manipulator's example tasks (examples/paper/manipulator_*.json): each solves with the
// default method, passes the independent check (re-integration by the reference integrator,
// bounds, boundary conditions), and its end effector does what the task asks. The errors are
// measured on the trajectory file's dense samples (reference integration from each node), not on
// the solver's own nodes, and printed:
//   reach        distance to the target of its terminal point constraint at T;
//   pick/place   distance to each time window's target at its (free) centre time;
//   drag/crank   RMS and max distance to the reference path over the active window.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <ostream>
#include <string>

#include "solver/solve.hpp"
#include "solver/trajectory_check.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

using namespace qtraj;

namespace {

struct Case {
  const char* file;
  double max_window_error;    // m, each time window's target at its centre time
  double max_tracking_error;  // m, max over the active window of each point-tracking term
  bool reach = false;         // the reach task: a terminal point constraint on the end effector
};
// GoogleTest would otherwise print the raw bytes of a Case, its padding after `reach` included
// (uninitialised memory to valgrind).
void PrintTo(const Case& c, std::ostream* os) { *os << c.file; }

Eigen::Vector3d sample_point(const nlohmann::json& samples, size_t k) {
  return {samples[k][0].get<double>(), samples[k][1].get<double>(), samples[k][2].get<double>()};
}

size_t nearest_sample(const nlohmann::json& t, double time) {
  size_t best = 0;
  for (size_t k = 1; k < t.size(); ++k)
    if (std::abs(t[k].get<double>() - time) < std::abs(t[best].get<double>() - time)) best = k;
  return best;
}

void solve_and_measure(const Case& c) {
  const std::string path = std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/" + c.file;
  const Task task = load_task_file(path);
  const OcpProblem& p = task.problem;
  const Solution s = solve(p);
  ASSERT_TRUE(is_success(s.status)) << c.file << ": " << to_string(s.status) << " " << s.message;
  const CheckReport r = check_solution(p, s);
  ASSERT_TRUE(r.ok) << r.message;
  const bool adaptive = p.integrator.type == IntegratorType::kCvodes;
  std::printf("[ check    ] %-32s %-6s iter %4d  %.3f s  obj %.6e  continuity %.2e (interval %d)  "
              "bounds %.1e  boundary %.1e\n",
              c.file, adaptive ? "cvodes" : "rk4", s.iterations, s.solve_time_s, s.objective,
              r.max_continuity_error, r.worst_interval, r.max_bound_violation,
              r.max_boundary_violation);
  EXPECT_LT(r.max_continuity_error, adaptive ? 1e-6 : 1e-4) << c.file;
  EXPECT_LT(r.max_bound_violation, 1e-7) << c.file;
  EXPECT_LT(r.max_boundary_violation, 1e-7) << c.file;
  EXPECT_LT(s.constraint_violation, 1e-6) << c.file;

  const nlohmann::json out = trajectory_to_json(task, s);
  ASSERT_TRUE(out.contains("end_effector"));
  const auto& ts = out["samples"]["t"];
  const auto& ee = out["end_effector"]["samples"];
  ASSERT_FALSE(out["samples"].contains("error")) << out["samples"]["error"];
  ASSERT_EQ(ee.size(), ts.size());
  ASSERT_EQ(out["end_effector"]["nodes"].size(), static_cast<size_t>(p.intervals + 1));
  EXPECT_EQ(out["model_parameters"]["urdf"], "models/urdf/ur5.urdf");
  EXPECT_EQ(out["model_parameters"]["arm_mount"].size(), 6u);
  ASSERT_EQ(out["model_parameters"]["J_q"].size(), 3u);
  EXPECT_EQ(out["model_parameters"]["J_q"][2].get<double>(), out["model_parameters"]["Jzz"].get<double>());
  for (const char* k : {"m_q", "d", "Cf", "Cm", "J_mot", "K_red", "gravity"})
    EXPECT_TRUE(out["model_parameters"].contains(k)) << k;

  if (c.reach) {
    ASSERT_EQ(p.terminal_points.size(), 1u);
    const Eigen::Vector3d target = p.terminal_points[0].target;
    const double e = (sample_point(ee, ee.size() - 1) - target).norm();
    const double d = (sample_point(ee, 0) - target).norm();
    std::printf("[ error    ] %-32s reach: end effector %.2e m from the target at T (started %.3f m "
                "away; independent check %.2e m)\n",
                c.file, e, d, r.max_terminal_point_error);
    EXPECT_GT(d, 4.9);
    EXPECT_LT(e, 1e-5);
    ASSERT_EQ(out["terminal_points"].size(), 1u);
    EXPECT_EQ(out["terminal_points"][0]["point"], "end_effector");
    EXPECT_NEAR(out["terminal_points"][0]["error_node"].get<double>(), e, 1e-12);
    EXPECT_LT(r.max_terminal_point_error, 1e-4);  // the RK4 discretisation error, as continuity
  }
  for (size_t i = 0; i < p.cost.time_windows.size(); ++i) {
    const TimeWindowCost& w = p.cost.time_windows[i];
    const double tc = w.free_index >= 0 ? s.free_parameters[w.free_index] : w.center_time;
    const size_t k = nearest_sample(ts, tc);
    const double e = (sample_point(ee, k) - w.target).norm();
    const std::string what = w.free_index >= 0 ? p.free_parameters[w.free_index].name : "t";
    std::printf("[ error    ] %-32s window %zu at %s = %.3f s: end effector %.4f m from the target\n",
                c.file, i, what.c_str(), tc, e);
    EXPECT_LT(e, c.max_window_error) << c.file << " window " << i;
    // The trajectory file names the target and its solved time, for the figures.
    ASSERT_GT(out["targets"].size(), i);
    const auto& tg = out["targets"][i];
    EXPECT_EQ(tg["kind"], "time_window");
    EXPECT_EQ(tg["point"], "end_effector");
    EXPECT_EQ(tg["time"].get<double>(), tc);
    for (int a = 0; a < 3; ++a) EXPECT_EQ(tg["target"][a].get<double>(), w.target[a]);
  }
  for (size_t i = 0; i < p.cost.point_tracking.size(); ++i) {
    const PointTrackingCost& k = p.cost.point_tracking[i];
    double sum = 0.0, worst = 0.0;
    int n = 0;
    for (size_t j = 0; j < ts.size(); ++j) {
      const double t = ts[j].get<double>();
      if (t < k.active_from || t > k.active_to) continue;
      double ref[3], ref_dot[3];
      tracking_reference(k, t, ref, ref_dot);
      const double e = (sample_point(ee, j) - Eigen::Vector3d(ref[0], ref[1], ref[2])).norm();
      sum += e * e;
      worst = std::max(worst, e);
      ++n;
    }
    ASSERT_GT(n, 0);
    std::printf("[ error    ] %-32s tracking %zu over [%.2f, %.2f] s: RMS %.4f m, max %.4f m (%d samples)\n",
                c.file, i, std::max(k.active_from, 0.0), std::min(k.active_to, s.horizon),
                std::sqrt(sum / n), worst, n);
    EXPECT_LT(worst, c.max_tracking_error) << c.file << " tracking " << i;
    // The trajectory file's sampled reference: the same r(t) over the active span.
    const size_t ti = p.cost.time_windows.size() + i;
    ASSERT_GT(out["targets"].size(), ti);
    const auto& tg = out["targets"][ti];
    EXPECT_EQ(tg["kind"], "tracking");
    ASSERT_EQ(tg["t"].size(), tg["reference"].size());
    ASSERT_GE(tg["t"].size(), 2u);
    EXPECT_DOUBLE_EQ(tg["t"].front().get<double>(), std::max(k.active_from, 0.0));
    EXPECT_DOUBLE_EQ(tg["t"].back().get<double>(), std::min(k.active_to, s.horizon));
    for (size_t j = 0; j < tg["t"].size(); j += 7) {
      double ref[3], ref_dot[3];
      tracking_reference(k, tg["t"][j].get<double>(), ref, ref_dot);
      for (int a = 0; a < 3; ++a) EXPECT_NEAR(tg["reference"][j][a].get<double>(), ref[a], 1e-12);
    }
  }
  if (p.cost.time_windows.empty() && p.cost.point_tracking.empty()) {
    EXPECT_TRUE(out["targets"].empty());
  }
}

}  // namespace

class ManipulatorExample : public ::testing::TestWithParam<Case> {};

TEST_P(ManipulatorExample, SolvesPassesTheCheckAndReachesItsTargets) { solve_and_measure(GetParam()); }

INSTANTIATE_TEST_SUITE_P(
    Paper, ManipulatorExample,
    ::testing::Values(Case{"manipulator_reach_5m.json", 0.02, 0.0, true},
                      // SQP with the point costs' Gauss-Newton Hessian at tol 1e-8: pick 3.5 mm,
                      // place 0.8 mm; drag max 6.1 cm, crank max 3.6 cm (the cost's optimum).
                      Case{"manipulator_pick_place.json", 0.01, 0.0},
                      Case{"manipulator_drag.json", 0.0, 0.07},
                      Case{"manipulator_crank.json", 0.0, 0.05}),
    [](const auto& info) {
      std::string n = info.param.file;
      return n.substr(0, n.find('.'));
    });
