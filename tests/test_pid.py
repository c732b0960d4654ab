"""The static cascaded PID: design by hand, loop mechanics, and flight on every backend."""

from __future__ import annotations

import numpy as np
import pytest

from mjpid.control import CascadeDesign, CascadePID, LoopDesign
from mjpid.metrics import episode_metrics, run_episode
from mjpid.physics import BACKENDS
from mjpid.tasks import load


def test_pole_placement_puts_the_poles_where_designed():
    d = LoopDesign(bandwidth=4.0, damping=0.7, integral_ratio=0.3)
    kp, ki, kd = d.gains()
    # Hand expansion of (s + 1.2)(s^2 + 5.6 s + 16) = s^3 + 6.8 s^2 + 22.72 s + 19.2
    assert (kd, kp, ki) == pytest.approx((6.8, 22.72, 19.2))
    poles = np.sort_complex(d.closed_loop_poles())
    expected = np.sort_complex(
        np.array([-1.2, -2.8 + 4 * np.sqrt(1 - 0.49) * 1j, -2.8 - 4 * np.sqrt(1 - 0.49) * 1j])
    )
    np.testing.assert_allclose(poles, expected, atol=1e-9)


def test_committed_design_loads_and_records_its_source():
    design = CascadeDesign.load()
    assert "tune_static_pid.py" in design.source
    assert design.axis_gains().shape == (4, 3)
    assert np.all(design.axis_gains() > 0)


def _obs(**over):
    obs = {
        "position": np.array([0.0, 0.0, 1.0]),
        "velocity": np.zeros(3),
        "euler": np.zeros(3),
        "euler_rates": np.zeros(3),
        "reference_position": np.array([0.0, 0.0, 1.0]),
        "reference_velocity": np.zeros(3),
        "reference_yaw": np.array([0.0]),
    }
    obs.update({k: np.asarray(v, float) for k, v in over.items()})
    return obs


@pytest.fixture()
def pid(reference):
    return CascadePID(reference[1], dt=0.01)


def test_at_the_setpoint_it_commands_hover(pid, reference):
    p = reference[1]
    out = pid.act(_obs())
    np.testing.assert_allclose(out.thrusts, p.hover_thrust, rtol=1e-12)
    assert not out.saturated
    np.testing.assert_allclose(out.errors, 0.0)


def test_position_error_tilts_toward_the_target_with_yaw_compensation(pid):
    # Target 1 m ahead in world x: pitch forward (theta > 0), no roll.
    out = pid.act(_obs(reference_position=[1.0, 0.0, 1.0]))
    assert out.references[1] > 0 and abs(out.references[0]) < 1e-12
    # Same world target with the vehicle yawed +90 deg: world x is now body -y: roll right (phi > 0).
    pid.reset()
    out = pid.act(_obs(reference_position=[1.0, 0.0, 1.0], euler=[0, 0, np.pi / 2]))
    assert out.references[0] > 0 and abs(out.references[1]) < 1e-9


def test_tilt_setpoint_is_limited(pid):
    out = pid.act(_obs(reference_position=[100.0, -100.0, 1.0]))
    limit = np.radians(pid.design.max_tilt_deg)
    assert abs(out.references[0]) <= limit + 1e-12 and abs(out.references[1]) <= limit + 1e-12
    assert max(abs(out.references[0]), abs(out.references[1])) == pytest.approx(limit)


def test_altitude_thrust_compensates_gravity_and_tilt(pid, reference):
    p = reference[1]
    tilt = np.radians(20)
    out = pid.act(_obs(euler=[tilt, 0.0, 0.0]))
    assert out.inputs[0] == pytest.approx(p.mass * p.gravity / np.cos(tilt))


def test_yaw_error_wraps_around_pi(pid):
    out = pid.act(_obs(euler=[0, 0, -np.pi + 0.01], reference_yaw=[np.pi - 0.01]))
    assert out.errors[2, 0] == pytest.approx(-0.02)


def test_derivative_is_on_measurement_so_a_step_does_not_kick(pid):
    out = pid.act(_obs(reference_position=[0.0, 0.0, 2.0]))
    assert out.errors[3, 2] == 0.0  # e_d = z_ref' - z' = 0 despite the 1 m jump
    out = pid.act(_obs(velocity=[0, 0, 0.5]))
    assert out.errors[3, 2] == -0.5


def test_integral_is_clamped_separated_and_frozen_while_saturated(pid):
    z_loop = pid.design.z
    # Inside the band it integrates, up to the clamp.
    for _ in range(5000):
        out = pid.act(_obs(position=[0.0, 0.0, 1.0 - 0.5 * z_loop.integral_band]))
    assert out.errors[3, 1] == pytest.approx(z_loop.integral_limit)
    # Outside the band it does not.
    pid.reset()
    out = pid.act(_obs(position=[0.0, 0.0, 1.0 - 2 * z_loop.integral_band]))
    assert out.errors[3, 1] == 0.0
    # After a saturated step the integral holds still.
    pid.reset()
    out = pid.act(_obs(reference_position=[0.0, 0.0, 1.0], euler=[0.0, 0.0, 3.0]))  # big yaw error
    pid._saturated = True
    held = pid.act(_obs(position=[0.0, 0.0, 1.0 - 0.5 * z_loop.integral_band])).errors[:, 1]
    np.testing.assert_array_equal(held, out.errors[:, 1])


def test_hover_recovers_from_a_random_initial_state():
    env = load("hover", seed=5, random_init=True, time_limit=8.0)
    ep = run_episode(env, CascadePID(env.physics.params))
    assert ep.termination == "time_limit"
    assert np.linalg.norm(ep.trajectory.position[-1] - [0, 0, 1]) < 0.01
    assert np.all(np.abs(ep.trajectory.euler[-1]) < 1e-3)


# Measured (mjpid eval --task square --backend B): RMSE x / y / z / xyz, m. The three
# models agree closely in closed loop, so one set of figures serves all backends.
SQUARE_RMSE = {"x": 0.3162, "y": 0.2739, "z": 0.0345, "xyz": 0.4197}


@pytest.fixture(scope="module")
def square_flights():
    out = {}
    for backend in BACKENDS:
        env = load("square", backend=backend, seed=0)
        episode = run_episode(env, CascadePID(env.physics.params, dt=env.control_timestep()))
        out[backend] = episode_metrics(episode, env.task.reference, env.physics.params.hover_thrust)
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_static_pid_flies_the_square_on_every_backend(square_flights, backend):
    m = square_flights[backend]
    assert not m["crashed"] and m["termination"] == "time_limit"
    assert m["seconds"] == pytest.approx(100.0)
    for axis, value in SQUARE_RMSE.items():
        assert m["rmse_m"][axis] == pytest.approx(value, rel=0.005), axis
    assert m["step_response"]["max_overshoot_pct"] < 3.0  # measured 2.3%
    assert m["step_response"]["unsettled"] == 0
    assert m["saturation_frac"] < 0.01  # measured 0
