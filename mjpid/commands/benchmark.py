"""The benchmark: one versioned protocol (mjpid/configs/protocol.json), the scorecard a
controller earns on it, and the leaderboard of scorecards (docs/benchmark.md).

The protocol names the tasks, the scenarios in a tuning split and a held-out split, the
seeds, the episode length, the backend, the reference controller and the crash penalty.
`run_benchmark` flies the controller and the reference through the matrix
(`mjpid.apps.matrix.run_matrix`, the same episodes `mjpid matrix` flies) and
scores every episode against the reference's flight of the same episode (same task,
scenario and seed, so the same initial state and scenario draws):

    ratio = cost / reference cost      both finished (cost: `headline_cost_m`, m)
    ratio = P                          the controller ended early, the reference did not
    ratio = 1 / P                      the reference ended early, the controller did not
    ratio = 1                          both ended early

with P = `crash_penalty`. A scenario's relative cost is the geometric mean of its
episodes' ratios; the score is the geometric mean over the held-out split's episodes
(lower is better; the reference scores 1 unless it crashed, then also 1 against itself).
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import subprocess
from pathlib import Path

from mjpid.apps.matrix_write import CRASH_MARK
from mjpid.errors import ConfigError

PROTOCOL_FILE = Path(__file__).resolve().parents[1] / "configs" / "protocol.json"
#: protocol version -> fingerprint (`fingerprint`) of its protocol.json: a change to the
#: file that does not bump the version (and record the new fingerprint) fails the tests.
FINGERPRINTS = {1: "162cf7a83f806dc11783239758ddb22813a793e3014fa530c542b6da3231b05d"}


@dataclasses.dataclass(frozen=True)
class Protocol:
    """The benchmark protocol (`PROTOCOL_FILE`, docs/benchmark.md)."""

    version: int
    """The protocol's number (`protocol` in the file and in every scorecard)."""
    fingerprint: str
    """sha256 of the file's content, canonical JSON ("about" left out)."""
    reference: str
    """The controller every relative cost is against (a `make_controller` spec)."""
    backend: str
    tasks: tuple[str, ...]
    seconds: float
    """Episode length, s."""
    seeds: int
    """Seeds 0 .. seeds-1 per task and scenario (initial state and scenario draws)."""
    tuning: tuple[str, ...]
    """Scenarios a controller may be tuned on: reported, not scored."""
    held_out: tuple[str, ...]
    """Scenarios the score is over: no tuning on these."""
    crash_penalty: float
    """P: the ratio an episode that ended early counts as (above)."""
    quick: bool = False
    """The --quick subset (tests): not a protocol result."""

    @property
    def scenarios(self) -> tuple[str, ...]:
        return self.tuning + self.held_out

    def split_of(self, scenario: str) -> str:
        return "held_out" if scenario in self.held_out else "tuning"


