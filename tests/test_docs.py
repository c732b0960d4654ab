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


DOC_FILES = sorted(
    [
        REPO / "README.md",
        REPO / "CHANGELOG.md",
        REPO / "models" / "README.md",
        *(REPO / "docs").rglob("*.md"),
        *(REPO / "mjpid").rglob("README.md"),
    ]
)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchors(path: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    headings = re.findall(r"^#+ (.+)$", path.read_text(), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


def test_every_relative_link_in_the_docs_resolves():
    broken = []
    for doc in DOC_FILES:
        for target in LINK.findall(doc.read_text()):
            if re.match(r"[a-z]+:", target):  # https:, mailto:
                continue
            file, _, anchor = target.partition("#")
            path = (doc.parent / file).resolve() if file else doc
            where = f"{doc.relative_to(REPO)} -> {target}"
            if not path.exists():
                broken.append(where)
            elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
                broken.append(f"{where} (no such heading)")
    assert broken == []


def test_the_link_checker_catches_a_broken_link_and_anchor(tmp_path):
    (tmp_path / "a.md").write_text(
        "# A title, here\n## validate's two verdicts\n[ok](a.md#a-title-here) [bad](b.md)\n"
    )
    assert {"a-title-here", "validates-two-verdicts"} <= _anchors(tmp_path / "a.md")
    assert LINK.findall((tmp_path / "a.md").read_text()) == ["a.md#a-title-here", "b.md"]


def test_every_mjpid_command_named_in_the_docs_exists():
    from mjpid.cli import COMMANDS

    unknown = set()
    for doc in DOC_FILES:
        for name in re.findall(r"`mjpid ([a-z][a-z0-9-]*)", doc.read_text()):
            if name not in COMMANDS:
                unknown.add(f"{doc.relative_to(REPO)}: mjpid {name}")
    assert unknown == set()


def test_the_readme_is_a_front_door():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    text = "\n".join(lines)
    assert "make demo" in text and "make test" in text and "docs/index.md" in text


def test_version_is_printed_and_in_the_changelog(capsys):
    import pytest

    from mjpid import __version__
    from mjpid.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"mjpid {__version__}"
    assert f"## [{__version__}]" in (REPO / "CHANGELOG.md").read_text()
