#include "solver/solve.hpp"

#include <IpIpoptApplication.hpp>

#include <cmath>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "solver/model_registry.hpp"
#include "solver/node_constraints.hpp"
#include "solver/shooting_nlp.hpp"
#include "solver/sqp_solver.hpp"
#include "solver/trajectory_check.hpp"

namespace qtraj {
namespace {

using Clock = std::chrono::steady_clock;

std::string check_problem(const OcpProblem& ocp, const ModelInfo& model) {
  std::ostringstream err;
  const int nx = model.nx, nu = model.nu, J = ocp.intervals;
  auto vec = [&](const Eigen::VectorXd& v, int n, const char* name) {
    if (v.size() != n) err << name << " has " << v.size() << " entries, expected " << n << "; ";
  };
  if (J < 1) err << "intervals must be >= 1; ";
  vec(ocp.model_parameters, static_cast<int>(model.parameters.size()), "model_parameters");
  vec(ocp.initial_lower, nx, "initial_lower");
  vec(ocp.initial_upper, nx, "initial_upper");
  vec(ocp.terminal_lower, nx, "terminal_lower");
  vec(ocp.terminal_upper, nx, "terminal_upper");
  vec(ocp.state_lower, nx, "state_lower");
  vec(ocp.state_upper, nx, "state_upper");
  vec(ocp.control_lower, nu, "control_lower");
  vec(ocp.control_upper, nu, "control_upper");
  if (ocp.guess.x.rows() != J + 1 || ocp.guess.x.cols() != nx) err << "guess.x must be (J+1) x nx; ";
  if (ocp.guess.u.rows() != J || ocp.guess.u.cols() != nu) err << "guess.u must be J x nu; ";
  if (ocp.guess.free_parameters.size() != static_cast<int>(ocp.free_parameters.size()))
    err << "guess.free_parameters has the wrong size; ";
  const auto& c = ocp.cost;
  if (c.state_weights.size() != 0 && (c.state_weights.size() != nx || c.state_reference.size() != nx))
    err << "cost.state weights/reference must have nx entries; ";
  if (c.terminal_weights.size() != 0 &&
      (c.terminal_weights.size() != nx || c.terminal_reference.size() != nx))
    err << "cost.terminal weights/reference must have nx entries; ";
  if (c.control_weights.size() != 0 && c.control_weights.size() != nu)
    err << "cost.control weights must have nu entries; ";
  if (c.control_sum_weights.size() != 0 && c.control_sum_weights.size() != nu)
    err << "cost.control_sum weights must have nu entries; ";
  if (c.time_weight != 0.0 && ocp.free_horizon_index() < 0) err << "a time cost needs a free T; ";
  if (ocp.free_horizon_index() < 0 && !(ocp.horizon > 0.0)) err << "horizon must be > 0; ";
  if (ocp.solver.coarse_intervals != 0 &&
      (ocp.solver.coarse_intervals < 1 || ocp.solver.coarse_intervals >= J || J % ocp.solver.coarse_intervals != 0))
    err << "solver.coarse_intervals must be a divisor of intervals below it (or 0); ";
  if (ocp.solver.coarse_intervals != 0 && !(ocp.solver.switch_to_exact_tol > 0.0))
    err << "solver.coarse_intervals needs switch_to_exact_tol (the coarse grid is the L-BFGS phase's); ";
  if (ocp.integrator.type == IntegratorType::kRk4 && ocp.integrator.substeps < 1)
    err << "integrator.substeps must be >= 1; ";
  if (ocp.solver.hessian_substeps < 0 ||
      (ocp.solver.hessian_substeps > 0 && ocp.integrator.type != IntegratorType::kRk4))
    err << "solver.hessian_substeps must be >= 0, and > 0 with the rk4 integrator only; ";
  // (Other methods and Hessians ignore it, as a retry by Ipopt must: the task format refuses the
  // combination in a task.)
  if (!(ocp.solver.switch_to_exact_violation >= 0.0) || !std::isfinite(ocp.solver.switch_to_exact_violation))
    err << "solver.switch_to_exact_violation must be finite and >= 0; ";
  if (ocp.solver.hessian == HessianApproximation::kExact &&
      ocp.integrator.type != IntegratorType::kRk4)
    err << "the exact Hessian needs the rk4 integrator (CVODES gives first-order sensitivities "
           "only): use hessian limited-memory; ";
  for (size_t k = 0; k < ocp.free_parameters.size(); ++k) {
    const auto& f = ocp.free_parameters[k];
    if (f.model_index >= static_cast<int>(model.parameters.size()) ||
        f.model_index < FreeParameter::kCostOnly)
      err << "free parameter " << f.name << " has no valid index; ";
    if (f.model_index == FreeParameter::kHorizon && !(f.lower > 0.0))
      err << "the lower bound of a free T must be > 0; ";
  }
  for (int i = 0; i < nx && ocp.initial_lower.size() == nx && ocp.state_lower.size() == nx; ++i) {
    if (std::max(ocp.initial_lower[i], ocp.state_lower[i]) >
        std::min(ocp.initial_upper[i], ocp.state_upper[i]))
      err << "initial state " << model.state_names[i] << " is outside its bounds; ";
    if (ocp.terminal_lower.size() == nx &&
        std::max(ocp.terminal_lower[i], ocp.state_lower[i]) >
            std::min(ocp.terminal_upper[i], ocp.state_upper[i]))
      err << "terminal state " << model.state_names[i] << " is outside its bounds; ";
  }
  const int npoints = static_cast<int>(model.point_names.size());
  bool free_model_parameter = false;
  for (const auto& f : ocp.free_parameters) free_model_parameter |= f.model_index >= 0;
  for (size_t k = 0; k < ocp.obstacles.size(); ++k)
    if (ocp.obstacles[k].point >= npoints)
      err << "obstacle " << k << " acts on point " << ocp.obstacles[k].point << ", not a point of the model; ";
  if (free_model_parameter)
    for (const auto& o : ocp.obstacles)
      if (o.point >= 0) {
        err << "obstacles on model points take no free model parameter (only T and cost parameters); ";
        break;
      }
  for (size_t k = 0; k < ocp.obstacles.size(); ++k) {
    const auto& o = ocp.obstacles[k];
    if (o.moving() && ocp.free_horizon_index() >= 0)
      err << "obstacle " << k << " moves: moving obstacles need a fixed horizon (T not free); ";
    if (o.path_times.size() != o.path_centers.size())
      err << "obstacle " << k << ": one path centre per path time; ";
    for (size_t i = 1; i < o.path_times.size(); ++i)
      if (!(o.path_times[i] > o.path_times[i - 1])) {
        err << "obstacle " << k << ": path times must increase; ";
        break;
      }
    if (!o.center.allFinite() || !o.A.allFinite() || !o.velocity.allFinite() || !(o.min_semi_axis() > 0.0))
      err << "obstacle " << k << ": centre, velocity and a positive definite A must be finite; ";
  }
  if (ocp.obstacle_margins.size() != 0 &&
      (ocp.obstacle_margins.rows() != J + 1 || ocp.obstacle_margins.cols() != static_cast<int>(ocp.obstacles.size()) ||
       !ocp.obstacle_margins.allFinite()))
    err << "obstacle_margins must be (J+1) x obstacles and finite; ";
  const auto& ps = ocp.path_safety;
  if (!(ps.rate > 0.0 && ps.rate <= 1e5) || !(ps.accuracy > 0.0) || !(ps.tolerance >= 0.0) ||
      !(ps.clearance >= 0.0) || ps.max_rounds < 0 || ps.max_substeps < 1)
    err << "path_safety: rate in (0, 1e5] Hz, accuracy > 0, tolerance and clearance >= 0, rounds >= 0; ";
  if (static_cast<int>(ocp.integrator.interval_substeps.size()) != 0 &&
      static_cast<int>(ocp.integrator.interval_substeps.size()) != J)
    err << "integrator.interval_substeps must have J entries; ";
  for (const auto& t : ocp.terminal_points) {
    if (t.point < 0 || t.point >= npoints) err << "terminal point index " << t.point << " is not a point of the model; ";
    if (!t.target.allFinite()) err << "a terminal point target must be finite; ";
  }
  if (!ocp.terminal_points.empty() && free_model_parameter)
    err << "terminal point constraints take no free model parameter (only T and cost parameters); ";
  if (!ocp.terminal_points.empty() && ocp.terminal_lower.size() == nx) {
    int fixed = 0;
    for (int i = 0; i < nx; ++i) fixed += ocp.terminal_lower[i] == ocp.terminal_upper[i];
    if (fixed > nx - 3) err << "terminal point constraints need at least 3 free terminal states; ";
  }
  for (const auto& c : ocp.parameter_constraints) {
    if (c.coefficients.size() != static_cast<int>(ocp.free_parameters.size()) || !c.coefficients.allFinite())
      err << "a parameter constraint needs one finite coefficient per free parameter; ";
    if (!(c.lower <= c.upper) || (c.lower == -kInf && c.upper == kInf))
      err << "a parameter constraint needs lower <= upper and at least one finite bound; ";
  }
  bool finite = ocp.guess.x.allFinite() && ocp.guess.u.allFinite() &&
                ocp.guess.free_parameters.allFinite() && ocp.model_parameters.allFinite();
  if (!finite) err << "the guess and model parameters must be finite; ";
  return err.str();
}

SolveStatus map_status(Ipopt::ApplicationReturnStatus app, const ShootingNlp& nlp) {
  switch (nlp.stop_reason()) {
    case ShootingNlp::StopReason::kCanceled: return SolveStatus::kCanceled;
    case ShootingNlp::StopReason::kTimeLimit: return SolveStatus::kTimeLimit;
    case ShootingNlp::StopReason::kNone: break;
  }
  switch (app) {
    case Ipopt::Solve_Succeeded: return SolveStatus::kOk;
    case Ipopt::Solved_To_Acceptable_Level: return SolveStatus::kAcceptable;
    case Ipopt::Infeasible_Problem_Detected: return SolveStatus::kInfeasible;
    case Ipopt::Maximum_Iterations_Exceeded: return SolveStatus::kMaxIterations;
    case Ipopt::Maximum_CpuTime_Exceeded: return SolveStatus::kTimeLimit;
    case Ipopt::User_Requested_Stop: return SolveStatus::kCanceled;
    case Ipopt::Invalid_Problem_Definition:
    case Ipopt::Invalid_Option:
      return SolveStatus::kInvalidRequest;
    case Ipopt::Invalid_Number_Detected: return SolveStatus::kSolverFailure;  // NaN from the model or an integration
    case Ipopt::Internal_Error:
    case Ipopt::Insufficient_Memory:
    case Ipopt::Unrecoverable_Exception:
    case Ipopt::NonIpopt_Exception_Thrown: return SolveStatus::kInternalError;
    default: return SolveStatus::kSolverFailure;
  }
}

void set_options(Ipopt::IpoptApplication& app, const SolverOptions& o, bool warm) {
  auto& opt = *app.Options();
  opt.SetStringValue("sb", "yes");
  opt.SetIntegerValue("print_level", o.print_level);
  opt.SetStringValue("linear_solver", "mumps");
  // Bounds are physical limits (rotor speeds, joint limits): never relax them, so that the
  // returned iterate satisfies them without the projection that would break continuity.
  opt.SetNumericValue("bound_relax_factor", 0.0);
  opt.SetNumericValue("tol", o.tol);
  opt.SetNumericValue("constr_viol_tol", o.constr_viol_tol);
  opt.SetNumericValue("acceptable_tol", o.acceptable_tol);
  opt.SetNumericValue("compl_inf_tol", o.compl_inf_tol > 0.0 ? o.compl_inf_tol : 1e-4);
  opt.SetNumericValue("dual_inf_tol", o.dual_inf_tol > 0.0 ? o.dual_inf_tol : 1.0);
  opt.SetIntegerValue("max_iter", o.max_iter);
  opt.SetStringValue("mu_strategy", o.mu_strategy);
  opt.SetStringValue("hessian_approximation",
                     o.hessian == HessianApproximation::kExact ? "exact" : "limited-memory");
  opt.SetIntegerValue("limited_memory_max_history", o.limited_memory_max_history);
  if (warm) {
    opt.SetStringValue("warm_start_init_point", "yes");
    opt.SetNumericValue("warm_start_bound_push", 1e-9);
    opt.SetNumericValue("warm_start_bound_frac", 1e-9);
    opt.SetNumericValue("warm_start_slack_bound_frac", 1e-9);
    opt.SetNumericValue("warm_start_slack_bound_push", 1e-9);
    opt.SetNumericValue("warm_start_mult_bound_push", 1e-9);
    opt.SetNumericValue("mu_init", 1e-6);
  } else {
    opt.SetStringValue("warm_start_init_point", "no");
  }
}

// True constraint violation at w: continuity, obstacles (without slack) and bounds.
double violation(const OcpProblem& ocp, ShootingIntegrator& integ, const ShootingNlp& nlp,
                 const Eigen::VectorXd& w, double* max_slack) {
  const int nx = integ.nx(), J = ocp.intervals;
  double v = 0.0;
  Eigen::VectorXd xn(nx);
  double c = 0.0;
  for (int j = 0; j < J; ++j) {
    if (!integ.evaluate(j, w.data() + nlp.x_index(j), w.data() + nlp.u_index(j),
                        w.data() + nlp.p_index(), xn.data(), &c))
      return kInf;
    v = std::max(v, (xn - w.segment(nlp.x_index(j + 1), nx)).cwiseAbs().maxCoeff());
  }
  *max_slack = 0.0;
  const Obstacles obstacles(ocp);
  Eigen::VectorXd h(obstacles.size());
  for (int j = 0; j <= J; ++j) {
    if (obstacles.size() > 0) obstacles.evaluate(j, w.data() + nlp.x_index(j), h.data());
    for (int k = 0; k < obstacles.size(); ++k) {
      v = std::max(v, -h[k]);
      *max_slack = std::max(*max_slack, w[nlp.s_index(j, k)]);
    }
    for (int i = 0; i < nx; ++i) {
      const double x = w[nlp.x_index(j) + i];
      double lo = ocp.state_lower[i], hi = ocp.state_upper[i];
      if (j == 0) lo = std::max(lo, ocp.initial_lower[i]), hi = std::min(hi, ocp.initial_upper[i]);
      if (j == J) lo = std::max(lo, ocp.terminal_lower[i]), hi = std::min(hi, ocp.terminal_upper[i]);
      v = std::max({v, lo - x, x - hi});
    }
  }
  for (int j = 0; j < J; ++j)
    for (int i = 0; i < integ.nu(); ++i) {
      const double u = w[nlp.u_index(j) + i];
      v = std::max({v, ocp.control_lower[i] - u, u - ocp.control_upper[i]});
    }
  if (!ocp.terminal_points.empty()) {
    TerminalPoints tp(ocp);
    Eigen::VectorXd c(tp.rows());
    tp.evaluate(w.data() + nlp.x_index(J), c.data());
    v = std::max(v, c.cwiseAbs().maxCoeff());
  }
  double pl1 = 0.0, pinf = 0.0;
  parameter_violation(ocp, w.data() + nlp.p_index(), &pl1, &pinf);
  return std::max(v, pinf);
}

}  // namespace

std::string problem_errors(const OcpProblem& problem) {
  const ModelInfo* model = find_model(problem.model);
  if (model == nullptr) return "unknown model '" + problem.model + "'";
  const std::string problems = check_problem(problem, *model);
  return problems.empty() ? problems : problems.substr(0, problems.size() - 2);
}

static Solution solve_nlp(const OcpProblem& problem, const SolveCallbacks& callbacks, Clock::time_point start) {
  Solution sol;
  const ModelInfo* model = find_model(problem.model);
  const std::string problems = problem_errors(problem);
  if (!problems.empty()) {
    sol.status = SolveStatus::kInvalidRequest;
    sol.message = problems;
    return sol;
  }
  try {
    std::unique_ptr<ShootingIntegrator> integ = make_integrator(problem);
    if (problem.solver.method == NlpMethod::kSqp) {
      SqpSolver sqp(problem, *integ);
      sol = sqp.solve(callbacks, start);
      sol.solve_time_s = std::chrono::duration<double>(Clock::now() - start).count();
      return sol;
    }
    if (problem.solver.hessian == HessianApproximation::kGaussNewton ||
        problem.solver.hessian == HessianApproximation::kBfgs) {
      sol.status = SolveStatus::kInvalidRequest;
      sol.message = "Gauss-Newton and block BFGS are sqp Hessians; Ipopt takes exact or limited-memory";
      return sol;
    }
    Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
    app->RethrowNonIpoptException(false);
    const bool warm = problem.solver.warm_start && problem.guess.lambda.size() > 0;
    set_options(*app, problem.solver, warm);
    // No options file (""): Initialize() would read ./ipopt.opt from the process's working
    // directory and apply whatever it holds, past the task's checked whitelist of options.
    if (app->Initialize(std::string()) != Ipopt::Solve_Succeeded) {
      sol.status = SolveStatus::kInternalError;
      sol.message = "Ipopt failed to initialise";
      return sol;
    }
    const bool relax = problem.relaxation.enabled && !problem.obstacles.empty();
    double penalty = problem.relaxation.penalty;
    const int rounds = relax ? std::max(1, problem.relaxation.max_rounds) : 0;
    Eigen::VectorXd w, lam, zl, zu;
    if (warm) {
      lam = problem.guess.lambda;
      zl = problem.guess.z_lower;
      zu = problem.guess.z_upper;
    }
    int total_iter = 0;
    Ipopt::ApplicationReturnStatus app_status = Ipopt::Internal_Error;
    Ipopt::SmartPtr<ShootingNlp> nlp;
    // Relaxed rounds (penalty grows while slacks remain), then the exact problem.
    for (int round = 0; round <= rounds; ++round) {
      const bool relaxed_round = round < rounds;
      nlp = new ShootingNlp(problem, *integ, relaxed_round, penalty, callbacks, start, round,
                            total_iter);
      if (w.size() == nlp->num_variables()) {
        Eigen::VectorXd ws = w;
        if (!relaxed_round)  // slacks fixed at zero in the exact round
          ws.tail(ws.size() - nlp->p_index() - integ->np()).setZero();
        nlp->set_start(ws, lam, zl, zu);
      } else if (warm) {
        nlp->set_start(nlp->guess_vector(), lam, zl, zu);
      }
      if (round > 0) set_options(*app, problem.solver, false);
      app_status = app->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(nlp)));
      total_iter += nlp->iterations();
      if (nlp->w().size() != nlp->num_variables()) break;  // no iterate came back
      w = nlp->w();
      lam = nlp->lambda();
      zl = nlp->z_lower();
      zu = nlp->z_upper();
      if (nlp->stop_reason() != ShootingNlp::StopReason::kNone) break;
      if (relaxed_round) {
        double max_slack = 0.0;
        for (int s = nlp->p_index() + integ->np(); s < w.size(); ++s) max_slack = std::max(max_slack, w[s]);
        if (max_slack > 1e-9 && round + 1 < rounds) penalty *= problem.relaxation.growth;
      }
    }
    sol.status = map_status(app_status, *nlp);
    sol.iterations = total_iter;
    if (w.size() != nlp->num_variables()) {
      if (sol.status == SolveStatus::kOk) sol.status = SolveStatus::kInternalError;
      sol.message = "the NLP solver returned no iterate";
      sol.solve_time_s = std::chrono::duration<double>(Clock::now() - start).count();
      return sol;
    }
    const int nx = model->nx, nu = model->nu, J = problem.intervals, np = integ->np();
    sol.x.resize(J + 1, nx);
    sol.u.resize(J, nu);
    for (int j = 0; j <= J; ++j) sol.x.row(j) = w.segment(nlp->x_index(j), nx).transpose();
    for (int j = 0; j < J; ++j) sol.u.row(j) = w.segment(nlp->u_index(j), nu).transpose();
    sol.free_parameters = w.segment(nlp->p_index(), np);
    sol.model_parameters = problem.model_parameters;
    sol.horizon = problem.horizon;
    for (int k = 0; k < np; ++k) {
      const int mi = problem.free_parameters[k].model_index;
      if (mi == FreeParameter::kHorizon) sol.horizon = sol.free_parameters[k];
      else if (mi >= 0) sol.model_parameters[mi] = sol.free_parameters[k];
    }
    sol.objective = nlp->objective();
    sol.constraint_violation = violation(problem, *integ, *nlp, w, &sol.max_obstacle_slack);
    sol.lambda = lam;
    sol.z_lower = zl;
    sol.z_upper = zu;
    if (sol.status == SolveStatus::kOk || sol.status == SolveStatus::kAcceptable)
      SqpSolver(problem, *integ).feedback_gains_at(sol);  // one Gauss-Newton QP at the solution
    std::ostringstream msg;
    msg << "Ipopt: " << static_cast<int>(app_status);
    if (nlp->evaluation_failed()) msg << " (an integration failed during the solve)";
    if (relax) msg << "; obstacle relaxation: " << rounds << " relaxed round(s), final exact round";
    if (problem.solver.hessian == HessianApproximation::kExact && problem.solver.hessian_substeps > 0)
      msg << "; exact Hessian of " << problem.solver.hessian_substeps << " RK4 substep(s) per interval";
    sol.message = msg.str();
  } catch (const std::exception& e) {
    sol.status = SolveStatus::kInternalError;
    sol.message = e.what();
  }
  sol.solve_time_s = std::chrono::duration<double>(Clock::now() - start).count();
  return sol;
}

