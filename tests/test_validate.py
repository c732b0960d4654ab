"""The validation checks as regression tests, with the bounds measured on the reference model.

Measured (mjpid validate, seed 0, this repository's model): mixer round trip 1.8e-15,
actuator wrench 4.4e-15, hover drift 0, MuJoCo vs rigid body 1.1e-13 m / 2.9e-14 rad.
"""

from __future__ import annotations

import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from mjpid.apps.validate import ValidationConfig, run_validation
from mjpid.apps.validate_checks import (
    check_actuator_wrench,
    check_hover,
    check_mixer,
    check_rigid_body,
)
from mjpid.apps.validate_eq1 import check_eq1
from mjpid.paths import DEFAULT_MODEL
from mjpid.sim.vehicle import load_model

from .docs_keys import documented_keys, missing_keys
from .mjcf_factory import write_quadrotor


def test_mixer_round_trip(reference):
    _, p, _ = reference
    r = check_mixer(p, np.random.default_rng(0), 1000)
    assert r["roundtrip_max_err"] < 1e-12  # measured 1.8e-15
    assert r["omega_form_max_err"] < 1e-12
    assert r["hover_torque_Nm"] == [0.0, 0.0, 0.0]


def test_actuator_wrench_matches_eq2(reference):
    model, p, layout = reference
    r = check_actuator_wrench(model, layout, p, np.random.default_rng(0), 300)
    assert r["max_err"] < 1e-12  # measured 4.4e-15


def test_hover_keyframe_holds(reference):
    model, p, layout = reference
    r = check_hover(model, layout, p, 5.0)
    assert r["keyframe"]
    assert r["max_drift_m"] < 1e-12  # measured 0.0


def test_mujoco_agrees_with_the_rigid_body_to_round_off(reference):
    model, p, _ = reference
    r = check_rigid_body(model, p, np.random.default_rng(0), 2.0, 0.1, 0.01)
    assert r["max_pos_err_m"] < 1e-10  # measured 1.1e-13 m
    assert r["max_att_err_rad"] < 1e-10  # measured 3.0e-14 rad


# Measured MuJoCo vs Eq. 1 (2 s manoeuvre): tilt deg -> (max pos err m, max att err rad)
EQ1_MEASURED = {
    2.0: (0.02355, 0.004463),
    5.0: (0.1512, 0.02698),
    10.0: (0.6283, 0.1010),
    20.0: (2.627, 0.3344),
    30.0: (5.844, 0.5965),
}


def test_eq1_error_grows_with_tilt_as_measured(reference):
    model, p, _ = reference
    r = check_eq1(model, p, 2.0, 0.01, tuple(EQ1_MEASURED))
    for case in r["cases"]:
        pos, att = EQ1_MEASURED[case["tilt_amplitude_deg"]]
        # Regression both ways: the simplification's error must neither grow nor vanish.
        assert case["max_pos_err_m"] == pytest.approx(pos, rel=0.01)
        assert case["max_att_err_rad"] == pytest.approx(att, rel=0.01)
        assert not case["saturated"]
    # Second order in the tilt amplitude (measured p = 2.04 position, 1.82 attitude).
    assert 1.8 < r["growth_exponent"]["max_pos_err_m"] < 2.3
    assert 1.6 < r["growth_exponent"]["max_att_err_rad"] < 2.1


def test_second_model_validates_unchanged(heavy_model_path):
    config = ValidationConfig(samples=100, hover_seconds=1.0, tilts_deg=(5.0, 20.0))
    # Open loop only: the closed-loop flights (the reference model's, in the CLI test) add
    # a 100 s square and a step on three backends and nothing this test checks.
    r = run_validation(heavy_model_path, config, closed_loop=False)
    assert r["params"]["mass_kg"] == 1.2
    assert r["actuator_wrench"]["max_err"] < 1e-12
    assert r["mujoco_vs_rigid_body"]["max_pos_err_m"] < 1e-10
    assert r["mujoco_vs_rigid_body"]["max_att_err_rad"] < 1e-10
    assert r["hover"]["max_drift_m"] < 1e-12


