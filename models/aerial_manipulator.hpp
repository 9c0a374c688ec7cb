#pragma once
// Aerial manipulator (Geisert & Mansard, section III.C and appendix): a quadrotor carrying a
// serial arm underneath, the arm read from a URDF (models/urdf/ur5.urdf: a UR5, legacy frame
// layout, corrected ROS-Industrial inertias).
//
// State (24): x y z [m, world] origin of the carrier's base frame (the carrier's centre of mass),
//   roll pitch yaw [rad, ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), base -> world],
//   vx vy vz [m/s, world] velocity of that origin, wx wy wz [rad/s, base] body rates,
//   q1..q6 [rad] arm joint positions, dq1..dq6 [rad/s] arm joint velocities.
// Control (10): f1..f4 [N] rotor thrusts along base z, rotor i placed as in Quadrotor
//   (1 at +y, 2 at -x, 3 at -y, 4 at +x, distance d), so that the base wrench is
//   force (0, 0, f1 + f2 + f3 + f4), torque (d (f1 - f3), d (f2 - f4), Cm/Cf (f1 - f2 + f3 - f4));
//   tau1..tau6 [N m] arm joint torques.
//
// Rigid-body dynamics of the floating base plus the arm, M(q) a + b(q, nu) = tau, in the
// generalized velocity nu = [w_b (3), v_b = R^T v (3), dq (6)] (the base's spatial velocity in
// base coordinates, angular first, then the joints). M: composite rigid body algorithm, plus
// J_mot K_red^2 on the arm joints' diagonal (motor and reducer inertia, the paper's M_mot);
// b: recursive Newton-Euler with gravity; a = M^-1 (tau - b) by an LDL^T factorization of the
// 12 x 12 M. The state derivative follows from a = [dw_b, dv_b, ddq]:
//   d(v)/dt = R (dv_b + w_b x v_b) (the world acceleration of the base origin),
//   Euler-angle rates from the body rates as in Quadrotor (singular at pitch = +-pi/2 only).
// The base body is the carrier (m_q at the base origin, J_q = diag(Jxx, Jyy, Jzz) about it) plus
// every link fixed to the arm's root (the UR5's base_link, 4 kg). The external force
// (fx_ext, fy_ext, fz_ext) acts on the base origin, world frame. Cf and Cm enter only as Cm / Cf.
//
// Arm mount: [x y z roll pitch yaw] of the URDF root link in the base frame (ZYX as above).
// default_mount() = (0, 0, -0.2, pi, 0, 0): the root 0.2 m below the carrier's centre, turned
// upside down (its z axis pointing down), so the arm hangs under the carrier; at q = 0 the UR5 is
// stretched out horizontally along base +x, with tool0 at (0.81725, -0.19145, -0.194509).
//
// The URDF must describe a serial chain of exactly 6 moving joints (revolute, continuous or
// prismatic; fixed joints are merged into their parent body, mimic/floating/planar rejected).
// The single named point "end_effector" is the origin of the tip link (default "tool0").
//
// dynamics(), point_kinematics() and the other templates use only fixed-size arrays of S on the
// stack (no heap allocation) and compile with double, qtraj::Ad and qtraj::Ad2. With Ad2 a call
// uses about 0.4 MB of stack.
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

#include "models/model_traits.hpp"

