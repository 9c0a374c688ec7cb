// `qtraj mpc TASK`: a closed loop through a qtraj-server. The vehicle is simulated here with the
// SUNDIALS reference integrator (qtraj::ReferenceSimulator), disturbed by the task's "mpc"
// disturbances (piecewise-constant external force: the model's fx_ext, fy_ext, fz_ext, unknown
// to the controller); every control period the measured state goes to the server, the returned
// u_0 is applied for one period. Writes the executed trajectory and the per-update latencies.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <string>

#include "client/cli_common.hpp"
#include "client/cli_progress.hpp"
#include "client/qtraj_client.hpp"
#include "server/mpc_session.hpp"
#include "solver/reference_integrator.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj::cli {
namespace {

struct MpcCliOptions {
  std::string task_path, output_path = "mpc_run.json", session = "vehicle", server;
  int domain = -1, max_iterations = 0;
  std::string partition;
  double duration = 0.0, period = 0.0, timeout = 1.0;
  bool quiet = false, no_progress = false;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * (v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double a = pos - i;
  return i + 1 < v.size() ? (1 - a) * v[i] + a * v[i + 1] : v[i];
}

// Simulators keyed by the disturbance force (each one has its parameter vector fixed).
class Plant {
 public:
  Plant(const ModelInfo& m, const Eigen::VectorXd& p) : model_(m), p_(p) {
    ix_ = m.parameter_index("fx_ext");
    iy_ = m.parameter_index("fy_ext");
    iz_ = m.parameter_index("fz_ext");
  }
  bool disturbable() const { return ix_ >= 0 && iy_ >= 0 && iz_ >= 0; }

  // Integrates one period with u held, splitting at disturbance changes; appends dense samples.
  bool step(const MpcSettings& s, const Eigen::VectorXd& x0, const Eigen::VectorXd& u, double t0,
            double t1, int samples, std::vector<double>* ts, std::vector<Eigen::VectorXd>* xs,
            Eigen::VectorXd* x_end, std::string* err) {
    std::vector<double> cuts{t0, t1};
    for (const auto& d : s.disturbances)
      for (double c : {d.start, d.end})
        if (c > t0 + 1e-9 && c < t1 - 1e-9) cuts.push_back(c);
    std::sort(cuts.begin(), cuts.end());
    Eigen::VectorXd x = x0;
    for (size_t k = 0; k + 1 < cuts.size(); ++k) {
      const double a = cuts[k], b = cuts[k + 1];
      const Eigen::Vector3d f = disturbance_at(s, 0.5 * (a + b));
      ReferenceSimulator& sim = simulator(f);
      std::vector<double> st;
      for (int i = 1; i <= samples; ++i) {
        const double t = t0 + (t1 - t0) * i / samples;
        if (t > a + 1e-12 && t <= b + 1e-12) st.push_back(std::min(t, b));
      }
      Eigen::MatrixXd out;
      Eigen::VectorXd xe;
      if (!sim.simulate(x, u, a, b, st, &out, &xe)) {
        *err = sim.message();
        return false;
      }
      for (size_t i = 0; i < st.size(); ++i) {
        ts->push_back(st[i]);
        xs->push_back(out.row(static_cast<Eigen::Index>(i)).transpose());
      }
      x = xe;
    }
    *x_end = x;
    return true;
  }

 private:
  ReferenceSimulator& simulator(const Eigen::Vector3d& f) {
    const auto key = std::make_tuple(f[0], f[1], f[2]);
    auto it = sims_.find(key);
    if (it != sims_.end()) return *it->second;
    Eigen::VectorXd p = p_;
    if (disturbable()) {
      p[ix_] += f[0];
      p[iy_] += f[1];
      p[iz_] += f[2];
    }
    auto sim = std::make_unique<ReferenceSimulator>(model_, p, 1e-9, 1e-9);
    return *(sims_[key] = std::move(sim));
  }

