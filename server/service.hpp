#pragma once
// Service: the DDS side of qtraj-server. Takes requests addressed to this server, admits or
// rejects them at once (INVALID_REQUEST, BUSY), hands Jobs to the WorkerPool, answers every
// request with exactly one reply, relays progress and cancels, keeps a cache of recent replies
// for repeated request ids, publishes the status heartbeat, and drains on request.
// This file and service.cpp are the server's one mapping module between IDL types and Jobs.
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>

#include "server/worker_pool.hpp"

namespace qtraj::server {

struct ServiceOptions {
  int domain = -1;                     // DDS domain id; -1: Cyclone's default (CYCLONEDDS_URI)
  std::string server_id;               // empty: "<hostname>:<pid>:<random>"
  double default_time_budget_s = 0.0;  // plans without a budget; 0: none
  double max_time_budget_s = 600.0;    // cap on any plan's budget; 0: no cap
  double mpc_update_budget_s = 1.0;    // default budget of an MPC update
  double heartbeat_period_s = 0.5;
  double drain_timeout_s = 60.0;       // then running solves are canceled
  bool allow_client_paths = true;      // honour PlanRequest_.base_dir
  std::string task_dir;                // base directory when client paths are not allowed
  int reply_cache_entries = 512;       // recent replies kept for repeated request ids
  bool log_mpc_updates = false;        // one log line per MPC update (noisy at fleet rates)
};

class Service {
 public:
  Service(ServiceOptions options, WorkerPool& pool);
  ~Service();
  Service(const Service&) = delete;
  Service& operator=(const Service&) = delete;

  const std::string& server_id() const;
  // Serves until a drain was requested and has completed. Returns the process exit code.
  int run();
  // Thread-safe. First call: stop accepting, answer what is in flight, then return from run().
  // Second call: cancel the running solves too.
  void request_drain();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One log line on stderr with a UTC timestamp; thread-safe.
void log_line(const std::string& text);

}  // namespace qtraj::server
