"""Any MJCF multirotor: the allocation B read from the model (x frame, hexarotor, a
centre of mass off the origin, a full inertia tensor), models without b and d, MuJoCo's
Euler integrator, forces the analytic models lack, the arena around a vehicle, and the
bundled vehicles validated and flown."""

from __future__ import annotations

import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from mjpid.apps.validate import ValidationConfig, run_validation
from mjpid.apps.validate_checks import check_mixer, check_rigid_body
from mjpid.control import CascadePID
from mjpid.errors import ModelError
from mjpid.eval.rollout import run_episode
from mjpid.paths import DEFAULT_SCENE, MODELS_DIR
from mjpid.sim.mixer import Mixer
from mjpid.sim.scene import load_scene
from mjpid.sim.state import QuadState
from mjpid.sim.vehicle import load_model
from mjpid.tasks import load

from .mjcf_factory import write_quadrotor

X_MODEL = MODELS_DIR / "quadrotor_x.xml"
HEX_MODEL = MODELS_DIR / "hexarotor.xml"
HEX_XY = tuple(
    (math.cos(math.radians(a)), math.sin(math.radians(a))) for a in (0, -60, -120, 180, 120, 60)
)
#: Short validation: every check, small samples and horizons (the fast suite).
QUICK = ValidationConfig(samples=100, hover_seconds=1.0, rigid_body_seconds=0.5, eq1_seconds=1.0)


