"""Running the benchmark (`mjpid benchmark`, docs/benchmark.md): `run_benchmark` flies the
controller and the reference through the matrix (`mjpid.apps.matrix.run_matrix`, the same
episodes `mjpid matrix` flies) on the protocol's episodes and writes the scorecard with the
controller's metadata; `plan_benchmark` checks the inputs first. The protocol is
`benchmark_protocol`'s, the scoring `scorecard`'s, the ranking `leaderboard`'s.
"""

from __future__ import annotations

import datetime
import subprocess
from pathlib import Path

from mjpid.apps.benchmark_protocol import Protocol, load_protocol
from mjpid.apps.scorecard import scorecard, scorecard_markdown


def run_benchmark(
    spec: str,
    out: str | Path,
    *,
    protocol: Protocol | None = None,
    workers: int = 1,
    progress: bool = False,
) -> dict:
    """Fly `spec` and the reference on the protocol into OUT/matrix/ (the matrix's files),
    write OUT/scorecard.json and OUT/scorecard.md; returns the scorecard. The caller holds
    OUT (`mjpid.files.one_writer`)."""
    import time

    from mjpid.apps.matrix import run_matrix
    from mjpid.apps.matrix_plan import controller_label
    from mjpid.files import atomic_write_bytes, read_json_file, write_json, writing

    protocol = protocol or load_protocol()
    controllers = plan_benchmark(spec, protocol)
    label, ref_label = controller_label(spec), controller_label(protocol.reference)
    metadata = controller_metadata(spec)
    out = Path(out)
    t0 = time.perf_counter()
    run_matrix(
        controllers=controllers,
        scenarios=list(protocol.scenarios),
        tasks=list(protocol.tasks),
        seeds=protocol.seeds,
        out=out / "matrix",
        backend=protocol.backend,
        seconds=protocol.seconds,
        workers=workers,
        progress=progress,
    )
    runs = read_json_file(out / "matrix" / "matrix.json", "matrix results")["runs"]
    card = scorecard(runs, label, ref_label, protocol)
    card["controller"] = {"spec": spec, "label": label, **metadata}
    card["run"] = {
        "wall_s": time.perf_counter() - t0,
        "workers": workers,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **mjpid_version(),
    }
    write_json(out / "scorecard.json", card)
    with writing(out / "scorecard.md"):
        atomic_write_bytes(out / "scorecard.md", scorecard_markdown(card).encode("utf-8"))
    return card


def plan_benchmark(spec: str, protocol: Protocol) -> list[str]:
    """The matrix's controllers, [reference, spec] (the reference alone when `spec` is
    it), checked (`plan_matrix`: a bad spec is refused in one line before any flight)."""
    from mjpid.apps.matrix_plan import controller_label, plan_matrix

    same = controller_label(spec) == controller_label(protocol.reference)
    controllers = [protocol.reference] + ([] if same else [spec])
    scenarios, tasks = list(protocol.scenarios), list(protocol.tasks)
    plan_matrix(controllers, scenarios, tasks, protocol.backend, protocol.seconds)
    return controllers


def controller_metadata(spec: str) -> dict:
    """What the controller says about itself: its `name`, its class, and its `metadata`
    (a dict of str, optional: authors, a paper, a version)."""
    from mjpid.apps.controllers import PLUGIN_FILE_MODULE, make_controller
    from mjpid.paths import DEFAULT_SCENE
    from mjpid.sim.vehicle import load_model
    from mjpid.tasks.quadrotor import DEFAULT_CONTROL_TIMESTEP

    ctrl = make_controller(spec, load_model(DEFAULT_SCENE)[1], DEFAULT_CONTROL_TIMESTEP)
    cls = type(ctrl)
    where = cls.__module__
    if where.startswith(PLUGIN_FILE_MODULE):  # a FILE.py:factory plug-in: name the file
        where = spec.rsplit(":", 1)[0] + ":"
    else:
        where += "."
    extra = getattr(ctrl, "metadata", None)
    return {
        "name": str(getattr(ctrl, "label", None) or ctrl.name),
        "class": f"{where}{cls.__qualname__}",
        "metadata": {str(k): str(v) for k, v in extra.items()} if isinstance(extra, dict) else {},
    }


def mjpid_version() -> dict:
    """mjpid's version and, when it runs from a git checkout, the commit (and whether the
    work tree had changes)."""
    import mjpid

    root = Path(mjpid.__file__).resolve().parents[1]
    info = {"mjpid_version": mjpid.__version__, "git_commit": None, "git_dirty": None}
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return info
    info["git_commit"], info["git_dirty"] = commit, bool(status.strip())
    return info
