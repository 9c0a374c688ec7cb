// Task file parsing and validation (docs/task-format.md). Every check throws a TaskError that
// names the offending field; nothing here asserts or aborts on bad input.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <set>
#include <sstream>
#include <vector>

#include <Eigen/Eigenvalues>

#include "task/file_policy.hpp"
#include "task/task.hpp"
#include "task/trajectory_io.hpp"

namespace qtraj {
namespace {

using json = nlohmann::json;

// Limits of the format; documented in docs/task-format.md.
constexpr double kMaxMagnitude = 1e12;   // any number in a task
constexpr int kMaxIntervals = 500;
constexpr double kMaxHorizon = 3600.0;   // s, fixed T or the upper bound of a free T
constexpr double kMaxSampleRate = 10000.0;
constexpr double kMaxSamples = 1e6;      // T_max * sample_rate
// Obstacle rows at the nodes, (J + 1) x obstacles: each costs a constraint row with its gradient
// and a dense check along the path; beyond it a task could make a worker allocate gigabytes.
constexpr double kMaxObstacleNodes = 2e5;

[[noreturn]] void fail(const std::string& field, const std::string& problem) {
  throw TaskError(field, problem);
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + v[i];
  return s.empty() ? "none" : s;
}

std::string num(double v) {
  std::ostringstream o;
  o.precision(12);
  o << v;
  return o.str();
}

std::string child(const std::string& parent, const std::string& key) {
  return parent.empty() ? key : parent + "." + key;
}
std::string item(const std::string& parent, size_t i) {
  return parent + "[" + std::to_string(i) + "]";
}

std::string describe(const json& v) {
  std::string d = v.type_name();
  if (v.is_string() || v.is_boolean()) {
    std::string s = v.dump();
    if (s.size() > 40) s = s.substr(0, 37) + "...";
    d += " " + s;
  }
  return d;
}

void require_object(const json& v, const std::string& field) {
  if (!v.is_object()) fail(field, std::string("expected an object, got ") + describe(v));
}

void check_keys(const json& obj, const std::string& field,
                const std::vector<std::string>& allowed) {
  for (auto it = obj.begin(); it != obj.end(); ++it) {
    if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end())
      fail(child(field, it.key()), "unknown key (" + (field.empty() ? "a task" : field) +
                                       " accepts " + join(allowed) + ")");
  }
}

const json* find(const json& obj, const char* key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

double number(const json& v, const std::string& field) {
  if (!v.is_number()) fail(field, "expected a number, got " + describe(v));
  const double d = v.get<double>();
  if (!std::isfinite(d)) fail(field, "not a finite number");
  if (std::abs(d) > kMaxMagnitude)
    fail(field, num(d) + " is out of range (|value| <= 1e12; use null for an unbounded side)");
  return d;
}

double positive(const json& v, const std::string& field) {
  const double d = number(v, field);
  if (!(d > 0)) fail(field, "must be > 0, got " + num(d));
  return d;
}

double nonnegative(const json& v, const std::string& field) {
  const double d = number(v, field);
  if (d < 0) fail(field, "must be >= 0, got " + num(d));
  return d;
}

long integer(const json& v, const std::string& field, long lo, long hi) {
  if (!v.is_number()) fail(field, "expected an integer, got " + describe(v));
  const double d = v.get<double>();
  if (!std::isfinite(d) || d != std::floor(d)) fail(field, "expected an integer, got " + v.dump());
  if (d < static_cast<double>(lo) || d > static_cast<double>(hi))
    fail(field, "must be in " + std::to_string(lo) + ".." + std::to_string(hi) + ", got " +
                    v.dump());
  return static_cast<long>(d);
}

bool boolean(const json& v, const std::string& field) {
  if (!v.is_boolean()) fail(field, "expected true or false, got " + describe(v));
  return v.get<bool>();
}

std::string string(const json& v, const std::string& field) {
  if (!v.is_string()) fail(field, "expected a string, got " + describe(v));
  return v.get<std::string>();
}

std::string choice(const json& v, const std::string& field, const std::vector<std::string>& options) {
  const std::string s = string(v, field);
  if (std::find(options.begin(), options.end(), s) == options.end())
    fail(field, "unknown value \"" + s + "\" (expected one of " + join(options) + ")");
  return s;
}

Eigen::Vector3d vec3(const json& v, const std::string& field) {
  if (!v.is_array() || v.size() != 3) fail(field, "expected an array of 3 numbers");
  Eigen::Vector3d r;
  for (int i = 0; i < 3; ++i) r[i] = number(v[i], item(field, i));
  return r;
}

// [lo, hi]; null on either side means unbounded. lo <= hi.
std::pair<double, double> range(const json& v, const std::string& field) {
  if (!v.is_array() || v.size() != 2)
    fail(field, "expected a range [lower, upper] (null for an unbounded side)");
  const double lo = v[0].is_null() ? -kInf : number(v[0], item(field, 0));
  const double hi = v[1].is_null() ? kInf : number(v[1], item(field, 1));
  if (lo > hi) fail(field, "lower bound " + num(lo) + " > upper bound " + num(hi));
  return {lo, hi};
}

// A finite range [lo, hi] for a free parameter.
std::pair<double, double> finite_range(const json& v, const std::string& field) {
  if (!v.is_array() || v.size() != 2) fail(field, "expected a range [lower, upper]");
  const double lo = number(v[0], item(field, 0));
  const double hi = number(v[1], item(field, 1));
  if (lo > hi) fail(field, "lower bound " + num(lo) + " > upper bound " + num(hi));
  return {lo, hi};
}

int index_of(const std::vector<std::string>& names, const std::string& n) {
  auto it = std::find(names.begin(), names.end(), n);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

std::vector<std::string> parameter_names(const ModelInfo& m) {
  std::vector<std::string> v;
  for (const auto& p : m.parameters) v.push_back(p.name);
  return v;
}

class TaskParser {
 public:
  TaskParser(const json& j, std::string base_dir, std::string default_name, const FilePolicy& files)
      : j_(j), default_name_(std::move(default_name)), files_(files) {
    task_.base_dir = std::move(base_dir);
  }

  Task parse() {
    if (!j_.is_object()) fail("<task>", std::string("a task is a JSON object, got ") + describe(j_));
    check_keys(j_, "", {"name", "description", "model", "model_options", "model_parameters", "horizon",
                        "free_parameters", "integrator", "initial_state", "terminal_state",
                        "bounds", "cost", "obstacles", "obstacle_relaxation", "initial_guess",
                        "solver", "output", "mpc", "parameter_constraints", "path_safety", "fleet"});
    task_.json = j_;
    parse_name();
    parse_model();
    parse_model_options();
    parse_model_parameters();
    parse_horizon();
    parse_free_parameters();
    parse_parameter_constraints();
    check_model_at_hover();
    parse_integrator();
    parse_bounds();
    parse_endpoint_states();
    parse_cost();
    check_cost_parameters();
    parse_obstacles();
    parse_relaxation();
    parse_path_safety();
    parse_fleet();
    parse_solver();
    parse_output();
    parse_initial_guess();
    if (const json* m = find(j_, "mpc")) task_.mpc = parse_mpc_settings(*m);
    return std::move(task_);
  }

 private:
  struct EndpointState {
    Eigen::VectorXd value, lower, upper;
  };

  const ModelInfo& model() const { return *task_.model; }
  OcpProblem& ocp() { return task_.problem; }
  int nx() const { return task_.model->nx; }
  int nu() const { return task_.model->nu; }
  int J() const { return task_.problem.intervals; }

  int state_index(const std::string& n, const std::string& field) const {
    const int i = index_of(model().state_names, n);
    if (i < 0)
      fail(field, "unknown state '" + n + "' (model " + model().name + " has " +
                      join(model().state_names) + ")");
    return i;
  }
  int control_index(const std::string& n, const std::string& field) const {
    const int i = index_of(model().control_names, n);
    if (i < 0)
      fail(field, "unknown control '" + n + "' (model " + model().name + " has " +
                      join(model().control_names) + ")");
    return i;
  }

  // number | [n] | {name: number}: one non-negative weight per state or control.
  Eigen::VectorXd weights(const json& v, const std::string& field, bool states) const {
    const int n = states ? nx() : nu();
    Eigen::VectorXd w = Eigen::VectorXd::Zero(n);
    if (v.is_number()) {
      w.setConstant(nonnegative(v, field));
    } else if (v.is_array()) {
      if (static_cast<int>(v.size()) != n)
        fail(field, "expected " + std::to_string(n) + " weights (one per " +
                        (states ? "state" : "control") + " of model " + model().name +
                        "), got " + std::to_string(v.size()));
      for (int i = 0; i < n; ++i) w[i] = nonnegative(v[i], item(field, i));
    } else if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) {
        const std::string f = child(field, it.key());
        const int i = states ? state_index(it.key(), f) : control_index(it.key(), f);
        w[i] = nonnegative(it.value(), f);
      }
    } else {
      fail(field, "expected a number, an array or an object of weights, got " + describe(v));
    }
    return w;
  }

  // "static" | [nu] | {control: number}: a control reference, zero where not given. "static":
  // the controls that hold the initial state static (ModelInfo::static_control, e.g. hover thrusts).
  Eigen::VectorXd control_reference(const json& v, const std::string& field) const {
    Eigen::VectorXd r = Eigen::VectorXd::Zero(nu());
    if (v.is_string()) {
      choice(v, field, {"static"});
      if (model().static_control) model().static_control(start_.data(), task_.problem.model_parameters.data(), r.data());
      else if (model().hover_control) model().hover_control(task_.problem.model_parameters.data(), r.data());
      if (!r.allFinite()) fail(field, "the static controls of the initial state are not finite");
    } else if (v.is_array()) {
      if (static_cast<int>(v.size()) != nu())
        fail(field, "expected " + std::to_string(nu()) + " values (one per control of model " +
                        model().name + "), got " + std::to_string(v.size()));
      for (int i = 0; i < nu(); ++i) r[i] = number(v[i], item(field, i));
    } else if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) {
        const std::string f = child(field, it.key());
        r[control_index(it.key(), f)] = number(it.value(), f);
      }
    } else {
      fail(field, "expected \"static\", an array or an object of control values, got " + describe(v));
    }
    return r;
  }

  // [nx] | {state: number}: a state reference, zero where not given.
  Eigen::VectorXd reference(const json& v, const std::string& field) const {
    Eigen::VectorXd r = Eigen::VectorXd::Zero(nx());
    if (v.is_array()) {
      if (static_cast<int>(v.size()) != nx())
        fail(field, "expected " + std::to_string(nx()) + " values (one per state of model " +
                        model().name + "), got " + std::to_string(v.size()));
      for (int i = 0; i < nx(); ++i) r[i] = number(v[i], item(field, i));
    } else if (v.is_object()) {
      for (auto it = v.begin(); it != v.end(); ++it) {
        const std::string f = child(field, it.key());
        r[state_index(it.key(), f)] = number(it.value(), f);
      }
    } else {
      fail(field, "expected an array or an object of state values, got " + describe(v));
    }
    return r;
  }

  void parse_name() {
    task_.name = default_name_;
    if (const json* v = find(j_, "name")) {
      task_.name = string(*v, "name");
      if (task_.name.empty() || task_.name.size() > 200)
        fail("name", "must be 1 to 200 characters long");
    }
    if (const json* v = find(j_, "description")) string(*v, "description");
  }

  void parse_model() {
    const json* v = find(j_, "model");
    if (!v) fail("model", "missing (known models: " + join(model_names()) + ")");
    const std::string name = string(*v, "model");
    task_.model = find_model(name);
    if (!task_.model)
      fail("model", "unknown model '" + name + "' (known models: " + join(model_names()) + ")");
    ocp().model = name;
    task_.model_instance = model_for(ocp());
    ocp().model_parameters = model().default_parameters();
  }

  // {"urdf": path, "arm_mount": [x y z roll pitch yaw], "tip_link": name}: another arm for the
  // aerial manipulator. The variant is built here, so that a bad URDF is this task's error.
  void parse_model_options() {
    const json* v = find(j_, "model_options");
    if (!v) return;
    const std::string f = "model_options";
    require_object(*v, f);
    if (model().name != "aerial_manipulator")
      fail(f, "model " + model().name + " has no options (only aerial_manipulator takes urdf, arm_mount, tip_link)");
    check_keys(*v, f, {"urdf", "arm_mount", "tip_link"});
    ModelOptions& o = ocp().model_options;
    if (const json* u = find(*v, "urdf")) {
      const std::string rel = string(*u, child(f, "urdf"));
      if (rel.empty()) fail(child(f, "urdf"), "must not be empty");
      o.urdf = resolve_task_file(files_, task_.base_dir, rel, child(f, "urdf"), "URDF");
    }
    if (const json* m = find(*v, "arm_mount")) {
      const std::string fm = child(f, "arm_mount");
      if (!m->is_array() || m->size() != 6) fail(fm, "expected [x, y, z, roll, pitch, yaw] (m, rad)");
      for (size_t i = 0; i < 6; ++i) o.arm_mount.push_back(number((*m)[i], item(fm, i)));
    }
    if (const json* t = find(*v, "tip_link")) {
      o.tip_link = string(*t, child(f, "tip_link"));
      if (o.tip_link.empty()) fail(child(f, "tip_link"), "must not be empty");
    }
    try {
      task_.model_instance = model_for(ocp());
    } catch (const std::exception& e) {
      const std::string m = e.what();
      const bool tip = m.find("no link named") != std::string::npos;
      fail(child(f, tip ? "tip_link" : o.urdf.empty() ? "arm_mount" : "urdf"), m);
    }
    task_.model = task_.model_instance.get();
  }

  void parse_model_parameters() {
    const json* v = find(j_, "model_parameters");
    if (!v) return;
    require_object(*v, "model_parameters");
    const auto names = parameter_names(model());
    for (auto it = v->begin(); it != v->end(); ++it) {
      const std::string f = child("model_parameters", it.key());
      const int i = index_of(names, it.key());
      if (i < 0)
        fail(f, "unknown parameter '" + it.key() + "' (model " + model().name + " has " +
                    join(names) + ")");
      ocp().model_parameters[i] = number(it.value(), f);
    }
  }

  void parse_horizon() {
    const json* h = find(j_, "horizon");
    if (!h) fail("horizon", "missing (e.g. {\"T\": 8.0, \"intervals\": 20})");
    require_object(*h, "horizon");
    check_keys(*h, "horizon", {"T", "intervals"});
    if (const json* n = find(*h, "intervals"))
      ocp().intervals = static_cast<int>(integer(*n, "horizon.intervals", 1, kMaxIntervals));
    else
      ocp().intervals = 20;
    const json* T = find(*h, "T");
    if (!T) fail("horizon.T", "missing (a number of seconds, or {\"initial\", \"bounds\"} for a free horizon)");
    if (T->is_object()) {
      check_keys(*T, "horizon.T", {"initial", "bounds"});
      const json* b = find(*T, "bounds");
      const json* i = find(*T, "initial");
      if (!b) fail("horizon.T.bounds", "missing");
      if (!i) fail("horizon.T.initial", "missing");
      const auto [lo, hi] = finite_range(*b, "horizon.T.bounds");
      if (!(lo > 0)) fail("horizon.T.bounds", "the lower bound of T must be > 0");
      if (hi > kMaxHorizon) fail("horizon.T.bounds", "the upper bound of T must be <= " + num(kMaxHorizon) + " s");
      const double init = positive(*i, "horizon.T.initial");
      if (init < lo || init > hi)
        fail("horizon.T.initial", num(init) + " is outside the bounds [" + num(lo) + ", " + num(hi) + "]");
      FreeParameter fp;
      fp.name = "T";
      fp.model_index = FreeParameter::kHorizon;
      fp.initial = init;
      fp.lower = lo;
      fp.upper = hi;
      ocp().free_parameters.push_back(fp);
      ocp().horizon = init;
      t_max_ = hi;
    } else {
      ocp().horizon = positive(*T, "horizon.T");
      if (ocp().horizon > kMaxHorizon) fail("horizon.T", "must be <= " + num(kMaxHorizon) + " s");
      t_max_ = ocp().horizon;
    }
  }

  void parse_free_parameters() {
    const json* v = find(j_, "free_parameters");
    if (!v) return;
    require_object(*v, "free_parameters");
    const auto names = parameter_names(model());
    const json* overrides = find(j_, "model_parameters");
    for (auto it = v->begin(); it != v->end(); ++it) {
      const std::string f = child("free_parameters", it.key());
      if (it.key() == "T")
        fail(f, "a free horizon is declared as horizon.T = {\"initial\": ..., \"bounds\": [...]}");
      if (it.key().empty()) fail(f, "a parameter name must not be empty");
      require_object(it.value(), f);
      check_keys(it.value(), f, {"initial", "bounds"});
      const json* b = find(it.value(), "bounds");
      const json* i = find(it.value(), "initial");
      if (!b) fail(child(f, "bounds"), "missing");
      if (!i) fail(child(f, "initial"), "missing");
      const auto [lo, hi] = range(*b, child(f, "bounds"));
      const double init = number(*i, child(f, "initial"));
      if (init < lo || init > hi)
        fail(child(f, "initial"), num(init) + " is outside the bounds [" + num(lo) + ", " + num(hi) + "]");
      FreeParameter fp;
      fp.name = it.key();
      fp.initial = init;
      fp.lower = lo;
      fp.upper = hi;
      const int k = index_of(names, it.key());
      if (k >= 0) {
        if (overrides && overrides->is_object() && overrides->contains(it.key()))
          fail(f, "also set in model_parameters; give a free parameter's value as its \"initial\" only");
        fp.model_index = k;
        ocp().model_parameters[k] = init;
      } else {
        fp.model_index = FreeParameter::kCostOnly;  // must be used by a time window (checked later)
      }
      ocp().free_parameters.push_back(fp);
    }
  }

  // [{"terms": {"t_place": 1, "t_pick": -1}, "lower": 1.0, "upper": 4.0}, ...]: linear
  // constraints on the free parameters (T when the horizon is free, and those of free_parameters).
  void parse_parameter_constraints() {
    const json* v = find(j_, "parameter_constraints");
    if (!v) return;
    if (!v->is_array()) fail("parameter_constraints", "expected an array of {\"terms\", \"lower\", \"upper\"}");
    std::vector<std::string> free;
    for (const auto& fp : ocp().free_parameters) free.push_back(fp.name);
    for (size_t k = 0; k < v->size(); ++k) {
      const std::string f = item("parameter_constraints", k);
      const json& e = (*v)[k];
      require_object(e, f);
      check_keys(e, f, {"terms", "lower", "upper"});
      const json* t = find(e, "terms");
      if (!t) fail(child(f, "terms"), "missing (an object: free parameter name -> coefficient)");
      require_object(*t, child(f, "terms"));
      if (t->empty()) fail(child(f, "terms"), "needs at least one free parameter");
      ParameterConstraint c;
      c.coefficients = Eigen::VectorXd::Zero(static_cast<int>(free.size()));
      for (auto it = t->begin(); it != t->end(); ++it) {
        const std::string ft = child(child(f, "terms"), it.key());
        const int i = index_of(free, it.key());
        if (i < 0)
          fail(ft, "'" + it.key() + "' is not a free parameter (declared: " + join(free) + ")");
        c.coefficients[i] = number(it.value(), ft);
      }
      if (const json* lo = find(e, "lower")) c.lower = number(*lo, child(f, "lower"));
      if (const json* hi = find(e, "upper")) c.upper = number(*hi, child(f, "upper"));
      if (c.lower == -kInf && c.upper == kInf) fail(f, "needs \"lower\", \"upper\" or both");
      if (!(c.lower <= c.upper)) fail(f, "lower " + num(c.lower) + " is above upper " + num(c.upper));
      Eigen::VectorXd p0(static_cast<int>(free.size()));
      for (size_t i = 0; i < free.size(); ++i) p0[i] = ocp().free_parameters[i].initial;
      const double v0 = c.coefficients.dot(p0);
      if (v0 < c.lower || v0 > c.upper)
        fail(f, "the initial values of the free parameters give " + num(v0) + ", outside [" +
                    num(c.lower) + ", " + num(c.upper) + "]");
      ocp().parameter_constraints.push_back(c);
    }
  }

  void check_model_at_hover() {
    if (!model().hover_state || !model().dynamics) return;
    Eigen::VectorXd x(nx()), xdot(nx());
    const Eigen::VectorXd u = Eigen::VectorXd::Zero(nu());
    model().hover_state(ocp().model_parameters.data(), x.data());
    if (!x.allFinite())
      fail("model_parameters", "the hover state of model " + model().name +
                                   " is not finite with these parameters (check masses and coefficients)");
    model().dynamics(x.data(), u.data(), ocp().model_parameters.data(), 0.0, xdot.data());
    if (!xdot.allFinite())
      fail("model_parameters", "the dynamics of model " + model().name +
                                   " are not finite at hover with these parameters (check masses, "
                                   "inertias, lengths and coefficients)");
    hover_ = x;
  }

  void parse_integrator() {
    const json* v = find(j_, "integrator");
    if (!v) return;
    require_object(*v, "integrator");
    auto& opt = ocp().integrator;
    std::string type = "rk4";
    if (const json* t = find(*v, "type")) type = choice(*t, "integrator.type", {"rk4", "cvodes"});
    if (type == "rk4") {
      check_keys(*v, "integrator", {"type", "substeps"});
      opt.type = IntegratorType::kRk4;
      if (const json* s = find(*v, "substeps"))
        opt.substeps = static_cast<int>(integer(*s, "integrator.substeps", 1, 1000));
    } else {
      check_keys(*v, "integrator", {"type", "rtol", "atol", "max_steps"});
      opt.type = IntegratorType::kCvodes;
      for (const char* k : {"rtol", "atol"}) {
        if (const json* t = find(*v, k)) {
          const std::string f = std::string("integrator.") + k;
          const double d = positive(*t, f);
          if (d < 1e-14 || d > 1e-1) fail(f, "must be in [1e-14, 0.1], got " + num(d));
          (std::string(k) == "rtol" ? opt.rtol : opt.atol) = d;
        }
      }
      if (const json* s = find(*v, "max_steps"))
        opt.max_steps = static_cast<int>(integer(*s, "integrator.max_steps", 1, 10000000));
    }
  }

  void parse_bounds() {
    // The model's defaults (the aerial manipulator's URDF limits and thrust range); a task's entry
    // for a name replaces its default.
    auto or_unbounded = [](const Eigen::VectorXd& d, int n, double inf) {
      return d.size() == n ? d : Eigen::VectorXd::Constant(n, inf);
    };
    ocp().state_lower = or_unbounded(model().default_state_lower, nx(), -kInf);
    ocp().state_upper = or_unbounded(model().default_state_upper, nx(), kInf);
    ocp().control_lower = or_unbounded(model().default_control_lower, nu(), -kInf);
    ocp().control_upper = or_unbounded(model().default_control_upper, nu(), kInf);
    const json* v = find(j_, "bounds");
    if (!v) return;
    require_object(*v, "bounds");
    check_keys(*v, "bounds", {"state", "control", "groups"});
    std::set<std::string> seen;
    auto set_bound = [&](const std::string& name, const json& r, const std::string& f,
                         int kind /*0 state, 1 control, -1 either*/) {
      int i = -1;
      bool is_state = kind == 0;
      if (kind == 0) {
        i = state_index(name, f);
      } else if (kind == 1) {
        i = control_index(name, f);
      } else {
        const int si = index_of(model().state_names, name);
        const int ci = index_of(model().control_names, name);
        if (si < 0 && ci < 0)
          fail(f, "unknown state or control '" + name + "' (model " + model().name + " has states " +
                      join(model().state_names) + "; controls " + join(model().control_names) + ")");
        is_state = si >= 0;
        i = is_state ? si : ci;
      }
      if (!seen.insert(name).second) fail(f, "'" + name + "' is bounded twice");
      const auto [lo, hi] = range(r, f);
      (is_state ? ocp().state_lower : ocp().control_lower)[i] = lo;
      (is_state ? ocp().state_upper : ocp().control_upper)[i] = hi;
    };
    for (int kind = 0; kind < 2; ++kind) {
      const char* key = kind == 0 ? "state" : "control";
      const json* b = find(*v, key);
      if (!b) continue;
      const std::string f = std::string("bounds.") + key;
      require_object(*b, f);
      for (auto it = b->begin(); it != b->end(); ++it)
        set_bound(it.key(), it.value(), child(f, it.key()), kind);
    }
    if (const json* g = find(*v, "groups")) {
      if (!g->is_array()) fail("bounds.groups", "expected an array of {\"names\": [...], \"range\": [lower, upper]}");
      for (size_t k = 0; k < g->size(); ++k) {
        const std::string f = item("bounds.groups", k);
        const json& e = (*g)[k];
        require_object(e, f);
        check_keys(e, f, {"names", "range"});
        const json* names = find(e, "names");
        const json* r = find(e, "range");
        if (!names || !names->is_array() || names->empty())
          fail(child(f, "names"), "expected a non-empty array of state or control names");
        if (!r) fail(child(f, "range"), "missing");
        for (size_t n = 0; n < names->size(); ++n) {
          const std::string fn = item(child(f, "names"), n);
          set_bound(string((*names)[n], fn), *r, fn, -1);
        }
      }
    }
  }

  EndpointState parse_endpoint(const char* key, bool terminal) {
    const std::string field = key;
    EndpointState s;
    const json* v = find(j_, key);
    std::string base = "hover", constrain = terminal && !v ? "none" : "all";
    if (v) {
      require_object(*v, field);
      if (terminal) check_keys(*v, field, {"base", "constrain", "position", "values", "points"});
      else check_keys(*v, field, {"base", "constrain", "position", "values"});
      if (const json* b = find(*v, "base")) base = choice(*b, child(field, "base"), {"hover", "zero"});
      if (const json* c = find(*v, "constrain")) {
        constrain = terminal ? choice(*c, child(field, "constrain"), {"all", "listed", "none"})
                             : choice(*c, child(field, "constrain"), {"all", "listed"});
      }
    }
    s.value = base == "hover" && hover_.size() == nx() ? hover_ : Eigen::VectorXd::Zero(nx());
    s.lower = Eigen::VectorXd::Constant(nx(), -kInf);
    s.upper = Eigen::VectorXd::Constant(nx(), kInf);
    if (constrain == "all") {
      s.lower = s.value;
      s.upper = s.value;
    }
    if (!v) return s;
    std::vector<bool> listed(nx(), false);
    if (const json* p = find(*v, "position")) {
      const std::string f = child(field, "position");
      if (constrain == "none") fail(f, "given, but constrain is \"none\"");
      const Eigen::Vector3d pos = vec3(*p, f);
      const char* xyz[3] = {"x", "y", "z"};
      for (int a = 0; a < 3; ++a) {
        const int i = state_index(xyz[a], f);
        s.value[i] = s.lower[i] = s.upper[i] = pos[a];
        listed[i] = true;
      }
    }
    if (const json* vals = find(*v, "values")) {
      const std::string f = child(field, "values");
      require_object(*vals, f);
      if (constrain == "none" && !vals->empty()) fail(f, "given, but constrain is \"none\"");
      for (auto it = vals->begin(); it != vals->end(); ++it) {
        const std::string fv = child(f, it.key());
        const int i = state_index(it.key(), fv);
        if (listed[i]) fail(fv, "'" + it.key() + "' is also given by " + field + ".position");
        listed[i] = true;
        if (it.value().is_array()) {
          const auto [lo, hi] = range(it.value(), fv);
          s.lower[i] = lo;
          s.upper[i] = hi;
          s.value[i] = std::clamp(s.value[i], lo, hi);
        } else {
          s.value[i] = s.lower[i] = s.upper[i] = number(it.value(), fv);
        }
      }
    }
    // A constraint the node bounds exclude would make the NLP infeasible: say so now.
    for (int i = 0; i < nx(); ++i) {
      if (std::max(s.lower[i], ocp().state_lower[i]) > std::min(s.upper[i], ocp().state_upper[i])) {
        const std::string& n = model().state_names[i];
        const bool was_listed = listed[i];
        fail(was_listed ? child(child(field, "values"), n) : child(field, "constrain"),
             field + " of '" + n + "' [" + num(s.lower[i]) + ", " + num(s.upper[i]) +
                 "] lies outside bounds.state." + n + " [" + num(ocp().state_lower[i]) + ", " +
                 num(ocp().state_upper[i]) + "]");
      }
    }
    return s;
  }

  void parse_endpoint_states() {
    const EndpointState a = parse_endpoint("initial_state", false);
    const EndpointState b = parse_endpoint("terminal_state", true);
    ocp().initial_lower = a.lower;
    ocp().initial_upper = a.upper;
    ocp().terminal_lower = b.lower;
    ocp().terminal_upper = b.upper;
    start_ = a.value;
    goal_ = b.value;
    for (int i = 0; i < nx(); ++i)
      if (b.lower[i] == -kInf && b.upper[i] == kInf) goal_[i] = start_[i];
    parse_terminal_points();
  }

  // terminal_state.points: {"end_effector": [x, y, z]}: the point is there at T (an equality of
  // the NLP). Where the terminal position x, y, z is free, the guess's goal moves the base by the
  // point's offset from its target at the start configuration.
  void parse_terminal_points() {
    const json* v = find(j_, "terminal_state");
    const json* pts = v ? find(*v, "points") : nullptr;
    if (!pts) return;
    const std::string f = "terminal_state.points";
    require_object(*pts, f);
    if (pts->empty()) fail(f, "needs at least one point (model " + model().name + " has points " +
                                  join(model().point_names) + ")");
    std::vector<double> at_start(3 * model().point_names.size());
    if (model().point_positions && !at_start.empty())
      model().point_positions(start_.data(), ocp().model_parameters.data(), at_start.data());
    int fixed = 0;
    for (int i = 0; i < nx(); ++i) fixed += ocp().terminal_lower[i] == ocp().terminal_upper[i];
    for (auto it = pts->begin(); it != pts->end(); ++it) {
      const std::string fp = child(f, it.key());
      const int i = index_of(model().point_names, it.key());
      if (i < 0)
        fail(fp, "unknown point '" + it.key() + "' (model " + model().name + " has points " +
                     (model().point_names.empty() ? std::string("none") : join(model().point_names)) + ")");
      TerminalPointConstraint c;
      c.point = i;
      c.target = vec3(it.value(), fp);
      ocp().terminal_points.push_back(c);
      const char* xyz[3] = {"x", "y", "z"};
      for (int a = 0; a < 3; ++a) {
        const int k = index_of(model().state_names, xyz[a]);
        if (k >= 0 && ocp().terminal_lower[k] == -kInf && ocp().terminal_upper[k] == kInf)
          goal_[k] = start_[k] + c.target[a] - at_start[3 * i + a];
      }
    }
    if (fixed > nx() - 3 * static_cast<int>(ocp().terminal_points.size()))
      fail(f, "the terminal state fixes " + std::to_string(fixed) + " of " + std::to_string(nx()) +
                  " states: a terminal point needs 3 free ones (use terminal_state.constrain \"listed\")");
  }

  void parse_cost() {
    auto& c = ocp().cost;
    c.state_weights = Eigen::VectorXd::Zero(nx());
    c.state_reference = Eigen::VectorXd::Zero(nx());
    c.control_weights = Eigen::VectorXd::Zero(nu());
    c.control_sum_weights = Eigen::VectorXd::Zero(nu());
    c.terminal_weights = Eigen::VectorXd::Zero(nx());
    c.terminal_reference = Eigen::VectorXd::Zero(nx());
    const json* v = find(j_, "cost");
    if (!v) return;
    require_object(*v, "cost");
    check_keys(*v, "cost", {"control", "state", "terminal", "time", "time_windows", "point_tracking"});
    if (const json* u = find(*v, "control")) {
      require_object(*u, "cost.control");
      check_keys(*u, "cost.control", {"weights", "integrated", "reference"});
      const json* w = find(*u, "weights");
      if (!w) fail("cost.control.weights", "missing");
      bool integrated = true;
      if (const json* i = find(*u, "integrated")) integrated = boolean(*i, "cost.control.integrated");
      (integrated ? c.control_weights : c.control_sum_weights) = weights(*w, "cost.control.weights", false);
      if (const json* r = find(*u, "reference")) {
        if (!integrated)
          fail("cost.control.reference", "a control reference needs the integrated cost (integrated: true)");
        c.control_reference = control_reference(*r, "cost.control.reference");
      }
    }
    for (const char* key : {"state", "terminal"}) {
      const json* s = find(*v, key);
      if (!s) continue;
      const std::string f = std::string("cost.") + key;
      require_object(*s, f);
      check_keys(*s, f, {"weights", "reference"});
      const json* w = find(*s, "weights");
      if (!w) fail(child(f, "weights"), "missing");
      const bool running = std::string(key) == "state";
      (running ? c.state_weights : c.terminal_weights) = weights(*w, child(f, "weights"), true);
      if (const json* r = find(*s, "reference"))
        (running ? c.state_reference : c.terminal_reference) = reference(*r, child(f, "reference"));
    }
    if (const json* t = find(*v, "time")) {
      c.time_weight = nonnegative(*t, "cost.time");
      if (c.time_weight > 0 && ocp().free_horizon_index() < 0)
        fail("cost.time", "a cost on T needs a free horizon (horizon.T = {\"initial\": ..., \"bounds\": [...]})");
    }
    if (const json* tw = find(*v, "time_windows")) {
      if (!tw->is_array()) fail("cost.time_windows", "expected an array of time windows");
      for (size_t k = 0; k < tw->size(); ++k) c.time_windows.push_back(time_window((*tw)[k], item("cost.time_windows", k)));
    }
    if (const json* pt = find(*v, "point_tracking")) {
      if (!pt->is_array()) fail("cost.point_tracking", "expected an array of point-tracking terms");
      for (size_t k = 0; k < pt->size(); ++k)
        c.point_tracking.push_back(point_tracking((*pt)[k], item("cost.point_tracking", k)));
    }
  }

  int point_index(const json& e, const std::string& f) const {
    const json* p = find(e, "point");
    if (!p) fail(child(f, "point"), "missing (model " + model().name + " has points " + join(model().point_names) + ")");
    const std::string pn = string(*p, child(f, "point"));
    const int i = index_of(model().point_names, pn);
    if (i < 0)
      fail(child(f, "point"), "unknown point '" + pn + "' (model " + model().name + " has points " +
                                  join(model().point_names) + ")");
    return i;
  }

  // A number (the same for x, y, z) or a 3-vector, each >= 0.
  void weight3(const json& e, const char* key, const std::string& f, Eigen::Vector3d& out) const {
    const json* v = find(e, key);
    if (!v) return;
    const std::string fk = child(f, key);
    if (v->is_number()) {
      out.setConstant(nonnegative(*v, fk));
    } else {
      out = vec3(*v, fk);
      for (int a = 0; a < 3; ++a)
        if (out[a] < 0) fail(item(fk, a), "must be >= 0, got " + num(out[a]));
    }
  }

  PointTrackingCost point_tracking(const json& e, const std::string& f) {
    require_object(e, f);
    check_keys(e, f, {"point", "polyline", "circle", "position_weight", "velocity_weight", "active"});
    PointTrackingCost c;
    c.point = point_index(e, f);
    weight3(e, "position_weight", f, c.position_weights);
    weight3(e, "velocity_weight", f, c.velocity_weights);
    if (const json* a = find(e, "active")) {
      const auto [lo, hi] = range(*a, child(f, "active"));
      c.active_from = lo;
      c.active_to = hi;
    }
    const json* poly = find(e, "polyline");
    const json* circ = find(e, "circle");
    if ((poly != nullptr) == (circ != nullptr)) fail(f, "give exactly one of polyline or circle");
    if (poly) {
      const std::string fp = child(f, "polyline");
      require_object(*poly, fp);
      check_keys(*poly, fp, {"t", "points"});
      const json* t = find(*poly, "t");
      const json* pts = find(*poly, "points");
      if (!t || !t->is_array() || t->empty()) fail(child(fp, "t"), "expected a non-empty array of times (s)");
      if (!pts || !pts->is_array() || pts->size() != t->size())
        fail(child(fp, "points"), "expected one [x, y, z] per time (" + std::to_string(t->size()) + ")");
      c.path = PointTrackingCost::Path::kPolyline;
      for (size_t k = 0; k < t->size(); ++k) {
        const double tk = number((*t)[k], item(child(fp, "t"), k));
        if (k > 0 && !(tk > c.times.back())) fail(item(child(fp, "t"), k), "times must increase");
        c.times.push_back(tk);
        c.points.push_back(vec3((*pts)[k], item(child(fp, "points"), k)));
      }
    } else {
      const std::string fc = child(f, "circle");
      require_object(*circ, fc);
      check_keys(*circ, fc, {"center", "radius", "axis", "rate", "phase"});
      c.path = PointTrackingCost::Path::kCircle;
      for (const char* k : {"center", "radius", "axis", "rate"})
        if (!find(*circ, k)) fail(child(fc, k), "missing");
      c.center = vec3((*circ)["center"], child(fc, "center"));
      c.radius = positive((*circ)["radius"], child(fc, "radius"));
      const Eigen::Vector3d axis = vec3((*circ)["axis"], child(fc, "axis"));
      if (!(axis.norm() > 1e-9)) fail(child(fc, "axis"), "must not be zero");
      const Eigen::Vector3d n = axis.normalized();
      // phi = 0 points along world x projected onto the plane (world y if x is along the axis).
      Eigen::Vector3d ref = Eigen::Vector3d::UnitX();
      if (std::abs(n.dot(ref)) > 0.999) ref = Eigen::Vector3d::UnitY();
      c.e1 = (ref - n.dot(ref) * n).normalized();
      c.e2 = n.cross(c.e1);
      c.rate = number((*circ)["rate"], child(fc, "rate"));
      if (const json* ph = find(*circ, "phase")) c.phase = number(*ph, child(fc, "phase"));
    }
    return c;
  }

  TimeWindowCost time_window(const json& e, const std::string& f) {
    require_object(e, f);
    check_keys(e, f, {"point", "target", "position_weight", "velocity_weight", "rho", "time"});
    TimeWindowCost w;
    w.point = point_index(e, f);
    const json* t = find(e, "target");
    if (!t) fail(child(f, "target"), "missing");
    w.target = vec3(*t, child(f, "target"));
    weight3(e, "position_weight", f, w.position_weights);
    weight3(e, "velocity_weight", f, w.velocity_weights);
    if (const json* r = find(e, "rho")) w.rho = positive(*r, child(f, "rho"));
    const json* tc = find(e, "time");
    if (!tc) fail(child(f, "time"), "missing (a time in s, or the name of a free parameter)");
    if (tc->is_string()) {
      const std::string n = tc->get<std::string>();
      for (size_t i = 0; i < ocp().free_parameters.size(); ++i)
        if (ocp().free_parameters[i].name == n) w.free_index = static_cast<int>(i);
      if (w.free_index < 0) {
        if (n == "T") {
          w.center_time = ocp().horizon;
        } else {
          std::vector<std::string> free;
          for (const auto& fp : ocp().free_parameters) free.push_back(fp.name);
          fail(child(f, "time"), "'" + n + "' is not a free parameter (declared: " + join(free) + ")");
        }
      }
      used_parameters_.insert(n);
    } else {
      w.center_time = number(*tc, child(f, "time"));
    }
    return w;
  }

  void check_cost_parameters() {
    for (const auto& fp : ocp().free_parameters) {
      if (fp.model_index == FreeParameter::kCostOnly && !used_parameters_.count(fp.name))
        fail(child("free_parameters", fp.name),
             "'" + fp.name + "' is not a parameter of model " + model().name + " (it has " +
                 join(parameter_names(model())) + ") and no cost.time_windows[].time uses it");
    }
  }

  void parse_obstacles() {
    const json* v = find(j_, "obstacles");
    if (!v) return;
    if (!v->is_array()) fail("obstacles", "expected an array of obstacles");
    for (size_t k = 0; k < v->size(); ++k) {
      const std::string f = item("obstacles", k);
      const json& e = (*v)[k];
      require_object(e, f);
      check_keys(e, f, {"name", "center", "radius", "semi_axes", "A", "point", "velocity", "path"});
      Ellipsoid el;
      if (const json* n = find(e, "name")) el.label = string(*n, child(f, "name"));
      if (e.contains("point")) el.point = point_index(e, f);
      const json* c = find(e, "center");
      const json* path = find(e, "path");
      if (path && (c || e.contains("velocity")))
        fail(f, "give either center (with an optional velocity) or path");
      if (!c && !path) fail(child(f, "center"), "missing");
      if (c) el.center = vec3(*c, child(f, "center"));
      if (const json* vel = find(e, "velocity")) el.velocity = vec3(*vel, child(f, "velocity"));
      if (path) {
        const std::string fp = child(f, "path");
        require_object(*path, fp);
        check_keys(*path, fp, {"t", "center"});
        const json* pt = find(*path, "t");
        const json* pc = find(*path, "center");
        if (!pt || !pt->is_array() || pt->empty() || pt->size() > 100000)
          fail(child(fp, "t"), "expected an array of 1 to 100000 times, s");
        if (!pc || !pc->is_array() || pc->size() != pt->size())
          fail(child(fp, "center"), "expected one [x, y, z] per time");
        for (size_t i = 0; i < pt->size(); ++i) {
          el.path_times.push_back(number((*pt)[i], item(child(fp, "t"), i)));
          if (i > 0 && !(el.path_times[i] > el.path_times[i - 1]))
            fail(item(child(fp, "t"), i), "times must increase");
          el.path_centers.push_back(vec3((*pc)[i], item(child(fp, "center"), i)));
        }
        el.center = el.path_centers.front();
      }
      if (el.moving() && ocp().free_horizon_index() >= 0)
        fail(f, "a moving obstacle needs a fixed horizon (T is free)");
      const int shapes = e.contains("radius") + e.contains("semi_axes") + e.contains("A");
      if (shapes != 1) fail(f, "give exactly one of radius, semi_axes or A");
      if (const json* r = find(e, "radius")) {
        const double rr = positive(*r, child(f, "radius"));
        el.A = Eigen::Matrix3d::Identity() / (rr * rr);
      } else if (const json* s = find(e, "semi_axes")) {
        const Eigen::Vector3d ax = vec3(*s, child(f, "semi_axes"));
        for (int a = 0; a < 3; ++a)
          if (!(ax[a] > 0)) fail(item(child(f, "semi_axes"), a), "must be > 0, got " + num(ax[a]));
        el.A = ax.cwiseProduct(ax).cwiseInverse().asDiagonal();
      } else {
        const std::string fa = child(f, "A");
        const json& a = e["A"];
        if (!a.is_array() || a.size() != 3) fail(fa, "expected a 3x3 matrix (3 rows of 3 numbers)");
        for (int r = 0; r < 3; ++r) {
          if (!a[r].is_array() || a[r].size() != 3) fail(item(fa, r), "expected a row of 3 numbers");
          for (int col = 0; col < 3; ++col) el.A(r, col) = number(a[r][col], item(item(fa, r), col));
        }
        const double scale = el.A.cwiseAbs().maxCoeff();
        if ((el.A - el.A.transpose()).cwiseAbs().maxCoeff() > 1e-12 * std::max(scale, 1.0))
          fail(fa, "must be symmetric");
        el.A = 0.5 * (el.A + el.A.transpose());
        Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(el.A, Eigen::EigenvaluesOnly);
        if (!(eig.eigenvalues().minCoeff() > 1e-12 * scale))
          fail(fa, "must be positive definite (smallest eigenvalue " + num(eig.eigenvalues().minCoeff()) + ")");
      }
      ocp().obstacles.push_back(el);
    }
    const double rows = static_cast<double>(ocp().intervals + 1) * static_cast<double>(ocp().obstacles.size());
    if (rows > kMaxObstacleNodes)
      fail("obstacles", std::to_string(ocp().obstacles.size()) + " obstacles at " + std::to_string(ocp().intervals + 1) +
                            " nodes make " + num(rows) + " constraints, more than the limit of " +
                            num(kMaxObstacleNodes) + " ((intervals + 1) x obstacles)");
  }

  // The fleet section is the server's (server/fleet.hpp): checked here, used there.
  void parse_fleet() {
    const json* v = find(j_, "fleet");
    if (!v) return;
    const std::string f = "fleet";
    require_object(*v, f);
    check_keys(*v, f, {"name", "vehicle", "radius", "start_time", "considered"});
    for (const char* k : {"name", "vehicle"}) {
      const json* n = find(*v, k);
      if (!n) fail(child(f, k), "missing");
      const std::string s = string(*n, child(f, k));
      if (s.empty() || s.size() > 64) fail(child(f, k), "expected 1 to 64 characters");
    }
    const json* r = find(*v, "radius");
    if (!r) fail(child(f, "radius"), "missing");
    const double radius = number(*r, child(f, "radius"));
    if (!(radius >= 0.0 && radius <= 100.0)) fail(child(f, "radius"), "must be in [0, 100] m");
    if (const json* t = find(*v, "start_time")) number(*t, child(f, "start_time"));
    if (const json* c = find(*v, "considered")) {
      if (!c->is_array()) fail(child(f, "considered"), "expected an array of vehicle names");
      for (size_t i = 0; i < c->size(); ++i) string((*c)[i], item(child(f, "considered"), i));
    }
  }

  void parse_path_safety() {
    const json* v = find(j_, "path_safety");
    if (!v) return;
    const std::string f = "path_safety";
    require_object(*v, f);
    check_keys(*v, f, {"enabled", "rate", "max_rounds", "accuracy", "clearance", "tolerance", "max_substeps"});
    auto& ps = ocp().path_safety;
    if (const json* e = find(*v, "enabled")) ps.enabled = boolean(*e, child(f, "enabled"));
    if (const json* r = find(*v, "rate")) {
      ps.rate = positive(*r, child(f, "rate"));
      if (ps.rate > 1e5) fail(child(f, "rate"), "must be <= 100000 Hz");
      if (t_max_ * ps.rate > kMaxSamples) fail(child(f, "rate"), "horizon x rate must be <= " + num(kMaxSamples));
    }
    if (const json* r = find(*v, "max_rounds")) ps.max_rounds = static_cast<int>(integer(*r, child(f, "max_rounds"), 0, 50));
    if (const json* r = find(*v, "accuracy")) ps.accuracy = positive(*r, child(f, "accuracy"));
    if (const json* r = find(*v, "clearance")) {
      ps.clearance = number(*r, child(f, "clearance"));
      if (!(ps.clearance >= 0.0 && ps.clearance <= 1.0)) fail(child(f, "clearance"), "must be in [0, 1] m");
    }
    if (const json* r = find(*v, "tolerance")) {
      ps.tolerance = number(*r, child(f, "tolerance"));
      if (!(ps.tolerance >= 0.0 && ps.tolerance <= 1.0)) fail(child(f, "tolerance"), "must be in [0, 1] m");
    }
    if (const json* r = find(*v, "max_substeps"))
      ps.max_substeps = static_cast<int>(integer(*r, child(f, "max_substeps"), 1, 1024));
  }

  void parse_relaxation() {
    const json* v = find(j_, "obstacle_relaxation");
    if (!v) return;
    const std::string f = "obstacle_relaxation";
    require_object(*v, f);
    check_keys(*v, f, {"enabled", "penalty", "growth", "max_rounds"});
    auto& r = ocp().relaxation;
    r.enabled = true;
    if (const json* e = find(*v, "enabled")) r.enabled = boolean(*e, child(f, "enabled"));
    if (const json* p = find(*v, "penalty")) r.penalty = positive(*p, child(f, "penalty"));
    if (const json* g = find(*v, "growth")) {
      r.growth = number(*g, child(f, "growth"));
      if (!(r.growth > 1)) fail(child(f, "growth"), "must be > 1, got " + num(r.growth));
    }
    if (const json* m = find(*v, "max_rounds")) r.max_rounds = static_cast<int>(integer(*m, child(f, "max_rounds"), 1, 20));
  }

  // A task that names no method gets the SQP with the Gauss-Newton Hessian, the fastest method
  // that solves every example and test task (docs/task-format.md "solver", bench/bench_methods),
  // unless it asks for something only Ipopt does: obstacle_relaxation, an Ipopt option
  // (limited_memory_max_history, mu_strategy, print_level, switch_to_exact_tol) or the
  // limited-memory Hessian.
  void parse_solver() {
    auto& s = ocp().solver;
    const json* v = find(j_, "solver");
    bool ipopt_only = ocp().relaxation.enabled;
    if (v && v->is_object())
      for (const char* k : {"limited_memory_max_history", "mu_strategy", "print_level", "switch_to_exact_tol",
                            "coarse_intervals"})
        ipopt_only = ipopt_only || v->contains(k);
    if (v && v->is_object() && v->contains("hessian") && (*v)["hessian"] == "limited-memory") ipopt_only = true;
    s.method = ipopt_only ? NlpMethod::kIpopt : NlpMethod::kSqp;
    s.hessian = ipopt_only ? HessianApproximation::kLimitedMemory : HessianApproximation::kGaussNewton;
    if (!v) return;
    require_object(*v, "solver");
    static const std::vector<std::string> allowed{
        "method", "tol", "constr_viol_tol", "acceptable_tol", "max_iter", "hessian",
        "limited_memory_max_history", "max_wall_time", "print_level", "mu_strategy", "switch_to_exact_tol",
        "coarse_intervals", "damping", "hessian_substeps", "switch_to_exact_violation"};
    for (auto it = v->begin(); it != v->end(); ++it) {
      const std::string f = child("solver", it.key());
      if (it.key() == "linear_solver")
        fail(f, "not configurable: qtraj's Ipopt has MUMPS only, and selecting an unavailable "
                "linear solver aborts the process");
      if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end())
        fail(f, "unknown solver option (allowed: " + join(allowed) +
                    "; other Ipopt options are not passed through)");
    }
    if (const json* t = find(*v, "tol")) s.tol = positive(*t, "solver.tol");
    if (const json* t = find(*v, "constr_viol_tol")) s.constr_viol_tol = positive(*t, "solver.constr_viol_tol");
    if (const json* t = find(*v, "acceptable_tol")) s.acceptable_tol = positive(*t, "solver.acceptable_tol");
    if (const json* t = find(*v, "max_iter")) s.max_iter = static_cast<int>(integer(*t, "solver.max_iter", 0, 1000000));
    if (const json* t = find(*v, "method")) {
      const std::string m = choice(*t, "solver.method", {"ipopt", "sqp"});
      s.method = m == "sqp" ? NlpMethod::kSqp : NlpMethod::kIpopt;
      // Each method's natural Hessian (SQP: Gauss-Newton, Ipopt: L-BFGS); an explicit "hessian"
      // below overrides it.
      s.hessian = s.method == NlpMethod::kSqp ? HessianApproximation::kGaussNewton
                                              : HessianApproximation::kLimitedMemory;
    }
    if (const json* t = find(*v, "hessian")) {
      const std::string h =
          choice(*t, "solver.hessian", {"limited-memory", "exact", "gauss-newton", "bfgs"});
      s.hessian = h == "exact"          ? HessianApproximation::kExact
                  : h == "gauss-newton" ? HessianApproximation::kGaussNewton
                  : h == "bfgs"         ? HessianApproximation::kBfgs
                                        : HessianApproximation::kLimitedMemory;
      if (s.hessian == HessianApproximation::kBfgs && s.method != NlpMethod::kSqp)
        fail("solver.hessian", "bfgs (block-wise) is an sqp Hessian: set solver.method to sqp");
      if (s.hessian == HessianApproximation::kExact && ocp().integrator.type != IntegratorType::kRk4)
        fail("solver.hessian", "an exact Hessian needs the rk4 integrator (cvodes gives first derivatives only)");
      if (s.hessian == HessianApproximation::kGaussNewton && s.method != NlpMethod::kSqp)
        fail("solver.hessian", "gauss-newton is the sqp method's Hessian: set solver.method to sqp");
      if (s.hessian == HessianApproximation::kLimitedMemory && s.method == NlpMethod::kSqp)
        fail("solver.hessian", "the sqp method takes gauss-newton or exact, not limited-memory");
    }
    if (const json* t = find(*v, "limited_memory_max_history"))
      s.limited_memory_max_history = static_cast<int>(integer(*t, "solver.limited_memory_max_history", 1, 1000));
    if (const json* t = find(*v, "max_wall_time")) s.max_wall_time = nonnegative(*t, "solver.max_wall_time");
    if (const json* t = find(*v, "print_level")) s.print_level = static_cast<int>(integer(*t, "solver.print_level", 0, 12));
    if (const json* t = find(*v, "mu_strategy")) s.mu_strategy = choice(*t, "solver.mu_strategy", {"adaptive", "monotone"});
    if (const json* t = find(*v, "damping")) {
      s.levenberg_marquardt = choice(*t, "solver.damping", {"none", "levenberg-marquardt"}) == "levenberg-marquardt";
      if (s.levenberg_marquardt && (s.method != NlpMethod::kSqp || s.hessian != HessianApproximation::kGaussNewton))
        fail("solver.damping", "levenberg-marquardt damps the Gauss-Newton Hessian: needs method sqp with hessian "
                               "gauss-newton");
    }
    if (const json* t = find(*v, "switch_to_exact_tol")) {
      s.switch_to_exact_tol = positive(*t, "solver.switch_to_exact_tol");
      if (s.method != NlpMethod::kIpopt || s.hessian != HessianApproximation::kLimitedMemory)
        fail("solver.switch_to_exact_tol", "switches Ipopt's limited-memory Hessian to the exact one: "
                                           "needs method ipopt with hessian limited-memory");
      if (ocp().integrator.type != IntegratorType::kRk4)
        fail("solver.switch_to_exact_tol", "the exact Hessian needs the rk4 integrator");
    }
    if (const json* t = find(*v, "switch_to_exact_violation")) {
      s.switch_to_exact_violation = positive(*t, "solver.switch_to_exact_violation");
      if (s.method != NlpMethod::kSqp || s.hessian != HessianApproximation::kGaussNewton)
        fail("solver.switch_to_exact_violation", "switches the sqp method's Gauss-Newton Hessian to the exact "
                                                 "one: needs method sqp with hessian gauss-newton");
      if (ocp().integrator.type != IntegratorType::kRk4)
        fail("solver.switch_to_exact_violation", "the exact Hessian needs the rk4 integrator");
    }
    if (const json* t = find(*v, "hessian_substeps")) {
      const auto& in = ocp().integrator;
      if (in.type != IntegratorType::kRk4)
        fail("solver.hessian_substeps", "the exact Hessian's RK4 substeps: needs the rk4 integrator");
      s.hessian_substeps = static_cast<int>(integer(*t, "solver.hessian_substeps", 1, in.substeps));
      if (s.hessian != HessianApproximation::kExact && !(s.switch_to_exact_tol > 0.0) &&
          !(s.switch_to_exact_violation > 0.0))
        fail("solver.hessian_substeps", "sets the exact Hessian's substeps: needs hessian exact (or Ipopt's "
                                        "switch_to_exact_tol, or the sqp method's switch_to_exact_violation)");
    }
    if (const json* t = find(*v, "coarse_intervals")) {
      const int J = ocp().intervals;
      s.coarse_intervals = static_cast<int>(integer(*t, "solver.coarse_intervals", 1, 1000000));
      if (!(s.switch_to_exact_tol > 0.0))
        fail("solver.coarse_intervals", "the coarse grid is the L-BFGS phase's: needs switch_to_exact_tol");
      if (s.coarse_intervals >= J || J % s.coarse_intervals != 0)
        fail("solver.coarse_intervals", "must be a divisor of horizon.intervals (" + std::to_string(J) +
                                            ") below it, got " + std::to_string(s.coarse_intervals));
    }
  }

  void parse_output() {
    const json* v = find(j_, "output");
    if (v) {
      require_object(*v, "output");
      check_keys(*v, "output", {"sample_rate"});
      if (const json* r = find(*v, "sample_rate")) {
        ocp().sample_rate = positive(*r, "output.sample_rate");
        if (ocp().sample_rate > kMaxSampleRate)
          fail("output.sample_rate", "must be <= " + num(kMaxSampleRate) + " Hz");
      }
    }
    if (t_max_ * ocp().sample_rate > kMaxSamples)
      fail(v ? "output.sample_rate" : "horizon.T",
           "T (at most " + num(t_max_) + " s) times output.sample_rate (" + num(ocp().sample_rate) +
               " Hz) exceeds " + num(kMaxSamples) + " samples");
  }

  // --- initial guess ---

  void parse_initial_guess() {
    const json* v = find(j_, "initial_guess");
    std::string type = "quasi_static";
    if (v) {
      require_object(*v, "initial_guess");
      if (const json* t = find(*v, "type"))
        type = choice(*t, "initial_guess.type", {"quasi_static", "trajectory"});
      if (type == "quasi_static")
        check_keys(*v, "initial_guess", {"type", "interpolate", "goal", "overrides"});
      else
        check_keys(*v, "initial_guess", {"type", "path", "overrides"});
    }
    auto& g = ocp().guess;
    g.free_parameters.resize(ocp().free_parameters.size());
    for (size_t i = 0; i < ocp().free_parameters.size(); ++i) g.free_parameters[i] = ocp().free_parameters[i].initial;
    if (type == "quasi_static") quasi_static_guess(v);
    else trajectory_guess(*v);
    if (v) {
      if (const json* o = find(*v, "overrides")) apply_overrides(*o);
    }
    clamp_guess();
  }

  void quasi_static_guess(const json* v) {
    std::vector<int> interp;
    if (v && v->contains("interpolate")) {
      const json& names = (*v)["interpolate"];
      if (!names.is_array()) fail("initial_guess.interpolate", "expected an array of state names");
      for (size_t k = 0; k < names.size(); ++k) {
        const std::string f = item("initial_guess.interpolate", k);
        interp.push_back(state_index(string(names[k], f), f));
      }
    } else {
      for (const char* n : {"x", "y", "z"}) {
        const int i = index_of(model().state_names, n);
        if (i >= 0) interp.push_back(i);
      }
    }
    Eigen::VectorXd goal = goal_;
    if (v && v->contains("goal")) {
      const json& gl = (*v)["goal"];
      require_object(gl, "initial_guess.goal");
      for (auto it = gl.begin(); it != gl.end(); ++it) {
        const std::string f = child("initial_guess.goal", it.key());
        const int i = state_index(it.key(), f);
        if (std::find(interp.begin(), interp.end(), i) == interp.end())
          fail(f, "'" + it.key() + "' is not interpolated (add it to initial_guess.interpolate)");
        goal[i] = number(it.value(), f);
      }
    }
    auto& g = ocp().guess;
    // States that are not interpolated keep their initial value where the initial state fixes
    // them (e.g. the arm's configuration), else the hover value.
    Eigen::VectorXd base = hover_.size() == nx() ? hover_ : Eigen::VectorXd::Zero(nx());
    for (int i = 0; i < nx() && start_.size() == nx(); ++i)
      if (ocp().initial_lower[i] == ocp().initial_upper[i]) base[i] = start_[i];
    g.x = base.transpose().replicate(J() + 1, 1);
    g.u = Eigen::MatrixXd::Zero(J(), nu());
    for (int j = 0; j <= J(); ++j) {
      const double s = static_cast<double>(j) / J();
      for (int i : interp) g.x(j, i) = start_[i] + s * (goal[i] - start_[i]);
    }
    // Controls that hold each interval's starting node static (hover thrusts, the arm's gravity
    // torques), not zero: a zero thrust is far from any solution.
    const double* p = ocp().model_parameters.data();
    Eigen::VectorXd u(nu());
    for (int j = 0; j < J(); ++j) {
      const Eigen::VectorXd xj = g.x.row(j).transpose();
      if (model().static_control) model().static_control(xj.data(), p, u.data());
      else if (model().hover_control) model().hover_control(p, u.data());
      else u.setZero();
      if (u.allFinite()) g.u.row(j) = u.transpose();
    }
  }

  void trajectory_guess(const json& v) {
    const json* p = find(v, "path");
    if (!p) fail("initial_guess.path", "missing (a trajectory file, relative to the task's directory)");
    const std::string rel = string(*p, "initial_guess.path");
    if (rel.empty()) fail("initial_guess.path", "must not be empty");
    // Confined (a server), the file is someone else's: no message quotes what it holds.
    const bool quote = !files_.confined;
    const std::string text = read_task_file(files_, task_.base_dir, rel, "initial_guess.path", "trajectory");
    const std::string where = quote ? "'" + rel + "'" : std::string("the trajectory file");
    json t;
    try {
      t = parse_json_limited(text, "initial_guess.path", false);
    } catch (const TaskError& e) {
      fail("initial_guess.path", where + " is not a JSON file (" + std::string(e.what()).substr(e.field.size() + 2) + ")");
    }
    TrajectoryNodes n;
    try {
      n = read_trajectory_nodes(t, "initial_guess.path");
    } catch (const TaskError& e) {
      fail("initial_guess.path", where + (quote ? ": " + std::string(e.what()).substr(e.field.size() + 2)
                                               : std::string(" is not a usable qtraj trajectory file")));
    }
    if (n.model != model().name)
      fail("initial_guess.path", where + " is a trajectory of " + (quote ? "model " + n.model : "another model") +
                                     ", the task's model is " + model().name);
    if (n.state_names != model().state_names)
      fail("initial_guess.path", where + ": state_names " + (quote ? "[" + join(n.state_names) + "] " : "") +
                                     "do not match model " + model().name + " [" + join(model().state_names) + "]");
    if (n.control_names != model().control_names)
      fail("initial_guess.path", where + ": control_names " + (quote ? "[" + join(n.control_names) + "] " : "") +
                                     "do not match model " + model().name + " [" + join(model().control_names) + "]");
    auto& g = ocp().guess;
    const int Js = static_cast<int>(n.u.rows());
    if (Js == J()) {
      g.x = n.x;
      g.u = n.u;
    } else {
      // Linear interpolation in normalised time; controls through their interval midpoints.
      const Eigen::VectorXd tau = (n.t.array() - n.t[0]) / (n.t[Js] - n.t[0]);
      Eigen::VectorXd mid(Js);
      for (int k = 0; k < Js; ++k) mid[k] = 0.5 * (tau[k] + tau[k + 1]);
      g.x.resize(J() + 1, nx());
      g.u.resize(J(), nu());
      for (int j = 0; j <= J(); ++j) g.x.row(j) = interpolate(tau, n.x, static_cast<double>(j) / J());
      for (int j = 0; j < J(); ++j) g.u.row(j) = interpolate(mid, n.u, (j + 0.5) / J());
    }
    for (size_t i = 0; i < ocp().free_parameters.size(); ++i) {
      auto it = n.parameters.find(ocp().free_parameters[i].name);
      if (it != n.parameters.end()) g.free_parameters[i] = it->second;
    }
  }

  static Eigen::RowVectorXd interpolate(const Eigen::VectorXd& s, const Eigen::MatrixXd& y, double q) {
    const int n = static_cast<int>(s.size());
    if (n == 1 || q <= s[0]) return y.row(0);
    if (q >= s[n - 1]) return y.row(n - 1);
    int k = static_cast<int>(std::upper_bound(s.data(), s.data() + n, q) - s.data()) - 1;
    k = std::clamp(k, 0, n - 2);
    const double w = (q - s[k]) / (s[k + 1] - s[k]);
    return (1.0 - w) * y.row(k) + w * y.row(k + 1);
  }

  void apply_overrides(const json& o) {
    const std::string fo = "initial_guess.overrides";
    if (!o.is_array()) fail(fo, "expected an array of {\"nodes\": [...] | \"all\", \"state\": {...}, \"control\": {...}}");
    auto& g = ocp().guess;
    for (size_t k = 0; k < o.size(); ++k) {
      const std::string f = item(fo, k);
      const json& e = o[k];
      require_object(e, f);
      check_keys(e, f, {"nodes", "state", "control"});
      const json* nodes = find(e, "nodes");
      if (!nodes) fail(child(f, "nodes"), "missing (an array of node indices, or \"all\")");
      const json* st = find(e, "state");
      const json* ct = find(e, "control");
      std::vector<int> idx;
      bool all = false;
      if (nodes->is_string()) {
        if (nodes->get<std::string>() != "all") fail(child(f, "nodes"), "expected an array of node indices or \"all\"");
        all = true;
      } else if (nodes->is_array()) {
        for (size_t n = 0; n < nodes->size(); ++n)
          idx.push_back(static_cast<int>(integer((*nodes)[n], item(child(f, "nodes"), n), 0, J())));
      } else {
        fail(child(f, "nodes"), "expected an array of node indices or \"all\", got " + describe(*nodes));
      }
      if (st) {
        require_object(*st, child(f, "state"));
        for (auto it = st->begin(); it != st->end(); ++it) {
          const std::string fs = child(child(f, "state"), it.key());
          const int i = state_index(it.key(), fs);
          const double val = number(it.value(), fs);
          if (all) g.x.col(i).setConstant(val);
          for (int j : idx) g.x(j, i) = val;
        }
      }
      if (ct) {
        require_object(*ct, child(f, "control"));
        for (size_t n = 0; n < idx.size(); ++n)
          if (idx[n] >= J())
            fail(item(child(f, "nodes"), n), "control overrides apply to intervals 0.." + std::to_string(J() - 1) +
                                                 ", got " + std::to_string(idx[n]));
        for (auto it = ct->begin(); it != ct->end(); ++it) {
          const std::string fc = child(child(f, "control"), it.key());
          const int i = control_index(it.key(), fc);
          const double val = number(it.value(), fc);
          if (all) g.u.col(i).setConstant(val);
          for (int j : idx) g.u(j, i) = val;
        }
      }
    }
  }

  void clamp_guess() {
    auto& g = ocp().guess;
    const auto& p = ocp();
    for (int j = 0; j <= J(); ++j) {
      for (int i = 0; i < nx(); ++i) {
        double lo = p.state_lower[i], hi = p.state_upper[i];
        if (j == 0) lo = std::max(lo, p.initial_lower[i]), hi = std::min(hi, p.initial_upper[i]);
        if (j == J()) lo = std::max(lo, p.terminal_lower[i]), hi = std::min(hi, p.terminal_upper[i]);
        if (lo <= hi) g.x(j, i) = std::clamp(g.x(j, i), lo, hi);
      }
    }
    for (int j = 0; j < J(); ++j)
      for (int k = 0; k < nu(); ++k) g.u(j, k) = std::clamp(g.u(j, k), p.control_lower[k], p.control_upper[k]);
    for (size_t i = 0; i < p.free_parameters.size(); ++i)
      g.free_parameters[i] = std::clamp(g.free_parameters[i], p.free_parameters[i].lower, p.free_parameters[i].upper);
  }

  const json& j_;
  std::string default_name_;
  FilePolicy files_;
  Task task_;
  Eigen::VectorXd hover_;         // hover state with the task's parameters
  Eigen::VectorXd start_, goal_;  // end points of the quasi-static interpolation
  double t_max_ = 0.0;
  std::set<std::string> used_parameters_;
};

Task parse_with_name(const json& j, const std::string& base_dir, const std::string& default_name,
                     const FilePolicy& files) {
  return TaskParser(j, base_dir, default_name, files).parse();
}

}  // namespace

Task parse_task(const nlohmann::json& j, const std::string& base_dir, const FilePolicy& files) {
  return parse_with_name(j, base_dir, "task", files);
}

Task parse_task_text(const std::string& text, const std::string& base_dir, const FilePolicy& files) {
  return parse_task(parse_json_limited(text, "<json>"), base_dir, files);
}

Task load_task_file(const std::string& path, const FilePolicy& files) {
  // Read as any file a task names (regular file, size cap, non-blocking open), "<file>" errors.
  std::string text;
  try {
    text = read_task_file(files, "", path, "<file>", "task");
  } catch (const TaskError& e) {
    throw TaskError("<file>", std::string(e.what()).substr(e.field.size() + 2));
  }
  const std::filesystem::path p(path);
  Task t = parse_with_name(parse_json_limited(text, "<json>"), p.parent_path().string(), p.stem().string(), files);
  t.path = path;
  return t;
}

}  // namespace qtraj
