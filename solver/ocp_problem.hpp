#pragma once
// OcpProblem: the discretised optimal control problem handed to the solver, independent of the
// file format it came from (task/) and of the NLP method that solves it (solver/ipopt_*).
//
// Time grid: J shooting intervals of equal length T / J, nodes t_j = j T / J, j = 0..J.
// Controls are piecewise constant: u_j acts on [t_j, t_j+1).
// Free parameters p_free: the horizon T and/or model parameters (event times, ...), each with
// bounds; everything else in `model_parameters` is fixed.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace qtraj {

constexpr double kInf = std::numeric_limits<double>::infinity();

enum class IntegratorType { kRk4, kCvodes };
enum class HessianApproximation { kExact, kLimitedMemory, kGaussNewton, kBfgs };
// The NLP method: Ipopt (interior point on the sparse NLP) or qtraj's own SQP whose QPs are solved
// by a Riccati-structured interior-point method (solver/sqp_solver.hpp).
enum class NlpMethod { kIpopt, kSqp };

struct IntegratorOptions {
  IntegratorType type = IntegratorType::kRk4;
  int substeps = 4;        // RK4 steps per shooting interval
  // Per-interval RK4 steps (J entries) when the path-safety refinement has refined some
  // intervals; empty: `substeps` everywhere.
  std::vector<int> interval_substeps;
  int substeps_of(int j) const {
    return j >= 0 && j < static_cast<int>(interval_substeps.size()) ? interval_substeps[j] : substeps;
  }
  double rtol = 1e-8;      // CVODES relative tolerance
  double atol = 1e-8;      // CVODES absolute tolerance
  int max_steps = 20000;   // CVODES steps per interval
};

// Ellipsoid obstacle: the vehicle position p (state entries 0..2), or a named model point (the
// pendulum's load, the end effector), must satisfy (p - c(t))^T A (p - c(t)) >= 1 along the whole
// trajectory. The NLP enforces it at the nodes (with the margins of OcpProblem::obstacle_margins);
// solve() makes it hold between the nodes (PathSafetyOptions).
// The centre moves when a path or a velocity is given:
//   path:      c(t) = the polyline through (path_times[k], path_centers[k]), constant before the
//              first and after the last point;
//   velocity:  c(t) = center + velocity t;
//   neither:   c(t) = center.
struct Ellipsoid {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  Eigen::Matrix3d A = Eigen::Matrix3d::Identity();
  int point = -1;  // -1: the vehicle position; else an index into the model's points()
  Eigen::Vector3d velocity = Eigen::Vector3d::Zero();  // m/s
  std::vector<double> path_times;                      // s, strictly increasing
  std::vector<Eigen::Vector3d> path_centers;           // m, one per time
  std::string label;                                   // e.g. the fleet vehicle it stands for

  bool moving() const { return !path_times.empty() || !velocity.isZero(); }
  Eigen::Vector3d center_at(double t) const {
    if (path_times.empty()) return center + velocity * t;
    const size_t n = path_times.size();
    if (n == 1 || t <= path_times.front()) return path_centers.front();
    if (t >= path_times.back()) return path_centers.back();
    size_t k = 0;
    while (k + 2 < n && t >= path_times[k + 1]) ++k;
    const double w = (t - path_times[k]) / (path_times[k + 1] - path_times[k]);
    return path_centers[k] + w * (path_centers[k + 1] - path_centers[k]);
  }
  // The smallest semi-axis 1 / sqrt(lambda_max(A)), m: (sqrt(q) - 1) r_min, q = (p-c)^T A (p-c),
  // is a lower bound on the distance from p to the ellipsoid (exact for a sphere), the margin in
  // metres that the checks report (scan_path).
  double min_semi_axis() const;
};

