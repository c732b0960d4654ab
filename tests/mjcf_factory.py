"""Writes small quadrotor MJCF files for tests (variants and deliberately broken ones).

Independent of models/quadrotor.xml: a second model that follows the same conventions
must load and validate with no change to the code.
"""

from __future__ import annotations

from pathlib import Path

ROTOR_XY = ((1, 0), (0, -1), (-1, 0), (0, 1))
YAW = (-1, 1, -1, 1)


def quadrotor_xml(
    mass=1.0,
    inertia=(0.01, 0.01, 0.02),
    arm=0.25,
    b=4e-5,
    d=1e-6,
    thrust_max=5.0,
    *,
    free_joint=True,
    n_actuators=4,
    numerics=("thrust_coefficient", "torque_coefficient"),
    yaw_signs=YAW,
    rotor_xy=ROTOR_XY,
    timestep=0.001,
) -> str:
    numeric = {"thrust_coefficient": b, "torque_coefficient": d}
    custom = "".join(f'<numeric name="{n}" data="{numeric[n]}"/>' for n in numerics)
    sites = "".join(
        f'<site name="rotor{i + 1}" pos="{arm * x} {arm * y} 0.01"/>'
        for i, (x, y) in enumerate(rotor_xy)
    )
    acts = "".join(
        f'<general name="thrust{i + 1}" site="rotor{i + 1}" ctrlrange="0 {thrust_max}" '
        f'gear="0 0 1 0 0 {yaw_signs[i] * d / b!r}"/>'
        for i in range(n_actuators)
    )
    joint = '<freejoint name="root"/>' if free_joint else ""
    return f"""<mujoco model="test_quadrotor">
  <option timestep="{timestep}" integrator="RK4"/>
  <custom>{custom}</custom>
  <worldbody>
    <body name="vehicle" pos="0 0 1">
      {joint}
      <inertial pos="0 0 0" mass="{mass}" diaginertia="{inertia[0]} {inertia[1]} {inertia[2]}"/>
      <geom name="hull" type="box" size="0.08 0.08 0.03" density="0"/>
      {sites}
    </body>
  </worldbody>
  <actuator>{acts}</actuator>
</mujoco>
"""


def write_quadrotor(path: Path, *args, **kwargs) -> Path:
    Path(path).write_text(quadrotor_xml(*args, **kwargs))
    return Path(path)
