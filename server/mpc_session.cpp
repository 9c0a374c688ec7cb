#include "server/mpc_session.hpp"

#include <algorithm>
#include <cmath>

namespace qtraj {
namespace {

bool all_finite(const Eigen::MatrixXd& m) { return m.size() > 0 && m.allFinite(); }

// A measured state the controller can use: finite, of plausible magnitude, and not far outside
// the task's state bounds (a band of max(1, upper - lower) beyond a finite bound is allowed, so
// a disturbed vehicle slightly outside its envelope is still controlled). Throws TaskError.
constexpr double kMaxStateMagnitude = 1e6;
void check_state(const Eigen::VectorXd& x, const OcpProblem& p, const std::vector<std::string>& names) {
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    const std::string field = "state[" + std::to_string(i) + "]" +
                              (i < static_cast<Eigen::Index>(names.size()) ? " (" + names[static_cast<size_t>(i)] + ")" : "");
    if (!std::isfinite(x[i])) throw TaskError("state", "must be finite (" + field + " is not)");
    if (std::abs(x[i]) > kMaxStateMagnitude)
      throw TaskError("state", field + " = " + std::to_string(x[i]) + " is implausible (beyond 1e6)");
    const double lo = i < p.state_lower.size() ? p.state_lower[i] : -kInf;
    const double hi = i < p.state_upper.size() ? p.state_upper[i] : kInf;
    const double band = std::isfinite(lo) && std::isfinite(hi) ? std::max(1.0, hi - lo) : 1.0;
    if ((std::isfinite(lo) && x[i] < lo - band) || (std::isfinite(hi) && x[i] > hi + band))
      throw TaskError("state", field + " = " + std::to_string(x[i]) + " is far outside the task's bounds [" +
                                   std::to_string(lo) + ", " + std::to_string(hi) + "]");
  }
}

}  // namespace

MpcSettings take_mpc_section(nlohmann::json* task) {
  if (!task->is_object() || !task->contains("mpc")) return {};
  const nlohmann::json m = (*task)["mpc"];
  task->erase("mpc");
  return parse_mpc_settings(m);
}

Eigen::MatrixXd shift_rows(const Eigen::MatrixXd& rows, double h, double dt) {
  const int n = static_cast<int>(rows.rows());
  Eigen::MatrixXd out(rows.rows(), rows.cols());
  for (int j = 0; j < n; ++j) {
    const double pos = j + dt / h;
    const int k = static_cast<int>(std::floor(pos));
    if (k >= n - 1) {
      out.row(j) = rows.row(n - 1);
    } else if (k < 0) {
      out.row(j) = rows.row(0);
    } else {
      const double a = pos - k;
      out.row(j) = (1.0 - a) * rows.row(k) + a * rows.row(k + 1);
    }
  }
  return out;
}

MpcSession::MpcSession(const std::string& task_text, const std::string& base_dir, double time_s,
                       const std::vector<double>& state, double time_budget_s, int max_iterations,
                       const SolveCallbacks& callbacks, MpcStep* first, const FilePolicy& files) {
  nlohmann::json j = parse_json_limited(task_text, "<json>");
  settings_ = take_mpc_section(&j);
  task_ = parse_task(j, base_dir, files);
  OcpProblem& p = task_.problem;
  if (p.free_horizon_index() >= 0)
    throw TaskError("horizon.T", "an MPC window needs a fixed horizon (T is free in this task)");
  default_iterations_ = max_iterations > 0 ? max_iterations : settings_.max_iterations;
  const int nx = task_.model->nx;
  if (!state.empty()) {
    if (static_cast<int>(state.size()) != nx)
      throw TaskError("state", "has " + std::to_string(state.size()) + " entries, the model " +
                                   task_.model->name + " has " + std::to_string(nx) + " states");
    const Eigen::VectorXd x0 = Eigen::Map<const Eigen::VectorXd>(state.data(), nx);
    check_state(x0, p, task_.model->state_names);
    p.initial_lower = x0;
    p.initial_upper = x0;
    if (p.guess.x.rows() > 0) p.guess.x.row(0) = x0.transpose();
  }
  t_prev_ = time_s;
  OcpProblem cold = p;
  if (time_budget_s > 0) cold.solver.max_wall_time = time_budget_s;
  // The cold OPEN plan gets the full path-safety refinement. An UPDATE must answer within the
  // control period: its converged answers are still checked (UNSAFE_PATH instead of OK when the
  // window's path enters an obstacle or leaves the dynamics beyond the accuracy), but not
  // refined. The check runs on OK answers only, so a real-time iteration's update
  // (MAX_ITERATIONS) costs nothing more; a converged one about 0.3 ms for the gusts' window.
  p.path_safety.max_rounds = 0;
  *first = finish(solve(cold, callbacks));
  // The persistent split real-time iteration of the updates (integrator, QP memory).
  if (p.solver.method == NlpMethod::kSqp) {
    try {
      rti_ = std::make_unique<RealTimeIteration>(p, settings_.advanced_step);
    } catch (const std::invalid_argument&) {
      rti_.reset();  // then every update is solved as a whole
    }
  }
}

