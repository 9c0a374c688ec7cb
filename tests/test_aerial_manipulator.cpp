// The aerial manipulator against an independent reference: KDL (orocos-kdl), with the chain built
// from the same URDF through urdfdom (as kdl_parser would), and a second UR5 built directly in the
// corrected ROS-Industrial frames from shared/ur5-parameters.md (checks the URDF's conversion).
// Floating base in KDL: 6 virtual joints (x, y, z prismatic, then yaw, pitch, roll revolute) with
// the carrier's inertia on the last one; the model's generalized velocity nu = [w_b, v_b, dq] is
// related to KDL's X' = [p', yaw', pitch', roll', dq] by nu = T(X) X'.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <kdl/chain.hpp>
#include <kdl/chaindynparam.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainfksolvervel_recursive.hpp>
#include <kdl/chainidsolver_recursive_newton_euler.hpp>
#include <kdl/frames.hpp>
#include <kdl/jntspaceinertiamatrix.hpp>
#include <urdf_model/model.h>
#include <urdf_parser/urdf_parser.h>

#include "models/aerial_manipulator.hpp"
#include "solver/autodiff.hpp"
#include "solver/model_registry.hpp"

using qtraj::Ad;
using qtraj::Ad2;
using qtraj::models::AerialManipulator;

