// kill -9 mid-solve with two servers (issue 9: "lost 0, duplicated 0, failover time"), over
// loopback (deploy/cyclonedds-loopback.xml), domains QTRAJ_TEST_DOMAIN_BASE + 75..77.
//
// Each test submits a burst of plans that converge (tests/dds/tasks/failover.json, about a
// second each) to two servers, kills processes with SIGKILL while plans are being solved, and
// prints one row of the fault table:
//   fault | plans sent | answered | OK | lost | duplicated to the user | solved twice | failover
// "lost": a call that ended without an answer (exception); "duplicated to the user": an id
// answered twice (two results of one call are impossible by construction, so this counts ids
// seen twice across calls); "failover": from the kill to the last affected plan's answer.
// What is asserted is what happened (every plan answered OK, once); times are printed only.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "client/qtraj_client.hpp"
#include "dds_client_util.hpp"

namespace qtraj {
namespace {

using test::ServerProcess;
using test::Clock;

using test::on_domain;
using test::since;

struct Row {
  std::string fault;
  int sent = 0, answered = 0, ok = 0, lost = 0, duplicated = 0, solved_twice = 0;
  double failover_s = 0.0;
  std::map<std::string, int> by_server;
};

void print(const Row& r) {
  std::string servers;
  for (const auto& [s, n] : r.by_server) servers += (servers.empty() ? "" : ", ") + s + " " + std::to_string(n);
  std::printf("[ figures ] | %s | sent %d | answered %d | OK %d | lost %d | duplicated to the user %d | "
              "solved again %d | failover %.2f s | answered by: %s |\n",
              r.fault.c_str(), r.sent, r.answered, r.ok, r.lost, r.duplicated, r.solved_twice, r.failover_s,
              servers.c_str());
  std::fflush(stdout);
}

// Submits n plans, calls `fault` once a plan reports progress from server `victim`, collects.
template <class Fault>
Row run_burst(Client& client, int n, const std::string& victim, Fault fault, Clock::time_point* kill_time) {
  Row row;
  row.sent = n;
  std::atomic<bool> victim_busy{false};
  PlanOptions po;
  po.timeout_s = 60.0;
  po.retries = 1;
  po.on_progress = [&](const PlanProgress& p) {
    if (p.server_id == victim) victim_busy = true;
  };
  const std::string task = test::task_text("failover.json");
  std::vector<std::shared_ptr<PlanCall>> calls;
  for (int k = 0; k < n; ++k) calls.push_back(client.plan_async(task, po));
  const auto t0 = Clock::now();
  while (!victim_busy.load() && since(t0) < 30.0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  EXPECT_TRUE(victim_busy.load()) << "no plan ran on " << victim;
  *kill_time = Clock::now();
  fault();
  std::set<std::string> ids;
  for (auto& c : calls) {
    try {
      const PlanResult r = c->future().get();
      ++row.answered;
      row.ok += r.status == SolveStatus::kOk;
      EXPECT_EQ(r.status, SolveStatus::kOk) << r.id.str() << " from " << r.server_id << ": " << r.message;
      if (!ids.insert(r.id.str()).second) ++row.duplicated;
      ++row.by_server[r.server_id];
      if (r.server_id != victim || r.message.find("respawned worker") != std::string::npos)
        row.failover_s = std::max(row.failover_s, since(*kill_time));
    } catch (const std::exception& e) {
      ++row.lost;
      ADD_FAILURE() << "lost: " << e.what();
    }
  }
  return row;
}

TEST(DdsFailover, WorkersKilledMidSolveTheirPlansAreSolvedAgainAndAnsweredOnce) {
  const int d = test::domain_for(75);
  ServerProcess east(d, "east", {"--workers", "2"});
  ServerProcess west(d, "west", {"--workers", "2"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(2, 10.0), 2);
  Clock::time_point kill_time;
  int killed = 0;
  Row row = run_burst(client, 6, "east", [&] {
    for (pid_t w : east.workers()) killed += ::kill(w, SIGKILL) == 0;
  }, &kill_time);
  row.fault = "kill -9 of east's " + std::to_string(killed) + " workers mid-solve";
  test::log_contains(east, "plan id=");
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // the last log lines
  const std::string logs = east.log() + west.log();
  row.solved_twice = test::count_occurrences(east.log(), "again on the respawned worker");
  print(row);
  EXPECT_GE(killed, 1);
  EXPECT_GE(row.solved_twice, 1) << "no plan was running on a killed worker:\n" << east.log();
  EXPECT_EQ(row.answered, row.sent);
  EXPECT_EQ(row.ok, row.sent);
  EXPECT_EQ(row.lost, 0);
  EXPECT_EQ(row.duplicated, 0);
  // Each plan answered by exactly one server: one reply log line per id over both logs.
  EXPECT_EQ(test::count_occurrences(logs, "plan id="), row.sent) << logs;
  // The pool respawned the killed workers and still serves.
  EXPECT_TRUE(test::log_contains(east, "respawning"));
}

TEST(DdsFailover, ServerKilledMidSolveItsPlansAreAnsweredByTheOtherServerOnce) {
  const int d = test::domain_for(76);
  auto east = std::make_unique<ServerProcess>(d, "east", std::vector<std::string>{"--workers", "2"});
  ServerProcess west(d, "west", {"--workers", "2"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(2, 10.0), 2);
  Clock::time_point kill_time;
  Row row = run_burst(client, 6, "east", [&] { east->kill_hard(); }, &kill_time);
  row.fault = "kill -9 of server east (and its workers) mid-solve";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  print(row);
  EXPECT_EQ(row.answered, row.sent);
  EXPECT_EQ(row.ok, row.sent);
  EXPECT_EQ(row.lost, 0);
  EXPECT_EQ(row.duplicated, 0);
  EXPECT_GE(row.by_server["west"], row.sent / 2) << "the retried plans were not answered by west";
  // west solved each of its plans once (the retried ones under their same request ids).
  EXPECT_EQ(test::count_occurrences(west.log(), "plan id="), row.by_server["west"]) << west.log();
}

// A plan canceled by its client and then killed (SIGKILL) before its worker read the cancel is
// answered CANCELED: it is not run again on the respawned worker (the cancel word in the dead
// worker's shared page is gone; the pool keeps it).
TEST(DdsFailover, ACanceledPlanWhoseWorkerIsKilledIsNotRunAgain) {
  const int d = test::domain_for(77);
  ServerProcess server(d, "solo", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.timeout_s = 60.0;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(test::task_text("slow.json"), po);
  const auto t0 = Clock::now();
  while (!running.load() && since(t0) < 30.0) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  ASSERT_TRUE(running.load());
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGSTOP);  // it cannot read the cancel word now
  call->cancel();
  ASSERT_TRUE(test::log_contains(server, " delivered", 10.0)) << server.log();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the cancel reached the pool
  ::kill(workers[0], SIGKILL);
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kCanceled) << r.message;
  EXPECT_NE(r.message.find("killed"), std::string::npos) << r.message;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(test::count_occurrences(server.log(), "again on the respawned worker"), 0) << server.log();
  // The respawned worker serves the next plan.
  EXPECT_EQ(client.plan(test::task_text("quick.json")).status, SolveStatus::kOk);
}

}  // namespace
}  // namespace qtraj