// Making obstacles hold between nodes, and the re-integration accurate (solve(), docs/task-format.md
// "path_safety"). After each NLP solve the trajectory is re-integrated from every node by the
// reference integrator (not the solver's) and sampled at `rate` Hz; where an obstacle's margin on
// the samples of interval j falls below `clearance`, the obstacle's margin at nodes j and j+1 is
// raised by the depth found and the NLP is solved again, warm-started; where the interval's
// continuity defect exceeds `accuracy`, its RK4 substeps are doubled (CVODES: tolerances / 10).
// A result that is still inside an obstacle by more than `tolerance` m, or off the dynamics
// beyond `accuracy`, after max_rounds is answered UNSAFE_PATH, never OK.
struct PathSafetyOptions {
  bool enabled = true;
  double rate = 1000.0;        // Hz, dense check samples
  int max_rounds = 8;          // refinement re-solves at most
  double accuracy = 1e-4;      // largest continuity defect |x_ref(t_j+1) - x_j+1|_inf / max(1, |x_j+1|_inf)
  double clearance = 1e-4;     // m, the dense margin the refinement aims for
  double tolerance = 1e-6;     // m, a dense margin below -tolerance is UNSAFE_PATH
  int max_substeps = 32;       // RK4 substeps per interval at most
};

// The paper's l1 relaxation of obstacle constraints: h + s >= 0, s >= 0, penalty * sum(s) in the
// cost; after each solve the penalty grows until the slacks vanish, then a final solve with the
// slacks fixed at zero enforces the exact constraints.
struct ObstacleRelaxation {
  bool enabled = false;
  double penalty = 10.0;
  double growth = 10.0;
  int max_rounds = 4;
};

// Gaussian time window on a model point (the paper's pick-and-place cost):
//   rho / sqrt(2 pi) exp(-rho^2 (t - t_c)^2 / 2) * (|point - target|^2_W + |point_dot|^2_V)
// t_c is a fixed time or a free parameter (free_index >= 0). Used by the aerial manipulator.
struct TimeWindowCost {
  int point = 0;                      // index into the model's points()
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  Eigen::Vector3d position_weights = Eigen::Vector3d::Ones();
  Eigen::Vector3d velocity_weights = Eigen::Vector3d::Zero();
  double rho = 2.0;
  double center_time = 0.0;           // used when free_index < 0
  int free_index = -1;                // index into OcpProblem::free_parameters
};

// Tracking of a reference path by a model point (the paper's manipulation tasks, section V.E):
//   |point - r(t)|^2_W + |point_dot - r_dot(t)|^2_V   while active_from <= t <= active_to
// integrated over the horizon. r(t) is a polyline through (times[k], points[k]) (constant before
// the first and after the last sample) or a circle
//   r(t) = center + radius (cos phi e1 + sin phi e2),  phi = phase + rate (t - t0),
// t0 = active_from when finite, else 0; e1, e2 orthonormal, e1 x e2 along the circle's axis.
struct PointTrackingCost {
  enum class Path { kPolyline, kCircle };
  int point = 0;                      // index into the model's points()
  Path path = Path::kPolyline;
  std::vector<double> times;          // polyline: strictly increasing, s
  std::vector<Eigen::Vector3d> points;  // polyline: one per time, world frame, m
  Eigen::Vector3d center = Eigen::Vector3d::Zero();  // circle
  Eigen::Vector3d e1 = Eigen::Vector3d::UnitX();
  Eigen::Vector3d e2 = Eigen::Vector3d::UnitY();
  double radius = 0.0;                // m
  double rate = 0.0;                  // rad/s
  double phase = 0.0;                 // rad, phi at t0
  Eigen::Vector3d position_weights = Eigen::Vector3d::Ones();
  Eigen::Vector3d velocity_weights = Eigen::Vector3d::Zero();
  double active_from = -kInf;         // s
  double active_to = kInf;            // s
};

// A model point (the aerial manipulator's end effector, the pendulum's load) that must be at a
// given place at the end of the horizon: point(x_J) = target. An equality of the NLP (3 rows),
// with exact first and second derivatives of the point's kinematics.
struct TerminalPointConstraint {
  int point = 0;                      // index into the model's points()
  Eigen::Vector3d target = Eigen::Vector3d::Zero();  // world frame, m
};