namespace {

using Vec = Eigen::VectorXd;
using Mat = Eigen::MatrixXd;
constexpr double kPi = 3.14159265358979323846;
constexpr int kNx = AerialManipulator::nx;
constexpr int kNu = AerialManipulator::nu;
constexpr int kNp = AerialManipulator::kNumParams;

const std::string& urdf_path() {
  static const std::string p = std::string(QTRAJ_SOURCE_DIR) + "/models/urdf/ur5.urdf";
  return p;
}

Vec default_params(const AerialManipulator& m) {
  Vec p(kNp);
  for (int i = 0; i < kNp; ++i) p[i] = m.parameters()[i].default_value;
  return p;
}

// ------------------------------------------------------------------ KDL from urdfdom, by hand

KDL::Frame to_kdl(const urdf::Pose& p) {
  return KDL::Frame(KDL::Rotation::Quaternion(p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w),
                    KDL::Vector(p.position.x, p.position.y, p.position.z));
}

KDL::RigidBodyInertia to_kdl(const urdf::InertialSharedPtr& i) {
  if (!i) return KDL::RigidBodyInertia::Zero();
  const KDL::Frame o = to_kdl(i->origin);
  const KDL::RotationalInertia ic(i->ixx, i->iyy, i->izz, i->ixy, i->ixz, i->iyz);
  // as kdl_parser: rotate the inertia about the centre of mass, then place it
  const KDL::RigidBodyInertia rotated = o.M * KDL::RigidBodyInertia(0.0, KDL::Vector::Zero(), ic);
  return KDL::RigidBodyInertia(i->mass, o.p, rotated.getRotationalInertia());
}

// A URDF-style segment: joint about `axis` (child coordinates) at `origin` (parent -> child).
KDL::Segment urdf_segment(const std::string& name, const KDL::Frame& origin, const KDL::Vector& axis,
                          bool moving, const KDL::RigidBodyInertia& inertia) {
  const KDL::Joint j = moving ? KDL::Joint(name + "_joint", origin.p, origin.M * axis, KDL::Joint::RotAxis)
                              : KDL::Joint(name + "_joint", KDL::Joint::None);
  return KDL::Segment(name, j, origin, inertia);
}

// Segments from `root` (exclusive) to `tip` of the URDF, appended to `chain`.
void append_urdf_chain(const urdf::ModelInterface& model, const std::string& root,
                       const std::string& tip, KDL::Chain& chain) {
  std::vector<urdf::LinkConstSharedPtr> path;
  for (urdf::LinkConstSharedPtr l = model.getLink(tip); l && l->name != root; l = l->getParent())
    path.push_back(l);
  std::reverse(path.begin(), path.end());
  for (const auto& l : path) {
    const urdf::Joint& j = *l->parent_joint;
    const bool moving = j.type != urdf::Joint::FIXED;
    chain.addSegment(urdf_segment(l->name, to_kdl(j.parent_to_joint_origin_transform),
                                  KDL::Vector(j.axis.x, j.axis.y, j.axis.z), moving,
                                  to_kdl(l->inertial)));
  }
}

urdf::ModelInterfaceSharedPtr ur5_urdf() {
  static urdf::ModelInterfaceSharedPtr m = urdf::parseURDFFile(urdf_path());
  return m;
}

// Fixed-base arm: base_link -> tool0.
KDL::Chain arm_chain() {
  KDL::Chain c;
  append_urdf_chain(*ur5_urdf(), "base_link", "tool0", c);
  return c;
}

// Floating base: x y z prismatic, yaw pitch roll revolute (R = Rz Ry Rx), carrier + arm root on
// the last virtual link, then the mount and the arm.
KDL::Chain floating_chain(const AerialManipulator& m, const Vec& p) {
  KDL::Chain c;
  c.addSegment(KDL::Segment("tx", KDL::Joint("tx", KDL::Joint::TransX)));
  c.addSegment(KDL::Segment("ty", KDL::Joint("ty", KDL::Joint::TransY)));
  c.addSegment(KDL::Segment("tz", KDL::Joint("tz", KDL::Joint::TransZ)));
  c.addSegment(KDL::Segment("rz", KDL::Joint("rz", KDL::Joint::RotZ)));
  c.addSegment(KDL::Segment("ry", KDL::Joint("ry", KDL::Joint::RotY)));
  const KDL::RigidBodyInertia carrier(
      p[AerialManipulator::kCarrierMass], KDL::Vector::Zero(),
      KDL::RotationalInertia(p[AerialManipulator::kJxx], p[AerialManipulator::kJyy],
                             p[AerialManipulator::kJzz], 0, 0, 0));
  c.addSegment(KDL::Segment("rx", KDL::Joint("rx", KDL::Joint::RotX), KDL::Frame::Identity(), carrier));
  const auto& mt = m.arm_mount();
  const KDL::Frame mount(KDL::Rotation::RPY(mt[3], mt[4], mt[5]), KDL::Vector(mt[0], mt[1], mt[2]));
  c.addSegment(KDL::Segment("base_link", KDL::Joint("mount", KDL::Joint::None), mount,
                            to_kdl(ur5_urdf()->getRoot()->inertial)));
  append_urdf_chain(*ur5_urdf(), "base_link", "tool0", c);
  return c;
}

// The same UR5 in the corrected ROS-Industrial frames (DH-style z axes, base turned by pi), with
// that table's centres of mass, inertia-frame rotations and cylinder inertias, straight from
// shared/ur5-parameters.md.
KDL::Chain ros_industrial_chain() {
  auto cyl = [](double m, double ixx, double izz, KDL::Vector com, KDL::Rotation rot) {
    const KDL::RigidBodyInertia r = rot * KDL::RigidBodyInertia(0.0, KDL::Vector::Zero(),
                                                                KDL::RotationalInertia(ixx, ixx, izz, 0, 0, 0));
    return KDL::RigidBodyInertia(m, com, r.getRotationalInertia());
  };
  const KDL::Rotation I = KDL::Rotation::Identity();
  const KDL::Rotation Ry90 = KDL::Rotation::RPY(0, kPi / 2, 0);
  const KDL::Vector z(0, 0, 1);
  const double d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823;
  KDL::Chain c;
  c.addSegment(KDL::Segment("base_link_inertia", KDL::Joint(KDL::Joint::None),
                            KDL::Frame(KDL::Rotation::RPY(0, 0, kPi)),
                            cyl(4.0, 0.00443333156, 0.0072, KDL::Vector::Zero(), I)));
  c.addSegment(urdf_segment("shoulder", KDL::Frame(KDL::Vector(0, 0, d1)), z, true,
                            cyl(3.7, 0.0149723523, 0.01040625, KDL::Vector::Zero(), I)));
  c.addSegment(urdf_segment("upper_arm", KDL::Frame(KDL::Rotation::RPY(kPi / 2, 0, 0)), z, true,
                            cyl(8.393, 0.133885782, 0.0151074, KDL::Vector(-0.2125, 0, 0.136), Ry90)));
  c.addSegment(urdf_segment("forearm", KDL::Frame(KDL::Vector(a2, 0, 0)), z, true,
                            cyl(2.275, 0.031216791, 0.004095, KDL::Vector(-0.196125, 0, 0.0165), Ry90)));
  c.addSegment(urdf_segment("wrist_1", KDL::Frame(KDL::Vector(a3, 0, d4)), z, true,
                            cyl(1.219, 0.00201388878, 0.0021942, KDL::Vector::Zero(), I)));
  c.addSegment(urdf_segment("wrist_2", KDL::Frame(KDL::Rotation::RPY(kPi / 2, 0, 0), KDL::Vector(0, -d5, 0)),
                            z, true, cyl(1.219, 0.00183103885, 0.0021942, KDL::Vector::Zero(), I)));
  c.addSegment(urdf_segment("wrist_3", KDL::Frame(KDL::Rotation::RPY(kPi / 2, kPi, kPi), KDL::Vector(0, d6, 0)),
                            z, true,
                            cyl(0.1879, 8.06247261e-05, 0.000132117187, KDL::Vector(0, 0, -0.01525), I)));
  c.addSegment(KDL::Segment("flange", KDL::Joint(KDL::Joint::None),
                            KDL::Frame(KDL::Rotation::RPY(0, -kPi / 2, -kPi / 2))));
  c.addSegment(KDL::Segment("tool0", KDL::Joint(KDL::Joint::None),
                            KDL::Frame(KDL::Rotation::RPY(kPi / 2, 0, kPi / 2))));
  return c;
}

KDL::JntArray jnt(const Vec& v) {
  KDL::JntArray a(static_cast<unsigned>(v.size()));
  for (int i = 0; i < v.size(); ++i) a(i) = v[i];
  return a;
}
Vec vec(const KDL::JntArray& a) {
  Vec v(a.rows());
  for (unsigned i = 0; i < a.rows(); ++i) v[i] = a(i);
  return v;
}

// ------------------------------------------------------------------ coordinates

Eigen::Matrix3d rotation(double r, double p, double y) {
  return (Eigen::AngleAxisd(y, Eigen::Vector3d::UnitZ()) * Eigen::AngleAxisd(p, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(r, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

// w_b = W(roll, pitch) [yaw', pitch', roll'] (KDL's joint order).
Eigen::Matrix3d euler_to_body(double r, double p) {
  Eigen::Matrix3d W;
  W << -std::sin(p), 0, 1,
       std::cos(p) * std::sin(r), std::cos(r), 0,
       std::cos(p) * std::cos(r), -std::sin(r), 0;
  return W;
}
// W' e' for e' = [yaw', pitch', roll'].
Eigen::Vector3d euler_to_body_dot(double r, double p, const Eigen::Vector3d& e) {
  const double yd = e[0], pd = e[1], rd = e[2];
  const double sr = std::sin(r), cr = std::cos(r), sp = std::sin(p), cp = std::cos(p);
  const Eigen::Vector3d dyaw(-cp * pd, -sp * pd * sr + cp * cr * rd, -sp * pd * cr - cp * sr * rd);
  const Eigen::Vector3d dpitch(0, -sr * rd, -cr * rd);
  return dyaw * yd + dpitch * pd;
}

struct KdlState {
  Vec q, qd;  // 12: x y z yaw pitch roll q1..q6
  Mat T;      // nu = T qd
  Vec Tdot_qd;
};

KdlState to_kdl_state(const Vec& x) {
  KdlState s;
  s.q.resize(12);
  s.qd.resize(12);
  const double r = x[3], p = x[4], y = x[5];
  const Eigen::Matrix3d R = rotation(r, p, y);
  const Eigen::Matrix3d W = euler_to_body(r, p);
  const Eigen::Vector3d w = x.segment<3>(9);
  const Eigen::Vector3d e = W.lu().solve(w);
  s.q << x.head<3>(), y, p, r, x.segment<6>(12);
  s.qd << x.segment<3>(6), e, x.segment<6>(18);
  s.T = Mat::Zero(12, 12);
  s.T.block<3, 3>(0, 3) = W;
  s.T.block<3, 3>(3, 0) = R.transpose();
  s.T.block<6, 6>(6, 6).setIdentity();
  const Eigen::Vector3d vb = R.transpose() * x.segment<3>(6);
  s.Tdot_qd = Vec::Zero(12);
  s.Tdot_qd.head<3>() = euler_to_body_dot(r, p, e);
  s.Tdot_qd.segment<3>(3) = -w.cross(vb);
  return s;
}

Vec random_state(std::mt19937& rng) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Vec x(kNx);
  for (int i = 0; i < 3; ++i) x[i] = 3.0 * U(rng);
  for (int i = 3; i < 6; ++i) x[i] = 1.2 * U(rng);
  for (int i = 6; i < 12; ++i) x[i] = 1.5 * U(rng);
  for (int i = 12; i < 18; ++i) x[i] = kPi * U(rng);
  for (int i = 18; i < 24; ++i) x[i] = 2.0 * U(rng);
  return x;
}

Vec random_control(std::mt19937& rng) {
  std::uniform_real_distribution<double> U(0.0, 1.0);
  Vec u(kNu);
  for (int i = 0; i < 4; ++i) u[i] = 200.0 * U(rng);
  for (int i = 4; i < 10; ++i) u[i] = 60.0 * (2.0 * U(rng) - 1.0);
  return u;
}

Vec random_params(const AerialManipulator& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  Vec p = default_params(m);
  p[AerialManipulator::kFx] = 20.0 * U(rng);
  p[AerialManipulator::kFy] = 20.0 * U(rng);
  p[AerialManipulator::kFz] = 20.0 * U(rng);
  return p;
}

Mat model_mass(const AerialManipulator& m, const Vec& x, const Vec& p) {
  Eigen::Matrix<double, 12, 12, Eigen::RowMajor> M;
  m.mass_matrix(x.data(), p.data(), M.data());
  return M;
}
Vec model_bias(const AerialManipulator& m, const Vec& x, const Vec& p) {
  Vec b(12);
  m.bias_forces(x.data(), p.data(), b.data());
  return b;
}
Vec model_xdot(const AerialManipulator& m, const Vec& x, const Vec& u, const Vec& p) {
  Vec xd(kNx);
  m.dynamics(x.data(), u.data(), p.data(), 0.0, xd.data());
  return xd;
}

// Variable scale for central differences: |z| for the small parameters (Cf = 6.6e-5, Cm = 1e-6,
// J_mot = 5e-6), else max(1, |z|). Derivatives are compared in the scaled variable z / scale.
double fd_scale(double z) { return std::abs(z) > 0.0 && std::abs(z) < 1e-2 ? std::abs(z) : std::max(1.0, std::abs(z)); }
double fd_step(double z) { return 1e-6 * fd_scale(z); }

double rel_err(const Mat& a, const Mat& b) { return (a - b).cwiseAbs().maxCoeff() / (1.0 + b.cwiseAbs().maxCoeff()); }

// ------------------------------------------------------------------ tests

TEST(AerialManipulator, DimensionsNamesParameters) {
  const AerialManipulator m(urdf_path());
  EXPECT_EQ(static_cast<int>(m.state_names().size()), kNx);
  EXPECT_EQ(static_cast<int>(m.control_names().size()), kNu);
  EXPECT_EQ(static_cast<int>(m.parameters().size()), kNp);
  EXPECT_EQ(m.state_names()[12], "q1");
  EXPECT_EQ(m.state_names()[23], "dq6");
  EXPECT_EQ(m.control_names()[0], "f1");
  EXPECT_EQ(m.control_names()[9], "tau6");
  const std::vector<std::string> names{"m_q", "Jxx", "Jyy", "Jzz", "d", "Cf", "Cm",
                                       "J_mot", "K_red", "gravity", "fx_ext", "fy_ext", "fz_ext"};
  for (int i = 0; i < kNp; ++i) EXPECT_EQ(m.parameters()[i].name, names[i]);
  ASSERT_EQ(m.points().size(), 1u);
  EXPECT_EQ(m.points()[0].name, "end_effector");
  EXPECT_EQ(m.joint_names()[0], "shoulder_pan_joint");
  EXPECT_EQ(m.joint_names()[5], "wrist_3_joint");
  const Vec p = default_params(m);
  EXPECT_NEAR(m.total_mass(p.data()), 40.0 + 4.0 + 16.9939, 1e-12);
}

TEST(AerialManipulator, JointLimitsFromUrdf) {
  const AerialManipulator m(urdf_path());
  EXPECT_DOUBLE_EQ(m.joint_lower(2), -kPi);
  EXPECT_DOUBLE_EQ(m.joint_upper(2), kPi);
  EXPECT_DOUBLE_EQ(m.joint_lower(0), -2 * kPi);
  for (int j = 0; j < 6; ++j) EXPECT_DOUBLE_EQ(m.joint_velocity_limit(j), kPi);
  for (int j = 0; j < 3; ++j) EXPECT_DOUBLE_EQ(m.joint_effort_limit(j), 150.0);
  for (int j = 3; j < 6; ++j) EXPECT_DOUBLE_EQ(m.joint_effort_limit(j), 28.0);
  double xl[kNx], xu[kNx], ul[kNu], uu[kNu];
  m.state_bounds(xl, xu);
  m.control_bounds(ul, uu);
  EXPECT_TRUE(std::isinf(xl[0]) && xl[0] < 0);
  EXPECT_DOUBLE_EQ(xu[14], kPi);
  EXPECT_DOUBLE_EQ(xl[20], -kPi);
  EXPECT_DOUBLE_EQ(ul[0], 0.0);
  EXPECT_DOUBLE_EQ(uu[3], 200.0);
  EXPECT_DOUBLE_EQ(uu[4], 150.0);
  EXPECT_DOUBLE_EQ(ul[9], -28.0);
}

TEST(AerialManipulator, BadUrdfIsReported) {
  std::string err;
  EXPECT_EQ(AerialManipulator::load("/nonexistent/arm.urdf", AerialManipulator::default_mount(), &err), nullptr);
  EXPECT_NE(err.find("/nonexistent/arm.urdf"), std::string::npos) << err;
  err.clear();
  EXPECT_EQ(AerialManipulator::load(urdf_path(), AerialManipulator::default_mount(), &err, "no_such_link"),
            nullptr);
  EXPECT_NE(err.find("no_such_link"), std::string::npos) << err;
}

TEST(AerialManipulator, ForwardKinematicsAtZero) {
  const AerialManipulator m(urdf_path(), {0, 0, 0, 0, 0, 0});
  const Vec p = default_params(m);
  Vec x = Vec::Zero(kNx);
  double pos[3];
  m.point_positions(x.data(), p.data(), pos);
  EXPECT_NEAR(pos[0], 0.81725, 1e-12);
  EXPECT_NEAR(pos[1], 0.19145, 1e-12);
  EXPECT_NEAR(pos[2], -0.005491, 1e-12);
  // The default mount: base_link turned by pi about x, 0.2 m under the carrier.
  const AerialManipulator hanging(urdf_path());
  hanging.point_positions(x.data(), p.data(), pos);
  EXPECT_NEAR(pos[0], 0.81725, 1e-12);
  EXPECT_NEAR(pos[1], -0.19145, 1e-12);
  EXPECT_NEAR(pos[2], -0.2 + 0.005491, 1e-12);
}

TEST(AerialManipulator, ForwardKinematicsAgainstKdl) {
  const AerialManipulator m(urdf_path(), {0, 0, 0, 0, 0, 0});
  const Vec p = default_params(m);
  const KDL::Chain arm = arm_chain();
  KDL::ChainFkSolverPos_recursive fk(arm);
  std::mt19937 rng(7);
  double worst = 0;
  for (int trial = 0; trial < 20; ++trial) {
    Vec x = Vec::Zero(kNx);
    x.segment<6>(12) = random_state(rng).segment<6>(12);
    KDL::Frame f;
    ASSERT_GE(fk.JntToCart(jnt(x.segment<6>(12)), f), 0);
    double pos[3];
    m.point_positions(x.data(), p.data(), pos);
    for (int k = 0; k < 3; ++k) worst = std::max(worst, std::abs(pos[k] - f.p(k)));
  }
  std::printf("tool0 position vs KDL (fixed base, 20 random q): max error %.2e m\n", worst);
  EXPECT_LT(worst, 1e-12);
}

// Floating base: tool0 position and world velocity against KDL's velocity FK.
TEST(AerialManipulator, PointKinematicsAgainstKdl) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(11);
  const Vec p = default_params(m);
  const KDL::Chain chain = floating_chain(m, p);
  KDL::ChainFkSolverVel_recursive fkv(chain);
  double worst_p = 0, worst_v = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Vec x = random_state(rng);
    const KdlState s = to_kdl_state(x);
    KDL::JntArrayVel qv(jnt(s.q), jnt(s.qd));
    KDL::FrameVel fv;
    ASSERT_GE(fkv.JntToCart(qv, fv), 0);
    double pos[3], vel[3];
    m.point_kinematics(0, x.data(), p.data(), pos, vel);
    for (int k = 0; k < 3; ++k) {
      worst_p = std::max(worst_p, std::abs(pos[k] - fv.p.p(k)));
      worst_v = std::max(worst_v, std::abs(vel[k] - fv.p.v(k)));
    }
  }
  std::printf("end effector vs KDL (floating base): position %.2e m, velocity %.2e m/s\n", worst_p, worst_v);
  EXPECT_LT(worst_p, 1e-12);
  EXPECT_LT(worst_v, 1e-11);
}

// The URDF's inertias converted from the ROS-Industrial frames: the same arm built in those frames
// has the same kinematics, mass matrix and gravity torques.
TEST(AerialManipulator, UrdfMatchesRosIndustrialFrames) {
  const KDL::Chain e = arm_chain();
  const KDL::Chain r = ros_industrial_chain();
  ASSERT_EQ(e.getNrOfJoints(), 6u);
  ASSERT_EQ(r.getNrOfJoints(), 6u);
  KDL::ChainFkSolverPos_recursive fke(e), fkr(r);
  KDL::ChainDynParam dpe(e, KDL::Vector(0, 0, -9.81)), dpr(r, KDL::Vector(0, 0, -9.81));
  std::mt19937 rng(3);
  double worst_fk = 0, worst_rot = 0, worst_m = 0, worst_g = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const KDL::JntArray q = jnt(random_state(rng).segment<6>(12));
    KDL::Frame fe, fr;
    fke.JntToCart(q, fe);
    fkr.JntToCart(q, fr);
    for (int k = 0; k < 3; ++k) worst_fk = std::max(worst_fk, std::abs(fe.p(k) - fr.p(k)));
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) worst_rot = std::max(worst_rot, std::abs(fe.M(a, b) - fr.M(a, b)));
    KDL::JntSpaceInertiaMatrix He(6), Hr(6);
    dpe.JntToMass(q, He);
    dpr.JntToMass(q, Hr);
    worst_m = std::max(worst_m, (He.data - Hr.data).cwiseAbs().maxCoeff());
    KDL::JntArray ge(6), gr(6);
    dpe.JntToGravity(q, ge);
    dpr.JntToGravity(q, gr);
    worst_g = std::max(worst_g, (ge.data - gr.data).cwiseAbs().maxCoeff());
  }
  std::printf("ur5.urdf vs ROS-Industrial frames: tool0 %.2e m, rotation %.2e, mass matrix %.2e, "
              "gravity torques %.2e N m\n", worst_fk, worst_rot, worst_m, worst_g);
  EXPECT_LT(worst_fk, 1e-9);
  EXPECT_LT(worst_rot, 1e-9);
  EXPECT_LT(worst_m, 1e-9);
  EXPECT_LT(worst_g, 1e-9);
}