def test_x_frame_allocation_by_hand():
    p = load_model(X_MODEL)[1]
    a, k = 0.23 / math.sqrt(2), 7.5e-7 / 3.13e-5
    expected = [[1, 1, 1, 1], [a, -a, -a, a], [-a, -a, a, a], [-k, k, -k, k]]
    np.testing.assert_allclose(p.allocation, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(p.hover_thrust, 0.65 * 9.81 / 4, rtol=1e-14)


def test_hexarotor_allocation_by_hand_and_its_mixer():
    p = load_model(HEX_MODEL)[1]
    assert p.n_rotors == 6
    xy = 0.05 * np.array(HEX_XY)
    signs = np.array([-1, 1, -1, 1, -1, 1])
    # tau = r x (0, 0, f): (y f, -x f, 0), plus the yaw reaction +-(d/b) f.
    expected = np.vstack([np.ones(6), xy[:, 1], -xy[:, 0], 0.006 * signs])
    np.testing.assert_allclose(p.allocation, expected, rtol=1e-9, atol=1e-12)
    mixer = Mixer(p)
    np.testing.assert_allclose(p.hover_thrust, 0.036 * 9.81 / 6, rtol=1e-12)
    u = np.array([0.036 * 9.81, 1e-3, -1e-3, 2e-4])
    out = mixer.mix(u)
    assert not out.saturated[0]
    np.testing.assert_allclose(mixer.inputs(out.thrusts[0]), u, atol=1e-15)
    # Beyond the rotors: thrust kept, roll:pitch direction kept, every rotor in range.
    big = np.array([0.036 * 9.81, 0.02, 0.01, 0.0])
    out = mixer.mix(big)
    f = out.thrusts[0]
    assert out.saturated[0] and f.min() >= 0.0 and f.max() <= 0.13
    got = mixer.inputs(f)
    assert got[0] == pytest.approx(big[0]) and got[1] / got[2] == pytest.approx(2.0)


def test_a_model_without_b_and_d_flies_on_thrusts_alone(tmp_path):
    path = write_quadrotor(tmp_path / "nobd.xml", numerics=())
    _, p, _ = load_model(path)
    assert not p.has_rotor_speeds and p.omega_max is None and p.hover_omega is None
    with pytest.raises(ModelError, match="rotor speeds are unknown"):
        p.rotor_speeds(p.hover_thrust)
    report = check_mixer(p, np.random.default_rng(0), 50)
    assert report["rotor_speeds"] == "unknown" and report["omega_form_max_err"] is None
    assert report["roundtrip_max_err"] < 1e-12
    # the yaw reaction comes from the gear alone: d/b = 1e-6 / 4e-5 = 0.025 m
    np.testing.assert_allclose(p.allocation[3], 0.025 * np.array([-1, 1, -1, 1]), rtol=1e-12)
    env = load("hover", seed=0, model_path=path, time_limit=2.0)
    episode = run_episode(env, CascadePID(p, dt=env.control_timestep()))
    assert episode.termination == "time_limit"


def _offset_model(tmp_path, **kwargs):
    return write_quadrotor(
        tmp_path / "offset.xml",
        com=(0.03, -0.02, -0.04),
        fullinertia=(0.011, 0.012, 0.02, 0.001, -0.0005, 0.0008),
        **kwargs,
    )


def test_com_off_the_origin_gives_torques_about_it(tmp_path):
    model, p, _ = load_model(_offset_model(tmp_path))
    np.testing.assert_allclose(p.com, [0.03, -0.02, -0.04], atol=1e-15)
    # Hover: unequal thrusts whose torque about the centre of mass is zero; MuJoCo holds
    # the vehicle still with them.
    f = p.hover_thrust
    assert f.std() > 0.01
    np.testing.assert_allclose(p.allocation @ f, [p.mass * p.gravity, 0, 0, 0], atol=1e-12)
    data = mujoco.MjData(model)
    data.ctrl[:] = f
    mujoco.mj_step(model, data, 500)
    np.testing.assert_allclose(data.qvel, 0.0, atol=1e-10)


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_mujoco_and_rigid_body_agree_to_round_off(tmp_path, integrator):
    # Centre of mass off the origin, full inertia tensor, either integrator.
    model, p, _ = load_model(_offset_model(tmp_path, integrator=integrator))
    assert p.integrator == integrator.upper()
    r = check_rigid_body(model, p, np.random.default_rng(0), 1.0, 0.2, 0.01)
    assert r["max_pos_err_m"] < 1e-10 and r["max_att_err_rad"] < 1e-10
    assert r["max_vel_err_m_s"] < 1e-9


def test_euler_model_validates_and_flies(tmp_path):
    path = write_quadrotor(tmp_path / "euler.xml", integrator="Euler", numerics=())
    report = run_validation(path, QUICK, closed_loop=False)
    assert report["passed"], report["failed"]
    assert report["mujoco_vs_rigid_body"]["max_pos_err_m"] < 1e-9


@pytest.mark.parametrize("path", [X_MODEL, HEX_MODEL], ids=["x", "hexarotor"])
def test_bundled_vehicles_validate(path):
    report = run_validation(path, QUICK, closed_loop=False)
    assert report["passed"], report["failed"]
    rb = report["mujoco_vs_rigid_body"]
    assert max(rb["max_pos_err_m"], rb["max_att_err_rad"]) <= 1e-9
    assert report["hover"]["max_drift_m"] < 1e-9  # the hover keyframe holds


@pytest.mark.parametrize("path", [X_MODEL, HEX_MODEL], ids=["x", "hexarotor"])
def test_bundled_vehicles_fly_a_diagonal_step(path):
    # A vehicle alone: flown in the arena. The diagonal 3-D step tilts roll and pitch
    # together; 4 s settle it.
    env = load("step", seed=0, model_path=path, time_limit=4.0)
    episode = run_episode(env, CascadePID(env.physics.params, dt=env.control_timestep()))
    assert episode.termination == "time_limit"
    traj = episode.trajectory
    assert np.linalg.norm(traj.reference_position[-1] - traj.reference_position[0]) > 0.5
    np.testing.assert_allclose(traj.position[-1], traj.reference_position[-1], atol=0.03)


def test_gains_follow_mass_and_inertia():
    # Same accelerations asked of both: the wrench scales with m and J, no arm length.
    obs = {"euler": np.zeros(3)}
    accel = np.array([2.0, -1.0, 0.5, 1.0])
    for path in (DEFAULT_SCENE, HEX_MODEL):
        p = load_model(path)[1]
        u = CascadePID(p).commands_to_inputs(accel, obs)
        np.testing.assert_allclose(u[1:], p.inertia * accel[:3], rtol=1e-15)
        assert u[0] == pytest.approx(p.mass * (p.gravity + 1.0), rel=1e-15)


def test_air_is_reported_and_switched_off_for_the_comparisons(tmp_path):
    path = write_quadrotor(tmp_path / "air.xml", option='density="1.2" viscosity="1.8e-5"')
    report = run_validation(path, QUICK, closed_loop=False)
    extra = report["extra_forces"]
    assert extra["present"] == ["air"] and extra["compared_without"]
    assert extra["max_pos_effect_m"] > 1e-6 and extra["max_passive_force"] > 0.0
    assert report["passed"], report["failed"]  # compared without the air


def test_a_vehicle_alone_is_flown_in_the_arena(tmp_path):
    scene = load_scene(MODELS_DIR / "quadrotor.xml")
    names = {mujoco.mj_id2name(scene, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(scene.ncam)}
    assert {"arena/overview", "arena/top", "track", "chase"} <= names
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_GEOM, "arena/floor") >= 0
    # The same vehicle as models/scene.xml: the same motion, bit for bit.
    reference = load_scene(DEFAULT_SCENE)
    runs = []
    for m in (scene, reference):
        data = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, data, 0)
        data.ctrl[:] += [0.1, 0.0, 0.05, 0.0]
        mujoco.mj_step(m, data, 300)
        runs.append(data.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    # A vehicle with no camera of its own gets a "track" camera.
    bare = load_scene(write_quadrotor(tmp_path / "bare.xml"))
    assert mujoco.mj_name2id(bare, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0


def test_eval_flies_a_vehicle_and_refuses_an_unflyable_one(tmp_path):
    def mjpid(*args):
        return subprocess.run(
            [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True
        )

    proc = mjpid("eval", "--task", "hover", "--model", str(HEX_MODEL), "--seconds", "1")
    assert proc.returncode == 0, proc.stderr
    assert "termination" in proc.stdout and "time_limit" in proc.stdout
    bad = write_quadrotor(tmp_path / "bad.xml", site_euler=[(0, 0.3, 0)] * 4)
    proc = mjpid("eval", "--model", str(bad), "--seconds", "1")
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert line.startswith("mjpid eval: error:") and "common thrust axis" in line
    assert "\n" not in line


def test_initial_state_conversion_with_offset_in_eq1(tmp_path):
    # Eq. 1 integrates the centre of mass; its QuadState (body origin) converts exactly.
    from mjpid.sim.eq1 import Eq1Model

    p = load_model(_offset_model(tmp_path))[1]
    eq1 = Eq1Model(p)
    s = QuadState.from_euler([0.1, 0.2, 1.0], [0.3, -0.1, 0.2], [0.2, -0.1, 0.4], [0.5, 0.1, -0.3])
    back = eq1.to_state(eq1.from_state(s))
    for a, b in ((back.position, s.position), (back.velocity, s.velocity)):
        np.testing.assert_allclose(a, b, atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("path", [X_MODEL, HEX_MODEL], ids=["x", "hexarotor"])
def test_bundled_vehicles_fly_the_whole_square(path):
    env = load("square", seed=0, model_path=path)
    episode = run_episode(env, CascadePID(env.physics.params, dt=env.control_timestep()))
    assert episode.termination == "time_limit"
    err = np.linalg.norm(
        episode.trajectory.position - episode.trajectory.reference_position, axis=1
    )
    assert np.sqrt(np.mean(err**2)) < 0.6  # m; the reference vehicle: 0.41


def test_payload_mass_properties_start_from_the_vehicles_own(tmp_path):
    # A scenario's payloads add to the vehicle's own centre of mass and full tensor.
    from mjpid.tasks import scenarios as sc

    p = load_model(_offset_model(tmp_path))[1]
    props = sc.mass_properties(p, [], 1.0)
    np.testing.assert_allclose(props.com, p.com, atol=1e-15)
    np.testing.assert_allclose(
        np.sort(props.inertia), np.linalg.eigvalsh(p.inertia_tensor), rtol=1e-12
    )


def test_eval_of_a_run_flies_the_vehicle_it_was_trained_on(tmp_path, capsys):
    import json
    import shutil

    from mjpid import cli
    from mjpid.apps.controllers import vehicle_for

    vehicle = tmp_path / "hexarotor.xml"
    shutil.copy(MODELS_DIR / "hexarotor.xml", vehicle)
    run = tmp_path / "run"
    train = ["train", "--algo", "a2c", "--workers", "1", "--episodes", "1", "--seconds", "0.3"]
    assert cli.main([*train, "--model", str(vehicle), "--out", str(run), "--quiet"]) == 0
    assert vehicle_for(str(run)) == vehicle  # the run's own vehicle, not the bundled scene
    assert vehicle_for("pid") == DEFAULT_SCENE
    assert vehicle_for(str(run), model=DEFAULT_SCENE) == DEFAULT_SCENE  # --model wins
    out = tmp_path / "eval.json"
    flight = ["eval", "--task", "hover", "--controller", str(run), "--seconds", "0.3"]
    assert cli.main([*flight, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["model"] == str(vehicle)
    vehicle.unlink()
    capsys.readouterr()
    assert cli.main(flight) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"was trained on {vehicle}, which is not there" in err
