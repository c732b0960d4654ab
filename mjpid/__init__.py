"""mjpid: a MuJoCo-physics benchmark for adaptive, reinforcement-learned PID control of a quadrotor.

Reproduces Jokar & Alasty (ICRoM 2025), an A3C-tuned PID for quadcopter attitude and
trajectory tracking, on rigid-body physics. README.md is the overview; docs/index.md is the
manual, with the conventions (docs/conventions.md) and the JSON keys of every command
(docs/json.md).
"""

import os

# Off-screen GL for MuJoCo and dm_control (chosen when they are first imported); without
# it dm_control probes GLFW, which needs a display. `mjpid render` may switch to OSMesa.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
