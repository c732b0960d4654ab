"""The cascades' shared limits (`mjpid.control.limits`): the tilt limits checked against
the thrust direction the setpoints give (recomputed from the Euler angles), the scalar
and array forms against each other, and `pid_tilt` against `pid`."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mjpid.apps.controllers import make_controller
from mjpid.control import CascadeDesign, CascadePID
from mjpid.control.batched import BatchedCascadePID
from mjpid.control.limits import ARRAY, SCALAR, clip_vertical, tilt_cosine, tilt_setpoints
from mjpid.errors import ConfigError

from .test_pid import _obs

G = 9.81
LIMIT = math.radians(25.0)


def _thrust_tilt(theta: float, phi: float) -> float:
    """Angle of the body z axis from the vertical for ZYX Euler (phi, theta, 0), rad: R e3
    = (cos phi sin theta, -sin phi, cos phi cos theta)."""
    return math.acos(math.cos(phi) * math.cos(theta))


def test_per_axis_limits_roll_and_pitch_each_so_a_diagonal_tilts_further():
    theta, phi, fwd, left = tilt_setpoints(100.0, 100.0, G, LIMIT, "per_axis")
    assert theta == pytest.approx(LIMIT) and phi == pytest.approx(-LIMIT)
    # Hand: cos(total) = cos^2 25 deg = 0.82139 -> 34.775 deg, not 25.
    assert math.degrees(_thrust_tilt(theta, phi)) == pytest.approx(34.775, abs=0.001)
    assert fwd == pytest.approx(G * math.tan(LIMIT))
    assert left == pytest.approx(G * math.tan(LIMIT) / math.cos(LIMIT))


@pytest.mark.parametrize("direction_deg", [0.0, 30.0, 45.0, 90.0, 135.0, 200.0, 315.0])
def test_total_limits_the_thrust_vector_and_keeps_the_direction(direction_deg):
    a = math.radians(direction_deg)
    for magnitude in (1.0, 3.0, 50.0):
        a_fwd, a_left = magnitude * math.cos(a), magnitude * math.sin(a)
        theta, phi, fwd, left = tilt_setpoints(a_fwd, a_left, G, LIMIT, "total")
        # The thrust direction from the angles, independently of the function's algebra.
        r_e3 = (math.cos(phi) * math.sin(theta), -math.sin(phi), math.cos(phi) * math.cos(theta))
        wanted = min(math.atan(magnitude / G), LIMIT)
        assert _thrust_tilt(theta, phi) == pytest.approx(wanted, abs=1e-12)
        # Horizontal direction kept: r_e3's (x, y) is along (a_fwd, a_left).
        assert math.atan2(r_e3[1], r_e3[0]) == pytest.approx(a if a <= math.pi else a - 2 * math.pi)
        # What it lets through is the limited command at hover thrust: |a_h| = g tan(tilt).
        assert math.hypot(fwd, left) == pytest.approx(G * math.tan(wanted), rel=1e-12)
        assert math.atan2(left, fwd) == pytest.approx(math.atan2(a_left, a_fwd), abs=1e-12)


def test_within_the_limit_both_modes_give_the_same_setpoints():
    per_axis = tilt_setpoints(2.0, -1.5, G, LIMIT, "per_axis")
    total = tilt_setpoints(2.0, -1.5, G, LIMIT, "total")
    assert per_axis == total


@pytest.mark.parametrize("mode", ["per_axis", "total"])
def test_scalar_and_array_forms_agree(mode):
    rng = np.random.default_rng(3)
    a = rng.normal(scale=8.0, size=(64, 2))
    batch = tilt_setpoints(a[:, 0], a[:, 1], G, LIMIT, mode, ops=ARRAY)
    for i in range(len(a)):
        one = tilt_setpoints(float(a[i, 0]), float(a[i, 1]), G, LIMIT, mode, ops=SCALAR)
        np.testing.assert_allclose([b[i] for b in batch], one, rtol=1e-14, atol=1e-14)
    z = rng.normal(scale=20.0, size=8)
    np.testing.assert_array_equal(
        clip_vertical(z, 10.0, ops=ARRAY), [clip_vertical(float(v), 10.0) for v in z]
    )
    assert tilt_cosine(0.0, math.radians(70.0), 0.5) == 0.5  # cos 70 deg = 0.34 < 0.5


def test_pid_tilt_holds_25_deg_total_where_pid_tilts_to_35(reference):
    params = reference[1]
    far = _obs(reference_position=[100.0, -100.0, 1.0])
    tilts = {}
    for spec in ("pid", "pid_tilt"):
        ctrl = make_controller(spec, params, 0.01)
        out = ctrl.act(far)
        tilts[spec] = math.degrees(_thrust_tilt(out.references[1], out.references[0]))
    assert tilts["pid"] == pytest.approx(34.775, abs=0.001)
    assert tilts["pid_tilt"] == pytest.approx(25.0, abs=1e-9)
    # Near the setpoint the two are the same controller.
    near = _obs(reference_position=[0.3, -0.2, 1.1])
    a = make_controller("pid", params, 0.01).act(near)
    b = make_controller("pid_tilt", params, 0.01).act(near)
    np.testing.assert_array_equal(a.thrusts, b.thrusts)


def test_batched_pid_tilt_matches_the_scalar_one(reference):
    params = reference[1]
    design = dataclasses.replace(CascadeDesign.load(), tilt_limit="total")
    scalar = CascadePID(params, design, dt=0.01)
    batched = BatchedCascadePID(params, 1, design, dt=0.01)
    obs = _obs(reference_position=[5.0, 3.0, 1.5], euler=[0.1, -0.05, 0.3])
    one = scalar.act(obs)
    many = batched.act({k: v[None] for k, v in obs.items()})
    np.testing.assert_allclose(many.references[0], one.references, atol=1e-12)
    np.testing.assert_allclose(many.thrusts[0], one.thrusts, atol=1e-12)


def test_an_unknown_tilt_limit_is_refused():
    with pytest.raises(ConfigError, match="tilt_limit must be one of per_axis, total"):
        dataclasses.replace(CascadeDesign.load(), tilt_limit="cone")