// A linear constraint on the free parameters: lower <= sum_k coefficients[k] p_free[k] <= upper
// (e.g. t_place - t_pick >= 1 s keeps the paper's 0 < T_pick < T_place < T).
struct ParameterConstraint {
  Eigen::VectorXd coefficients;       // one per free parameter
  double lower = -kInf;
  double upper = kInf;
};

struct CostTerms {
  // Running cost, integrated over the horizon: sum_i w_i (x_i - r_i)^2 + sum_k c_k u_k^2.
  Eigen::VectorXd state_weights;      // nx, zeros when unused
  Eigen::VectorXd state_reference;    // nx
  Eigen::VectorXd control_weights;    // nu, integrated (scaled by the interval length)
  // Reference of the integrated control cost: sum_k c_k (u_k - r_k)^2 (e.g. the hover thrusts of
  // the aerial manipulator). Empty means zero; not used by control_sum_weights.
  Eigen::VectorXd control_reference;  // nu or empty
  // Discrete control cost sum_j sum_k c_k u_jk^2 (not scaled by the interval length).
  Eigen::VectorXd control_sum_weights;  // nu
  // Terminal cost sum_i w_i (x_J,i - r_i)^2.
  Eigen::VectorXd terminal_weights;   // nx
  Eigen::VectorXd terminal_reference; // nx
  double time_weight = 0.0;           // time_weight * T
  std::vector<TimeWindowCost> time_windows;
  std::vector<PointTrackingCost> point_tracking;
};

struct FreeParameter {
  static constexpr int kHorizon = -1;   // the free parameter is the horizon T
  static constexpr int kCostOnly = -2;  // used by cost terms only (e.g. T_pick of a time window)
  std::string name;       // "T", a model parameter's name, or a cost parameter's name
  int model_index = kHorizon;  // index into model_parameters, or kHorizon / kCostOnly
  double initial = 0.0;
  double lower = -kInf;
  double upper = kInf;
};

struct SolverOptions {
  NlpMethod method = NlpMethod::kIpopt;
  double tol = 1e-8;
  double constr_viol_tol = 1e-8;
  double acceptable_tol = 1e-6;
  int max_iter = 3000;
  HessianApproximation hessian = HessianApproximation::kLimitedMemory;
  int limited_memory_max_history = 6;
  double max_wall_time = 0.0;   // seconds; 0 means no limit (TIME_LIMIT status when reached)
  int print_level = 0;
  std::string mu_strategy = "adaptive";
  // Ipopt with the limited-memory Hessian (RK4): solve with L-BFGS to this tolerance, then on
  // with the exact Hessian, warm-started, to `tol` (L-BFGS finds the basin, the exact Hessian
  // converges in a few iterations). 0: L-BFGS to the end.
  double switch_to_exact_tol = 0.0;
  // With switch_to_exact_tol: the L-BFGS phase is solved on a coarser grid of this many
  // intervals (a divisor of OcpProblem::intervals; each coarse interval takes the RK4 substeps of
  // the fine intervals it spans, so the step length is kept), its solution is carried over to the
  // task's grid (controls piecewise constant, the fine nodes' states integrated from the coarse
  // nodes, multipliers interpolated) and the exact phase runs there. 0: the task's grid throughout.
  int coarse_intervals = 0;
  // SQP with the Gauss-Newton Hessian: Levenberg-Marquardt damping of the QP's Hessian blocks,
  // raised when the line search cuts a step, lowered after full steps (sqp_solver.hpp). Off by
  // default: it halves the iterations past obstacles but doubles them on other tasks.
  bool levenberg_marquardt = false;
  // SQP with the Gauss-Newton Hessian (rk4): the exact Hessian (of hessian_substeps) from the
  // first iterate whose constraint violation is at most this and at least a quarter of the
  // previous iterate's, i.e. where Gauss-Newton has the violation and converges only linearly
  // (a small control weight, curved dynamics). 0: Gauss-Newton to the end. Other methods and
  // Hessians ignore it (a retry by Ipopt); the task format refuses it with them.
  double switch_to_exact_violation = 0.0;
  // The exact Hessian (hessian kExact, and Ipopt's exact phase of switch_to_exact_tol) as the
  // second derivatives of the interval map integrated with this many RK4 substeps (at most the
  // interval's own), not the integrator's: an inexact Newton Hessian, cheaper in proportion. The
  // constraints, their Jacobians and the objective's gradient stay those of the task's
  // integrator, so the solution and its tolerances are the same; only the convergence rate
  // may change. 0: the integrator's substeps, the exact Hessian.
  int hessian_substeps = 0;
  // Internal, not in the task format: Ipopt's absolute complementarity and dual-infeasibility
  // tolerances (0: Ipopt's defaults, 1e-4 and 1). The L-BFGS phase of switch_to_exact_tol sets
  // them to that tolerance, so that the phase ends when the scaled error reaches it.
  double compl_inf_tol = 0.0;
  double dual_inf_tol = 0.0;
  bool warm_start = false;      // use the guess's multipliers (MPC)
};

