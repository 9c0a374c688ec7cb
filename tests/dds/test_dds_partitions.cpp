// Per-fleet DDS partitions (docs/service.md, "Partitions"), without DDS Security: one server
// serving fleet_a and fleet_b; clients in each; bare DDS readers in each partition (and in the
// default one) that count every reply, progress and heartbeat they can read, as an eavesdropping
// member of that partition would. Domains QTRAJ_TEST_DOMAIN_BASE + 91 and 92 (+ 90: the secured
// test, tests/dds/dds_partitions_security_test.sh, as a governance names domains up to 230 only).
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <thread>

#include "client/qtraj_client.hpp"
#include "dds_test_util.hpp"
#include "idl/qtraj_dds.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;
using test::ServerProcess;
using Clock = std::chrono::steady_clock;

ClientOptions in_partition(int domain, const std::string& partition) {
  ClientOptions o;
  o.domain = domain;
  o.partition = partition;
  o.discovery_timeout_s = 10.0;
  return o;
}

// Reads plan replies, MPC replies, feedback and heartbeats in one partition ("": the default)
// and counts them per client id (heartbeats: in total).
class Sniffer {
 public:
  // wildcard: the partition as a pattern (as any participant may ask without DDS Security).
  Sniffer(int domain, const std::string& partition, bool wildcard = false) : partition_(partition) {
    using namespace qtraj::dds;
    pp_ = make_participant(domain);
    topics_ = std::make_unique<Topics>(pp_.get());
    if (wildcard) {
      Qos q;
      dds_qset_partition1(q.get(), partition.c_str());
      sub_ = Entity(dds_create_subscriber(pp_.get(), q.get(), nullptr), "dds_create_subscriber");
    } else {
      sub_ = make_subscriber(pp_.get(), partition);
    }
    const dds_entity_t parent = sub_ ? sub_.get() : pp_.get();
    plan_ = make_reader(parent, topics_->plan_reply.get(), QosKind::kRequestReply);
    mpc_ = make_reader(parent, topics_->mpc_reply.get(), QosKind::kRequestReply);
    feedback_ = make_reader(parent, topics_->plan_feedback.get(), QosKind::kFeedback);
    status_ = make_reader(parent, topics_->server_status.get(), QosKind::kStatus);
  }

