"""Every matplotlib figure mjpid draws (validation, evaluation, training reports).

Figures are written as PNG with the Agg backend; titles carry units and legends.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from mjpid.control.base import AXES


def _save(fig, path: str | Path) -> None:
    from mjpid.files import atomic_savefig

    try:
        atomic_savefig(fig, path, dpi=120, bbox_inches="tight")  # never a half-written figure
    finally:
        plt.close(fig)


def plot_validation(report: dict, path: str | Path) -> None:
    """MuJoCo vs Eq. 1: error over time per tilt amplitude, and max error vs amplitude."""
    cases = report["mujoco_vs_eq1"]["cases"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    cmap = plt.get_cmap("viridis")
    for i, case in enumerate(cases):
        color = cmap(i / max(len(cases) - 1, 1))
        s = case["series"]
        label = f"{case['tilt_amplitude_deg']:g} deg"
        axes[0].semilogy(s["time_s"], np.maximum(s["pos_err_m"], 1e-12), color=color, label=label)
        axes[1].semilogy(s["time_s"], np.maximum(s["att_err_rad"], 1e-12), color=color, label=label)
    axes[0].set(
        title="MuJoCo vs Eq. 1: position error", xlabel="time, s", ylabel="|p_mj - p_eq1|, m"
    )
    axes[1].set(
        title="MuJoCo vs Eq. 1: attitude error", xlabel="time, s", ylabel="geodesic angle, rad"
    )
    amps = [c["tilt_amplitude_deg"] for c in cases]
    ax = axes[2]
    ax.loglog(amps, [c["max_pos_err_m"] for c in cases], "o-", label="max position error, m")
    ax.loglog(amps, [c["max_att_err_rad"] for c in cases], "s-", label="max attitude error, rad")
    rb = report["mujoco_vs_rigid_body"]
    ax.axhline(rb["max_pos_err_m"], color="gray", ls="--", label="MuJoCo vs rigid body, m")
    ax.set(
        title="Error growth with tilt amplitude", xlabel="tilt amplitude, deg", ylabel="max error"
    )
    ax.set_xticks(amps, [f"{a:g}" for a in amps])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(
        f"Eq. 1 small-angle model against MuJoCo ({report['mujoco_vs_eq1']['seconds']:g} s open loop)"
    )
    _save(fig, path)


COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def plot_tracking(trajectories: dict, path: str | Path, title: str = "") -> None:
    """Reference vs flown x, y, z (m) and roll, pitch, yaw (deg), one colour per controller.

    trajectories: label -> `mjpid.eval.rollout.Trajectory`.
    """
    fig, axes = plt.subplots(3, 2, figsize=(13, 9), sharex=True)
    first = next(iter(trajectories.values()))
    for i, name in enumerate("xyz"):
        ax = axes[i, 0]
        ax.plot(first.time, first.reference_position[:, i], "k--", lw=1.2, label="reference")
        for (label, traj), color in zip(trajectories.items(), COLORS, strict=False):
            ax.plot(traj.time, traj.position[:, i], color=color, lw=1.1, label=label)
        ax.set_ylabel(f"{name}, m")
        ax.set_title(f"{name.upper()} position: desired vs flown")
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[i, 1]
        for (label, traj), color in zip(trajectories.items(), COLORS, strict=False):
            ax.plot(traj.time, np.degrees(traj.euler[:, i]), color=color, lw=1.0, label=label)
            setpoint = traj.reference_yaw if i == 2 else traj.attitude_setpoint[:, i]
            ax.plot(
                traj.time,
                np.degrees(setpoint),
                color=color,
                lw=0.8,
                ls=":",
                label=f"{label} setpoint",
            )
        ax.set_ylabel(f"{name}, deg")
        ax.set_title(f"{name.capitalize()} angle and its setpoint")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time, s")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------------------
# Report figures (the paper's Section V). `flown`: [(label, trajectory dict from .npz)];
# `series`: label -> [metrics lines of one run] per seed.

AXIS_SYMBOLS = {"roll": "φ", "pitch": "θ", "yaw": "ψ", "z": "z"}


def plot_xyz_comparison(flown: list, path: str | Path, title: str = "") -> None:
    """Desired vs flown Z, X, Y over time, one colour per controller (m)."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    ref = flown[0][1]
    for ax, (i, name) in zip(axes, ((2, "Z"), (0, "X"), (1, "Y")), strict=True):
        ax.plot(ref["time"], ref["reference_position"][:, i], "k--", lw=1.3, label="desired")
        for (label, traj), color in zip(flown, COLORS, strict=False):
            ax.plot(traj["time"], traj["position"][:, i], color=color, lw=1.1, label=label)
        ax.set(ylabel=f"{name.lower()}, m", title=f"Tracking the desired {name} path")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time, s")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def plot_attitude_comparison(
    flown: list, path: str | Path, title: str = "", zoom_s: float = 5.0
) -> None:
    """Roll, pitch, yaw (deg) per controller with each one's setpoint: the whole episode
    (left) and `zoom_s` seconds around the first manoeuvre of that axis (right)."""
    fig, axes = plt.subplots(3, 2, figsize=(14, 9), gridspec_kw={"width_ratios": [2, 1]})
    ref = flown[0][1]
    t_ref = ref["time"]
    jumps = np.nonzero(
        np.any(np.abs(np.diff(ref["reference_position"][:, :2], axis=0)) > 1e-9, axis=1)
    )[0]
    t_first_jump = float(t_ref[jumps[0] + 1]) if len(jumps) else float(t_ref[0])
    for i, name in enumerate(("roll", "pitch", "yaw")):
        moved = (
            np.nonzero(np.abs(ref["attitude_setpoint"][:, i]) > np.radians(0.5))[0] if i < 2 else []
        )
        t_zoom = float(t_ref[moved[0]]) if len(moved) else t_first_jump
        for col in (0, 1):
            ax = axes[i, col]
            for (label, traj), color in zip(flown, COLORS, strict=False):
                t = traj["time"]
                keep = slice(None) if col == 0 else (t >= t_zoom - 0.5) & (t <= t_zoom + zoom_s)
                ax.plot(
                    t[keep], np.degrees(traj["euler"][keep, i]), color=color, lw=1.0, label=label
                )
                setpoint = traj["reference_yaw"] if i == 2 else traj["attitude_setpoint"][:, i]
                ax.plot(t[keep], np.degrees(setpoint[keep]), color=color, lw=0.7, ls=":")
            ax.grid(True, alpha=0.3)
            ax.set_xlabel("time, s")
        axes[i, 0].set(
            ylabel=f"{name} {AXIS_SYMBOLS[name]}, deg",
            title=f"{name.capitalize()} angle (dotted: its setpoint)",
        )
        axes[i, 1].set(title=f"{name.capitalize()}: zoom at {t_zoom:.1f} s")
    axes[0, 0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)


