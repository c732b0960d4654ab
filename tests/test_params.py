"""Parameters come from the MJCF: equal to the documented table, validated, named."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from mjpid.errors import ModelError
from mjpid.paths import DEFAULT_MODEL, DEFAULT_SCENE, MODELS_DIR
from mjpid.sim.vehicle import load_model

from .mjcf_factory import write_quadrotor


def readme_table() -> dict[str, float]:
    """symbol -> value from the parameter table in models/README.md."""
    text = (MODELS_DIR / "README.md").read_text()
    rows = re.findall(r"^\| (\S+) \| [^|]+ \| ([0-9.e+-]+) \| [^|]+ \|", text, flags=re.M)
    return {symbol: float(value) for symbol, value in rows}


def test_params_equal_the_readme_table(reference):
    _, p, _ = reference
    table = readme_table()
    assert set(table) == {"m", "Jx", "Jy", "Jz", "l", "b", "d", "g", "Ω_max", "h"}
    assert p.mass == pytest.approx(table["m"], rel=1e-12)
    assert p.inertia == pytest.approx([table["Jx"], table["Jy"], table["Jz"]], rel=1e-12)
    assert p.arm_length == pytest.approx(table["l"], rel=1e-12)
    assert p.thrust_coefficient == pytest.approx(table["b"], rel=1e-12)
    assert p.torque_coefficient == pytest.approx(table["d"], rel=1e-12)
    assert p.gravity == pytest.approx(table["g"], rel=1e-12)
    assert p.omega_max == pytest.approx(table["Ω_max"], rel=1e-9)
    assert p.timestep == pytest.approx(table["h"], rel=1e-12)
    assert p.integrator == "RK4"


def test_derived_quantities_by_hand(reference):
    _, p, _ = reference
    # sqrt(0.65 * 9.81 / (4 * 3.13e-5)) = 225.68 rad/s; 4 * 3.83425 / 6.3765 = 2.405
    assert p.hover_omega == pytest.approx(225.6779, abs=1e-3)
    assert p.thrust_to_weight == pytest.approx(2.40524, abs=1e-4)
    assert 2.0 <= p.thrust_to_weight <= 4.0
    assert p.drag_ratio == pytest.approx(0.0239617, rel=1e-5)
    assert p.ground_clearance == pytest.approx(0.06)


def test_hover_keyframe_is_mg_over_4(reference):
    model, p, _ = reference
    import mujoco

    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "hover")
    assert key >= 0
    np.testing.assert_allclose(model.key_ctrl[key], p.mass * p.gravity / 4.0, rtol=1e-12)


@pytest.mark.parametrize("path", [DEFAULT_MODEL, DEFAULT_SCENE], ids=["quadrotor", "scene"])
def test_every_mjcf_element_is_named(path):
    named = {
        "body", "geom", "site", "joint", "freejoint", "camera", "light", "general", "motor",
        "numeric", "key", "material", "texture", "mesh",
    }  # fmt: skip
    root = ET.parse(path).getroot()
    for defaults in root.findall("default"):  # class templates, not elements
        root.remove(defaults)
    unnamed = [el.tag for el in root.iter() if el.tag in named and not el.get("name")]
    assert unnamed == []
    assert root.get("model")


def test_scene_holds_the_same_vehicle(reference):
    _, p, _ = reference
    _, q, layout = load_model(DEFAULT_SCENE)
    assert q.mass == p.mass and q.arm_length == p.arm_length
    assert np.array_equal(q.inertia, p.inertia)
    assert layout.actuator_names == ("thrust1", "thrust2", "thrust3", "thrust4")


def test_a_second_model_loads_unchanged(heavy_model_path):
    _, p, _ = load_model(heavy_model_path)
    assert p.mass == 1.2 and p.arm_length == pytest.approx(0.3)
    assert p.inertia == pytest.approx([0.012, 0.014, 0.022])
    assert p.thrust_coefficient == 4.2e-5 and p.torque_coefficient == 9.0e-7
    assert np.all(p.thrust_max == 6.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"free_joint": False}, "free joint"),
        ({"n_actuators": 3}, "at least four thrust actuators"),
        ({"n_actuators": 1}, "has 1"),
        ({"numerics": ("torque_coefficient",)}, 'numeric name="thrust_coefficient"'),
        ({"numerics": ("thrust_coefficient",)}, 'numeric name="torque_coefficient"'),
        ({"yaw_signs": (1, 1, 1, 1)}, "rank < 4"),
        ({"rotor_xy": ((1, 0), (0.5, 0), (-0.5, 0), (-1, 0))}, "rank < 4"),
        ({"site_euler": [(0, 0, 0), (0.2, 0, 0), (0, 0, 0), (0, 0, 0)]}, "common thrust axis"),
        ({"site_euler": [(0, 3.14159265358979, 0)] * 4}, "body +z"),
    ],
    ids=[
        "no-free-joint",
        "three-actuators",
        "one-actuator",
        "no-b",
        "no-d",
        "no-yaw-authority",
        "rotors-on-a-line",
        "tilted-rotor",
        "thrust-down",
    ],
)
def test_bad_models_are_refused_with_a_message(tmp_path, kwargs, message):
    path = write_quadrotor(tmp_path / "bad.xml", **kwargs)
    with pytest.raises(ModelError, match=re.escape(message)):
        load_model(path)


def test_missing_and_malformed_files_are_refused(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        load_model(tmp_path / "does-not-exist.xml")
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match="cannot compile") as info:
        load_model(bad)
    assert "\n" not in str(info.value)
