// MPC past obstacles through the service (examples/paper/quadrotor_mpc_obstacles.json, issue 8):
// a real qtraj-server on its own loopback domain, `qtraj mpc` runs the closed loop under the
// task's wind gusts, and the executed path in the run file must stay outside every obstacle.
// The run file samples the executed path at 10 points per control period (50 Hz); between two
// samples dt apart the vehicle moves at most v_max dt, so the path is outside a sphere when every
// sample is farther than v_max dt / 2 from its surface (v_max: the largest sampled speed, with a
// factor 2 of slack for the speed between samples).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "tests/dds/dds_test_util.hpp"

using namespace qtraj;

TEST(PaperMpc, ExecutedPathUnderGustsStaysOutsideTheObstacles) {
  const int d = test::domain_for(30);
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
