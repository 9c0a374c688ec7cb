#pragma once
// Quadrotor carrying a pendulum load (Geisert & Mansard, section III.B).
//
// A massless rigid rod of length L hangs from a spherical joint at the quadrotor's centre of mass
// and carries a point mass m_p. The joint passes no torque, so the attitude dynamics are the
// quadrotor's own; only the translational dynamics couple.
//
// State (20): x y z roll pitch yaw vx vy vz wx wy wz (the quadrotor's, as in Quadrotor: position
//   and velocity of the quadrotor's centre of mass, world frame), roll_p pitch_p [rad],
//   droll_p dpitch_p [rad/s], V1..V4 [rad/s].
// Control (4): dV1..dV4 [rad/s^2].
// Rod direction (quadrotor -> load): n = Ry(pitch_p) Rx(roll_p) (0, 0, -1)
//   = (-sin(pitch_p) cos(roll_p), sin(roll_p), -cos(pitch_p) cos(roll_p)),
// hanging at (0, 0), inverted at pitch_p = pi. Singular only at roll_p = +-pi/2, so swinging up in
// the x-z plane through pitch_p = pi/2 is regular.
//
// Derivation (Newton-Euler with the rod tension tau as the constraint force):
//   quadrotor:  m_q pdd = F + m_q g + tau n         (F: thrust + external force, world frame)
//   load:       m_p ad  = m_p g - tau n,  load position p + L n
//   rod:        |n| = 1  =>  n . ndd = -|nd|^2, and ad - pdd = L ndd
// Eliminating the accelerations: tau = mu (L |nd|^2 - n.F / m_q), mu = m_q m_p / (m_q + m_p);
//   pdd = g + (F + tau n) / m_q,   ndd = -((tau / mu) n + F / m_q) / L.
// With N = [dn/droll_p, dn/dpitch_p] (orthogonal columns of norms 1 and cos(roll_p)) and
// h = d2n/da2 a'^2 + 2 d2n/dadb a'b' + d2n/db2 b'^2, the angle accelerations follow from
// ndd = N [a'', b''] + h:  a'' = n_a.(ndd - h),  b'' = n_b.(ndd - h) / cos^2(roll_p).
// (tau / mu is computed directly, so a vanishing load mass stays regular.)
//
// Grasp/release variant (Grasp = true): the load mass varies in time,
//   m_p(t) = m_p + m_object (ramp((t - t_grasp) / ramp) - ramp((t - t_release) / ramp)),
// ramp(s) = clamp(s, 0, 1): the paper's trapezoid whose slopes last `ramp` seconds. As in the
// paper, the momentum term dm_p/dt * (load velocity) is neglected (the load is nearly at rest when
// it grasps or releases). t_grasp and t_release may be free parameters of the problem.
#include <cmath>

#include "models/quadrotor.hpp"

namespace qtraj::models {

template <bool Grasp>
class QuadrotorPendulumT {
 public:
  static constexpr int nx = 20;
  static constexpr int nu = 4;
  static constexpr bool kHasPointKinematics = true;
  enum Param { kLoadMass = Quadrotor::kNumParams, kLength, kObjectMass, kTGrasp, kTRelease, kRamp };

  const std::vector<std::string>& state_names() const {
    static const std::vector<std::string> n{
        "x",  "y",  "z",  "roll",   "pitch",   "yaw",     "vx",      "vy", "vz", "wx",
        "wy", "wz", "roll_p", "pitch_p", "droll_p", "dpitch_p", "V1", "V2", "V3", "V4"};
    return n;
  }
  const std::vector<std::string>& control_names() const { return Quadrotor().control_names(); }
  const std::vector<ParameterInfo>& parameters() const {
    static const std::vector<ParameterInfo> p = [] {
      std::vector<ParameterInfo> v = Quadrotor().parameters();
      v.push_back({"m_p", 0.05, "kg", "load mass at the rod's tip"});
      v.push_back({"L", 4.0, "m", "rod length"});
      if (Grasp) {
        v.push_back({"m_object", 0.55, "kg", "mass of the object grasped, then released"});
        v.push_back({"t_grasp", 2.0, "s", "time the grasp ramp starts"});
        v.push_back({"t_release", 6.0, "s", "time the release ramp starts"});
        v.push_back({"ramp", 0.4, "s", "duration of each mass ramp"});
      }
      return v;
    }();
    return p;
  }
  std::vector<PointOutput> points() const { return {{"load"}}; }

  template <class S>
  static S load_mass(const S* p, const S& t) {
    if constexpr (!Grasp) {
      (void)t;
      return p[kLoadMass];
    } else {
      return p[kLoadMass] + p[kObjectMass] * (unit_ramp(S((t - p[kTGrasp]) / p[kRamp])) -
                                              unit_ramp(S((t - p[kTRelease]) / p[kRamp])));
    }
  }