namespace qtraj::models {

struct JointLimits {
  double lower = -std::numeric_limits<double>::infinity();     // rad (m for prismatic)
  double upper = std::numeric_limits<double>::infinity();
  double velocity = std::numeric_limits<double>::infinity();   // rad/s (m/s)
  double effort = std::numeric_limits<double>::infinity();     // N m (N)
};

namespace am_detail {

// 3-vectors and row-major 3x3 matrices as plain arrays; T and S may differ (double constants
// times AD scalars), results are S.
template <class S, class A, class B>
inline void cross(const A* a, const B* b, S* out) {
  out[0] = a[1] * b[2] - a[2] * b[1];
  out[1] = a[2] * b[0] - a[0] * b[2];
  out[2] = a[0] * b[1] - a[1] * b[0];
}
template <class S, class A, class B>
inline void mat_vec(const A* m, const B* v, S* out) {  // out = m v
  for (int i = 0; i < 3; ++i) out[i] = m[3 * i] * v[0] + m[3 * i + 1] * v[1] + m[3 * i + 2] * v[2];
}
template <class S, class A, class B>
inline void mat_t_vec(const A* m, const B* v, S* out) {  // out = m^T v
  for (int i = 0; i < 3; ++i) out[i] = m[i] * v[0] + m[3 + i] * v[1] + m[6 + i] * v[2];
}

// Spatial inertia about a frame's origin: mass m, first moment h = m c, rotational inertia I
// (row-major, symmetric) about the origin.
template <class T>
struct Inertia {
  T m;
  T h[3];
  T I[9];
};

// [n; f] = I [w; v] = [I w + h x v; m v - h x w]
template <class S, class T>
inline void inertia_times(const Inertia<T>& in, const S* w, const S* v, S* n, S* f) {
  S hv[3], hw[3];
  cross(in.h, v, hv);
  cross(in.h, w, hw);
  mat_vec(in.I, w, n);
  for (int k = 0; k < 3; ++k) {
    n[k] += hv[k];
    f[k] = in.m * v[k] - hw[k];
  }
}

// Motion vector from parent to child coordinates: E = child_R_parent, r = child origin in the
// parent's coordinates: [E w; E (v - r x w)].
template <class S>
inline void motion_to_child(const S* E, const S* r, const S* w, const S* v, S* wc, S* vc) {
  S rw[3], d[3];
  cross(r, w, rw);
  for (int k = 0; k < 3; ++k) d[k] = v[k] - rw[k];
  mat_vec(E, w, wc);
  mat_vec(E, d, vc);
}

// Force vector from child to parent coordinates: [E^T n + r x E^T f; E^T f].
template <class S>
inline void force_to_parent(const S* E, const S* r, const S* n, const S* f, S* np, S* fp) {
  S rf[3];
  mat_t_vec(E, f, fp);
  mat_t_vec(E, n, np);
  cross(r, fp, rf);
  for (int k = 0; k < 3; ++k) np[k] += rf[k];
}

// parent += inertia of the child body expressed in the parent's coordinates:
//   h_p = y + m r,  I_p = E^T I E - m (r r^T - |r|^2 1) - (y r^T + r y^T) + 2 (r.y) 1,  y = E^T h.
template <class S, class T>
inline void add_inertia_to_parent(const S* E, const S* r, const Inertia<T>& c, Inertia<S>& p) {
  S y[3], IE[9], rot[9];
  mat_t_vec(E, c.h, y);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      IE[3 * i + j] = c.I[3 * i] * E[j] + c.I[3 * i + 1] * E[3 + j] + c.I[3 * i + 2] * E[6 + j];
  for (int i = 0; i < 3; ++i)
    for (int j = i; j < 3; ++j)
      rot[3 * i + j] = E[i] * IE[j] + E[3 + i] * IE[3 + j] + E[6 + i] * IE[6 + j];
  const S rr = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
  const S ry = r[0] * y[0] + r[1] * y[1] + r[2] * y[2];
  for (int i = 0; i < 3; ++i) {
    for (int j = i; j < 3; ++j) {
      S v = rot[3 * i + j] - c.m * (r[i] * r[j]) - (y[i] * r[j] + r[i] * y[j]);
      if (i == j) v += c.m * rr + 2.0 * ry;
      p.I[3 * i + j] += v;
      if (j != i) p.I[3 * j + i] += v;
    }
  }
  for (int k = 0; k < 3; ++k) p.h[k] += y[k] + c.m * r[k];
  p.m += c.m;
}

// Solves A x = b in place (b <- x) for a symmetric positive definite N x N A by LDL^T (only the
// lower triangle is read; A is overwritten by L and D). Root-free, so any AD scalar works.
template <class S, int N>
inline void ldlt_solve(S (&A)[N][N], S* b) {
  S w[N];
  for (int j = 0; j < N; ++j) {
    for (int k = 0; k < j; ++k) w[k] = A[j][k] * A[k][k];
    S d = A[j][j];
    for (int k = 0; k < j; ++k) d -= A[j][k] * w[k];
    A[j][j] = d;
    const S inv = 1.0 / d;
    for (int i = j + 1; i < N; ++i) {
      S s = A[i][j];
      for (int k = 0; k < j; ++k) s -= A[i][k] * w[k];
      A[i][j] = s * inv;
    }
  }
  for (int i = 1; i < N; ++i)
    for (int k = 0; k < i; ++k) b[i] -= A[i][k] * b[k];
  for (int i = 0; i < N; ++i) b[i] = b[i] / A[i][i];
  for (int i = N - 2; i >= 0; --i)
    for (int k = i + 1; k < N; ++k) b[i] -= A[k][i] * b[k];
}

// R = Rz(yaw) Ry(pitch) Rx(roll), row-major, from rpy[3].
template <class S>
inline void rotation_zyx(const S* rpy, S* R) {
  using std::cos;
  using std::sin;
  const S cr = cos(rpy[0]), sr = sin(rpy[0]);
  const S cp = cos(rpy[1]), sp = sin(rpy[1]);
  const S cy = cos(rpy[2]), sy = sin(rpy[2]);
  R[0] = cy * cp;
  R[1] = cy * sp * sr - sy * cr;
  R[2] = cy * sp * cr + sy * sr;
  R[3] = sy * cp;
  R[4] = sy * sp * sr + cy * cr;
  R[5] = sy * sp * cr - cy * sr;
  R[6] = -sp;
  R[7] = cp * sr;
  R[8] = cp * cr;
}

}  // namespace am_detail

class AerialManipulator {
 public:
  static constexpr int nx = 24;
  static constexpr int nu = 10;
  static constexpr int kJoints = 6;
  static constexpr int nv = 6 + kJoints;  // generalized velocity [w_b, v_b, dq]
  static constexpr bool kHasPointKinematics = true;
  static constexpr double kThrustMin = 0.0;    // N, per rotor (the paper's appendix)
  static constexpr double kThrustMax = 200.0;  // N
  enum Param {
    kCarrierMass, kJxx, kJyy, kJzz, kArm, kCf, kCm, kJmot, kKred, kGravityParam, kFx, kFy, kFz,
    kNumParams
  };
  using Mount = std::array<double, 6>;  // x y z [m] roll pitch yaw [rad] of the arm root in the base

