"""The x/y outer-loop agents (AgentConfig.outer_agents, issue 12): six SISO agents, the
outer loop's gains applied and changed bumplessly, checkpoints, old configs unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from mjpid.apps.controllers import BAND_PID_CONFIG
from mjpid.control import CascadeDesign, CascadePID
from mjpid.errors import ConfigError, TrainingError
from mjpid.eval.rollout import run_episode
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig, TrainConfig
from mjpid.learning.episodes import EpisodeStats
from mjpid.learning.nets import AgentNets
from mjpid.learning.optim import make_optimizer
from mjpid.tasks import load

SIX = AgentConfig(outer_agents=True)


def _square(**kwargs):
    """The square from a start 0.3 m off the first waypoint: x/y errors from step 0."""
    return load("square", seed=0, random_init=True, init_position_noise=0.3, **kwargs)


def _fly(env, controller, steps):
    """Observations and outputs of `steps` control steps from a reset."""
    ts = env.reset()
    controller.reset()
    seen = []
    for _ in range(steps):
        out = controller.act(ts.observation)
        seen.append((ts.observation, out))
        ts = env.step(out.thrusts)
    return seen


@pytest.mark.parametrize("band", [False, True])
def test_static_xy_gains_given_each_step_reproduce_the_static_cascade(band):
    design = CascadeDesign.load(BAND_PID_CONFIG) if band else None
    env = _square(time_limit=8.0)
    params = env.physics.params

    class Given(CascadePID):  # passes the x/y gains explicitly every step
        def axis_errors(self, obs, xy_gains=None, xy_feedforward=None):
            return super().axis_errors(obs, self.static_xy_gains.copy(), np.zeros(2))

    static = run_episode(env, CascadePID(params, design))
    given = run_episode(_square(time_limit=8.0), Given(params, design))  # the same start
    np.testing.assert_array_equal(given.trajectory.position, static.trajectory.position)
    xy = CascadePID(params, design).design.xy.gains()
    np.testing.assert_array_equal(CascadePID(params, design).static_xy_gains, [xy, xy])


def test_untrained_six_agents_fly_exactly_like_the_static_pid():
    env = _square(time_limit=8.0)
    params = env.physics.params
    static = run_episode(env, CascadePID(params))
    nets = AgentNets.for_config(SIX)
    assert nets.tuner.mlp.out.weight.shape[0] == 6
    adaptive = AdaptivePID(params, nets, SIX, record=False)
    flown = run_episode(_square(time_limit=8.0), adaptive)  # the same start
    np.testing.assert_array_equal(flown.trajectory.position, static.trajectory.position)
    np.testing.assert_array_equal(adaptive.last_outer_gains, CascadePID(params).static_xy_gains)


def test_outer_loop_output_is_the_given_gains_times_its_errors_by_hand():
    env = load("square", seed=0)
    params = env.physics.params
    pid = CascadePID(params)
    obs = env.reset().observation
    gains = np.array([[13.0, 2.0, 7.0], [4.0, 0.5, 3.0]])
    ff = np.array([0.3, -0.2])
    refs, _, _ = pid.axis_errors(obs, gains, ff)
    errors, acc = pid.last_outer
    # First step of the 2-DOF form: LP(r) starts one rate step (v_r dt) behind the
    # measured y and takes the rate step back, then moves by its gain a toward r:
    # LP = y + a (r - y), e_w = b r + (1 - b) LP - y; e_i = 0; e_d = r' - v.
    pos, vel = obs["position"], obs["velocity"]
    ref_vel = obs["reference_velocity"]
    np.testing.assert_array_equal(errors[:, 1], [0.0, 0.0])
    np.testing.assert_array_equal(errors[:, 2], ref_vel[:2] - vel[:2])
    b = pid.design.xy.setpoint_weight()
    lp_gain = 1.0 - math.exp(-pid.dt / pid.design.xy.prefilter_time())
    for i in (0, 1):
        lp = pos[i] + lp_gain * (obs["reference_position"][i] - pos[i])
        e_w = b * obs["reference_position"][i] + (1 - b) * lp - pos[i]
        assert errors[i, 0] == pytest.approx(e_w, rel=1e-12, abs=1e-15)
        assert acc[i] == pytest.approx(gains[i] @ errors[i] + ff[i], rel=1e-12)
    # the tilt setpoints follow that acceleration (yaw frame, tilt limit)
    psi = obs["euler"][2]
    a_fwd = math.cos(psi) * acc[0] + math.sin(psi) * acc[1]
    limit = pid.design.max_tilt
    theta_d = min(max(math.atan2(a_fwd, params.gravity), -limit), limit)
    assert refs[1] == pytest.approx(theta_d, rel=1e-12)


def test_xy_ki_change_is_bumpless():
    env = _square()
    pid = CascadePID(env.physics.params)
    ts = env.reset()
    static = pid.static_xy_gains
    for _ in range(30):  # build up some integral
        out = pid.act(ts.observation)
        ts = env.step(out.thrusts)
    held = list(pid._xy_integral)
    assert min(abs(v) for v in held) > 1e-3
    changed = static.copy()
    changed[0, 1] *= 2.0
    changed[1, 1] *= 0.25
    pid.axis_errors(ts.observation, changed)
    e_i = pid.last_outer[0][:, 1]
    # Ki e_i continuous: the new Ki times the rescaled integral is the old product
    np.testing.assert_allclose(changed[:, 1] * e_i, static[:, 1] * np.array(held), rtol=1e-14)


def test_agent_gain_changes_reach_the_outer_loop():
    env = _square()
    params = env.physics.params
    nets = AgentNets.for_config(SIX)
    with torch.no_grad():  # constant tuner outputs: x Kp, Ki, Kd pushed one way, y another
        nets.tuner.mlp.out.bias[4] = torch.tensor([[0.4, -0.3, 0.2]], dtype=torch.float64)
        nets.tuner.mlp.out.bias[5] = torch.tensor([[-0.5, 0.1, 0.6]], dtype=torch.float64)
    agent = AdaptivePID(params, nets, SIX, record=False)
    static = CascadePID(params).static_xy_gains
    bias = np.array([[0.4, -0.3, 0.2], [-0.5, 0.1, 0.6]])
    expected = static * (1.0 + 0.5 * np.tanh(bias))  # the default bounds, by hand
    seen = _fly(env, agent, 5)
    np.testing.assert_allclose(agent.last_outer_gains, expected, rtol=1e-15)
    errors, acc = (v[0] for v in agent.pid.last_outer)  # environment 0 of 1
    np.testing.assert_allclose(acc, (expected * errors).sum(axis=1), rtol=1e-13)
    # the inner four stay static (their bias is zero) and the vehicle flies differently
    np.testing.assert_array_equal(seen[-1][1].gains, CascadePID(params).static_gains)
    static_run = _fly(_square(), CascadePID(params), 5)
    assert not np.allclose(seen[-1][1].references[:2], static_run[-1][1].references[:2])


def test_six_axis_batches_and_losses_reach_the_xy_nets():
    env = _square()
    for objective in ("paper", "tracking", "return"):
        config = AgentConfig(outer_agents=True, objective=objective, rollout_length=10)
        torch.manual_seed(0)
        nets = AgentNets.for_config(config)
        agent = AdaptivePID(env.physics.params, nets, config, seed=0)
        _fly(env, agent, 11)
        batch = agent.take_batch()
        assert batch.u.shape == (6, 10) and batch.tuner_input.shape == (6, 10, 7)
        # x/y records: s the position, u the outer loop's acceleration command
        terms = agent.losses(batch)
        assert terms.reward.shape == (6,) and terms.gains.shape == (6, 3)
        nets.zero_grad()
        terms.total.backward()
        if objective != "paper":  # paper: the tuner learns through u only in theory
            grad = nets.tuner.mlp.out.weight.grad
            assert grad[4:].abs().sum() > 0, objective
        assert nets.actor.mlp.out.weight.grad[4:].abs().sum() > 0


def test_records_of_the_xy_axes_are_the_outer_loop():
    env = load("square", seed=0)
    config = AgentConfig(outer_agents=True, rollout_length=3)
    agent = AdaptivePID(env.physics.params, AgentNets.for_config(config), config, seed=0)
    ts = env.reset()
    agent.reset()
    pos, acc = [], []
    for _ in range(4):
        out = agent.act(ts.observation)
        pos.append(ts.observation["position"][:2].copy())
        acc.append(agent.pid.last_outer[1][0].copy())
        ts = env.step(out.thrusts)
    batch = agent.take_batch()
    np.testing.assert_array_equal(batch.s.numpy()[4:].T, pos[:3])
    np.testing.assert_array_equal(batch.s_next.numpy()[4:].T, pos[1:4])
    np.testing.assert_array_equal(batch.u.numpy()[4:].T, acc[:3])


def test_nets_of_the_wrong_axis_count_are_refused():
    env = load("hover", seed=0)
    with pytest.raises(TrainingError, match="nets for 4 axes, but the config asks for 6"):
        AdaptivePID(env.physics.params, AgentNets((4,)), SIX)


def test_old_configs_read_as_four_agents_and_bad_scales_are_refused():
    old = TrainConfig.from_dict({"agent": {"objective": "return"}})
    assert old.agent.outer_agents is False and old.agent.n_axes == 4
    assert AgentNets.for_config(old.agent).tuner.mlp.out.weight.shape[0] == 4
    assert SIX.axes == ("roll", "pitch", "yaw", "z", "x", "y")
    assert SIX.axis_scales("command") == (30.0, 30.0, 10.0, 5.0, 5.0, 5.0)
    with pytest.raises(ConfigError, match="outer_scales needs four positive numbers"):
        AgentConfig(outer_agents=True, outer_scales=(1.0, 1.0, 0.0, 5.0))


def test_episode_metrics_name_the_xy_gains():
    env = load("square", seed=0)
    config = AgentConfig(outer_agents=True, rollout_length=5)
    agent = AdaptivePID(env.physics.params, AgentNets.for_config(config), config, seed=0)
    _fly(env, agent, 6)
    stats = EpisodeStats()
    stats.add(agent.losses(agent.take_batch()))
    metrics = stats.as_metrics()
    kp = CascadePID(env.physics.params).static_xy_gains[0, 0]
    assert metrics["gains/x/kp"] == pytest.approx(kp) and "reward/y" in metrics


def test_six_agent_checkpoint_round_trip(tmp_path):
    from mjpid.learning.checkpoint import load_controller
    from mjpid.learning.train import train

    config = TrainConfig(
        algo="a2c",
        workers=1,
        episodes=1,
        episode_seconds=1.0,
        agent={"objective": "return", "outer_agents": True, "rollout_length": 20},
    )
    state = train(config, tmp_path / "run", progress=False)
    env = _square(time_limit=3.0)
    controller = load_controller(tmp_path / "run", env.physics.params, env.control_timestep())
    assert controller.config.outer_agents and controller.axes == 6
    for (name, a), b in zip(
        controller.nets.state_dict().items(), state.nets.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
    again = AdaptivePID(env.physics.params, state.nets, config.agent, record=False)
    np.testing.assert_array_equal(
        run_episode(env, controller).trajectory.position,
        run_episode(_square(time_limit=3.0), again).trajectory.position,
    )


def test_online_six_agents_update_the_xy_tuner():
    env = _square(time_limit=1.0)
    config = AgentConfig(outer_agents=True, objective="return", rollout_length=20)
    torch.manual_seed(0)
    nets = AgentNets.for_config(config)
    before = nets.tuner.mlp.out.bias.detach().clone()
    agent = AdaptivePID(
        env.physics.params, nets, config, optimizer=make_optimizer(nets, config), seed=0
    )
    run_episode(env, agent)
    moved = (nets.tuner.mlp.out.bias.detach() - before).abs().sum(dim=(1, 2))
    assert (moved[4:] > 0).all()


def _best_fixed_module():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "train" / "best_fixed_gains.py"
    spec = importlib.util.spec_from_file_location("best_fixed_gains", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_six_row_gains_files_fly_the_xy_multipliers(tmp_path):
    from mjpid.apps.controllers import make_controller
    from mjpid.control.schedule import GainsFile

    m = [[1.0, 1.0, 1.0]] * 4 + [[1.5, 0.5, 1.2], [0.8, 1.0, 1.3]]
    path = tmp_path / "xy.json"
    GainsFile.from_dict({"format": "mjpid-gains", "multipliers": m}).save(path)
    env = _square(time_limit=3.0)
    params = env.physics.params
    flown = run_episode(env, make_controller(f"gains:{path}", params, env.control_timestep()))

    class ByHand(CascadePID):  # K^s_xy times the file's x/y rows, every step
        def axis_errors(self, obs, xy_gains=None, xy_feedforward=None):
            return super().axis_errors(obs, self.static_xy_gains * np.array(m[4:]))

    hand = run_episode(_square(time_limit=3.0), ByHand(params))
    np.testing.assert_array_equal(flown.trajectory.position, hand.trajectory.position)
    static = run_episode(_square(time_limit=3.0), CascadePID(params))
    assert not np.allclose(flown.trajectory.position, static.trajectory.position)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"multipliers": [[1, 1, 1]] * 5}, "or 6 (then x, y)"),
        (
            {
                "multipliers": [[1, 1, 1]] * 6,
                "schedule": [{"at": 1.0, "multipliers": [[1, 1, 1]] * 4}],
            },
            "as many rows as 'multipliers'",
        ),
        ({"multipliers": [[1, 1, 1]] * 6, "dob": True}, "not with 'dob'"),
    ],
)
def test_bad_six_row_gains_files_are_refused_in_one_line(data, message):
    from mjpid.control.schedule import GainsFile

    with pytest.raises(ConfigError) as info:
        GainsFile.from_dict({"format": "mjpid-gains", **data})
    assert message in str(info.value) and "\n" not in str(info.value)


def test_best_fixed_search_numbers_with_the_xy_rows():
    bfg = _best_fixed_module()
    x = np.array([1.0, 0.9, 1.1, 1.5, 1.4, 1.3, 1.2, 0.7, 0.6])
    m = bfg.multipliers(x)
    assert m.shape == (6, 3)
    np.testing.assert_array_equal(m[4], [1.2, 0.7, 0.6])
    np.testing.assert_array_equal(m[5], [1.2, 0.7, 0.6])
    np.testing.assert_array_equal(m[2], [1.0, 1.0, 1.0])  # yaw stays 1
    np.testing.assert_array_equal(bfg.numbers(m, xy=True), x)
    four = bfg.multipliers(x[:6])
    assert four.shape == (4, 3)
    np.testing.assert_array_equal(bfg.numbers(four, xy=True), [*x[:6], 1.0, 1.0, 1.0])


def test_six_agents_fly_in_the_matrix_with_inner_gain_traces(tmp_path):
    from mjpid.apps.matrix import _static_gains

    env = _square(time_limit=1.0)
    params = env.physics.params
    agent = AdaptivePID(params, AgentNets.for_config(SIX), SIX, record=False)
    # the traces divide the inner four's gains by these: (4, 3), the static design's
    np.testing.assert_array_equal(_static_gains(agent, params), CascadePID(params).static_gains)
    episode = run_episode(env, agent)
    assert episode.trajectory.gains.shape[1:] == (4, 3)


def test_train_flags_outer_agents_and_horizon_reach_the_config(tmp_path, monkeypatch):
    from mjpid import cli

    seen = {}

    def fake_train(config, out, **kwargs):
        seen["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr("mjpid.learning.train.train", fake_train)
    with pytest.raises(SystemExit):
        cli.main(["train", "--outer-agents", "--objective", "horizon", "--out", str(tmp_path)])
    agent = seen["config"].agent
    assert agent.outer_agents is True and agent.objective == "horizon" and agent.n_axes == 6
    with pytest.raises(SystemExit):
        cli.main(["train", "--out", str(tmp_path / "b")])
    assert seen["config"].agent.outer_agents is False  # default: four agents


def test_best_fixed_search_refuses_only_xy_without_xy(tmp_path, capsys):
    bfg = _best_fixed_module()
    status = bfg.main(["--only", "xy", "--out", str(tmp_path / "g.json")])
    err = capsys.readouterr().err
    assert status == 2 and "--only xy needs --xy" in err and len(err.strip().splitlines()) == 1
