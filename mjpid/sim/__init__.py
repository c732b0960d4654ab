"""The plant: the vehicle read from its MJCF (`vehicle`), state conventions (`state`), the
mixer, the dm_control Physics on every backend (`physics`), and the analytic models in
numpy, batched over N vehicles (`eq1`, `rigid_body`)."""

#: The plants a task runs on (`physics.make_physics`); kept here, import-light, so the
#: command line can list them without importing MuJoCo.
BACKENDS = ("mujoco", "eq1", "rigid_body")
