#pragma once
// Quadrotor (Geisert & Mansard, section III.A).
//
// State (16): x y z [m, world], roll pitch yaw [rad, ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), body->world],
//             vx vy vz [m/s, world], wx wy wz [rad/s, body], V1..V4 [rad/s, rotor speeds].
// Control (4): dV1..dV4 [rad/s^2], rotor accelerations (rotor dynamics neglected).
//
// Thrust f_i = Cf V_i^2 along body z; torques exactly as the paper:
//   tau = [d Cf (V1^2 - V3^2), d Cf (V2^2 - V4^2), Cm (V1^2 - V2^2 + V3^2 - V4^2)],
// i.e. rotor 1 at +y, rotor 2 at -x, rotor 3 at -y, rotor 4 at +x of the body frame.
// Euler-angle rates from body rates (ZYX): singular at pitch = +-pi/2 only.
// The parameters fx_ext, fy_ext, fz_ext are an external force on the vehicle (world frame, N),
// e.g. a wind gust; zero by default.
#include <cmath>

#include "models/model_traits.hpp"

namespace qtraj::models {

class Quadrotor {
 public:
  static constexpr int nx = 16;
  static constexpr int nu = 4;
  static constexpr bool kHasPointKinematics = false;
  // xdot[0..2] = x[6..8]; nothing else depends on the positions or the velocities (no drag).
  static constexpr bool kDoubleIntegratorTranslation = true;
  enum Param { kMass, kArm, kJxx, kJyy, kJzz, kCf, kCm, kGravityParam, kFx, kFy, kFz, kNumParams };

  const std::vector<std::string>& state_names() const {
    static const std::vector<std::string> n{"x",  "y",  "z",  "roll", "pitch", "yaw", "vx", "vy",
                                            "vz", "wx", "wy", "wz", "V1",   "V2",    "V3",  "V4"};
    return n;
  }
  const std::vector<std::string>& control_names() const {
    static const std::vector<std::string> n{"dV1", "dV2", "dV3", "dV4"};
    return n;
  }
  const std::vector<ParameterInfo>& parameters() const {
    static const std::vector<ParameterInfo> p{
        {"m", 0.9, "kg", "vehicle mass"},
        {"d", 0.25, "m", "distance from the centre of mass to a rotor"},
        {"Jxx", 0.018, "kg m^2", "inertia about body x"},
        {"Jyy", 0.018, "kg m^2", "inertia about body y"},
        {"Jzz", 0.026, "kg m^2", "inertia about body z"},
        {"Cf", 6.6e-5, "N s^2", "thrust coefficient: f = Cf V^2"},
        {"Cm", 1e-6, "N m s^2", "drag torque coefficient: tau_z = Cm V^2"},
        {"gravity", kGravity, "m/s^2", "gravitational acceleration (world -z)"},
        {"fx_ext", 0.0, "N", "external force on the vehicle, world x"},
        {"fy_ext", 0.0, "N", "external force on the vehicle, world y"},
        {"fz_ext", 0.0, "N", "external force on the vehicle, world z"},
    };
    return p;
  }
  std::vector<PointOutput> points() const { return {}; }
  void point_positions(const double*, const double*, double*) const {}

  void hover_state(const double* p, double* x) const {
    for (int i = 0; i < nx; ++i) x[i] = 0.0;
    const double v = std::sqrt(p[kMass] * p[kGravityParam] / (4.0 * p[kCf]));
    for (int i = 12; i < 16; ++i) x[i] = v;
  }

  // Rigid-body part shared with the pendulum model: attitude kinematics, body-rate dynamics and
  // the world-frame thrust vector, from x[3..5] (rpy), x[9..11] (body rates) and rotor speeds V.
  template <class S>
  static void rigid_body(const S* rpy, const S* w, const S* V, const S* p, S* rpy_dot, S* w_dot,
                         S* thrust_world) {
    using std::cos;
    using std::sin;
    const S cr = cos(rpy[0]), sr = sin(rpy[0]);
    const S cp = cos(rpy[1]), sp = sin(rpy[1]);
    const S cy = cos(rpy[2]), sy = sin(rpy[2]);
    const S f1 = p[kCf] * V[0] * V[0], f2 = p[kCf] * V[1] * V[1];
    const S f3 = p[kCf] * V[2] * V[2], f4 = p[kCf] * V[3] * V[3];
    const S thrust = f1 + f2 + f3 + f4;
    // Third column of R = Rz(yaw) Ry(pitch) Rx(roll).
    thrust_world[0] = (cy * sp * cr + sy * sr) * thrust;
    thrust_world[1] = (sy * sp * cr - cy * sr) * thrust;
    thrust_world[2] = (cp * cr) * thrust;
    // ZYX Euler rates from body rates.
    const S tp = sp / cp;
    rpy_dot[0] = w[0] + (sr * w[1] + cr * w[2]) * tp;
    rpy_dot[1] = cr * w[1] - sr * w[2];
    rpy_dot[2] = (sr * w[1] + cr * w[2]) / cp;
    // J wdot = tau - w x (J w), J diagonal.
    const S tx = p[kArm] * (f1 - f3);
    const S ty = p[kArm] * (f2 - f4);
    const S tz = p[kCm] * (V[0] * V[0] - V[1] * V[1] + V[2] * V[2] - V[3] * V[3]);
    const S jx = p[kJxx], jy = p[kJyy], jz = p[kJzz];
    w_dot[0] = (tx - (jz - jy) * w[1] * w[2]) / jx;
    w_dot[1] = (ty - (jx - jz) * w[2] * w[0]) / jy;
    w_dot[2] = (tz - (jy - jx) * w[0] * w[1]) / jz;
  }

  template <class S>
  void dynamics(const S* x, const S* u, const S* p, const S& /*t*/, S* xdot) const {
    S thrust_world[3];
    rigid_body(x + 3, x + 9, x + 12, p, xdot + 3, xdot + 9, thrust_world);
    xdot[0] = x[6];
    xdot[1] = x[7];
    xdot[2] = x[8];
    const S m = p[kMass];
    xdot[6] = (thrust_world[0] + p[kFx]) / m;
    xdot[7] = (thrust_world[1] + p[kFy]) / m;
    xdot[8] = (thrust_world[2] + p[kFz]) / m - p[kGravityParam];
    for (int i = 0; i < 4; ++i) xdot[12 + i] = u[i];
  }
};

}  // namespace qtraj::models
