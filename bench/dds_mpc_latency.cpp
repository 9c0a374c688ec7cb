// MPC update latency over loopback DDS: the paper's MPC test (quadrotor, 20 nodes over an 8 s
// sliding window, one update every 0.2 s, wind gusts), closed loop with the SUNDIALS reference
// plant. Latency = client send to reply received. Prints figures; asserts nothing.
// The legs of each update (client write -> server take -> worker -> solve -> back -> reply ->
// client take) come from the server's --log-mpc-updates lines (steady-clock stamps, one machine),
// read from its log file (--server-log, default /tmp/qtraj-bench-mpc-<pid>.log).
//
//   bench_dds_mpc_latency [--domain N] [--runs N] [--iterations N] [--task FILE] [--server-log FILE]
//                         [--workers N] [--idle-ms MS] [--server-arg ARG]...  (ARG: one more
//                         server argument, e.g. --mpc-spin-us=0)
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>

#include "bench/dds_bench_util.hpp"
#include "client/qtraj_client.hpp"
#include "server/mpc_session.hpp"
#include "solver/reference_integrator.hpp"
#include "task/task.hpp"

using namespace qtraj;

namespace {

struct Sent {  // one update as the client saw it
  std::string session;
  double t = 0.0;
  int64_t send_ns = 0, recv_ns = 0;
};

struct RunFigures {
  std::vector<double> latency, solve;
  std::vector<Sent> sent;
  double goal_error = 0.0;
  int missed = 0;
};

RunFigures closed_loop(Client& client, const std::string& text, const Task& task, const MpcSettings& s,
                       int iterations, const std::string& session, double idle_s = 0.0) {
  RunFigures f;
  const ModelInfo& m = *task.model;
  const OcpProblem& p = task.problem;
  const int ix = m.parameter_index("fx_ext");
  std::map<std::tuple<double, double, double>, std::unique_ptr<ReferenceSimulator>> sims;
  auto sim_for = [&](const Eigen::Vector3d& force) -> ReferenceSimulator& {
    auto key = std::make_tuple(force[0], force[1], force[2]);
    auto& ptr = sims[key];
    if (!ptr) {
      Eigen::VectorXd par = p.model_parameters;
      if (ix >= 0) par.segment<3>(ix) += force;
      ptr = std::make_unique<ReferenceSimulator>(m, par, 1e-9, 1e-9);
    }
    return *ptr;
  };
  Eigen::VectorXd x = p.initial_lower;
  MpcOpenOptions oo;
  oo.max_iterations = iterations;
  MpcPlan plan = client.mpc_open(session, text, 0.0, std::vector<double>(x.data(), x.data() + x.size()), oo);
  if (!plan.has_plan()) {
    std::fprintf(stderr, "open failed: %s: %s\n", to_string(plan.status), plan.message.c_str());
    std::exit(1);
  }
  const double period = s.control_period;
  const int steps = static_cast<int>(std::floor(s.duration / period + 1e-9));
  auto replied = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) {
    const double t = k * period;
    if (k > 0) {
      // --idle-ms: the vehicle flies on for that long after a reply (the plant's simulation
      // included) before it sends the next update, as a loop at its control rate leaves the
      // worker idle; 0: back to back.
      if (idle_s > 0.0) std::this_thread::sleep_until(replied + std::chrono::duration<double>(idle_s));
      const std::vector<double> state(x.data(), x.data() + x.size());
      const int64_t sent = bench::steady_ns();
      try {
        MpcPlan up = client.mpc_update(session, t, state, 1.0);
        const int64_t received = bench::steady_ns();
        replied = std::chrono::steady_clock::now();
        f.latency.push_back(1e-9 * static_cast<double>(received - sent));
        f.sent.push_back({session, t, sent, received});
        f.solve.push_back(up.solve_time_s);
        if (up.has_plan()) plan = std::move(up);
      } catch (const TimeoutError&) {
        ++f.missed;
        replied = std::chrono::steady_clock::now();
      }
    }
    int j = static_cast<int>(std::floor((t - plan.time_s) / plan.interval_s + 1e-9));
    j = std::clamp(j, 0, plan.intervals - 1);
    const Eigen::VectorXd u = Eigen::Map<const Eigen::VectorXd>(plan.controls.data() + j * plan.nu, plan.nu);
    // Split the period where a gust starts or ends.
    std::vector<double> cuts{t, t + period};
    for (const auto& d : s.disturbances)
      for (double c : {d.start, d.end})
        if (c > t + 1e-9 && c < t + period - 1e-9) cuts.push_back(c);
    std::sort(cuts.begin(), cuts.end());
    for (size_t c = 0; c + 1 < cuts.size(); ++c) {
      Eigen::VectorXd xe;
      ReferenceSimulator& sim = sim_for(disturbance_at(s, 0.5 * (cuts[c] + cuts[c + 1])));
      if (!sim.simulate(x, u, cuts[c], cuts[c + 1], {}, nullptr, &xe)) {
        std::fprintf(stderr, "simulation failed at t = %g: %s\n", cuts[c], sim.message().c_str());
        std::exit(1);
      }
      x = xe;
    }
  }
  client.mpc_close(session);
  double e = 0.0;
  for (int i = 0; i < 3; ++i) e += std::pow(x[i] - p.terminal_lower[i], 2);
  f.goal_error = std::sqrt(e);
  return f;
}

