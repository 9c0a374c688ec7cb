// Integration tests of the DDS service over loopback (deploy/cyclonedds-loopback.xml): real
// qtraj-server processes with worker processes, the client library, one DDS domain per test.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <thread>

#include "client/qtraj_client.hpp"
#include "dds_client_util.hpp"
#include "idl/qtraj_dds.hpp"
#include "solver/solve.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

using test::ServerProcess;
using test::task_text;
using test::Clock;
using json = nlohmann::json;

using test::on_domain;
using test::since;

// Polls `cond` every 10 ms for up to timeout_s; true once it holds (a guard against hanging,
// not a timed assertion: the figures asserted are what happened, not how fast).
template <class Cond>
bool eventually(Cond cond, double timeout_s = 10.0) {
  for (const auto t0 = Clock::now(); since(t0) < timeout_s; std::this_thread::sleep_for(std::chrono::milliseconds(10)))
    if (cond()) return true;
  return cond();
}

// A second DDS participant on the domain, written with the raw contract (not qtraj::Client):
// what a hostile or buggy participant can send.
struct OtherParticipant {
  explicit OtherParticipant(int domain) : pp(dds::make_participant(domain)), topics(pp.get()) {}
  dds::Entity writer(dds_entity_t topic, dds::QosKind kind = dds::QosKind::kRequestReply) {
    return dds::make_writer(pp.get(), topic, kind);
  }
  static bool matched(dds_entity_t writer, uint32_t readers) {
    return eventually([&] {
      dds_publication_matched_status_t st{};
      return dds_get_publication_matched_status(writer, &st) == DDS_RETCODE_OK && st.current_count >= readers;
    });
  }
  dds::Entity pp;
  dds::Topics topics;
};