def test_noisy_controls_for_one_second_raise_no_mujoco_warning(reference):
    model, p, _ = reference
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(3)
    for _ in range(100):
        data.ctrl[:] = p.hover_thrust * (1 + 0.3 * rng.uniform(-1, 1, 4))
        mujoco.mj_step(model, data, 10)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos)) and data.time == pytest.approx(1.0)


def _mjpid(*args):
    return subprocess.run(
        [sys.executable, "-m", "mjpid.cli", *args], capture_output=True, text=True
    )


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_cli_validate_writes_the_documented_keys_and_passes(tmp_path):
    out = tmp_path / "out.json"
    plot = tmp_path / "v.png"
    proc = _mjpid("validate", "--json", str(out), "--plot", str(plot))
    assert proc.returncode == 0, proc.stderr
    assert "MuJoCo vs rigid body" in proc.stdout
    assert "validate: all checks passed" in proc.stdout
    r = json.loads(out.read_text())
    assert missing_keys(r, documented_keys("validate")) == []
    assert r["passed"] is True and r["failed"] == []
    for check in ("lift", "physics_step", "mixer", "actuator_wrench", "hover"):
        assert r[check]["passed"] is True and "tolerance" in r[check]
    for check in ("mujoco_vs_rigid_body", "mujoco_vs_eq1", "closed_loop"):
        assert r[check]["passed"] is True
    assert r["mixer"]["roundtrip_max_err"] < 1e-12
    assert r["actuator_wrench"]["max_err"] < 1e-12
    assert r["hover"]["max_drift_m"] < 1e-12
    rb = r["mujoco_vs_rigid_body"]
    assert rb["seconds"] == 2.0 and rb["max_pos_err_m"] < 1e-9 and rb["max_att_err_rad"] < 1e-9
    for case in r["mujoco_vs_eq1"]["cases"]:
        assert set(case) >= {"tilt_amplitude_deg", "max_pos_err_m", "max_att_err_rad"}
    assert plot.stat().st_size > 10_000


def test_cli_validate_missing_model_is_one_line(tmp_path):
    proc = _mjpid("validate", "--model", str(tmp_path / "does-not-exist.xml"))
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "not found" in lines[0]
    assert proc.stdout == ""


def test_default_model_path_exists():
    _, p, _ = load_model(DEFAULT_MODEL)
    assert p.mass > 0


@pytest.mark.slow  # > 10 s: make test-slow (CI runs it)
def test_closed_loop_models_agree_as_measured():
    from mjpid.apps.validate_checks import check_closed_loop

    square = check_closed_loop(DEFAULT_MODEL, "square")
    # Measured: MuJoCo vs Eq. 1 2.9e-7 m / 1.4e-6 rad (one axis tilts at a time, yaw held at
    # 0: Eq. 1 is nearly exact; 3.6e-7 m / 1.1e-6 rad with the 2-DOF PID); MuJoCo vs rigid
    # body 2.2e-13 m / 3.9e-13 rad.
    assert 1e-8 < square["max_pos_diff_m"] < 1e-6
    assert 1e-7 < square["max_att_diff_rad"] < 5e-6
    assert square["rigid_body"]["max_pos_diff_m"] < 1e-10
    assert square["rigid_body"]["max_att_diff_rad"] < 1e-10
    # The diagonal 3-D step tilts roll and pitch together: measured 1.15e-2 m / 9.56e-2 rad
    # with the 2-DOF static PID, whose tilt overshoots to 33 deg (9.1e-3 m / 5.7e-2 rad
    # with pid_band).
    step = check_closed_loop(DEFAULT_MODEL, "step")
    assert step["max_pos_diff_m"] == pytest.approx(1.15e-2, rel=0.02)
    assert step["max_att_diff_rad"] == pytest.approx(9.56e-2, rel=0.02)


