// Fleet throughput over loopback DDS: V simulated vehicles, each with its own MPC session, send
// updates at 5 Hz (phases staggered) to one server; V grows until the p99 latency passes 50 ms
// or a reply is lost. Vehicles follow their own predictions (perfect model), which keeps the
// client's share of the 2 cores small. Prints a table; asserts nothing.
//
//   bench_dds_fleet_throughput [--domain N] [--workers N] [--seconds S] [--max V] [--step V]
//                              [--feedback advanced-step|qp]   (the task's mpc.feedback)
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <future>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/dds_bench_util.hpp"
#include "client/qtraj_client.hpp"

using namespace qtraj;
using Clock = std::chrono::steady_clock;

namespace {

struct Vehicle {
  std::string session;
  MpcPlan plan;
  std::future<MpcPlan> pending;
  double t = 0.0;  // vehicle clock of the last update
  Clock::time_point sent;
};

std::vector<double> predicted_state(const MpcPlan& p, double dt) {  // linear between nodes
  const double a = std::min(1.0, dt / p.interval_s);
  std::vector<double> x(p.nx);
  for (int i = 0; i < p.nx; ++i) x[i] = (1 - a) * p.states[i] + a * p.states[p.nx + i];
  return x;
}

}  // namespace

int main(int argc, char** argv) {
  int domain = 202, workers = 2, max_v = 300, step = 25;
  double seconds = 4.0;
  std::string feedback;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--domain")) domain = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--workers")) workers = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--seconds")) seconds = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--max")) max_v = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--step")) step = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--feedback")) feedback = argv[i + 1];
  }
  bench::default_to_loopback();
  std::ifstream in(QTRAJ_SOURCE_DIR "/tests/dds/tasks/mpc_quadrotor.json");
  std::stringstream ss;
  ss << in.rdbuf();
  nlohmann::json task = nlohmann::json::parse(ss.str());
  if (!feedback.empty()) task["mpc"]["feedback"] = feedback;
  const std::string text = task.dump();
  std::printf("mpc.feedback: %s\n", feedback.empty() ? "the task's (advanced-step by default)" : feedback.c_str());
  bench::Server server(domain, "bench-fleet", workers, {"--queue", "1000"});
  ClientOptions co;
  co.domain = domain;
  co.discovery_timeout_s = 20;
  Client client(co);
  if (client.wait_for_servers(1, 20.0) < 1) {
    std::fprintf(stderr, "no server\n");
    return 1;
  }
  const double period = 0.2;
  std::printf("Fleet throughput over loopback DDS: one server, %d worker processes, MPC updates at 5 Hz per "
              "vehicle (quadrotor, 20 nodes over 8 s, 1 iteration), %.0f s per level\n", workers, seconds);
  std::printf("%9s %10s %9s %9s %9s %9s %7s %7s\n", "vehicles", "updates/s", "p50 ms", "p99 ms", "max ms",
              "solve p50", "lost", "busy");
  std::vector<Vehicle> fleet;
  for (int target = step; target <= max_v; target += step) {
    // Open the new vehicles' sessions, a few at a time (a short cold solve each: the figure
    // measured here is the update rate, not the open).
    while (static_cast<int>(fleet.size()) < target) {
      std::vector<std::future<MpcPlan>> opens;
      const size_t first = fleet.size();
      for (int k = 0; k < 8 && static_cast<int>(fleet.size()) < target; ++k) {
        Vehicle v;
        v.session = "v" + std::to_string(fleet.size());
        fleet.push_back(std::move(v));
        opens.push_back(std::async(std::launch::async, [&client, &text, s = fleet.back().session] {
          MpcOpenOptions oo;
          oo.timeout_s = 120;
          oo.time_budget_s = 0.3;
          return client.mpc_open(s, text, 0.0, {}, oo);
        }));
      }
      for (size_t k = 0; k < opens.size(); ++k) {
        fleet[first + k].plan = opens[k].get();
        if (!fleet[first + k].plan.has_plan()) {
          std::fprintf(stderr, "open %s failed: %s\n", fleet[first + k].session.c_str(),
                       fleet[first + k].plan.message.c_str());
          return 1;
        }
      }
    }
    std::vector<double> lat, solve;
    int lost = 0, busy = 0, sent = 0;
    const auto start = Clock::now();
    const int n = static_cast<int>(fleet.size());
    const int rounds = static_cast<int>(seconds / period);
    for (int r = 0; r < rounds; ++r) {
      for (int k = 0; k < n; ++k) {
        Vehicle& v = fleet[k];
        const auto due = start + std::chrono::duration_cast<Clock::duration>(
                                     std::chrono::duration<double>(r * period + period * k / n));
        std::this_thread::sleep_until(due);
        if (v.pending.valid()) {
          try {
            MpcPlan p = v.pending.get();
            lat.push_back(p.round_trip_s);
            solve.push_back(p.solve_time_s);
            if (p.status == SolveStatus::kBusy) ++busy;
            if (p.has_plan()) v.plan = std::move(p);
          } catch (const TimeoutError&) {
            ++lost;
          }
        }
        const std::vector<double> x = predicted_state(v.plan, period);
        v.t += period;
        v.pending = client.mpc_update_async(v.session, v.t, x, 1.0);
        ++sent;
      }
    }
    for (auto& v : fleet) {
      if (!v.pending.valid()) continue;
      try {
        MpcPlan p = v.pending.get();
        lat.push_back(p.round_trip_s);
        solve.push_back(p.solve_time_s);
        if (p.status == SolveStatus::kBusy) ++busy;
        if (p.has_plan()) v.plan = std::move(p);
      } catch (const TimeoutError&) {
        ++lost;
      }
    }
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    const double p99 = bench::percentile(lat, 0.99);
    std::printf("%9d %10.0f %9.2f %9.2f %9.2f %9.2f %7d %7d\n", n, sent / elapsed, 1e3 * bench::percentile(lat, 0.5),
                1e3 * p99, 1e3 * bench::percentile(lat, 1.0), 1e3 * bench::percentile(solve, 0.5), lost, busy);
    std::fflush(stdout);
    if (p99 > 0.050 || lost > 0 || busy > 0) {
      std::printf("stop: %s at %d vehicles\n", lost > 0 ? "replies lost" : busy > 0 ? "updates superseded (BUSY)" : "p99 > 50 ms", n);
      break;
    }
  }
  for (auto& v : fleet) {
    try {
      client.mpc_close(v.session, 5.0);
    } catch (const std::exception&) {
    }
  }
  return 0;
}
