#include "models/aerial_manipulator.hpp"

#include <cmath>
#include <filesystem>
#include <functional>
#include <stdexcept>

#include <urdf_model/model.h>
#include <urdf_parser/urdf_parser.h>

#ifndef QTRAJ_SOURCE_DIR
#error "QTRAJ_SOURCE_DIR must be defined for models/aerial_manipulator.cpp"
#endif

namespace qtraj::models {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();

// Rigid transform: R's columns are the child axes in parent coordinates, p the child origin.
struct Pose {
  double R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double p[3] = {0, 0, 0};
};

void mat_mul(const double* A, const double* B, double* C) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

Pose compose(const Pose& a, const Pose& b) {
  Pose c;
  mat_mul(a.R, b.R, c.R);
  am_detail::mat_vec(a.R, b.p, c.p);
  for (int k = 0; k < 3; ++k) c.p[k] += a.p[k];
  return c;
}

Pose from_urdf(const urdf::Pose& u) {
  Pose t;
  const double x = u.rotation.x, y = u.rotation.y, z = u.rotation.z, w = u.rotation.w;
  const double n = std::sqrt(x * x + y * y + z * z + w * w);
  const double qx = x / n, qy = y / n, qz = z / n, qw = w / n;
  t.R[0] = 1 - 2 * (qy * qy + qz * qz);
  t.R[1] = 2 * (qx * qy - qz * qw);
  t.R[2] = 2 * (qx * qz + qy * qw);
  t.R[3] = 2 * (qx * qy + qz * qw);
  t.R[4] = 1 - 2 * (qx * qx + qz * qz);
  t.R[5] = 2 * (qy * qz - qx * qw);
  t.R[6] = 2 * (qx * qz - qy * qw);
  t.R[7] = 2 * (qy * qz + qx * qw);
  t.R[8] = 1 - 2 * (qx * qx + qy * qy);
  t.p[0] = u.position.x;
  t.p[1] = u.position.y;
  t.p[2] = u.position.z;
  return t;
}

// A rotation taking e_z to the unit vector a (the smallest one).
void align_z(const double* a, double* A) {
  const double c = a[2];
  if (c > 1.0 - 1e-12) {
    const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int k = 0; k < 9; ++k) A[k] = I[k];
    return;
  }
  if (c < -1.0 + 1e-12) {  // pi about x
    const double F[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};
    for (int k = 0; k < 9; ++k) A[k] = F[k];
    return;
  }
  // Rodrigues about k = e_z x a / |e_z x a| by acos(c).
  const double kx = -a[1], ky = a[0];
  const double s = std::sqrt(kx * kx + ky * ky);
  const double ux = kx / s, uy = ky / s;
  const double v = 1.0 - c;
  A[0] = c + ux * ux * v;
  A[1] = ux * uy * v;
  A[2] = uy * s;
  A[3] = ux * uy * v;
  A[4] = c + uy * uy * v;
  A[5] = -ux * s;
  A[6] = -uy * s;
  A[7] = ux * s;
  A[8] = c;
}

// inertia += link inertial placed at pose T (link frame in body coordinates).
void merge_inertial(const urdf::Link& link, const Pose& T, am_detail::Inertia<double>& in) {
  if (!link.inertial) return;
  const urdf::Inertial& u = *link.inertial;
  const Pose c = compose(T, from_urdf(u.origin));
  const double Ic[9] = {u.ixx, u.ixy, u.ixz, u.ixy, u.iyy, u.iyz, u.ixz, u.iyz, u.izz};
  double RI[9], Rt[9], rot[9];
  mat_mul(c.R, Ic, RI);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Rt[3 * i + j] = c.R[3 * j + i];
  mat_mul(RI, Rt, rot);
  const double m = u.mass;
  const double pp = c.p[0] * c.p[0] + c.p[1] * c.p[1] + c.p[2] * c.p[2];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      in.I[3 * i + j] += rot[3 * i + j] + m * ((i == j ? pp : 0.0) - c.p[i] * c.p[j]);
  for (int k = 0; k < 3; ++k) in.h[k] += m * c.p[k];
  in.m += m;
}

}  // namespace

AerialManipulator::Mount AerialManipulator::default_mount() { return {0.0, 0.0, -0.2, kPi, 0.0, 0.0}; }

std::string AerialManipulator::default_urdf_path() {
  // An installed program (<prefix>/bin/qtraj-worker) reads the installed copy,
  // <prefix>/share/qtraj/models/urdf/ur5.urdf (cmake --install); a build, the source tree's.
  static const std::string path = [] {
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
    if (!ec) {
      const fs::path installed = exe.parent_path().parent_path() / "share/qtraj/models/urdf/ur5.urdf";
      if (fs::is_regular_file(installed, ec)) return installed.string();
    }
    return std::string(QTRAJ_SOURCE_DIR) + "/models/urdf/ur5.urdf";
  }();
  return path;
}