// The path-safety refinement (PathSafetyOptions): raise the node margins of the obstacles whose
// dense margin on an interval falls short of the clearance, refine the integration of the
// intervals whose re-integration defect exceeds the accuracy. Returns whether anything changed.
static bool refine(OcpProblem& work, const PathReport& rep) {
  const PathSafetyOptions& ps = work.path_safety;
  const int J = work.intervals, K = static_cast<int>(work.obstacles.size());
  bool changed = false;
  if (K > 0 && rep.interval_min_h.rows() == J && rep.node_h.rows() == J + 1) {
    if (work.obstacle_margins.rows() != J + 1 || work.obstacle_margins.cols() != K)
      work.obstacle_margins = Eigen::MatrixXd::Zero(J + 1, K);
    for (int k = 0; k < K; ++k) {
      const double r_min = work.obstacles[k].min_semi_axis();
      if (!(r_min > 0.0)) continue;
      // q - 1 at the clearance and at the tolerance: q = (1 + margin / r_min)^2.
      const double target = std::pow(1.0 + ps.clearance / r_min, 2) - 1.0;
      const double unsafe = std::pow(std::max(0.0, 1.0 - ps.tolerance / r_min), 2) - 1.0;
      for (int j = 0; j < J; ++j) {
        if (!(rep.interval_min_h(j, k) < unsafe)) continue;
        const double deficit = target - rep.interval_min_h(j, k);
        // Lift both nodes of the interval beyond where they are now by a little more than the
        // depth found; the bound never rises by more than 5 depths in one round.
        for (int n : {j, j + 1}) {
          double& m = work.obstacle_margins(n, k);
          const double here = std::min(rep.node_h(n, k), m + 4.0 * deficit);
          m = std::max(m, here) + 1.25 * deficit;
        }
        changed = true;
      }
    }
  }
  if (static_cast<int>(rep.interval_defect.size()) == J) {
    auto& integ = work.integrator;
    if (integ.type == IntegratorType::kRk4) {
      if (static_cast<int>(integ.interval_substeps.size()) != J) integ.interval_substeps.assign(J, integ.substeps);
      for (int j = 0; j < J; ++j)
        if (rep.interval_defect[j] > ps.accuracy && integ.interval_substeps[j] < ps.max_substeps) {
          integ.interval_substeps[j] = std::min(ps.max_substeps, 2 * integ.interval_substeps[j]);
          changed = true;
        }
    } else if (rep.max_continuity_defect > ps.accuracy && integ.rtol > 1e-13) {
      integ.rtol /= 10.0;
      integ.atol /= 10.0;
      changed = true;
    }
  }
  return changed;
}

