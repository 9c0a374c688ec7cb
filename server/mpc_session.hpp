#pragma once
// MPC sessions: the worker-side memory of one vehicle's receding-horizon controller, and the
// task file's "mpc" section. No DDS here: a worker process owns its sessions.
//
// A session is opened from a task (a cold solve over the task's window), then each update
//   1. shifts the previous solution by the elapsed time dt = t - t_prev (states interpolated
//      linearly between nodes, controls likewise, past the window's end held at the last node),
//   2. fixes x_0 to the measured state,
//   3. reuses the previous multipliers (Ipopt warm start) and runs a few NLP iterations.
// SQP sessions with one iteration per update split that real-time iteration into acados' two
// phases (solver/real_time_iteration.hpp): prepare(), called by the worker once a reply has been
// sent and it is idle, shifts the plan to the expected time of the next update, predicts x_0
// there and builds the QP; an update at that time then runs only the feedback (the measured x_0
// into the QP, one QP solve, the full step, the path check). Any other update (another time, more
// iterations, a state solve() would refuse, nothing prepared) is solved whole as above.
// The window keeps the task's horizon T and intervals J and slides with time (the paper's
// "20 nodes over an 8 s sliding window"); the task's cost and terminal constraint stay as they
// are, so the vehicle is driven towards the goal state and held there.
//
// The "mpc" section of a task file (all optional; stripped before the task is parsed):
//   "mpc": {
//     "max_iterations": 1,        NLP iterations per update (>= 1)
//     "control_period": 0.2,      s between updates in `qtraj mpc`
//     "duration": 10.0,           s of closed loop in `qtraj mpc`
//     "warm_start_multipliers": true,
//     "disturbances": [           piecewise-constant external force on the simulated vehicle
//       {"start": 2.0, "end": 3.0, "force": [1.5, 0.0, 0.0]}      s, s, N (world frame)
//     ]                            added to the model's fx_ext, fy_ext, fz_ext parameters; the
//   }                              controller's model does not know them (as in the paper)
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "solver/real_time_iteration.hpp"
#include "solver/solve.hpp"
#include "task/mpc_settings.hpp"
#include "task/task.hpp"

namespace qtraj {

// Splits the "mpc" section off a task document. Throws TaskError ("mpc.<field>: problem").
MpcSettings take_mpc_section(nlohmann::json* task);


struct MpcStep {
  Solution solution;       // of this update (status, iterations, objective, ...)
  Eigen::MatrixXd x, u;    // the plan to use: (J+1) x nx, J x nu (the solution's, or the
                           // shifted previous plan when the solve gave no usable iterate)
  double interval = 0.0;   // T / J, s
  std::vector<Eigen::MatrixXd> K;  // feedback gains of x, u (Solution::feedback_K); empty: none
  std::string message;
  // Only the feedback phase ran, on the preparation MpcSession::prepare() made in [begin, end].
  bool prepared = false;
  // And it took the prepared QP's solution along its sensitivity (the advanced step), no QP solve.
  bool sensitivity = false;
  std::chrono::steady_clock::time_point prepare_begin{}, prepare_end{};
};

class MpcSession {
 public:
  // Parses task_text (with its "mpc" section), fixes x_0 to `state` when it is non-empty and
  // solves cold. Throws TaskError for a malformed task or state.
  MpcSession(const std::string& task_text, const std::string& base_dir, double time_s,
             const std::vector<double>& state, double time_budget_s, int max_iterations,
             const SolveCallbacks& callbacks, MpcStep* first,
             const FilePolicy& files = FilePolicy::permissive());

  // Warm-started update from the measured state at time_s (s, increasing).
  MpcStep update(double time_s, const std::vector<double>& state, int max_iterations,
                 double time_budget_s, const SolveCallbacks& callbacks);

  // The preparation phase of the next update (SQP sessions whose updates run one iteration):
  // the plan shifted by the expected time to the next update (the last interval between two
  // updates, else the task's mpc.control_period), x_0 predicted by integrating the model from the
  // plan's x_0 under its controls over that time, the real-time iteration prepared there. An
  // update at prepared_time() (within kPreparedTimeTolerance) then runs only its feedback phase.
  // With the advanced step (mpc.feedback, the default) and `advance` true, the preparation also
  // solves the QP at the predicted state (prepare_step()). Returns whether a preparation is held.
  bool prepare(bool advance = true);
  // The advanced step of a held preparation: its QP at the predicted state (RealTimeIteration::
  // prepare_step; `interrupted` asked between the QP's iterations, true leaves the QP to the
  // feedback). The worker runs it once the reply has had its head start. Whether it is held.
  bool prepare_step(const std::function<bool()>& interrupted = {});
  bool prepared() const;
  double prepared_time() const { return prepared_time_; }
  const Eigen::VectorXd& predicted_state() const { return predicted_x0_; }
  static constexpr double kPreparedTimeTolerance = 1e-6;  // s

  const Task& task() const { return task_; }
  const MpcSettings& settings() const { return settings_; }
  int updates() const { return updates_; }

 private:
  void shift_guess(double dt, const Eigen::VectorXd& x0);
  MpcStep finish(Solution&& s);
  Eigen::VectorXd predict_state(double dt) const;  // the plan's x_0 integrated over dt

  Task task_;
  MpcSettings settings_;
  int default_iterations_ = 1;
  double t_prev_ = 0.0;
  Eigen::MatrixXd x_prev_, u_prev_;
  Eigen::VectorXd p_prev_, lambda_prev_, zl_prev_, zu_prev_;
  int updates_ = 0;
  // The split real-time iteration (SQP, one iteration per update; null otherwise).
  std::unique_ptr<RealTimeIteration> rti_;
  double prepared_time_ = 0.0;
  double last_period_ = 0.0;  // s between the last two updates (0: no update yet)
  Eigen::VectorXd predicted_x0_;
  std::chrono::steady_clock::time_point prepare_begin_{}, prepare_end_{};
};

// Shifts a plan on the uniform grid t_j = j h by dt (>= 0): row j of the result is the plan
// at t_j + dt, linear between rows, the last row past the end. Exposed for the tests.
Eigen::MatrixXd shift_rows(const Eigen::MatrixXd& rows, double h, double dt);

}  // namespace qtraj
