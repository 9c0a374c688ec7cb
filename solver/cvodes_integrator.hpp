#pragma once
// CvodesIntegrator: the adaptive, error-controlled shooting integrator (the "SUNDIALS path").
//
// On interval j the augmented state z = [x (nx); c (1)], c' = L(x, u, t), is integrated in the
// normalised time tau in [0, 1]:  t = t_j + tau h,  h = T / J,  t_j = j h,
//   dz/dtau = g(z, q, tau) = h [f(x, u, p, t); L(x, u, t)],   q = [u_j, p_free],
// so T (and through it t_j) enters the right-hand side as an ordinary parameter.
// Derivatives are CVODES forward sensitivities s_i = dz/d(x_j, u_j, p_free)_i, nx + nu + np of
// them, with s_i(0) = e_i for the x_j directions and 0 otherwise. The sensitivity right-hand side
// s_i' = dg/dx s_i + dg/dq_i is supplied for all i at once (CVSensRhsFn) from ONE forward-AD
// evaluation of g with nx + nu + np directions: x carries the current sensitivities as its
// derivatives, u and p_free unit directions, so the output's direction i is s_i' itself (no
// Jacobian is formed; g does not depend on c). BDF's Newton matrix dg/dz comes from the same AD
// code seeded with unit directions.
//
// Method: Adams-Moulton with fixed-point iteration by default: the models are non-stiff, and on
// a 0.4 s quadrotor interval at rtol 1e-8 (hover, u != 0) it took 22 steps against BDF's 38 and
// was 4-5x faster (no Newton matrix, no linear solves); the staggered sensitivity corrector did
// ~6% less work than the simultaneous one.
// CvodesMethod::kBdf selects BDF + Newton with the dense linear solver and the AD Jacobian.
// Vectors use sun::use_optimized_serial_ops (the distribution's SUNDIALS is built at -O0).
// Sensitivities are part of the error control. All CVODES memory is made in the constructor;
// each call re-initialises it (CVodeReInit / CVodeSensReInit) and allocates nothing.
// Failures (bad input, CVODES errors) return false with message(); the object stays usable.
#include <array>
#include <cmath>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <cvodes/cvodes.h>
#include <cvodes/cvodes_ls.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunnonlinsol/sunnonlinsol_fixedpoint.h>

#include "solver/autodiff.hpp"
#include "solver/shooting_integrator.hpp"
#include "solver/sundials_support.hpp"

namespace qtraj {

enum class CvodesMethod { kAdams, kBdf };

template <class Model>
class CvodesIntegrator final : public ShootingIntegrator {
 public:
  static constexpr int kNx = Model::nx;
  static constexpr int kNu = Model::nu;
  static constexpr int kNa = kNx + 1;  // augmented state [x; c]
  static constexpr int kMaxModelParameters = 48;
  static constexpr int kMaxFree = kMaxDirections - kNx - kNu;
  static_assert(kMaxFree > 0, "model too large for qtraj::Ad");

  CvodesIntegrator(const Model& model, const IntervalSetup& setup,
                   CvodesMethod method = CvodesMethod::kAdams)
      : model_(model), setup_(setup), method_(method) {
    ok_ = validate_setup() && create();
  }
  CvodesIntegrator(const CvodesIntegrator&) = delete;
  CvodesIntegrator& operator=(const CvodesIntegrator&) = delete;

  int nx() const override { return kNx; }
  int nu() const override { return kNu; }
  int np() const override { return np_; }
  std::string name() const override { return "cvodes"; }
  // False when the setup was invalid or SUNDIALS could not be initialised (see message()).
  bool ok() const { return ok_; }
  // Why the last call (or the constructor) failed.
  const std::string& message() const { return message_; }

  struct Stats {
    long steps = 0;
    long rhs_evals = 0;
    long sens_rhs_evals = 0;
  };
  // Counters of the last integration.
  Stats last_stats() const {
    Stats s;
    if (!ok_) return s;
    CVodeGetNumSteps(mem_.get(), &s.steps);
    CVodeGetNumRhsEvals(mem_.get(), &s.rhs_evals);
    if (sens_active_) CVodeGetSensNumRhsEvals(mem_.get(), &s.sens_rhs_evals);
    return s;
  }

