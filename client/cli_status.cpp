// `qtraj status`: the qtraj servers on the domain and their load, from their heartbeats.
#include <cstdio>
#include <iostream>
#include <memory>
#include <thread>

#include <nlohmann/json.hpp>

#include "client/cli_common.hpp"
#include "client/qtraj_client.hpp"

namespace qtraj::cli {
namespace {

struct StatusOptions {
  int domain = -1;
  std::string partition;
  double wait = 2.0;
  bool json = false;
};

int run_status(const StatusOptions& o) {
  std::vector<ServerInfo> servers;
  try {
    ClientOptions co;
    co.domain = o.domain;
    co.partition = o.partition;
    Client client(co);
    if (client.wait_for_servers(1, o.wait) > 0)  // then a moment for the others to arrive
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
    servers = client.servers();
  } catch (const std::exception& e) {
    std::cerr << "qtraj status: " << e.what() << "\n";
    return kExitError;
  }
  if (o.json) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& s : servers)
      a.push_back({{"server_id", s.server_id}, {"hostname", s.hostname}, {"pid", s.pid},
                   {"version", s.version}, {"protocol_version", s.protocol_version},
                   {"workers", s.workers}, {"workers_busy", s.workers_busy},
                   {"queue_length", s.queue_length}, {"queue_capacity", s.queue_capacity},
                   {"mpc_sessions", s.mpc_sessions}, {"accepting", s.accepting},
                   {"requests_received", s.requests_received}, {"requests_solved", s.requests_solved},
                   {"worker_restarts", s.worker_restarts}, {"uptime_s", s.uptime_s},
                   {"heartbeat_age_s", s.age_s}, {"load", s.load()}});
    std::cout << a.dump(2) << "\n";
    return servers.empty() ? kExitNotSolved : kExitOk;
  }
  if (servers.empty()) {
    std::cout << "no qtraj server on domain " << (o.domain < 0 ? std::string("(default)") : std::to_string(o.domain))
              << (o.partition.empty() ? std::string() : " in partition " + o.partition) << " within " << o.wait << " s (check --domain, --cyclonedds-config or CYCLONEDDS_URI, and the "
                 "interface Cyclone binds: docs/deployment.md, Troubleshooting)\n";
    return kExitNotSolved;
  }
  std::printf("%-32s %7s %-8s %7s %5s %9s %8s %9s %8s %8s %9s\n", "SERVER", "PID", "VERSION", "WORKERS",
              "BUSY", "QUEUE", "SESSIONS", "ACCEPTING", "SOLVED", "RESTARTS", "UPTIME");
  for (const auto& s : servers) {
    char q[32];
    std::snprintf(q, sizeof q, "%d/%d", s.queue_length, s.queue_capacity);
    std::printf("%-32s %7d %-8s %7d %5d %9s %8d %9s %8llu %8llu %8.0fs\n", s.server_id.c_str(), s.pid,
                s.version.c_str(), s.workers, s.workers_busy, q, s.mpc_sessions, s.accepting ? "yes" : "draining",
                static_cast<unsigned long long>(s.requests_solved),
                static_cast<unsigned long long>(s.worker_restarts), s.uptime_s);
  }
  return kExitOk;
}

}  // namespace

void add_status_command(CLI::App& app, int& exit_code) {
  auto o = std::make_shared<StatusOptions>();
  CLI::App* cmd = app.add_subcommand("status", "List the qtraj servers on the DDS domain and their load.\n"
                                               "Exit codes: 0 servers found, 1 none, 3 error.");
  cmd->add_option("--domain", o->domain, "DDS domain id (default: Cyclone's; CYCLONEDDS_URI applies)")
      ->check(CLI::Range(0, 232));
  add_partition_option(cmd, o->partition);
  cmd->add_option("--wait", o->wait, "s to wait for heartbeats")->check(CLI::PositiveNumber);
  cmd->add_flag("--json", o->json, "print JSON");
  cmd->callback([o, &exit_code] { exit_code = run_status(*o); });
}

}  // namespace qtraj::cli
