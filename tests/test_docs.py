"""The docs stay true: the key checker that test_eval_cli, test_validate and test_bench use
against docs/json.md catches a missing key; nothing points outside the repository."""

from __future__ import annotations

import re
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


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces to -."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_links_between_the_docs_reach_a_file_and_heading():
    broken = []
    for doc in sorted((REPO / "docs").glob("*.md")):
        for target, anchor in re.findall(r"\]\(([\w./-]+\.md)(?:#([\w-]+))?\)", doc.read_text()):
            path = (doc.parent / target).resolve()
            if not path.is_file():
                broken.append(f"{doc.name}: {target}")
                continue
            headings = re.findall(r"^#+ (.+)$", path.read_text(), re.M)
            if anchor and anchor not in {_slug(h) for h in headings}:
                broken.append(f"{doc.name}: {target}#{anchor}")
    assert broken == []
    assert _slug("validate's two verdicts") == "validates-two-verdicts"
