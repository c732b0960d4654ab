"""The docs stay true: docs/json.md's key lists match what the commands write, and the
key checker itself catches a missing key."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from .docs_keys import documented_keys, missing_keys

REPO = Path(__file__).resolve().parents[1]


def test_the_key_checker_expands_braces_and_catches_what_is_missing():
    keys = documented_keys("eval")
    assert "rmse_m.xyz" in keys and "rmse_rad.roll" in keys and "termination" in keys
    report = {"a": {"b": 1}, "c": [{"d": 1}, {"d": 2}]}
    assert missing_keys(report, ["a.b", "c[].d"]) == []
    assert missing_keys(report, ["a.x", "c[].e", "z"]) == ["a.x", "c[].e", "z"]
    assert missing_keys({"c": []}, ["c[].d"]) == ["c[].d"]  # an empty list proves nothing


def test_eval_json_has_every_documented_key(tmp_path):
    out = tmp_path / "eval.json"
    proc = subprocess.run(
        [sys.executable, "-m", "mjpid", "eval", "--seconds", "3", "--json", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert missing_keys(json.loads(out.read_text()), documented_keys("eval")) == []


def test_nothing_in_the_repository_points_outside_it():
    # The repository stands alone: no code, doc or test names the design notes or
    # folders beside the checkout.
    pattern = re.compile(r"\.\./shared|DESIGN\.md")
    offenders = []
    for path in REPO.rglob("*"):
        parts = path.relative_to(REPO).parts
        if parts[0] in {".git", ".venv", "build", "out", "runs"} or "__pycache__" in parts:
            continue
        if path.is_file() and path.suffix in {".py", ".md", ".toml", ".json", ".xml", ""}:
            if path.name == "test_docs.py":
                continue
            text = path.read_text(errors="replace")
            if pattern.search(text):
                offenders.append(str(path.relative_to(REPO)))
    assert offenders == []