static std::string describe_unsafe(const OcpProblem& p, const PathReport& rep) {
  std::ostringstream m;
  m.precision(3);
  if (!rep.ok) return "the independent check failed: " + rep.message;
  const char* sep = "";
  for (size_t k = 0; k < rep.obstacles.size(); ++k)
    if (rep.obstacles[k].min_margin_dense_m < -p.path_safety.tolerance) {
      m << sep << "obstacle " << k << (p.obstacles[k].label.empty() ? "" : " (" + p.obstacles[k].label + ")")
        << " entered by " << -rep.obstacles[k].min_margin_dense_m << " m at t = "
        << rep.obstacles[k].worst_time_s << " s";
      sep = "; ";
    }
  if (rep.max_continuity_defect > p.path_safety.accuracy)
    m << sep << "re-integration defect " << rep.max_continuity_defect << " above the accuracy "
      << p.path_safety.accuracy;
  return m.str();
}

// The problem warm-started from a solution: its iterate and multipliers (the NLP's layout is the
// same), no relaxation rounds.
static OcpProblem warm_from(const OcpProblem& problem, const Solution& sol) {
  OcpProblem p = problem;
  p.guess.x = sol.x;
  p.guess.u = sol.u;
  p.guess.free_parameters = sol.free_parameters;
  p.guess.lambda = sol.lambda;
  p.guess.z_lower = sol.z_lower;
  p.guess.z_upper = sol.z_upper;
  p.solver.warm_start = sol.lambda.size() > 0;
  p.relaxation.enabled = false;
  return p;
}