  void point_positions(const double* x, const double* p, double* out) const {
    double n[3];
    rod_direction(x[12], x[13], n);
    for (int i = 0; i < 3; ++i) out[i] = x[i] + p[kLength] * n[i];
  }

  // Position and velocity (world frame) of point i (0: the load).
  template <class S>
  void point_kinematics(int /*i*/, const S* x, const S* p, S* pos, S* vel) const {
    using std::cos;
    using std::sin;
    const S a = x[12], b = x[13], da = x[14], db = x[15];
    const S ca = cos(a), sa = sin(a), cb = cos(b), sb = sin(b);
    const S n[3] = {-sb * ca, sa, -cb * ca};
    const S nd[3] = {sb * sa * da - cb * ca * db, ca * da, cb * sa * da + sb * ca * db};
    for (int k = 0; k < 3; ++k) {
      pos[k] = x[k] + p[kLength] * n[k];
      vel[k] = x[6 + k] + p[kLength] * nd[k];
    }
  }

  void hover_state(const double* p, double* x) const {
    for (int i = 0; i < nx; ++i) x[i] = 0.0;
    const double m = p[Quadrotor::kMass] + load_mass(p, 0.0);
    const double v = std::sqrt(m * p[Quadrotor::kGravityParam] / (4.0 * p[Quadrotor::kCf]));
    for (int i = 16; i < 20; ++i) x[i] = v;
  }

  template <class S>
  static void rod_direction(const S& a, const S& b, S* n) {
    using std::cos;
    using std::sin;
    n[0] = -sin(b) * cos(a);
    n[1] = sin(a);
    n[2] = -cos(b) * cos(a);
  }

  template <class S>
  void dynamics(const S* x, const S* u, const S* p, const S& t, S* xdot) const {
    using std::cos;
    using std::sin;
    S F[3];
    Quadrotor::rigid_body(x + 3, x + 9, x + 16, p, xdot + 3, xdot + 9, F);
    F[0] += p[Quadrotor::kFx];
    F[1] += p[Quadrotor::kFy];
    F[2] += p[Quadrotor::kFz];
    const S mq = p[Quadrotor::kMass];
    const S mp = load_mass(p, t);
    const S L = p[kLength];
    const S g = p[Quadrotor::kGravityParam];
    const S a = x[12], b = x[13], da = x[14], db = x[15];
    const S ca = cos(a), sa = sin(a), cb = cos(b), sb = sin(b);
    const S n[3] = {-sb * ca, sa, -cb * ca};
    const S na[3] = {sb * sa, ca, cb * sa};
    const S nb[3] = {-cb * ca, S(0.0 * a), sb * ca};
    // h = n_aa a'^2 + 2 n_ab a' b' + n_bb b'^2
    const S h[3] = {sb * ca * da * da + 2.0 * cb * sa * da * db + sb * ca * db * db,
                    -sa * da * da,
                    cb * ca * da * da - 2.0 * sb * sa * da * db + cb * ca * db * db};
    const S nd2 = da * da + ca * ca * db * db;
    const S nF = n[0] * F[0] + n[1] * F[1] + n[2] * F[2];
    const S tau_over_mu = L * nd2 - nF / mq;
    const S tau = tau_over_mu * (mq * mp / (mq + mp));
    S ndd[3];
    for (int i = 0; i < 3; ++i) ndd[i] = -(tau_over_mu * n[i] + F[i] / mq) / L;
    xdot[0] = x[6];
    xdot[1] = x[7];
    xdot[2] = x[8];
    xdot[6] = (F[0] + tau * n[0]) / mq;
    xdot[7] = (F[1] + tau * n[1]) / mq;
    xdot[8] = (F[2] + tau * n[2]) / mq - g;
    xdot[12] = da;
    xdot[13] = db;
    S ra = 0.0 * a, rb = 0.0 * a;
    for (int i = 0; i < 3; ++i) {
      ra += na[i] * (ndd[i] - h[i]);
      rb += nb[i] * (ndd[i] - h[i]);
    }
    xdot[14] = ra;
    xdot[15] = rb / (ca * ca);
    for (int i = 0; i < 4; ++i) xdot[16 + i] = u[i];
  }

 private:
  template <class S>
  static S unit_ramp(const S& s) {
    if (s <= 0.0) return S(s * 0.0);
    if (s >= 1.0) return S(s * 0.0 + 1.0);
    return s;
  }
};

using QuadrotorPendulum = QuadrotorPendulumT<false>;
using QuadrotorPendulumGrasp = QuadrotorPendulumT<true>;

}  // namespace qtraj::models