TEST(DdsService, PlanRoundTripMatchesInProcessSolve) {
  const int d = test::domain_for(0);
  ServerProcess server(d, "rt", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<int> progress{0};
  PlanOptions po;
  po.on_progress = [&](const PlanProgress& p) {
    EXPECT_EQ(p.server_id, "rt");
    ++progress;
  };
  const PlanResult r = client.plan(task_text("quick.json"), po);
  EXPECT_EQ(r.status, SolveStatus::kOk) << r.message;
  EXPECT_EQ(r.server_id, "rt");
  EXPECT_EQ(r.id.client_id, client.client_id());
  EXPECT_GT(r.iterations, 0);
  EXPECT_GE(progress.load(), 1);
  ASSERT_FALSE(r.trajectory_json.empty());
  const json remote = json::parse(r.trajectory_json);
  EXPECT_EQ(remote["format"], "qtraj-trajectory-1");

  // The same task solved in-process (what `qtraj solve` does) gives the same nodes.
  const Task task = parse_task_text(task_text("quick.json"), "");
  const json local = trajectory_to_json(task, solve(task.problem));
  ASSERT_EQ(remote["nodes"]["x"].size(), local["nodes"]["x"].size());
  for (size_t j = 0; j < local["nodes"]["x"].size(); ++j)
    for (size_t i = 0; i < local["nodes"]["x"][j].size(); ++i)
      EXPECT_NEAR(remote["nodes"]["x"][j][i].get<double>(), local["nodes"]["x"][j][i].get<double>(), 1e-9);
  EXPECT_EQ(remote["solver"]["iterations"], local["solver"]["iterations"]);
  // The reply's check figures are the trajectory file's "check" section (0 without one).
  if (remote.contains("check")) {
    const json& c = remote["check"];
    EXPECT_EQ(r.dense_check_rate_hz, c["rate_hz"].get<double>());
    EXPECT_EQ(r.max_continuity_defect, c["max_continuity_defect"].get<double>());
    EXPECT_EQ(r.obstacle_margin_nodes_m.size(), c.value("obstacles", json::array()).size());
  } else {
    EXPECT_EQ(r.dense_check_rate_hz, 0.0);
    EXPECT_EQ(r.max_continuity_defect, 0.0);
  }
  EXPECT_TRUE(r.obstacle_margin_nodes_m.empty());  // quick.json has no obstacles
  EXPECT_TRUE(r.obstacle_margin_dense_m.empty());
  EXPECT_EQ(r.min_obstacle_margin_nodes_m, 0.0);
  EXPECT_EQ(client.duplicates_dropped(), 0u);
  EXPECT_EQ(client.foreign_replies_dropped(), 0u);
  EXPECT_TRUE(test::log_contains(server, "plan id=" + r.id.str() + " task=dds_quick status=OK"));
}

TEST(DdsService, SeveralClientsEachGetTheirOwnReplies) {
  const int d = test::domain_for(1);
  ServerProcess server(d, "multi", {"--workers", "2"});
  constexpr int kClients = 3, kEach = 3;
  std::vector<std::thread> threads;
  std::atomic<int> ok{0}, wrong{0};
  for (int c = 0; c < kClients; ++c) {
    threads.emplace_back([&, c] {
      Client client(on_domain(d));
      std::vector<std::pair<double, std::shared_ptr<PlanCall>>> calls;
      for (int k = 0; k < kEach; ++k) {
        const double goal = 1.0 + c + 0.5 * k;  // a different end point per request
        calls.emplace_back(goal, client.plan_async(test::patched_task(
                                     "quick.json", {{"terminal_state", {{"position", {goal, 0, 0}}}}})));
      }
      for (auto& [goal, call] : calls) {
        const PlanResult r = call->future().get();
        if (r.trajectory_json.empty()) {
          ADD_FAILURE() << to_string(r.status) << ": " << r.message;
          ++wrong;
          continue;
        }
        const json t = json::parse(r.trajectory_json);
        const double x_end = t["nodes"]["x"].back()[0].get<double>();
        if (r.status == SolveStatus::kOk && r.id.client_id == client.client_id() &&
            r.id.sequence == call->id().sequence && std::abs(x_end - goal) < 1e-6)
          ++ok;
        else
          ++wrong;
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), kClients * kEach);
  EXPECT_EQ(wrong.load(), 0);
}

TEST(DdsService, MpcSessionLifecycle) {
  const int d = test::domain_for(2);
  ServerProcess server(d, "mpc", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  const std::string task = task_text("mpc_quadrotor.json");
  MpcPlan plan = client.mpc_open("uav1", task, 0.0);
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  EXPECT_EQ(plan.nx, 16);
  EXPECT_EQ(plan.nu, 4);
  EXPECT_EQ(plan.intervals, 20);
  EXPECT_NEAR(plan.interval_s, 0.4, 1e-12);
  EXPECT_EQ(plan.states.size(), 21u * 16u);
  // The cold OPEN converges (it stopped at MAX_ITERATIONS before the SQP's KKT test), and the
  // reply carries the plan's feedback gains, J x nu x nx.
  EXPECT_EQ(plan.status, SolveStatus::kOk) << plan.message;
  ASSERT_EQ(plan.feedback_gains.size(), 20u * 4u * 16u);
  double largest_gain = 0.0;
  for (double k : plan.feedback_gains) {
    ASSERT_TRUE(std::isfinite(k));
    largest_gain = std::max(largest_gain, std::abs(k));
  }
  EXPECT_GT(largest_gain, 0.0);
  const double cold = plan.solve_time_s;
  // Feed back the predicted state 0.2 s ahead, as a perfect plant would measure it.
  std::vector<double> solve_times;
  for (int k = 1; k <= 5; ++k) {
    std::vector<double> x(16);
    for (int i = 0; i < 16; ++i) x[i] = 0.5 * (plan.states[i] + plan.states[16 + i]);
    plan = client.mpc_update("uav1", 0.2 * k, x);
    ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
    EXPECT_LE(plan.iterations, 1);  // the task's mpc.max_iterations
    EXPECT_EQ(plan.feedback_gains.size(), 20u * 4u * 16u);
    EXPECT_NEAR(plan.time_s, 0.2 * k, 1e-12);
    for (int i = 0; i < 16; ++i) EXPECT_NEAR(plan.states[i], x[i], 1e-9);  // x_0 = measured
    solve_times.push_back(plan.solve_time_s);
  }
  std::sort(solve_times.begin(), solve_times.end());
  EXPECT_LT(solve_times[2], cold);  // a warm-started update costs a fraction of the cold solve
  // An update with the wrong state size is a typed error; the session survives it.
  const MpcPlan bad = client.mpc_update("uav1", 1.2, std::vector<double>(3, 0.0));
  EXPECT_EQ(bad.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(bad.message.find("state"), std::string::npos) << bad.message;
  // Implausible input is refused without harming the session (v1: time_s 1e300 jammed it).
  std::vector<double> x(plan.states.begin() + 16, plan.states.begin() + 32);
  for (double t : {1e300, 1.0 + 100.0, 0.5}) {  // far ahead, beyond one window, backwards
    const MpcPlan implausible = client.mpc_update("uav1", t, x);
    EXPECT_EQ(implausible.status, SolveStatus::kInvalidRequest) << t;
    EXPECT_NE(implausible.message.find("time_s"), std::string::npos) << implausible.message;
  }
  std::vector<double> far = x;
  far[2] = 1e7;  // z 10,000 km
  const MpcPlan far_state = client.mpc_update("uav1", 1.2, far);
  EXPECT_EQ(far_state.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(far_state.message.find("state[2]"), std::string::npos) << far_state.message;
  // Another participant's CLOSE (and UPDATE) of this session is ignored, not answered.
  {
    OtherParticipant other(d);
    dds::Entity w = other.writer(other.topics.mpc_request.get());
    ASSERT_TRUE(OtherParticipant::matched(w.get(), 1));
    for (int32_t kind : {qtraj_msg_dds__MpcRequest_Constants_CLOSE, qtraj_msg_dds__MpcRequest_Constants_UPDATE}) {
      qtraj_msg_dds__MpcRequest_ forged{};
      forged.request_id.client_id = client.client_id();
      forged.request_id.sequence_number = 1000 + kind;
      dds::copy_bounded(forged.server_id, "mpc");
      dds::copy_bounded(forged.session_id, "uav1");
      forged.kind = kind;
      forged.time_s = 1e300;
      forged.state = dds::view_sequence(x);
      dds::write_checked(w.get(), &forged, "forged mpc_request");
    }
    const std::string id = RequestId{client.client_id(), 1000 + qtraj_msg_dds__MpcRequest_Constants_CLOSE}.str();
    EXPECT_TRUE(test::log_contains(server, "mpc-close id=" + id + " ignored: not the owner", 10.0));
    const std::string up = RequestId{client.client_id(), 1000 + qtraj_msg_dds__MpcRequest_Constants_UPDATE}.str();
    EXPECT_TRUE(test::log_contains(server, "mpc-update id=" + up + " ignored: not the owner", 10.0));
  }
  // The next good update works: the session kept its time and plan.
  plan = client.mpc_update("uav1", 1.2, x);
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  EXPECT_NE(plan.status, SolveStatus::kInvalidRequest) << plan.message;
  EXPECT_NEAR(plan.time_s, 1.2, 1e-12);
  EXPECT_EQ(client.foreign_replies_dropped(), 0u);  // nothing was answered to the forgeries
  const MpcPlan closed = client.mpc_close("uav1");
  EXPECT_EQ(closed.status, SolveStatus::kOk) << closed.message;
  EXPECT_THROW(client.mpc_update("uav1", 1.4, std::vector<double>(16, 0.0)), std::invalid_argument);
  EXPECT_TRUE(test::log_contains(server, "mpc-close"));
}

TEST(DdsService, CancelStopsARunningSolveWithinAnIteration) {
  const int d = test::domain_for(3);
  ServerProcess server(d, "cancel", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<int> iterations{0};
  PlanOptions po;
  po.time_budget_s = 30.0;
  po.on_progress = [&](const PlanProgress& p) { iterations = p.iteration; };
  auto call = client.plan_async(task_text("slow.json"), po);
  const auto start = Clock::now();
  while (iterations.load() < 2 && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ASSERT_GE(iterations.load(), 2);
  const auto canceled = Clock::now();
  call->cancel();
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kCanceled) << r.message;
  EXPECT_LT(since(canceled), 3.0);
  EXPECT_FALSE(r.trajectory_json.empty());  // the best iterate comes back
  // A queued plan is canceled at once, without a worker.
}

// Issue 9 item 3: a cancel from another participant is not honoured, a reply written by another
// participant is not accepted, while the owner's cancel and the server's reply are.
TEST(DdsService, OnlyTheOwnerCancelsAndOnlyTheServerAnswers) {
  const int d = test::domain_for(30);
  ServerProcess server(d, "owner", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  OtherParticipant other(d);  // a participant of its own, as a second process would have
  dds::Entity cancel_w = other.writer(other.topics.plan_cancel.get());
  dds::Entity reply_w = other.writer(other.topics.plan_reply.get());
  ASSERT_TRUE(OtherParticipant::matched(cancel_w.get(), 1));  // the server's cancel reader
  ASSERT_TRUE(OtherParticipant::matched(reply_w.get(), 1));   // the client's reply reader
  std::atomic<int> iterations{0};
  PlanOptions po;
  po.time_budget_s = 30.0;
  po.on_progress = [&](const PlanProgress& p) { iterations = p.iteration; };
  auto call = client.plan_async(task_text("slow.json"), po);
  ASSERT_TRUE(eventually([&] { return iterations.load() >= 2; }, 20.0));
  const RequestId id = call->id();

  qtraj_msg_dds__CancelRequest_ cancel{};
  cancel.request_id.client_id = id.client_id;
  cancel.request_id.sequence_number = id.sequence;
  dds::copy_bounded(cancel.server_id, "owner");
  dds::write_checked(cancel_w.get(), &cancel, "forged cancel");
  const std::string forged_json = R"({"format": "qtraj-trajectory-1", "forged": true})";
  qtraj_msg_dds__PlanReply_ reply{};
  reply.request_id.client_id = id.client_id;
  reply.request_id.sequence_number = id.sequence;
  dds::copy_bounded(reply.server_id, "owner");
  reply.status = qtraj_msg_dds__SolveStatus_Constants_OK;
  dds::copy_bounded(reply.message, "forged");
  reply.trajectory_json = dds::view_string(forged_json);
  dds::write_checked(reply_w.get(), &reply, "forged reply");

  EXPECT_TRUE(test::log_contains(server, "cancel id=" + id.str() + " ignored: not the owner", 10.0));
  EXPECT_TRUE(eventually([&] { return client.foreign_replies_dropped() >= 1; }));
  // Not canceled and not answered by the forgery: the solve goes on, the call is pending.
  const int after = iterations.load();
  EXPECT_TRUE(eventually([&] { return iterations.load() >= after + 2; }, 20.0));
  EXPECT_EQ(call->future().wait_for(std::chrono::seconds(0)), std::future_status::timeout);

  call->cancel();  // the owner's cancel is honoured
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kCanceled) << r.message;
  EXPECT_EQ(r.server_id, "owner");
  EXPECT_NE(r.message, "forged");
  ASSERT_FALSE(r.trajectory_json.empty());
  EXPECT_FALSE(json::parse(r.trajectory_json).contains("forged"));
  EXPECT_EQ(client.foreign_replies_dropped(), 1u);
  EXPECT_TRUE(test::log_contains(server, "cancel id=" + id.str() + " delivered"));
}

// A client that gives up on a plan (timeout) withdraws it: the server cancels the solve.
TEST(DdsService, AClientThatTimesOutCancelsItsPlan) {
  const int d = test::domain_for(31);
  ServerProcess server(d, "giveup", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  PlanOptions po;
  po.time_budget_s = 30.0;
  po.timeout_s = 0.5;  // slow.json takes longer (TimeBudgetReturnsTheBestIterate: > 1 s)
  po.retries = 0;
  auto call = client.plan_async(task_text("slow.json"), po);
  const RequestId id = call->id();
  EXPECT_THROW(call->future().get(), TimeoutError);
  EXPECT_TRUE(test::log_contains(server, "cancel id=" + id.str() + " delivered", 10.0));
  EXPECT_TRUE(test::log_contains(server, "plan id=" + id.str() + " task=dds_slow status=CANCELED", 10.0));
}

TEST(DdsService, ATaskOverTheLimitIsAnsweredInvalidRequest) {
  const int d = test::domain_for(32);
  ServerProcess server(d, "limit", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  // A valid task padded with whitespace to one byte over 4 MiB: refused by size, before parsing.
  std::string big = task_text("quick.json");
  big.append(dds::kMaxTaskBytes + 1 - big.size(), ' ');
  const PlanResult r = client.plan(big);
  EXPECT_EQ(r.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(r.message.find("task_json"), std::string::npos) << r.message;
  EXPECT_NE(r.message.find(std::to_string(dds::kMaxTaskBytes)), std::string::npos) << r.message;
  EXPECT_TRUE(r.trajectory_json.empty());
  // Well over DDS's message size it is carried whole and solved (1 MiB, fragmented).
  big.resize(dds::kMaxTaskBytes / 4);
  const PlanResult ok = client.plan(big);
  EXPECT_EQ(ok.status, SolveStatus::kOk) << ok.message;
  // A trajectory over the reply's 8 MiB is answered with a clear status, not dropped.
  const PlanResult huge = client.plan(test::patched_task("quick.json", {{"output", {{"sample_rate", 4000}}}}));
  EXPECT_EQ(huge.status, SolveStatus::kInvalidRequest) << huge.message;
  EXPECT_NE(huge.message.find("output.sample_rate"), std::string::npos) << huge.message;
  EXPECT_TRUE(huge.trajectory_json.empty());
  const std::string big_mpc = task_text("mpc_quadrotor.json") + std::string(dds::kMaxTaskBytes, ' ');
  const MpcPlan m = client.mpc_open("v", big_mpc, 0.0);
  EXPECT_EQ(m.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(m.message.find("task_json"), std::string::npos) << m.message;
}

// ServerStatus_ is keyed by the 8-byte server_key; its dispose (clean stop) carries that key.
TEST(DdsService, HeartbeatKeyedByShortKeyAndDisposedOnStop) {
  const int d = test::domain_for(33);
  ServerProcess server(d, "keyed", {"--workers", "1"});
  OtherParticipant other(d);
  dds::Entity r = dds::make_reader(other.pp.get(), other.topics.server_status.get(), dds::QosKind::kStatus);
  bool alive = false, disposed = false;
  auto poll = [&] {
    void* samples[8] = {nullptr};
    dds_sample_info_t infos[8];
    const dds_return_t n = dds_take(r.get(), samples, infos, 8, 8);
    for (dds_return_t i = 0; i < n; ++i) {
      const auto& s = *static_cast<const qtraj_msg_dds__ServerStatus_*>(samples[i]);
      EXPECT_EQ(s.server_key, dds::server_key_of("keyed"));
      if (infos[i].valid_data && infos[i].instance_state == DDS_IST_ALIVE) {
        EXPECT_EQ(dds::from_bounded(s.server_id), "keyed");
        EXPECT_EQ(s.protocol_version, 2);
        alive = true;
      }
      // The dispose (the last heartbeat, written with dispose so that Fast DDS maps it to the
      // instance too) marks the instance: the instance state DISPOSED.
      if (infos[i].instance_state == DDS_IST_NOT_ALIVE_DISPOSED) disposed = true;
    }
    if (n > 0) dds_return_loan(r.get(), samples, n);
  };
  ASSERT_TRUE(eventually([&] { poll(); return alive; }));
  EXPECT_EQ(server.terminate(20.0), 0);
  EXPECT_TRUE(eventually([&] { poll(); return disposed; }));
}

TEST(DdsService, TimeBudgetReturnsTheBestIterate) {
  const int d = test::domain_for(4);
  ServerProcess server(d, "budget", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  PlanOptions po;
  po.time_budget_s = 1.0 * test::time_scale();
  const auto start = Clock::now();
  const PlanResult r = client.plan(task_text("slow.json"), po);
  EXPECT_EQ(r.status, SolveStatus::kTimeLimit) << r.message;
  EXPECT_GT(r.iterations, 0);
  EXPECT_FALSE(r.trajectory_json.empty());
  EXPECT_LT(since(start), 5.0 * test::time_scale());
}

TEST(DdsService, FullQueueAnswersBusyAndEveryRequestGetsOneReply) {
  const int d = test::domain_for(5);
  ServerProcess server(d, "busy", {"--workers", "1", "--queue", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  PlanOptions po;
  po.time_budget_s = 0.6;
  po.retries = 0;
  std::vector<std::shared_ptr<PlanCall>> calls;
  for (int k = 0; k < 5; ++k) calls.push_back(client.plan_async(task_text("slow.json"), po));
  std::map<SolveStatus, int> count;
  for (auto& c : calls) ++count[c->future().get().status];
  EXPECT_GE(count[SolveStatus::kBusy], 3);  // one running, one queued, the rest BUSY
  EXPECT_GE(count[SolveStatus::kTimeLimit], 1);
  EXPECT_EQ(count[SolveStatus::kBusy] + count[SolveStatus::kTimeLimit], 5);
  // Once there is room again the server accepts.
  po.time_budget_s = 0;
  EXPECT_EQ(client.plan(task_text("quick.json"), po).status, SolveStatus::kOk);
}

TEST(DdsService, BadRequestsGetTypedErrorsAndServingGoesOn) {
  const int d = test::domain_for(6);
  ServerProcess server(d, "bad", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  auto expect_invalid = [&](const std::string& text, const std::string& field, PlanOptions po = {}) {
    const PlanResult r = client.plan(text, po);
    EXPECT_EQ(r.status, SolveStatus::kInvalidRequest) << field << ": " << r.message;
    EXPECT_NE(r.message.find(field), std::string::npos) << r.message;
    EXPECT_TRUE(r.trajectory_json.empty());
  };
  expect_invalid("{ this is not json", "<json>");
  expect_invalid("", "task_json");
  expect_invalid(test::patched_task("quick.json", {{"model", "helicopter"}}), "model");
  expect_invalid(test::patched_task("quick.json", {{"horizon", {{"intervals", -3}}}}), "horizon.intervals");
  expect_invalid(test::patched_task("quick.json", {{"colour", "red"}}), "colour");
  PlanOptions negative;
  negative.time_budget_s = -1.0;
  expect_invalid(task_text("quick.json"), "time_budget_s", negative);
  PlanOptions nan_budget;
  nan_budget.time_budget_s = std::nan("");
  expect_invalid(task_text("quick.json"), "time_budget_s", nan_budget);
  // MPC: a non-finite state, a free horizon, a bad "mpc" section.
  std::vector<double> x(16, 0.0);
  x[3] = std::nan("");
  MpcPlan m = client.mpc_open("v", task_text("mpc_quadrotor.json"), 0.0, x);
  EXPECT_EQ(m.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(m.message.find("state"), std::string::npos) << m.message;
  m = client.mpc_open("v", test::patched_task("mpc_quadrotor.json", {{"mpc", {{"max_iterations", 0}}}}), 0.0);
  EXPECT_EQ(m.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(m.message.find("mpc.max_iterations"), std::string::npos) << m.message;
  m = client.mpc_open("v", test::patched_task("mpc_quadrotor.json",
                                              {{"horizon", {{"T", {{"initial", 8.0}, {"bounds", {4.0, 12.0}}}}}}}),
                      0.0);
  EXPECT_EQ(m.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(m.message.find("horizon"), std::string::npos) << m.message;
  // Still serving.
  EXPECT_EQ(client.plan(task_text("quick.json")).status, SolveStatus::kOk);
}

TEST(DdsService, CrashedWorkerAnswersInternalErrorAndIsRespawned) {
  const int d = test::domain_for(7);
  ServerProcess server(d, "crash", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.time_budget_s = 20.0;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(task_text("slow.json"), po);
  const auto start = Clock::now();
  while (!running.load() && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGSEGV);
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kInternalError);
  EXPECT_NE(r.message.find("worker"), std::string::npos) << r.message;
  EXPECT_EQ(client.plan(task_text("quick.json")).status, SolveStatus::kOk);
  uint64_t restarts = 0;  // the next heartbeat reports the restart
  for (const auto t0 = Clock::now(); restarts == 0 && since(t0) < 3.0;
       std::this_thread::sleep_for(std::chrono::milliseconds(50)))
    for (const auto& s : client.servers()) restarts = s.worker_restarts;
  EXPECT_GE(restarts, 1u);
}

// An MPC update is written to an idle worker by the server's receiving thread itself
// (WorkerPool::submit), not by the slot's thread: a worker that died between two updates must
// still give a typed answer, not a hang or a wrong plan. The update that finds it dead is
// INTERNAL_ERROR naming the worker, the session is then known as lost, and a new OPEN of the same
// id gets a working session on the respawned worker.
TEST(DdsService, AnMpcSessionWhoseWorkerDiedBetweenUpdatesIsLostClearlyAndReopens) {
  const int d = test::domain_for(12);
  ServerProcess server(d, "mpc-crash", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  const std::string task = task_text("mpc_quadrotor.json");
  MpcPlan plan = client.mpc_open("uav1", task, 0.0);
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  auto next_state = [&] {
    std::vector<double> x(16);
    for (int i = 0; i < 16; ++i) x[i] = 0.5 * (plan.states[i] + plan.states[16 + i]);
    return x;
  };
  plan = client.mpc_update("uav1", 0.2, next_state());
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  const std::vector<double> x = next_state();
  const auto workers = server.workers();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGKILL);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // dead and reaped by nobody yet
  const MpcPlan dead = client.mpc_update("uav1", 0.4, x);
  EXPECT_EQ(dead.status, SolveStatus::kInternalError) << dead.message;
  EXPECT_FALSE(dead.has_plan());
  EXPECT_NE(dead.message.find("worker"), std::string::npos) << dead.message;
  const MpcPlan lost = client.mpc_update("uav1", 0.6, x);
  EXPECT_EQ(lost.status, SolveStatus::kInternalError) << lost.message;
  EXPECT_FALSE(lost.has_plan());
  EXPECT_NE(lost.message.find("lost"), std::string::npos) << lost.message;
  plan = client.mpc_open("uav1", task, 0.0);
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  plan = client.mpc_update("uav1", 0.2, next_state());
  ASSERT_TRUE(plan.has_plan()) << to_string(plan.status) << ": " << plan.message;
  EXPECT_NEAR(plan.time_s, 0.2, 1e-12);
  EXPECT_TRUE(test::log_contains(server, "killed by signal"));
}

TEST(DdsService, ClientTimesOutWithAClearError) {
  const int d = test::domain_for(8);
  ServerProcess server(d, "slowpoke", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  PlanOptions po;
  po.time_budget_s = 3.0;
  po.timeout_s = 0.5;
  po.retries = 0;
  try {
    client.plan(task_text("slow.json"), po);
    FAIL() << "expected a TimeoutError";
  } catch (const TimeoutError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("no reply"), std::string::npos) << m;
    EXPECT_NE(m.find("slowpoke"), std::string::npos) << m;
  }
}

TEST(DdsService, KilledServerMidRequestClientRetriesOnSecondServer) {
  const int d = test::domain_for(9);
  auto a = std::make_unique<ServerProcess>(d, "alpha", std::vector<std::string>{"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.time_budget_s = 1.5;
  po.timeout_s = 20.0;
  po.retries = 1;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(task_text("slow.json"), po);
  ServerProcess b(d, "beta", {"--workers", "1"});
  ASSERT_EQ(client.wait_for_servers(2, 10.0), 2);
  const auto start = Clock::now();
  while (!running.load() && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  a->kill_hard();
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.server_id, "beta");
  EXPECT_EQ(r.attempts, 2);
  EXPECT_EQ(r.id.sequence, call->id().sequence);  // the same request id on the second server
  EXPECT_EQ(r.status, SolveStatus::kTimeLimit) << r.message;
  EXPECT_TRUE(test::log_contains(b, "plan id=" + r.id.str()));
}

TEST(DdsService, TwoServersShareABurstWithoutSolvingTwice) {
  const int d = test::domain_for(10);
  ServerProcess a(d, "east", {"--workers", "1"});
  ServerProcess b(d, "west", {"--workers", "1"});
  constexpr int kClients = 3, kEach = 4;
  std::atomic<int> ok{0};
  std::mutex mu;
  std::map<std::string, int> by_server;
  std::set<std::string> ids;
  std::vector<std::thread> threads;
  for (int c = 0; c < kClients; ++c)
    threads.emplace_back([&] {
      Client client(on_domain(d));
      ASSERT_EQ(client.wait_for_servers(2, 10.0), 2);
      std::vector<std::shared_ptr<PlanCall>> calls;
      for (int k = 0; k < kEach; ++k) calls.push_back(client.plan_async(task_text("quick.json")));
      for (auto& call : calls) {
        const PlanResult r = call->future().get();
        ok += r.status == SolveStatus::kOk;
        std::lock_guard<std::mutex> lk(mu);
        ++by_server[r.server_id];
        ids.insert(r.id.str());
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(ok.load(), kClients * kEach);
  EXPECT_EQ(ids.size(), static_cast<size_t>(kClients * kEach));
  EXPECT_GT(by_server["east"], 0);
  EXPECT_GT(by_server["west"], 0);
  // Each request was solved by exactly one server: one log line per id over both logs.
  test::log_contains(a, "");  // (the log line follows the reply by a moment)
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const std::string logs = a.log() + b.log();
  EXPECT_EQ(test::count_occurrences(logs, "plan id="), kClients * kEach);
  for (const auto& id : ids) EXPECT_EQ(test::count_occurrences(logs, "plan id=" + id + " "), 1) << id;
}

TEST(DdsService, SigtermDrainsInFlightWorkThenExits) {
  const int d = test::domain_for(11);
  ServerProcess server(d, "drain", {"--workers", "1"});
  Client client(on_domain(d));
  ASSERT_EQ(client.wait_for_servers(1, 10.0), 1);
  std::atomic<bool> running{false};
  PlanOptions po;
  po.time_budget_s = 1.0;
  po.on_progress = [&](const PlanProgress&) { running = true; };
  auto call = client.plan_async(task_text("slow.json"), po);
  const auto start = Clock::now();
  while (!running.load() && since(start) < 20.0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  ::kill(server.pid(), SIGTERM);
  const PlanResult r = call->future().get();
  EXPECT_EQ(r.status, SolveStatus::kTimeLimit) << r.message;  // answered, not dropped
  EXPECT_EQ(server.wait_exit(20.0), 0);
  EXPECT_NE(server.log().find("draining"), std::string::npos);
  EXPECT_NE(server.log().find("drained"), std::string::npos);
}

}  // namespace
}  // namespace qtraj
