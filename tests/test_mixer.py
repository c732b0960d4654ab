"""The allocation B from the model, its inverse, saturation, and the signs MuJoCo agrees
with; on the reference "+" vehicle against the paper's Eq. 2 (corrected yaw row) and the
Eq. 2 mixer mjpid used before B was read from the model (written out here)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjpid.sim.mixer import Mixer

YAW_SIGNS = np.array([-1.0, 1.0, -1.0, 1.0])


class Eq2Mixer:
    """The former mixer, literally: Eq. 2 over b on (u1 N, u2 N, u3 N, u4 N m), the roll and
    pitch torques being l u2 and l u3; priorities thrust, roll/pitch, yaw."""

    def __init__(self, b, d, lo, hi):
        self.a = np.array([[1, 1, 1, 1], [0, -1, 0, 1], [-1, 0, 1, 0], d / b * YAW_SIGNS])
        self.inv = np.linalg.inv(self.a)
        self.lo, self.hi = lo, hi

    def mix_one(self, u):
        lo, hi = self.lo, self.hi
        exact = self.inv @ u
        if exact.min() >= lo and exact.max() <= hi:  # feasible: as requested
            return exact, False
        u0, u2, u3, u4 = u
        u1 = min(max(u0, 4 * lo), 4 * hi)
        base = u1 / 4
        rp = [r[1] * u2 + r[2] * u3 for r in self.inv]
        yaw = [r[3] * u4 for r in self.inv]

        def fit(offsets, delta):
            room = math.inf
            for o, dd in zip(offsets, delta, strict=True):
                if abs(dd) > 1e-15:
                    room = min(room, ((hi if dd > 0 else lo) - o) / dd)
            return min(max(room, 0.0), 1.0)

        s_rp = fit([base] * 4, rp)
        offsets = [base + s_rp * dd for dd in rp]
        s_yaw = fit(offsets, yaw)
        f = [min(max(o + s_yaw * dd, lo), hi) for o, dd in zip(offsets, yaw, strict=True)]
        return np.array(f), bool(u1 != u0 or s_rp < 1 or s_yaw < 1)


@pytest.fixture(scope="module")
def mixer(reference):
    return Mixer(reference[1])


def test_allocation_of_the_plus_vehicle_is_eq2_with_arm_length(reference):
    p = reference[1]
    b, d, l = p.thrust_coefficient, p.torque_coefficient, 0.23  # models/README.md's table
    expected = np.array(
        [[1, 1, 1, 1], [0, -l, 0, l], [-l, 0, l, 0], d / b * YAW_SIGNS], dtype=float
    )
    np.testing.assert_allclose(p.allocation, expected, rtol=1e-12, atol=1e-15)


def test_eq2_by_hand(mixer, reference):
    p = reference[1]
    b, d, l = p.thrust_coefficient, p.torque_coefficient, 0.23
    omega = np.array([200.0, 210.0, 220.0, 230.0])
    w = omega**2
    expected = [
        b * w.sum(),
        l * b * (w[3] - w[1]),
        l * b * (w[2] - w[0]),
        d * (-w[0] + w[1] - w[2] + w[3]),
    ]
    np.testing.assert_allclose(mixer.inputs_from_omega(omega), expected, rtol=1e-13)
    np.testing.assert_allclose(mixer.inputs(b * w), expected, rtol=1e-13)


def test_reproduces_the_former_eq2_mixer_to_round_off(mixer, reference):
    # Wrench (T, l u2, l u3, u4) through B against (u1..u4) through the former Eq. 2 mixer,
    # feasible and saturated requests alike (priorities included).
    p = reference[1]
    old = Eq2Mixer(p.thrust_coefficient, p.torque_coefficient, 0.0, float(p.thrust_max[0]))
    rng = np.random.default_rng(3)
    u = np.column_stack(
        [
            rng.uniform(-1.0, 4.4 * p.thrust_max[0], 500),
            rng.uniform(-2.0, 2.0, (500, 2)),
            rng.uniform(-0.05, 0.05, 500),
        ]
    )
    wrench = u * np.array([1.0, 0.23, 0.23, 1.0])
    batched = mixer.mix(wrench)
    saturated = 0
    for i in range(len(u)):
        f_old, sat_old = old.mix_one(u[i])
        np.testing.assert_allclose(mixer.mix(wrench[i]).thrusts[0], f_old, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batched.thrusts[i], f_old, rtol=0, atol=1e-12)
        assert batched.saturated[i] == sat_old
        saturated += sat_old
    assert 0.2 < saturated / len(u) < 1.0  # both branches exercised


def test_equal_rotors_give_zero_torque_and_the_printed_row_would_not(mixer, reference):
    p = reference[1]
    np.testing.assert_allclose(p.hover_thrust, p.mass * p.gravity / 4, rtol=1e-15)
    u = mixer.inputs(p.hover_thrust)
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
    thrusts = p.hover_thrust.copy()
    for r in rotors_up:
        thrusts[r - 1] += 0.2
    u = mixer.inputs(thrusts)
    assert u[axis] > 0
    alpha = _angular_acceleration(reference, thrusts)
    assert alpha[axis - 1] > 0
    # MuJoCo's angular acceleration at rest is B's torque over inertia, every axis.
    np.testing.assert_allclose(alpha, u[1:] / p.inertia, rtol=1e-10, atol=1e-12)


def test_inverse_round_trip(mixer, reference):
    rng = np.random.default_rng(1)
    p = reference[1]
    f = rng.uniform(p.thrust_min, p.thrust_max, size=(500, 4))
    np.testing.assert_allclose(mixer.thrusts(mixer.inputs(f)), f, atol=1e-12)


def test_feasible_request_is_not_saturated(mixer, reference):
    p = reference[1]
    u = np.array([[p.mass * p.gravity, 0.023, -0.023, 0.005]])
    out = mixer.mix(u)
    assert not out.saturated[0]
    np.testing.assert_allclose(mixer.inputs(out.thrusts), u, atol=1e-12)


def test_saturation_keeps_total_thrust_then_tilt_direction(mixer, reference):
    p = reference[1]
    u = np.array([[p.mass * p.gravity, 1.4, 0.7, 0.05]])  # far beyond what rotors give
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
    out = mixer.mix(np.array([[10 * p.thrust_max[0], 0, 0, 0], [-1.0, 0, 0, 0]]))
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
            rng.uniform(-1.0, 4.4 * p.thrust_max[0], 2000),
            rng.uniform(-0.46, 0.46, (2000, 2)),
            rng.uniform(-0.05, 0.05, 2000),
        ]
    )
    batched = mixer.mix(u)
    assert 0.2 < batched.saturated.mean() < 1.0  # both branches of the fit are exercised
    for i in range(len(u)):
        one = mixer.mix(u[i])
        np.testing.assert_allclose(one.thrusts[0], batched.thrusts[i], rtol=0, atol=1e-12)
        assert one.saturated[0] == batched.saturated[i]
