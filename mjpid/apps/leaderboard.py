"""The leaderboard: scorecards read back and checked against the protocol they were earned on
(`load_scorecard`), ranked by score into markdown (`leaderboard_markdown`,
`write_leaderboard`; docs/benchmark.md)."""

from __future__ import annotations

from pathlib import Path

from mjpid.apps.benchmark_protocol import Protocol, load_protocol
from mjpid.apps.matrix_write import CRASH_MARK, crash_text
from mjpid.apps.scorecard import format_number
from mjpid.errors import ConfigError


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
            nominal_cost = format_number(nominal["cost_m"], "{:.3f}")
            if nominal["crashed"]:
                nominal_cost += f" {crash_text(nominal['crashed'], nominal['runs'])}"
        commit = (run.get("git_commit") or "unknown")[:10]
        lines.append(
            f"| {rank} | [{c['label']}]({link}) | {format_number(card['score'], '{:.3f}')} | "
            f"{crash_text(card['crashed']['held_out'], h_runs) or '0'} | "
            f"{format_number(card['tuning_score'], '{:.3f}')} | "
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
