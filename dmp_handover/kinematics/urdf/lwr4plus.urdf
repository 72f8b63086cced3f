<?xml version="1.0"?>
<!--
  KUKA LWR 4+ (LBR 4+), 7 revolute joints, for dmp_handover (Pinocchio loads this file).

  Sources
  - Kinematics: KUKA LWR 4+ link lengths (base to A2 0.3105 m, A2 to A3 0.40 m, A3 to A5 0.39 m,
    A5 to flange 0.078 m; base to flange 1.1785 m at q = 0) split joint by joint as in the
    lwr_description package of CentroEPiaggio/kuka-lwr (model/kuka_lwr.urdf.xacro): joint origins
    along the parent's z of 0.11, 0.2005, 0.20, 0.20, 0.20, 0.19, 0.078 m, axes z, -y, z, y, z,
    -y, z.
  - Limits: KUKA LBR 4+ specification: axis ranges A1 +-170, A2 +-120, E1 +-170, A3 +-120,
    A4 +-170, A5 +-120, A6 +-170 deg; maximum speeds 110, 110, 128, 128, 204, 184, 184 deg/s;
    maximum torques 176, 176, 100, 100, 100, 38, 38 N m (the same values as the lwr_description
    package above).
  - Inertias: APPROXIMATE. Total mass 16 kg (KUKA LBR 4+ specification), split over the segments
    roughly by size; each segment is a solid cylinder of radius 0.06 m along its z axis with its
    centre of mass half-way to the next joint. Good enough for a mock driver and for gravity-free
    kinematics; not an identified dynamic model.
  - Acceleration limits are not part of URDF and KUKA does not publish them for the LWR 4+ (it is
    torque limited); dmp_handover.kinematics derives a conservative value from the speeds.

  Mount (dmp_handover specific)
  The robot stands in for the receiver's arm, "mounted onto a vertical structure to resemble the
  configuration of a human shoulder and arm" (Prada et al.). `lwr_base` is the receiver's
  shoulder (docs/ros_graph.md: z up, x horizontal toward the partner). The arm HANGS from
  it: `lwr_link_0` is turned upside down (rpy = 0 pi 0, link z down, link x backward) and placed
  0.3105 m above `lwr_base`, so that the A2 axis (the robot's own shoulder) passes through the
  `lwr_base` origin. At q = 0 the arm hangs straight down, flange 0.868 m below the shoulder;
  positive A2 swings the arm forward (+x), toward the partner.

  Frames: lwr_base (root) -> lwr_link_0 (fixed, the robot's base flange) -> lwr_link_1 ...
  lwr_link_7 -> lwr_flange (fixed, identity: the tool flange) -> lwr_tool (fixed: the hand that
  holds the object, 0.1 m along the flange z axis with the flange's orientation, so its z axis
  is the palm normal). dmp_handover.kinematics.LwrKinematics places lwr_tool at its tool_offset
  (default this 0.1 m); lwr_driver publishes this file on robot_description with lwr_tool where
  its tool_offset puts it.
-->
<robot name="lwr4plus">

  <link name="lwr_base"/>

  <joint name="lwr_mount_joint" type="fixed">
    <parent link="lwr_base"/>
    <child link="lwr_link_0"/>
    <origin xyz="0 0 0.3105" rpy="0 3.141592653589793 0"/>
  </joint>

  <link name="lwr_link_0">
    <inertial>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00382" ixy="0" ixz="0" iyy="0.00382" iyz="0" izz="0.00360"/>
    </inertial>
  </link>

  <!-- A1 -->
  <joint name="lwr_a1_joint" type="revolute">
    <parent link="lwr_link_0"/>
    <child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 110 deg/s, 176 N m -->
    <limit lower="-2.9670597283903604" upper="2.9670597283903604"
           velocity="1.9198621771937625" effort="176"/>
  </joint>

  <link name="lwr_link_1">
    <inertial>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01148" ixy="0" ixz="0" iyy="0.01148" iyz="0" izz="0.00486"/>
    </inertial>
  </link>

  <!-- A2 -->
  <joint name="lwr_a2_joint" type="revolute">
    <parent link="lwr_link_1"/>
    <child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <!-- +-120 deg, 110 deg/s, 176 N m -->
    <limit lower="-2.0943951023931953" upper="2.0943951023931953"
           velocity="1.9198621771937625" effort="176"/>
  </joint>

  <link name="lwr_link_2">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01143" ixy="0" ixz="0" iyy="0.01143" iyz="0" izz="0.00486"/>
    </inertial>
  </link>

  <!-- E1 -->
  <joint name="lwr_e1_joint" type="revolute">
    <parent link="lwr_link_2"/>
    <child link="lwr_link_3"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 128 deg/s, 100 N m -->
    <limit lower="-2.9670597283903604" upper="2.9670597283903604"
           velocity="2.234021442552742" effort="100"/>
  </joint>

  <link name="lwr_link_3">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.01058" ixy="0" ixz="0" iyy="0.01058" iyz="0" izz="0.00450"/>
    </inertial>
  </link>

  <!-- A3 (the elbow) -->
  <joint name="lwr_a3_joint" type="revolute">
    <parent link="lwr_link_3"/>
    <child link="lwr_link_4"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <!-- +-120 deg, 128 deg/s, 100 N m -->
    <limit lower="-2.0943951023931953" upper="2.0943951023931953"
           velocity="2.234021442552742" effort="100"/>
  </joint>

  <link name="lwr_link_4">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.01058" ixy="0" ixz="0" iyy="0.01058" iyz="0" izz="0.00450"/>
    </inertial>
  </link>

  <!-- A4 -->
  <joint name="lwr_a4_joint" type="revolute">
    <parent link="lwr_link_4"/>
    <child link="lwr_link_5"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 204 deg/s, 100 N m -->
    <limit lower="-2.9670597283903604" upper="2.9670597283903604"
           velocity="3.5604716740684323" effort="100"/>
  </joint>

  <link name="lwr_link_5">
    <inertial>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.00664" ixy="0" ixz="0" iyy="0.00664" iyz="0" izz="0.00306"/>
    </inertial>
  </link>

  <!-- A5 (the wrist) -->
  <joint name="lwr_a5_joint" type="revolute">
    <parent link="lwr_link_5"/>
    <child link="lwr_link_6"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <!-- +-120 deg, 184 deg/s, 38 N m -->
    <limit lower="-2.0943951023931953" upper="2.0943951023931953"
           velocity="3.211405823669566" effort="38"/>
  </joint>

  <link name="lwr_link_6">
    <inertial>
      <origin xyz="0 0 0.039" rpy="0 0 0"/>
      <mass value="1.6"/>
      <inertia ixx="0.00225" ixy="0" ixz="0" iyy="0.00225" iyz="0" izz="0.00288"/>
    </inertial>
  </link>

  <!-- A6 (the flange) -->
  <joint name="lwr_a6_joint" type="revolute">
    <parent link="lwr_link_6"/>
    <child link="lwr_link_7"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-170 deg, 184 deg/s, 38 N m -->
    <limit lower="-2.9670597283903604" upper="2.9670597283903604"
           velocity="3.211405823669566" effort="38"/>
  </joint>

  <link name="lwr_link_7">
    <inertial>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00029" ixy="0" ixz="0" iyy="0.00029" iyz="0" izz="0.00054"/>
    </inertial>
  </link>

  <joint name="lwr_flange_joint" type="fixed">
    <parent link="lwr_link_7"/>
    <child link="lwr_flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="lwr_flange"/>

  <joint name="lwr_tool_joint" type="fixed">
    <parent link="lwr_flange"/>
    <child link="lwr_tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>

  <link name="lwr_tool"/>

</robot>