def fingerprint(data: dict) -> str:
    """sha256 of a protocol's canonical JSON, its prose ("about") left out."""
    body = {k: v for k, v in data.items() if k != "about"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def load_protocol(path: str | Path | None = None, *, quick: bool = False) -> Protocol:
    """The protocol in `path` (default `PROTOCOL_FILE`, which must match its version's
    fingerprint); quick: its `quick` subset."""
    from mjpid.files import read_json_file

    path = PROTOCOL_FILE if path is None else path

    data = read_json_file(path, "benchmark protocol")
    official = Path(path).resolve() == PROTOCOL_FILE
    if (
        official
        and isinstance(data, dict)
        and FINGERPRINTS.get(data.get("protocol")) != fingerprint(data)
    ):
        raise ConfigError(
            f"{PROTOCOL_FILE} was changed without a new protocol number: bump 'protocol' "
            "and record the fingerprint in mjpid.commands.benchmark.FINGERPRINTS"
        )
    try:
        base = {k: data[k] for k in ("tasks", "seconds", "seeds", "splits")}
        if quick:
            base.update(data["quick"])
        return Protocol(
            version=int(data["protocol"]),
            fingerprint=fingerprint(data),
            reference=str(data["reference"]),
            backend=str(data["backend"]),
            tasks=tuple(base["tasks"]),
            seconds=float(base["seconds"]),
            seeds=int(base["seeds"]),
            tuning=tuple(base["splits"]["tuning"]),
            held_out=tuple(base["splits"]["held_out"]),
            crash_penalty=float(data["crash_penalty"]),
            quick=quick,
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"benchmark protocol {path} is malformed: {exc!r}") from None


# ------------------------------------------------------------------------------------
# Running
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


# ------------------------------------------------------------------------------------
# Scoring
def _geomean(values: list[float]) -> float | None:
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else None


def _mean(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def episode_ratio(run: dict, ref: dict, penalty: float) -> float:
    """One episode's ratio to the reference's flight of it (the module docstring)."""
    if run["terminated"] and ref["terminated"]:
        return 1.0
    if run["terminated"]:
        return penalty
    if ref["terminated"]:
        return 1.0 / penalty
    return run["headline_cost_m"] / max(ref["headline_cost_m"], 1e-12)


def scorecard(runs: list[dict], label: str, ref_label: str, protocol: Protocol) -> dict:
    """The scorecard of `label` from the matrix's runs (rows of matrix.json)."""
    key = {(r["label"], r["task"], r["scenario"], r["seed"]): r for r in runs}
    scenarios, ratios = [], {"tuning": [], "held_out": []}
    for s in protocol.scenarios:
        mine, rs = [], []
        for t in protocol.tasks:
            for seed in range(protocol.seeds):
                run, ref = key[(label, t, s, seed)], key[(ref_label, t, s, seed)]
                mine.append(run)
                rs.append(episode_ratio(run, ref, protocol.crash_penalty))
        ratios[protocol.split_of(s)] += rs
        ok = [r for r in mine if not r["terminated"]]
        events = [e for r in ok for e in r["events"]]
        recov = [e["recovery_s"] for e in events]
        scenarios.append(
            {
                "scenario": s,
                "split": protocol.split_of(s),
                "runs": len(mine),
                "crashed": sum(r["terminated"] for r in mine),
                "terminations": sorted({r["termination"] for r in mine if r["terminated"]}),
                "relative_cost": _geomean(rs),
                "finished": len(ok),
                "cost_m": _mean([r["headline_cost_m"] for r in ok]),
                "rmse_m": _mean([r["rmse_m"]["xyz"] for r in ok]),
                "overshoot_pct": _mean([r["waypoint_overshoot_pct"] for r in ok]),
                "event_peak_m": _mean([e["peak_deviation_m"] for e in events]) if events else None,
                "event_recovery_s": _mean(recov) if events else None,
                "event_unrecovered": sum(v is None for v in recov) if events else None,
            }
        )
    held = [c for c in scenarios if c["split"] == "held_out"]
    tune = [c for c in scenarios if c["split"] == "tuning"]
    return {
        "protocol": protocol.version,
        "protocol_fingerprint": protocol.fingerprint,
        "quick": protocol.quick,
        "reference": ref_label,
        "crash_penalty": protocol.crash_penalty,
        "backend": protocol.backend,
        "tasks": list(protocol.tasks),
        "seeds": protocol.seeds,
        "seconds": protocol.seconds,
        "score": _geomean(ratios["held_out"]),
        "tuning_score": _geomean(ratios["tuning"]),
        "crashed": {
            "held_out": sum(c["crashed"] for c in held),
            "tuning": sum(c["crashed"] for c in tune),
            "runs": sum(c["runs"] for c in scenarios),
        },
        "scenarios": scenarios,
    }


def _num(value, fmt: str) -> str:
    return "–" if value is None else fmt.format(value)


def crash_text(crashed: int, runs: int) -> str:
    """The crash mark of a cell: "✗ 2/4 crashed", or "" when none did."""
    return f"{CRASH_MARK} {crashed}/{runs} crashed" if crashed else ""


def scorecard_markdown(card: dict) -> str:
    """The scorecard as markdown: the score, then one row per scenario."""
    c, run = card["controller"], card["run"]
    commit = run["git_commit"][:10] if run.get("git_commit") else "unknown"
    if run.get("git_dirty"):
        commit += " (with local changes)"
    p = card["crash_penalty"]
    lines = [
        f"# Scorecard: {c['label']}",
        "",
        f"Protocol {card['protocol']}"
        + (" (--quick subset: not a protocol result)" if card["quick"] else "")
        + f"; spec `{c['spec']}` ({c['class']}); mjpid {run['mjpid_version']}, commit {commit}; "
        f"{run['date']}, {run['wall_s']:.0f} s with {run['workers']} worker(s).",
        "",
        f"**Score {_num(card['score'], '{:.3f}')}** — geometric mean over the held-out "
        f"episodes of the headline cost relative to {card['reference']}'s on the same "
        f"episode, an episode that ended early counted as {p:g}× (1/{p:g}× where only "
        f"{card['reference']} did). Tuning split: {_num(card['tuning_score'], '{:.3f}')}. "
        f"Crashed: {card['crashed']['held_out']} held-out and {card['crashed']['tuning']} "
        f"tuning episodes of {card['crashed']['runs']}.",
        "",
        f"Tasks {', '.join(card['tasks'])}; {card['seeds']} seed(s); {card['seconds']:g} s "
        f"episodes on {card['backend']}. {CRASH_MARK}: episodes that ended early (crash, "
        "attitude limit, non-finite state); the cost, RMSE, overshoot and event columns "
        "are over the finished episodes only.",
        "",
        "| scenario | split | × " + card["reference"] + " | crashed | cost m | RMSE m | "
        "overshoot % | event peak m | recovery s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in card["scenarios"]:
        rel = _num(s["relative_cost"], "{:.3f}")
        crashed = crash_text(s["crashed"], s["runs"])
        if s["crashed"]:
            rel += f" ({CRASH_MARK} at {p:g}×)"
        rec = _num(s["event_recovery_s"], "{:.2f}")
        if s["event_unrecovered"]:
            rec += f" ({s['event_unrecovered']} not back)"
        all_crashed = s["finished"] == 0
        lines.append(
            f"| {s['scenario']} | {s['split'].replace('_', '-')} | {rel} | {crashed or '0'} | "
            + " | ".join(
                "–" if all_crashed else v
                for v in (
                    _num(s["cost_m"], "{:.3f}"),
                    _num(s["rmse_m"], "{:.3f}"),
                    _num(s["overshoot_pct"], "{:.1f}"),
                    _num(s["event_peak_m"], "{:.3f}"),
                    rec if s["event_peak_m"] is not None else "–",
                )
            )
            + " |"
        )
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------
# The leaderboard
def load_scorecard(path: str | Path, protocol: Protocol | None = None) -> dict:
    """A scorecard file, refused (one-line `ConfigError`) when it is not of the current
    protocol (its version or fingerprint differ) or is a --quick one."""
    from mjpid.files import read_json_file

    protocol = protocol or load_protocol()
    card = read_json_file(path, "scorecard")
    if not isinstance(card, dict) or "protocol" not in card or "scenarios" not in card:
        raise ConfigError(f"{path} is not a scorecard (written by mjpid benchmark)")
    if (
        card["protocol"] != protocol.version
        or card.get("protocol_fingerprint") != protocol.fingerprint
    ):
        raise ConfigError(
            f"scorecard {path} is stale: protocol {card['protocol']}, now {protocol.version} "
            f"({'same number, changed file' if card['protocol'] == protocol.version else 'new version'}); "
            "run mjpid benchmark again"
        )
    if bool(card.get("quick")) != protocol.quick:
        raise ConfigError(
            f"scorecard {path} is a --quick one, not a protocol result (leaderboard --quick ranks those)"
            if card.get("quick")
            else f"scorecard {path} is a protocol result; leaderboard --quick ranks --quick ones only"
        )
    return card


def leaderboard_markdown(cards: list[tuple[str, dict]], protocol: Protocol) -> str:
    """Ranked table of (link, scorecard) pairs: lowest score first."""
    ranked = sorted(cards, key=lambda lc: (lc[1]["score"] is None, lc[1]["score"] or 0.0))
    p = protocol.crash_penalty
    lines = [
        "# Leaderboard" + (" (--quick subset: not protocol results)" if protocol.quick else ""),
        "",
        f"Benchmark protocol {protocol.version} (docs/benchmark.md): score = geometric mean "
        f"over the held-out episodes of the headline cost relative to {protocol.reference}'s "
        f"on the same episode, an episode that ended early counted as {p:g}×; lower is "
        f"better. {CRASH_MARK} n/N: episodes that ended early (crash, attitude limit, "
        "non-finite state). Regenerate: `make leaderboard`; add a controller: "
        "`make scorecard SPEC=...` (docs/benchmark.md).",
        "",
        "| rank | controller | score (held-out) | crashed (held-out) | tuning score | "
        "crashed (tuning) | nominal cost m | mjpid, commit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for rank, (link, card) in enumerate(ranked, 1):
        c, run = card["controller"], card["run"]
        held = [s for s in card["scenarios"] if s["split"] == "held_out"]
        tune = [s for s in card["scenarios"] if s["split"] == "tuning"]
        h_runs, t_runs = sum(s["runs"] for s in held), sum(s["runs"] for s in tune)
        nominal = next((s for s in card["scenarios"] if s["scenario"] == "nominal"), None)
        nominal_cost = "–"
        if nominal is not None:
            nominal_cost = _num(nominal["cost_m"], "{:.3f}")
            if nominal["crashed"]:
                nominal_cost += f" {crash_text(nominal['crashed'], nominal['runs'])}"
        commit = (run.get("git_commit") or "unknown")[:10]
        lines.append(
            f"| {rank} | [{c['label']}]({link}) | {_num(card['score'], '{:.3f}')} | "
            f"{crash_text(card['crashed']['held_out'], h_runs) or '0'} | "
            f"{_num(card['tuning_score'], '{:.3f}')} | "
            f"{crash_text(card['crashed']['tuning'], t_runs) or '0'} | {nominal_cost} | "
            f"{run['mjpid_version']}, {commit} |"
        )
    return "\n".join(lines) + "\n"


def write_leaderboard(paths: list[str | Path], out: str | Path, *, quick: bool = False) -> str:
    """Load the scorecards (each must be current), write the leaderboard to `out`
    atomically; returns its markdown. Links are relative to `out`'s folder. quick: rank
    --quick scorecards (only those), e.g. to try the pipeline."""
    import os

    from mjpid.files import atomic_write_bytes, writing

    if not paths:
        raise ConfigError("leaderboard needs at least one scorecard")
    protocol = load_protocol(quick=quick)
    out = Path(out)
    cards = []
    for p in paths:
        card = load_scorecard(p, protocol)
        link = os.path.relpath(Path(p).resolve(), out.resolve().parent)
        cards.append((Path(link).as_posix(), card))
    labels = [c["controller"]["label"] for _, c in cards]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ConfigError(f"two scorecards for one controller: {', '.join(dup)}")
    text = leaderboard_markdown(cards, protocol)
    with writing(out):
        atomic_write_bytes(out, text.encode("utf-8"))
    return text
