// The trajectory file: writing (trajectory_to_json, write_json_file) and reading its nodes back.
#include <algorithm>
#include <limits>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <system_error>

#include "solver/reference_integrator.hpp"
#include "solver/shooting_integrator.hpp"
#include "solver/trajectory_check.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;

json row(const Eigen::MatrixXd& m, int r) {
  json a = json::array();
  for (int c = 0; c < m.cols(); ++c) a.push_back(m(r, c));
  return a;
}

json rows(const Eigen::MatrixXd& m) {
  json a = json::array();
  for (int r = 0; r < m.rows(); ++r) a.push_back(row(m, r));
  return a;
}

json vector(const Eigen::VectorXd& v) {
  json a = json::array();
  for (int i = 0; i < v.size(); ++i) a.push_back(v[i]);
  return a;
}

// Dense sample times: k / rate for k = 0, 1, ... up to T, and T itself.
std::vector<double> sample_times(double T, double rate) {
  std::vector<double> t;
  const double n = std::floor(T * rate + 1e-9);
  for (long k = 0; k <= static_cast<long>(n); ++k) t.push_back(std::min(k / rate, T));
  if (t.empty() || t.back() < T - 1e-9) t.push_back(T);
  else t.back() = T;
  return t;
}

[[noreturn]] void bad(const std::string& field, const std::string& what) { throw TaskError(field, what); }

Eigen::MatrixXd read_matrix(const json& j, const std::string& name, int rows_expected, int cols,
                            const std::string& field) {
  if (!j.is_array() || static_cast<int>(j.size()) != rows_expected)
    bad(field, name + ": expected " + std::to_string(rows_expected) + " rows");
  Eigen::MatrixXd m(rows_expected, cols);
  for (int r = 0; r < rows_expected; ++r) {
    const json& a = j[r];
    const std::string rn = name + "[" + std::to_string(r) + "]";
    if (!a.is_array() || static_cast<int>(a.size()) != cols)
      bad(field, rn + ": expected " + std::to_string(cols) + " numbers");
    for (int c = 0; c < cols; ++c) {
      if (!a[c].is_number() || !std::isfinite(a[c].get<double>()))
        bad(field, rn + "[" + std::to_string(c) + "]: not a finite number");
      m(r, c) = a[c].get<double>();
    }
  }
  return m;
}

std::vector<std::string> read_names(const json& j, const char* key, const std::string& field) {
  auto it = j.find(key);
  if (it == j.end() || !it->is_array()) bad(field, std::string(key) + ": missing or not an array of names");
  std::vector<std::string> v;
  for (const auto& n : *it) {
    if (!n.is_string()) bad(field, std::string(key) + ": not an array of names");
    v.push_back(n.get<std::string>());
  }
  return v;
}

}  // namespace

