// The DDS contract's mapping pieces that need no running server: the check figures a PlanReply_
// carries (server/check_figures.hpp), the status values shared by the IDL and solver/status.hpp,
// the short ServerStatus_ key, and the unbounded-string helpers of idl/qtraj_dds.hpp.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "idl/qtraj_dds.hpp"
#include "server/check_figures.hpp"
#include "server/request_mapping.hpp"
#include "solver/status.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;
using server::check_figures_from_json;

TEST(ContractMapping, CheckFiguresFromAFullSection) {
  const json check = json::parse(R"({"rate_hz": 1000, "max_continuity_defect": 2.5e-8, "accuracy": 1e-6,
    "min_obstacle_margin_nodes_m": 0.12, "min_obstacle_margin_dense_m": -0.03,
    "obstacles": [{"min_margin_nodes_m": 0.12, "min_margin_dense_m": -0.03, "worst_time_s": 2.1},
                  {"min_margin_nodes_m": 0.50, "min_margin_dense_m": 0.44, "worst_time_s": 4.0}],
    "safe": false, "refinement_rounds": 2})");
  const auto c = check_figures_from_json(check);
  EXPECT_EQ(c.rate_hz, 1000.0);
  EXPECT_EQ(c.max_continuity_defect, 2.5e-8);
  EXPECT_EQ(c.min_margin_nodes_m, 0.12);
  EXPECT_EQ(c.min_margin_dense_m, -0.03);
  ASSERT_EQ(c.margin_nodes_m.size(), 2u);
  ASSERT_EQ(c.margin_dense_m.size(), 2u);
  EXPECT_EQ(c.margin_nodes_m[1], 0.50);
  EXPECT_EQ(c.margin_dense_m[0], -0.03);
  EXPECT_EQ(c.margin_dense_m[1], 0.44);
}

TEST(ContractMapping, CheckFiguresWithoutObstaclesOrSection) {
  // No obstacles: the min fields are absent in the file; the reply has 0 and empty sequences.
  auto c = check_figures_from_json(json::parse(R"({"rate_hz": 1000, "max_continuity_defect": 1e-9,
                                                   "obstacles": [], "safe": true})"));
  EXPECT_EQ(c.rate_hz, 1000.0);
  EXPECT_EQ(c.max_continuity_defect, 1e-9);
  EXPECT_EQ(c.min_margin_nodes_m, 0.0);
  EXPECT_EQ(c.min_margin_dense_m, 0.0);
  EXPECT_TRUE(c.margin_nodes_m.empty());
  EXPECT_TRUE(c.margin_dense_m.empty());
  // No section at all (a trajectory from a build without the check, or no iterate).
  for (const json& j : {json(), json::array(), json("check"), json::object()}) {
    c = check_figures_from_json(j);
    EXPECT_EQ(c.rate_hz, 0.0);
    EXPECT_EQ(c.max_continuity_defect, 0.0);
    EXPECT_TRUE(c.margin_nodes_m.empty());
  }
}

TEST(ContractMapping, CheckFiguresAreNaNFreeAndTolerateBadEntries) {
  json check = {{"rate_hz", "fast"}, {"max_continuity_defect", nullptr},
                {"min_obstacle_margin_nodes_m", std::numeric_limits<double>::quiet_NaN()},
                {"min_obstacle_margin_dense_m", 0.2},
                {"obstacles", {{{"min_margin_nodes_m", 0.3}}, 7, {{"min_margin_dense_m", true}}}}};
  const auto c = check_figures_from_json(check);
  EXPECT_EQ(c.rate_hz, 0.0);
  EXPECT_EQ(c.max_continuity_defect, 0.0);
  EXPECT_EQ(c.min_margin_nodes_m, 0.0);  // NaN (null in JSON) -> 0
  EXPECT_EQ(c.min_margin_dense_m, 0.2);
  ASSERT_EQ(c.margin_nodes_m.size(), 3u);  // one entry per obstacle, both sequences alike
  ASSERT_EQ(c.margin_dense_m.size(), 3u);
  EXPECT_EQ(c.margin_nodes_m[0], 0.3);
  EXPECT_EQ(c.margin_dense_m[0], 0.0);
  EXPECT_EQ(c.margin_nodes_m[1], 0.0);
  EXPECT_EQ(c.margin_dense_m[2], 0.0);
}