std::shared_ptr<const AerialManipulator> AerialManipulator::load(const std::string& urdf_path,
                                                                  const Mount& mount,
                                                                  std::string* error,
                                                                  const std::string& tip_link) {
  try {
    return std::make_shared<const AerialManipulator>(urdf_path, mount, tip_link);
  } catch (const std::exception& e) {
    if (error) *error = e.what();
    return nullptr;
  }
}

AerialManipulator::AerialManipulator(const std::string& urdf_path, const Mount& mount,
                                     const std::string& tip_link)
    : urdf_path_(urdf_path), tip_link_(tip_link), mount_(mount) {
  auto fail = [&](const std::string& what) {
    throw std::runtime_error("aerial_manipulator: " + urdf_path + ": " + what);
  };
  for (double v : mount)
    if (!std::isfinite(v)) fail("the arm mount has a non-finite entry");

  parameters_ = {
      {"m_q", 40.0, "kg", "carrier mass (centre of mass at the base frame origin)"},
      {"Jxx", 10.0, "kg m^2", "carrier inertia about base x"},
      {"Jyy", 10.0, "kg m^2", "carrier inertia about base y"},
      {"Jzz", 20.0, "kg m^2", "carrier inertia about base z"},
      {"d", 1.0, "m", "distance from the base origin to a rotor"},
      {"Cf", 6.6e-5, "N s^2", "thrust coefficient (only Cm / Cf enters: yaw torque per newton)"},
      {"Cm", 1e-6, "N m s^2", "drag torque coefficient"},
      {"J_mot", 5e-6, "kg m^2", "arm motor rotor inertia"},
      {"K_red", 250.0, "", "arm reducer ratio (J_mot K_red^2 added to each joint's inertia)"},
      {"gravity", kGravity, "m/s^2", "gravitational acceleration (world -z)"},
      {"fx_ext", 0.0, "N", "external force on the base origin, world x"},
      {"fy_ext", 0.0, "N", "external force on the base origin, world y"},
      {"fz_ext", 0.0, "N", "external force on the base origin, world z"},
  };

  urdf::ModelInterfaceSharedPtr model = urdf::parseURDFFile(urdf_path);
  if (!model) fail("cannot read or parse the URDF");
  urdf::LinkConstSharedPtr root = model->getRoot();
  if (!root) fail("the URDF has no root link");

  Pose T_mount;
  {
    const Mount& m = mount;
    double rpy[3] = {m[3], m[4], m[5]};
    am_detail::rotation_zyx(rpy, T_mount.R);
    for (int k = 0; k < 3; ++k) T_mount.p[k] = m[k];
  }

  int n_bodies = 0;
  bool tip_found = false;
  std::function<void(const urdf::Link&, int, const Pose&)> walk = [&](const urdf::Link& link,
                                                                       int body, const Pose& T) {
    merge_inertial(link, T, body == 0 ? root_ : bodies_[body - 1].inertia);
    if (link.name == tip_link_) {
      tip_found = true;
      tip_body_ = body;
      for (int k = 0; k < 3; ++k) tip_p_[k] = T.p[k];
    }
    for (const auto& joint : link.child_joints) {
      const urdf::LinkConstSharedPtr child = model->getLink(joint->child_link_name);
      if (!child) fail("joint '" + joint->name + "' names an unknown child link");
      if (joint->mimic) fail("joint '" + joint->name + "': mimic joints are not supported");
      const Pose T_joint = compose(T, from_urdf(joint->parent_to_joint_origin_transform));
      if (joint->type == urdf::Joint::FIXED) {
        walk(*child, body, T_joint);
        continue;
      }
      const bool revolute =
          joint->type == urdf::Joint::REVOLUTE || joint->type == urdf::Joint::CONTINUOUS;
      if (!revolute && joint->type != urdf::Joint::PRISMATIC)
        fail("joint '" + joint->name + "': only revolute, continuous, prismatic and fixed joints");
      if (body != n_bodies)
        fail("joint '" + joint->name + "' branches the chain: the arm must be a serial chain");
      if (n_bodies == kJoints) fail("more than 6 moving joints");
      const int k = n_bodies++;
      double a[3] = {joint->axis.x, joint->axis.y, joint->axis.z};
      const double na = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
      if (!(na > 0.0)) fail("joint '" + joint->name + "' has a zero axis");
      for (double& c : a) c /= na;
      double A[9];
      align_z(a, A);
      // Body frame: the joint frame turned so that its z is the joint axis.
      double Rrel[9];
      mat_mul(T_joint.R, A, Rrel);
      Body& B = bodies_[k];
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) B.E0[3 * i + j] = Rrel[3 * j + i];
      for (int i = 0; i < 3; ++i) B.r0[i] = T_joint.p[i];
      B.prismatic = !revolute;
      B.inertia = am_detail::Inertia<double>{};
      joint_names_.push_back(joint->name);
      JointLimits lim;
      if (joint->limits) {
        if (joint->type != urdf::Joint::CONTINUOUS) {
          lim.lower = joint->limits->lower;
          lim.upper = joint->limits->upper;
          if (!(lim.lower <= lim.upper))
            fail("joint '" + joint->name + "': lower limit above upper limit");
        }
        if (joint->limits->velocity > 0.0) lim.velocity = joint->limits->velocity;
        if (joint->limits->effort > 0.0) lim.effort = joint->limits->effort;
      }
      limits_[k] = lim;
      Pose T_child;  // link frame in body coordinates: axes A^T
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) T_child.R[3 * i + j] = A[3 * j + i];
      walk(*child, k + 1, T_child);
    }
  };
  walk(*root, 0, T_mount);

  if (n_bodies != kJoints)
    fail("the arm has " + std::to_string(n_bodies) + " moving joints, 6 are needed");
  if (!tip_found) fail("no link named '" + tip_link_ + "' (the end effector)");
  arm_mass_ = root_.m;
  for (const Body& b : bodies_) arm_mass_ += b.inertia.m;
  if (!(arm_mass_ >= 0.0) || !std::isfinite(arm_mass_)) fail("invalid link masses");
}

