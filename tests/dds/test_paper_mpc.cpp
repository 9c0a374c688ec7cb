// The paper's MPC experiments through the service (issue 8, issue 11): a real qtraj-server on its
// own loopback domain, `qtraj mpc` runs the closed loop under the task's wind gusts.
//   V.C.2 MPC past obstacles (examples/paper/quadrotor_mpc_obstacles.json): the executed path
//     must stay outside every obstacle. The run file samples the executed path at 10 points per
//     control period (50 Hz); between two samples dt apart the vehicle moves at most v_max dt, so
//     the path is outside a sphere when every sample is farther than v_max dt / 2 from its surface
//     (v_max: the largest sampled speed, with a factor 2 of slack for the speed between samples).
//   V.B.3 MPC with wind gusts (examples/paper/quadrotor_mpc_gusts.json): the same loop without the
//     gusts is the reference; the gusty run flies the calm path until the first gust, each gust
//     pushes the vehicle along its force, and the loop brings it back to the goal.
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "tests/dds/dds_test_util.hpp"

using namespace qtraj;

TEST(PaperMpc, ExecutedPathUnderGustsStaysOutsideTheObstacles) {
  const int d = test::domain_for(52);
  test::ServerProcess server(d, "paper-mpc", {"--workers", "1"});
  const std::string task_file = std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_mpc_obstacles.json";
  const std::string run_file = "paper_mpc_run_" + std::to_string(getpid()) + ".json";
  const std::string cmd = std::string(QTRAJ_CLI_PATH) + " mpc " + task_file + " --domain " + std::to_string(d) +
                          " --timeout 5 -q -o " + run_file;
  // qtraj mpc waits for a live server itself; exit 0: every update answered.
  ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd << "\n" << server.log();
  const nlohmann::json task = nlohmann::json::parse(test::read_file(task_file));
  const nlohmann::json run = nlohmann::json::parse(test::read_file(run_file));
  std::remove(run_file.c_str());
  ASSERT_EQ(run["format"], "qtraj-mpc-run-1");
  ASSERT_GE(task["mpc"]["disturbances"].size(), 1u);
  const double period = run["control_period"].get<double>();
  EXPECT_GE(run["updates"].size(), static_cast<size_t>(task["mpc"]["duration"].get<double>() / period) - 2);
  for (const auto& u : run["updates"]) {
    const std::string st = u["status"].get<std::string>();
    EXPECT_TRUE(st == "OK" || st == "ACCEPTABLE" || st == "MAX_ITERATIONS") << "update at t = " << u["t"] << ": " << st;
  }
  const auto& ts = run["samples"]["t"];
  const auto& xs = run["samples"]["x"];
  ASSERT_GT(ts.size(), 100u);
  double v_max = 0.0, dt = 0.0;
  for (size_t k = 0; k < xs.size(); ++k) {
    const Eigen::Vector3d v(xs[k][6].get<double>(), xs[k][7].get<double>(), xs[k][8].get<double>());
    v_max = std::max(v_max, v.norm());
    if (k > 0) dt = std::max(dt, ts[k].get<double>() - ts[k - 1].get<double>());
  }
  const double slack = 2.0 * v_max * dt / 2.0;
  ASSERT_EQ(task["obstacles"].size(), 2u);
  for (const auto& o : task["obstacles"]) {
    const Eigen::Vector3d c(o["center"][0].get<double>(), o["center"][1].get<double>(), o["center"][2].get<double>());
    const double r = o["radius"].get<double>();
    double closest = 1e300, when = 0.0;
    for (size_t k = 0; k < xs.size(); ++k) {
      const Eigen::Vector3d p(xs[k][0].get<double>(), xs[k][1].get<double>(), xs[k][2].get<double>());
      if ((p - c).norm() - r < closest) {
        closest = (p - c).norm() - r;
        when = ts[k].get<double>();
      }
    }
    std::printf("[ mpc      ] %s: executed path %.3f m outside at t = %.2f s (between-sample bound %.3f m)\n",
                o["name"].get<std::string>().c_str(), closest, when, slack);
    EXPECT_GT(closest, slack) << o["name"];
  }
  // The closed loop reaches the goal (the terminal position of the task) despite the gusts.
  EXPECT_LT(run["final_position_error_m"].get<double>(), 0.05);
}

