<?xml version="1.0"?>
<!--
  The paper's 2-DOF arm (SPEC section 1) for toolbox.models.UrdfArm.

  Point masses m1 = m2 = 5 kg at the tips of massless rods l1 = l2 = 0.3 m: each link's
  mass sits at its tip with zero rotational inertia. The arm moves in the vertical x-z
  plane (gravity along -z); both joints turn about +y. At q = 0 the arm hangs straight
  down, so th1 is measured from the downward vertical and th2 relative to link 1, as in
  RobotArm2DOF. beta = 5 N m s/rad is the joint damping; the efforts are the NMPC's
  torque bounds (120 and 60 N m).
-->
<robot name="arm2dof">
  <link name="base"/>

  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="120" velocity="10"/>
    <dynamics damping="5.0" friction="0.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" effort="60" velocity="10"/>
    <dynamics damping="5.0" friction="0.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0 0 -0.3" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
</robot>
