"""The JSON keys docs/json.md promises, read from its `<!-- keys: NAME -->` blocks, and a
check that a command's real output has every one of them."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "json.md"


def documented_keys(command: str) -> list[str]:
    """Dotted key paths listed for `command`, braces expanded: `a.{b,c}` -> a.b, a.c."""
    text = DOC.read_text()
    match = re.search(rf"<!-- keys: {command} -->\n(.*?)<!-- end -->", text, re.S)
    assert match, f"docs/json.md has no key block for {command}"
    keys = []
    for item in re.findall(r"`([^`]+)`", match.group(1)):
        head, brace, tail = item.partition("{")
        if brace:
            keys += [head + name for name in tail.rstrip("}").split(",")]
        else:
            keys.append(item)
    return keys


def missing_keys(report: dict, keys: list[str]) -> list[str]:
    """The keys of `keys` that `report` lacks; `a[].b` means every item of list a has b."""
    return [key for key in keys if not _has(report, key.split("."))]


def _has(node, parts: list[str]) -> bool:
    if not parts:
        return True
    name, rest = parts[0], parts[1:]
    if name.endswith("[]"):
        items = node.get(name[:-2]) if isinstance(node, dict) else None
        return isinstance(items, list) and bool(items) and all(_has(i, rest) for i in items)
    return isinstance(node, dict) and name in node and _has(node[name], rest)
