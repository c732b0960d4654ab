"""The adaptive PID's math: rewards and losses by hand, Eq. 25, gradient flow, batching,
and the shared optimiser across processes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from mjpid.control import CascadePID
from mjpid.eval.rollout import run_episode
from mjpid.learning import objectives as obj
from mjpid.learning.a3c import push_gradients
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import AgentConfig
from mjpid.learning.nets import DTYPE, AgentNets
from mjpid.learning.optim import make_optimizer
from mjpid.learning.shared_adam import SharedAdam
from mjpid.tasks import load


def t(value):
    """A (4, 1) tensor: the same number on every axis, one transition."""
    return torch.full((4, 1), float(value), dtype=DTYPE)


def first(x):
    """The common value of a tensor whose elements must all be equal."""
    flat = x.flatten()
    assert torch.all(flat == flat[0])
    return flat[0].item()


@pytest.fixture()
def scales():
    # dt = 0.01 s, command scale 30 on every axis: prediction unit D = 0.003.
    config = AgentConfig(command_scale=(30.0,) * 4, state_scale=(0.3,) * 4, rate_scale=(2.0,) * 4)
    return obj.Scales.from_config(config, dt=0.01)


def test_paper_reward_by_hand(scales):
    # pred = (0.1012 - 0.1015) / 0.003 = -0.1; rate = (0.1012 - 0.1 - 0.01 * 0.14) / 0.003 = -1/15;
    # effort = 3 / 30 = 0.1.  R = -(0.01) - 0.1 (1/225) - 0.01 (0.01)
    r = obj.paper_reward(t(0.1012), t(0.1), t(0.1015), t(0.14), t(3.0), scales, (1.0, 0.1, 0.01))
    assert first(r) == pytest.approx(-0.01 - 0.1 / 225 - 0.0001, rel=1e-9)


def test_tracking_reward_by_hand(scales):
    # e_p = 0.03 rad / 0.3 = 0.1, e_d = -0.4 / 2 = -0.2, u = 3 / 30 = 0.1
    errors_next = torch.tensor([0.03, 0.5, -0.4], dtype=DTYPE).expand(4, 1, 3)
    r = obj.tracking_reward(errors_next, t(3.0), scales, (1.0, 0.1, 0.01))
    assert first(r) == pytest.approx(-(0.01 + 0.1 * 0.04 + 0.01 * 0.01), rel=1e-12)


def test_td_error_by_hand_and_target_carries_no_gradient():
    v = t(0.2).requires_grad_()
    v_next = t(0.3).requires_grad_()
    delta = obj.td_error(t(-0.5), v, v_next, t(1.0), 0.9)
    assert first(delta) == pytest.approx(-0.5 + 0.9 * 0.3 - 0.2)
    delta.sum().backward()
    assert first(v.grad) == -1.0 and v_next.grad is None
    assert first(obj.td_error(t(-0.5), t(0.2), t(0.3), t(0.0), 0.9)) == pytest.approx(-0.7)


def test_actor_and_critic_losses_by_hand(scales):
    d = 0.003
    s_next = t(0.1)
    s_model = t(0.1 + 0.5 * d).requires_grad_()
    sigma = t(2.0 * d)
    delta = t(-0.43).requires_grad_()
    l_a = obj.actor_loss(s_model, s_next, sigma, delta, scales, (1.0, 0.01, 0.5), zeta=0.1)
    # 0.5^2 (0.1 + 0.43) + 0.01 sqrt(2 pi e) 2: the entropy read as sqrt(2 pi e sigma^2)
    expected = 0.25 * 0.53 + 0.01 * math.sqrt(2 * math.pi * math.e) * 2.0
    assert first(l_a) == pytest.approx(expected, rel=1e-12)
    l_a.sum().backward()
    assert delta.grad is None  # |delta| weighs the error as data
    assert s_model.grad.flatten()[0].item() == pytest.approx(2 * 0.5 / d * 0.53, rel=1e-9)
    assert first(obj.critic_loss(t(-0.43), (1.0, 0.01, 0.5))) == pytest.approx(0.5 * 0.43**2)


def test_sysid_mean_is_a_correction_to_constant_rate(scales):
    mu, sigma = obj.sysid_gaussian(t(1.0), t(0.0), t(0.2), t(0.19), scales, (0.05, 5.0))
    assert first(mu) == pytest.approx(2 * 0.2 - 0.19 + 0.003, rel=1e-12)
    assert first(sigma) == pytest.approx(0.003 * (0.05 + 4.95 * 0.5), rel=1e-12)


def _random_batch(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, scale=1.0):
        return scale * torch.randn(*shape, generator=g, dtype=DTYPE)

    s = r(4, n, scale=0.1)
    return obj.Batch(
        tuner_input=r(4, n, 7),
        errors=r(4, n, 3, scale=0.1),
        u=r(4, n, scale=3.0),
        s=s,
        s_prev=s - r(4, n, scale=0.001),
        s_next=s + r(4, n, scale=0.001),
        rate_next=r(4, n, scale=0.1),
        errors_next=r(4, n, 3, scale=0.1),
        reference_next=s + r(4, n, scale=0.01),
        u_next=r(4, n, scale=3.0),
        bootstrap=torch.ones(1, n, dtype=DTYPE),
        noise=r(4, n),
    )


def _trained_nets(seed=1):
    torch.manual_seed(seed)
    nets = AgentNets((8, 8))
    with torch.no_grad():  # move the tuner's zero output layer so its gradient is generic
        nets.tuner.mlp.out.weight.normal_(0, 0.3)
    return nets


STATIC = torch.tensor(
    [[200.0, 400.0, 25.0], [200.0, 400.0, 25.0], [50.0, 50.0, 12.0], [6.0, 2.0, 4.0]], dtype=DTYPE
)


def test_eq25_self_tuning_gradient_is_errors_times_gain_gradients():
    """du/dtheta = e_p dKp/dtheta + e_i dKi/dtheta + e_d dKd/dtheta, against autograd and a
    finite difference."""
    nets = _trained_nets()
    batch = _random_batch(n=1)
    params = nets.tuner_parameters()
    axis = 1

    def u_of_nets():
        k = obj.dynamic_gains(nets, batch.tuner_input, STATIC, (0.5, 1.5))
        return obj.pid_output(k, batch.errors)[axis, 0], k[axis, 0]

    u, k = u_of_nets()
    du = torch.autograd.grad(u, params, retain_graph=True)
    e = batch.errors[axis, 0]
    eq25 = [torch.zeros_like(p) for p in params]
    for j in range(3):
        dk = torch.autograd.grad(k[j], params, retain_graph=True)
        eq25 = [acc + e[j] * g for acc, g in zip(eq25, dk, strict=True)]
    for a, b in zip(du, eq25, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-15)
    # Finite difference on one weight of the first hidden layer.
    w = nets.tuner.mlp.hidden[0].weight
    h = 1e-6
    with torch.no_grad():
        w[axis, 2, 3] += h
        up = u_of_nets()[0].item()
        w[axis, 2, 3] -= 2 * h
        down = u_of_nets()[0].item()
        w[axis, 2, 3] += h
    fd = (up - down) / (2 * h)
    assert du[0][axis, 2, 3].item() == pytest.approx(fd, rel=1e-6)  # du[0]: that weight


def _grads(nets, loss):
    nets.zero_grad(set_to_none=True)
    loss.backward()
    tuner = sum(p.grad.abs().sum().item() for p in nets.tuner_parameters() if p.grad is not None)
    sysid = sum(p.grad.abs().sum().item() for p in nets.sysid_parameters() if p.grad is not None)
    return tuner, sysid


@pytest.mark.parametrize("objective", ["paper", "tracking"])
def test_gradient_flow_of_each_objective(objective, scales):
    batch = _random_batch()
    config = AgentConfig(objective=objective)

    def grads(part):
        nets = _trained_nets()
        terms = obj.compute_losses(nets, batch, config, scales, STATIC)
        return _grads(nets, getattr(terms, part))

    tuner, sysid = grads("total")
    assert tuner > 0 and sysid > 0
    tuner_from_sysid, _ = grads("sysid_total")
    if objective == "paper":
        # Eq. 23: the tuner descends L_a and L_c through u -> (mu, sigma, v).
        assert tuner_from_sysid > 0
    else:
        # The identification losses take u as data; the tuner's own loss reaches the
        # tuner only, through the identifier held fixed.
        assert tuner_from_sysid == 0.0
        tuner_own, sysid_from_tuner = grads("tuner_total")
        assert tuner_own > 0 and sysid_from_tuner == 0.0


def test_untrained_adaptive_pid_flies_exactly_like_the_static_pid():
    env = load("step", seed=0)
    params = env.physics.params
    static = run_episode(env, CascadePID(params))
    adaptive = run_episode(
        env, AdaptivePID(params, AgentNets((16, 16)), AgentConfig(), record=False)
    )
    np.testing.assert_array_equal(adaptive.trajectory.position, static.trajectory.position)
    np.testing.assert_array_equal(adaptive.trajectory.gains[0], CascadePID(params).static_gains)


def test_transitions_chain_the_recorded_steps():
    config = AgentConfig(rollout_length=3)
    env = load("square", seed=0)
    agent = AdaptivePID(env.physics.params, AgentNets((4,)), config, seed=0)
    ts = env.reset()
    agent.reset()
    s_seen, u_seen, batches = [], [], []
    for _ in range(7):
        out = agent.act(ts.observation)
        s_seen.append(out.measurements.copy())
        u_seen.append(out.commands.copy())
        ts = env.step(out.thrusts)
        if agent.ready():
            batches.append(agent.take_batch())
    s_seen, u_seen = np.array(s_seen), np.array(u_seen)
    assert len(batches) == 2
    for k, batch in enumerate(batches):  # windows t = 0..2 and 3..5
        t0 = 3 * k
        np.testing.assert_array_equal(batch.s.numpy().T, s_seen[t0 : t0 + 3])
        np.testing.assert_array_equal(batch.s_next.numpy().T, s_seen[t0 + 1 : t0 + 4])
        np.testing.assert_array_equal(batch.u.numpy().T, u_seen[t0 : t0 + 3])
        np.testing.assert_array_equal(batch.u_next.numpy().T, u_seen[t0 + 1 : t0 + 4])
        prev = np.vstack([s_seen[:1], s_seen])[t0 : t0 + 3]  # s(-1) = s(0)
        np.testing.assert_array_equal(batch.s_prev.numpy().T, prev)


def test_terminal_transition_is_not_bootstrapped():
    config = AgentConfig(rollout_length=50)
    env = load("hover", seed=0)
    agent = AdaptivePID(env.physics.params, AgentNets((4,)), config, seed=0)
    ts = env.reset()
    agent.reset()
    while not ts.last():
        agent.act(ts.observation)
        ts = env.step(np.zeros(4))  # drop it: crash
    agent.finish_episode(0, ts.observation, terminal=True)
    batch = agent.take_batch(flush=True)
    boot = batch.bootstrap.numpy()[0]
    assert boot[-1] == 0.0 and np.all(boot[:-1] == 1.0)


# ---------------------------------------------------------------------------------------
# Shared optimiser across processes


def _optimiser_worker(index, nets, state, lock, log, updates):
    torch.set_num_threads(1)
    optimizer = make_optimizer(nets, AgentConfig(), SharedAdam).adopt(state)
    local = AgentNets((4,))
    for k in range(updates):
        g = torch.Generator().manual_seed(100 * index + k)
        for p in local.parameters():  # a different, known gradient every update
            p.grad = torch.randn(p.shape, generator=g, dtype=DTYPE)
        push_gradients(nets, local)
        with lock:
            optimizer.step()
            log.put((int(optimizer.steps()[0]), index, k))
        local.zero_grad(set_to_none=True)  # the PyTorch 2 default that breaks _grad aliasing


def test_shared_adam_applies_each_workers_gradient_and_counts_every_step():
    torch.manual_seed(0)
    nets = AgentNets((4,))
    start = {k: v.clone() for k, v in nets.state_dict().items()}
    optimizer = make_optimizer(nets, AgentConfig(), SharedAdam)
    nets.share_memory()
    optimizer.share_memory()
    ctx = mp.get_context("spawn")
    lock, log = ctx.Lock(), ctx.Queue()
    updates = 4
    procs = [
        ctx.Process(
            target=_optimiser_worker, args=(i, nets, optimizer.shared_state(), lock, log, updates)
        )
        for i in range(2)
    ]
    for p in procs:
        p.start()
    order = sorted(log.get(timeout=60) for _ in range(2 * updates))
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    assert [step for step, _, _ in order] == list(range(1, 2 * updates + 1))
    assert optimizer.steps() == [2 * updates] * len(optimizer.steps())
    # Replay the same gradients, in the order the lock granted, on a plain Adam.
    replay = AgentNets((4,))
    replay.load_state_dict(start)
    plain = make_optimizer(replay, AgentConfig())
    for _, index, k in order:
        g = torch.Generator().manual_seed(100 * index + k)
        for p in replay.parameters():
            p.grad = torch.randn(p.shape, generator=g, dtype=DTYPE)
        plain.step()
    for (name, a), b in zip(nets.state_dict().items(), replay.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-15, msg=name)
    assert not torch.equal(nets.state_dict()["tuner.mlp.out.weight"], start["tuner.mlp.out.weight"])


def test_numpy_rollout_forward_equals_the_torch_tuner_and_follows_updates():
    from mjpid.learning.nets import mlp_apply_numpy, numpy_layers

    nets = _trained_nets()
    views = numpy_layers(nets.tuner.mlp.layers())
    x = torch.randn(4, 5, 7, dtype=DTYPE)
    with torch.no_grad():
        expected = nets.tuner(x).numpy()
    np.testing.assert_allclose(
        np.tanh(mlp_apply_numpy(views, x.numpy())), expected, rtol=1e-12, atol=1e-14
    )
    with torch.no_grad():  # an in-place update (as the optimiser makes) shows through the views
        nets.tuner.mlp.out.weight.add_(0.1)
        expected = nets.tuner(x).numpy()
    np.testing.assert_allclose(
        np.tanh(mlp_apply_numpy(views, x.numpy())), expected, rtol=1e-12, atol=1e-14
    )
