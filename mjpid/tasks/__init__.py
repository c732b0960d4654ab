"""Tracking tasks (dm_control suite style) on the MuJoCo, Eq. 1 and rigid-body backends."""

from mjpid.tasks.quadrotor import TrackingTask, load, task_names

__all__ = ["TrackingTask", "load", "task_names"]
