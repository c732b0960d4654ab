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
    integrator="RK4",
    com=(0.0, 0.0, 0.0),
    site_euler=None,
    option="",
    fullinertia=None,
    eq1_reference=False,
) -> str:
    """An MJCF quadrotor (or N-rotor: rotor_xy and yaw_signs of length N). `site_euler`:
    per-rotor site orientation (rad, xyz Euler) or None; `option`: extra <option> attributes;
    `fullinertia`: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz) in place of the diagonal `inertia`;
    `eq1_reference`: mark it the reference vehicle (Eq. 1 must hold for it)."""
    numeric = {"thrust_coefficient": b, "torque_coefficient": d}
    custom = "".join(f'<numeric name="{n}" data="{numeric[n]}"/>' for n in numerics)
    custom += '<numeric name="eq1_reference" data="1"/>' if eq1_reference else ""
    custom = f"<custom>{custom}</custom>" if custom else ""
    euler = site_euler or [(0.0, 0.0, 0.0)] * len(rotor_xy)
    sites = "".join(
        f'<site name="rotor{i + 1}" pos="{arm * x} {arm * y} 0.01" euler="{e[0]} {e[1]} {e[2]}"/>'
        for i, ((x, y), e) in enumerate(zip(rotor_xy, euler, strict=True))
    )
    acts = "".join(
        f'<general name="thrust{i + 1}" site="rotor{i + 1}" ctrlrange="0 {thrust_max}" '
        f'gear="0 0 1 0 0 {yaw_signs[i] * d / b!r}"/>'
        for i in range(n_actuators)
    )
    joint = '<freejoint name="root"/>' if free_joint else ""
    inertial = (
        f'diaginertia="{inertia[0]} {inertia[1]} {inertia[2]}"'
        if fullinertia is None
        else 'fullinertia="' + " ".join(str(v) for v in fullinertia) + '"'
    )
    return f"""<mujoco model="test_quadrotor">
  <compiler angle="radian"/>
  <option timestep="{timestep}" integrator="{integrator}" {option}/>
  {custom}
  <worldbody>
    <body name="vehicle" pos="0 0 1">
      {joint}
      <inertial pos="{com[0]} {com[1]} {com[2]}" mass="{mass}" {inertial}/>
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
