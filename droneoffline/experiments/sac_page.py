"""The SAC teachers' table: each shipped policy's run, its wall time, its final and medium scores.

The figures come from the shipped records (``droneoffline/teachers/shipped/<name>.json``: the
run's settings, its final policy's and its medium checkpoint's evaluations) and from the run's
committed files (``benchmarks/cpu/sac/<run>/seed-0``: ``config.json`` for the steps it was
given, ``metrics.csv`` for its wall time). The table goes between the markers of a note
(``docs/notes/sac-teachers.md``), made again by ``make results-page``.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from droneoffline.experiments.plots import ResultsError
from droneoffline.files import replace_between

BEGIN = "<!-- sac teachers: made by `make results-page` from droneoffline/teachers/shipped; do not edit -->"
END = "<!-- end of sac teachers -->"
#: the order of the rows within each group (the paper's settings first, then the learned temperature)
ORDER = ("hover", "zigzag", "takeoff", "flythrugate", "hover_downfall")


def _run_folder(sac_runs: Path, name: str, seed: int) -> Path:
    """The committed run a shipped policy came from: its name's folder, a learned-temperature
    policy's (``hover-learned``) under ``hover-learned-temperature``."""
    for folder in (name, name.replace("-learned", "-learned-temperature")):
        run = sac_runs / folder / f"seed-{seed}"
        if (run / "metrics.csv").is_file():
            return run
    raise ResultsError(f"no committed SAC run for the shipped policy {name!r} under {sac_runs}")


def _wall_minutes(run: Path) -> float:
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["seconds"]) / 60


def _settings(record: dict, given: int) -> tuple[bool, str]:
    """Whether the run learned its temperature, and the settings said in words."""
    s = record["settings"]
    learned = float(s["temp_learning_rate"]) > 0
    words = (
        f"learned temperature (from {float(s['initial_temperature']):g})"
        if learned
        else f"paper's (temperature fixed at {float(s['initial_temperature']):g})"
    )
    if int(s.get("updates_per_step", 1)) != 1:
        words += f", {int(s['updates_per_step'])} updates a step"
    if record.get("early_stop"):
        words += f"; stopped early at step {int(record['final']['step']):,} of {given:,}"
    return learned, words


def _scores(e: dict) -> str:
    return f"{e['normalized_score']:.1f}, {e['success_rate']:.0%} success, {e['crash_rate']:.0%} crash"


def sac_lines(shipped: Path, sac_runs: Path) -> list[str]:
    records = []
    for path in sorted(shipped.glob("*.json")):
        record = json.loads(path.read_text())
        run = _run_folder(sac_runs, path.stem, int(record["seed"]))
        given = int(json.loads((run / "config.json").read_text())["steps"])
        learned, words = _settings(record, given)
        order = (learned, ORDER.index(record["task"]) if record["task"] in ORDER else len(ORDER), path.stem)
        records.append((order, path.stem, record, run, words))
    lines = [
        "| task | policy | settings | wall time | final policy, normalised (20 stochastic episodes) "
        "| medium checkpoint, normalised |",
        "|---|---|---|---:|---|---|",
    ]
    for _, name, record, run, words in sorted(records, key=lambda r: r[0]):
        medium = record["medium"]
        lines.append(
            f"| {record['task']} | `sac:{name}` | {words} | {_wall_minutes(run):.1f} min "
            f"| {_scores(record['final'])} | step {int(medium['step']):,}: {medium['normalized_score']:.1f} |"
        )
    return lines


def write_sac_note(note: Path, shipped: Path, sac_runs: Path) -> bool:
    """Make the table between the note's markers again; whether the note changed."""
    if not note.is_file() or BEGIN not in note.read_text():
        return False
    if END not in note.read_text():
        raise ResultsError(f"{note}: its SAC table has no {END}")
    return replace_between(note, BEGIN, END, "\n".join(sac_lines(shipped, sac_runs)))