// The arm block of M is the fixed-base arm's joint-space inertia plus J_mot K_red^2 = 0.3125.
TEST(AerialManipulator, ArmMassMatrixAgainstKdl) {
  const AerialManipulator m(urdf_path());
  const Vec p = default_params(m);
  EXPECT_DOUBLE_EQ(p[AerialManipulator::kJmot] * p[AerialManipulator::kKred] * p[AerialManipulator::kKred], 0.3125);
  Vec p0 = p;
  p0[AerialManipulator::kJmot] = 0.0;
  const KDL::Chain arm = arm_chain();  // KDL's solvers keep a reference to the chain
  KDL::ChainDynParam dp(arm, KDL::Vector(0, 0, -9.81));
  std::mt19937 rng(5);
  double worst = 0, worst_motor = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const Vec x = random_state(rng);
    KDL::JntSpaceInertiaMatrix H(6);
    dp.JntToMass(jnt(x.segment<6>(12)), H);
    const Mat A = model_mass(m, x, p0).block<6, 6>(6, 6);
    const Mat B = model_mass(m, x, p).block<6, 6>(6, 6);
    worst = std::max(worst, (A - H.data).cwiseAbs().maxCoeff());
    worst_motor = std::max(worst_motor, (B - H.data - 0.3125 * Mat::Identity(6, 6)).cwiseAbs().maxCoeff());
  }
  std::printf("arm mass matrix vs KDL ChainDynParam: %.2e (J_mot = 0), %.2e (KDL + 0.3125 I)\n", worst,
              worst_motor);
  EXPECT_LT(worst, 1e-12);
  EXPECT_LT(worst_motor, 1e-12);
}

