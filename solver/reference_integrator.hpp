#pragma once
// ReferenceSimulator: an independent, tight-tolerance integrator of a model's continuous dynamics,
// used to check trajectories and to sample them densely. It shares no code with the solver's
// integrators: ARKODE ERKStep with the adaptive explicit Verner 8(5)6 table, values only, on
// ModelInfo::dynamics (double). Sample times are hit exactly (stop time, no interpolation), or,
// with set_dense_output(true), read from the method's dense output between its own steps (the
// end point t1 is always reached exactly). One simulator per thread; memory is made once and
// re-initialised per call.
#include <string>
#include <vector>

#include <Eigen/Core>

#include "solver/model_registry.hpp"
#include "solver/sundials_support.hpp"

namespace qtraj {

class ReferenceSimulator {
 public:
  // model_parameters: the model's full parameter vector (ModelInfo::parameters order).
  // Check ok() / message() afterwards: a bad model or parameter vector makes simulate() fail.
  ReferenceSimulator(const ModelInfo& model, const Eigen::VectorXd& model_parameters,
                     double rtol = 1e-11, double atol = 1e-11);
  ReferenceSimulator(const ReferenceSimulator&) = delete;
  ReferenceSimulator& operator=(const ReferenceSimulator&) = delete;

  // Integrates xdot = f(x, u, p, t) with u held constant from t0 to t1 (t1 >= t0).
  //   x0 (nx), u (nu); sample_times ascending, within [t0, t1];
  //   *samples (may be nullptr) becomes sample_times.size() x nx, row k = x(sample_times[k]);
  //   *x_end (may be nullptr) becomes x(t1) (nx).
  //   first_step > 0: the size of the first step to try (the error control accepts or shrinks
  //   it; a start that fails is integrated again from ARKODE's estimate), e.g. next_step()
  //   after the previous interval of the same trajectory; 0: ARKODE's estimate. The result
  //   depends on the call's arguments only.
  // Returns false with message() on bad input or integration failure.
  bool simulate(const Eigen::VectorXd& x0, const Eigen::VectorXd& u, double t0, double t1,
                const std::vector<double>& sample_times, Eigen::MatrixXd* samples,
                Eigen::VectorXd* x_end, double first_step = 0.0);

  // Dense output: samples inside (t0, t1) interpolated (the cubic Hermite interpolant of the
  // end values and slopes of the step that contains them, the polynomial of ARKODE's degree-3
  // interpolant) from the error control's steps, at most kDenseMaxStep long, instead of a stop
  // at every sample time: at 1 kHz a tenth of the steps.
  // The interpolant's error is below h^4/384 max|x''''| (2.6e-11 |x''''| at 10 ms), far below
  // the path check's 1e-6 m (tests/test_integrators.cpp compares both ways on aggressive
  // flights). x(t0) and x(t1) stay exact.
  void set_dense_output(bool on) { dense_ = on; }
  static constexpr double kDenseMaxStep = 0.01;  // s

  bool ok() const { return ok_; }
  const std::string& message() const { return message_; }
  long last_num_steps() const { return last_steps_; }
  // The step size the last successful simulate()'s error control would have taken next; 0 when
  // there is none.
  double next_step() const { return h_next_; }

 private:
  static int rhs(double t, N_Vector y, N_Vector ydot, void* user_data);
  static void error_handler(int error_code, const char* module, const char* function, char* msg,
                            void* user_data);
  bool init();
  bool advance(double t);  // to t, stopping there
  // simulate()'s integration from x0 at t0 with first step h0 (0: ARKODE's estimate), its
  // arguments checked; leaves the integrator at t1.
  bool integrate(const Eigen::VectorXd& x0, double t0, double t1, const std::vector<double>& sample_times,
                 Eigen::MatrixXd* samples, double h0);
  // set_dense_output's sampling of (t0, t1]; leaves the integrator at t1.
  bool sample_dense(const Eigen::VectorXd& x0, double t0, double t1, const std::vector<double>& sample_times,
                    Eigen::MatrixXd* samples);
  bool evolve_failed(int flag);  // message_ for a failed ERKStepEvolve; false
  bool slope(double t, const double* x, double* f);  // f = dynamics(x, u_, t), finite, else message_
  bool state_finite();           // y_ finite, else message_; whether it is

  ModelInfo model_;
  Eigen::VectorXd p_;
  Eigen::VectorXd u_;
  double rtol_, atol_;
  bool ok_ = false;
  bool callback_failed_ = false;
  bool dense_ = false;
  long last_steps_ = 0;
  double h_next_ = 0.0;  // next_step()
  Eigen::VectorXd y_old_, f_old_, f_new_;  // the dense output's step: start value, end slopes
  std::string message_;
  std::string handler_message_;
  // SUNDIALS objects; the context first so that it is destroyed last.
  sun::Context ctx_;
  sun::Vector y_;
  sun::ErkStepMemory mem_;
};

}  // namespace qtraj
