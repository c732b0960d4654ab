"""Rewards and losses of the adaptive PID (paper Eqs. 12-25), as plain tensor functions.

Every tensor is laid out (A, B): A = 4 axes (roll, pitch, yaw, z), or 6 with the x/y
outer-loop agents (then x, y; `AgentConfig.axes`), B = transitions.
A transition t holds what the controller saw and did at control step t and what it
measured at t+1. Indexing is causal: the identification nets see (u(t), s(t), s(t-1))
and predict s(t+1).

Normalisation (scales in `AgentConfig`): states by state_scale, rates by rate_scale, PID
outputs by command_scale; a one-step prediction error is measured in units of
D = dt^2 * command_scale, the change in s a full-scale command makes in one step.

One idea, the losses, for all four objectives (paper, tracking, return, horizon): about
500 lines because each objective's reward and loss sit beside the ones they share.

The identification mean is parameterised as a correction to a constant-rate guess,
mu = 2 s(t) - s(t-1) + D * head, so the net learns the second difference (the part the
command drives) rather than re-deriving s(t) from its inputs.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from mjpid.learning.bounds import gain_multiplier, unit_gain
from mjpid.learning.config import AgentConfig
from mjpid.learning.nets import DTYPE, AgentNets, mlp_apply

ENTROPY_CONST = math.sqrt(2.0 * math.pi * math.e)  # sqrt(2 pi e sigma^2) = this * sigma


@dataclasses.dataclass(frozen=True, eq=False)
class Scales:
    """Per-axis normalisation, each shape=(A, 1) so it broadcasts over transitions."""

    state: torch.Tensor
    rate: torch.Tensor
    integral: torch.Tensor
    command: torch.Tensor
    prediction: torch.Tensor
    """D = dt^2 * command: the prediction-error unit."""
    dt: float
    """Control period, s."""

    @classmethod
    def from_config(cls, config: AgentConfig, dt: float) -> Scales:
        def col(name):
            return torch.tensor(config.axis_scales(name), dtype=DTYPE).reshape(-1, 1)

        command = col("command")
        return cls(
            state=col("state"),
            rate=col("rate"),
            integral=col("integral"),
            command=command,
            prediction=dt * dt * command,
            dt=dt,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class Batch:
    """L transitions of the four axes (A, B) as tensors; see the module docstring."""

    tuner_input: torch.Tensor
    """Normalised self-tuning net input at t, shape=(A, B, 7)."""
    errors: torch.Tensor
    """PID errors (e_p, e_i, e_d) at t, raw units, shape=(A, B, 3)."""
    u: torch.Tensor
    """Applied PID output u(t), raw units, shape=(A, B)."""
    s: torch.Tensor
    """Measured s(t), shape=(A, B)."""
    s_prev: torch.Tensor
    """Measured s(t-1), shape=(A, B)."""
    s_next: torch.Tensor
    """Measured s(t+1), shape=(A, B)."""
    rate_next: torch.Tensor
    """Measured rate of s at t+1 (Euler rates, vertical speed), shape=(A, B)."""
    errors_next: torch.Tensor
    """PID errors at t+1, shape=(A, B, 3) (the tracking reward's e_p and e_d)."""
    reference_next: torch.Tensor
    """Axis setpoint r(t+1), shape=(A, B)."""
    u_next: torch.Tensor
    """Applied PID output u(t+1) (the critic's input at t+1), shape=(A, B)."""
    bootstrap: torch.Tensor
    """1 where v(t+1) is bootstrapped, 0 after a terminal transition, shape=(1, B)."""
    noise: torch.Tensor
    """Standard-normal draws for the sample s_m = mu + sigma * noise, shape=(A, B)."""
    action: torch.Tensor | None = None
    """return objective: the tuner's pre-tanh output f(t) that was applied (sampled),
    shape=(A, B, 3), or (A, B, 4) with the feed-forward gain's (feedforward_gain
    "learned")."""
    value_input: torch.Tensor | None = None
    """return objective: the value net's normalised input at t, shape=(A, B, 6)."""
    value_input_next: torch.Tensor | None = None
    """... and at t+1, shape=(A, B, 6)."""
    u_prev: torch.Tensor | None = None
    """Applied u(t-1) (0 at an episode's first step), shape=(A, B)."""
    segments: tuple[int, ...] = ()
    """Lengths of the environments' consecutive segments, in order (they sum to B); each
    segment is one environment's steps in time order, bootstrapped after its end."""


def dynamic_gains(
    nets: AgentNets, tuner_input: torch.Tensor, static: torch.Tensor, bounds: tuple[float, float]
):
    """Total gains K = K^s m(tanh(f_st)), shape=(A, B, 3) (`mjpid.learning.bounds`).

    static: K^s, shape=(A, 3).
    """
    k_static = static[:, None, :]
    return k_static * gain_multiplier(nets.tuner(tuner_input), bounds)


def pid_output(gains: torch.Tensor, errors: torch.Tensor) -> torch.Tensor:
    """u = Kp e_p + Ki e_i + Kd e_d, shape=(A, B). The errors are data: Eq. 25's
    du/dtheta = e_p dKp/dtheta + e_i dKi/dtheta + e_d dKd/dtheta."""
    return (gains * errors.detach()).sum(-1)


def sysid_features(u: torch.Tensor, s: torch.Tensor, s_prev: torch.Tensor, scales: Scales):
    """Normalised (u(t), s(t), (s(t) - s(t-1)) / dt), shape=(A, B, 3)."""
    rate = (s - s_prev) / (scales.dt * scales.rate)
    return torch.stack([u / scales.command, s / scales.state, rate], dim=-1)


def sysid_gaussian(head_mu, head_sigma, s, s_prev, scales: Scales, sigma_bounds, prior_u=None):
    """Mean and standard deviation of the predicted s(t+1), raw units, shape=(A, B).

    prior_u: with identifier_prior "nominal", u(t): the mean adds dt^2 u(t) (the
    commanded acceleration, which the cascade's inversion makes the nominal plant's), so
    the head learns only the plant's departure from it.
    """
    lo, hi = sigma_bounds
    mu = 2.0 * s - s_prev + scales.prediction * head_mu
    if prior_u is not None:
        mu = mu + scales.dt * scales.dt * prior_u
    sigma = scales.prediction * (lo + (hi - lo) * torch.sigmoid(head_sigma))
    return mu, sigma


def prior_u(config: AgentConfig, u):
    """u for `sysid_gaussian` under identifier_prior "nominal", else None."""
    return u if config.identifier_prior == "nominal" else None


def paper_reward(s_model, s, s_next, rate_next, u, scales: Scales, kappa) -> torch.Tensor:
    """Eq. 13 read literally: R = -k1 (s_m - s)^2 - k2 (s_m' - s')^2 - k3 u^2, normalised.

    s_m is the identification sample for t+1, s the measured s(t+1); s_m' = (s_m - s(t))/dt
    against the measured rate at t+1. Prediction errors in units of D, rates of D / dt.
    """
    k1, k2, k3 = kappa
    pred = (s_model - s_next) / scales.prediction
    rate = (s_model - s - scales.dt * rate_next) / scales.prediction
    return -k1 * pred**2 - k2 * rate**2 - k3 * (u / scales.command) ** 2


def tracking_reward(errors_next, u, scales: Scales, kappa) -> torch.Tensor:
    """Our reading: R = -k1 (r - s)^2 - k2 (r' - s')^2 - k3 u^2 at t+1, normalised.

    (r - s) and (r' - s') are the PID's own e_p and e_d at t+1 (derivative on
    measurement: r' is the reference's analytic rate, zero for the attitude setpoints).
    """
    k1, k2, k3 = kappa
    e_p = errors_next[..., 0] / scales.state
    e_d = errors_next[..., 2] / scales.rate
    return -k1 * e_p**2 - k2 * e_d**2 - k3 * (u / scales.command) ** 2


def return_reward(errors_next, u, u_prev, scales: Scales, kappa, kappa_du: float):
    """The return objective's reward: `tracking_reward` - kappa_du ((u(t) - u(t-1)) / c)^2,
    c = command_scale; the change term prices overshoot-driving chatter and effort."""
    du = (u - u_prev) / scales.command
    return tracking_reward(errors_next, u, scales, kappa) - kappa_du * du**2


def gae_advantages(reward, v, v_next, bootstrap, segments, gamma: float, lam: float):
    """GAE(lambda) advantages and returns over consecutive segments, shape=(A, B) each.

    Within a segment (one environment's L steps in order): delta_t = R_t + gamma b_t
    v(t+1) - v(t), A_t = delta_t + gamma lambda b_t A_{t+1}, with A after the segment's
    last step = 0 (its v(t+1), the state after the segment, is the bootstrap) and b_t = 0
    after a terminal step (no bootstrap, nothing carried back). G_t = A_t + v(t).
    Computed without gradient (targets).
    """
    with torch.no_grad():
        delta = reward + gamma * bootstrap * v_next - v
        carry = gamma * lam * bootstrap
        adv = torch.empty_like(delta)
        end = 0
        for length in segments:
            start, end = end, end + length
            running = torch.zeros_like(delta[:, 0])
            for t in range(end - 1, start - 1, -1):
                running = delta[:, t] + carry[:, t] * running
                adv[:, t] = running
        if end != delta.shape[1]:
            raise ValueError(f"segments cover {end} transitions of {delta.shape[1]}")
        return adv, adv + v


LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_log_prob(f, mean, log_std) -> torch.Tensor:
    """log N(f; mean, exp(log_std)^2) summed over the last axis (the three gains, and the
    feed-forward's gain with feedforward_gain "learned")."""
    z = (f - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std) -> torch.Tensor:
    """Differential entropy of the diagonal Gaussian, summed over the last axis."""
    return (0.5 + LOG_SQRT_2PI + log_std).sum(-1)


def td_error(reward, v, v_next, bootstrap, gamma: float) -> torch.Tensor:
    """delta = R + gamma v(t+1) - v(t) (Eq. 12); v(t+1) is a target (no gradient)."""
    return reward + gamma * bootstrap * v_next.detach() - v


def actor_loss(s_model, s_next, sigma, delta, scales: Scales, lambdas, zeta: float) -> torch.Tensor:
    """Eq. 14: L_a = l1 (s_m - s)^2 (zeta + |delta|) + l2 sqrt(2 pi e sigma^2).

    The printed sqrt(2 pi e^{sigma^2}) is read as the Gaussian's entropy power
    sqrt(2 pi e sigma^2) (its differential entropy is log of it). |delta| weighs the
    prediction error as data (no gradient through it). Normalised by D.
    """
    l1, l2, _ = lambdas
    pred = (s_model - s_next) / scales.prediction
    return (
        l1 * pred**2 * (zeta + delta.detach().abs())
        + l2 * ENTROPY_CONST * sigma / scales.prediction
    )


def critic_loss(delta, lambdas) -> torch.Tensor:
    """Eq. 15: L_c = l3 delta^2."""
    return lambdas[2] * delta**2


@dataclasses.dataclass(frozen=True, eq=False)
class LossTerms:
    """Per-axis means (shape=(A,)) and the scalar to differentiate."""

    total: torch.Tensor
    """Sum over axes of the per-axis mean losses: what backward() runs on."""
    sysid_total: torch.Tensor
    """The identification part of `total` (L_a + L_c), with its graph."""
    tuner_total: torch.Tensor
    """The tuner's own part of `total` (tracking objective; 0 for paper), with its graph."""
    reward: torch.Tensor
    actor: torch.Tensor
    critic: torch.Tensor
    tuner: torch.Tensor
    """The tuner's own term (tracking objective); zeros for the paper objective."""
    gains: torch.Tensor
    """Mean total gains (Kp, Ki, Kd) per axis, shape=(A, 3)."""
    value: torch.Tensor | None = None
    """return objective: the value loss per axis (part of `tuner`)."""
    entropy: torch.Tensor | None = None
    """return objective: the policy's entropy per axis (nats, three gains)."""
    diag: dict[str, torch.Tensor] | None = None
    """return objective: diagnostics per axis (shape=(A,), detached), logged as `diag/...`
    (`return_diagnostics`)."""


def compute_losses(
    nets: AgentNets, batch: Batch, config: AgentConfig, scales: Scales, static_gains: torch.Tensor
) -> LossTerms:
    """All losses of one update for the chosen objective (see `AgentConfig.objective`)."""
    if config.objective == "return":
        return compute_return_losses(nets, batch, config, scales, static_gains)
    gains = dynamic_gains(nets, batch.tuner_input, static_gains, config.gain_bounds)
    u_graph = pid_output(gains, batch.errors)
    # The value is the applied u(t) (weights may have moved since it was applied); the
    # gradient is the recomputed one.
    u = batch.u + (u_graph - u_graph.detach())
    paper = config.objective == "paper"
    # paper: the tuner's gradient flows through u into mu, sigma and v (Eq. 23).
    # tracking: the sysid nets learn from the applied u as data.
    u_sysid = u if paper else batch.u

    features = sysid_features(u_sysid, batch.s, batch.s_prev, scales)
    head_mu, head_sigma = nets.actor(features)
    mu, sigma = sysid_gaussian(
        head_mu,
        head_sigma,
        batch.s,
        batch.s_prev,
        scales,
        config.sigma_bounds,
        prior_u(config, u_sysid),
    )
    s_model = mu + sigma * batch.noise
    v = nets.critic(features)
    with torch.no_grad():
        v_next = nets.critic(sysid_features(batch.u_next, batch.s_next, batch.s, scales))
    if paper:
        reward = paper_reward(
            s_model, batch.s, batch.s_next, batch.rate_next, batch.u, scales, config.kappa
        )
    else:
        reward = tracking_reward(batch.errors_next, batch.u, scales, config.kappa)
    reward = reward.detach()
    delta = td_error(reward, v, v_next, batch.bootstrap, config.gamma)
    l_actor = actor_loss(s_model, batch.s_next, sigma, delta, scales, config.lambdas, config.zeta)
    l_critic = critic_loss(delta, config.lambdas)

    if paper:
        l_tuner = torch.zeros_like(l_actor)
    elif config.objective == "horizon":
        l_tuner = horizon_tuner_loss(nets, gains, batch, scales, config)
    else:
        l_tuner = tuner_tracking_loss(nets, u, batch, scales, config)
    return _loss_terms(l_actor, l_critic, l_tuner, reward, gains)


def _loss_terms(l_actor, l_critic, l_tuner, reward, gains, **extra) -> LossTerms:
    """Per-transition losses (A, B) -> `LossTerms`: per-axis means, the identification
    and tuner totals with their graphs; `extra`: further per-axis terms (detached means)."""
    sysid_total = (l_actor + l_critic).mean(dim=1).sum()
    tuner_total = l_tuner.mean(dim=1).sum()
    return LossTerms(
        total=sysid_total + tuner_total,
        sysid_total=sysid_total,
        tuner_total=tuner_total,
        reward=reward.mean(dim=1),
        actor=l_actor.detach().mean(dim=1),
        critic=l_critic.detach().mean(dim=1),
        tuner=l_tuner.detach().mean(dim=1),
        gains=gains.detach().mean(dim=1),
        **{k: v.detach().mean(dim=1) for k, v in extra.items()},
    )


def tuner_tracking_loss(nets: AgentNets, u, batch: Batch, scales: Scales, config: AgentConfig):
    """((r(t+1) - mu(u(t), s(t), s(t-1))) / state_scale)^2 - value_weight * v(u(t), ...).

    The identification actor and critic are evaluated with their weights held fixed
    (detached copies): the classic NN-identifier + NN-PID scheme, in which the identifier
    supplies the plant Jacobian d s(t+1) / d u(t) and the tuner descends the predicted
    tracking error.
    """
    features = sysid_features(u, batch.s, batch.s_prev, scales)
    head = mlp_apply(nets.actor.mlp.layers(detach=True), features)
    mu, _ = sysid_gaussian(
        head[..., 0],
        head[..., 1],
        batch.s,
        batch.s_prev,
        scales,
        config.sigma_bounds,
        prior_u(config, u),
    )
    loss = ((batch.reference_next - mu) / scales.state) ** 2
    if config.value_weight:
        v = mlp_apply(nets.critic.mlp.layers(detach=True), features)[..., 0]
        loss = loss - config.value_weight * v
    return loss


def horizon_tuner_loss(nets: AgentNets, gains, batch: Batch, scales: Scales, config: AgentConfig):
    """The discounted tracking cost of an H-step unroll of the frozen identifier from each
    transition's state, with the PID (these gains, held over the horizon) in the loop,
    shape=(A, B): sum_k gamma^k c_k / sum_k gamma^k, k = 0..H-1, H = config.horizon.

    Per axis, from s_0 = s(t), s_-1 = s(t-1), I_0 = e_i(t):
      u_0 = K . e(t) + f  (the recorded errors; its value is the applied u(t)),
      u_k = Kp (r_w - s_k) + Ki I_k - Kd (s_k - s_{k-1}) / dt + f   (k >= 1),
      s_{k+1} = mu(u_k, s_k, s_{k-1})   (the identification mean, weights held fixed),
      I_{k+1} = I_k + dt (r_w - s_k)   (no clamp or anti-windup in the model),
      c_k = k1 ((r - s_{k+1}) / state_scale)^2 + k2 ((s_{k+1} - s_k) / (dt rate_scale))^2
            + k3 (u_k / command_scale)^2,
    with r = r(t+1) the setpoint (held: the model sees no future reference, so its rate
    is 0), r_w = s(t) + e_p(t) the PID's (weighted, 2-DOF) setpoint at t, held, and
    f = u(t) - K . e(t) what the applied u had beyond the PID (the feed-forward), held.
    The yaw error (axis 2) is wrapped. The gradient reaches the tuner through K; the
    identifier supplies the plant's response over the horizon (the model-based reading
    of the paper's identifier, issue 12). gains: K, shape=(A, B, 3), with their graph.
    """
    layers = nets.actor.mlp.layers(detach=True)
    k1, k2, k3 = config.kappa
    dt = scales.dt
    errors = batch.errors.detach()
    kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
    u_pid = (gains * errors).sum(-1)
    feedforward = batch.u - u_pid.detach()
    s, s_prev = batch.s, batch.s_prev
    setpoint = s + errors[..., 0]  # r_w
    reference = batch.reference_next
    integral = errors[..., 1]
    u = u_pid + feedforward
    nominal = config.identifier_prior == "nominal"
    states, commands = [s], []
    for k in range(config.horizon):
        if k > 0:
            e_p = setpoint - s
            u = kp * e_p + ki * integral - kd * (s - s_prev) / dt + feedforward
        head = mlp_apply(layers, sysid_features(u, s, s_prev, scales))
        # the identification mean of `sysid_gaussian` (its sigma is not needed here)
        s_next = 2.0 * s - s_prev + scales.prediction * head[..., 0]
        if nominal:
            s_next = s_next + dt * dt * u
        integral = integral + dt * (setpoint - s)
        s_prev, s = s, s_next
        states.append(s)
        commands.append(u)
    # the costs of all steps at once: (H, A, B)
    path = torch.stack(states)
    u_all = torch.stack(commands)
    miss = reference - path[1:]
    wrap = torch.zeros(1, s.shape[0], 1, dtype=s.dtype)
    wrap[0, 2] = 1.0  # yaw
    miss = miss + wrap * (torch.remainder(miss + math.pi, 2.0 * math.pi) - math.pi - miss)
    rate = (path[1:] - path[:-1]) / (dt * scales.rate)
    cost = k1 * (miss / scales.state) ** 2 + k2 * rate**2 + k3 * (u_all / scales.command) ** 2
    discount = config.gamma ** torch.arange(config.horizon, dtype=s.dtype).reshape(-1, 1, 1)
    return (discount * cost).sum(0) / discount.sum()


def sysid_losses(nets: AgentNets, batch: Batch, config: AgentConfig, scales: Scales, reward):
    """L_a and L_c (Eqs. 14-15) of the identification actor and critic on the applied u as
    data, with `reward` in the TD error: what `tracking` does, shape=(A, B) each."""
    features = sysid_features(batch.u, batch.s, batch.s_prev, scales)
    head_mu, head_sigma = nets.actor(features)
    mu, sigma = sysid_gaussian(
        head_mu,
        head_sigma,
        batch.s,
        batch.s_prev,
        scales,
        config.sigma_bounds,
        prior_u(config, batch.u),
    )
    s_model = mu + sigma * batch.noise
    v = nets.critic(features)
    with torch.no_grad():
        v_next = nets.critic(sysid_features(batch.u_next, batch.s_next, batch.s, scales))
    delta = td_error(reward, v, v_next, batch.bootstrap, config.gamma)
    l_actor = actor_loss(s_model, batch.s_next, sigma, delta, scales, config.lambdas, config.zeta)
    return l_actor, critic_loss(delta, config.lambdas)


def compute_return_losses(
    nets: AgentNets, batch: Batch, config: AgentConfig, scales: Scales, static_gains: torch.Tensor
) -> LossTerms:
    """The return objective: policy loss -log pi(f|x) A - beta_H H and value loss
    c_v (V - G)^2 with GAE(lambda) advantages A and returns G over the batch's segments;
    the identification nets learn as for `tracking` (on the same reward)."""
    if nets.log_std is None or batch.action is None:
        raise ValueError("the return objective needs the policy nets and recorded actions")
    reward = return_reward(
        batch.errors_next, batch.u, batch.u_prev, scales, config.kappa, config.kappa_du
    ).detach()
    l_actor, l_critic = sysid_losses(nets, batch, config, scales, reward)

    mean = nets.tuner.mlp(batch.tuner_input)
    log_prob = gaussian_log_prob(batch.action, mean, nets.log_std)
    entropy = gaussian_entropy(nets.log_std).expand_as(log_prob)
    # value_normalization: an update (the normaliser in training mode; frozen copies are
    # not) merges the batch's inputs, then its returns (the output layer rescaled so V is
    # kept), and the value loss is in units of the return std (PopArt).
    norm = nets.value_norm
    learning = norm is not None and norm.training
    if learning:
        norm.update_inputs(batch.value_input)
    with torch.no_grad():
        v_now = nets.value_of(batch.value_input)
        v_next = nets.value_of(batch.value_input_next)
    adv, returns = gae_advantages(
        reward, v_now, v_next, batch.bootstrap, batch.segments, config.gamma, config.gae_lambda
    )
    if learning:
        norm.update_returns(returns, nets.value.out)
    v = nets.value_of(batch.value_input)
    value_unit = 1.0 if norm is None else norm.return_std
    raw_adv = adv
    if config.normalize_advantages:
        adv = normalized_advantages(adv)
    l_policy = -log_prob * adv - config.entropy_weight * entropy
    if config.anchor_weight > 0:  # keep the mean gains near K^s (multiplier 1 at f = 0)
        l_policy = l_policy + config.anchor_weight * (mean**2).sum(-1)
    l_value = config.value_coef * ((v - returns) / value_unit) ** 2
    l_tuner = l_policy + l_value
    gains = static_gains[:, None, :] * gain_multiplier(
        torch.tanh(batch.action[..., :3]), config.gain_bounds
    )
    terms = _loss_terms(l_actor, l_critic, l_tuner, reward, gains, value=l_value, entropy=entropy)
    diag = return_diagnostics(raw_adv, returns, v_now, mean.detach(), nets.log_std.detach())
    if mean.shape[-1] == 4:  # the policy mean's feed-forward gain (before the rate limit)
        diag["ff_gain"] = unit_gain(mean[..., 3].detach(), config.feedforward_gain_init).mean(1)
    return dataclasses.replace(terms, diag=diag)


def normalized_advantages(adv: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Advantages shape=(A, B) standardised per axis over the batch: (A - mean) / (std + eps)
    (population std; SB3's `normalize_advantage` does the same per mini-batch)."""
    mean = adv.mean(dim=1, keepdim=True)
    std = adv.std(dim=1, unbiased=False, keepdim=True)
    return (adv - mean) / (std + eps)


#: |tanh(f)| above this counts as a gain at its bound (diag/saturated).
SATURATION = 0.95


def return_diagnostics(adv, returns, v, mean, log_std) -> dict[str, torch.Tensor]:
    """Per-axis (shape=(A,)) diagnostics of one return-objective update: the raw GAE
    advantages' std and mean, the value's explained variance 1 - Var(G - V) / Var(G),
    the mean |f| of the policy mean's gains (pre-tanh), the fraction of its gains at their
    bound (|tanh f| > SATURATION) and the mean log-std (every output)."""
    var_g = returns.var(dim=1, unbiased=False)
    explained = 1.0 - (returns - v).var(dim=1, unbiased=False) / var_g.clamp_min(1e-12)
    return {
        "adv_std": adv.std(dim=1, unbiased=False),
        "adv_mean": adv.mean(dim=1),
        "value_explained_var": explained,
        "policy_mean_abs_f": mean[..., :3].abs().mean(dim=(1, 2)),
        "saturated": (torch.tanh(mean[..., :3]).abs() > SATURATION).double().mean(dim=(1, 2)),
        "log_std": log_std.mean(dim=(1, 2)),
    }
