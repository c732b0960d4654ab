"""Shared fixtures: the reference model and a writer for other quadrotor MJCFs."""

from __future__ import annotations

import pytest

from mjpid.params import load_model
from mjpid.paths import DEFAULT_MODEL

from .mjcf_factory import write_quadrotor


@pytest.fixture(scope="session")
def reference():
    """(MjModel, QuadrotorParams, ModelLayout) of models/quadrotor.xml."""
    return load_model(DEFAULT_MODEL)


@pytest.fixture(scope="session")
def heavy_model_path(tmp_path_factory):
    """A second quadrotor following the same conventions: heavier, longer arms, other b, d."""
    path = tmp_path_factory.mktemp("models") / "heavy.xml"
    write_quadrotor(
        path,
        mass=1.2,
        inertia=(0.012, 0.014, 0.022),
        arm=0.3,
        b=4.2e-5,
        d=9.0e-7,
        thrust_max=6.0,
    )
    return path