// Whole system, floating base, in KDL's coordinates: M_K = T^T M T, C_K + G_K = T^T (b + M T' X'),
// forward dynamics and RNE inverse dynamics.
TEST(AerialManipulator, FloatingBaseDynamicsAgainstKdl) {
  // The default mount, and an arbitrary one.
  const AerialManipulator models[2] = {AerialManipulator(urdf_path()),
                                       AerialManipulator(urdf_path(), {0.1, -0.05, -0.3, 0.2, -0.3, 0.5})};
  std::mt19937 rng(2024);
  double worst_m = 0, worst_b = 0, worst_fd = 0, worst_id = 0;
  for (int trial = 0; trial < 30; ++trial) {
    const AerialManipulator& m = models[trial % 2];
    const Vec x = random_state(rng);
    const Vec u = random_control(rng);
    const Vec p = random_params(m, rng);
    const double g = p[AerialManipulator::kGravityParam];
    const double motor = p[AerialManipulator::kJmot] * p[AerialManipulator::kKred] * p[AerialManipulator::kKred];
    const KDL::Chain chain = floating_chain(m, p);
    ASSERT_EQ(chain.getNrOfJoints(), 12u);
    KDL::ChainDynParam dp(chain, KDL::Vector(0, 0, -g));
    const KdlState s = to_kdl_state(x);
    const KDL::JntArray q = jnt(s.q), qd = jnt(s.qd);

    KDL::JntSpaceInertiaMatrix H(12);
    dp.JntToMass(q, H);
    Mat MK = H.data;
    MK.diagonal().tail<6>().array() += motor;
    KDL::JntArray C(12), G(12);
    dp.JntToCoriolis(q, qd, C);
    dp.JntToGravity(q, G);
    const Vec biasK = vec(C) + vec(G);

    const Mat M = model_mass(m, x, p);
    const Vec b = model_bias(m, x, p);
    worst_m = std::max(worst_m, rel_err(s.T.transpose() * M * s.T, MK));
    worst_b = std::max(worst_b, rel_err(s.T.transpose() * (b + M * s.Tdot_qd), biasK));

    // Generalized forces in KDL's coordinates, from the controls directly.
    const Eigen::Matrix3d R = rotation(x[3], x[4], x[5]);
    const double d = p[AerialManipulator::kArm];
    const double k = p[AerialManipulator::kCm] / p[AerialManipulator::kCf];
    const Eigen::Vector3d thrust(0, 0, u[0] + u[1] + u[2] + u[3]);
    const Eigen::Vector3d torque(d * (u[0] - u[2]), d * (u[1] - u[3]), k * (u[0] - u[1] + u[2] - u[3]));
    const Eigen::Vector3d fext(p[AerialManipulator::kFx], p[AerialManipulator::kFy], p[AerialManipulator::kFz]);
    Vec tauK(12);
    tauK << R * thrust + fext, euler_to_body(x[3], x[4]).transpose() * torque, u.tail<6>();

    // KDL's forward dynamics vs the model's, in KDL's accelerations.
    const Vec qddK = MK.ldlt().solve(tauK - biasK);
    const Vec xd = model_xdot(m, x, u, p);
    Vec qdd(12);
    const Eigen::Matrix3d W = euler_to_body(x[3], x[4]);
    const Eigen::Vector3d edd = W.lu().solve(xd.segment<3>(9) - s.Tdot_qd.head<3>());
    qdd << xd.segment<3>(6), edd, xd.segment<6>(18);
    worst_fd = std::max(worst_fd, rel_err(qdd, qddK));
    // Kinematic rows of xdot.
    EXPECT_LT((xd.head<3>() - x.segment<3>(6)).norm(), 1e-14);
    const Vec e = s.qd.segment<3>(3);  // yaw' pitch' roll'
    EXPECT_LT(std::abs(xd[3] - e[2]) + std::abs(xd[4] - e[1]) + std::abs(xd[5] - e[0]), 1e-12);
    EXPECT_LT((xd.segment<6>(12) - x.segment<6>(18)).norm(), 1e-14);

    // RNE inverse dynamics of the model's accelerations gives back the applied forces.
    KDL::ChainIdSolver_RNE id(chain, KDL::Vector(0, 0, -g));
    KDL::JntArray tau(12);
    KDL::Wrenches fe(chain.getNrOfSegments(), KDL::Wrench::Zero());
    ASSERT_GE(id.CartToJnt(q, qd, jnt(qdd), fe, tau), 0);
    Vec tauRne = vec(tau);
    tauRne.tail<6>() += motor * qdd.tail<6>();
    worst_id = std::max(worst_id, rel_err(tauRne, tauK));
  }
  std::printf("floating base vs KDL (30 random states, 2 mounts, relative to the largest entry): mass matrix "
              "%.2e, bias %.2e, forward dynamics %.2e, RNE inverse dynamics %.2e\n",
              worst_m, worst_b, worst_fd, worst_id);
  EXPECT_LT(worst_m, 1e-9);
  EXPECT_LT(worst_b, 1e-9);
  EXPECT_LT(worst_fd, 1e-9);
  EXPECT_LT(worst_id, 1e-9);
}