TEST(ContractMapping, UnsafePathIsItsOwnFailingStatus) {
  EXPECT_EQ(static_cast<int>(SolveStatus::kUnsafePath), qtraj_msg_dds__SolveStatus_Constants_UNSAFE_PATH);
  EXPECT_EQ(qtraj_msg_dds__SolveStatus_Constants_UNSAFE_PATH, 10);
  EXPECT_STREQ(to_string(SolveStatus::kUnsafePath), "UNSAFE_PATH");
  EXPECT_FALSE(is_success(SolveStatus::kUnsafePath));
  EXPECT_EQ(status_from_int(10), SolveStatus::kUnsafePath);
  EXPECT_EQ(status_from_int(11), SolveStatus::kInternalError);
  EXPECT_EQ(status_from_int(-1), SolveStatus::kInternalError);
  // Every IDL constant is the enum's value (the list is the IDL's, in order).
  const int idl[] = {qtraj_msg_dds__SolveStatus_Constants_OK, qtraj_msg_dds__SolveStatus_Constants_ACCEPTABLE,
                     qtraj_msg_dds__SolveStatus_Constants_INVALID_REQUEST,
                     qtraj_msg_dds__SolveStatus_Constants_INFEASIBLE,
                     qtraj_msg_dds__SolveStatus_Constants_MAX_ITERATIONS,
                     qtraj_msg_dds__SolveStatus_Constants_TIME_LIMIT, qtraj_msg_dds__SolveStatus_Constants_CANCELED,
                     qtraj_msg_dds__SolveStatus_Constants_BUSY, qtraj_msg_dds__SolveStatus_Constants_SOLVER_FAILURE,
                     qtraj_msg_dds__SolveStatus_Constants_INTERNAL_ERROR,
                     qtraj_msg_dds__SolveStatus_Constants_UNSAFE_PATH};
  ASSERT_EQ(sizeof idl / sizeof idl[0], static_cast<size_t>(kSolveStatusCount));
  for (int v = 0; v < kSolveStatusCount; ++v) EXPECT_EQ(idl[v], v);
}

TEST(ContractMapping, ServerStatusKeyIsEightBytesSoItsKeyHashIsNoMd5) {
  const dds_topic_descriptor_t& d = qtraj_msg_dds__ServerStatus__desc;
  ASSERT_EQ(d.m_nkeys, 1u);
  EXPECT_STREQ(d.m_keys[0].m_name, "server_key");
  // idlc sets FIXED_KEY when the serialized key has at most 16 bytes (DDS_FIXED_KEY_MAX_SIZE):
  // the key hash is then the key itself for XCDR1 and XCDR2, not an MD5.
  EXPECT_NE(d.m_flagset & DDS_TOPIC_FIXED_KEY, 0u);
  EXPECT_NE(d.m_flagset & DDS_TOPIC_FIXED_KEY_XCDR2, 0u);
  EXPECT_EQ(sizeof(qtraj_msg_dds__ServerStatus_::server_key), 8u);
  // The key follows the id: stable, and different ids give different keys.
  EXPECT_EQ(dds::server_key_of("east"), dds::server_key_of(std::string("east")));
  EXPECT_NE(dds::server_key_of("east"), dds::server_key_of("west"));
  EXPECT_EQ(dds::server_key_of(""), 0xcbf29ce484222325ull);  // FNV-1a 64 offset basis
  EXPECT_EQ(dds::server_key_of("a"), 0xaf63dc4c8601ec8cull);  // FNV-1a 64 of "a"
}

