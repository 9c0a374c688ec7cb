#pragma once
// qtraj::Client: the C++ client of the qtraj DDS service (docs/service.md). It owns its DDS
// entities, discovers the servers from their status heartbeats, sends each request to the
// least-loaded live server, routes replies by request id (dropping duplicates, other clients'
// replies, and replies not written by the participant of the server asked), retries a timed-out
// plan with the same request id on another server and cancels it on the one given up on.
//
// Threading: every method may be called from any thread. Callbacks (progress, completion) run on
// the client's receive thread: keep them short and do not call blocking Client methods in them.
// No DDS type appears in this header.
#include <cstdint>
#include <functional>
#include <future>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "solver/status.hpp"

namespace qtraj {

// No reply within the timeout (after all retries). what() names the request, the servers tried
// and the time waited.
struct TimeoutError : std::runtime_error {
  using std::runtime_error::runtime_error;
};
// No live server on the domain (within the discovery timeout).
struct NoServerError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct RequestId {
  uint64_t client_id = 0;
  int64_t sequence = 0;
  std::string str() const;  // "<client hex>:<sequence>"
};

struct ServerInfo {
  std::string server_id, hostname, version;
  int pid = 0, protocol_version = 0;
  int workers = 0, workers_busy = 0, queue_length = 0, queue_capacity = 0, mpc_sessions = 0;
  bool accepting = false;
  uint64_t requests_received = 0, requests_solved = 0, worker_restarts = 0;
  double uptime_s = 0.0, heartbeat_period_s = 0.0, max_time_budget_s = 0.0;
  double age_s = 0.0;         // s since its last heartbeat arrived
  int outstanding = 0;        // this client's requests to it without a reply yet
  // (busy + queued) / workers, the figure the client balances on.
  double load() const { return workers > 0 ? double(workers_busy + queue_length) / workers : 1e9; }
};

struct ClientOptions {
  int domain = -1;                   // DDS domain id; -1: Cyclone's default (CYCLONEDDS_URI)
  double discovery_timeout_s = 5.0;  // wait this long for a first server before NoServerError
  double match_timeout_s = 5.0;      // wait this long for DDS matching with a chosen server
  // The DDS partition of every request, reply, progress and heartbeat of this client
  // (docs/service.md, "Partitions"): "" the default partition (servers without --partitions);
  // else a partition a server serves (qtraj-server --partitions), e.g. the vehicle's fleet. An
  // exact name: no wildcards (std::invalid_argument).
  std::string partition;
};

struct PlanProgress {
  RequestId id;
  std::string server_id;
  int iteration = 0, round = 0;
  double objective = 0.0, primal_infeasibility = 0.0, dual_infeasibility = 0.0, elapsed_s = 0.0;
};

struct PlanOptions {
  double time_budget_s = 0.0;  // 0: the server's default; TIME_LIMIT with the best iterate
  int max_iterations = 0;      // 0: the task's
  // Per-attempt reply timeout, s. 0: time_budget_s + 30 s, or 600 s without a budget.
  double timeout_s = 0.0;
  int retries = 1;             // further attempts, each on another live server, same request id
  std::string server_id;       // empty: the least-loaded live server
  std::string base_dir;        // where the task's relative paths start (the task file's directory)
  std::function<void(const PlanProgress&)> on_progress;  // asks the server for feedback
};

struct PlanResult {
  RequestId id;
  std::string server_id;        // the server that answered
  SolveStatus status = SolveStatus::kInternalError;
  std::string message;
  int iterations = 0;
  double objective = 0.0, constraint_violation = 0.0, horizon_s = 0.0;
  double solve_time_s = 0.0, queue_time_s = 0.0;
  double round_trip_s = 0.0;    // from the (last) send to the reply, s
  int attempts = 0;             // servers asked
  std::string trajectory_json;  // the trajectory file's text, empty without an iterate
  // The independent check of the trajectory (idl/qtraj.idl, PlanReply_): all 0 and empty when
  // the reply has none (dense_check_rate_hz == 0); with no obstacles the margins are 0 and the
  // per-obstacle vectors empty.
  double max_continuity_defect = 0.0;
  double min_obstacle_margin_nodes_m = 0.0, min_obstacle_margin_dense_m = 0.0;
  std::vector<double> obstacle_margin_nodes_m, obstacle_margin_dense_m;  // per obstacle, m
  double dense_check_rate_hz = 0.0;
};

// A plan in flight (plan_async).
class PlanCall {
 public:
  const RequestId& id() const { return id_; }
  std::future<PlanResult>& future() { return future_; }
  // Asks the server to stop; the call then completes with CANCELED (best iterate) as usual.
  void cancel();