TEST(AerialManipulator, HoverIsAnEquilibrium) {
  const AerialManipulator m(urdf_path());
  const Vec p = default_params(m);
  Vec x(kNx), u(kNu);
  m.hover_state(p.data(), x.data());
  m.hover_control(p.data(), u.data());
  const Vec xd = model_xdot(m, x, u, p);
  EXPECT_LT(xd.cwiseAbs().maxCoeff(), 1e-10) << xd.transpose();
  const double mg = m.total_mass(p.data()) * p[AerialManipulator::kGravityParam];
  EXPECT_NEAR(u.head<4>().sum(), mg, 1e-9);
  EXPECT_NEAR(u.head<4>().mean(), mg / 4, 1e-9);
  // Arm stretched out along base +x at q = 0: its weight is balanced by rotor 4 (+x).
  EXPECT_GT(u[3], u[1]);
  for (int i = 0; i < 4; ++i) {
    EXPECT_GT(u[i], AerialManipulator::kThrustMin);
    EXPECT_LT(u[i], AerialManipulator::kThrustMax);
  }
  std::printf("hover controls: f = [%.3f %.3f %.3f %.3f] N, tau = [%.3f %.3f %.3f %.3f %.3f %.3f] N m\n",
              u[0], u[1], u[2], u[3], u[4], u[5], u[6], u[7], u[8], u[9]);
}

