#pragma once
// ShootingIntegrator: the map of one shooting interval, behind which the transcription sees no
// model and no integration scheme (acados' sim_solver in spirit).
//
// Interval j maps z = [x_j (nx), u_j (nu), p_free (np)] to
//   F(z) = x(t_j+1; x_j, u_j, p)            (nx)   end state of the interval
//   l(z) = int_{t_j}^{t_j+1} L(x, u, t) dt   (1)    running cost, integrated with the state
// with t_j = j T / J; T is a free parameter or the fixed horizon.
//
// Implementations: Rk4Integrator (fixed-step, derivatives by forward AD of the discrete scheme,
// exact Hessian available) and CvodesIntegrator (adaptive, error-controlled, derivatives by
// CVODES forward sensitivities). Both are templated on the model and made by make_integrator().
// An integrator owns all its scratch memory; one per worker, never shared between threads.
#include <array>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "solver/autodiff.hpp"
#include "solver/ocp_problem.hpp"

namespace qtraj {

class ShootingIntegrator {
 public:
  virtual ~ShootingIntegrator() = default;
  virtual int nx() const = 0;
  virtual int nu() const = 0;
  virtual int np() const = 0;  // number of free parameters
  int nz() const { return nx() + nu() + np(); }

  // Values. Returns false if the integration failed (the caller reports it to the NLP solver).
  virtual bool evaluate(int j, const double* x, const double* u, const double* p_free,
                        double* x_next, double* cost) = 0;
  // Values and first derivatives: jac is (nx + 1) x nz, rows 0..nx-1 = dF/dz, row nx = dl/dz.
  virtual bool evaluate_jacobian(int j, const double* x, const double* u, const double* p_free,
                                 double* x_next, double* cost, Eigen::Ref<Eigen::MatrixXd> jac) = 0;
  // Second derivatives: H = sum_i lambda_i d2F_i/dz2 + sigma d2l/dz2, nz x nz, symmetric.
  virtual bool supports_hessian() const { return false; }
  virtual bool evaluate_hessian(int /*j*/, const double* /*x*/, const double* /*u*/,
                                const double* /*p_free*/, const double* /*lambda*/,
                                double /*sigma*/, Eigen::Ref<Eigen::MatrixXd> /*H*/) {
    return false;
  }
  // Gauss-Newton Hessian of the running cost on interval j (see running_cost_gauss_newton below):
  // H (nz x nz, [x, u, p] order, positive semi-definite) = 2 h J_r^T J_r, the running cost written
  // as a sum of squared residuals r. False when the integrator does not provide it.
  virtual bool running_cost_gauss_newton(int /*j*/, const double* /*x*/, const double* /*u*/,
                                         const double* /*p_free*/, Eigen::Ref<Eigen::MatrixXd> /*H*/) {
    return false;
  }
  virtual std::string name() const = 0;
};

// Everything an interval needs from the problem besides the model: grid, parameters, running cost.
struct IntervalSetup {
  int intervals = 20;
  double horizon = 8.0;                 // used when T is not free
  Eigen::VectorXd model_parameters;     // full vector; free entries overwritten from p_free
  std::vector<int> free_model_index;    // per free parameter: model parameter index, or kHorizon / kCostOnly
  CostTerms cost;                       // running terms only are used here
  IntegratorOptions integrator;
  int hessian_substeps = 0;             // SolverOptions::hessian_substeps (0: the integrator's)