  bool evaluate(int j, const double* x, const double* u, const double* p_free, double* x_next,
                double* cost) override {
    if (!prepare(j, x, u, p_free)) return false;
    void* mem = mem_.get();
    if (!call(CVodeReInit(mem, 0.0, y_.get()), "CVodeReInit")) return false;
    if (!call(CVodeSensToggleOff(mem), "CVodeSensToggleOff")) return false;
    sens_active_ = false;
    if (!integrate()) return false;
    const double* y = sun::data(y_);
    if (x_next) std::memcpy(x_next, y, sizeof(double) * kNx);
    if (cost) *cost = y[kNx];
    return true;
  }

  bool evaluate_jacobian(int j, const double* x, const double* u, const double* p_free,
                         double* x_next, double* cost, Eigen::Ref<Eigen::MatrixXd> jac) override {
    if (jac.rows() != kNa || jac.cols() != ns_) {
      message_ = "jacobian must be " + std::to_string(kNa) + " x " + std::to_string(ns_);
      return false;
    }
    if (!prepare(j, x, u, p_free)) return false;
    void* mem = mem_.get();
    for (int i = 0; i < ns_; ++i) {
      double* s = sun::data(yS_[i]);
      for (int r = 0; r < kNa; ++r) s[r] = 0.0;
      if (i < kNx) s[i] = 1.0;
    }
    if (!call(CVodeReInit(mem, 0.0, y_.get()), "CVodeReInit")) return false;
    if (!call(CVodeSensReInit(mem, sens_method(), yS_.get()), "CVodeSensReInit")) return false;
    sens_active_ = true;
    if (!integrate()) return false;
    double tret = 0.0;
    if (!call(CVodeGetSens(mem, &tret, yS_.get()), "CVodeGetSens")) return false;
    for (int i = 0; i < ns_; ++i) {
      const double* s = sun::data(yS_[i]);
      for (int r = 0; r < kNa; ++r) {
        if (!std::isfinite(s[r])) {
          message_ = "non-finite sensitivity";
          return false;
        }
        jac(r, i) = s[r];
      }
    }
    const double* y = sun::data(y_);
    if (x_next) std::memcpy(x_next, y, sizeof(double) * kNx);
    if (cost) *cost = y[kNx];
    return true;
  }

  bool running_cost_gauss_newton(int j, const double* x, const double* u, const double* p_free,
                                 Eigen::Ref<Eigen::MatrixXd> H) override {
    if (!ok_ || j < 0 || j >= setup_.intervals) return false;
    return qtraj::running_cost_gauss_newton<Ad>(model_, setup_, j, x, u, p_free, H);
  }

 private:
  static constexpr int sens_method() { return CV_STAGGERED; }

  bool call(int flag, const char* what) {
    if (flag >= 0) return true;
    // Keep the more specific text of CVODES' error handler when it reported one.
    if (handler_message_.empty()) {
      message_ = std::string(what) + " failed: " + CVodeGetReturnFlagName(flag);
    } else {
      message_ = std::string(what) + " failed: " + handler_message_;
    }
    return false;
  }

  bool validate_setup() {
    const auto& s = setup_;
    const int nmp = static_cast<int>(s.model_parameters.size());
    np_ = static_cast<int>(s.free_model_index.size());
    ns_ = kNx + kNu + np_;
    auto fail = [this](const std::string& m) {
      message_ = "CvodesIntegrator: " + m;
      return false;
    };
    if (s.intervals < 1) return fail("intervals must be >= 1");
    if (nmp != static_cast<int>(model_.parameters().size()))
      return fail("model_parameters has " + std::to_string(nmp) + " entries, the model " +
                  std::to_string(model_.parameters().size()));
    if (nmp > kMaxModelParameters) return fail("too many model parameters");
    if (np_ > kMaxFree) return fail("too many free parameters (at most " + std::to_string(kMaxFree) + ")");
    if (!s.model_parameters.allFinite()) return fail("non-finite model parameter");
    bool free_horizon = false;
    for (int k : s.free_model_index) {
      if (k < FreeParameter::kCostOnly || k >= nmp) return fail("free parameter index out of range");
      if (k == FreeParameter::kHorizon) free_horizon = true;
    }
    if (!free_horizon && !(std::isfinite(s.horizon) && s.horizon > 0.0))
      return fail("horizon must be finite and > 0");
    const auto& c = s.cost;
    if (c.state_weights.size() != 0 &&
        (c.state_weights.size() != kNx || c.state_reference.size() != kNx))
      return fail("state_weights and state_reference must have nx entries");
    if (c.control_weights.size() != 0 && c.control_weights.size() != kNu)
      return fail("control_weights must have nu entries");
    if (!c.state_weights.allFinite() || !c.control_weights.allFinite() ||
        !c.state_reference.allFinite())
      return fail("non-finite running cost weight or reference");
    for (const auto& w : c.time_windows) {
      if (w.free_index < -1 || w.free_index >= np_) return fail("time window free_index out of range");
      if (w.point < 0) return fail("time window point out of range");
    }
    const auto& o = s.integrator;
    if (!(o.rtol > 0.0 && std::isfinite(o.rtol)) || !(o.atol > 0.0 && std::isfinite(o.atol)))
      return fail("rtol and atol must be finite and > 0");
    if (o.max_steps < 1) return fail("max_steps must be >= 1");
    return true;
  }