def _band(ax, runs: list, key: str, color, label: str, x_key: str | None = None) -> None:
    """Mean +- std over runs of metric `key` per episode (runs truncated to the shortest)."""
    n = min(len(r) for r in runs)
    if n == 0:
        return
    y = np.array([[m.get(key, np.nan) for m in r[:n]] for r in runs], dtype=float)
    x = (
        np.arange(1, n + 1)
        if x_key is None
        else np.mean([[m[x_key] for m in r[:n]] for r in runs], axis=0)
    )
    mean = np.nanmean(y, axis=0)
    ax.plot(x, mean, color=color, lw=1.4, label=f"{label} (n={len(runs)})")
    if len(runs) > 1:
        std = np.nanstd(y, axis=0)
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, lw=0)


def plot_rewards_per_agent(series: dict, path: str | Path, title: str = "") -> None:
    """Mean received reward per episode of the four agents (roll, pitch, yaw, z)."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for ax, axis in zip(axes.flat, AXES, strict=True):
        for (label, runs), color in zip(series.items(), COLORS[1:], strict=False):
            _band(ax, runs, f"reward/{axis}", color, label)
        ax.set(
            title=f"Agent {AXIS_SYMBOLS[axis]} ({axis}): received reward",
            ylabel="mean reward per step",
        )
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("episode")
    if title:
        fig.suptitle(title + "  (mean ± std over seeds)")
    fig.tight_layout()
    _save(fig, path)


def plot_losses_per_agent(series: dict, path: str | Path, title: str = "") -> None:
    """Actor (L_a), critic (L_c) and tuner losses per agent over episodes (log scale)."""
    names = [("actor", "actor loss L_a"), ("critic", "critic loss L_c"), ("tuner", "tuner loss")]
    has_tuner = any(
        any(m.get(f"losses/tuner/{a}", 0.0) > 0 for r in runs for m in r for a in AXES)
        for runs in series.values()
    )
    names = names if has_tuner else names[:2]
    fig, axes = plt.subplots(
        len(AXES), len(names), figsize=(5 * len(names), 10), sharex=True, squeeze=False
    )
    for row, axis in enumerate(AXES):
        for col, (key, label_y) in enumerate(names):
            ax = axes[row, col]
            for (label, runs), color in zip(series.items(), COLORS[1:], strict=False):
                _band(ax, runs, f"losses/{key}/{axis}", color, label)
            ax.set_yscale("log")
            ax.set(title=f"Agent {AXIS_SYMBOLS[axis]} ({axis}): {label_y}")
            ax.grid(True, which="both", alpha=0.3)
            if row == 0 and col == 0:
                ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("episode")
    if title:
        fig.suptitle(title + "  (mean ± std over seeds)")
    fig.tight_layout()
    _save(fig, path)


def plot_loss_convergence(series: dict, level: float, path: str | Path, title: str = "") -> None:
    """Total loss per episode against optimiser updates and against wall time (log scale)."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    for (label, runs), color in zip(series.items(), COLORS[1:], strict=False):
        for k, r in enumerate(runs):
            loss = [m["losses/total"] for m in r]
            axes[0].plot(
                [m["charts/updates_total"] for m in r],
                loss,
                color=color,
                lw=1.0,
                alpha=0.8,
                label=label if k == 0 else None,
            )
            axes[1].plot(
                [m["charts/elapsed_s"] for m in r],
                loss,
                color=color,
                lw=1.0,
                alpha=0.8,
                label=label if k == 0 else None,
            )
    for ax, xlabel in zip(axes, ("optimiser updates (all workers)", "wall time, s"), strict=True):
        if np.isfinite(level):
            ax.axhline(level, color="gray", ls="--", lw=1, label="loss level")
        ax.set_yscale("log")
        ax.set(xlabel=xlabel, ylabel="total loss (sum over agents)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("against updates")
    axes[1].set_title("against wall time")
    if title:
        fig.suptitle(title + "  (one line per seed)")
    fig.tight_layout()
    _save(fig, path)


def plot_gains_over_training(series: dict, static_gains, path: str | Path, title: str = "") -> None:
    """Each episode's mean gains relative to the static gains K / K^s, per agent."""
    fig, axes = plt.subplots(1, 4, figsize=(16, 4), sharey=True)
    styles = {"kp": "-", "ki": "--", "kd": ":"}
    for a, (ax, axis) in enumerate(zip(axes, AXES, strict=True)):
        for (label, runs), color in zip(series.items(), COLORS[1:], strict=False):
            n = min(len(r) for r in runs)
            for g, (gain, style) in enumerate(styles.items()):
                y = np.mean([[m[f"gains/{axis}/{gain}"] for m in r[:n]] for r in runs], axis=0)
                ref = 1.0 if static_gains is None else static_gains[a, g]
                ax.plot(
                    np.arange(1, n + 1),
                    y / ref,
                    color=color,
                    ls=style,
                    lw=1.3,
                    label=f"{label} {gain.upper()}",
                )
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set(title=f"Agent {AXIS_SYMBOLS[axis]} ({axis})", xlabel="episode")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("K / K^s (static gain)" if static_gains is not None else "gain")
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title + "  (mean over seeds; the range is K^s × gain_bounds)")
    fig.tight_layout()
    _save(fig, path)