  // True once the server's plan and MPC reply writers have matched this reader.
  bool wait_matched(double timeout_s) {
    const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (Clock::now() < end) {
      dds_instance_handle_t h[8];
      if (dds_get_matched_publications(plan_.get(), h, 8) > 0 && dds_get_matched_publications(mpc_.get(), h, 8) > 0)
        return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return false;
  }

  void poll() {
    take<qtraj_msg_dds__PlanReply_>(plan_.get(), [&](const qtraj_msg_dds__PlanReply_& s) {
      ++plan_replies[s.request_id.client_id];
    });
    take<qtraj_msg_dds__MpcReply_>(mpc_.get(), [&](const qtraj_msg_dds__MpcReply_& s) {
      ++mpc_replies[s.request_id.client_id];
    });
    take<qtraj_msg_dds__PlanFeedback_>(feedback_.get(), [&](const qtraj_msg_dds__PlanFeedback_& s) {
      ++feedback[s.request_id.client_id];
    });
    take<qtraj_msg_dds__ServerStatus_>(status_.get(), [&](const qtraj_msg_dds__ServerStatus_&) { ++heartbeats; });
  }

  // Polls until pred() holds or the timeout passes; returns pred().
  template <class Pred>
  bool poll_until(Pred pred, double timeout_s) {
    const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
      poll();
      if (pred() || Clock::now() > end) return pred();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }

  int of(const std::map<uint64_t, int>& m, uint64_t client) const {
    auto it = m.find(client);
    return it == m.end() ? 0 : it->second;
  }
  int total_replies() const {
    int n = 0;
    for (auto& [c, k] : plan_replies) n += k;
    for (auto& [c, k] : mpc_replies) n += k;
    for (auto& [c, k] : feedback) n += k;
    return n;
  }

  std::map<uint64_t, int> plan_replies, mpc_replies, feedback;
  int heartbeats = 0;

 private:
  template <class T, class Fn>
  static void take(dds_entity_t reader, Fn fn) {
    for (;;) {
      void* samples[16] = {nullptr};
      dds_sample_info_t infos[16];
      const dds_return_t n = dds_take(reader, samples, infos, 16, 16);
      if (n <= 0) return;
      for (dds_return_t i = 0; i < n; ++i)
        if (infos[i].valid_data) fn(*static_cast<const T*>(samples[i]));
      dds_return_loan(reader, samples, n);
    }
  }
  std::string partition_;
  dds::Entity pp_;
  std::unique_ptr<dds::Topics> topics_;
  dds::Entity sub_, plan_, mpc_, feedback_, status_;
};

json fleet_tag(const std::string& fleet, const std::string& vehicle) {
  return {{"name", fleet}, {"vehicle", vehicle}, {"radius", 0.3}};
}

TEST(DdsPartitions, EachFleetReadsOnlyItsOwnReplies) {
  const int d = test::domain_for(91);
  ServerProcess server(d, "parts", {"--workers", "2", "--partitions", "fleet_a,fleet_b"});
  Sniffer in_a(d, "fleet_a"), in_b(d, "fleet_b"), in_default(d, ""), in_all(d, "*", true);
  Client a(in_partition(d, "fleet_a")), b(in_partition(d, "fleet_b"));
  ClientOptions none_opt = in_partition(d, "");
  none_opt.discovery_timeout_s = 2.0;
  Client none(none_opt);
  ASSERT_EQ(a.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(b.wait_for_servers(1, 10.0), 1);
  ASSERT_TRUE(in_a.wait_matched(10.0));
  ASSERT_TRUE(in_b.wait_matched(10.0));

  const std::string quick = test::task_text("quick.json");
  PlanOptions po;
  int progress_a = 0;
  po.on_progress = [&](const PlanProgress&) { ++progress_a; };
  const PlanResult ra = a.plan(quick, po);
  ASSERT_EQ(ra.status, SolveStatus::kOk) << ra.message;
  EXPECT_EQ(ra.server_id, "parts");
  EXPECT_FALSE(ra.trajectory_json.empty());
  const PlanResult rb = b.plan(quick);
  ASSERT_EQ(rb.status, SolveStatus::kOk) << rb.message;
  // An MPC session in fleet_b: open, one update, close.
  MpcPlan m = b.mpc_open("uav-b1", test::task_text("mpc_quadrotor.json"), 0.0);
  ASSERT_TRUE(m.has_plan()) << to_string(m.status) << ": " << m.message;
  std::vector<double> x(m.states.begin(), m.states.begin() + m.nx);
  m = b.mpc_update("uav-b1", 0.2, x, 5.0);
  ASSERT_TRUE(m.has_plan()) << to_string(m.status) << ": " << m.message;
  EXPECT_EQ(b.mpc_close("uav-b1").status, SolveStatus::kOk);

  // A client in the default partition finds no server (the server serves fleet_a and fleet_b only).
  EXPECT_EQ(none.wait_for_servers(1, 2.0), 0);
  EXPECT_THROW(none.plan(quick), NoServerError);

  // Each partition's reader gets its own fleet's answers (the positive control) ...
  EXPECT_TRUE(in_a.poll_until([&] { return in_a.of(in_a.plan_replies, a.client_id()) >= 1; }, 5.0));
  EXPECT_TRUE(in_b.poll_until(
      [&] { return in_b.of(in_b.plan_replies, b.client_id()) >= 1 && in_b.of(in_b.mpc_replies, b.client_id()) >= 3; },
      5.0));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // anything else still on its way
  in_a.poll();
  in_b.poll();
  in_default.poll();
  in_all.poll();
  std::printf("[ partition ] reader in   plan replies (a / b)   MPC replies (a / b)   feedback (a / b)   heartbeats\n");
  for (auto* s : {&in_a, &in_b, &in_default, &in_all})
    std::printf("[ partition ] %-10s %6d / %-6d %12d / %-6d %9d / %-6d %8d\n",
                s == &in_a ? "fleet_a" : s == &in_b ? "fleet_b" : s == &in_all ? "\"*\"" : "(default)",
                s->of(s->plan_replies, a.client_id()),
                s->of(s->plan_replies, b.client_id()), s->of(s->mpc_replies, a.client_id()),
                s->of(s->mpc_replies, b.client_id()), s->of(s->feedback, a.client_id()),
                s->of(s->feedback, b.client_id()), s->heartbeats);
  std::printf("[ partition ] client a saw %d progress samples; the default-partition client saw 0 servers\n"
              "[ partition ] (a reader in \"*\" is what DDS Security's grants stop: without them partitions "
              "separate fleets, they do not keep out a participant that asks for another's)\n",
              progress_a);
  EXPECT_EQ(in_a.of(in_a.plan_replies, a.client_id()), 1);
  EXPECT_EQ(in_b.of(in_b.plan_replies, b.client_id()), 1);
  EXPECT_EQ(in_b.of(in_b.mpc_replies, b.client_id()), 3);
  if (progress_a > 0) {
    EXPECT_GT(in_a.of(in_a.feedback, a.client_id()), 0);
  }
  EXPECT_GT(in_a.heartbeats, 0);
  EXPECT_GT(in_b.heartbeats, 0);
  // ... and nothing of the other fleet's; the default partition reads nothing at all.
  EXPECT_EQ(in_b.of(in_b.plan_replies, a.client_id()), 0);
  EXPECT_EQ(in_b.of(in_b.feedback, a.client_id()), 0);
  EXPECT_EQ(in_a.of(in_a.plan_replies, b.client_id()), 0);
  EXPECT_EQ(in_a.of(in_a.mpc_replies, b.client_id()), 0);
  EXPECT_EQ(in_default.total_replies(), 0);
  EXPECT_EQ(in_default.heartbeats, 0);
  // The server solved exactly the two plans, each logged with its partition.
  const std::string log = server.log();
  EXPECT_EQ(test::count_occurrences(log, "plan id="), 2) << log;
  EXPECT_NE(log.find("partition=fleet_a"), std::string::npos) << log;
  EXPECT_NE(log.find("partition=fleet_b"), std::string::npos) << log;
  EXPECT_NE(log.find("in partitions fleet_a, fleet_b"), std::string::npos) << log;
}

TEST(DdsPartitions, FleetNameIsBoundToThePartition) {
  const int d = test::domain_for(92);
  // The partitions from the configuration file's keys (deploy/qtraj-server.conf).
  const std::string conf = "dds_partitions_" + std::to_string(getpid()) + ".conf";
  std::ofstream(conf) << "workers = 1\npartitions = fleet_a,fleet_b\ndefault-partition = true\n";
  ServerProcess server(d, "bound", {"--config", conf});
  Client a(in_partition(d, "fleet_a")), dflt(in_partition(d, ""));
  ASSERT_EQ(a.wait_for_servers(1, 10.0), 1);
  ASSERT_EQ(dflt.wait_for_servers(1, 10.0), 1);  // default-partition: served there too
  std::remove(conf.c_str());
  EXPECT_TRUE(test::log_contains(server, "in partitions fleet_a, fleet_b, (default)")) << server.log();
  auto task = [](const json& fleet) {
    return fleet.is_null() ? test::task_text("quick.json") : test::patched_task("quick.json", {{"fleet", fleet}});
  };
  // In partition fleet_a, a task naming fleet_b is refused with the field and both names.
  const PlanResult wrong = a.plan(task(fleet_tag("fleet_b", "a1")));
  EXPECT_EQ(wrong.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(wrong.message.find("fleet.name: 'fleet_b' is not this request's DDS partition 'fleet_a'"), std::string::npos)
      << wrong.message;
  const PlanResult own = a.plan(task(fleet_tag("fleet_a", "a1")));
  EXPECT_EQ(own.status, SolveStatus::kOk) << own.message;
  EXPECT_NE(own.message.find("fleet fleet_a: planned around no other live vehicle"), std::string::npos) << own.message;
  const MpcPlan wrong_open = a.mpc_open("uav-a1", test::patched_task("mpc_quadrotor.json", {{"fleet", fleet_tag("b", "a1")}}), 0.0);
  EXPECT_FALSE(wrong_open.has_plan());
  EXPECT_EQ(wrong_open.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(wrong_open.message.find("fleet.name: 'b'"), std::string::npos) << wrong_open.message;
  // In the default partition: served, but no served partition's fleet may be named there.
  const PlanResult plain = dflt.plan(task(json()));
  EXPECT_EQ(plain.status, SolveStatus::kOk) << plain.message;
  const PlanResult intruding = dflt.plan(task(fleet_tag("fleet_a", "x1")));
  EXPECT_EQ(intruding.status, SolveStatus::kInvalidRequest);
  EXPECT_NE(intruding.message.find("only requests in that partition may plan in it"), std::string::npos)
      << intruding.message;
  const PlanResult other_fleet = dflt.plan(task(fleet_tag("gamma", "g1")));
  EXPECT_EQ(other_fleet.status, SolveStatus::kOk) << other_fleet.message;
  std::printf("[ partition ] fleet_a naming fleet_b: %s; fleet_a naming fleet_a: %s; MPC open in fleet_a naming b: %s;\n"
              "[ partition ] default partition: plain %s, naming fleet_a %s, naming gamma %s\n",
              to_string(wrong.status), to_string(own.status), to_string(wrong_open.status), to_string(plain.status),
              to_string(intruding.status), to_string(other_fleet.status));
}

TEST(DdsPartitions, BadPartitionListsAreRefused) {
  const int d = test::domain_for(92);  // nothing joins it: each server exits before DDS starts
  struct Case {
    std::vector<std::string> args;
    const char* message;
  };
  const std::vector<Case> bad = {
      {{"--partitions", "fleet*"}, "may not contain *"},
      {{"--partitions", "fleet_a,fleet_a"}, "'fleet_a' is listed twice"},
      {{"--default-partition"}, "only with partitions"},
  };
  for (const Case& c : bad) {
    ServerProcess s(d, "bad", c.args);
    EXPECT_EQ(s.wait_exit(20.0), 2) << s.log();
    EXPECT_NE(s.log().find(c.message), std::string::npos) << s.log();
  }
  EXPECT_THROW(Client(in_partition(d, "fleet_?")), std::invalid_argument);  // before any DDS entity
}

}  // namespace
}  // namespace qtraj