// Forward AD (qtraj::Ad) against central differences, w.r.t. x, u and p.
TEST(AerialManipulator, DerivativesAgainstFiniteDifferences) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(99);
  constexpr int nz = kNx + kNu + kNp;
  double worst = 0;
  for (int trial = 0; trial < 4; ++trial) {
    Vec z(nz);
    z << random_state(rng), random_control(rng), random_params(m, rng);
    std::vector<Ad> za(nz);
    for (int i = 0; i < nz; ++i) za[i] = Ad(z[i], nz, i);
    std::vector<Ad> fa(kNx);
    const Ad t(0.0);
    m.dynamics(za.data(), za.data() + kNx, za.data() + kNx + kNu, t, fa.data());
    auto f = [&](const Vec& zz) {
      Vec out(kNx);
      m.dynamics(zz.data(), zz.data() + kNx, zz.data() + kNx + kNu, 0.0, out.data());
      return out;
    };
    const Vec f0 = f(z);
    for (int i = 0; i < kNx; ++i) EXPECT_NEAR(fa[i].value(), f0[i], 1e-12 * (1 + std::abs(f0[i])));
    for (int k = 0; k < nz; ++k) {
      const double h = fd_step(z[k]);
      Vec zp = z, zm = z;
      zp[k] += h;
      zm[k] -= h;
      const Vec fd = (f(zp) - f(zm)) / (2 * h);
      for (int i = 0; i < kNx; ++i) {
        const double ad = fa[i].derivatives().size() ? fa[i].derivatives()[k] : 0.0;
        const double sk = fd_scale(z[k]);
        const double e = sk * std::abs(ad - fd[i]) / (1.0 + sk * std::abs(fd[i]));
        worst = std::max(worst, e);
        EXPECT_LT(e, 1e-6) << "d xdot[" << m.state_names()[i] << "] / d z[" << k << "]: " << ad << " vs " << fd[i];
      }
    }
  }
  std::printf("dynamics Jacobian, Ad vs central differences: max relative error %.2e\n", worst);
}