nlohmann::json trajectory_to_json(const Task& task, const Solution& s) {
  const ModelInfo& m = *task.model;
  const OcpProblem& p = task.problem;
  const int nx = m.nx, nu = m.nu;
  const int n_free = static_cast<int>(p.free_parameters.size());

  Eigen::VectorXd free = s.free_parameters.size() == n_free ? s.free_parameters : p.guess.free_parameters;
  if (free.size() != n_free) {
    free.resize(n_free);
    for (int i = 0; i < n_free; ++i) free[i] = p.free_parameters[i].initial;
  }
  Eigen::VectorXd params = p.model_parameters;
  if (s.model_parameters.size() == params.size()) {
    params = s.model_parameters;
  } else {
    for (int i = 0; i < n_free; ++i)
      if (p.free_parameters[i].model_index >= 0) params[p.free_parameters[i].model_index] = free[i];
  }
  double T = p.horizon;
  if (const int h = p.free_horizon_index(); h >= 0) T = free[h];
  if (s.horizon > 0 && std::isfinite(s.horizon)) T = s.horizon;

  json out;
  out["format"] = kTrajectoryFormat;
  out["task"] = task.name;
  out["model"] = m.name;
  json mp = json::object();
  for (size_t i = 0; i < m.parameters.size() && static_cast<int>(i) < params.size(); ++i)
    mp[m.parameters[i].name] = params[static_cast<int>(i)];
  if (!m.urdf_path.empty()) {
    // Relative to the repository when the URDF lies inside it, so that the file is portable.
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::path urdf = fs::weakly_canonical(m.urdf_path, ec);
    const fs::path repo = fs::weakly_canonical(repository_dir(), ec);
    const fs::path rel = urdf.lexically_relative(repo);
    const bool inside = !rel.empty() && *rel.begin() != "..";
    mp["urdf"] = inside ? rel.generic_string() : urdf.generic_string();
    mp["arm_mount"] = m.arm_mount;
    // The carrier's inertia also as the paper's J_q = diag(Jxx, Jyy, Jzz), kg m^2.
    if (mp.contains("Jxx") && mp.contains("Jyy") && mp.contains("Jzz"))
      mp["J_q"] = {mp["Jxx"], mp["Jyy"], mp["Jzz"]};
  }
  out["model_parameters"] = mp;
  out["state_names"] = m.state_names;
  out["control_names"] = m.control_names;
  json par = json::object();
  par["T"] = T;
  for (int i = 0; i < n_free; ++i)
    if (p.free_parameters[i].model_index != FreeParameter::kHorizon) par[p.free_parameters[i].name] = free[i];
  out["parameters"] = par;
  // The bounds as constrained (docs/task-format.md), for plots; null where a side is infinite.
  auto bound = [](const Eigen::VectorXd& v) {
    json a = json::array();
    for (int i = 0; i < v.size(); ++i) a.push_back(std::isfinite(v[i]) ? json(v[i]) : json(nullptr));
    return a;
  };
  out["bounds"] = {{"state_lower", bound(p.state_lower)}, {"state_upper", bound(p.state_upper)},
                   {"control_lower", bound(p.control_lower)}, {"control_upper", bound(p.control_upper)}};

  json solver;
  solver["status"] = to_string(s.status);
  solver["message"] = s.message;
  solver["iterations"] = s.iterations;
  solver["solve_time_s"] = s.solve_time_s;
  solver["objective"] = s.objective;
  solver["constraint_violation"] = s.constraint_violation;
  solver["max_obstacle_slack"] = s.max_obstacle_slack;
  solver["integrator"] = p.integrator.type == IntegratorType::kCvodes ? "cvodes" : "rk4";
  if (!s.interval_substeps.empty()) solver["interval_substeps"] = s.interval_substeps;
  if (s.obstacle_margins.size() > 0) solver["obstacle_node_margins"] = rows(s.obstacle_margins);
  out["solver"] = solver;


  const int J = static_cast<int>(s.u.rows());
  const bool usable = J >= 1 && s.x.rows() == J + 1 && s.x.cols() == nx && s.u.cols() == nu &&
                      T > 0 && std::isfinite(T);
  const int np = static_cast<int>(m.point_names.size());
  json nodes, samples;
  std::vector<json> point_nodes(np, json::array()), point_samples(np, json::array());
  nodes["t"] = json::array();
  nodes["x"] = json::array();
  nodes["u"] = json::array();
  samples["t"] = json::array();
  samples["x"] = json::array();
  samples["u"] = json::array();
  Eigen::VectorXd pts(3 * np);
  auto add_points = [&](const Eigen::VectorXd& x, std::vector<json>& dst) {
    if (np == 0 || !m.point_positions) return;
    m.point_positions(x.data(), params.data(), pts.data());
    for (int k = 0; k < np; ++k) dst[k].push_back({pts[3 * k], pts[3 * k + 1], pts[3 * k + 2]});
  };

  if (usable) {
    auto node_time = [&](int j) { return j == J ? T : j * T / J; };
    for (int j = 0; j <= J; ++j) {
      nodes["t"].push_back(node_time(j));
      nodes["x"].push_back(row(s.x, j));
      if (j < J) nodes["u"].push_back(row(s.u, j));
      add_points(s.x.row(j).transpose(), point_nodes);
    }
    const std::vector<double> ts = sample_times(T, p.sample_rate > 0 ? p.sample_rate : 100.0);
    ReferenceSimulator sim(m, params);
    size_t k = 0;
    std::string error;
    for (int j = 0; j < J && k < ts.size() && error.empty(); ++j) {
      const double t0 = node_time(j), t1 = node_time(j + 1);
      std::vector<double> here;
      const size_t first = k;
      while (k < ts.size() && (ts[k] < t1 || j == J - 1)) here.push_back(std::clamp(ts[k++], t0, t1));
      if (here.empty()) continue;
      const Eigen::VectorXd x0 = s.x.row(j).transpose(), u = s.u.row(j).transpose();
      Eigen::MatrixXd xs;
      if (!sim.simulate(x0, u, t0, t1, here, &xs, nullptr)) {
        error = "interval " + std::to_string(j) + ": " + sim.message();
        k = first;
        break;
      }
      for (size_t i = 0; i < here.size(); ++i) {
        Eigen::VectorXd xi = xs.row(static_cast<int>(i)).transpose();
        // A sample at a node time is the node state itself.
        if (std::abs(here[i] - t0) <= 1e-9) xi = x0;
        if (std::abs(here[i] - t1) <= 1e-9) xi = s.x.row(j + 1).transpose();
        samples["t"].push_back(ts[first + i]);
        samples["x"].push_back(vector(xi));
        samples["u"].push_back(vector(u));
        add_points(xi, point_samples);
      }
    }
    if (!error.empty()) samples["error"] = error;
  }
  out["nodes"] = nodes;
  out["samples"] = samples;
  // Feedback gains per interval: u = u_j + K_j (x - x_j) (Solution::feedback_K).
  if (usable && static_cast<int>(s.feedback_K.size()) == J) {
    json K = json::array();
    bool ok = true;
    for (const auto& Kj : s.feedback_K) {
      ok = ok && Kj.rows() == nu && Kj.cols() == nx && Kj.allFinite();
      K.push_back(rows(Kj));
    }
    if (ok) out["feedback"] = {{"K", K}};
  }
  // Obstacles with their smallest margin (p - c)^T A (p - c) - 1 over the nodes, where the NLP
  // enforces them, and over the dense samples, where a trajectory may cut a corner between nodes.
  json obstacles = json::array();
  for (const auto& o : p.obstacles) {
    json e;
    e["center"] = {o.center[0], o.center[1], o.center[2]};
    e["A"] = rows(o.A);
    const bool on_point = o.point >= 0 && o.point < np;
    if (on_point) e["point"] = m.point_names[o.point];
    if (!o.label.empty()) e["name"] = o.label;
    if (!o.path_times.empty()) {
      json pc = json::array();
      for (const auto& c : o.path_centers) pc.push_back({c[0], c[1], c[2]});
      e["path"] = {{"t", o.path_times}, {"center", pc}};
    } else if (!o.velocity.isZero()) {
      e["velocity"] = {o.velocity[0], o.velocity[1], o.velocity[2]};
    }
    auto min_margin = [&](const json& ts, const json& xs, const std::vector<json>& pts_of) {
      double worst = std::numeric_limits<double>::infinity();
      for (size_t i = 0; i < xs.size() && i < ts.size(); ++i) {
        const json& q = on_point ? pts_of[o.point][i] : xs[i];
        const Eigen::Vector3d d = Eigen::Vector3d(q[0].get<double>(), q[1].get<double>(), q[2].get<double>()) -
                                  o.center_at(ts[i].get<double>());
        worst = std::min(worst, d.dot(o.A * d) - 1.0);
      }
      return worst;
    };
    if (o.point < 0 || on_point) {
      if (!nodes["x"].empty()) e["min_margin_nodes"] = min_margin(nodes["t"], nodes["x"], point_nodes);
      if (!samples["x"].empty()) e["min_margin_samples"] = min_margin(samples["t"], samples["x"], point_samples);
    }
    obstacles.push_back(e);
  }
  out["obstacles"] = obstacles;
  // Fleet separation: the task's fleet section as the server completed it (the vehicles this
  // plan was kept apart from, in fleet.considered).
  if (task.json.is_object() && task.json.contains("fleet")) out["fleet"] = task.json["fleet"];
  // The independent check of the path: continuity defect of the re-integration and each
  // obstacle's smallest margin in metres at the nodes and on samples at >= 1 kHz (solve() made it;
  // made here when the solution came from elsewhere).
  if (usable) {
    PathReport made;
    const PathReport* rep = &s.path;
    if (!s.path.ok) {
      Solution copy;
      copy.x = s.x;
      copy.u = s.u;
      copy.model_parameters = params;
      copy.horizon = T;
      made = scan_path(p, copy, p.path_safety.rate);
      made.safe = made.ok && made.safe;
      rep = &made;
    }
    json check;
    check["rate_hz"] = rep->rate;
    char integrator[64];
    std::snprintf(integrator, sizeof integrator, "ARKODE ERK Verner 8(5)6, rtol %.0e", rep->rtol);
    check["integrator"] = integrator;
    if (rep->ok) {
      check["max_continuity_defect"] = rep->max_continuity_defect;
      check["accuracy"] = p.path_safety.accuracy;
      if (!rep->obstacles.empty()) {
        check["min_obstacle_margin_nodes_m"] = rep->min_margin_nodes_m;
        check["min_obstacle_margin_dense_m"] = rep->min_margin_dense_m;
      }
      json per = json::array();
      for (const auto& o : rep->obstacles)
        per.push_back({{"min_margin_nodes_m", o.min_margin_nodes_m},
                       {"min_margin_dense_m", o.min_margin_dense_m},
                       {"worst_time_s", o.worst_time_s}});
      check["obstacles"] = per;
    } else {
      check["error"] = rep->message;
    }
    check["safe"] = rep->ok && rep->safe;
    check["refinement_rounds"] = rep->refinement_rounds;
    out["check"] = check;
  }
  // Terminal points with their distance to the target at the last node (the re-integrated
  // distance is the independent check's CheckReport::max_terminal_point_error).
  json terminal_points = json::array();
  for (const auto& t : p.terminal_points) {
    if (t.point < 0 || t.point >= np) continue;
    json e;
    e["point"] = m.point_names[t.point];
    e["target"] = {t.target[0], t.target[1], t.target[2]};
    auto distance = [&](const json& pts) {
      const json& q = pts.back();
      return (Eigen::Vector3d(q[0].get<double>(), q[1].get<double>(), q[2].get<double>()) - t.target).norm();
    };
    if (!point_nodes[t.point].empty()) e["error_node"] = distance(point_nodes[t.point]);
    terminal_points.push_back(e);
  }
  out["terminal_points"] = terminal_points;
  // What the running cost asks of the model's points, for the figures (qtraj plot): the time
  // windows' targets at their (solved) times, and the tracking costs' reference paths sampled
  // over their active spans.
  json targets = json::array();
  for (const auto& w : p.cost.time_windows) {
    if (w.point < 0 || w.point >= np) continue;
    const double t = w.free_index >= 0 && w.free_index < n_free ? free[w.free_index] : w.center_time;
    targets.push_back({{"kind", "time_window"}, {"point", m.point_names[w.point]},
                       {"target", {w.target[0], w.target[1], w.target[2]}}, {"time", t}});
  }
  for (const auto& k : p.cost.point_tracking) {
    if (k.point < 0 || k.point >= np) continue;
    const double t0 = std::max(0.0, k.active_from), t1 = std::min(T, k.active_to);
    if (!(t1 >= t0)) continue;
    json ts = json::array(), ref = json::array();
    constexpr int kSamples = 64;
    for (int i = 0; i <= kSamples; ++i) {
      const double t = t0 + (t1 - t0) * i / kSamples;
      double r[3], rd[3];
      tracking_reference(k, t, r, rd);
      ts.push_back(t);
      ref.push_back({r[0], r[1], r[2]});
    }
    targets.push_back({{"kind", "tracking"}, {"point", m.point_names[k.point]}, {"t", ts}, {"reference", ref}});
  }
  out["targets"] = targets;
  for (int k = 0; k < np; ++k) {
    json e;
    e["nodes"] = point_nodes[k];
    e["samples"] = point_samples[k];
    out[m.point_names[k]] = e;
  }
  return out;
}