  const ModelInfo& model_;
  Eigen::VectorXd p_;
  int ix_ = -1, iy_ = -1, iz_ = -1;
  std::map<std::tuple<double, double, double>, std::unique_ptr<ReferenceSimulator>> sims_;
};

nlohmann::json rows(const std::vector<Eigen::VectorXd>& v) {
  nlohmann::json a = nlohmann::json::array();
  for (const auto& x : v) a.push_back(std::vector<double>(x.data(), x.data() + x.size()));
  return a;
}

int run_mpc(const MpcCliOptions& o) {
  std::string text;
  {
    std::ifstream f(o.task_path, std::ios::binary);
    if (!f) {
      std::cerr << "qtraj mpc: cannot read " << o.task_path << "\n";
      return kExitInvalid;
    }
    std::ostringstream ss;
    ss << f.rdbuf();
    text = ss.str();
  }
  std::error_code ec;
  const std::string base_dir = std::filesystem::absolute(o.task_path, ec).parent_path().string();
  // The plant's own copy of the task: model, parameters, initial state, goal.
  MpcSettings settings;
  Task task;
  try {
    nlohmann::json j = parse_json_limited(text, "<json>");  // depth and size limits
    settings = take_mpc_section(&j);
    task = parse_task(j, base_dir);
  } catch (const TaskError& e) {
    std::cerr << "qtraj mpc: invalid task " << o.task_path << ": " << e.what() << "\n";
    return kExitInvalid;
  }
  const OcpProblem& p = task.problem;
  const ModelInfo& m = *task.model;
  if (!(p.initial_lower.array() == p.initial_upper.array()).all()) {
    std::cerr << "qtraj mpc: the task's initial state must be fixed (the simulated vehicle starts there)\n";
    return kExitInvalid;
  }
  const double period = o.period > 0 ? o.period : settings.control_period;
  const double duration = o.duration > 0 ? o.duration : settings.duration;
  const int steps = static_cast<int>(std::floor(duration / period + 1e-9));
  Plant plant(m, p.model_parameters);
  if (!settings.disturbances.empty() && !plant.disturbable()) {
    std::cerr << "qtraj mpc: model " << m.name << " has no fx_ext/fy_ext/fz_ext parameters for disturbances\n";
    return kExitInvalid;
  }

  std::vector<double> t_exec{0.0}, t_dense{0.0};
  std::vector<Eigen::VectorXd> x_exec{p.initial_lower}, x_dense{p.initial_lower}, u_exec;
  nlohmann::json updates = nlohmann::json::array();
  std::vector<double> latencies, solve_times;
  int missed = 0, not_ok = 0;
  try {
    ClientOptions co;
    co.domain = o.domain;
    co.partition = o.partition;
    Client client(co);
    MpcOpenOptions oo;
    oo.max_iterations = o.max_iterations;
    oo.server_id = o.server;
    oo.base_dir = base_dir;
    const Eigen::VectorXd& x0 = p.initial_lower;
    MpcPlan plan = client.mpc_open(o.session, text, 0.0, std::vector<double>(x0.data(), x0.data() + x0.size()), oo);
    if (!plan.has_plan()) {
      std::cerr << "qtraj mpc: opening the session failed: " << to_string(plan.status) << ": " << plan.message << "\n";
      return plan.status == SolveStatus::kInvalidRequest ? kExitInvalid : kExitError;
    }
    if (!o.quiet)
      std::cout << "session     " << o.session << " on " << plan.server_id << " (cold solve "
                << plan.iterations << " iterations, " << plan.solve_time_s << " s, " << to_string(plan.status)
                << ")\n";
    MpcPlan current = plan;
    ProgressLine progress(!o.quiet && !o.no_progress);
    Eigen::VectorXd x = x0;
    for (int k = 0; k < steps; ++k) {
      const double t = k * period;
      if (k > 0) {
        const auto sent = std::chrono::steady_clock::now();
        try {
          MpcPlan up = client.mpc_update(o.session, t, std::vector<double>(x.data(), x.data() + x.size()), o.timeout);
          const double lat = std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count();
          latencies.push_back(lat);
          solve_times.push_back(up.solve_time_s);
          if (!is_success(up.status) && up.status != SolveStatus::kMaxIterations) ++not_ok;
          updates.push_back({{"t", t}, {"latency_s", lat}, {"solve_time_s", up.solve_time_s},
                             {"iterations", up.iterations}, {"status", to_string(up.status)},
                             {"objective", up.objective}});
          // An UNSAFE_PATH window enters an obstacle between its nodes: keep flying the last
          // safe plan instead.
          if (up.has_plan() && up.status != SolveStatus::kUnsafePath) current = std::move(up);
        } catch (const TimeoutError& e) {
          ++missed;
          updates.push_back({{"t", t}, {"status", "TIMEOUT"}, {"message", e.what()}});
        }
      }
      // u_0 of the latest plan, or the plan's control at this time when the update was missed.
      const int nu = current.nu;
      int j = static_cast<int>(std::floor((t - current.time_s) / current.interval_s + 1e-9));
      j = std::clamp(j, 0, std::max(0, current.intervals - 1));
      Eigen::VectorXd u(nu);
      for (int i = 0; i < nu; ++i) u[i] = current.controls[static_cast<size_t>(j * nu + i)];
      Eigen::VectorXd x_next;
      std::string err;
      if (!plant.step(settings, x, u, t, t + period, 10, &t_dense, &x_dense, &x_next, &err)) {
        std::cerr << "qtraj mpc: simulation failed at t = " << t << ": " << err << "\n";
        return kExitError;
      }
      u_exec.push_back(u);
      x = x_next;
      t_exec.push_back(t + period);
      x_exec.push_back(x);
      if (progress.enabled()) {
        const Eigen::Vector3d f = disturbance_at(settings, t);
        char b[200];
        std::snprintf(b, sizeof b, "  t %6.2f / %.2f s  update %d/%d  latency %.1f ms  x y z (%.2f, %.2f, %.2f)%s",
                      t + period, steps * period, k, steps - 1, latencies.empty() ? 0.0 : 1e3 * latencies.back(),
                      x[0], x[1], x[2], f.norm() > 0 ? "  gust" : "");
        progress.show(b, k + 1 == steps);
      }
    }
    progress.clear();
    client.mpc_close(o.session);
  } catch (const NoServerError& e) {
    std::cerr << "qtraj mpc: " << e.what() << " (start one with qtraj-server; check --domain and CYCLONEDDS_URI)\n";
    return kExitError;
  } catch (const std::exception& e) {
    std::cerr << "qtraj mpc: " << e.what() << "\n";
    return kExitError;
  }

  // Distance to the goal: the terminal constraint's position where it is fixed.
  const Eigen::VectorXd& xe = x_exec.back();
  double goal_error = 0.0;
  int constrained = 0;
  for (int i = 0; i < 3; ++i)
    if (p.terminal_lower[i] == p.terminal_upper[i]) {
      goal_error += std::pow(xe[i] - p.terminal_lower[i], 2);
      ++constrained;
    }
  goal_error = std::sqrt(goal_error);
  nlohmann::json out;
  out["format"] = "qtraj-mpc-run-1";
  out["task"] = task.name;
  out["model"] = m.name;
  out["state_names"] = m.state_names;
  out["control_names"] = m.control_names;
  out["control_period"] = period;
  out["disturbances"] = nlohmann::json::array();
  for (const auto& d : settings.disturbances)
    out["disturbances"].push_back({{"start", d.start}, {"end", d.end}, {"force", {d.force[0], d.force[1], d.force[2]}}});
  // The task's obstacles and bounds, so that `qtraj plot` draws them with the run.
  out["obstacles"] = nlohmann::json::array();
  for (const auto& ob : p.obstacles) {
    nlohmann::json e = {{"center", {ob.center[0], ob.center[1], ob.center[2]}}, {"A", nlohmann::json::array()}};
    for (int r = 0; r < 3; ++r) e["A"].push_back({ob.A(r, 0), ob.A(r, 1), ob.A(r, 2)});
    if (ob.point >= 0 && ob.point < static_cast<int>(m.point_names.size())) e["point"] = m.point_names[ob.point];
    out["obstacles"].push_back(e);
  }
  auto bound = [](const Eigen::VectorXd& v) {
    nlohmann::json a = nlohmann::json::array();
    for (int i = 0; i < v.size(); ++i) a.push_back(std::isfinite(v[i]) ? nlohmann::json(v[i]) : nlohmann::json(nullptr));
    return a;
  };
  out["bounds"] = {{"state_lower", bound(p.state_lower)}, {"state_upper", bound(p.state_upper)},
                   {"control_lower", bound(p.control_lower)}, {"control_upper", bound(p.control_upper)}};
  out["executed"] = {{"t", t_exec}, {"x", rows(x_exec)}, {"u", rows(u_exec)}};
  out["samples"] = {{"t", t_dense}, {"x", rows(x_dense)}};
  out["updates"] = updates;
  out["latency_s"] = {{"p50", percentile(latencies, 0.5)}, {"p99", percentile(latencies, 0.99)},
                      {"max", latencies.empty() ? 0.0 : *std::max_element(latencies.begin(), latencies.end())},
                      {"count", latencies.size()}, {"missed", missed}};
  out["solve_time_s"] = {{"p50", percentile(solve_times, 0.5)}, {"p99", percentile(solve_times, 0.99)}};
  if (constrained > 0) out["final_position_error_m"] = goal_error;
  try {
    write_json_file(o.output_path, out);
  } catch (const std::exception& e) {
    std::cerr << "qtraj mpc: " << e.what() << "\n";
    return kExitError;
  }
  if (!o.quiet) {
    std::printf("updates     %zu every %.3f s over %.2f s; %d missed (timeout), %d not converged/limited\n",
                latencies.size(), period, steps * period, missed, not_ok);
    std::printf("latency     p50 %.2f ms   p99 %.2f ms   max %.2f ms (send to reply)\n",
                1e3 * percentile(latencies, 0.5), 1e3 * percentile(latencies, 0.99),
                latencies.empty() ? 0.0 : 1e3 * *std::max_element(latencies.begin(), latencies.end()));
    std::printf("solve time  p50 %.2f ms   p99 %.2f ms (in the worker)\n", 1e3 * percentile(solve_times, 0.5),
                1e3 * percentile(solve_times, 0.99));
    std::printf("end state   x y z = (%.4f, %.4f, %.4f)", xe[0], xe[1], xe[2]);
    if (constrained > 0) std::printf("   distance to the goal %.4f m", goal_error);
    std::printf("\noutput      %s\n", o.output_path.c_str());
  }
  return missed > 0 ? kExitNotSolved : kExitOk;
}

}  // namespace

void add_mpc_command(CLI::App& app, int& exit_code) {
  auto o = std::make_shared<MpcCliOptions>();
  CLI::App* cmd = app.add_subcommand(
      "mpc",
      "Closed-loop MPC through a qtraj-server: simulate the vehicle (SUNDIALS), send the measured state every\n"
      "control period, apply the returned control; write the executed trajectory and the update latencies.\n"
      "Options default to the task's \"mpc\" section. Exit codes: 0 done, 1 updates missed, 2 invalid task, 3 error.");
  cmd->add_option("task", o->task_path, "task file (JSON) with an optional \"mpc\" section")->required();
  cmd->add_option("-o,--output", o->output_path, "run file to write (JSON)");
  cmd->add_option("--domain", o->domain, "DDS domain id (default: Cyclone's; CYCLONEDDS_URI applies)")
      ->check(CLI::Range(0, 232));
  add_partition_option(cmd, o->partition);
  cmd->add_option("--duration", o->duration, "s of closed loop (default: mpc.duration)")->check(CLI::PositiveNumber);
  cmd->add_option("--period", o->period, "s between updates (default: mpc.control_period)")->check(CLI::PositiveNumber);
  cmd->add_option("--max-iterations", o->max_iterations, "NLP iterations per update (default: mpc.max_iterations)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--timeout", o->timeout, "s to wait for each update's reply")->check(CLI::PositiveNumber);
  cmd->add_option("--session", o->session, "session id (the vehicle's name)");
  cmd->add_option("--server", o->server, "server id (default: the least-loaded live one)");
  cmd->add_flag("--no-progress", o->no_progress, "no live progress line (shown only on a terminal)");
  cmd->add_flag("-q,--quiet", o->quiet, "print no summary and no progress");
  cmd->callback([o, &exit_code] { exit_code = run_mpc(*o); });
}

}  // namespace qtraj::cli