// Ad2 = Dual<Ad>: values and first derivatives as Ad, second derivatives as differences of Ad.
TEST(AerialManipulator, SecondDerivativesWithAd2) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(4);
  constexpr int nz = kNx + kNu + kNp;
  Vec z(nz);
  z << random_state(rng), random_control(rng), random_params(m, rng);
  auto jac = [&](const Vec& zz) {
    std::vector<Ad> za(nz), fa(kNx);
    for (int i = 0; i < nz; ++i) za[i] = Ad(zz[i], nz, i);
    m.dynamics(za.data(), za.data() + kNx, za.data() + kNx + kNu, Ad(0.0), fa.data());
    Mat J(kNx, nz);
    for (int i = 0; i < kNx; ++i) J.row(i) = fa[i].derivatives().transpose();
    return J;
  };
  const Mat J0 = jac(z);
  double worst = 0;
  for (int k : {4, 13, 20, 26, kNx + kNu + AerialManipulator::kCarrierMass}) {
    std::vector<Ad2> za(nz), fa(kNx);
    for (int i = 0; i < nz; ++i) za[i] = Ad2(Ad(z[i], nz, i), Ad(i == k ? 1.0 : 0.0, qtraj::AdVector::Zero(nz)));
    m.dynamics(za.data(), za.data() + kNx, za.data() + kNx + kNu, Ad2(0.0), fa.data());
    const double h = fd_step(z[k]);
    Vec zp = z, zm = z;
    zp[k] += h;
    zm[k] -= h;
    const Mat H = (jac(zp) - jac(zm)) / (2 * h);  // row i: d2 xdot_i / dz_k dz
    for (int i = 0; i < kNx; ++i) {
      EXPECT_NEAR(fa[i].d.value(), J0(i, k), 1e-10 * (1 + std::abs(J0(i, k))));
      for (int j = 0; j < nz; ++j) {
        EXPECT_NEAR(fa[i].v.derivatives()[j], J0(i, j), 1e-10 * (1 + std::abs(J0(i, j))));
        const double sk = fd_scale(z[k]) * fd_scale(z[j]);
        const double e = sk * std::abs(fa[i].d.derivatives()[j] - H(i, j)) / (1.0 + sk * std::abs(H(i, j)));
        worst = std::max(worst, e);
        EXPECT_LT(e, 1e-5) << "d2 xdot[" << i << "] / dz[" << k << "] dz[" << j << "]";
      }
    }
  }
  std::printf("dynamics second derivatives, Ad2 vs differences of Ad: max relative error %.2e\n", worst);
}

// As the shooting integrator calls it: x and u carry derivatives, the parameters are constants
// (AD scalars without derivatives). Same Jacobian as with every input seeded.
TEST(AerialManipulator, DerivativesWithConstantParameters) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(21);
  constexpr int nz = kNx + kNu;
  const Vec x = random_state(rng), u = random_control(rng), p = random_params(m, rng);
  std::vector<Ad> xa(kNx), ua(kNu), pa(kNp), fa(kNx), full(kNx + kNu + kNp);
  for (int i = 0; i < kNx; ++i) xa[i] = Ad(x[i], nz, i);
  for (int i = 0; i < kNu; ++i) ua[i] = Ad(u[i], nz, kNx + i);
  for (int i = 0; i < kNp; ++i) pa[i] = Ad(p[i]);
  m.dynamics(xa.data(), ua.data(), pa.data(), Ad(0.0), fa.data());
  Vec z(kNx + kNu + kNp);
  z << x, u, p;
  for (int i = 0; i < z.size(); ++i) full[i] = Ad(z[i], static_cast<int>(z.size()), i);
  std::vector<Ad> fb(kNx);
  m.dynamics(full.data(), full.data() + kNx, full.data() + nz, Ad(0.0), fb.data());
  for (int i = 0; i < kNx; ++i) {
    ASSERT_EQ(fa[i].derivatives().size(), nz);
    for (int k = 0; k < nz; ++k)
      EXPECT_NEAR(fa[i].derivatives()[k], fb[i].derivatives()[k], 1e-12 * (1 + std::abs(fb[i].derivatives()[k])));
  }
  Ad pos[3], vel[3];
  m.point_kinematics(0, xa.data(), pa.data(), pos, vel);
  for (int k = 0; k < 3; ++k) {
    EXPECT_EQ(pos[k].derivatives().size(), nz);
    EXPECT_EQ(vel[k].derivatives().size(), nz);
  }
  // Ad2 with constant parameters, one second-order direction.
  std::vector<Ad2> x2(kNx), u2(kNu), p2(kNp), f2(kNx);
  for (int i = 0; i < kNx; ++i) x2[i] = Ad2(Ad(x[i], nz, i), Ad(i == 13 ? 1.0 : 0.0, qtraj::AdVector::Zero(nz)));
  for (int i = 0; i < kNu; ++i) u2[i] = Ad2(Ad(u[i], nz, kNx + i), Ad(0.0, qtraj::AdVector::Zero(nz)));
  for (int i = 0; i < kNp; ++i) p2[i] = Ad2(p[i]);
  m.dynamics(x2.data(), u2.data(), p2.data(), Ad2(0.0), f2.data());
  for (int i = 0; i < kNx; ++i) {
    EXPECT_NEAR(f2[i].d.value(), fa[i].derivatives()[13], 1e-12 * (1 + std::abs(fa[i].derivatives()[13])));
    for (int k = 0; k < nz; ++k)
      EXPECT_NEAR(f2[i].v.derivatives()[k], fa[i].derivatives()[k], 1e-12 * (1 + std::abs(fa[i].derivatives()[k])));
  }
}

// The end effector's velocity is the time derivative of its position along the state's motion.
TEST(AerialManipulator, PointVelocityIsPositionDerivative) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(8);
  const Vec p = default_params(m);
  for (int trial = 0; trial < 5; ++trial) {
    const Vec x = random_state(rng);
    const Vec xd = model_xdot(m, x, random_control(rng), p);
    std::vector<Ad> xa(kNx), pa(kNp);
    for (int i = 0; i < kNx; ++i) xa[i] = Ad(x[i], 1, 0);
    for (int i = 0; i < kNx; ++i) xa[i].derivatives()[0] = xd[i];
    for (int i = 0; i < kNp; ++i) pa[i] = Ad(p[i]);
    Ad pos[3], vel[3];
    m.point_kinematics(0, xa.data(), pa.data(), pos, vel);
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(pos[k].derivatives()[0], vel[k].value(), 1e-12);
  }
}

