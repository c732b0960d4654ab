"""The package is laid out by layer (docs/architecture.md): no module imports from a layer above
its own. Checked on the source with `ast`, imports inside functions included."""

from __future__ import annotations

import ast
from pathlib import Path

import mjpid

PACKAGE = Path(mjpid.__file__).parent

#: Bottom to top. A module may import from its own layer and the layers below it.
LAYERS = (
    ("errors", "paths", "files", "stopping"),  # plumbing
    ("sim",),  # the plant
    ("tasks",),  # references, the dm_control task, scenarios
    ("control",),  # controllers
    ("eval",),  # recording and scoring an episode
    ("learning",),  # the adaptive PID and its training
    ("viz",),  # pixels and figures
    ("gym",),  # the Gymnasium environments
    ("apps",),  # what the commands call
    ("commands", "cli", "__main__"),  # the command line
)


def layer_of(module: str) -> int:
    """The layer of `mjpid.X...`; the package itself (`mjpid`) is plumbing."""
    parts = module.split(".")
    assert parts[0] == "mjpid", module
    if len(parts) == 1:
        return 0
    for index, names in enumerate(LAYERS):
        if parts[1] in names:
            return index
    raise AssertionError(f"{module} is in no layer; add it to LAYERS")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path, module: str) -> set[str]:
    """Every mjpid module `path` imports (absolute or relative)."""
    out = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == "mjpid")
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, *([node.module] if node.module else [])])
            else:
                name = node.module or ""
            if name.split(".")[0] == "mjpid":
                out.add(name)
    return out


def test_no_module_imports_from_a_layer_above_its_own():
    modules = sorted(PACKAGE.rglob("*.py"))
    assert len(modules) > 40  # the whole package was found
    upward = []
    for path in modules:
        module = module_name(path)
        for target in sorted(imported(path, module)):
            if layer_of(target) > layer_of(module):
                upward.append(f"{module} imports {target}")
    assert upward == []


def test_the_check_sees_an_upward_import(tmp_path):
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from mjpid.apps.render import fly\n")
    assert layer_of("mjpid.sim.physics") < layer_of("mjpid.apps.render")
    assert imported(source, "mjpid.sim.probe") == {"mjpid.apps.render"}