const std::vector<std::string>& AerialManipulator::state_names() const {
  static const std::vector<std::string> n{
      "x",  "y",  "z",  "roll", "pitch", "yaw", "vx",  "vy",  "vz",  "wx",  "wy",  "wz",
      "q1", "q2", "q3", "q4",   "q5",    "q6",  "dq1", "dq2", "dq3", "dq4", "dq5", "dq6"};
  return n;
}

const std::vector<std::string>& AerialManipulator::control_names() const {
  static const std::vector<std::string> n{"f1",   "f2",   "f3",   "f4",   "tau1",
                                          "tau2", "tau3", "tau4", "tau5", "tau6"};
  return n;
}

void AerialManipulator::state_bounds(double* lower, double* upper) const {
  for (int i = 0; i < 12; ++i) {
    lower[i] = -kInf;
    upper[i] = kInf;
  }
  for (int j = 0; j < kJoints; ++j) {
    lower[12 + j] = limits_[j].lower;
    upper[12 + j] = limits_[j].upper;
    lower[18 + j] = -limits_[j].velocity;
    upper[18 + j] = limits_[j].velocity;
  }
}

void AerialManipulator::control_bounds(double* lower, double* upper) const {
  for (int i = 0; i < 4; ++i) {
    lower[i] = kThrustMin;
    upper[i] = kThrustMax;
  }
  for (int j = 0; j < kJoints; ++j) {
    lower[4 + j] = -limits_[j].effort;
    upper[4 + j] = limits_[j].effort;
  }
}

void AerialManipulator::center_of_mass(const double* x, const double* p, double* out) const {
  Transforms<double> X;
  joint_transforms(x + 12, 0.0, X);
  am_detail::Inertia<double> Ic[kJoints + 1];
  base_inertia(p, 0.0, Ic[0]);
  for (int i = 1; i <= kJoints; ++i) Ic[i] = bodies_[i - 1].inertia;
  for (int i = kJoints; i >= 1; --i)
    am_detail::add_inertia_to_parent(X.E[i - 1], X.r[i - 1], Ic[i], Ic[i - 1]);
  double c[3], R[9], w[3];
  for (int k = 0; k < 3; ++k) c[k] = Ic[0].h[k] / Ic[0].m;
  am_detail::rotation_zyx(x + 3, R);
  am_detail::mat_vec(R, c, w);
  for (int k = 0; k < 3; ++k) out[k] = x[k] + w[k];
}

void AerialManipulator::hover_state(const double* /*p*/, double* x) const {
  for (int i = 0; i < nx; ++i) x[i] = 0.0;
}

void AerialManipulator::hover_control(const double* p, double* u) const {
  double x[nx], b[nv];
  hover_state(p, x);
  bias_forces(x, p, b);  // at rest: the generalized gravity forces to balance
  // Rotor wrench = b_base minus the external force: F along z, torques (nx, ny, nz).
  const double F = b[5] - p[kFz];
  const double d = p[kArm];
  const double k = p[kCm] / p[kCf];
  const double s13 = 0.5 * (F + b[2] / k), s24 = 0.5 * (F - b[2] / k);
  const double d13 = b[0] / d, d24 = b[1] / d;
  u[0] = 0.5 * (s13 + d13);
  u[2] = 0.5 * (s13 - d13);
  u[1] = 0.5 * (s24 + d24);
  u[3] = 0.5 * (s24 - d24);
  for (int j = 0; j < kJoints; ++j) u[4 + j] = b[6 + j];
}

}  // namespace qtraj::models