  static Mount default_mount();          // (0, 0, -0.2, pi, 0, 0)
  static std::string default_urdf_path();  // QTRAJ_SOURCE_DIR "/models/urdf/ur5.urdf"

  // Reads the arm from `urdf_path`. Throws std::runtime_error with a message naming the file and
  // the problem (unreadable URDF, not a serial chain of 6 moving joints, no tip link, ...).
  explicit AerialManipulator(const std::string& urdf_path = default_urdf_path(),
                             const Mount& mount = default_mount(),
                             const std::string& tip_link = "tool0");
  // Non-throwing variant: nullptr and *error set on failure.
  static std::shared_ptr<const AerialManipulator> load(const std::string& urdf_path,
                                                        const Mount& mount, std::string* error,
                                                        const std::string& tip_link = "tool0");

  const std::string& urdf_path() const { return urdf_path_; }
  const Mount& arm_mount() const { return mount_; }
  const std::string& tip_link() const { return tip_link_; }
  const std::vector<std::string>& joint_names() const { return joint_names_; }
  // Per joint (6), from the URDF; +-infinity where the URDF gives none (continuous joints,
  // missing or zero velocity/effort).
  const std::array<JointLimits, kJoints>& joint_limits() const { return limits_; }
  double joint_lower(int j) const { return limits_[j].lower; }
  double joint_upper(int j) const { return limits_[j].upper; }
  double joint_velocity_limit(int j) const { return limits_[j].velocity; }
  double joint_effort_limit(int j) const { return limits_[j].effort; }
  // Default bounds (24 / 10 entries): joint positions and velocities from the URDF, +-inf for the
  // base; thrusts in [kThrustMin, kThrustMax], joint torques within +-effort.
  void state_bounds(double* lower, double* upper) const;
  void control_bounds(double* lower, double* upper) const;