OcpProblem coarse_grid_problem(const OcpProblem& fine, int coarse_intervals) {
  const int J = fine.intervals, Jc = coarse_intervals;
  if (Jc < 1 || Jc > J || J % Jc != 0)
    throw std::invalid_argument("coarse_grid_problem: " + std::to_string(Jc) + " intervals do not divide " +
                                std::to_string(J));
  const int f = J / Jc;
  OcpProblem c = fine;
  c.intervals = Jc;
  c.solver.coarse_intervals = 0;
  c.integrator.substeps = f * fine.integrator.substeps;
  if (!fine.integrator.interval_substeps.empty()) {
    c.integrator.interval_substeps.assign(Jc, 0);
    for (int i = 0; i < Jc; ++i)
      for (int r = 0; r < f; ++r) c.integrator.interval_substeps[i] += fine.integrator.substeps_of(f * i + r);
  }
  if (fine.guess.x.rows() == J + 1 && fine.guess.u.rows() == J) {
    c.guess.x.resize(Jc + 1, fine.guess.x.cols());
    c.guess.u.resize(Jc, fine.guess.u.cols());
    for (int i = 0; i <= Jc; ++i) c.guess.x.row(i) = fine.guess.x.row(f * i);
    for (int i = 0; i < Jc; ++i) c.guess.u.row(i) = fine.guess.u.middleRows(f * i, f).colwise().mean();
  }
  c.guess.lambda.resize(0);
  c.guess.z_lower.resize(0);
  c.guess.z_upper.resize(0);
  c.solver.warm_start = false;
  if (fine.obstacle_margins.rows() == J + 1) {
    c.obstacle_margins.resize(Jc + 1, fine.obstacle_margins.cols());
    for (int i = 0; i <= Jc; ++i) c.obstacle_margins.row(i) = fine.obstacle_margins.row(f * i);
  }
  // The discrete control cost sums over intervals: f fine ones per coarse one.
  c.cost.control_sum_weights *= static_cast<double>(f);
  return c;
}

