<!--
  The paper's 2-DOF arm (arm2dof.urdf) as a MuJoCo MJCF model, with geared motors: each
  joint carries the reflected inertia of its motor's rotor (armature 0.05 kg m^2, about
  a rotor of 2e-5 kg m^2 behind a 50:1 gearbox), which a URDF cannot describe. Everything
  else is arm2dof.urdf's: 5 kg point masses (MuJoCo's minimum inertia) at the tips of
  0.3 m links, hanging down at q = 0, both joints about +y, damping 5 N m s/rad.
  The capsules are for viewing only (no contacts, no mass). For toolbox.models.MujocoArm
  with nominal: arm2dof.urdf (examples/configs/arm2dof_mujoco_geared.yaml).
-->
<mujoco model="arm2dof_geared">
  <compiler angle="radian" boundinertia="1e-12"/>
  <option gravity="0 0 -9.81"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="5" armature="0.05"/>
    <geom type="capsule" size="0.02" contype="0" conaffinity="0" mass="0"/>
  </default>
  <worldbody>
    <body name="link1">
      <joint name="shoulder"/>
      <inertial pos="0 0 -0.3" mass="5" diaginertia="1e-12 1e-12 1e-12"/>
      <geom fromto="0 0 0 0 0 -0.3"/>
      <body name="link2" pos="0 0 -0.3">
        <joint name="elbow"/>
        <inertial pos="0 0 -0.3" mass="5" diaginertia="1e-12 1e-12 1e-12"/>
        <geom fromto="0 0 0 0 0 -0.3"/>
      </body>
    </body>
  </worldbody>
</mujoco>
