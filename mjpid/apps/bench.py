"""`mjpid bench`: throughput against the physics limit, every figure measured in one run.

Each figure is the median of several repetitions. Real-time factor = simulated seconds
per wall-clock second (100 Hz control, 1 ms physics).

- physics_only: raw mj_step on the scene model, the ceiling for everything else;
- env_static_pid: the static PID flying the square through the dm_control environment;
- analytic backends: Eq. 1 and rigid body through the same environment (one vehicle),
  and their numpy models stepping N vehicles at once;
- controller: cost per control step of the static PID, the adaptive PID forward only,
  and the adaptive PID with its learning update (amortised over the rollout);
- gym_gain_tuning: the static PID's flight through `mjpid/GainTuning-v0` (action 0: the
  same flight) against the dm_env loop, repetitions interleaved, and their ratio;
- training: A3C with 1 and 2 workers (per-worker rate, aggregate, scaling) and A2C;
- matrix_batched: `mjpid matrix`'s episodes per second in batches against alone;
- frozen_batched: a frozen checkpoint's batch as one agent against one agent per row,
  and one training validation flown as one batch against one scenario at a time;
- ray (full bench only, where Ray is installed; a local Ray instance): A3C with 2 worker
  actors beside the `mp` engine's 2 workers (per-worker ratio), and the parameter
  server's update rate with no environment work (`bench_parameter_server`), the bytes of
  one update's messages and the worker count at which one parameter server saturates.

This module runs the figures and writes the report (`run_bench`, `format_bench`); the
measurements are in `bench_flight` (one vehicle), `bench_batched`, `bench_training` (and
Ray), and how a figure is timed in `bench_timing`.
"""

from __future__ import annotations

import importlib.util
import time

import torch

from mjpid.apps.bench_batched import (
    bench_batched,
    bench_batched_env,
    bench_batched_physics,
    bench_batched_training,
    bench_frozen,
    bench_gym_vector,
    bench_matrix,
)
from mjpid.apps.bench_flight import bench_controllers, bench_env, bench_gym, bench_physics
from mjpid.apps.bench_training import bench_ray, bench_training
from mjpid.sim.eq1 import Eq1Model
from mjpid.sim.rigid_body import RigidBodyModel

BATCH_SIZES = (1, 16, 64, 256)
#: The matrix bench's controllers: the static PID and a shipped learned checkpoint.
MATRIX_CONTROLLERS = ("pid", "a2c16_return")


def run_batched_bench(quick: bool = False) -> dict:
    """The batched rows alone (`mjpid bench --only batched`)."""
    torch.set_num_threads(1)
    reps = 3 if quick else 5
    vehicle_seconds = 4.0 if quick else 20.0
    t0 = time.perf_counter()
    physics = bench_batched_physics(BATCH_SIZES, vehicle_seconds, reps)
    env = bench_batched_env(BATCH_SIZES, vehicle_seconds, reps)
    training = bench_batched_training(
        (1, 16) if quick else BATCH_SIZES, 1.0 if quick else 2.0, 2 if quick else 3
    )
    a3c = bench_batched_training(
        (1, 16) if quick else BATCH_SIZES,
        1.0 if quick else 2.0,
        2 if quick else 3,
        algo="a3c",
        workers=2,
    )
    vector = bench_gym_vector(8, 2.0 if quick else 10.0, 2 if quick else 3)
    matrix = bench_matrix(MATRIX_CONTROLLERS, 2.0 if quick else 10.0, 2, 2 if quick else 3)
    frozen = bench_frozen(
        MATRIX_CONTROLLERS[1], 2.0 if quick else 10.0, 2, 2 if quick else 3, 4.0 if quick else 20.0
    )
    return {
        "gym_vector": vector,
        "matrix_batched": matrix,
        "frozen_batched": frozen,
        "quick": quick,
        "batched_physics": physics,
        "batched_env_static_pid": env,
        "train_a2c_batched": training,
        "train_a3c_batched": a3c,
        "wall_s": time.perf_counter() - t0,
    }