namespace {

// Runs `qtraj mpc` on a task file against the server on domain d; returns the run file.
nlohmann::json run_mpc(int d, const std::string& task_file, const std::string& tag) {
  const std::string run_file = "paper_mpc_" + tag + "_" + std::to_string(getpid()) + ".json";
  const std::string cmd = std::string(QTRAJ_CLI_PATH) + " mpc " + task_file + " --domain " + std::to_string(d) +
                          " --timeout 5 -q -o " + run_file;
  const int rc = std::system(cmd.c_str());
  EXPECT_EQ(rc, 0) << cmd;  // 0: every update answered
  if (rc != 0) return nlohmann::json();
  nlohmann::json run = nlohmann::json::parse(test::read_file(run_file));
  std::remove(run_file.c_str());
  return run;
}

Eigen::Vector3d position(const nlohmann::json& x) {
  return Eigen::Vector3d(x[0].get<double>(), x[1].get<double>(), x[2].get<double>());
}

}  // namespace

TEST(PaperMpc, GustsPushTheVehicleAlongTheirForceAndItReturnsToTheGoal) {
  const int d = test::domain_for(53);
  test::ServerProcess server(d, "paper-mpc-gusts", {"--workers", "1"});
  const std::string task_file = std::string(QTRAJ_SOURCE_DIR) + "/examples/paper/quadrotor_mpc_gusts.json";
  nlohmann::json task = nlohmann::json::parse(test::read_file(task_file));
  const nlohmann::json gusts = task["mpc"]["disturbances"];
  ASSERT_GE(gusts.size(), 1u);
  // The reference: the same task in calm air.
  task["mpc"]["disturbances"] = nlohmann::json::array();
  const std::string calm_file = "paper_mpc_calm_task_" + std::to_string(getpid()) + ".json";
  std::ofstream(calm_file) << task.dump();
  const nlohmann::json gusty = run_mpc(d, task_file, "gusty");
  const nlohmann::json calm = run_mpc(d, calm_file, "calm");
  std::remove(calm_file.c_str());
  ASSERT_FALSE(gusty.is_null() || calm.is_null()) << server.log();
  ASSERT_EQ(gusty["disturbances"], gusts);
  for (const nlohmann::json* run : {&gusty, &calm})
    for (const auto& u : (*run)["updates"]) {
      const std::string st = u["status"].get<std::string>();
      EXPECT_TRUE(st == "OK" || st == "ACCEPTABLE" || st == "MAX_ITERATIONS") << "update at t = " << u["t"] << ": " << st;
    }
  const std::vector<double> t = gusty["samples"]["t"].get<std::vector<double>>();
  ASSERT_EQ(t, calm["samples"]["t"].get<std::vector<double>>());
  ASSERT_GT(t.size(), 100u);
  // Offset of the gusty run from the calm one at a sample time.
  const auto offset = [&](double when) {
    size_t k = 0;
    while (k + 1 < t.size() && t[k + 1] <= when + 1e-9) ++k;
    return Eigen::Vector3d(position(gusty["samples"]["x"][k]) - position(calm["samples"]["x"][k]));
  };
  // Until the first gust both runs fly the same path (the gusts are the only difference).
  const double first = gusts[0]["start"].get<double>();
  double before = 0.0, largest = 0.0;
  for (size_t k = 0; k < t.size(); ++k) {
    const double dev = (position(gusty["samples"]["x"][k]) - position(calm["samples"]["x"][k])).norm();
    if (t[k] <= first) before = std::max(before, dev);
    largest = std::max(largest, dev);
  }
  std::printf("[ gusts    ] gusty run off the calm one: %.2e m before t = %.1f s, %.3f m at most\n", before, first,
              largest);
  EXPECT_LT(before, 1e-3);
  // Each gust moves the vehicle along its force (relative to the calm run) while it blows.
  for (const auto& g : gusts) {
    const double t0 = g["start"].get<double>(), t1 = g["end"].get<double>();
    const Eigen::Vector3d f = position(g["force"]);
    const double push = (offset(t1) - offset(t0)).dot(f.normalized());
    std::printf("[ gusts    ] %.1f N over [%.1f, %.1f] s pushes the vehicle %.3f m along the force\n", f.norm(), t0, t1,
                push);
    EXPECT_GT(push, 0.02) << "gust over [" << t0 << ", " << t1 << "] s";
  }
  // The closed loop brings it back: at the end both runs are at the goal.
  std::printf("[ gusts    ] final distance to the goal %.4f m (calm %.4f m); update latency p50 %.1f ms\n",
              gusty["final_position_error_m"].get<double>(), calm["final_position_error_m"].get<double>(),
              1e3 * gusty["latency_s"]["p50"].get<double>());
  EXPECT_LT(gusty["final_position_error_m"].get<double>(), 0.05);
  EXPECT_LT(calm["final_position_error_m"].get<double>(), 0.05);
}
