<!--
  A small hexarotor of Crazyflie-like size and mass (36 g, 5 cm arms), to show that one
  loop design flies vehicles of very different scale: the cascade's gains are set on
  accelerations, and the wrench it asks for scales with the model's m and J.
  The numbers are plausible for a micro vehicle, not a measured one.

  Frames: world z up; body x forward, y left, z up. Rotors 1..6 every 60 degrees from the
  front, clockwise seen from above (front, front-right, back-right, back, back-left,
  front-left), at 0.05 m from the centre; spin directions alternate, so the yaw reaction
  (gear's last component, d/b = 0.006 m) alternates -, +, -, +, -, +. Each actuator's
  control is the rotor thrust f = b Omega^2 in newtons, 0 .. 0.13 N (thrust/weight 2.2).
-->
<mujoco model="hexarotor">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>

  <custom>
    <!-- b: rotor thrust coefficient, N s^2; d: drag-torque coefficient, N m s^2. -->
    <numeric name="thrust_coefficient" data="2.88e-08"/>
    <numeric name="torque_coefficient" data="1.728e-10"/>
  </custom>

  <default>
    <default class="hexarotor">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" contype="1" conaffinity="0" rgba="0.3 0.3 0.9 0.3"/>
      </default>
      <default class="thrust">
        <site type="cylinder" size="0.002 0.001" group="5" rgba="1 1 0 1"/>
        <general ctrlrange="0 0.13"/>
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
    <body name="hexarotor" pos="0 0 1" childclass="hexarotor">
      <freejoint name="root"/>
      <!-- Explicit inertial: geoms are massless. -->
      <inertial pos="0 0 0" mass="0.036" diaginertia="1.7e-5 1.7e-5 3.0e-5"/>

      <camera name="track" pos="-0.3 -0.3 0.22" xyaxes="0.707 -0.707 0 0.35 0.35 0.87" mode="trackcom"/>
      <camera name="chase" pos="-0.35 0 0.12" xyaxes="0 -1 0 0.3 0 1" mode="track"/>

      <geom name="core" class="visual" type="box" size="0.015 0.015 0.005" material="frame"/>
      <geom name="arm1" class="visual" type="capsule" fromto="0 0 0 0.05 0 0" size="0.002" material="arm_front"/>
      <geom name="arm2" class="visual" type="capsule" fromto="0 0 0 0.025 -0.04330127019 0" size="0.002" material="arm"/>
      <geom name="arm3" class="visual" type="capsule" fromto="0 0 0 -0.025 -0.04330127019 0" size="0.002" material="arm"/>
      <geom name="arm4" class="visual" type="capsule" fromto="0 0 0 -0.05 0 0" size="0.002" material="arm"/>
      <geom name="arm5" class="visual" type="capsule" fromto="0 0 0 -0.025 0.04330127019 0" size="0.002" material="arm"/>
      <geom name="arm6" class="visual" type="capsule" fromto="0 0 0 0.025 0.04330127019 0" size="0.002" material="arm"/>
      <geom name="prop1" class="visual" type="cylinder" pos="0.05 0 0.006" size="0.02 0.001" material="prop_ccw"/>
      <geom name="prop2" class="visual" type="cylinder" pos="0.025 -0.04330127019 0.006" size="0.02 0.001" material="prop_cw"/>
      <geom name="prop3" class="visual" type="cylinder" pos="-0.025 -0.04330127019 0.006" size="0.02 0.001" material="prop_ccw"/>
      <geom name="prop4" class="visual" type="cylinder" pos="-0.05 0 0.006" size="0.02 0.001" material="prop_cw"/>
      <geom name="prop5" class="visual" type="cylinder" pos="-0.025 0.04330127019 0.006" size="0.02 0.001" material="prop_ccw"/>
      <geom name="prop6" class="visual" type="cylinder" pos="0.025 0.04330127019 0.006" size="0.02 0.001" material="prop_cw"/>
      <geom name="hull_collision" class="collision" type="box" size="0.016 0.016 0.008" pos="0 0 -0.003"/>
      <geom name="rotor1_collision" class="collision" type="cylinder" pos="0.05 0 0.006" size="0.02 0.002"/>
      <geom name="rotor2_collision" class="collision" type="cylinder" pos="0.025 -0.04330127019 0.006" size="0.02 0.002"/>
      <geom name="rotor3_collision" class="collision" type="cylinder" pos="-0.025 -0.04330127019 0.006" size="0.02 0.002"/>
      <geom name="rotor4_collision" class="collision" type="cylinder" pos="-0.05 0 0.006" size="0.02 0.002"/>
      <geom name="rotor5_collision" class="collision" type="cylinder" pos="-0.025 0.04330127019 0.006" size="0.02 0.002"/>
      <geom name="rotor6_collision" class="collision" type="cylinder" pos="0.025 0.04330127019 0.006" size="0.02 0.002"/>
      <site name="rotor1" class="thrust" pos="0.05 0 0.006"/>
      <site name="rotor2" class="thrust" pos="0.025 -0.04330127019 0.006"/>
      <site name="rotor3" class="thrust" pos="-0.025 -0.04330127019 0.006"/>
      <site name="rotor4" class="thrust" pos="-0.05 0 0.006"/>
      <site name="rotor5" class="thrust" pos="-0.025 0.04330127019 0.006"/>
      <site name="rotor6" class="thrust" pos="0.025 0.04330127019 0.006"/>
      <site name="imu" pos="0 0 0" size="0.003" group="5"/>
    </body>
  </worldbody>

  <actuator>
    <general name="thrust1" class="thrust" site="rotor1" gear="0 0 1 0 0 -0.006"/>
    <general name="thrust2" class="thrust" site="rotor2" gear="0 0 1 0 0 0.006"/>
    <general name="thrust3" class="thrust" site="rotor3" gear="0 0 1 0 0 -0.006"/>
    <general name="thrust4" class="thrust" site="rotor4" gear="0 0 1 0 0 0.006"/>
    <general name="thrust5" class="thrust" site="rotor5" gear="0 0 1 0 0 -0.006"/>
    <general name="thrust6" class="thrust" site="rotor6" gear="0 0 1 0 0 0.006"/>
  </actuator>

  <keyframe>
    <!-- Level at 1 m, each rotor at m g / 6 = 0.036 * 9.81 / 6 N. -->
    <key name="hover" qpos="0 0 1 1 0 0 0" ctrl="0.05886 0.05886 0.05886 0.05886 0.05886 0.05886"/>
  </keyframe>
</mujoco>