Solution fine_grid_start(const OcpProblem& fine, const Solution& cs) {
  const int J = fine.intervals, Jc = static_cast<int>(cs.u.rows());
  if (Jc < 1 || J % Jc != 0 || cs.x.rows() != Jc + 1)
    throw std::invalid_argument("fine_grid_start: the coarse solution's grid does not divide the task's");
  const int f = J / Jc, nx = static_cast<int>(cs.x.cols()), nu = static_cast<int>(cs.u.cols());
  const int np = static_cast<int>(cs.free_parameters.size());
  const int nobs = static_cast<int>(fine.obstacles.size());
  Solution s = cs;
  s.feedback_K.clear();
  s.path = PathReport();
  s.interval_substeps.clear();
  s.obstacle_margins.resize(0, 0);
  s.x.resize(J + 1, nx);
  s.u.resize(J, nu);
  std::unique_ptr<ShootingIntegrator> integ = make_integrator(fine);
  Eigen::VectorXd xj(nx), xn(nx), uj(nu);
  double cost = 0.0;
  for (int i = 0; i < Jc; ++i) {
    uj = cs.u.row(i).transpose();
    xj = cs.x.row(i).transpose();
    s.x.row(f * i) = cs.x.row(i);
    for (int r = 0; r < f; ++r) {
      s.u.row(f * i + r) = cs.u.row(i);
      if (r + 1 == f) break;
      if (!integ->evaluate(f * i + r, xj.data(), uj.data(), cs.free_parameters.data(), xn.data(), &cost)) {
        s.x.resize(0, 0);
        return s;
      }
      s.x.row(f * i + r + 1) = xn.transpose();
      xj = xn;
    }
  }
  s.x.row(J) = cs.x.row(Jc);
  // Multipliers, in ShootingNlp's layout (shooting_nlp.hpp), where the coarse ones are complete.
  const int mc = static_cast<int>(cs.lambda.size()), nc = static_cast<int>(cs.z_lower.size());
  const int m_tail = mc - Jc * nx - (Jc + 1) * nobs;  // terminal point and parameter rows
  const int nc_expected = (Jc + 1) * nx + Jc * nu + np + (Jc + 1) * nobs;
  s.lambda.resize(0);
  s.z_lower.resize(0);
  s.z_upper.resize(0);
  if (m_tail < 0 || nc != nc_expected || cs.z_upper.size() != nc) return s;
  // Continuity block j is the costate at node j + 1: linear between the coarse nodes (node 0's
  // taken as node 1's).
  auto costate = [&](int coarse_node) { return cs.lambda.segment(std::max(0, coarse_node - 1) * nx, nx); };
  s.lambda.resize(J * nx + (J + 1) * nobs + m_tail);
  for (int j = 0; j < J; ++j) {
    const int n = j + 1, i = n / f;
    const double a = static_cast<double>(n - f * i) / f;
    s.lambda.segment(j * nx, nx) = a == 0.0 ? Eigen::VectorXd(costate(i)) : Eigen::VectorXd((1.0 - a) * costate(i) + a * costate(i + 1));
  }
  for (int n = 0; n <= J; ++n)
    for (int k = 0; k < nobs; ++k)
      s.lambda[J * nx + n * nobs + k] = n % f == 0 ? cs.lambda[Jc * nx + (n / f) * nobs + k] : 0.0;
  s.lambda.tail(m_tail) = cs.lambda.tail(m_tail);
  const int nf = (J + 1) * nx + J * nu + np + (J + 1) * nobs;
  for (Eigen::VectorXd* out : {&s.z_lower, &s.z_upper}) {
    const Eigen::VectorXd& zc = out == &s.z_lower ? cs.z_lower : cs.z_upper;
    Eigen::VectorXd z(nf);
    auto xc = [&](int i) { return zc.segment(i * (nx + nu), nx); };
    for (int n = 0; n <= J; ++n) {
      const int i = n / f;
      const double a = static_cast<double>(n - f * i) / f;
      z.segment(n * (nx + nu), nx) = a == 0.0 ? Eigen::VectorXd(xc(i)) : Eigen::VectorXd((1.0 - a) * xc(i) + a * xc(i + 1));
      if (n < J) z.segment(n * (nx + nu) + nx, nu) = zc.segment((n / f) * (nx + nu) + nx, nu) / f;
    }
    const int pc = (Jc + 1) * nx + Jc * nu, pf = (J + 1) * nx + J * nu;
    z.segment(pf, np) = zc.segment(pc, np);
    for (int n = 0; n <= J; ++n)
      for (int k = 0; k < nobs; ++k)
        z[pf + np + n * nobs + k] = n % f == 0 ? zc[pc + np + (n / f) * nobs + k] : 0.0;
    *out = z;
  }
  return s;
}