def run_bench(quick: bool = False, only: str | None = None) -> dict:
    if only == "batched":
        return run_batched_bench(quick)
    torch.set_num_threads(1)
    reps = 3 if quick else 5
    sim = 5.0 if quick else 20.0
    t0 = time.perf_counter()
    physics = bench_physics(20_000 if quick else 100_000, reps)
    env = bench_env("mujoco", sim, reps)
    eq1 = bench_env("eq1", sim / 4, reps)
    rigid = bench_env("rigid_body", sim / 4, reps)
    gym = bench_gym(sim, reps)
    sizes = (1, 16, 256) if quick else (1, 16, 256, 1024)
    batched_eq1 = bench_batched(Eq1Model, sizes, 0.5 if quick else 2.0, reps)
    batched_rigid = bench_batched(RigidBodyModel, sizes, 0.5 if quick else 2.0, reps)
    controllers = bench_controllers(sim, reps)
    a3c1 = bench_training("a3c", 1, 2 if quick else 4, 5.0 if quick else 25.0)
    a3c2 = bench_training("a3c", 2, 4 if quick else 8, 5.0 if quick else 25.0)
    a2c = bench_training("a2c", 1, 2 if quick else 4, 5.0 if quick else 25.0)
    ray = None
    if not quick and importlib.util.find_spec("ray") is not None:
        ray = bench_ray(25.0, 8, a3c2)
    batched = run_batched_bench(quick)
    physics_rtf = physics["realtime_factor"]
    return {
        **{k: v for k, v in batched.items() if k not in ("quick", "wall_s")},
        "quick": quick,
        "physics_only": physics,
        "env_static_pid": {**env, "ratio_to_physics": env["realtime_factor"] / physics_rtf},
        "env_eq1_static_pid": eq1,
        "env_rigid_body_static_pid": rigid,
        "gym_gain_tuning": gym,
        "batched_eq1": batched_eq1,
        "batched_rigid_body": batched_rigid,
        "controller_per_step": controllers,
        "train_a3c": {
            "workers_1_realtime_factor": a3c1["aggregate_realtime_factor"],
            "workers_2_realtime_factor": a3c2["aggregate_realtime_factor"],
            "workers_2_per_worker_realtime_factor": a3c2["per_worker_realtime_factor"],
            "scaling_2": a3c2["aggregate_realtime_factor"] / a3c1["aggregate_realtime_factor"],
            "workers_1_end_to_end_realtime_factor": a3c1["end_to_end_realtime_factor"],
            "workers_2_end_to_end_realtime_factor": a3c2["end_to_end_realtime_factor"],
        },
        "train_a2c": {
            "realtime_factor": a2c["per_worker_realtime_factor"],
            "end_to_end_realtime_factor": a2c["end_to_end_realtime_factor"],
        },
        "train_ray": ray,
        "wall_s": time.perf_counter() - t0,
    }


