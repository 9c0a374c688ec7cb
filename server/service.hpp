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
#include <vector>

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
  // Files a task names: false (the default) confines them to task_dir and the repository's
  // models/urdf, whatever the request's base_dir says; true honours base_dir and lets a task
  // read any file the server's user can (a server private to one user only).
  bool allow_client_paths = false;
  std::string task_dir;                // the folder tasks' relative paths start from
  int reply_cache_entries = 512;       // recent replies kept for repeated request ids
  std::size_t reply_cache_bytes = 128u << 20;  // and at most this many bytes of them
  std::size_t max_reply_bytes = 0;     // a plan's trajectory text; 0: 8 MiB (at most the IDL's bound)
  bool log_mpc_updates = false;        // one log line per MPC update (noisy at fleet rates)
  // DDS partitions served (docs/service.md, "Partitions"): none, the default partition only (as
  // without partitions); else each listed one, and the default partition too only with
  // default_partition. A request is answered in the partition it came in.
  std::vector<std::string> partitions;
  bool default_partition = false;
};

// The partitions a server with these options serves ("" is the default partition), in order.
// Throws std::invalid_argument for an invalid or repeated name, or default_partition without
// partitions.
std::vector<std::string> served_partitions(const ServiceOptions& opt);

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

// The largest trajectory text a plan reply carries: opt.max_reply_bytes, at most the IDL's bound.
std::size_t plan_reply_bound(const ServiceOptions& opt);

// One log line on stderr with a UTC timestamp; thread-safe.
void log_line(const std::string& text);

}  // namespace qtraj::server
