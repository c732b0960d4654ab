<!--
  mjpid reference quadrotor in the "x" configuration: the parameters of quadrotor.xml
  (m, J, b, d, rotor limit, arm length l = 0.23 m) with the rotors at 45 degrees to the
  body axes. mjpid reads the allocation B from this file like from any other; see
  models/README.md.

  Frames: world z up; body x forward, y left, z up. Rotors 1..4: front-left, front-right,
  back-right, back-left at (+-l/sqrt2, +-l/sqrt2); the control of each actuator is the
  rotor thrust f = b Omega^2 in newtons; the gear's last component is the yaw reaction
  -/+ d/b per newton (rotors 1 and 3 counter-clockwise seen from above).
-->
<mujoco model="quadrotor_x">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>

  <custom>
    <numeric name="thrust_coefficient" data="3.13e-5"/>
    <numeric name="torque_coefficient" data="7.5e-7"/>
  </custom>

  <default>
    <default class="quadrotor_x">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" contype="1" conaffinity="0" rgba="0.3 0.3 0.9 0.3"/>
      </default>
      <default class="thrust">
        <site type="cylinder" size="0.005 0.002" group="5" rgba="1 1 0 1"/>
        <general ctrlrange="0 3.83425"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.17 1"/>
    <material name="arm_front" rgba="0.85 0.2 0.15 1"/>
    <material name="arm" rgba="0.25 0.25 0.28 1"/>
    <material name="prop_cw" rgba="0.2 0.55 0.9 0.55"/>
    <material name="prop_ccw" rgba="0.95 0.6 0.15 0.55"/>
  </asset>

  <worldbody>
    <body name="quadrotor_x" pos="0 0 1" childclass="quadrotor_x">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="0.65" diaginertia="7.5e-3 7.5e-3 1.3e-2"/>

      <camera name="track" pos="-1.2 -1.2 0.9" xyaxes="0.707 -0.707 0 0.35 0.35 0.87" mode="trackcom"/>
      <camera name="chase" pos="-1.5 0 0.5" xyaxes="0 -1 0 0.3 0 1" mode="track"/>

      <geom name="core" class="visual" type="box" size="0.05 0.05 0.02" material="frame"/>
      <geom name="arm1" class="visual" type="capsule" fromto="0.015 0.015 0 0.162634559672906 0.162634559672906 0" size="0.008" material="arm_front"/>
      <geom name="arm2" class="visual" type="capsule" fromto="0.015 -0.015 0 0.162634559672906 -0.162634559672906 0" size="0.008" material="arm_front"/>
      <geom name="arm3" class="visual" type="capsule" fromto="-0.015 -0.015 0 -0.162634559672906 -0.162634559672906 0" size="0.008" material="arm"/>
      <geom name="arm4" class="visual" type="capsule" fromto="-0.015 0.015 0 -0.162634559672906 0.162634559672906 0" size="0.008" material="arm"/>
      <geom name="prop1" class="visual" type="cylinder" pos="0.162634559672906 0.162634559672906 0.02" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop2" class="visual" type="cylinder" pos="0.162634559672906 -0.162634559672906 0.02" size="0.1 0.003" material="prop_cw"/>
      <geom name="prop3" class="visual" type="cylinder" pos="-0.162634559672906 -0.162634559672906 0.02" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop4" class="visual" type="cylinder" pos="-0.162634559672906 0.162634559672906 0.02" size="0.1 0.003" material="prop_cw"/>
      <geom name="hull_collision" class="collision" type="box" size="0.06 0.06 0.04" pos="0 0 -0.02"/>
      <geom name="rotor1_collision" class="collision" type="cylinder" pos="0.162634559672906 0.162634559672906 0.02" size="0.1 0.01"/>
      <geom name="rotor2_collision" class="collision" type="cylinder" pos="0.162634559672906 -0.162634559672906 0.02" size="0.1 0.01"/>
      <geom name="rotor3_collision" class="collision" type="cylinder" pos="-0.162634559672906 -0.162634559672906 0.02" size="0.1 0.01"/>
      <geom name="rotor4_collision" class="collision" type="cylinder" pos="-0.162634559672906 0.162634559672906 0.02" size="0.1 0.01"/>
      <site name="rotor1" class="thrust" pos="0.162634559672906 0.162634559672906 0.02"/>
      <site name="rotor2" class="thrust" pos="0.162634559672906 -0.162634559672906 0.02"/>
      <site name="rotor3" class="thrust" pos="-0.162634559672906 -0.162634559672906 0.02"/>
      <site name="rotor4" class="thrust" pos="-0.162634559672906 0.162634559672906 0.02"/>
      <site name="imu" pos="0 0 0" size="0.01" group="5"/>
    </body>
  </worldbody>

  <actuator>
    <general name="thrust1" class="thrust" site="rotor1" gear="0 0 1 0 0 -0.0239616613418530"/>
    <general name="thrust2" class="thrust" site="rotor2" gear="0 0 1 0 0 0.0239616613418530"/>
    <general name="thrust3" class="thrust" site="rotor3" gear="0 0 1 0 0 -0.0239616613418530"/>
    <general name="thrust4" class="thrust" site="rotor4" gear="0 0 1 0 0 0.0239616613418530"/>
  </actuator>

  <keyframe>
    <!-- Level at 1 m, each rotor at m g / 4 = 0.65 * 9.81 / 4 N. -->
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="1.594125 1.594125 1.594125 1.594125"/>
  </keyframe>
</mujoco>
