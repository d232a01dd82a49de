<!--
  A three-link planar chain in a vertical plane, for the tests of arms other than
  the paper's: three hinges about -y, explicit inertials (the centres of mass off
  the link axis, so every Coriolis term is present), visual geoms without mass or
  contacts, joint damping and armature (passive forces and a mass-matrix term that
  eq. 8 does not have), and a gear-1 motor per joint.
-->
<mujoco model="three_link">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option gravity="0 0 -9.81" timestep="0.001" integrator="RK4"/>

  <default>
    <joint type="hinge" axis="0 -1 0" limited="false"/>
    <geom type="capsule" contype="0" conaffinity="0" mass="0" density="0"/>
    <motor gear="1" ctrllimited="false" forcelimited="false"/>
  </default>

  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" damping="0.7" armature="0.05"/>
      <inertial pos="0.4 0 0.03" mass="3" diaginertia="0.02 0.17 0.16"/>
      <geom name="link1_geom" fromto="0 0 0 0.8 0 0" size="0.04"/>
      <body name="link2" pos="0.8 0 0">
        <joint name="joint2" damping="0.4" armature="0.02"/>
        <inertial pos="0.3 0 -0.02" mass="2" diaginertia="0.01 0.07 0.065"/>
        <geom name="link2_geom" fromto="0 0 0 0.6 0 0" size="0.035"/>
        <body name="link3" pos="0.6 0 0">
          <joint name="joint3" damping="0.2" armature="0.01"/>
          <inertial pos="0.2 0 0.01" mass="1" diaginertia="0.005 0.015 0.013"/>
          <geom name="link3_geom" fromto="0 0 0 0.4 0 0" size="0.03"/>
          <site name="tip" pos="0.4 0 0" size="0.03"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint1_motor" joint="joint1"/>
    <motor name="joint2_motor" joint="joint2"/>
    <motor name="joint3_motor" joint="joint3"/>
  </actuator>
</mujoco>