Eigen::VectorXd MpcSession::predict_state(double dt) const {
  // RK4 on the model from the plan's x_0, the plan's controls piecewise constant on its
  // intervals (what a vehicle applying the plan does), the task's steps per interval.
  const OcpProblem& p = task_.problem;
  const ModelInfo& m = *task_.model;
  const double h = p.horizon / p.intervals;
  Eigen::VectorXd par = p.model_parameters;
  for (size_t k = 0; k < p.free_parameters.size() && static_cast<Eigen::Index>(k) < p_prev_.size(); ++k)
    if (p.free_parameters[k].model_index >= 0) par[p.free_parameters[k].model_index] = p_prev_[static_cast<Eigen::Index>(k)];
  Eigen::VectorXd x = x_prev_.row(0).transpose();
  const int nx = static_cast<int>(x.size());
  Eigen::VectorXd k1(nx), k2(nx), k3(nx), k4(nx), xt(nx);
  double t = 0.0;
  for (int j = 0; t < dt && m.dynamics; ++j) {
    const int row = std::min(j, static_cast<int>(u_prev_.rows()) - 1);
    const Eigen::VectorXd u = u_prev_.row(row).transpose();
    const double t_end = std::min(dt, (j + 1) * h);
    const int steps = std::max(1, static_cast<int>(std::ceil(p.integrator.substeps_of(row) * (t_end - t) / h - 1e-9)));
    const double hs = (t_end - t) / steps;
    for (int s = 0; s < steps; ++s, t += hs) {
      m.dynamics(x.data(), u.data(), par.data(), t, k1.data());
      xt = x + 0.5 * hs * k1;
      m.dynamics(xt.data(), u.data(), par.data(), t + 0.5 * hs, k2.data());
      xt = x + 0.5 * hs * k2;
      m.dynamics(xt.data(), u.data(), par.data(), t + 0.5 * hs, k3.data());
      xt = x + hs * k3;
      m.dynamics(xt.data(), u.data(), par.data(), t + hs, k4.data());
      x += hs / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
    }
    t = t_end;
  }
  if (!m.dynamics || !x.allFinite()) return shift_rows(x_prev_, h, dt).row(0).transpose();
  return x;
}

bool MpcSession::prepared() const { return rti_ && rti_->prepared(); }

bool MpcSession::prepare(bool advance) {
  prepare_begin_ = std::chrono::steady_clock::now();
  if (!rti_ || x_prev_.size() == 0 || default_iterations_ != 1) return false;
  rti_->discard();
  OcpProblem& p = task_.problem;
  const double dt = last_period_ > 0.0 ? last_period_ : settings_.control_period;
  if (!(dt > 0.0) || dt > p.horizon) return false;
  predicted_x0_ = predict_state(dt);
  shift_guess(dt, predicted_x0_);
  prepared_time_ = t_prev_ + dt;
  const bool ok = rti_->prepare(p.guess, predicted_x0_);
  if (ok && advance) rti_->prepare_step();
  prepare_end_ = std::chrono::steady_clock::now();
  return ok;
}

bool MpcSession::prepare_step(const std::function<bool()>& interrupted) {
  if (!rti_ || !rti_->prepared() || !rti_->advanced_step()) return false;
  const bool held = rti_->prepare_step(interrupted);
  prepare_end_ = std::chrono::steady_clock::now();
  return held;
}

void MpcSession::shift_guess(double dt, const Eigen::VectorXd& x0) {
  OcpProblem& p = task_.problem;
  const double h = p.horizon / p.intervals;
  p.guess.x = shift_rows(x_prev_, h, dt);
  p.guess.u = shift_rows(u_prev_, h, dt);
  p.guess.x.row(0) = x0.transpose();
  p.guess.free_parameters = p_prev_;
  // Multipliers are kept in place: with dt below one interval the shifted problem's multipliers
  // are close to the previous ones, and Ipopt's warm start only needs a nearby point.
  if (settings_.warm_start_multipliers && lambda_prev_.size() > 0) {
    p.guess.lambda = lambda_prev_;
    p.guess.z_lower = zl_prev_;
    p.guess.z_upper = zu_prev_;
    p.solver.warm_start = true;
  } else {
    p.guess.lambda.resize(0);
    p.guess.z_lower.resize(0);
    p.guess.z_upper.resize(0);
    p.solver.warm_start = false;
  }
}

