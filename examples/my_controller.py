"""A plug-in controller (docs/controllers.md): mjpid check-controller examples/my_controller.py:make"""

import numpy as np

from mjpid.control.base import ControlOutput
from mjpid.sim.mixer import Mixer


class MyController:
    name = "my_controller"  # a position PID sets tilt and thrust, an attitude PD the torques
    kp, kd, ki = np.array([1.5, 1.5, 25.0]), np.array([2.0, 2.0, 10.0]), 20.0  # 1/s^2, 1/s, 1/s^3

    def __init__(self, params, dt):  # params: mjpid.sim.vehicle.QuadrotorParams; dt: s
        self.params, self.dt, self.mixer = params, dt, Mixer(params)
        self.reset()

    def reset(self):  # forget everything: called before every episode
        self.z_integral = 0.0  # m s

    def act(self, obs):  # world frame, SI units (docs/controllers.md)
        p, e = self.params, obs["reference_position"] - obs["position"]  # m
        self.z_integral += e[2] * self.dt
        acc = self.kp * e + self.kd * (obs["reference_velocity"] - obs["velocity"])  # m/s^2
        acc[2] += self.ki * self.z_integral
        c, s = np.cos(obs["euler"][2]), np.sin(obs["euler"][2])  # to yaw-aligned axes:
        tilt_d = np.clip([s * acc[0] - c * acc[1], c * acc[0] + s * acc[1]], -4.0, 4.0) / p.gravity
        ref = np.append(tilt_d, obs["reference_yaw"])  # (roll, pitch, yaw) setpoint, rad
        err = (ref - obs["euler"] + np.pi) % (2 * np.pi) - np.pi
        torque = p.inertia * (50.0 * err - 10.0 * obs["body_rates"])  # N m
        tilt = max(np.cos(obs["euler"][0]) * np.cos(obs["euler"][1]), 0.5)
        inputs = np.array([p.mass * (p.gravity + acc[2]) / tilt, *torque])  # N, N m
        mixed = self.mixer.mix(inputs[None])  # rotor thrusts within their limits, N
        return ControlOutput(
            thrusts=mixed.thrusts[0], inputs=inputs, saturated=bool(mixed.saturated[0]),
            references=np.append(ref, obs["reference_position"][2]), measurements=np.append(obs["euler"], obs["position"][2]),
            errors=np.zeros((4, 3)), commands=np.zeros(4), gains=np.zeros((4, 3)))  # fmt: skip


def make(params, dt):  # the factory: (vehicle parameters, control period s) -> Controller
    return MyController(params, dt)
