#include "solver/reference_integrator.hpp"

#include <cmath>

#include <arkode/arkode_erkstep.h>

namespace qtraj {

namespace {
constexpr long kMaxSteps = 2000000;
}

ReferenceSimulator::ReferenceSimulator(const ModelInfo& model,
                                       const Eigen::VectorXd& model_parameters, double rtol,
                                       double atol)
    : model_(model), p_(model_parameters), rtol_(rtol), atol_(atol) {
  ok_ = init();
}

bool ReferenceSimulator::init() {
  auto fail = [this](const std::string& m) {
    message_ = "ReferenceSimulator: " + m;
    return false;
  };
  if (model_.nx <= 0 || model_.nu < 0) return fail("model has no state");
  if (!model_.dynamics) return fail("model has no dynamics");
  if (!model_.parameters.empty() &&
      p_.size() != static_cast<Eigen::Index>(model_.parameters.size()))
    return fail("model_parameters has " + std::to_string(p_.size()) + " entries, the model " +
                std::to_string(model_.parameters.size()));
  if (!p_.allFinite()) return fail("non-finite model parameter");
  if (!(rtol_ > 0.0 && std::isfinite(rtol_) && atol_ > 0.0 && std::isfinite(atol_)))
    return fail("rtol and atol must be finite and > 0");
  if (!ctx_.ok()) return fail("SUNContext_Create failed");
  u_ = Eigen::VectorXd::Zero(model_.nu);
  y_old_ = f_old_ = f_new_ = Eigen::VectorXd::Zero(model_.nx);
  y_ = sun::make_serial_vector(model_.nx, ctx_);
  if (!y_) return fail("N_VNew_Serial failed");
  N_VConst(0.0, y_.get());
  // The vector kernels at compile-time size for the models' state sizes (the quadrotor 16, with
  // the pendulum 20, with the arm 24): a tenth less time in the path check than at run-time size.
  const bool kernels = model_.nx == 16   ? sun::use_optimized_serial_ops<16>(y_.get())
                       : model_.nx == 20 ? sun::use_optimized_serial_ops<20>(y_.get())
                       : model_.nx == 24 ? sun::use_optimized_serial_ops<24>(y_.get())
                                         : sun::use_optimized_serial_ops(y_.get());
  if (!kernels) return fail("use_optimized_serial_ops failed");
  mem_.reset(ERKStepCreate(&ReferenceSimulator::rhs, 0.0, y_.get(), ctx_));
  void* mem = mem_.get();
  if (!mem) return fail("ERKStepCreate failed");
  std::string m;
  if (!sun::check(ERKStepSetErrHandlerFn(mem, &ReferenceSimulator::error_handler, this),
                       "ERKStepSetErrHandlerFn", &m) ||
      !sun::check(ERKStepSetUserData(mem, this), "ERKStepSetUserData", &m) ||
      !sun::check(ERKStepSetTableNum(mem, ARKODE_VERNER_8_5_6), "ERKStepSetTableNum", &m) ||
      !sun::check(ERKStepSStolerances(mem, rtol_, atol_), "ERKStepSStolerances", &m) ||
      !sun::check(ERKStepSetMaxNumSteps(mem, kMaxSteps), "ERKStepSetMaxNumSteps", &m) ||
      // the dense output's interpolant: cubic Hermite on steps of at most kDenseMaxStep
      !sun::check(ERKStepSetInterpolantDegree(mem, 3), "ERKStepSetInterpolantDegree", &m))
    return fail(m);
  return true;
}

int ReferenceSimulator::rhs(double t, N_Vector y, N_Vector ydot, void* user_data) {
  auto* self = static_cast<ReferenceSimulator*>(user_data);
  double* yd = sun::data(ydot);
  try {
    self->model_.dynamics(sun::data(y), self->u_.data(), self->p_.data(), t, yd);
  } catch (...) {
    self->callback_failed_ = true;
    return -1;  // exceptions must not cross the C library
  }
  for (int i = 0; i < self->model_.nx; ++i) {
    if (!std::isfinite(yd[i])) {
      self->callback_failed_ = true;
      return -1;
    }
  }
  return 0;
}

void ReferenceSimulator::error_handler(int error_code, const char* /*module*/,
                                       const char* function, char* msg, void* user_data) {
  if (error_code >= 0) return;
  auto* self = static_cast<ReferenceSimulator*>(user_data);
  self->handler_message_ = std::string(function ? function : "ERKStep") + ": " + (msg ? msg : "");
}

bool ReferenceSimulator::advance(double t) {
  void* mem = mem_.get();
  double tcur = 0.0;
  ERKStepGetCurrentTime(mem, &tcur);
  if (t == tcur) return true;
  if (!sun::check(ERKStepSetStopTime(mem, t), "ERKStepSetStopTime", &message_)) return false;
  double tret = tcur;
  const int flag = ERKStepEvolve(mem, t, y_.get(), &tret, ARK_NORMAL);
  if (flag < 0) return evolve_failed(flag);
  if (tret != t) {
    message_ = "ERKStepEvolve stopped at t = " + std::to_string(tret) + " before " +
               std::to_string(t);
    return false;
  }
  return state_finite();
}

bool ReferenceSimulator::evolve_failed(int flag) {
  message_ = "ERKStepEvolve failed (flag " + std::to_string(flag) + ")";
  if (callback_failed_) message_ += ": non-finite or failed dynamics evaluation";
  if (!handler_message_.empty()) message_ += ": " + handler_message_;
  return false;
}

bool ReferenceSimulator::state_finite() {
  const double* y = sun::data(y_);
  for (int i = 0; i < model_.nx; ++i)
    if (!std::isfinite(y[i])) {
      message_ = "non-finite state";
      return false;
    }
  return true;
}

bool ReferenceSimulator::simulate(const Eigen::VectorXd& x0, const Eigen::VectorXd& u, double t0,
                                  double t1, const std::vector<double>& sample_times,
                                  Eigen::MatrixXd* samples, Eigen::VectorXd* x_end, double first_step) {
  handler_message_.clear();
  callback_failed_ = false;
  last_steps_ = 0;
  if (!ok_) {
    if (message_.empty()) message_ = "ReferenceSimulator not initialised";
    return false;
  }
  const int nx = model_.nx;
  if (x0.size() != nx || u.size() != model_.nu) {
    message_ = "x0 must have " + std::to_string(nx) + " entries and u " +
               std::to_string(model_.nu);
    return false;
  }
  if (!x0.allFinite() || !u.allFinite() || !std::isfinite(t0) || !std::isfinite(t1)) {
    message_ = "non-finite x0, u, t0 or t1";
    return false;
  }
  if (t1 < t0) {
    message_ = "t1 must be >= t0";
    return false;
  }
  for (size_t k = 0; k < sample_times.size(); ++k) {
    const double ts = sample_times[k];
    if (!(ts >= t0 && ts <= t1) || (k > 0 && ts < sample_times[k - 1])) {
      message_ = "sample_times must be ascending and within [t0, t1]";
      return false;
    }
  }
  u_ = u;
  // The first step: the caller's (the step the error control of the trajectory's previous
  // interval would have taken next, say), else ARKODE's estimate from scratch (0). The error
  // control accepts or shrinks it as any other step; where it keeps rejecting it until ARKODE
  // gives up (seen at rtol 1e-11 on h30), the interval is integrated again from the estimate.
  const double h0 = first_step > 0.0 && std::isfinite(first_step) ? first_step : 0.0;
  if (!integrate(x0, t0, t1, sample_times, samples, h0)) {
    if (h0 == 0.0) return false;
    handler_message_.clear();
    callback_failed_ = false;
    if (!integrate(x0, t0, t1, sample_times, samples, 0.0)) return false;
  }
  void* mem = mem_.get();
  const double* y = sun::data(y_);
  if (x_end) *x_end = Eigen::Map<const Eigen::VectorXd>(y, nx);
  ERKStepGetNumSteps(mem, &last_steps_);
  double h = 0.0;
  if (ERKStepGetCurrentStep(mem, &h) == ARK_SUCCESS && std::isfinite(h) && h > 0.0) h_next_ = h;
  return true;
}

bool ReferenceSimulator::integrate(const Eigen::VectorXd& x0, double t0, double t1,
                                   const std::vector<double>& sample_times, Eigen::MatrixXd* samples,
                                   double h0) {
  const int nx = model_.nx;
  double* y = sun::data(y_);
  for (int i = 0; i < nx; ++i) y[i] = x0[i];
  void* mem = mem_.get();
  h_next_ = 0.0;
  if (!sun::check(ERKStepReInit(mem, &ReferenceSimulator::rhs, t0, y_.get()), "ERKStepReInit", &message_) ||
      !sun::check(ERKStepSetInitStep(mem, h0), "ERKStepSetInitStep", &message_))
    return false;
  if (samples) samples->resize(static_cast<Eigen::Index>(sample_times.size()), nx);
  if (dense_ && samples && t1 > t0) return sample_dense(x0, t0, t1, sample_times, samples);
  if (!sun::check(ERKStepSetMaxStep(mem, 0.0), "ERKStepSetMaxStep", &message_)) return false;  // no limit
  for (size_t k = 0; k < sample_times.size(); ++k) {
    if (!advance(sample_times[k])) return false;
    if (samples)
      for (int i = 0; i < nx; ++i) (*samples)(static_cast<Eigen::Index>(k), i) = y[i];
  }
  return advance(t1);
}

bool ReferenceSimulator::slope(double t, const double* x, double* f) {
  try {
    model_.dynamics(x, u_.data(), p_.data(), t, f);
  } catch (const std::exception& e) {
    message_ = std::string("dynamics evaluation failed: ") + e.what();
    return false;
  } catch (...) {
    message_ = "dynamics evaluation failed";
    return false;
  }
  for (int i = 0; i < model_.nx; ++i)
    if (!std::isfinite(f[i])) {
      message_ = "non-finite dynamics at t = " + std::to_string(t);
      return false;
    }
  return true;
}

bool ReferenceSimulator::sample_dense(const Eigen::VectorXd& x0, double t0, double t1,
                                      const std::vector<double>& sample_times, Eigen::MatrixXd* samples) {
  // The error control's own steps up to t1 (a stop time there); the samples a step passes are
  // read from the cubic Hermite interpolant of its end values and slopes (ARKODE's degree-3
  // interpolant, the same polynomial), evaluated here: a slope per step instead of an
  // ERKStepGetDky call per sample.
  void* mem = mem_.get();
  const int nx = model_.nx;
  const double* y = sun::data(y_);
  size_t k = 0;
  for (; k < sample_times.size() && sample_times[k] <= t0; ++k) samples->row(static_cast<Eigen::Index>(k)) = x0.transpose();
  if (!sun::check(ERKStepSetStopTime(mem, t1), "ERKStepSetStopTime", &message_) ||
      !sun::check(ERKStepSetMaxStep(mem, kDenseMaxStep), "ERKStepSetMaxStep", &message_))
    return false;
  y_old_ = x0;
  if (!slope(t0, y_old_.data(), f_old_.data())) return false;
  double told = t0, tcur = t0;
  while (tcur < t1) {
    double tret = tcur;
    const int flag = ERKStepEvolve(mem, t1, y_.get(), &tret, ARK_ONE_STEP);
    if (flag < 0 || !(tret > tcur)) return evolve_failed(flag);
    tcur = tret;
    if (!state_finite()) return false;
    const bool sampled = k < sample_times.size() && sample_times[k] <= tcur;
    if (sampled && !slope(tcur, y, f_new_.data())) return false;
    const double h = tcur - told;
    for (; k < sample_times.size() && sample_times[k] <= tcur; ++k) {
      auto row = samples->row(static_cast<Eigen::Index>(k));
      if (sample_times[k] == tcur) {
        row = Eigen::Map<const Eigen::RowVectorXd>(y, nx);
        continue;
      }
      const double s = (sample_times[k] - told) / h, r = 1.0 - s;
      const double a0 = (1.0 + 2.0 * s) * r * r, b0 = h * s * r * r;   // y_old, f_old
      const double a1 = s * s * (3.0 - 2.0 * s), b1 = -h * s * s * r;  // y_new, f_new
      for (int i = 0; i < nx; ++i) row[i] = a0 * y_old_[i] + b0 * f_old_[i] + a1 * y[i] + b1 * f_new_[i];
    }
    y_old_ = Eigen::Map<const Eigen::VectorXd>(y, nx);
    if (sampled) {
      f_old_.swap(f_new_);
    } else if (k < sample_times.size() && !slope(tcur, y, f_old_.data())) {
      return false;  // the next step has samples only when any are left
    }
    told = tcur;
  }
  if (tcur != t1) {
    message_ = "ERKStepEvolve stopped at t = " + std::to_string(tcur) + " before " + std::to_string(t1);
    return false;
  }
  if (!samples->allFinite()) {
    message_ = "non-finite state";
    return false;
  }
  return state_finite();
}

}  // namespace qtraj