MpcStep MpcSession::finish(Solution&& s) {
  MpcStep step;
  const OcpProblem& p = task_.problem;
  step.interval = p.horizon / p.intervals;
  const bool usable = s.x.rows() == p.intervals + 1 && s.u.rows() == p.intervals &&
                      all_finite(s.x) && all_finite(s.u);
  if (usable) {
    x_prev_ = s.x;
    u_prev_ = s.u;
    p_prev_ = s.free_parameters;
    if (s.lambda.allFinite() && s.z_lower.allFinite() && s.z_upper.allFinite()) {
      lambda_prev_ = s.lambda;
      zl_prev_ = s.z_lower;
      zu_prev_ = s.z_upper;
    } else {
      lambda_prev_.resize(0);
    }
    step.message = s.message;
    step.K = s.feedback_K;
  } else if (x_prev_.size() > 0) {
    // No usable iterate: fall back to the shifted previous plan (already in the guess).
    x_prev_ = p.guess.x;
    u_prev_ = p.guess.u;
    lambda_prev_.resize(0);
    step.message = s.message + "; no usable iterate, returning the shifted previous plan";
  } else {
    step.message = s.message;
  }
  step.x = x_prev_;
  step.u = u_prev_;
  step.solution = std::move(s);
  return step;
}

MpcStep MpcSession::update(double time_s, const std::vector<double>& state, int max_iterations,
                           double time_budget_s, const SolveCallbacks& callbacks) {
  const int nx = task_.model->nx;
  if (static_cast<int>(state.size()) != nx)
    throw TaskError("state", "has " + std::to_string(state.size()) + " entries, the model " +
                                 task_.model->name + " has " + std::to_string(nx) + " states");
  const Eigen::VectorXd x0 = Eigen::Map<const Eigen::VectorXd>(state.data(), nx);
  OcpProblem& p = task_.problem;
  check_state(x0, p, task_.model->state_names);
  // Implausible times are refused before anything changes, so the session stays usable.
  if (!std::isfinite(time_s) || time_s < t_prev_)
    throw TaskError("time_s", "must be finite and not before the previous update's time (" +
                                  std::to_string(t_prev_) + " s)");
  if (time_s - t_prev_ > p.horizon)
    throw TaskError("time_s", std::to_string(time_s) + " s is more than one window (" +
                                  std::to_string(p.horizon) + " s) after the previous update (" +
                                  std::to_string(t_prev_) + " s); open the session again");
  if (x_prev_.size() == 0) throw TaskError("session_id", "the session has no plan to update");
  const int iterations = max_iterations > 0 ? max_iterations : default_iterations_;
  const double period = time_s - t_prev_;
  if (rti_ && rti_->prepared() && iterations == 1 &&
      std::abs(time_s - prepared_time_) <= kPreparedTimeTolerance && rti_->accepts(x0)) {
    // The feedback phase: the guess (the shifted plan) and the QP were prepared for this time.
    p.guess.x.row(0) = x0.transpose();  // the session's problem as the whole update leaves it
    p.initial_lower = x0;
    p.initial_upper = x0;
    p.solver.max_iter = 1;
    p.solver.max_wall_time = time_budget_s > 0 ? time_budget_s : 0.0;
    t_prev_ = time_s;
    last_period_ = period;
    ++updates_;
    MpcStep step = finish(rti_->feedback(x0, time_budget_s, callbacks));
    step.prepared = true;
    step.sensitivity = rti_->last_feedback_by_sensitivity();
    step.prepare_begin = prepare_begin_;
    step.prepare_end = prepare_end_;
    return step;
  }
  if (rti_) rti_->discard();
  shift_guess(period, x0);
  p.initial_lower = x0;
  p.initial_upper = x0;
  p.solver.max_iter = iterations;
  p.solver.max_wall_time = time_budget_s > 0 ? time_budget_s : 0.0;
  t_prev_ = time_s;
  last_period_ = period;
  ++updates_;
  return finish(solve(p, callbacks));
}

}  // namespace qtraj