  bool create() {
    auto fail = [this](const char* what) {
      if (message_.empty()) message_ = std::string("CvodesIntegrator: ") + what + " failed";
      return false;
    };
    if (!ctx_.ok()) return fail("SUNContext_Create");
    y_ = sun::make_serial_vector(kNa, ctx_);
    if (!y_) return fail("N_VNew_Serial");
    N_VConst(0.0, y_.get());
    // Compiled-in kernels, fused and vector-array operations included (inherited by the clones).
    if (!sun::use_optimized_serial_ops<kNa>(y_.get())) return fail("use_optimized_serial_ops");
    yS_ = sun::VectorArray(ns_, y_.get());
    if (!yS_.ok()) return fail("N_VCloneVectorArray");
    for (int i = 0; i < ns_; ++i) N_VConst(0.0, yS_[i]);
    mem_.reset(CVodeCreate(method_ == CvodesMethod::kAdams ? CV_ADAMS : CV_BDF, ctx_));
    void* mem = mem_.get();
    if (!mem) return fail("CVodeCreate");
    const auto& o = setup_.integrator;
    if (!call(CVodeSetErrHandlerFn(mem, &error_handler, this), "CVodeSetErrHandlerFn")) return false;
    if (!call(CVodeInit(mem, &rhs, 0.0, y_.get()), "CVodeInit")) return false;
    if (!call(CVodeSetUserData(mem, this), "CVodeSetUserData")) return false;
    if (!call(CVodeSStolerances(mem, o.rtol, o.atol), "CVodeSStolerances")) return false;
    if (!call(CVodeSetMaxNumSteps(mem, o.max_steps), "CVodeSetMaxNumSteps")) return false;
    if (method_ == CvodesMethod::kAdams) {
      nls_.reset(SUNNonlinSol_FixedPoint(y_.get(), 0, ctx_));
      if (!nls_) return fail("SUNNonlinSol_FixedPoint");
      if (!call(CVodeSetNonlinearSolver(mem, nls_.get()), "CVodeSetNonlinearSolver")) return false;
    } else {
      A_.reset(SUNDenseMatrix(kNa, kNa, ctx_));
      if (!A_) return fail("SUNDenseMatrix");
      ls_.reset(SUNLinSol_Dense(y_.get(), A_.get(), ctx_));
      if (!ls_) return fail("SUNLinSol_Dense");
      if (!call(CVodeSetLinearSolver(mem, ls_.get(), A_.get()), "CVodeSetLinearSolver")) return false;
      if (!call(CVodeSetJacFn(mem, &jacobian), "CVodeSetJacFn")) return false;
    }
    if (!call(CVodeSensInit(mem, ns_, sens_method(), &sens_rhs, yS_.get()), "CVodeSensInit"))
      return false;
    if (method_ == CvodesMethod::kAdams) {
      const bool sim = sens_method() == CV_SIMULTANEOUS;
      nls_sens_.reset(SUNNonlinSol_FixedPointSens(sim ? ns_ + 1 : ns_, y_.get(), 0, ctx_));
      if (!nls_sens_) return fail("SUNNonlinSol_FixedPointSens");
      if (!call(sim ? CVodeSetNonlinearSolverSensSim(mem, nls_sens_.get())
                    : CVodeSetNonlinearSolverSensStg(mem, nls_sens_.get()),
                "CVodeSetNonlinearSolverSens"))
        return false;
    }
    abstol_sens_.assign(ns_, o.atol);
    if (!call(CVodeSensSStolerances(mem, o.rtol, abstol_sens_.data()), "CVodeSensSStolerances"))
      return false;
    if (!call(CVodeSetSensErrCon(mem, SUNTRUE), "CVodeSetSensErrCon")) return false;
    if (!call(CVodeSensToggleOff(mem), "CVodeSensToggleOff")) return false;
    return true;
  }

