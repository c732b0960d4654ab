"""Analytic models against hand solutions, conversions, and batching."""

from __future__ import annotations

import numpy as np
import pytest

from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.rigid_body import RigidBodyModel
from mjpid.sim.state import (
    QuadState,
    attitude_error,
    body_rates_from_euler_rates,
    euler_rate_matrix,
    euler_rates_from_body_rates,
    euler_to_quat,
    quat_to_euler,
    quat_to_matrix,
)


def test_euler_quaternion_round_trip_and_matrix():
    rng = np.random.default_rng(0)
    euler = rng.uniform([-1.5, -1.4, -3.1], [1.5, 1.4, 3.1], size=(200, 3))
    np.testing.assert_allclose(quat_to_euler(euler_to_quat(euler)), euler, atol=1e-12)
    phi, theta, psi = 0.3, -0.2, 1.1
    rx = np.array([[1, 0, 0], [0, np.cos(phi), -np.sin(phi)], [0, np.sin(phi), np.cos(phi)]])
    ry = np.array(
        [[np.cos(theta), 0, np.sin(theta)], [0, 1, 0], [-np.sin(theta), 0, np.cos(theta)]]
    )
    rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1]])
    np.testing.assert_allclose(
        quat_to_matrix(euler_to_quat([phi, theta, psi])), rz @ ry @ rx, atol=1e-14
    )


def test_euler_rates_and_body_rates_are_inverse():
    rng = np.random.default_rng(1)
    euler = rng.uniform(-1.0, 1.0, size=(100, 3))
    omega = rng.normal(size=(100, 3))
    back = body_rates_from_euler_rates(euler, euler_rates_from_body_rates(euler, omega))
    np.testing.assert_allclose(back, omega, atol=1e-12)


def test_attitude_error_keeps_precision_near_zero():
    q = euler_to_quat([0.1, 0.2, 0.3])
    tiny = euler_to_quat([0.1 + 1e-12, 0.2, 0.3])
    assert attitude_error(q, tiny) == pytest.approx(1e-12, rel=1e-3)
    assert attitude_error(q, -q) == pytest.approx(0.0, abs=1e-15)  # q and -q: same attitude


@pytest.mark.parametrize("model_cls", [Eq1Model, RigidBodyModel], ids=["eq1", "rigid_body"])
def test_hover_is_an_equilibrium(reference, model_cls):
    p = reference[1]
    model = model_cls(p)
    x = model.from_state(QuadState.hover(3, height=2.0))
    x = model.step(x, np.full((3, 4), p.hover_thrust), 1000)
    s = model.to_state(x)
    np.testing.assert_allclose(s.position, [[0, 0, 2.0]] * 3, atol=1e-12)
    np.testing.assert_allclose(s.euler, 0.0, atol=1e-14)


@pytest.mark.parametrize("model_cls", [Eq1Model, RigidBodyModel], ids=["eq1", "rigid_body"])
def test_free_fall_and_constant_roll_torque_by_hand(reference, model_cls):
    p = reference[1]
    model = model_cls(p)
    x = model.from_state(QuadState.hover(1, height=5.0))
    t = 0.5
    s = model.to_state(model.step(x, np.zeros((1, 4)), round(t / p.timestep)))
    assert s.position[0, 2] == pytest.approx(5.0 - 0.5 * p.gravity * t**2, abs=1e-12)
    # Rotor 4 (left) at df, rotor 2 (right) off, rotors 1 and 3 at df / 2 so the yaw
    # reactions cancel: a pure roll torque tau_x = l df.
    df = 0.01
    f = np.array([[df / 2, 0.0, df / 2, df]])
    s = model.to_state(model.step(x, f, round(t / p.timestep)))
    phi = 0.5 * p.arm_length * df / p.inertia[0] * t**2
    assert s.euler[0, 0] == pytest.approx(phi, rel=1e-9)


def test_eq1_altitude_uses_the_roll_angle(reference):
    """z'' = u1/m cos(phi) cos(theta) - g: a public copy had np.cos([0]) for cos(phi)."""
    p = reference[1]
    model = Eq1Model(p)
    state = QuadState.from_euler([0, 0, 1], [0, 0, 0], [0.3, 0.0, 0.0], [0, 0, 0])
    x = model.from_state(state)
    u = np.array([[p.mass * p.gravity, 0.0, 0.0, 0.0]])
    zdd = model.derivative(x, u)[0, 5]
    assert zdd == pytest.approx(p.gravity * (np.cos(0.3) - 1.0), rel=1e-12)


def test_rigid_body_torque_free_spin_about_a_principal_axis(reference):
    p = reference[1]
    model = RigidBodyModel(p)
    rate = 3.0
    state = QuadState(
        np.zeros((1, 3)), np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), np.array([[0, 0, rate]])
    )
    # equal thrusts balance neither gravity nor yaw: use free fall with all rotors off
    s = model.to_state(model.step(model.from_state(state), np.zeros((1, 4)), 1000))
    np.testing.assert_allclose(s.body_rates, [[0, 0, rate]], atol=1e-12)
    assert s.euler[0, 2] == pytest.approx(rate * 1.0, abs=1e-9)


def test_rigid_body_gyroscopic_term_by_hand(reference):
    p = reference[1]
    model = RigidBodyModel(p)
    omega = np.array([[1.0, 2.0, 3.0]])
    x = model.from_state(
        QuadState(np.zeros((1, 3)), np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), omega)
    )
    jx, jy, jz = p.inertia
    expected = [-(jz - jy) * 2 * 3 / jx, -(jx - jz) * 3 * 1 / jy, -(jy - jx) * 1 * 2 / jz]
    np.testing.assert_allclose(model.derivative(x, np.zeros((1, 4)))[0, 10:], expected, rtol=1e-12)


@pytest.mark.parametrize("model_cls", [Eq1Model, RigidBodyModel], ids=["eq1", "rigid_body"])
def test_batch_equals_one_by_one(reference, model_cls):
    p = reference[1]
    model = model_cls(p)
    rng = np.random.default_rng(2)
    n = 5
    state = QuadState.from_euler(
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 3)),
        rng.uniform(-0.3, 0.3, (n, 3)),
        rng.normal(size=(n, 3)),
    )
    f = rng.uniform(0.5, 3.0, size=(n, 4))
    batch = model.step(model.from_state(state), f, 50)
    for i in range(n):
        one = QuadState(
            state.position[i : i + 1],
            state.velocity[i : i + 1],
            state.quaternion[i : i + 1],
            state.body_rates[i : i + 1],
        )
        np.testing.assert_allclose(
            model.step(model.from_state(one), f[i : i + 1], 50),
            batch[i : i + 1],
            rtol=1e-13,
            atol=1e-15,
        )


def test_single_vehicle_fast_paths_equal_the_batched_formulas():
    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    euler = quat_to_euler(q)
    omega = rng.normal(size=(50, 3))
    rates = euler_rates_from_body_rates(euler, omega)
    w = np.einsum("nij,nj->ni", euler_rate_matrix(euler), omega)
    np.testing.assert_allclose(rates, w, rtol=1e-12, atol=1e-12)
    for i in range(50):
        np.testing.assert_allclose(quat_to_euler(q[i]), euler[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            euler_rates_from_body_rates(euler[i], omega[i]), rates[i], rtol=1e-13, atol=1e-13
        )