// The server's per-update log lines: "session=S ... t=T take_ns=A reply_ns=B legs_us: k=v ...".
std::map<std::pair<std::string, std::string>, std::map<std::string, double>> read_legs(const std::string& path) {
  std::map<std::pair<std::string, std::string>, std::map<std::string, double>> out;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.find(" mpc-update ") == std::string::npos || line.find(" legs_us: ") == std::string::npos) continue;
    std::istringstream words(line);
    std::string w, session, t;
    std::map<std::string, double> legs;
    while (words >> w) {
      const size_t eq = w.find('=');
      if (eq == std::string::npos) continue;
      const std::string k = w.substr(0, eq), v = w.substr(eq + 1);
      if (k == "session") session = v;
      else if (k == "t") t = v;
      else if (v != "-" && !v.empty() && (std::isdigit(static_cast<unsigned char>(v[0])) || v[0] == '-'))
        legs[k] = std::strtod(v.c_str(), nullptr);
    }
    if (!session.empty() && !t.empty()) out[{session, t}] = legs;
  }
  return out;
}

void print_legs(const std::vector<Sent>& sent, const std::string& log_path) {
  const auto logged = read_legs(log_path);
  const char* names[][2] = {
      {"dds_in", "client write -> server take (client lib, DDS, server wake-up, take)"},
      {"to_slot", "server take -> slot thread (checks, queue, thread wake-up)"},
      {"to_worker", "slot -> worker has the frame (header, pipe, worker wake-up)"},
      {"worker_parse", "worker: fields of the job, session look-up"},
      {"update", "worker: MpcSession::update (shift, solve; prepared: feedback only)"},
      {"solve", "  of which solve() or the feedback (Solution::solve_time_s)"},
      {"prepare", "worker: the preparation before it, after the last reply (prepared)"},
      {"prepare_wait", "  the job waited in the pipe for the preparation's end"},
      {"build", "worker: result serialisation (x, u, K)"},
      {"to_server", "worker -> slot has the result (pipe, wake-up, frame)"},
      {"result_parse", "slot: result fields"},
      {"reply", "slot: reply mapped and written (dds_write)"},
      {"dds_out", "server reply written -> client has it (DDS, client wake-up)"},
      {"total", "end to end (client send -> reply received)"},
      {"outside", "end to end less the worker's update: the request path's own cost"},
  };
  std::map<std::string, std::vector<double>> v;
  size_t matched = 0;
  for (const auto& s : sent) {
    char t[32];
    std::snprintf(t, sizeof t, "%.6f", s.t);
    auto it = logged.find({s.session, t});
    if (it == logged.end()) continue;
    ++matched;
    std::map<std::string, double> legs = it->second;
    if (legs.count("take_ns")) legs["dds_in"] = 1e-3 * (legs["take_ns"] - static_cast<double>(s.send_ns));
    if (legs.count("reply_ns")) legs["dds_out"] = 1e-3 * (static_cast<double>(s.recv_ns) - legs["reply_ns"]);
    legs["total"] = 1e-3 * static_cast<double>(s.recv_ns - s.send_ns);
    if (legs.count("update")) legs["outside"] = legs["total"] - legs["update"];
    for (auto& row : names)
      if (legs.count(row[0])) v[row[0]].push_back(legs[row[0]]);
  }
  std::printf("  legs of %zu of %zu updates (server log %s), microseconds:\n", matched, sent.size(), log_path.c_str());
  std::printf("    %-13s %-68s %9s %9s %5s\n", "leg", "", "p50", "p99", "n");
  for (auto& row : names) {
    const auto& x = v[row[0]];
    if (x.empty()) continue;
    std::printf("    %-13s %-68s %9.1f %9.1f %5zu\n", row[0], row[1], bench::percentile(x, 0.5),
                bench::percentile(x, 0.99), x.size());
  }
}

}  // namespace