TEST(ContractMapping, LargePayloadsAreUnboundedAndSmall) {
  // Unbounded strings and sequences are pointers in the generated type: a sample is small
  // whatever the payload (v1's bounded strings made a PlanReply_ 8 MiB).
  EXPECT_LT(sizeof(qtraj_msg_dds__PlanReply_), 8192u);
  EXPECT_LT(sizeof(qtraj_msg_dds__PlanRequest_), 8192u);
  EXPECT_LT(sizeof(qtraj_msg_dds__MpcOpenRequest_), 8192u);
  EXPECT_LT(sizeof(qtraj_msg_dds__MpcReply_), 8192u);
  const std::string text = "{\"name\": \"x\"}";
  qtraj_msg_dds__PlanRequest_ s{};
  s.task_json = dds::view_string(text);
  EXPECT_EQ(s.task_json, text.c_str());  // borrowed, never copied or freed
  EXPECT_EQ(dds::from_unbounded(s.task_json), text);
  EXPECT_EQ(dds::unbounded_length(s.task_json), text.size());
  EXPECT_EQ(dds::from_unbounded(nullptr), "");
  EXPECT_EQ(dds::unbounded_length(nullptr), 0u);
  EXPECT_LT(dds::kMaxTaskBytes, dds::kMaxTransportTaskBytes);
}

// ---- request mapping (server/request_mapping: what the Service admits or rejects at once) ----

TEST(RequestMapping, PlanRequestBecomesAPlanJob) {
  server::ServiceOptions opt;
  opt.task_dir = "/srv/tasks";
  opt.default_time_budget_s = 30;
  opt.max_time_budget_s = 600;
  const std::string task = R"({"model": "quadrotor"})";
  qtraj_msg_dds__PlanRequest_ s{};
  s.request_id = {0xabcu, 7};
  dds::copy_bounded(s.base_dir, "/home/someone");
  s.task_json = dds::view_string(task);
  s.time_budget_s = 0;  // the server's default
  s.max_iterations = 40;
  s.want_feedback = true;
  server::MappedRequest m = server::map_plan_request(s, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.kind, server::JobKind::kPlan);
  EXPECT_EQ(m.job.key.client, 0xabcu);
  EXPECT_EQ(m.job.key.sequence, 7);
  EXPECT_EQ(m.job.task_text, task);
  EXPECT_EQ(m.job.base_dir, "/srv/tasks");  // the request's base_dir only with allow_client_paths
  EXPECT_EQ(m.job.time_budget_s, 30.0);
  EXPECT_EQ(m.job.max_iterations, 40);
  EXPECT_TRUE(m.job.want_feedback);
  s.time_budget_s = 1e300;  // capped
  EXPECT_EQ(server::map_plan_request(s, opt).job.time_budget_s, 600.0);
  opt.allow_client_paths = true;
  EXPECT_EQ(server::map_plan_request(s, opt).job.base_dir, "/home/someone");
}

TEST(RequestMapping, BadPlanFieldsAreNamed) {
  const server::ServiceOptions opt;
  const std::string task = "{}";
  qtraj_msg_dds__PlanRequest_ s{};
  EXPECT_EQ(server::map_plan_request(s, opt).error, "task_json: empty");  // null task_json
  s.task_json = dds::view_string(task);
  s.time_budget_s = std::nan("");
  EXPECT_EQ(server::map_plan_request(s, opt).error.rfind("time_budget_s: must be finite and >= 0", 0), 0u);
  s.time_budget_s = -1;
  EXPECT_FALSE(server::map_plan_request(s, opt).ok());
  s.time_budget_s = 0;
  s.max_iterations = -1;
  EXPECT_EQ(server::map_plan_request(s, opt).error, "max_iterations: must be >= 0");
  const std::string big(dds::kMaxTaskBytes + 1, ' ');
  s.max_iterations = 0;
  s.task_json = dds::view_string(big);
  EXPECT_EQ(server::map_plan_request(s, opt).error.rfind("task_json: 4194305 bytes, more than", 0), 0u);
}