def _batched_rows(r: dict) -> list[list[str]]:
    rows = []
    for e, v in r["batched_physics"].items():
        ro, lo = v["rollout"], v["python_loop"]
        rows.append(
            [
                f"physics only, {e} vehicles, mujoco.rollout ({ro['cores']} cores)",
                f"loop over MjData {lo['efficiency']:.2f}",
                f"{ro['realtime_factor']:.0f}x vehicle-s/s",
                f"{ro['efficiency']:.2f} of cores x physics",
            ]
        )
    env = r["batched_env_static_pid"]
    for e, v in env["sizes"].items():
        rows.append(
            [
                f"static PID, square, batched env, E = {e} ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.0f}x vehicle-s/s",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    for e, v in env.get("one_core", {}).items():
        rows.append(
            [
                f"static PID, square, batched env, E = {e}, one thread",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.0f}x vehicle-s/s",
                f"{v['efficiency']:.2f} of physics",
            ]
        )
    prof = env.get("profile")
    if prof is not None:
        rows.append(
            [
                f"  per vehicle and step at E = {prof['num_envs']}",
                f"PID {prof['controller_us']:.1f} us, task {prof['task_us']:.1f} us",
                f"physics {prof['physics_us']:.1f} us",
                f"physics share {prof['physics_share']:.2f}",
            ]
        )
    for e, v in r["train_a2c_batched"].items():
        rows.append(
            [
                f"train A2C, E = {e} lockstep envs ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.1f}x",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    for e, v in r.get("train_a3c_batched", {}).items():
        rows.append(
            [
                f"train A3C, {v['workers']} workers x E = {e} envs ({v['cores']} cores)",
                f"physics {v['physics_realtime_factor']:.0f}x",
                f"{v['realtime_factor']:.1f}x",
                f"{v['efficiency']:.2f} of cores x physics",
            ]
        )
    for spec, v in r.get("matrix_batched", {}).items():
        rows.append(
            [
                f"matrix, {spec}, {v['episodes']} episodes of {v['episode_seconds']:g} s, one core",
                f"alone {v['alone_episodes_per_s']:.2f} episodes/s",
                f"batched {v['batched_episodes_per_s']:.2f} episodes/s",
                f"{v['ratio']:.2f}x alone",
            ]
        )
    v = r.get("frozen_batched")
    if v is not None:
        val = v["validation"]
        rows += [
            [
                f"frozen {v['controller']}, {v['episodes']} episodes of "
                f"{v['episode_seconds']:g} s, one batch",
                f"row by row {v['rows_episodes_per_s']:.2f} episodes/s",
                f"one agent {v['batched_episodes_per_s']:.2f} episodes/s",
                f"{v['ratio']:.2f}x row by row",
            ],
            [
                f"  one validation, {val['scenarios']} x {val['seconds']:g} s",
                f"one by one {val['one_by_one_s']:.1f} s",
                f"one batch {val['batched_s']:.1f} s",
                f"{val['ratio']:.2f}x faster",
            ],
        ]
    v = r["gym_vector"]
    rows.append(
        [
            f"GainTuning-v0, {v['num_envs']} envs, native VectorEnv",
            f"AsyncVectorEnv {v['async_realtime_factor']:.0f}x",
            f"{v['realtime_factor']:.0f}x vehicle-s/s",
            f"{v['ratio_to_async']:.2f} of async",
        ]
    )
    return rows


def format_bench(r: dict) -> str:
    from mjpid.files import format_table

    if "physics_only" not in r:  # --only batched
        return (
            format_table(_batched_rows(r), ["what", "rate", "real-time factor", "ratio"])
            + f"\n({r['wall_s']:.0f} s, A B A B with the one-core physics, median of ratios)"
        )
    p = r["physics_only"]
    rows = [
        [
            "physics only (mj_step, scene)",
            f"{p['steps_per_s']:,.0f} steps/s",
            f"{p['realtime_factor']:.0f}x",
            "1.00",
        ],
        [
            "static PID, square, dm_control env",
            "",
            f"{r['env_static_pid']['realtime_factor']:.0f}x",
            f"{r['env_static_pid']['ratio_to_physics']:.2f}",
        ],
        [
            "static PID, square, Eq. 1 env",
            "",
            f"{r['env_eq1_static_pid']['realtime_factor']:.1f}x",
            "",
        ],
        [
            "static PID, square, rigid-body env",
            "",
            f"{r['env_rigid_body_static_pid']['realtime_factor']:.1f}x",
            "",
        ],
        [
            "static PID through Gymnasium GainTuning-v0",
            f"dm_env {r['gym_gain_tuning']['dm_env_realtime_factor']:.0f}x",
            f"{r['gym_gain_tuning']['realtime_factor']:.0f}x",
            f"{r['gym_gain_tuning']['ratio_to_dm_env']:.2f} of dm_env",
        ],
    ]
    for name, key in (("Eq. 1", "batched_eq1"), ("rigid body", "batched_rigid_body")):
        for n, v in r[key].items():
            rows.append(
                [
                    f"{name} model, {n} vehicles at once",
                    "",
                    f"{v['vehicle_realtime_factor']:.0f}x vehicle-s/s",
                    f"{v['vehicle_realtime_factor'] / p['realtime_factor']:.2f}",
                ]
            )
    c = r["controller_per_step"]
    rows += [
        ["static PID, per control step", f"{c['static_pid_us']:.1f} us", "", ""],
        ["adaptive PID forward, per step", f"{c['adaptive_forward_us']:.1f} us", "", ""],
        [
            f"adaptive PID + update every {c['rollout_length']}, per step",
            f"{c['adaptive_learning_us']:.1f} us",
            "",
            "",
        ],
    ]
    a3c, a2c = r["train_a3c"], r["train_a2c"]
    rows += [
        ["train A3C, 1 worker", "", f"{a3c['workers_1_realtime_factor']:.1f}x", ""],
        [
            "train A3C, 2 workers (aggregate)",
            f"{a3c['workers_2_per_worker_realtime_factor']:.1f}x per worker",
            f"{a3c['workers_2_realtime_factor']:.1f}x",
            f"scaling {a3c['scaling_2']:.2f}",
        ],
        ["train A2C, 1 environment", "", f"{a2c['realtime_factor']:.1f}x", ""],
    ]
    rows += _batched_rows(r)
    ray = r.get("train_ray")
    if ray is not None:
        ps = ray["parameter_server"]
        rows += [
            [
                "train A3C on Ray, 2 worker actors (aggregate)",
                f"{ray['workers_2_per_worker_realtime_factor']:.1f}x per worker",
                f"{ray['workers_2_realtime_factor']:.1f}x",
                f"{ray['per_worker_ratio_to_mp']:.2f} of mp per worker",
            ],
            [
                f"Ray parameter server, {ps['echo_workers']} echo workers, no env",
                f"{ps['ray_updates_per_s']:,.0f} updates/s",
                f"in process {ps['in_process_updates_per_s']:,.0f}/s",
                f"saturates at ~{ray['saturation_workers']:.0f} workers",
            ],
            [
                "Ray, one update's messages",
                f"{ps['gradient_bytes']:,} + {ps['weights_bytes']:,} B",
                f"{ray['per_worker_updates_per_s']:.0f} updates/s per worker",
                "",
            ],
        ]
    return (
        format_table(rows, ["what", "rate", "real-time factor", "ratio"])
        + f"\n({r['wall_s']:.0f} s, median of repetitions)"
    )