struct InitialGuess {
  Eigen::MatrixXd x;   // (J+1) x nx
  Eigen::MatrixXd u;   // J x nu
  Eigen::VectorXd free_parameters;  // n_free
  // Optional multipliers for a warm start (SolverOptions::warm_start), in the NLP's own layout
  // (as returned in Solution::lambda, z_lower, z_upper). Empty: no multiplier warm start.
  Eigen::VectorXd lambda, z_lower, z_upper;
};

// Options that select a variant of a model rather than a parameter value. Only the aerial
// manipulator has them: the arm's URDF and where its root link is mounted. Empty means the model's
// default (models/urdf/ur5.urdf, AerialManipulator::default_mount(), tip link "tool0").
struct ModelOptions {
  std::string urdf;               // path of the arm's URDF (absolute, or relative to the working directory)
  std::vector<double> arm_mount;  // empty or 6: x y z [m] roll pitch yaw [rad] of the root in the base frame
  std::string tip_link;           // the link whose origin is the end_effector point
  bool empty() const { return urdf.empty() && arm_mount.empty() && tip_link.empty(); }
};

struct OcpProblem {
  std::string model;                 // registry name, see solver/model_registry.hpp
  ModelOptions model_options;        // model variant (aerial manipulator: URDF and mount)
  Eigen::VectorXd model_parameters;  // full parameter vector of the model, free ones at initial values
  int intervals = 20;                // J
  double horizon = 8.0;              // T when it is not free
  std::vector<FreeParameter> free_parameters;

  IntegratorOptions integrator;

  // Bounds. Initial and terminal bounds apply to x_0 and x_J (equal bounds = fixed);
  // state bounds to every node, control bounds to every interval. +-inf where unbounded.
  Eigen::VectorXd initial_lower, initial_upper;
  Eigen::VectorXd terminal_lower, terminal_upper;
  Eigen::VectorXd state_lower, state_upper;
  Eigen::VectorXd control_lower, control_upper;

  std::vector<TerminalPointConstraint> terminal_points;
  std::vector<ParameterConstraint> parameter_constraints;

  std::vector<Ellipsoid> obstacles;
  // Lower bounds of the obstacle constraints at the nodes, (J+1) x obstacles, in the units of
  // (p-c)^T A (p-c) - 1: h_jk >= obstacle_margins(j, k). Empty: 0 everywhere. Raised by the
  // path-safety refinement where the path dips into an obstacle between nodes.
  Eigen::MatrixXd obstacle_margins;
  double obstacle_margin(int j, int k) const {
    return j < obstacle_margins.rows() && k < obstacle_margins.cols() ? obstacle_margins(j, k) : 0.0;
  }
  PathSafetyOptions path_safety;
  ObstacleRelaxation relaxation;
  CostTerms cost;
  InitialGuess guess;
  SolverOptions solver;
  double sample_rate = 100.0;        // Hz, for the trajectory's dense samples

  int free_horizon_index() const {
    for (size_t i = 0; i < free_parameters.size(); ++i)
      if (free_parameters[i].model_index == FreeParameter::kHorizon) return static_cast<int>(i);
    return -1;
  }
};

}  // namespace qtraj
