<!--
  mjpid reference quadrotor: the OS4-style parameter set of Sharifi & Alasty (2022),
  used by Jokar & Alasty (ICRoM 2025) through "a simplified mathematical model".
  See models/README.md for units, sources and conventions.

  This file is the single source of truth for every physical number in mjpid:
  mass and inertia (inertial), arm length (rotor site positions), the thrust and
  drag-torque coefficients b and d (custom numerics), the yaw reaction d/b (actuator
  gear) and the rotor limit (actuator ctrlrange). Python reads them from the
  compiled model; nothing is copied into code.

  Frames: world z up; body x forward, y left, z up ("+" configuration).
  Rotor i sits at site rotor<i>; its actuator's control is the rotor thrust
  f_i = b * Omega_i^2 in newtons, and the gear folds the yaw reaction torque
  -/+ d * Omega_i^2 = -/+ (d/b) f_i into the same actuator.
-->
<mujoco model="quadrotor">
  <compiler angle="radian" autolimits="true"/>

  <!-- RK4 at 1 ms: the integrator the analytic models reproduce step for step. -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>

  <custom>
    <!-- b: rotor thrust coefficient, N s^2 (thrust = b Omega^2). -->
    <numeric name="thrust_coefficient" data="3.13e-5"/>
    <!-- d: rotor drag-torque coefficient, N m s^2 (yaw reaction = d Omega^2). -->
    <numeric name="torque_coefficient" data="7.5e-7"/>
    <!-- The reference vehicle: the paper's Eq. 1 must hold for it, so `mjpid validate`
         fails where Eq. 1 and MuJoCo disagree beyond tolerance (a regression test of the
         paper's model). Leave it out of vehicles of your own (docs/trust.md). -->
    <numeric name="eq1_reference" data="1"/>
  </custom>

  <default>
    <default class="quadrotor">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" contype="1" conaffinity="0" rgba="0.3 0.3 0.9 0.3"/>
      </default>
      <!-- Thrust along the rotor site's z axis; ctrl in N, 0 .. b * 350^2 (Omega_max = 350 rad/s). -->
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
    <body name="quadrotor" pos="0 0 1" childclass="quadrotor">
      <freejoint name="root"/>
      <!-- Explicit inertial: geoms are massless, so these are the vehicle's only mass properties. -->
      <inertial pos="0 0 0" mass="0.65" diaginertia="7.5e-3 7.5e-3 1.3e-2"/>

      <camera name="track" pos="-1.2 -1.2 0.9" xyaxes="0.707 -0.707 0 0.35 0.35 0.87" mode="trackcom"/>
      <camera name="chase" pos="-1.5 0 0.5" xyaxes="0 -1 0 0.3 0 1" mode="track"/>

      <geom name="core" class="visual" type="box" size="0.05 0.05 0.02" material="frame"/>
      <geom name="arm1" class="visual" type="capsule" fromto="0.03 0 0 0.23 0 0" size="0.008" material="arm_front"/>
      <geom name="arm2" class="visual" type="capsule" fromto="0 -0.03 0 0 -0.23 0" size="0.008" material="arm"/>
      <geom name="arm3" class="visual" type="capsule" fromto="-0.03 0 0 -0.23 0 0" size="0.008" material="arm"/>
      <geom name="arm4" class="visual" type="capsule" fromto="0 0.03 0 0 0.23 0" size="0.008" material="arm"/>
      <geom name="prop1" class="visual" type="cylinder" pos="0.23 0 0.02" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop2" class="visual" type="cylinder" pos="0 -0.23 0.02" size="0.1 0.003" material="prop_cw"/>
      <geom name="prop3" class="visual" type="cylinder" pos="-0.23 0 0.02" size="0.1 0.003" material="prop_ccw"/>
      <geom name="prop4" class="visual" type="cylinder" pos="0 0.23 0.02" size="0.1 0.003" material="prop_cw"/>
      <geom name="leg_front" class="visual" type="capsule" fromto="0.04 0 -0.02 0.06 0 -0.06" size="0.005" material="frame"/>
      <geom name="leg_back" class="visual" type="capsule" fromto="-0.04 0 -0.02 -0.06 0 -0.06" size="0.005" material="frame"/>

      <geom name="hull_collision" class="collision" type="box" size="0.06 0.06 0.04" pos="0 0 -0.02"/>
      <geom name="rotor1_collision" class="collision" type="cylinder" pos="0.23 0 0.02" size="0.1 0.01"/>
      <geom name="rotor2_collision" class="collision" type="cylinder" pos="0 -0.23 0.02" size="0.1 0.01"/>
      <geom name="rotor3_collision" class="collision" type="cylinder" pos="-0.23 0 0.02" size="0.1 0.01"/>
      <geom name="rotor4_collision" class="collision" type="cylinder" pos="0 0.23 0.02" size="0.1 0.01"/>

      <!-- Rotor sites at arm length l = 0.23 m, "+" layout; z offset does not change the
           torque of a z-directed thrust. -->
      <site name="rotor1" class="thrust" pos="0.23 0 0.02"/>
      <site name="rotor2" class="thrust" pos="0 -0.23 0.02"/>
      <site name="rotor3" class="thrust" pos="-0.23 0 0.02"/>
      <site name="rotor4" class="thrust" pos="0 0.23 0.02"/>
      <site name="imu" pos="0 0 0" size="0.01" group="5"/>
    </body>
  </worldbody>

  <actuator>
    <!-- gear = (force_xyz, torque_xyz) per newton of thrust; torque z = -/+ d/b
         = -/+ 7.5e-7 / 3.13e-5 m: rotors 1 and 3 react with -d Omega^2, rotors 2 and 4 with +d Omega^2. -->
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
