"""The cascade's loop arithmetic (`mjpid.control.cascade`), which the scalar `CascadePID`
and `BatchedCascadePID` both call: each function by hand, and one vehicle's form (floats
with `SCALAR`, (4,) arrays) against a batch's ((E,) and (E, 4) arrays with `ARRAY`) row
by row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjpid.control import cascade
from mjpid.control.gains import CascadeDesign
from mjpid.control.limits import ARRAY, SCALAR, BatchedThrustCap, attitude_first
from mjpid.paths import DEFAULT_SCENE
from mjpid.sim.mixer import Mixer
from mjpid.sim.vehicle import load_model


def test_back_calculation_by_hand_and_frozen_correction_without_ki():
    # e_i + dt (e_p + (v - u) / (Ki Tt)) = 0.1 + 0.01 (0.5 + (1 - 3) / (2 * 0.5)) = 0.085
    got = cascade.back_calculation(0.1, 0.5, 1.0, 3.0, 2.0, 0.5, 0.01, 10.0, SCALAR)
    assert got == pytest.approx(0.085, rel=1e-15)
    # Ki = 0: no correction (no division by zero); the clamp at +-limit.
    got = cascade.back_calculation(0.1, 0.5, 1.0, 3.0, 0.0, 0.5, 0.01, 10.0, SCALAR)
    assert got == pytest.approx(0.105, rel=1e-15)
    assert cascade.back_calculation(0.1, 50.0, 0.0, 0.0, 1.0, 1.0, 1.0, 2.0, SCALAR) == 2.0


def test_bumpless_rescale_keeps_ki_times_integral():
    # x/y: Ki 2 -> 4 halves e_i (Ki e_i continuous); Ki -> 0 keeps it; the clamp binds.
    assert cascade.rescaled_xy_integral(0.3, 2.0, 4.0, 1.0, SCALAR) == pytest.approx(0.15)
    assert cascade.rescaled_xy_integral(0.3, 2.0, 0.0, 1.0, SCALAR) == 0.3
    assert cascade.rescaled_xy_integral(0.3, 4.0, 1.0, 1.0, SCALAR) == 1.0
    inner = cascade.rescaled_inner_integral(
        np.array([0.3, 0.3, 0.3, 0.3]),
        np.array([2.0, 2.0, 2.0, 4.0]),
        np.array([4.0, 2.0, 0.0, 1.0]),
        np.full(4, 1.0),
    )
    np.testing.assert_allclose(inner, [0.15, 0.3, 0.3, 1.0], rtol=1e-15)


def test_prefilter_passes_the_reference_rate_and_lowpasses_a_jump():
    # A ramp r = v t started on the reference: LP follows it exactly (the rate passes).
    lp, v, dt, gain = 0.0, 0.2, 0.01, 0.3
    for k in range(1, 50):
        lp = cascade.prefilter(lp, gain, v * k * dt, v, dt)
    assert lp == pytest.approx(v * 49 * dt, abs=1e-15)
    # A jump of 1 with no rate: 1 - (1 - gain)^k after k steps.
    lp = 0.0
    for _ in range(5):
        lp = cascade.prefilter(lp, gain, 1.0, None, dt)
    assert lp == pytest.approx(1.0 - (1.0 - gain) ** 5, rel=1e-14)
    assert cascade.weighted_error(0.5, 2.0, 1.0, 0.25) == pytest.approx(1.25)
    assert cascade.yaw_error(math.pi - 0.1, -math.pi + 0.1) == pytest.approx(-0.2, abs=1e-12)


def test_one_vehicle_form_equals_each_row_of_the_batch_form():
    params = load_model(DEFAULT_SCENE)[1]
    design = CascadeDesign.load()
    mixer = Mixer(params)
    one = cascade.Allocation(
        params, design, lambda t, x, y: attitude_first(t, x, y, mixer), ops=SCALAR
    )
    batch = cascade.Allocation(params, design, BatchedThrustCap(mixer), ops=ARRAY)
    rng = np.random.default_rng(1)
    e = 6
    commands = rng.normal(0.0, 5.0, (e, 4))
    commands[0] = (60.0, 60.0, 0.0, 8.0)  # near full thrust with large torques: capped
    euler = rng.normal(0.0, 0.3, (e, 3))
    wrench = batch.wrench(commands, euler)
    applied = batch.applied(wrench, euler)
    gains = rng.uniform(0.0, 3.0, (e, 4, 3))
    errors = rng.normal(size=(e, 4, 3))
    commands_b = cascade.inner_commands(gains, errors)
    integral = rng.uniform(-1.0, 1.0, (e, 4))
    limits = np.full(4, 0.8)
    stepped = cascade.back_calculation(
        integral, errors[:, :, 0], applied, commands, gains[:, :, 1], 0.7, 0.01, limits, ARRAY
    )
    acc = rng.normal(0.0, 3.0, (e, 2))
    psi = rng.uniform(-3.0, 3.0, e)
    frame = cascade.yaw_frame(acc[:, 0], acc[:, 1], psi, ARRAY)
    for i in range(e):
        np.testing.assert_allclose(one.wrench(commands[i], euler[i]), wrench[i], rtol=1e-14)
        np.testing.assert_allclose(one.applied(wrench[i], euler[i]), applied[i], rtol=1e-14)
        assert np.array_equal(cascade.inner_commands(gains[i], errors[i]), commands_b[i])
        alone = cascade.back_calculation(
            integral[i],
            errors[i, :, 0],
            applied[i],
            commands[i],
            gains[i, :, 1],
            0.7,
            0.01,
            limits,
            ARRAY,
        )
        assert np.array_equal(alone, stepped[i])
        scalar = cascade.yaw_frame(float(acc[i, 0]), float(acc[i, 1]), float(psi[i]), SCALAR)
        np.testing.assert_allclose(scalar, [f[i] for f in frame], rtol=1e-14, atol=1e-15)
    # Row 0's collective is the attitude-first cap, below m (g + a_z) / tilt_cos.
    a_z = min(commands[0, 3], design.max_vertical_accel)
    tilt_cos = max(math.cos(euler[0, 0]) * math.cos(euler[0, 1]), design.min_tilt_cos)
    uncapped = params.mass * (params.gravity + a_z) / tilt_cos
    cap = mixer.max_total_thrust((wrench[0, 1], wrench[0, 2]))
    assert wrench[0, 0] == pytest.approx(cap, rel=1e-14) and cap < uncapped