TEST(RequestMapping, MpcOpenUpdateAndClose) {
  server::ServiceOptions opt;
  opt.mpc_update_budget_s = 0.5;
  const std::string task = R"({"model": "quadrotor"})";
  const std::vector<double> x{1, 2, 3};
  qtraj_msg_dds__MpcOpenRequest_ o{};
  o.request_id = {0x10u, 1};
  o.task_json = dds::view_string(task);
  o.state = dds::view_sequence(x);
  o.time_s = 4.5;
  EXPECT_EQ(server::map_mpc_open_request(o, opt).error, "session_id: empty");
  dds::copy_bounded(o.session_id, "uav1");
  server::MappedRequest m = server::map_mpc_open_request(o, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.kind, server::JobKind::kMpcOpen);
  EXPECT_EQ(m.job.session, "0000000000000010/uav1");
  EXPECT_EQ(m.job.session_id, "uav1");
  EXPECT_EQ(m.job.state, x);
  EXPECT_EQ(m.job.time_s, 4.5);
  const std::vector<double> bad{1, std::numeric_limits<double>::infinity()};
  o.state = dds::view_sequence(bad);
  EXPECT_EQ(server::map_mpc_open_request(o, opt).error, "state: must be finite");

  qtraj_msg_dds__MpcRequest_ u{};
  u.request_id = {0x10u, 2};
  dds::copy_bounded(u.session_id, "uav1");
  u.kind = qtraj_msg_dds__MpcRequest_Constants_OPEN;  // OPEN has its own topic
  EXPECT_EQ(server::map_mpc_request(u, opt).error.rfind("kind: must be UPDATE (1) or CLOSE (2)", 0), 0u);
  u.kind = qtraj_msg_dds__MpcRequest_Constants_UPDATE;
  EXPECT_EQ(server::map_mpc_request(u, opt).error, "state: empty");
  u.state = dds::view_sequence(x);
  m = server::map_mpc_request(u, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.kind, server::JobKind::kMpcUpdate);
  EXPECT_EQ(m.job.time_budget_s, 0.5);  // the server's default for updates
  u.kind = qtraj_msg_dds__MpcRequest_Constants_CLOSE;
  u.state = dds_sequence_double{};
  u.time_s = std::nan("");  // a close carries no state or time
  m = server::map_mpc_request(u, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.kind, server::JobKind::kMpcClose);
}

// Found by fuzz_request: a CLOSE is not checked, and its time_budget_s (infinity here) became the
// job's budget; the pool's deadline (budget + kill grace in integer nanoseconds) overflowed
// (undefined behaviour; on x86 a deadline in the past, so the worker was killed at once). Any
// UPDATE's finite budget as large as 1e300 s overflowed it alike.
TEST(RequestMapping, HugeBudgetsGiveAFarDeadlineNotAnOverflow) {
  const server::ServiceOptions opt;
  qtraj_msg_dds__MpcRequest_ u{};
  dds::copy_bounded(u.session_id, "uav1");
  u.kind = qtraj_msg_dds__MpcRequest_Constants_CLOSE;
  u.time_budget_s = std::numeric_limits<double>::infinity();
  const server::MappedRequest m = server::map_mpc_request(u, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.time_budget_s, opt.mpc_update_budget_s);
  const server::Clock::time_point start = server::Clock::now();
  for (double s : {1e300, std::numeric_limits<double>::max(), std::numeric_limits<double>::infinity(), 1e10}) {
    const server::Clock::time_point d = server::deadline_after(start, s + 2.0);
    EXPECT_GT(d, start + std::chrono::hours(24 * 365 * 30)) << s;
  }
  EXPECT_EQ(server::deadline_after(start, std::nan("")), server::deadline_after(start, 1e9));
  EXPECT_EQ(server::deadline_after(start, -5), start);
  EXPECT_EQ(server::deadline_after(start, 1.5), start + std::chrono::milliseconds(1500));
}

// An MPC UPDATE's budget is capped like a plan's (max_time_budget_s): a huge request cannot hold
// a worker, and the session's next updates, for longer than the server allows.
TEST(RequestMapping, MpcUpdateBudgetIsCappedByTheServersMaximum) {
  server::ServiceOptions opt;
  opt.max_time_budget_s = 30.0;
  qtraj_msg_dds__MpcRequest_ u{};
  dds::copy_bounded(u.session_id, "uav1");
  u.kind = qtraj_msg_dds__MpcRequest_Constants_UPDATE;
  u.time_s = 0.2;
  double x[16] = {0};
  u.state._buffer = x;
  u.state._length = u.state._maximum = 16;
  u.time_budget_s = 1e300;
  server::MappedRequest m = server::map_mpc_request(u, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.time_budget_s, 30.0);
  u.time_budget_s = 0.05;  // below the cap: as asked
  m = server::map_mpc_request(u, opt);
  ASSERT_TRUE(m.ok()) << m.error;
  EXPECT_EQ(m.job.time_budget_s, 0.05);
  u.state._buffer = nullptr;
  u.state._length = u.state._maximum = 0;
}

}  // namespace
}  // namespace qtraj