#: Quantities of the gain-trace figure, one column each per event: (title, axis index in
#: (roll, pitch, yaw, z)); None is the feed-forward column.
_GAIN_TRACE_COLUMNS = (
    ("z K / K^s", 3),
    ("roll K / K^s", 0),
    ("pitch K / K^s", 1),
    ("feed-forward", None),
)
#: The most controllers one row of the gain-trace figure draws (3 line styles each).
FAMILY_SIZE = 3


def gain_trace_families(labels: list[str], size: int = FAMILY_SIZE) -> dict[str, list[str]]:
    """Rows of the gain-trace figure: each "X" with its "X (online)" twin, the others in
    groups of at most `size`, in the order given. Returns row title -> labels."""
    online = " (online)"

    def twinned(label: str) -> bool:
        return label.endswith(online) or f"{label}{online}" in labels

    rows: list[list[str]] = []
    for label in labels:
        joins_twin = label.endswith(online) and rows and rows[-1] == [label.removesuffix(online)]
        joins_group = (
            rows and len(rows[-1]) < size and not twinned(label) and not twinned(rows[-1][0])
        )
        if joins_twin or joins_group:
            rows[-1].append(label)
        else:
            rows.append([label])
    return {" / ".join(row): row for row in rows}


def _share_limits(axes, end: float) -> None:
    """What sharex=True, sharey="col" would show, set once: one x range (to `end`, s) for
    every panel, one y range per column, x tick labels on the bottom row only."""
    x0 = min(ax.get_xlim()[0] for ax in axes.flat)
    for c in range(axes.shape[1]):
        lows, highs = zip(*(ax.get_ylim() for ax in axes[:, c]), strict=True)
        for ax in axes[:, c]:
            ax.set_ylim(min(lows), max(highs))
            ax.set_xlim(x0, max(end, x0 + 1e-9))
    for ax in axes[:-1].flat:
        ax.tick_params(labelbottom=False)


