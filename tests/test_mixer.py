"""Eq. 2 (corrected yaw row), its inverse, saturation, and the signs MuJoCo agrees with."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjpid.sim.mixer import Mixer


@pytest.fixture(scope="module")
def mixer(reference):
    return Mixer(reference[1])


def test_eq2_by_hand(mixer, reference):
    p = reference[1]
    b, d = p.thrust_coefficient, p.torque_coefficient
    omega = np.array([200.0, 210.0, 220.0, 230.0])
    w = omega**2
    expected = [
        b * w.sum(),
        b * (w[3] - w[1]),
        b * (w[2] - w[0]),
        d * (-w[0] + w[1] - w[2] + w[3]),
    ]
    np.testing.assert_allclose(mixer.inputs_from_omega(omega), expected, rtol=1e-14)
    np.testing.assert_allclose(mixer.inputs(b * w), expected, rtol=1e-13)


def test_equal_rotors_give_zero_torque_and_the_printed_row_would_not(mixer, reference):
    p = reference[1]
    u = mixer.inputs(np.full(4, p.hover_thrust))
    assert u[0] == pytest.approx(p.mass * p.gravity)
    assert np.all(np.abs(u[1:]) < 1e-15)
    w = np.full(4, p.hover_omega**2)
    printed_u4 = p.torque_coefficient * (w[3] + w[1] - w[0] + w[2])  # Eq. 2 as printed
    assert printed_u4 == pytest.approx(2.0 * p.torque_coefficient * p.hover_omega**2)
    assert printed_u4 > 0.07  # N m: the typo would spin the vehicle up at hover


def _angular_acceleration(reference, thrusts):
    """MuJoCo's body angular acceleration at level attitude for the given thrusts."""
    model, _, layout = reference
    data = mujoco.MjData(model)
    data.ctrl[:] = thrusts
    mujoco.mj_forward(model, data)
    return data.qacc[layout.qvel_adr + 3 : layout.qvel_adr + 6].copy()


@pytest.mark.parametrize(
    ("rotors_up", "axis"),
    [((4,), 1), ((3,), 2), ((2, 4), 3)],
    ids=["rotor4-rolls-positive", "rotor3-pitches-positive", "rotors2and4-yaw-positive"],
)
def test_mixer_signs_and_mujoco_agree(mixer, reference, rotors_up, axis):
    p = reference[1]
    thrusts = np.full(4, p.hover_thrust)
    for r in rotors_up:
        thrusts[r - 1] += 0.2
    u = mixer.inputs(thrusts)
    assert u[axis] > 0
    alpha = _angular_acceleration(reference, thrusts)
    assert alpha[axis - 1] > 0
    # MuJoCo's angular acceleration at rest is Eq. 2's torque over inertia, every axis.
    torque = np.array([p.arm_length * u[1], p.arm_length * u[2], u[3]])
    np.testing.assert_allclose(alpha, torque / p.inertia, rtol=1e-10, atol=1e-12)


def test_inverse_round_trip(mixer, reference):
    rng = np.random.default_rng(1)
    p = reference[1]
    f = rng.uniform(p.thrust_min, p.thrust_max, size=(500, 4))
    np.testing.assert_allclose(mixer.thrusts(mixer.inputs(f)), f, atol=1e-12)


def test_feasible_request_is_not_saturated(mixer, reference):
    p = reference[1]
    u = np.array([[p.mass * p.gravity, 0.1, -0.1, 0.005]])
    out = mixer.mix(u)
    assert not out.saturated[0]
    np.testing.assert_allclose(mixer.inputs(out.thrusts), u, atol=1e-12)


def test_saturation_keeps_total_thrust_then_tilt_direction(mixer, reference):
    p = reference[1]
    u = np.array([[p.mass * p.gravity, 6.0, 3.0, 0.05]])  # far beyond what rotors give
    out = mixer.mix(u)
    assert out.saturated[0]
    f = out.thrusts[0]
    assert np.all(f >= p.thrust_min - 1e-12) and np.all(f <= p.thrust_max + 1e-12)
    got = mixer.inputs(f)
    assert got[0] == pytest.approx(p.mass * p.gravity)  # thrust kept
    assert got[1] / got[2] == pytest.approx(2.0)  # roll:pitch ratio kept
    assert got[1] > 0 and got[2] > 0


def test_thrust_beyond_four_rotors_is_clipped(mixer, reference):
    p = reference[1]
    out = mixer.mix(np.array([[10 * p.thrust_max, 0, 0, 0], [-1.0, 0, 0, 0]]))
    assert out.saturated.tolist() == [True, True]
    np.testing.assert_allclose(out.thrusts[0], p.thrust_max)
    np.testing.assert_allclose(out.thrusts[1], p.thrust_min)


def test_one_vehicle_saturation_path_matches_the_batched_one(mixer, reference):
    # The control loop mixes one request at a time through a scalar path; it must fit
    # exactly what the batched path fits, saturated or not, and a request's thrusts must
    # not depend on the other requests in its batch (a feasible one stays exact).
    _, p, _ = reference
    rng = np.random.default_rng(7)
    u = np.column_stack(
        [
            rng.uniform(-1.0, 4.4 * p.thrust_max, 2000),
            rng.uniform(-2.0, 2.0, (2000, 2)),
            rng.uniform(-0.05, 0.05, 2000),
        ]
    )
    batched = mixer.mix(u)
    assert 0.2 < batched.saturated.mean() < 1.0  # both branches of the fit are exercised
    for i in range(len(u)):
        one = mixer.mix(u[i])
        np.testing.assert_allclose(one.thrusts[0], batched.thrusts[i], rtol=0, atol=1e-12)
        assert one.saturated[0] == batched.saturated[i]
