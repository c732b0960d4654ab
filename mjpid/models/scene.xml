<!-- The reference quadrotor in the arena (floor, light, cameras): the scene mjpid flies and renders. -->
<mujoco model="quadrotor_scene">
  <include file="quadrotor.xml"/>
  <include file="arena.xml"/>
</mujoco>