@pytest.mark.parametrize(
    ("variant", "failed"),
    [
        # Rotors that give 63 % of the weight: it falls (the hover drift shows it) and the
        # static PID cannot fly the square.
        ({"mass": 1.0, "thrust_max": 9.81 * 0.63 / 4}, {"lift", "hover", "closed_loop"}),
        # A 0.5 s physics step cannot be stepped at the 100 Hz control period.
        ({"timestep": 0.5}, {"physics_step", "closed_loop"}),
    ],
)
def test_validate_fails_with_exit_status_1_naming_the_failed_checks(tmp_path, cli, variant, failed):
    model = write_quadrotor(tmp_path / "m.xml", **variant)
    out = tmp_path / "out.json"
    proc = cli("validate", "--model", str(model), "--json", str(out))
    assert proc.returncode == 1, proc.stderr
    r = json.loads(out.read_text())
    assert r["passed"] is False
    assert failed <= set(r["failed"])
    assert all(r[name]["passed"] is False for name in failed)
    assert r["mixer"]["passed"] and r["actuator_wrench"]["passed"]  # these still hold
    (verdict,) = [line for line in proc.stdout.splitlines() if line.startswith("validate: ")]
    assert verdict.startswith("validate: FAILED: ") and all(name in verdict for name in failed)


# --------------------------------------------------------------------------------------
# Two verdicts: the vehicle's own checks decide; Eq. 1 is reported, required only of the
# reference vehicle (or with --require-eq1).

#: An X2-like vehicle as Menagerie's corrected Skydio X2 is: products of inertia and a
#: centre of mass off the body origin (a sound vehicle that the paper's Eq. 1 does not fit).
X2_LIKE = {
    "fullinertia": (0.01, 0.012, 0.02, 0.0008, 0.0003, -0.0002),
    "com": (0.01, -0.006, 0.004),
}


def test_only_the_bundled_quadrotor_is_the_reference_vehicle():
    from mjpid.apps.validate_eq1 import is_eq1_reference
    from mjpid.paths import DEFAULT_SCENE, MODELS_DIR

    assert is_eq1_reference(load_model(DEFAULT_MODEL)[0])
    assert is_eq1_reference(load_model(DEFAULT_SCENE)[0])  # the scene includes it
    for other in ("quadrotor_x.xml", "hexarotor.xml"):
        assert not is_eq1_reference(load_model(MODELS_DIR / other)[0])


def test_a_centre_of_mass_offset_alone_barely_changes_the_eq1_comparison(tmp_path):
    """What eq1_departures says of com_offset, measured: the same sweep with and without
    (measured: 0.3 % apart; the rotor arms about the centre of mass change the thrusts)."""
    sweeps = []
    for name, kwargs in (("plain", {}), ("com", {"com": X2_LIKE["com"]})):
        model, params, _ = load_model(write_quadrotor(tmp_path / f"{name}.xml", **kwargs))
        sweeps.append(check_eq1(model, params, 1.0, 0.01, (5.0, 20.0))["cases"])
    for plain, com in zip(*sweeps, strict=True):
        assert com["max_pos_err_m"] == pytest.approx(plain["max_pos_err_m"], rel=1e-2)
        assert com["max_att_err_rad"] == pytest.approx(plain["max_att_err_rad"], rel=1e-2)