// solve_nlp, with SolverOptions::switch_to_exact_tol: L-BFGS to that tolerance, then the exact
// Hessian from there. Should the exact phase fail, the task is solved as written (L-BFGS to the
// end, from the guess) and all iterations are counted.
static Solution solve_switching(const OcpProblem& problem, const SolveCallbacks& callbacks,
                                Clock::time_point start, std::string* note_out, OcpProblem* used) {
  const SolverOptions& o = problem.solver;
  if (!(o.switch_to_exact_tol > 0.0) || o.method != NlpMethod::kIpopt ||
      o.hessian != HessianApproximation::kLimitedMemory || problem.integrator.type != IntegratorType::kRk4 ||
      !(o.switch_to_exact_tol > o.tol))
    return solve_nlp(problem, callbacks, start);
  OcpProblem first = problem;
  first.solver.tol = o.switch_to_exact_tol;
  first.solver.acceptable_tol = std::max(o.acceptable_tol, o.switch_to_exact_tol);
  first.solver.constr_viol_tol = std::max(o.constr_viol_tol, o.switch_to_exact_tol);
  // Ipopt's absolute tests (complementarity 1e-4, dual infeasibility 1) would otherwise hold the
  // L-BFGS phase past the switching tolerance (the window's running-cost task: 122 L-BFGS
  // iterations instead of 92, to the same optimum).
  first.solver.compl_inf_tol = std::max(1e-4, o.switch_to_exact_tol);
  first.solver.dual_inf_tol = std::max(1.0, o.switch_to_exact_tol);
  // The coarse-grid continuation (SolverOptions::coarse_intervals): the L-BFGS phase on the
  // coarse grid, its solution carried over to the task's (the window's terminal-cost task: 29
  // L-BFGS iterations on 20 intervals instead of 140 on 40); should it fail, the task's grid.
  std::ostringstream note;
  Solution lbfgs;
  const int coarse = o.coarse_intervals;
  bool carried = false;
  std::string coarse_failed;
  if (coarse > 0 && coarse < problem.intervals && problem.intervals % coarse == 0) {
    const Solution cs = solve_nlp(coarse_grid_problem(first, coarse), callbacks, start);
    const bool stopped = cs.status == SolveStatus::kCanceled || cs.status == SolveStatus::kTimeLimit;
    if ((is_success(cs.status) || stopped) && cs.x.rows() == coarse + 1) lbfgs = fine_grid_start(problem, cs);
    if (stopped) {
      lbfgs.status = cs.status;
      lbfgs.iterations = cs.iterations;
      lbfgs.message = cs.message + "; stopped in the L-BFGS phase on " + std::to_string(coarse) + " intervals";
      return lbfgs;
    }
    carried = is_success(cs.status) && lbfgs.x.rows() == problem.intervals + 1;
    if (!carried) {
      coarse_failed = " (on " + std::to_string(coarse) + " intervals: " + to_string(cs.status) + " after " +
                      std::to_string(cs.iterations) + " iterations, then on the task's grid)";
      first.solver.max_iter = std::max(0, first.solver.max_iter - cs.iterations);
      lbfgs = solve_nlp(first, callbacks, start);
      lbfgs.iterations += cs.iterations;
    }
  } else {
    lbfgs = solve_nlp(first, callbacks, start);
  }
  if (!is_success(lbfgs.status)) return lbfgs;
  OcpProblem second = warm_from(problem, lbfgs);
  // Path safety already on the L-BFGS point: where its dense path cuts an obstacle, the node
  // margins are raised before the exact phase, which then converges to a safe path in one solve
  // instead of converging, being checked and solved again (the window's terminal-cost task: 5
  // exact iterations instead of 5 + 18 in a refinement round). path_safety_stage checks the
  // answer all the same and goes on from these margins.
  bool pre_refined = false;
  if (problem.path_safety.enabled) {
    const PathReport rep = scan_path(second, lbfgs, problem.path_safety.rate);
    pre_refined = rep.ok && !rep.safe && refine(second, rep);
  }
  second.solver.hessian = HessianApproximation::kExact;
  second.solver.max_iter = std::max(0, o.max_iter - lbfgs.iterations);
  Solution sol = solve_nlp(second, callbacks, start);
  note << "; L-BFGS" << (carried ? " on " + std::to_string(coarse) + " intervals" : std::string()) << " to tol "
       << o.switch_to_exact_tol << " in " << lbfgs.iterations << " iterations" << coarse_failed
       << (carried ? ", carried over to the task's grid" : "") << ", then the exact Hessian in " << sol.iterations << (pre_refined ? " (node margins raised where the L-BFGS path cut an obstacle)" : "");
  sol.iterations += lbfgs.iterations;
  if (!is_success(sol.status) && sol.status != SolveStatus::kCanceled && sol.status != SolveStatus::kTimeLimit) {
    note << " (" << to_string(sol.status) << "; solved again with L-BFGS to the end)";
    const int before = sol.iterations;
    sol = solve_nlp(problem, callbacks, start);
    sol.iterations += before;
  } else if (used != nullptr) {
    *used = second;
  }
  *note_out = note.str();
  return sol;
}

