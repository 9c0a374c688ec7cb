<?xml version="1.0"?>
<!--
  qtraj's UR5 (CB series), written from the published figures collected in
  shared/ur5-parameters.md. Dynamics only: no visual or collision geometry.

  Frames: the legacy layout ("E"): joint origins as in the legacy description, every joint axis
  along a coordinate axis of its child link, tool0 fixed on wrist_3_link. At q = 0 tool0 sits at
  (0.81725, 0.19145, -0.005491) in base_link.

  Inertias: the corrected ROS-Industrial figures ("R": cylinder estimates with the right
  dimensions, ixx = iyy = m (3 r^2 + l^2) / 12, izz = m r^2 / 2 about the cylinder axis), NOT the
  legacy ones (whose wrist inertias use r = 0.6 instead of 0.06). R states its centres of mass and
  cylinder axes in its own DH-style frames; they are converted here into the E frames:
    R frame of a link, expressed in base_link at q = 0 (R's base_link_inertia is Rz(pi) of base_link):
      shoulder_link   Rz(pi)              origin (0, 0, d1)
      upper_arm_link  Rz(pi) Rx(pi/2)     origin (0, 0, d1)
      forearm_link    Rz(pi) Rx(pi/2)     origin (0.425, 0, d1)
      wrist_1_link    Rz(pi) Rx(pi/2)     origin (0.81725, 0.10915, d1)
      wrist_2_link    diag(-1, 1, -1)     origin (0.81725, 0.10915, d1 - 0.09465)
      wrist_3_link    z axis = +y         origin (0.81725, 0.19145, d1 - 0.09465)   (the flange)
    so the centres of mass in base_link at q = 0 are
      upper_arm (0.2125, 0.136, d1), forearm (0.621125, 0.0165, d1), wrist_1 (0.81725, 0.10915, d1),
      wrist_2 (0.81725, 0.10915, d1 - 0.09465), wrist_3 (0.81725, 0.1762, d1 - 0.09465),
    and, subtracting the E link origins and rotating into the E link axes, the <inertial> origins
    below. Cylinder axes: shoulder along its z, upper arm and forearm along their z (the link
    direction), wrist_1 and wrist_3 along their y (the joint axis), wrist_2 along its z.
  The test tests/test_aerial_manipulator.cpp rebuilds the arm in R's own frames from the table and
  checks that forward kinematics and the joint-space mass matrix agree with this file.

  Limits: the elbow capped at +-pi, the others at +-2 pi; velocity pi rad/s; effort 150 N m
  (base, shoulder, elbow) and 28 N m (wrists).
  Masses: base_link 4.0 kg (the published figure, flagged "might be incorrect" upstream),
  arm without base 16.9939 kg.
-->
<robot name="ur5">

  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0" izz="0.0072"/>
    </inertial>
  </link>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.0149723523" ixy="0" ixz="0" iyy="0.0149723523" iyz="0" izz="0.01040625"/>
    </inertial>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <!-- R: com (-0.2125, 0, 0.136), cylinder along R's x. -->
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="0 0.00015 0.2125" rpy="0 0 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.133885782" ixy="0" ixz="0" iyy="0.133885782" iyz="0" izz="0.0151074"/>
    </inertial>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <!-- R: com (-0.196125, 0, 0.0165), cylinder along R's x. -->
  <link name="forearm_link">
    <inertial>
      <origin xyz="0 0.00035 0.196125" rpy="0 0 0"/>
      <mass value="2.275"/>
      <inertia ixx="0.031216791" ixy="0" ixz="0" iyy="0.031216791" iyz="0" izz="0.004095"/>
    </inertial>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- R: com at R's origin, cylinder along R's z (= E's y, the joint axis). -->
  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0.093 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00201388878" ixy="0" ixz="0" iyy="0.0021942" iyz="0" izz="0.00201388878"/>
    </inertial>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- R: com at R's origin, cylinder along R's z (= E's z). -->
  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0.09465" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00183103885" ixy="0" ixz="0" iyy="0.00183103885" iyz="0" izz="0.0021942"/>
    </inertial>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- R: com (0, 0, -0.01525) behind the flange, cylinder along R's z (= E's y). -->
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0.06705 0" rpy="0 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="8.06247261e-05" ixy="0" ixz="0" iyy="0.000132117187" iyz="0" izz="8.06247261e-05"/>
    </inertial>
  </link>

  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/>
  </joint>

  <link name="tool0"/>

</robot>