  const std::vector<std::string>& state_names() const;
  const std::vector<std::string>& control_names() const;
  const std::vector<ParameterInfo>& parameters() const { return parameters_; }
  std::vector<PointOutput> points() const { return {{"end_effector"}}; }

  // Mass of carrier and arm (p: kNumParams).
  double total_mass(const double* p) const { return p[kCarrierMass] + arm_mass_; }
  // Centre of mass of the whole system, world frame (x: 24, p: kNumParams, out: 3).
  void center_of_mass(const double* x, const double* p, double* out) const;

  // Position (world, 3 per point) of the tip link's origin (x: 24, p: kNumParams).
  void point_positions(const double* x, const double* p, double* out) const {
    double vel[3];
    point_kinematics(0, x, p, out, vel);
  }
  // Position and world velocity (3 each) of point i (0: end_effector).
  template <class S>
  void point_kinematics(int i, const S* x, const S* p, S* pos, S* vel) const;

  // At the origin, level, at rest, arm at q = 0.
  void hover_state(const double* p, double* x) const;
  // Controls (10) that hold hover_state(p) in exact static equilibrium: thrusts summing to
  // total_mass g - fz_ext, split so that their torques balance the arm's gravity moment (with the
  // default mount the arm's centre of mass is ahead of the carrier, so f2 < f4), and the joint
  // torques that hold the arm against gravity. Not clamped to the bounds.
  void hover_control(const double* p, double* u) const;

  // xdot = f(x, u, p, t): x 24, u 10, p kNumParams, xdot 24.
  template <class S>
  void dynamics(const S* x, const S* u, const S* p, const S& t, S* xdot) const;

  // Pieces of the dynamics in the coordinates of nu = [w_b, v_b, dq] (12), for tests and for
  // users who want them: nu from x (24); M (12 x 12, row-major, motor inertia included);
  // b (12, velocity products and gravity); tau (12, generalized forces of u (10) and fx_ext..).
  template <class S>
  void generalized_velocity(const S* x, S* v) const;
  template <class S>
  void mass_matrix(const S* x, const S* p, S* M) const;
  template <class S>
  void bias_forces(const S* x, const S* p, S* b) const;
  template <class S>
  void generalized_forces(const S* x, const S* u, const S* p, S* tau) const;

 private:
  struct Body {
    double E0[9];    // body_R_parent at q = 0, row-major (body z = joint axis)
    double r0[3];    // body origin in the parent body's coordinates
    bool prismatic;  // else revolute about body z
    am_detail::Inertia<double> inertia;  // in body coordinates, fixed children merged
  };
  template <class S>
  struct Transforms {
    S E[kJoints][9];  // body_R_parent at q
    S r[kJoints][3];  // body origin in parent coordinates
  };

  // Eigen's AutoDiffScalar cannot add two expressions whose derivative vectors differ in size (a
  // constant has none): every AD entry point first copies its inputs so that they, and every
  // constant made from `zero`, carry derivative vectors of the same size.
  template <class S>
  struct Sized {
    S zero;
    S x[nx];
    S u[nu];
    S p[kNumParams];
  };
  template <class S>
  static void make_sized(const S* x, const S* u, const S* p, Sized<S>& s);

  template <class S>
  void joint_transforms(const S* q, const S& zero, Transforms<S>& X) const;
  template <class S>
  void base_inertia(const S* p, const S& zero, am_detail::Inertia<S>& in) const;
  template <class S>
  void crba(const Transforms<S>& X, const S* p, const S& zero, S (&M)[nv][nv]) const;
  template <class S>
  void rnea_bias(const S* R, const S* v, const Transforms<S>& X, const S* p, const S& zero,
                 S* b) const;
  template <class S>
  void generalized_forces_impl(const S* R, const S* u, const S* p, S* tau) const;