int main(int argc, char** argv) {
  int domain = 201, runs = 3, iterations = 0, workers = 1;
  double idle_s = 0.0;
  std::string task_path = QTRAJ_SOURCE_DIR "/tests/dds/tasks/mpc_quadrotor.json";
  std::string log_path = "/tmp/qtraj-bench-mpc-" + std::to_string(getpid()) + ".log";
  bool keep_log = false;  // the default file is removed at the end, a --server-log kept
  std::vector<std::string> server_args = {"--log-mpc-updates"};
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--domain")) domain = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--runs")) runs = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--iterations")) iterations = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--task")) task_path = argv[i + 1];
    else if (!std::strcmp(argv[i], "--server-log")) log_path = argv[i + 1], keep_log = true;
    else if (!std::strcmp(argv[i], "--workers")) workers = std::max(1, std::atoi(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--idle-ms")) idle_s = std::max(0.0, 1e-3 * std::atof(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--server-arg")) server_args.push_back(argv[i + 1]);  // e.g. --mpc-spin-us=0
  }
  bench::default_to_loopback();
  std::ifstream in(task_path);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string text = ss.str();
  nlohmann::json j = nlohmann::json::parse(text);
  const MpcSettings settings = take_mpc_section(&j);
  const Task task = parse_task(j, "");
  bench::Server server(domain, "bench-mpc", workers, server_args, log_path);
  ClientOptions co;
  co.domain = domain;
  co.discovery_timeout_s = 20;
  Client client(co);
  if (client.wait_for_servers(1, 20.0) < 1) {
    std::fprintf(stderr, "no server\n");
    return 1;
  }
  char pacing[64] = "updates back to back";
  if (idle_s > 0.0) std::snprintf(pacing, sizeof pacing, "each update %g ms after the last reply", 1e3 * idle_s);
  std::printf("MPC update latency over loopback DDS: %s (%s), %d intervals over %.1f s, update every %.2f s, "
              "%.1f s closed loop, %zu gust(s), %d worker process(es), %s\n",
              task.name.c_str(), task.model->name.c_str(), task.problem.intervals, task.problem.horizon,
              settings.control_period, settings.duration, settings.disturbances.size(), workers,
              pacing);
  const int iters = iterations > 0 ? iterations : settings.max_iterations;
  RunFigures all;
  for (int r = 0; r < runs; ++r) {
    RunFigures f = closed_loop(client, text, task, settings, iters, "lat" + std::to_string(r), idle_s);
    all.latency.insert(all.latency.end(), f.latency.begin(), f.latency.end());
    all.solve.insert(all.solve.end(), f.solve.begin(), f.solve.end());
    all.sent.insert(all.sent.end(), f.sent.begin(), f.sent.end());
    all.missed += f.missed;
    all.goal_error = std::max(all.goal_error, f.goal_error);
  }
  std::printf("  %d iteration(s)/update: %zu updates  latency p50 %.3f ms  p99 %.3f ms  max %.3f ms   "
              "solve p50 %.3f ms  p99 %.3f ms   missed %d   distance to goal at the end %.4f m\n",
              iters, all.latency.size(), 1e3 * bench::percentile(all.latency, 0.5),
              1e3 * bench::percentile(all.latency, 0.99), 1e3 * bench::percentile(all.latency, 1.0),
              1e3 * bench::percentile(all.solve, 0.5), 1e3 * bench::percentile(all.solve, 0.99), all.missed,
              all.goal_error);
  print_legs(all.sent, log_path);
  if (!keep_log) std::printf("  (server log %s removed at the end; --server-log FILE keeps it)\n", log_path.c_str());
  // The same loop with a fully converged MPC (up to 100 iterations per update), for reference.
  RunFigures conv = closed_loop(client, text, task, settings, 100, "converged");
  std::printf("  converged reference:  %zu updates  latency p50 %.3f ms  p99 %.3f ms   distance to goal at the end %.4f m\n",
              conv.latency.size(), 1e3 * bench::percentile(conv.latency, 0.5),
              1e3 * bench::percentile(conv.latency, 0.99), conv.goal_error);
  if (!keep_log) std::remove(log_path.c_str());
  return 0;
}