  static IntervalSetup from_problem(const OcpProblem& ocp) {
    IntervalSetup s;
    s.intervals = ocp.intervals;
    s.horizon = ocp.horizon;
    s.model_parameters = ocp.model_parameters;
    for (const auto& f : ocp.free_parameters) s.free_model_index.push_back(f.model_index);
    s.cost = ocp.cost;
    s.integrator = ocp.integrator;
    s.hessian_substeps = ocp.solver.hessian_substeps;
    return s;
  }
};

// Substitutes the free parameters into the model parameter vector and the horizon, in any scalar.
template <class S>
void bind_parameters(const IntervalSetup& s, const S* p_free, S& T, S* p_model) {
  const int n = static_cast<int>(s.model_parameters.size());
  for (int i = 0; i < n; ++i) p_model[i] = S(s.model_parameters[i]);
  T = S(s.horizon);
  for (size_t k = 0; k < s.free_model_index.size(); ++k) {
    if (s.free_model_index[k] == FreeParameter::kHorizon) T = p_free[k];
    else if (s.free_model_index[k] >= 0) p_model[s.free_model_index[k]] = p_free[k];
  }
}

// The reference r(t) and its rate of a point-tracking cost (see PointTrackingCost), in any scalar.
template <class S>
void tracking_reference(const PointTrackingCost& c, const S& t, S* r, S* r_dot) {
  using std::cos;
  using std::sin;
  const S zero = 0.0 * t;
  if (c.path == PointTrackingCost::Path::kCircle) {
    const double t0 = c.active_from > -kInf ? c.active_from : 0.0;
    const S phi = c.phase + c.rate * (t - t0);
    const S cp = cos(phi), sp = sin(phi);
    for (int a = 0; a < 3; ++a) {
      r[a] = c.center[a] + c.radius * (cp * c.e1[a] + sp * c.e2[a]);
      r_dot[a] = (c.radius * c.rate) * (cp * c.e2[a] - sp * c.e1[a]);
    }
    return;
  }
  const int n = static_cast<int>(c.times.size());
  const double tv = value_of(t);
  if (n == 1 || tv <= c.times.front() || tv >= c.times.back()) {
    const Eigen::Vector3d& p = tv >= c.times.back() ? c.points.back() : c.points.front();
    for (int a = 0; a < 3; ++a) {
      r[a] = zero + p[a];
      r_dot[a] = zero;
    }
    return;
  }
  int k = 0;
  while (k + 2 < n && tv >= c.times[k + 1]) ++k;
  const double dt = c.times[k + 1] - c.times[k];
  const S w = (t - c.times[k]) / dt;
  for (int a = 0; a < 3; ++a) {
    const double d = c.points[k + 1][a] - c.points[k][a];
    r[a] = c.points[k][a] + w * d;
    r_dot[a] = zero + d / dt;
  }
}

// Running cost L(x, u, t) in any scalar (see CostTerms). Time windows and point tracking need the
// model's point kinematics: template <class S> void point_kinematics(int i, const S* x,
// const S* p, S* pos, S* vel) const.
template <class Model, class S>
S running_cost(const Model& model, const IntervalSetup& s, const S* x, const S* u, const S* p,
               const S* p_free, const S& t) {
  S L = S(0.0 * t);
  const auto& c = s.cost;
  for (int i = 0; i < static_cast<int>(c.state_weights.size()); ++i) {
    if (c.state_weights[i] == 0.0) continue;
    const S e = x[i] - c.state_reference[i];
    L += c.state_weights[i] * e * e;
  }
  const bool control_ref = c.control_reference.size() == c.control_weights.size();
  for (int k = 0; k < static_cast<int>(c.control_weights.size()); ++k) {
    if (c.control_weights[k] == 0.0) continue;
    const S e = control_ref ? S(u[k] - c.control_reference[k]) : u[k];
    L += c.control_weights[k] * e * e;
  }
  if constexpr (Model::kHasPointKinematics) {
    using std::exp;
    for (const auto& w : c.time_windows) {
      S pos[3], vel[3];
      model.point_kinematics(w.point, x, p, pos, vel);
      const S tc = w.free_index >= 0 ? p_free[w.free_index] : S(w.center_time + 0.0 * t);
      const S dt = t - tc;
      const S g = (w.rho / 2.5066282746310002) * exp(-0.5 * w.rho * w.rho * dt * dt);
      S q = S(0.0 * t);
      for (int a = 0; a < 3; ++a) {
        const S e = pos[a] - w.target[a];
        q += w.position_weights[a] * e * e + w.velocity_weights[a] * vel[a] * vel[a];
      }
      L += g * q;
    }
    for (const auto& k : c.point_tracking) {
      const double tv = value_of(t);
      if (tv < k.active_from || tv > k.active_to) continue;
      S pos[3], vel[3], r[3], r_dot[3];
      model.point_kinematics(k.point, x, p, pos, vel);
      tracking_reference(k, t, r, r_dot);
      for (int a = 0; a < 3; ++a) {
        const S e = pos[a] - r[a];
        const S ev = vel[a] - r_dot[a];
        L += k.position_weights[a] * e * e + k.velocity_weights[a] * ev * ev;
      }
    }
  } else {
    (void)model;
    (void)p;
    (void)p_free;
  }
  return L;
}

// The running cost as a sum of squares, L(x, u, t) = sum_i r_i^2 term by term (see CostTerms):
//   state weights     sqrt(w_i) (x_i - ref_i)
//   control weights   sqrt(c_k) (u_k - ref_k)
//   time window       sqrt(g(t - t_c)) sqrt(W_a) (pos_a - target_a),  sqrt(g) sqrt(V_a) vel_a
//                     with sqrt(g) = sqrt(rho / sqrt(2 pi)) exp(-rho^2 (t - t_c)^2 / 4)
//   point tracking    sqrt(W_a) (pos_a - r_a(t)),  sqrt(V_a) (vel_a - r_dot_a(t))  while active
// visit(r) is called once per residual whose weight is not zero.
template <class Model, class S, class Visit>
void running_cost_residuals(const Model& model, const IntervalSetup& s, const S* x, const S* u,
                            const S* p, const S* p_free, const S& t, Visit&& visit) {
  using std::sqrt;
  const auto& c = s.cost;
  for (int i = 0; i < static_cast<int>(c.state_weights.size()); ++i) {
    if (c.state_weights[i] == 0.0) continue;
    visit(S(sqrt(c.state_weights[i]) * (x[i] - c.state_reference[i])));
  }
  const bool control_ref = c.control_reference.size() == c.control_weights.size();
  for (int k = 0; k < static_cast<int>(c.control_weights.size()); ++k) {
    if (c.control_weights[k] == 0.0) continue;
    const S e = control_ref ? S(u[k] - c.control_reference[k]) : u[k];
    visit(S(sqrt(c.control_weights[k]) * e));
  }
  if constexpr (Model::kHasPointKinematics) {
    using std::exp;
    for (const auto& w : c.time_windows) {
      S pos[3], vel[3];
      model.point_kinematics(w.point, x, p, pos, vel);
      const S tc = w.free_index >= 0 ? p_free[w.free_index] : S(w.center_time + 0.0 * t);
      const S dt = t - tc;
      const S sg = sqrt(w.rho / 2.5066282746310002) * exp(-0.25 * w.rho * w.rho * dt * dt);
      for (int a = 0; a < 3; ++a) {
        if (w.position_weights[a] != 0.0)
          visit(S(sqrt(w.position_weights[a]) * sg * (pos[a] - w.target[a])));
        if (w.velocity_weights[a] != 0.0) visit(S(sqrt(w.velocity_weights[a]) * sg * vel[a]));
      }
    }
    for (const auto& k : c.point_tracking) {
      const double tv = value_of(t);
      if (tv < k.active_from || tv > k.active_to) continue;
      S pos[3], vel[3], r[3], r_dot[3];
      model.point_kinematics(k.point, x, p, pos, vel);
      tracking_reference(k, t, r, r_dot);
      for (int a = 0; a < 3; ++a) {
        if (k.position_weights[a] != 0.0) visit(S(sqrt(k.position_weights[a]) * (pos[a] - r[a])));
        if (k.velocity_weights[a] != 0.0)
          visit(S(sqrt(k.velocity_weights[a]) * (vel[a] - r_dot[a])));
      }
    }
  } else {
    (void)model;
    (void)p;
    (void)p_free;
  }
}

// Gauss-Newton Hessian of interval j's running cost l(z) = int_{t_j}^{t_j+1} L dt, z = [x, u, p],
// by the rectangle rule at node j:  H = 2 h J_r^T J_r,  J_r = dr/dz at (x_j, u_j, p_free, t_j),
// h = T / J, r the residuals of running_cost_residuals. The free parameters enter J_r through
// the model parameters, the time windows' centre times and (T free) the node time t_j = j T / J;
// h itself is held constant. AdS: an Eigen::AutoDiffScalar with room for nz directions
// (fixed-size when nz is known at compile time, then nothing is allocated).
template <class AdS, class Model>
bool running_cost_gauss_newton(const Model& model, const IntervalSetup& s, int j, const double* x,
                               const double* u, const double* p_free,
                               Eigen::Ref<Eigen::MatrixXd> H) {
  constexpr int kMax = 48;  // model and free parameters
  using Der = typename AdS::DerType;
  // With fixed-size AD the number of directions is a compile-time constant (so are the seeding
  // loops' bounds).
  constexpr int kFixed = Der::RowsAtCompileTime;
  const int nz = kFixed > 0 ? kFixed : Model::nx + Model::nu + static_cast<int>(s.free_model_index.size());
  const int np = nz - Model::nx - Model::nu;
  if (np != static_cast<int>(s.free_model_index.size()) || np > kMax || np < 0 ||
      static_cast<int>(s.model_parameters.size()) > kMax || H.rows() != nz || H.cols() != nz)
    return false;
  std::array<AdS, Model::nx> xa;
  std::array<AdS, Model::nu> ua;
  constexpr int kFree = kFixed > 0 ? (kFixed - Model::nx - Model::nu > 0 ? kFixed - Model::nx - Model::nu : 1) : kMax;
  std::array<AdS, kFree> pa;
  std::array<AdS, kMax> pm;
  pa.fill(AdS(0.0));
  for (int i = 0; i < Model::nx; ++i) xa[i] = AdS(x[i], nz, i);
  for (int i = 0; i < Model::nu; ++i) ua[i] = AdS(u[i], nz, Model::nx + i);
  for (int i = 0; i < np; ++i) pa[i] = AdS(p_free[i], nz, Model::nx + Model::nu + i);
  AdS T;
  bind_parameters(s, pa.data(), T, pm.data());
  const AdS h = T / static_cast<double>(s.intervals);
  const AdS t = h * static_cast<double>(j);
  H.setZero();
  running_cost_residuals(model, s, xa.data(), ua.data(), pm.data(), pa.data(), t,
                         [&](const AdS& r) {
                           const Der& d = r.derivatives();
                           if (d.size() == nz) H.noalias() += d * d.transpose();
                         });
  H *= 2.0 * h.value();
  return H.allFinite();
}

}  // namespace qtraj
