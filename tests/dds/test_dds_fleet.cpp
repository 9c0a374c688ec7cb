// Fleet separation on a shared server (server/fleet.hpp): two vehicles of one fleet whose
// straight flights cross at the same place and time. Planned alone they come closer than their
// radii allow; planned through one server with the fleet named, the second keeps the distance at
// every 1 kHz sample of both trajectories (re-integrated, as each trajectory file samples it).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>

#include "client/qtraj_client.hpp"
#include "dds_test_util.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;
using test::ServerProcess;

constexpr double kRadius = 0.5;  // each vehicle's

std::string crossing(const std::vector<double>& from, const std::vector<double>& to, const json& fleet) {
  json patch = {{"horizon", {{"T", 8.0}, {"intervals", 20}}},
                {"initial_state", {{"base", "hover"}, {"position", from}}},
                {"terminal_state", {{"base", "hover"}, {"constrain", "all"}, {"position", to}}},
                {"solver", {{"method", "sqp"}, {"hessian", "gauss-newton"}, {"tol", 1e-8}, {"max_iter", 300}}},
                {"output", {{"sample_rate", 1000}}}};
  if (!fleet.is_null()) patch["fleet"] = fleet;
  return test::patched_task("quick.json", patch);
}

// Smallest distance between two trajectory files' vehicle positions at their common sample
// times (both start at the same fleet time and sample at 1 kHz).
double closest(const json& a, const json& b) {
  const auto& ta = a["samples"]["t"];
  const auto& tb = b["samples"]["t"];
  double worst = 1e300;
  size_t i = 0, k = 0;
  while (i < ta.size() && k < tb.size()) {
    const double t1 = ta[i].get<double>(), t2 = tb[k].get<double>();
    if (std::abs(t1 - t2) < 1e-9) {
      double d2 = 0.0;
      for (int c = 0; c < 3; ++c) {
        const double e = a["samples"]["x"][i][c].get<double>() - b["samples"]["x"][k][c].get<double>();
        d2 += e * e;
      }
      worst = std::min(worst, std::sqrt(d2));
      ++i;
      ++k;
    } else if (t1 < t2) {
      ++i;
    } else {
      ++k;
    }
  }
  return worst;
}

TEST(DdsFleet, SecondVehicleKeepsItsDistanceFromTheFirst) {
  const int d = test::domain_for(60);
  ServerProcess server(d, "fleet", {"--workers", "1"});
  ClientOptions o;
  o.domain = d;
  o.discovery_timeout_s = 10.0;
  Client client(o);
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  const double start =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count() + 60.0;
  auto tag = [&](const char* vehicle) {
    return json{{"name", "alpha"}, {"vehicle", vehicle}, {"radius", kRadius}, {"start_time", start}};
  };
  const PlanResult a = client.plan(crossing({0, 0, 0}, {10, 0, 0}, tag("a")));
  ASSERT_EQ(a.status, SolveStatus::kOk) << a.message;
  EXPECT_NE(a.message.find("planned around no other live vehicle"), std::string::npos) << a.message;
  // Alone (no fleet named): the crossing flight meets the first at the middle.
  const PlanResult alone = client.plan(crossing({5, -5, 0}, {5, 5, 0}, json()));
  ASSERT_EQ(alone.status, SolveStatus::kOk) << alone.message;
  const json ja = json::parse(a.trajectory_json);
  const double d_alone = closest(ja, json::parse(alone.trajectory_json));
  // With the fleet named: planned around "a".
  const PlanResult b = client.plan(crossing({5, -5, 0}, {5, 5, 0}, tag("b")));
  ASSERT_EQ(b.status, SolveStatus::kOk) << b.message;
  EXPECT_NE(b.message.find("planned around a"), std::string::npos) << b.message;
  const json jb = json::parse(b.trajectory_json);
  ASSERT_TRUE(jb.contains("fleet"));
  EXPECT_EQ(jb["fleet"]["considered"], json::array({"a"}));
  EXPECT_GE(jb["samples"]["t"].size(), 8000u);
  const double d_fleet = closest(ja, jb);
  std::printf("[ fleet    ] closest approach: planned alone %.3f m, planned as a fleet %.6f m (radii %.1f m)\n",
              d_alone, d_fleet, 2 * kRadius);
  EXPECT_LT(d_alone, 2 * kRadius);
  EXPECT_GE(d_fleet, 2 * kRadius - 1e-6);
  // Another fleet is not affected by alpha's plans.
  json other = tag("c");
  other["name"] = "beta";
  const PlanResult c = client.plan(crossing({5, -5, 0}, {5, 5, 0}, other));
  ASSERT_EQ(c.status, SolveStatus::kOk) << c.message;
  EXPECT_NE(c.message.find("planned around no other live vehicle"), std::string::npos) << c.message;
  // A bad fleet section is refused with the field named.
  json bad = tag("d");
  bad["radius"] = -1;
  const PlanResult e = client.plan(crossing({0, 0, 0}, {1, 0, 0}, bad));
  EXPECT_EQ(e.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(e.message.find("fleet.radius"), std::string::npos) << e.message;
}

}  // namespace
}  // namespace qtraj
