<?xml version="1.0"?>
<!--
  A spatial 3-DOF arm for toolbox.models.UrdfArm: base yaw (about z), shoulder pitch and
  elbow pitch (about y), with a 1 kg tool fixed at the forearm tip.

  At q = 0 both links stand upright above their joints, as on most industrial arms:
  the reference pose is open-loop unstable under gravity (-z). The arm hangs down at
  shoulder = pi (the shoulder's range, +-3.5 rad, includes it). The shoulder and the
  elbow sit off the yaw axis (0.08 m and 0.02 m along y), so yaw couples with the pitch
  joints. Link inertias are those of solid boxes and cylinders of the listed masses.
  Holding the arm 60 deg from upright takes about 26 N m at the shoulder and 6.7 N m at
  the elbow, well inside the efforts (80 and 30 N m).
-->
<robot name="arm3dof">
  <link name="base_link">
    <!-- solid cylinder, 8 kg, r = 0.12 m, h = 0.1 m (fixed: it does not enter the dynamics) -->
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.035467" ixy="0" ixz="0" iyy="0.035467" iyz="0" izz="0.0576"/>
    </inertial>
  </link>

  <joint name="base_yaw" type="revolute">
    <parent link="base_link"/>
    <child link="turret"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="40" velocity="3"/>
    <dynamics damping="2.0" friction="0.0"/>
  </joint>

  <link name="turret">
    <!-- solid cylinder, 3 kg, r = 0.08 m, h = 0.15 m -->
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.010425" ixy="0" ixz="0" iyy="0.010425" iyz="0" izz="0.0096"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="turret"/>
    <child link="upper_arm"/>
    <origin xyz="0 0.08 0.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.5" upper="3.5" effort="80" velocity="3"/>
    <dynamics damping="3.0" friction="0.0"/>
  </joint>

  <link name="upper_arm">
    <!-- solid box, 5 kg, 0.07 x 0.07 x 0.35 m, standing on the shoulder -->
    <inertial>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.053083" ixy="0" ixz="0" iyy="0.053083" iyz="0" izz="0.0040833"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 -0.06 0.35" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="30" velocity="3"/>
    <dynamics damping="2.0" friction="0.0"/>
  </joint>

  <link name="forearm">
    <!-- solid cylinder, 3 kg, r = 0.035 m, l = 0.3 m, standing on the elbow -->
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.023419" ixy="0" ixz="0" iyy="0.023419" iyz="0" izz="0.0018375"/>
    </inertial>
  </link>

  <joint name="tool_mount" type="fixed">
    <parent link="forearm"/>
    <child link="tool"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
  </joint>

  <link name="tool">
    <!-- 1 kg tool, slightly off the forearm axis (a gripper with a jaw) -->
    <inertial>
      <origin xyz="0.02 0 0.03" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0012" ixy="0" ixz="0.0001" iyy="0.0012" iyz="0" izz="0.0008"/>
    </inertial>
  </link>
</robot>
