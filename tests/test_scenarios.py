"""Robustness scenarios: effects against hand physics, MuJoCo against the rigid body under
every scenario it models, the Dryden filter against its analytic variance, sensors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mjpid.control import CascadePID
from mjpid.errors import ConfigError
from mjpid.eval.rollout import run_episode
from mjpid.sim.physics import BACKENDS, make_physics
from mjpid.sim.state import QuadState
from mjpid.tasks import load
from mjpid.tasks import scenarios as sc
from mjpid.tasks.scenarios.dryden import _safe_cholesky


def _hover_physics(backend, effects, *, z=1.0, seed=0):
    physics = make_physics(backend)
    physics.reset()
    physics.set_vehicle_state(
        QuadState.from_euler([0.0, 0.0, z], np.zeros(3), np.zeros(3), np.zeros(3))
    )
    scenario = sc.Scenario("test", tuple(effects))
    physics.set_plant(sc.PlantRuntime(scenario, physics.params, np.random.default_rng(seed)))
    physics.set_control(np.full(4, physics.params.hover_thrust))
    return physics


@pytest.mark.parametrize("backend", BACKENDS)
def test_mid_flight_payload_under_hover_thrust_gives_the_analytic_acceleration(backend):
    physics = _hover_physics(backend, [sc.Payload(0.6, at=0.5)])
    p = physics.params
    physics.step(500)  # 0.5 s of exact hover
    np.testing.assert_allclose(physics.vehicle_velocity(), 0.0, atol=1e-12)
    z_before = physics.height()
    physics.step(100)
    # m g thrust on 1.6 m: a = (1 - 1.6) g / 1.6, constant, from rest.
    a = (p.mass * p.gravity - 1.6 * p.mass * p.gravity) / (1.6 * p.mass)
    assert a == pytest.approx(-3.67875)
    assert physics.vehicle_velocity()[2] == pytest.approx(a * 0.1, rel=1e-9)
    assert physics.height() - z_before == pytest.approx(0.5 * a * 0.1**2, rel=1e-9)
    assert physics.params.mass == 0.65  # what a controller is told stays nominal


def test_mujoco_payload_change_keeps_the_state_and_updates_derived_constants():
    physics = _hover_physics("mujoco", [sc.Payload(0.6, at=0.05)])
    physics.set_vehicle_state(
        QuadState.from_euler([0.3, -0.2, 1.0], [0.1, 0.2, -0.1], [0.05, -0.02, 0.3], [0.1, 0, 0.2])
    )
    physics.step(50)
    before = physics.vehicle_state()
    physics.step(1)  # the payload is picked up here, then one 1 ms step
    after = physics.vehicle_state()
    assert np.linalg.norm(after.position - before.position) < 1e-3
    model = physics.model.ptr
    body = physics.layout.body_id
    assert model.body_mass[body] == pytest.approx(1.6 * 0.65)
    assert model.body_subtreemass[body] == pytest.approx(1.6 * 0.65)
    np.testing.assert_allclose(model.dof_M0[:3], 1.6 * 0.65)  # translational dofs
    np.testing.assert_allclose(model.body_inertia[body], 1.6 * np.array([7.5e-3, 7.5e-3, 1.3e-2]))


@pytest.mark.parametrize("backend", BACKENDS)
def test_inertia_scale_halves_the_angular_acceleration(backend):
    physics = _hover_physics(backend, [sc.InertiaScale(2.0)])
    p = physics.params
    df = 0.1
    physics.set_control(p.hover_thrust + np.array([0.0, -df, 0.0, df]))  # roll torque 2 l df
    physics.step(1)
    expected = 2 * p.arm_length * df / (2.0 * p.inertia[0])
    assert physics.body_rates()[0] / 0.001 == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_rotor_fault_motor_lag_and_sag_scale_the_thrust(backend):
    p = make_physics(backend).params
    # Rotor 1 at 60 %: total thrust (3.4/4) m g, pitch torque l (f3 - 0.6 f1) > 0.
    physics = _hover_physics(backend, [sc.RotorFault((1,), 0.6)])
    physics.step(1)
    assert physics.vehicle_velocity()[2] / 0.001 == pytest.approx(-0.1 * p.gravity, rel=1e-6)
    assert physics.body_rates()[1] / 0.001 == pytest.approx(
        p.arm_length * 0.4 * p.hover_thrust / p.inertia[1], rel=1e-6
    )
    # Battery sag: factor 1 - rate t; at 50 % / s the thrust halves after 1 s.
    physics = _hover_physics(backend, [sc.BatterySag(rate=0.5, floor=0.1)])
    physics.step(1000)
    v0 = physics.vehicle_velocity()[2]
    physics.step(1)
    assert (physics.vehicle_velocity()[2] - v0) / 0.001 == pytest.approx(-0.5 * p.gravity, rel=1e-6)
    # Motor lag: a step in the command reaches 1 - e^{-t/tau} of it.
    tau = 0.05
    physics = _hover_physics(backend, [sc.MotorLag(tau)])
    physics.step(1)
    physics.set_control(np.full(4, 2 * p.hover_thrust))
    physics.step(50)
    v0 = physics.vehicle_velocity()[2]
    physics.step(1)
    # During step k (k = 51 from the change, thrust updated first) f = f0 (2 - e^{-k h / tau}).
    thrust = p.hover_thrust * (2.0 - math.exp(-51 * 0.001 / tau))
    a = (4 * thrust - p.mass * p.gravity) / p.mass
    assert (physics.vehicle_velocity()[2] - v0) / 0.001 == pytest.approx(a, rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_steady_wind_drag_on_a_vehicle_at_rest(backend):
    k = 0.03
    physics = _hover_physics(backend, [sc.Wind(mean=(3.0, -4.0, 0.0), drag_coefficient=k)])
    p = physics.params
    physics.step(1)
    # F = -k |v - w| (v - w) = k |w| w = 0.03 * 5 * (3, -4, 0) N.
    expected = k * 5.0 * np.array([3.0, -4.0, 0.0]) / p.mass
    np.testing.assert_allclose(physics.vehicle_velocity() / 0.001, expected, rtol=1e-6, atol=1e-9)


def test_mass_properties_by_the_parallel_axis_theorem():
    p = make_physics("eq1").params
    j0 = np.asarray(p.inertia)
    point = sc.Payload(1.0, inertia_fraction=0.0, com_offset=(0.1, 0.0, 0.0))
    props = sc.mass_properties(p, [point], 1.0)
    assert props.mass == pytest.approx(1.3)
    np.testing.assert_allclose(props.com, [0.05, 0.0, 0.0])
    # Two masses m at 0.05 m either side of the combined centre: +2 m 0.05^2 about y and z.
    np.testing.assert_allclose(props.inertia, j0 + np.array([0.0, 1, 1]) * 2 * 0.65 * 0.0025)
    np.testing.assert_allclose(props.axes, [1, 0, 0, 0])
    # The rigid body flies the moved centre of mass (B's torques about it) as MuJoCo does.
    runs = []
    for backend in ("mujoco", "rigid_body"):
        physics = make_physics(backend)
        physics.set_mass_properties(props)
        physics.set_control(p.hover_thrust * np.array([1.1, 0.9, 1.0, 1.05]))
        physics.step(300)
        runs.append(physics.vehicle_state())
    np.testing.assert_allclose(runs[0].position, runs[1].position, rtol=0, atol=1e-10)
    np.testing.assert_allclose(runs[0].body_rates, runs[1].body_rates, rtol=0, atol=1e-9)
    assert np.abs(runs[0].body_rates).max() > 0.1  # the offset mass tips the vehicle


def test_mujoco_flies_a_payload_with_an_offset_centre_of_mass():
    scenario = sc.Scenario("off", (sc.Payload(0.3, com_offset=(0.05, 0.02, -0.03)),))
    env = load("hover", seed=0, scenario=scenario, time_limit=6.0)
    episode = run_episode(env, CascadePID(env.physics.params))
    assert episode.termination == "time_limit"
    body = env.physics.layout.body_id
    np.testing.assert_allclose(
        env.physics.model.ptr.body_ipos[body], np.array([0.05, 0.02, -0.03]) * 0.3 / 1.3
    )


# MuJoCo and the rigid body under every scenario the rigid body models (closed loop).
AGREEMENT = {
    "payload_start": (sc.Payload(0.3),),
    "payload_pickup": (sc.Payload(0.6, at=1.0),),
    "payload_drop": (sc.Payload(0.3, at=1.0, drop=True),),
    "rotor_fault": (sc.RotorFault((1, 3), 0.7, at=1.0),),
    "inertia": (sc.InertiaScale(2.0),),
    "motor_lag": (sc.MotorLag(0.05),),
    "battery_sag": (sc.BatterySag(0.05, 0.8),),
    "wind_dryden": (sc.Wind((3.0, 1.0, 0.0), turbulence="moderate"),),
    "sensor_noise": sc.PRESETS["sensor_noise"].effects,
    "randomized": sc.RandomizedScenario(p=1.0),
}


@pytest.mark.parametrize("name", AGREEMENT)
def test_mujoco_and_rigid_body_agree_under_the_scenario(name):
    effects = AGREEMENT[name]
    scenario = effects if isinstance(effects, sc.Scenario) else sc.Scenario(name, effects)
    runs = {}
    for backend in ("mujoco", "rigid_body"):
        env = load("step", backend=backend, seed=3, scenario=scenario, time_limit=3.0)
        runs[backend] = run_episode(env, CascadePID(env.physics.params)).trajectory
    a, b = runs["mujoco"], runs["rigid_body"]
    assert len(a) == len(b) and len(a) > 100  # (the randomized draw may end early, on both)
    assert np.max(np.abs(a.position - b.position)) <= 1e-9
    assert np.max(np.abs(a.euler - b.euler)) <= 1e-9
    # and the scenario did something: the nominal flight differs
    nominal = run_episode(
        env := load("step", backend="rigid_body", seed=3, time_limit=3.0),
        CascadePID(env.physics.params),
    ).trajectory
    assert np.max(np.abs(nominal.position - b.position)) > 1e-4


def test_dryden_filters_have_the_spec_variance_and_correlation():
    sigma, length, speed, h = np.array([1.5, 0.8, 0.5]), np.array([20.0, 20.0, 3.0]), 3.0, 0.01
    gust = sc.DrydenGust(sigma, length, speed, h, np.random.default_rng(0))
    # Analytic: intensity pi through H_u = K/(1 + T s): pi K^2 / (2 T) = sigma^2;
    # through K (1 + sqrt3 T s)/(1 + T s)^2: pi K^2 / T = sigma^2.
    for i, (phi, chol, c) in enumerate(gust.filters):
        p = sc.stationary_covariance(phi, chol @ chol.T)
        assert c @ p @ c == pytest.approx(sigma[i] ** 2, rel=1e-6)
    # Monte Carlo: 4000 independent chains from the stationary start, 300 steps.
    rng = np.random.default_rng(1)
    chains = 4000
    for i, (phi, chol, c) in enumerate(gust.filters):
        n = phi.shape[0]
        p = sc.stationary_covariance(phi, chol @ chol.T)
        x = rng.standard_normal((chains, n)) @ _safe_cholesky(p).T
        y0 = x @ c
        for _ in range(300):
            x = x @ phi.T + rng.standard_normal((chains, n)) @ chol.T
        y = x @ c
        assert np.var(y) == pytest.approx(sigma[i] ** 2, rel=0.08)
        if i == 0:  # first-order: correlation e^{-V tau / L} at tau = 3 s
            corr = np.mean(y * y0) / sigma[0] ** 2
            assert corr == pytest.approx(math.exp(-speed * 3.0 / length[0]), abs=0.05)


def test_dryden_intensities_follow_mil_f_8785c_low_altitude():
    sigma, length = sc.Wind(turbulence="moderate", altitude=10 * 0.3048).scales()
    sw = 0.1 * 30 * 0.514444
    assert sigma[2] == pytest.approx(sw)
    assert sigma[0] == sigma[1] == pytest.approx(sw / (0.177 + 0.000823 * 10) ** 0.4)
    assert length[2] == pytest.approx(10 * 0.3048)
    assert length[0] == pytest.approx(10 / (0.177 + 0.000823 * 10) ** 1.2 * 0.3048)


def test_sensor_noise_bias_and_latency_act_on_the_observation_only():
    noisy = sc.Scenario("s", (sc.SensorNoise(position_std=0.02),))
    env = load("hover", seed=0, scenario=noisy, time_limit=5.0)
    ts, errs = env.reset(), []
    while not ts.last():
        errs.append(ts.observation["position"] - ts.observation["true_position"])
        ts = env.step(np.full(4, env.physics.params.hover_thrust))
    assert np.std(errs) == pytest.approx(0.02, rel=0.05)
    late = sc.Scenario("l", (sc.SensorNoise(position_bias=(0.1, 0, 0), latency_steps=3),))
    env = load("step", seed=0, scenario=late, time_limit=2.0)
    ts, seen, true = env.reset(), [], []
    ctrl = CascadePID(env.physics.params)
    while not ts.last():
        seen.append(ts.observation["position"])
        true.append(ts.observation["true_position"])
        ts = env.step(ctrl.act(ts.observation).thrusts)
    seen, true = np.array(seen), np.array(true)
    np.testing.assert_allclose(seen[3:], true[:-3] + np.array([0.1, 0, 0]), atol=1e-15)
    np.testing.assert_allclose(seen[:3], true[[0, 0, 0]] + np.array([0.1, 0, 0]), atol=1e-15)


def test_scenarios_by_name_composition_and_json(tmp_path):
    assert set(sc.EVALUATION_PRESETS) >= {
        "nominal",
        "payload_30",
        "payload_60",
        "payload_60_step",
        "rotor_loss_60",
        "inertia_200",
        "wind_dryden",
        "sensor_noise",
        "motor_lag",
    }
    both = sc.get_scenario("payload_30+wind_dryden")
    assert both.name == "payload_30+wind_dryden" and len(both.effects) == 2
    path = tmp_path / "s.json"
    path.write_text(json.dumps(both.to_dict()))
    assert sc.get_scenario(str(path)) == both
    assert sc.get_scenario("payload_60_step").events == [(30.0, "payload_pickup")]
    for bad, match in [
        ("nope", "unknown scenario 'nope'"),
        (str(tmp_path / "missing.json"), "not found"),
        ("randomized+payload_30", "does not compose"),
    ]:
        with pytest.raises(ConfigError, match=match):
            sc.get_scenario(bad)
    path.write_text('{"effects": [{"type": "gravity_off"}]}')
    with pytest.raises(ConfigError, match="unknown scenario effect type"):
        sc.get_scenario(str(path))
    with pytest.raises(ConfigError, match="rotors must be among"):
        sc.RotorFault((5,), 0.5)


def test_randomized_scenario_is_seeded_and_redrawn_each_episode():
    def drawn(seed, episodes=3):
        env = load("hover", seed=seed, scenario="randomized", time_limit=0.05)
        out = []
        for _ in range(episodes):
            env.reset()
            out.append(env.task.episode_scenario)
        return out

    a, b, c = drawn(1), drawn(1), drawn(2)
    assert a == b and a != c
    assert len({s for s in a}) == 3  # a new draw per episode


def _eval_json(tmp_path, *args):
    from mjpid.cli import main

    path = tmp_path / "e.json"
    assert main(["eval", *args, "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_eval_json_records_the_scenario_and_the_disturbance_metrics(tmp_path):
    r = _eval_json(tmp_path, "--scenario", "payload_60_step", "--seconds", "36")
    assert r["scenario"]["name"] == "payload_60_step"
    assert r["scenario"]["effects"][0] == {
        "type": "payload",
        "mass_fraction": 0.6,
        "at": 30.0,
        "drop": False,
        "inertia_fraction": None,
        "com_offset": [0.0, 0.0, 0.0],
    }
    assert set(r["steady_state_error_m"]) == {"x", "y", "z"}
    assert r["headline_cost_m"] == r["settled_rmse_m"]["xyz"]
    (event,) = r["events"]
    assert event["time_s"] == 30.0 and event["kind"] == "payload_pickup"
    assert 0.05 < event["peak_deviation_m"] < 0.5  # it sags, and recovers
    assert 0.0 < event["recovery_s"] < 6.0
    assert r["terminated"] is False and r["crashed"] is False


@pytest.mark.slow
def test_static_pid_meets_the_robustness_targets(tmp_path):
    # issue 11, "done means", on MuJoCo, the square, seed 0.
    nominal = _eval_json(tmp_path, "--scenario", "nominal")
    assert nominal["rmse_m"]["xyz"] <= 0.425
    assert nominal["step_response"]["max_overshoot_pct"] <= 5.0
    heavy = _eval_json(tmp_path, "--scenario", "payload_30")
    assert abs(heavy["steady_state_error_m"]["z"]) <= 0.01
    for name in ("payload_60", "payload_60_step"):
        r = _eval_json(tmp_path, "--scenario", name)
        assert not r["terminated"], name
    # The band PID fails the same targets (so the test can tell them apart).
    band = _eval_json(tmp_path, "--scenario", "payload_30", "--controller", "pid_band")
    assert band["steady_state_error_m"]["z"] > 0.4
    band60 = _eval_json(tmp_path, "--scenario", "payload_60", "--controller", "pid_band")
    assert band60["crashed"]


# The held-out region of each effect (docs/scenarios.md), written out by hand: training
# draws stay below/above these, every evaluation preset lies beyond them.
HELD_OUT = {
    "payload": lambda e: e.mass_fraction > 0.4,
    "inertia_scale": lambda e: e.factor > 1.5,
    "rotor_fault": lambda e: e.efficiency < 0.75,
    "motor_lag": lambda e: e.time_constant > 0.035,
    "battery_sag": lambda e: e.rate > 0.002,
    "wind": lambda e: math.hypot(*e.mean[:2]) > 2.5 or e.turbulence in ("moderate", "severe"),
    "sensor_noise": lambda e: e.position_std > 0.005 or e.latency_steps > 0,
}


def test_every_evaluation_preset_lies_in_the_held_out_region():
    for name in ("payload_60", "payload_60_step", "rotor_loss_60", "inertia_200"):
        (effect,) = sc.PRESETS[name].effects
        assert HELD_OUT[sc.effect_to_dict(effect)["type"]](effect), name
    for name in ("wind_dryden", "sensor_noise", "motor_lag", "battery_sag"):
        (effect,) = sc.PRESETS[name].effects
        assert HELD_OUT[sc.effect_to_dict(effect)["type"]](effect), name


def test_randomized_training_draws_never_reach_the_held_out_values():
    rng = np.random.default_rng(7)
    seen: dict[str, list] = {k: [] for k in HELD_OUT}
    onsets = []
    for _ in range(4000):
        for effect in sc.RandomizedScenario().realize(rng).effects:
            kind = sc.effect_to_dict(effect)["type"]
            if kind == "initial_state":
                continue
            assert not HELD_OUT[kind](effect), effect
            seen[kind].append(effect)
            if getattr(effect, "at", 0.0) > 0:
                onsets.append(effect.at)
    assert all(len(v) > 1500 for v in seen.values())  # p = 0.5 of 4000 episodes
    # The ranges are used up to their edges, and onsets fall inside a 40 s episode.
    assert max(e.mass_fraction for e in seen["payload"]) > 0.39
    assert min(e.efficiency for e in seen["rotor_fault"]) < 0.76
    assert max(e.factor for e in seen["inertia_scale"]) > 1.49
    assert 5.0 <= min(onsets) < 5.5 and 34.5 < max(onsets) <= 35.0
    assert {e.turbulence for e in seen["wind"]} == {"none", "light"}