 private:
  friend class Client;
  RequestId id_;
  std::future<PlanResult> future_;
  std::function<void()> cancel_;
};

struct MpcPlan {
  RequestId id;
  std::string server_id, session_id;
  SolveStatus status = SolveStatus::kInternalError;
  std::string message;
  int iterations = 0;
  double objective = 0.0, constraint_violation = 0.0, solve_time_s = 0.0;
  double round_trip_s = 0.0;    // send to reply, s
  double time_s = 0.0;          // start of the window, s
  double interval_s = 0.0;      // control interval, s
  int nx = 0, nu = 0, intervals = 0;
  std::vector<double> control;   // u_0, apply from time_s
  std::vector<double> controls;  // J x nu row-major
  std::vector<double> states;    // (J+1) x nx row-major
  // Feedback gains, J x nu x nx row-major: on interval j apply u_j + K_j (x - x_j), x_j the
  // state j above (empty: none with this plan).
  std::vector<double> feedback_gains;
  bool has_plan() const { return !control.empty(); }
};

struct MpcOpenOptions {
  int max_iterations = 0;        // per update; 0: the task's "mpc.max_iterations"
  double time_budget_s = 0.0;    // of the cold solve at open
  double timeout_s = 60.0;       // reply timeout of the open
  std::string server_id;         // empty: the live server with the fewest sessions and load
  std::string base_dir;
};

class Client {
 public:
  explicit Client(ClientOptions options = {});
  ~Client();
  Client(const Client&) = delete;
  Client& operator=(const Client&) = delete;

  uint64_t client_id() const;

  // Live servers (heartbeat fresh, participant alive), discovered so far.
  std::vector<ServerInfo> servers() const;
  // Waits until at least n live servers are known or the timeout passes; returns their count.
  int wait_for_servers(int n, double timeout_s) const;

  // Plans a task (the text of a task file). Blocks until the reply; throws TimeoutError or
  // NoServerError. Any solver outcome (INFEASIBLE, BUSY, INVALID_REQUEST, ...) is a result.
  PlanResult plan(const std::string& task_json, const PlanOptions& options = {});
  // The same, asynchronously: the future holds the result or the exception; on_done (optional)
  // runs on the receive thread once the result is known.
  std::shared_ptr<PlanCall> plan_async(const std::string& task_json, PlanOptions options = {},
                                       std::function<void(const PlanResult&)> on_done = {});
  // Asks the server working on `id` to stop it. False when the id is not pending here.
  bool cancel(const RequestId& id);

  // MPC sessions, identified by the caller's session_id (one per vehicle). A session lives on
  // one server; a timed-out update throws TimeoutError and the caller may open it again.
  MpcPlan mpc_open(const std::string& session_id, const std::string& task_json, double time_s,
                   const std::vector<double>& state = {}, const MpcOpenOptions& options = {});
  MpcPlan mpc_update(const std::string& session_id, double time_s, const std::vector<double>& state,
                     double timeout_s = 1.0, int max_iterations = 0);
  std::future<MpcPlan> mpc_update_async(const std::string& session_id, double time_s,
                                        const std::vector<double>& state, double timeout_s = 1.0,
                                        int max_iterations = 0);
  MpcPlan mpc_close(const std::string& session_id, double timeout_s = 5.0);

  // Replies dropped as duplicates (a late answer to a request already answered or retried).
  uint64_t duplicates_dropped() const;
  // Replies and feedback with this client's id dropped because they did not come from the DDS
  // participant of the server the request was sent to (forged, or a late reply of an attempt
  // given up on).
  uint64_t foreign_replies_dropped() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qtraj