  std::string urdf_path_;
  std::string tip_link_;
  Mount mount_{};
  std::vector<std::string> joint_names_;
  std::array<JointLimits, kJoints> limits_{};
  std::vector<ParameterInfo> parameters_;
  std::array<Body, kJoints> bodies_{};
  am_detail::Inertia<double> root_{};  // links fixed to the arm root, base coordinates
  double arm_mass_ = 0.0;              // root links + moving bodies
  int tip_body_ = kJoints;             // body (1..6, 0 = base) the tip link is fixed to
  double tip_p_[3] = {0.0, 0.0, 0.0};  // tip origin in that body's coordinates
};

// ---------------------------------------------------------------------------------------------

template <class S>
void AerialManipulator::make_sized(const S* x, const S* u, const S* p, Sized<S>& s) {
  if constexpr (std::is_same_v<S, double>) {
    s.zero = 0.0;
  } else {
    S acc = x[0];
    for (int i = 1; i < nx; ++i) acc = acc + x[i];
    if (u)
      for (int i = 0; i < nu; ++i) acc = acc + u[i];
    for (int i = 0; i < kNumParams; ++i) acc = acc + p[i];
    s.zero = 0.0 * acc;
  }
  for (int i = 0; i < nx; ++i) s.x[i] = x[i] + s.zero;
  for (int i = 0; i < nu; ++i) s.u[i] = u ? S(u[i] + s.zero) : s.zero;
  for (int i = 0; i < kNumParams; ++i) s.p[i] = p[i] + s.zero;
}

template <class S>
void AerialManipulator::joint_transforms(const S* q, const S& zero, Transforms<S>& X) const {
  using std::cos;
  using std::sin;
  for (int i = 0; i < kJoints; ++i) {
    const Body& B = bodies_[i];
    S* E = X.E[i];
    S* r = X.r[i];
    if (B.prismatic) {
      for (int k = 0; k < 9; ++k) E[k] = zero + B.E0[k];
      // the axis (body z) in parent coordinates is the third row of E0
      for (int k = 0; k < 3; ++k) r[k] = B.r0[k] + B.E0[6 + k] * q[i];
    } else {
      // E = Rz(q)^T E0
      const S c = cos(q[i]), s = sin(q[i]);
      for (int k = 0; k < 3; ++k) {
        E[k] = c * B.E0[k] + s * B.E0[3 + k];
        E[3 + k] = c * B.E0[3 + k] - s * B.E0[k];
        E[6 + k] = zero + B.E0[6 + k];
        r[k] = zero + B.r0[k];
      }
    }
  }
}

template <class S>
void AerialManipulator::base_inertia(const S* p, const S& zero, am_detail::Inertia<S>& in) const {
  in.m = p[kCarrierMass] + root_.m;
  for (int k = 0; k < 3; ++k) in.h[k] = zero + root_.h[k];
  for (int k = 0; k < 9; ++k) in.I[k] = zero + root_.I[k];
  in.I[0] += p[kJxx];
  in.I[4] += p[kJyy];
  in.I[8] += p[kJzz];
}

template <class S>
void AerialManipulator::crba(const Transforms<S>& X, const S* p, const S& zero,
                             S (&M)[nv][nv]) const {
  using am_detail::Inertia;
  Inertia<S> Ic[kJoints + 1];
  base_inertia(p, zero, Ic[0]);
  for (int i = 1; i <= kJoints; ++i) {
    const Inertia<double>& b = bodies_[i - 1].inertia;
    Ic[i].m = zero + b.m;
    for (int k = 0; k < 3; ++k) Ic[i].h[k] = zero + b.h[k];
    for (int k = 0; k < 9; ++k) Ic[i].I[k] = zero + b.I[k];
  }
  for (int i = kJoints; i >= 1; --i)
    am_detail::add_inertia_to_parent(X.E[i - 1], X.r[i - 1], Ic[i], Ic[i - 1]);

  // Base block: the composite inertia of the whole system, [I, h x; (h x)^T, m 1].
  const Inertia<S>& c = Ic[0];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      M[i][j] = c.I[3 * i + j];
      M[3 + i][3 + j] = i == j ? c.m : zero;
    }
  const S hx[9] = {zero, -c.h[2], c.h[1], c.h[2], zero, -c.h[0], -c.h[1], c.h[0], zero};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      M[i][3 + j] = hx[3 * i + j];
      M[3 + j][i] = hx[3 * i + j];
    }

  const S motor = p[kJmot] * p[kKred] * p[kKred];
  for (int i = 1; i <= kJoints; ++i) {
    // F = Ic_i S_i, carried towards the base; S_j^T F fills row/column i.
    S n[3], f[3];
    const Inertia<S>& ci = Ic[i];
    if (bodies_[i - 1].prismatic) {
      n[0] = ci.h[1];
      n[1] = -ci.h[0];
      n[2] = zero;
      f[0] = zero;
      f[1] = zero;
      f[2] = ci.m;
    } else {
      n[0] = ci.I[2];
      n[1] = ci.I[5];
      n[2] = ci.I[8];
      f[0] = -ci.h[1];
      f[1] = ci.h[0];
      f[2] = zero;
    }
    const int row = 5 + i;
    M[row][row] = (bodies_[i - 1].prismatic ? f[2] : n[2]) + motor;
    for (int j = i; j >= 1; --j) {
      S np[3], fp[3];
      am_detail::force_to_parent(X.E[j - 1], X.r[j - 1], n, f, np, fp);
      for (int k = 0; k < 3; ++k) {
        n[k] = np[k];
        f[k] = fp[k];
      }
      if (j - 1 >= 1) {
        const S mij = bodies_[j - 2].prismatic ? f[2] : n[2];
        M[row][5 + j - 1] = mij;
        M[5 + j - 1][row] = mij;
      }
    }
    for (int k = 0; k < 3; ++k) {
      M[k][row] = n[k];
      M[row][k] = n[k];
      M[3 + k][row] = f[k];
      M[row][3 + k] = f[k];
    }
  }
}

