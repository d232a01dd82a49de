<!--
  Two-link arm of the paper (eq. 7-8) in a vertical plane.

  Angles are measured from the horizontal x axis, positive up: both hinges turn
  about -y, so a positive angle lifts the link from +x towards +z. Gravity is
  -9.8 along z. Each link carries an explicit <inertial>; geoms are visual only
  (no mass, no contacts), so MuJoCo's dynamics are exactly

      M(q) q'' + B(q, q') q' + G(q) = tau + omega            (paper eq. 7)

  with the standard planar two-link terms
      M11 = m1 c1^2 + I1 + m2 l1^2 + m2 c2^2 + I2 + 2 m2 l1 c2 cos q2
      M12 = m2 c2^2 + I2 + m2 l1 c2 cos q2,     M22 = m2 c2^2 + I2
      G1  = (m1 c1 + m2 l1) g cos q1 + m2 c2 g cos(q1 + q2),  G2 = m2 c2 g cos(q1 + q2)
  (l = link length, c = joint-to-centre-of-mass distance, I = inertia about the
  centre of mass around the joint axis), and B as printed in eq. 8 with
  q02 = m2 l1 c2. Matching eq. 8 coefficient by coefficient:
      q02 = m2 l1 c2        = 8.75  }  G2 coefficient m2 c2 = 8.75  =>  l1 = 1
      q01 = m2 c2^2 + I2    = 8.98
      v   = m1 c1^2 + I1 + m2 l1^2 = 13.3
      m1 c1 + m2 l1         = 15
  One free choice per link fixes the rest:
      m2 = 10 kg,  c2 = 0.875 m  =>  I2 = 8.98 - 10 * 0.875^2 = 1.32375 kg m^2
      m1 = 10 kg               =>  c1 = (15 - 10) / 10 = 0.5 m
                                   I1 = 13.3 - 10 * 0.5^2 - 10 * 1^2 = 0.8 kg m^2
      link 2 length l2 = 2 c2 = 1.75 m (only the tip site and geometry use it).
  diaginertia is (Ixx, Iyy, Izz) in the link frame with the joint axis along y;
  Ixx = 0.01 keeps the inertia physical (triangle inequality) and plays no role
  in planar motion.
  See docs/model.md; tests/test_model.py checks M, B and G against eq. 8.
-->
<mujoco model="two_link">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option gravity="0 0 -9.8" timestep="0.001" integrator="RK4"/>

  <default>
    <joint type="hinge" axis="0 -1 0" damping="0" armature="0" frictionloss="0" limited="false"/>
    <geom type="capsule" contype="0" conaffinity="0" mass="0" density="0"/>
    <motor gear="1" ctrllimited="false" forcelimited="false"/>
  </default>

  <worldbody>
    <light pos="0 -4 4" dir="0 1 -1"/>
    <geom name="base" type="cylinder" fromto="0 -0.15 0 0 0.15 0" size="0.12" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0">
      <joint name="joint1"/>
      <inertial pos="0.5 0 0" mass="10" diaginertia="0.01 0.8 0.8"/>
      <geom name="link1_geom" fromto="0 0 0 1 0 0" size="0.05" rgba="0.2 0.45 0.8 1"/>
      <body name="link2" pos="1 0 0">
        <joint name="joint2"/>
        <inertial pos="0.875 0 0" mass="10" diaginertia="0.01 1.32375 1.32375"/>
        <geom name="link2_geom" fromto="0 0 0 1.75 0 0" size="0.04" rgba="0.9 0.5 0.15 1"/>
        <site name="tip" pos="1.75 0 0" size="0.05"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint1_motor" joint="joint1"/>
    <motor name="joint2_motor" joint="joint2"/>
  </actuator>
</mujoco>