// With no thrust, torque or gravity the energy is constant; the centre of mass moves in a straight
// line at constant speed. With gravity, kinetic + potential energy is constant.
TEST(AerialManipulator, EnergyIsConserved) {
  const AerialManipulator m(urdf_path());
  std::mt19937 rng(17);
  for (const double g : {0.0, 9.81}) {
    Vec p = default_params(m);
    p[AerialManipulator::kGravityParam] = g;
    const Vec u = Vec::Zero(kNu);
    Vec x = random_state(rng);
    auto energy = [&](const Vec& s) {
      Vec v(12);
      m.generalized_velocity(s.data(), v.data());
      double c[3];
      m.center_of_mass(s.data(), p.data(), c);
      return 0.5 * v.dot(model_mass(m, s, p) * v) + m.total_mass(p.data()) * g * c[2];
    };
    auto com = [&](const Vec& s) {
      Eigen::Vector3d c;
      m.center_of_mass(s.data(), p.data(), c.data());
      return c;
    };
    const double E0 = energy(x);
    const Eigen::Vector3d c0 = com(x);
    const double h = 1e-3;
    const int steps = 2000;
    Eigen::Vector3d c_half = c0;
    double drift = 0;
    for (int s = 0; s < steps; ++s) {
      const Vec k1 = model_xdot(m, x, u, p);
      const Vec k2 = model_xdot(m, x + 0.5 * h * k1, u, p);
      const Vec k3 = model_xdot(m, x + 0.5 * h * k2, u, p);
      const Vec k4 = model_xdot(m, x + h * k3, u, p);
      x += (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4);
      drift = std::max(drift, std::abs(energy(x) - E0) / std::abs(E0));
      if (s + 1 == steps / 2) c_half = com(x);
    }
    const Eigen::Vector3d c1 = com(x);
    std::printf("RK4, h = 1 ms, 2 s, gravity %.2f: relative energy drift %.2e (E0 = %.3f J)\n", g, drift, E0);
    EXPECT_LT(drift, 1e-9);
    if (g == 0.0) {
      const double line = ((c1 - c0) - 2.0 * (c_half - c0)).norm();
      std::printf("  centre of mass off its straight line: %.2e m (moved %.3f m)\n", line, (c1 - c0).norm());
      EXPECT_LT(line, 1e-9);
    }
  }
}

// Through the registry and the RK4 shooting integrator: hover is a fixed point, and the interval
// map's AD Jacobian (with an end-effector time window in the running cost) matches differences.
TEST(AerialManipulator, RegisteredWithRk4Integrator) {
  const qtraj::ModelInfo* info = qtraj::find_model("aerial_manipulator");
  ASSERT_NE(info, nullptr);
  EXPECT_EQ(info->nx, kNx);
  EXPECT_EQ(info->nu, kNu);
  ASSERT_EQ(info->point_names.size(), 1u);
  EXPECT_EQ(info->point_names[0], "end_effector");
  const AerialManipulator m(urdf_path());
  qtraj::OcpProblem ocp;
  ocp.model = "aerial_manipulator";
  ocp.model_parameters = info->default_parameters();
  ocp.intervals = 20;
  ocp.horizon = 8.0;
  qtraj::TimeWindowCost w;
  w.target = Eigen::Vector3d(1.0, 0.0, -1.0);
  w.velocity_weights = Eigen::Vector3d::Constant(0.1);
  w.center_time = 0.3;
  ocp.cost.time_windows.push_back(w);
  auto integrator = qtraj::make_integrator(ocp);
  ASSERT_NE(integrator, nullptr);
  const Vec p = ocp.model_parameters;
  Vec x(kNx), u(kNu), xn(kNx);
  m.hover_state(p.data(), x.data());
  m.hover_control(p.data(), u.data());
  double cost = 0;
  ASSERT_TRUE(integrator->evaluate(0, x.data(), u.data(), nullptr, xn.data(), &cost));
  EXPECT_LT((xn - x).cwiseAbs().maxCoeff(), 1e-10);

  std::mt19937 rng(31);
  std::uniform_real_distribution<double> U(-1.0, 1.0);
  for (int i = 0; i < kNx; ++i) x[i] += 0.2 * U(rng);
  for (int i = 0; i < kNu; ++i) u[i] += 5.0 * U(rng);
  const int nz = kNx + kNu;
  Mat jac(kNx + 1, nz);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_TRUE(integrator->evaluate_jacobian(0, x.data(), u.data(), nullptr, xn.data(), &cost, jac));
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  double worst = 0;
  for (int k = 0; k < nz; ++k) {
    Vec xp = x, xm = x, up = u, um = u;
    const double h = 1e-6 * std::max(1.0, std::abs(k < kNx ? x[k] : u[k - kNx]));
    if (k < kNx) {
      xp[k] += h;
      xm[k] -= h;
    } else {
      up[k - kNx] += h;
      um[k - kNx] -= h;
    }
    Vec fp(kNx), fm(kNx);
    double cp = 0, cm = 0;
    integrator->evaluate(0, xp.data(), up.data(), nullptr, fp.data(), &cp);
    integrator->evaluate(0, xm.data(), um.data(), nullptr, fm.data(), &cm);
    Vec fd(kNx + 1);
    fd << (fp - fm) / (2 * h), (cp - cm) / (2 * h);
    for (int i = 0; i <= kNx; ++i) {
      const double e = std::abs(jac(i, k) - fd[i]) / (1.0 + std::abs(fd[i]));
      worst = std::max(worst, e);
      EXPECT_LT(e, 1e-6) << "row " << i << ", column " << k;
    }
  }
  std::printf("RK4 interval (4 substeps) Jacobian vs central differences: %.2e; one Jacobian %.1f ms\n",
              worst, ms);
}

}  // namespace