def plot_gain_traces(
    panels: dict, path: str | Path, title: str = "", families: dict[str, list[str]] | None = None
) -> None:
    """Gain multipliers and feed-forward around scenario events, one row per controller
    family (at most `FAMILY_SIZE` controllers, one colour each) and, per event, four
    columns: z, roll and pitch K / K^s (Kp solid, Ki dashed, Kd dotted) and the
    feed-forward estimate (z m/s^2 solid, roll and pitch rad/s^2 dashed / dotted). A trace
    that ends inside the window (the run ended early) ends in a black cross.

    panels: event title -> controller label -> trace with "time_s" (s from the event,
    shape=(N,)), "gain_multiplier" (K / K^s, shape=(N, 4, 3)) and "feedforward" (per axis
    roll, pitch, yaw, z, shape=(N, 4)); what `mjpid matrix` keeps around each event.
    families: row title -> labels; default `gain_trace_families` of every label.
    """
    from matplotlib.lines import Line2D

    styles = ("-", "--", ":")
    labels = list(dict.fromkeys(k for traces in panels.values() for k in traces))
    families = families or gain_trace_families(labels)
    events = list(panels)
    ncols, nrows = len(events) * len(_GAIN_TRACE_COLUMNS), len(families)
    # Limits are shared by hand below, and the margins fixed in inches: with sharex/sharey
    # and tight_layout, laying out a study's ~30 rows x 12 columns took over 15 minutes
    # (each axis walks all its siblings for each spine, quadratic in the axes).
    width, height = 2.7 * ncols + 2.2, 1.9 * nrows + 1.6
    fig, axes = plt.subplots(nrows, ncols, figsize=(width, height), squeeze=False)
    end = max(
        (float(np.max(tr["time_s"])) for p in panels.values() for tr in p.values()), default=0.0
    )
    for row, members in enumerate(families.values()):
        for e, event in enumerate(events):
            for c, (_, axis) in enumerate(_GAIN_TRACE_COLUMNS):
                ax = axes[row, e * len(_GAIN_TRACE_COLUMNS) + c]
                for k, label in enumerate(members):
                    tr = panels[event].get(label)
                    if tr is None:
                        continue
                    t = np.asarray(tr["time_s"])
                    mult = np.asarray(tr["gain_multiplier"]).reshape(len(t), 4, 3)
                    ff = np.asarray(tr["feedforward"]).reshape(len(t), 4)
                    ys = (
                        [mult[:, axis, g] for g in range(3)]
                        if axis is not None
                        else [ff[:, a] for a in (3, 0, 1)]
                    )
                    for y, style in zip(ys, styles, strict=True):
                        ax.plot(t, y, color=COLORS[k % len(COLORS)], ls=style, lw=1.1)
                    if len(t) and t[-1] < end - 1e-6:
                        ax.plot(t[-1], ys[0][-1], "kx", ms=6, mew=1.5)
                ax.axvline(0.0, color="grey", lw=0.8, ls="--")
                if axis is not None:
                    ax.axhline(1.0, color="k", lw=0.5)
                ax.grid(True, alpha=0.3)
        handles = [Line2D([], [], color=COLORS[k % len(COLORS)], lw=2) for k in range(len(members))]
        axes[row, -1].legend(
            handles,
            members,
            fontsize=7,
            loc="center left",
            bbox_to_anchor=(1.02, 0.5),
            frameon=False,
        )
    for e, event in enumerate(events):
        for c, (name, _) in enumerate(_GAIN_TRACE_COLUMNS):
            axes[0, e * len(_GAIN_TRACE_COLUMNS) + c].set_title(
                f"{event.split(':')[0]}\n{name}", fontsize=8
            )
            axes[-1, e * len(_GAIN_TRACE_COLUMNS) + c].set_xlabel("s from the event", fontsize=8)
    _share_limits(axes, end)
    style_handles = [Line2D([], [], color="k", ls=s) for s in styles]
    fig.legend(
        style_handles,
        ["Kp (feed-forward: z, m/s²)", "Ki (roll, rad/s²)", "Kd (pitch, rad/s²)"],
        loc="lower center",
        ncol=3,
        fontsize=8,
        frameon=False,
    )
    # Margins, in: left 0.6 (tick labels), right 2.2 (the row legends), top 1.0 (titles),
    # bottom 0.9 (x labels and the style legend).
    fig.subplots_adjust(
        left=0.6 / width,
        right=1 - 2.2 / width,
        top=1 - 1.0 / height,
        bottom=0.9 / height,
        wspace=0.35,
        hspace=0.2,
    )
    if title:
        fig.suptitle(  # 0.15 in from the top, above the column titles, however tall
            f"Gains and feed-forward around the events ({title})", y=1 - 0.15 / height
        )
    _save(fig, path)