  // Binds the interval's data; false on bad input.
  bool prepare(int j, const double* x, const double* u, const double* p_free) {
    handler_message_.clear();
    if (!ok_) {
      if (message_.empty()) message_ = "CvodesIntegrator not initialised";
      return false;
    }
    if (j < 0 || j >= setup_.intervals) {
      message_ = "interval index out of range";
      return false;
    }
    if (!x || !u || (np_ > 0 && !p_free)) {
      message_ = "null input";
      return false;
    }
    double* y = sun::data(y_);
    for (int i = 0; i < kNx; ++i) y[i] = x[i];
    y[kNx] = 0.0;
    for (int k = 0; k < kNu; ++k) u_[k] = u[k];
    for (int k = 0; k < np_; ++k) pf_[k] = p_free[k];
    bool finite = true;
    for (int i = 0; i < kNx; ++i) finite = finite && std::isfinite(x[i]);
    for (int k = 0; k < kNu; ++k) finite = finite && std::isfinite(u[k]);
    for (int k = 0; k < np_; ++k) finite = finite && std::isfinite(p_free[k]);
    if (!finite) {
      message_ = "non-finite state, control or free parameter";
      return false;
    }
    double T = 0.0;
    bind_parameters(setup_, pf_.data(), T, pm_.data());
    h_ = T / setup_.intervals;
    j_ = j;
    return true;
  }

  bool integrate() {
    void* mem = mem_.get();
    if (!call(CVodeSetStopTime(mem, 1.0), "CVodeSetStopTime")) return false;
    double tret = 0.0;
    const int flag = CVode(mem, 1.0, y_.get(), &tret, CV_NORMAL);
    if (!call(flag, "CVode")) return false;
    if (tret != 1.0) {
      message_ = "CVode stopped before the end of the interval";
      return false;
    }
    const double* y = sun::data(y_);
    for (int i = 0; i < kNa; ++i) {
      if (!std::isfinite(y[i])) {
        message_ = "non-finite end state";
        return false;
      }
    }
    return true;
  }

  int eval_rhs(double tau, const double* z, double* g) const {
    const double t = (j_ + tau) * h_;
    model_.dynamics(z, u_.data(), pm_.data(), t, g);
    g[kNx] = running_cost(model_, setup_, z, u_.data(), pm_.data(), pf_.data(), t);
    for (int i = 0; i < kNa; ++i) {
      g[i] *= h_;
      if (!std::isfinite(g[i])) return 1;  // recoverable: CVODES retries with a smaller step
    }
    return 0;
  }

  // The Newton matrix dg/dz (kNa x kNa, column c zero) by forward AD with nx unit directions.
  int eval_state_jacobian(double tau, const double* z, SUNMatrix J) const {
    std::array<Ad, kNx> x;
    std::array<Ad, kNu> u;
    std::array<Ad, kMaxFree> pf;
    std::array<Ad, kMaxModelParameters> pm;
    std::array<Ad, kNa> g;
    for (int k = 0; k < kNx; ++k) x[k] = Ad(z[k], kNx, k);
    for (int k = 0; k < kNu; ++k) u[k] = Ad(u_[k]);
    for (int k = 0; k < np_; ++k) pf[k] = Ad(pf_[k]);
    Ad T;
    bind_parameters(setup_, pf.data(), T, pm.data());
    const Ad h = T / static_cast<double>(setup_.intervals);
    const Ad t = (j_ + tau) * h;
    model_.dynamics(x.data(), u.data(), pm.data(), t, g.data());
    g[kNx] = running_cost(model_, setup_, x.data(), u.data(), pm.data(), pf.data(), t);
    for (int m = 0; m < kNa; ++m) {
      const Ad gm = h * g[m];
      const auto& d = gm.derivatives();
      for (int k = 0; k < kNa; ++k) {
        const double v = (k < kNx && d.size() == kNx) ? d[k] : 0.0;
        if (!std::isfinite(v)) return 1;
        SM_ELEMENT_D(J, m, k) = v;
      }
    }
    return 0;
  }