Solution solve(const OcpProblem& problem, const SolveCallbacks& callbacks) {
  const auto start = Clock::now();
  std::string switch_note;  // kept for the final message: a refinement round replaces sol
  OcpProblem used = problem;
  Solution sol = solve_switching(problem, callbacks, start, &switch_note, &used);
  sol.message += switch_note;
  // The margins and substeps the exact phase was solved with are where the refinement goes on.
  OcpProblem checked = problem;
  checked.obstacle_margins = used.obstacle_margins;
  checked.integrator.interval_substeps = used.integrator.interval_substeps;
  Solution out = path_safety_stage(checked, callbacks, start, std::move(sol));
  if (out.message.find(switch_note) == std::string::npos) out.message += switch_note;
  return out;
}

Solution path_safety_stage(const OcpProblem& problem, const SolveCallbacks& callbacks,
                           std::chrono::steady_clock::time_point start, Solution sol) {
  const PathSafetyOptions& ps = problem.path_safety;
  if (!ps.enabled || !is_success(sol.status)) return sol;
  OcpProblem work = problem;
  // A round starts at the last solution with its multipliers, where Ipopt's L-BFGS would build
  // its curvature memory afresh (the window tasks: 74 and 119 iterations for one round); the
  // exact Hessian (RK4) converges from there in a few (7 and 17). The task's own Hessian is
  // kept for the first solve, which is where L-BFGS is the better global method.
  const bool exact_rounds = work.solver.method == NlpMethod::kIpopt &&
                            work.solver.hessian == HessianApproximation::kLimitedMemory &&
                            work.integrator.type == IntegratorType::kRk4;
  if (exact_rounds) work.solver.hessian = HessianApproximation::kExact;
  int iterations = sol.iterations;
  PathReport rep = scan_path(work, sol, ps.rate);
  int round = 0;
  std::string note;
  while (rep.ok && !rep.safe && round < ps.max_rounds) {
    if (!refine(work, rep)) break;
    // Warm start from the current solution; the relaxation rounds are not needed any more.
    work = warm_from(work, sol);
    Solution next = solve_nlp(work, callbacks, start);
    iterations += next.iterations;
    ++round;
    // A warm start that fails (the raised margins put the start far outside the new feasible
    // set, where the multipliers mislead): once more without the multipliers, then with Ipopt
    // (exact rounds of an L-BFGS task: with the task's L-BFGS; the answer is checked all the same).
    for (int retry = 0; retry < 2 && !is_success(next.status) && next.status != SolveStatus::kCanceled &&
                        next.status != SolveStatus::kTimeLimit;
         ++retry) {
      OcpProblem again = work;
      again.guess.lambda.resize(0);
      again.guess.z_lower.resize(0);
      again.guess.z_upper.resize(0);
      again.solver.warm_start = false;
      if (retry == 1 && exact_rounds) {
        again.solver.hessian = HessianApproximation::kLimitedMemory;
      } else if (retry == 1) {
        if (again.solver.method == NlpMethod::kIpopt) break;
        again.solver.method = NlpMethod::kIpopt;
        again.solver.hessian = again.integrator.type == IntegratorType::kRk4 ? HessianApproximation::kExact
                                                                             : HessianApproximation::kLimitedMemory;
      }
      Solution other = solve_nlp(again, callbacks, start);
      iterations += other.iterations;
      if (is_success(other.status) || retry == 1) {
        if (is_success(other.status)) note = std::string("refinement round ") + std::to_string(round) +
                                               (retry == 0       ? " restarted without multipliers"
                                                : exact_rounds ? " solved with L-BFGS"
                                                               : " solved by Ipopt");
        next = std::move(other);
      }
    }
    if (!is_success(next.status)) {
      // Keep the last converged iterate; its check decides below, unless the user stopped.
      note = std::string("refinement round ") + std::to_string(round) + " stopped: " +
             to_string(next.status) + " (" + next.message + ")";
      if (next.status == SolveStatus::kCanceled || next.status == SolveStatus::kTimeLimit) sol.status = next.status;
      break;
    }
    sol = std::move(next);
    rep = scan_path(work, sol, ps.rate);
  }
  sol.iterations = iterations;
  rep.refinement_rounds = round;
  if (round > 0 || work.obstacle_margins.size() != 0 || !work.integrator.interval_substeps.empty()) {
    sol.interval_substeps = work.integrator.interval_substeps;
    sol.obstacle_margins = work.obstacle_margins;
  }
  if (round > 0) {
    sol.message += "; path safety: " + std::to_string(round) + " refinement round(s)" +
                   (exact_rounds ? " with the exact Hessian" : "");
  }
  if (!note.empty()) sol.message += "; " + note;
  if (is_success(sol.status) && !(rep.ok && rep.safe)) {
    sol.status = SolveStatus::kUnsafePath;
    sol.message = describe_unsafe(work, rep) + "; " + sol.message;
  }
  sol.path = std::move(rep);
  sol.solve_time_s = std::chrono::duration<double>(Clock::now() - start).count();
  return sol;
}

}  // namespace qtraj
