"""Analytic quadrotor models in numpy, batched over N vehicles: Eq. 1 and the rigid body."""

from mjpid.dynamics.eq1 import Eq1Model
from mjpid.dynamics.rigid_body import RigidBodyModel

__all__ = ["Eq1Model", "RigidBodyModel"]
