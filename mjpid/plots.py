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


def _save(fig, path: str | Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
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

    trajectories: label -> `mjpid.metrics.Trajectory`.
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