  static int rhs(double tau, N_Vector y, N_Vector ydot, void* user_data) {
    const auto* self = static_cast<const CvodesIntegrator*>(user_data);
    return self->eval_rhs(tau, sun::data(y), sun::data(ydot));
  }

  // s_i' = dg/dx s_i + dg/dq_i for all i from one forward-AD evaluation of g: the state is seeded
  // with the current sensitivities (x_k carries s_i[k] in direction i), u and p_free with unit
  // directions nx.., nx+nu.., so direction i of the output is exactly s_i'.
  int eval_sens_rhs(double tau, const double* z, N_Vector* yS, N_Vector* ySdot) const {
    const int nd = ns_;
    std::array<Ad, kNx> x;
    std::array<Ad, kNu> u;
    std::array<Ad, kMaxFree> pf;
    std::array<Ad, kMaxModelParameters> pm;
    std::array<Ad, kNa> g;
    for (int k = 0; k < kNx; ++k) {
      x[k].value() = z[k];
      x[k].derivatives().resize(nd);
    }
    for (int i = 0; i < nd; ++i) {
      const double* s = sun::data(yS[i]);
      for (int k = 0; k < kNx; ++k) x[k].derivatives().coeffRef(i) = s[k];
    }
    for (int k = 0; k < kNu; ++k) u[k] = Ad(u_[k], nd, kNx + k);
    for (int k = 0; k < np_; ++k) pf[k] = Ad(pf_[k], nd, kNx + kNu + k);
    Ad T;
    bind_parameters(setup_, pf.data(), T, pm.data());
    const Ad h = T / static_cast<double>(setup_.intervals);
    const Ad t = (j_ + tau) * h;
    model_.dynamics(x.data(), u.data(), pm.data(), t, g.data());
    g[kNx] = running_cost(model_, setup_, x.data(), u.data(), pm.data(), pf.data(), t);
    for (int m = 0; m < kNa; ++m) {
      const Ad gm = h * g[m];
      const auto& d = gm.derivatives();
      if (d.size() == nd) {
        for (int i = 0; i < nd; ++i) {
          if (!std::isfinite(d[i])) return 1;
          sun::data(ySdot[i])[m] = d[i];
        }
      } else {
        for (int i = 0; i < nd; ++i) sun::data(ySdot[i])[m] = 0.0;
      }
    }
    return 0;
  }

  static int sens_rhs(int /*ns*/, double tau, N_Vector y, N_Vector /*ydot*/, N_Vector* yS,
                      N_Vector* ySdot, void* user_data, N_Vector /*tmp1*/, N_Vector /*tmp2*/) {
    const auto* self = static_cast<const CvodesIntegrator*>(user_data);
    return self->eval_sens_rhs(tau, sun::data(y), yS, ySdot);
  }

  static int jacobian(double tau, N_Vector y, N_Vector /*fy*/, SUNMatrix J, void* user_data,
                      N_Vector /*tmp1*/, N_Vector /*tmp2*/, N_Vector /*tmp3*/) {
    const auto* self = static_cast<const CvodesIntegrator*>(user_data);
    return self->eval_state_jacobian(tau, sun::data(y), J);
  }

  static void error_handler(int error_code, const char* /*module*/, const char* function,
                            char* msg, void* user_data) {
    if (error_code >= 0) return;  // warnings (e.g. t + h = t) are not failures
    auto* self = static_cast<CvodesIntegrator*>(user_data);
    self->handler_message_ = std::string(function ? function : "CVODES") + ": " + (msg ? msg : "");
  }

  const Model model_;
  const IntervalSetup setup_;
  const CvodesMethod method_;
  bool ok_ = false;
  std::string message_;
  std::string handler_message_;
  int np_ = 0;
  int ns_ = 0;

  // Data of the current interval.
  int j_ = 0;
  double h_ = 0.0;
  std::array<double, kNu> u_{};
  std::array<double, kMaxFree> pf_{};
  std::array<double, kMaxModelParameters> pm_{};
  bool sens_active_ = false;

  // SUNDIALS objects; the context first so that it is destroyed last.
  sun::Context ctx_;
  sun::Vector y_;
  sun::VectorArray yS_;
  std::vector<double> abstol_sens_;
  sun::Matrix A_;
  sun::LinearSolver ls_;
  sun::NonlinearSolver nls_;
  sun::NonlinearSolver nls_sens_;
  sun::CvodeMemory mem_;
};

}  // namespace qtraj