template <class S>
void AerialManipulator::rnea_bias(const S* R, const S* v, const Transforms<S>& X, const S* p,
                                  const S& zero, S* b) const {
  using am_detail::Inertia;
  // Spatial velocity, acceleration (gravity as a base acceleration, zero a), force per body.
  S w[kJoints + 1][3], vl[kJoints + 1][3], aw[kJoints + 1][3], al[kJoints + 1][3];
  S n[kJoints + 1][3], f[kJoints + 1][3];
  const S g = p[kGravityParam];
  for (int k = 0; k < 3; ++k) {
    w[0][k] = v[k];
    vl[0][k] = v[3 + k];
    aw[0][k] = zero;
    al[0][k] = g * R[6 + k];  // -R^T (0, 0, -g)
  }
  for (int i = 1; i <= kJoints; ++i) {
    const S* E = X.E[i - 1];
    const S* r = X.r[i - 1];
    const S dq = v[5 + i];
    am_detail::motion_to_child(E, r, w[i - 1], vl[i - 1], w[i], vl[i]);
    am_detail::motion_to_child(E, r, aw[i - 1], al[i - 1], aw[i], al[i]);
    // v_i += S dq;  a_i += v_i x (S dq)
    if (bodies_[i - 1].prismatic) {
      vl[i][2] += dq;
      // [w; v] x [0; z dq] = [0; w x z dq]
      al[i][0] += w[i][1] * dq;
      al[i][1] -= w[i][0] * dq;
    } else {
      w[i][2] += dq;
      // [w; v] x [z dq; 0] = [w x z dq; v x z dq]
      aw[i][0] += w[i][1] * dq;
      aw[i][1] -= w[i][0] * dq;
      al[i][0] += vl[i][1] * dq;
      al[i][1] -= vl[i][0] * dq;
    }
  }
  Inertia<S> I0;
  base_inertia(p, zero, I0);
  for (int i = 0; i <= kJoints; ++i) {
    // f_i = I a_i + v_i x* (I v_i),  [w; v] x* [n; f] = [w x n + v x f; w x f]
    S hn[3], hf[3], an[3], af[3], t1[3], t2[3], t3[3];
    if (i == 0) {
      am_detail::inertia_times(I0, w[0], vl[0], hn, hf);
      am_detail::inertia_times(I0, aw[0], al[0], an, af);
    } else {
      am_detail::inertia_times(bodies_[i - 1].inertia, w[i], vl[i], hn, hf);
      am_detail::inertia_times(bodies_[i - 1].inertia, aw[i], al[i], an, af);
    }
    am_detail::cross(w[i], hn, t1);
    am_detail::cross(vl[i], hf, t2);
    am_detail::cross(w[i], hf, t3);
    for (int k = 0; k < 3; ++k) {
      n[i][k] = an[k] + t1[k] + t2[k];
      f[i][k] = af[k] + t3[k];
    }
  }
  for (int i = kJoints; i >= 1; --i) {
    b[5 + i] = bodies_[i - 1].prismatic ? f[i][2] : n[i][2];
    S np[3], fp[3];
    am_detail::force_to_parent(X.E[i - 1], X.r[i - 1], n[i], f[i], np, fp);
    for (int k = 0; k < 3; ++k) {
      n[i - 1][k] += np[k];
      f[i - 1][k] += fp[k];
    }
  }
  for (int k = 0; k < 3; ++k) {
    b[k] = n[0][k];
    b[3 + k] = f[0][k];
  }
}

