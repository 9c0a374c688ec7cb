// MPC replies under packet loss: one session, one update every control period (paced on the wall
// clock, as a vehicle sends them), each waited for up to --timeout. Run it inside a network
// namespace with iptables drops (bench/mpc_loss_sweep.sh does); on its own it measures loopback.
// The measured state is the plan's own prediction, so every update is plausible and the figure
// is the transport's, not the controller's. Prints figures; asserts nothing.
//
//   bench_dds_mpc_loss [--domain N] [--updates N] [--period S] [--timeout S] [--task FILE]
//
// Last line, for scripts:  sent=N answered=N missed=N late=N dup_user=N dup_dropped=N
//                          p50_ms=X p99_ms=X max_ms=X
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <string>
#include <thread>

#include "bench/dds_bench_util.hpp"
#include "client/qtraj_client.hpp"

using namespace qtraj;

namespace {

// The plan's state at time t (linear between its nodes, held past the ends).
std::vector<double> predicted_state(const MpcPlan& p, double t) {
  const double s = std::clamp((t - p.time_s) / p.interval_s, 0.0, static_cast<double>(p.intervals));
  const int j = std::min(static_cast<int>(s), p.intervals - 1);
  const double a = s - j;
  std::vector<double> x(static_cast<size_t>(p.nx));
  for (int i = 0; i < p.nx; ++i)
    x[static_cast<size_t>(i)] = (1 - a) * p.states[static_cast<size_t>(j * p.nx + i)] +
                                a * p.states[static_cast<size_t>((j + 1) * p.nx + i)];
  return x;
}

}  // namespace

int main(int argc, char** argv) {
  int domain = 203, updates = 60;
  double period = 0.2, timeout = 5.0;
  std::string task_path = QTRAJ_SOURCE_DIR "/tests/dds/tasks/mpc_quadrotor.json";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--domain")) domain = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--updates")) updates = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--period")) period = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--timeout")) timeout = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--task")) task_path = argv[i + 1];
    else {
      std::fprintf(stderr, "unknown option %s\n", argv[i]);
      return 2;
    }
  }
  bench::default_to_loopback();
  std::ifstream in(task_path);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  bench::Server server(domain, "bench-loss", 1);
  ClientOptions co;
  co.domain = domain;
  co.discovery_timeout_s = 30;
  co.match_timeout_s = 30;
  Client client(co);
  if (client.wait_for_servers(1, 30.0) < 1) {
    std::fprintf(stderr, "no server\n");
    return 1;
  }
  MpcOpenOptions oo;
  oo.timeout_s = 120;
  MpcPlan plan = client.mpc_open("loss", text, 0.0, {}, oo);
  if (!plan.has_plan()) {
    std::fprintf(stderr, "open failed: %s: %s\n", to_string(plan.status), plan.message.c_str());
    return 1;
  }
  std::vector<double> latency;
  std::set<int64_t> seen;
  int answered = 0, missed = 0, late = 0, dup_user = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int k = 1; k <= updates; ++k) {
    std::this_thread::sleep_until(start + std::chrono::duration<double>(k * period));
    const double t = k * period;
    const auto sent = std::chrono::steady_clock::now();
    try {
      MpcPlan up = client.mpc_update("loss", t, predicted_state(plan, t), timeout);
      const double lat = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
      latency.push_back(lat);
      ++answered;
      if (lat > period) ++late;
      if (!seen.insert(up.id.sequence).second) ++dup_user;
      if (up.has_plan()) plan = std::move(up);
    } catch (const TimeoutError&) {
      ++missed;
    }
  }
  client.mpc_close("loss", 30.0);
  std::printf("MPC updates every %.3f s, timeout %.1f s: %d sent, %d answered, %d missed, %d later than the "
              "period, %d duplicated to the user, %llu duplicate replies dropped by the client\n",
              period, timeout, updates, answered, missed, late, dup_user,
              static_cast<unsigned long long>(client.duplicates_dropped()));
  std::printf("latency p50 %.2f ms  p99 %.2f ms  max %.2f ms\n", 1e3 * bench::percentile(latency, 0.5),
              1e3 * bench::percentile(latency, 0.99), 1e3 * bench::percentile(latency, 1.0));
  std::printf("sent=%d answered=%d missed=%d late=%d dup_user=%d dup_dropped=%llu p50_ms=%.2f p99_ms=%.2f "
              "max_ms=%.2f\n",
              updates, answered, missed, late, dup_user, static_cast<unsigned long long>(client.duplicates_dropped()),
              1e3 * bench::percentile(latency, 0.5), 1e3 * bench::percentile(latency, 0.99),
              1e3 * bench::percentile(latency, 1.0));
  return 0;
}