std::size_t estimate_trajectory_bytes(const Task& task) {
  const ModelInfo& m = *task.model;
  const OcpProblem& p = task.problem;
  double T = p.horizon;
  if (const int h = p.free_horizon_index(); h >= 0) {
    const FreeParameter& f = p.free_parameters[static_cast<size_t>(h)];
    T = std::isfinite(f.upper) ? f.upper : std::max(f.initial, p.horizon);
  }
  if (!(T > 0) || !std::isfinite(T)) T = 0;
  const double rate = p.sample_rate > 0 ? p.sample_rate : 100.0;
  const double samples = std::floor(T * rate + 1e-9) + 2;
  const double J = p.intervals;
  const double np = static_cast<double>(m.point_names.size());
  const double per_sample = 1 + m.nx + m.nu + 3 * np;
  const double per_node = 1 + m.nx + m.nu + 3 * np;
  // A number prints as at most 24 characters (17 significant digits, sign, exponent) plus a
  // separator; the brackets of each row, the names, statistics and obstacles are the rest.
  const double numbers = samples * per_sample + (J + 1) * per_node + J * m.nu * m.nx;  // + feedback.K
  const double rows = (samples + J + 1) * (3 + np) * 2;
  const double fixed = 16384 + 256.0 * static_cast<double>(p.obstacles.size() + m.parameters.size());
  const double bytes = 25 * numbers + rows + fixed;
  return bytes >= 1e18 ? static_cast<std::size_t>(1e18) : static_cast<std::size_t>(bytes);
}