template <class S>
void AerialManipulator::generalized_forces_impl(const S* R, const S* u, const S* p, S* tau) const {
  const S d = p[kArm];
  const S k = p[kCm] / p[kCf];
  tau[0] = d * (u[0] - u[2]);
  tau[1] = d * (u[1] - u[3]);
  tau[2] = k * (u[0] - u[1] + u[2] - u[3]);
  const S F[3] = {p[kFx], p[kFy], p[kFz]};
  am_detail::mat_t_vec(R, F, tau + 3);
  tau[5] += u[0] + u[1] + u[2] + u[3];
  for (int j = 0; j < kJoints; ++j) tau[6 + j] = u[4 + j];
}

template <class S>
void AerialManipulator::generalized_velocity(const S* x, S* v) const {
  S R[9];
  am_detail::rotation_zyx(x + 3, R);
  for (int k = 0; k < 3; ++k) v[k] = x[9 + k];
  am_detail::mat_t_vec(R, x + 6, v + 3);
  for (int j = 0; j < kJoints; ++j) v[6 + j] = x[18 + j];
}

template <class S>
void AerialManipulator::mass_matrix(const S* x_in, const S* p_in, S* M) const {
  Sized<S> s;
  make_sized(x_in, static_cast<const S*>(nullptr), p_in, s);
  Transforms<S> X;
  joint_transforms(s.x + 12, s.zero, X);
  S A[nv][nv];
  crba(X, s.p, s.zero, A);
  for (int i = 0; i < nv; ++i)
    for (int j = 0; j < nv; ++j) M[nv * i + j] = A[i][j];
}

template <class S>
void AerialManipulator::bias_forces(const S* x_in, const S* p_in, S* b) const {
  Sized<S> s;
  make_sized(x_in, static_cast<const S*>(nullptr), p_in, s);
  S R[9], v[nv];
  am_detail::rotation_zyx(s.x + 3, R);
  generalized_velocity(s.x, v);
  Transforms<S> X;
  joint_transforms(s.x + 12, s.zero, X);
  rnea_bias(R, v, X, s.p, s.zero, b);
}

template <class S>
void AerialManipulator::generalized_forces(const S* x_in, const S* u_in, const S* p_in,
                                           S* tau) const {
  Sized<S> s;
  make_sized(x_in, u_in, p_in, s);
  S R[9];
  am_detail::rotation_zyx(s.x + 3, R);
  generalized_forces_impl(R, s.u, s.p, tau);
}