def test_a_sound_x2_like_vehicle_validates_with_the_eq1_departures_explained(tmp_path, cli):
    model = write_quadrotor(tmp_path / "x2.xml", **X2_LIKE)
    out = tmp_path / "out.json"
    proc = cli("validate", "--model", str(model), "--json", str(out), "--skip-closed-loop")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(out.read_text())
    documented = [k for k in documented_keys("validate") if not k.startswith("closed_loop")]
    assert missing_keys(r, documented) == []
    assert r["passed"] is True and r["vehicle_passed"] is True and r["failed"] == []
    eq1 = r["eq1"]
    assert eq1["reference_vehicle"] is False and eq1["required"] is False
    assert eq1["passed"] is False and eq1["failed"] == ["mujoco_vs_eq1"]
    assert r["mujoco_vs_eq1"]["passed"] is False  # still measured, and reported as failing
    assert eq1["explained"] is True
    found = {d["kind"]: d for d in eq1["departures"]}
    assert found["off_diagonal_inertia"]["applies"]
    assert found["off_diagonal_inertia"]["value"] == pytest.approx(8e-4)
    assert found["off_diagonal_inertia"]["relative"] == pytest.approx(8e-4 / 0.01)
    assert found["com_offset"]["applies"]
    assert found["com_offset"]["value"] == pytest.approx(np.linalg.norm(X2_LIKE["com"]))
    assert found["tilt_amplitude"]["value"] == 30.0
    text = proc.stdout
    assert "Eq. 1 does not fit this vehicle (mujoco_vs_eq1)" in text
    assert "off-diagonal inertia: largest |J_ij| 0.0008 kg m^2 (8.0% of the smallest" in text
    assert "centre of mass 0.0123 m off the body origin" in text
    assert "the off-diagonal inertia accounts for it" in text
    assert text.strip().splitlines()[-3].startswith("validate: the vehicle's checks passed")
    # Asked for, Eq. 1 decides.
    required = run_validation(model, QUICK_CONFIG, closed_loop=False, require_eq1=True)
    assert required["passed"] is False and required["failed"] == ["mujoco_vs_eq1"]
    assert required["eq1"]["required_by"] == "--require-eq1"


#: Smaller experiments where only the verdict logic is under test.
QUICK_CONFIG = ValidationConfig(samples=50, hover_seconds=0.5, rigid_body_seconds=0.5)


def test_the_reference_vehicle_fails_where_eq1_and_mujoco_disagree(tmp_path, cli):
    # A broken reference: products of inertia Eq. 1 cannot hold (as if the paper's model
    # were edited wrongly); its vehicle checks still pass.
    broken = write_quadrotor(tmp_path / "broken.xml", eq1_reference=True, **X2_LIKE)
    out = tmp_path / "out.json"
    proc = cli("validate", "--model", str(broken), "--json", str(out), "--skip-closed-loop")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    r = json.loads(out.read_text())
    assert r["vehicle_passed"] is True and r["passed"] is False
    assert r["failed"] == ["mujoco_vs_eq1"]
    assert r["eq1"]["reference_vehicle"] is True and r["eq1"]["required_by"] == "reference vehicle"
    assert "validate: FAILED: mujoco_vs_eq1" in proc.stdout
    # The same reference, sound: passes (Eq. 1 fits a diagonal, centred vehicle).
    sound = run_validation(
        write_quadrotor(tmp_path / "sound.xml", eq1_reference=True), QUICK_CONFIG, closed_loop=False
    )
    assert sound["passed"] is True and sound["eq1"]["passed"] is True


@pytest.mark.slow
def test_an_x2_like_vehicle_flies_the_closed_loop_and_passes(tmp_path):
    model = write_quadrotor(tmp_path / "x2.xml", **X2_LIKE)
    out = tmp_path / "out.json"
    proc = _mjpid("validate", "--model", str(model), "--json", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads(out.read_text())
    assert missing_keys(r, documented_keys("validate")) == []
    cl = r["closed_loop"]
    assert cl["passed"] is True  # MuJoCo and the rigid body fly it, agreeing to round-off
    assert cl["rigid_body"]["max_pos_diff_m"] < 1e-9
    # Measured: MuJoCo vs Eq. 1 on the square 5.8e-3 m / 2.4e-2 rad (> 1e-2 rad).
    assert cl["eq1_passed"] is False and r["eq1"]["failed"] == ["mujoco_vs_eq1", "closed_loop_eq1"]