void write_json_file(const std::string& path, const nlohmann::json& j) {
  std::error_code ec;
  if (std::filesystem::exists(path, ec) && !std::filesystem::is_regular_file(path, ec)) {
    // A device or a pipe (/dev/stdout, /dev/null): no temporary file to rename.
    std::ofstream f(path, std::ios::binary);
    f << j.dump(1, '\t') << '\n';
    f.flush();
    if (!f) throw std::runtime_error("error writing '" + path + "'");
    return;
  }
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw std::runtime_error("cannot write '" + path + "' (cannot create '" + tmp + "')");
    f << j.dump(1, '\t') << '\n';
    f.flush();
    if (!f) {
      std::remove(tmp.c_str());
      throw std::runtime_error("error writing '" + path + "' (through '" + tmp + "')");
    }
  }
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write '" + path + "': " + ec.message());
  }
}

TrajectoryNodes read_trajectory_nodes(const nlohmann::json& j, const std::string& field) {
  if (!j.is_object()) bad(field, "a trajectory file is a JSON object");
  auto fmt = j.find("format");
  if (fmt == j.end() || !fmt->is_string() || fmt->get<std::string>() != kTrajectoryFormat)
    bad(field, std::string("format: expected \"") + kTrajectoryFormat + "\"");
  TrajectoryNodes n;
  auto model = j.find("model");
  if (model == j.end() || !model->is_string()) bad(field, "model: missing");
  n.model = model->get<std::string>();
  n.state_names = read_names(j, "state_names", field);
  n.control_names = read_names(j, "control_names", field);
  auto nodes = j.find("nodes");
  if (nodes == j.end() || !nodes->is_object()) bad(field, "nodes: missing");
  auto t = nodes->find("t");
  if (t == nodes->end() || !t->is_array() || t->size() < 2 || t->size() > 100001)
    bad(field, "nodes.t: expected an array of at least 2 node times");
  const int N = static_cast<int>(t->size());
  n.t = read_matrix(json::array({*t}), "nodes.t", 1, N, field).row(0).transpose();
  for (int i = 1; i < N; ++i)
    if (!(n.t[i] > n.t[i - 1])) bad(field, "nodes.t: times must increase");
  const int nx = static_cast<int>(n.state_names.size()), nu = static_cast<int>(n.control_names.size());
  auto x = nodes->find("x");
  auto u = nodes->find("u");
  if (x == nodes->end()) bad(field, "nodes.x: missing");
  if (u == nodes->end()) bad(field, "nodes.u: missing");
  n.x = read_matrix(*x, "nodes.x", N, nx, field);
  n.u = read_matrix(*u, "nodes.u", N - 1, nu, field);
  if (auto p = j.find("parameters"); p != j.end()) {
    if (!p->is_object()) bad(field, "parameters: expected an object");
    for (auto it = p->begin(); it != p->end(); ++it) {
      if (!it->is_number() || !std::isfinite(it->get<double>()))
        bad(field, "parameters." + it.key() + ": not a finite number");
      n.parameters[it.key()] = it->get<double>();
    }
  }
  return n;
}

}  // namespace qtraj