template <class S>
void AerialManipulator::dynamics(const S* x_in, const S* u_in, const S* p_in, const S& /*t*/,
                                 S* xdot) const {
  using std::cos;
  using std::sin;
  Sized<S> s;
  make_sized(x_in, u_in, p_in, s);
  const S* x = s.x;
  S R[9], v[nv];
  am_detail::rotation_zyx(x + 3, R);
  generalized_velocity(x, v);
  Transforms<S> X;
  joint_transforms(x + 12, s.zero, X);

  S M[nv][nv];
  crba(X, s.p, s.zero, M);
  S b[nv], a[nv];
  rnea_bias(R, v, X, s.p, s.zero, b);
  generalized_forces_impl(R, s.u, s.p, a);
  for (int i = 0; i < nv; ++i) a[i] -= b[i];
  am_detail::ldlt_solve(M, a);

  for (int k = 0; k < 3; ++k) xdot[k] = x[6 + k];
  // ZYX Euler rates from body rates.
  const S cr = cos(x[3]), sr = sin(x[3]);
  const S cp = cos(x[4]), sp = sin(x[4]);
  const S wy = x[10], wz = x[11];
  const S sw = sr * wy + cr * wz;
  xdot[3] = x[9] + sw * (sp / cp);
  xdot[4] = cr * wy - sr * wz;
  xdot[5] = sw / cp;
  // World acceleration of the base origin: R (dv_b + w_b x v_b).
  S wv[3], acc[3];
  am_detail::cross(v, v + 3, wv);
  for (int k = 0; k < 3; ++k) acc[k] = a[3 + k] + wv[k];
  am_detail::mat_vec(R, acc, xdot + 6);
  for (int k = 0; k < 3; ++k) xdot[9 + k] = a[k];
  for (int j = 0; j < kJoints; ++j) {
    xdot[12 + j] = x[18 + j];
    xdot[18 + j] = a[6 + j];
  }
}

template <class S>
void AerialManipulator::point_kinematics(int /*i*/, const S* x_in, const S* p_in, S* pos,
                                         S* vel) const {
  Sized<S> s;
  make_sized(x_in, static_cast<const S*>(nullptr), p_in, s);
  const S* x = s.x;
  const S& zero = s.zero;
  Transforms<S> X;
  joint_transforms(x + 12, zero, X);
  // Body frames in base coordinates: Rb (columns = body axes), ob (origin); joint axes za.
  const S one = zero + 1.0;
  S Rb[9] = {one, zero, zero, zero, one, zero, zero, zero, one};
  S ob[3] = {zero, zero, zero};
  S za[kJoints][3], oa[kJoints][3];
  for (int i = 0; i < tip_body_; ++i) {
    S d[3];
    am_detail::mat_vec(Rb, X.r[i], d);
    for (int k = 0; k < 3; ++k) ob[k] += d[k];
    S Rn[9];  // Rb E^T
    const S* E = X.E[i];
    for (int a = 0; a < 3; ++a)
      for (int c = 0; c < 3; ++c)
        Rn[3 * a + c] =
            Rb[3 * a] * E[3 * c] + Rb[3 * a + 1] * E[3 * c + 1] + Rb[3 * a + 2] * E[3 * c + 2];
    for (int k = 0; k < 9; ++k) Rb[k] = Rn[k];
    for (int k = 0; k < 3; ++k) {
      za[i][k] = Rb[3 * k + 2];
      oa[i][k] = ob[k];
    }
  }
  S pt[3];
  am_detail::mat_vec(Rb, tip_p_, pt);
  for (int k = 0; k < 3; ++k) pt[k] += ob[k];
  // Tip velocity relative to the base (base coordinates), plus the base's rotation.
  S vr[3];
  am_detail::cross(x + 9, pt, vr);
  for (int i = 0; i < tip_body_; ++i) {
    const S dq = x[18 + i];
    if (bodies_[i].prismatic) {
      for (int k = 0; k < 3; ++k) vr[k] += za[i][k] * dq;
    } else {
      S lever[3], c[3];
      for (int k = 0; k < 3; ++k) lever[k] = pt[k] - oa[i][k];
      am_detail::cross(za[i], lever, c);
      for (int k = 0; k < 3; ++k) vr[k] += c[k] * dq;
    }
  }
  S R[9], wp[3], wv[3];
  am_detail::rotation_zyx(x + 3, R);
  am_detail::mat_vec(R, pt, wp);
  am_detail::mat_vec(R, vr, wv);
  for (int k = 0; k < 3; ++k) {
    pos[k] = x[k] + wp[k];
    vel[k] = x[6 + k] + wv[k];
  }
}

}  // namespace qtraj::models
