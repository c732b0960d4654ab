<!-- The world mjpid flies a vehicle in: a floor, a light, cameras, sky and haze.
     scene.xml includes it after the reference quadrotor; `--model VEHICLE.xml` attaches a
     user's vehicle into it (mjpid.sim.scene.scene_spec, with mujoco.MjSpec). No vehicle here. -->
<mujoco model="arena">
  <statistic center="1 1 1" extent="3"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-120" elevation="-25" offwidth="1920" offheight="1080"/>
  </visual>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.3 0.5 0.7" rgb2="0 0 0" width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="10 10" texuniform="true" reflectance="0.2"/>
  </asset>

  <worldbody>
    <light name="sun" pos="1 1 5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <camera name="overview" pos="1 -2.6 4.2" xyaxes="1 0 0 0 3.4 3.6"/>
    <camera name="top" pos="1 1 6" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
