"""The measured section of every dataset card, gathered from committed runs and gap reports.

``droneoffline report RUNS --cards-into RECIPES`` writes ``RECIPES/measured.json`` (each
dataset's BC and 10%-BC final scores over seeds, and its action gap) and puts the section it
makes into every committed card, so the cards and the dataset pages say what was measured
and nothing in them is typed by hand. Cards built later (``datasets build``) read the same
file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.data.baselines import CARD_BASELINES, MEASURED_FILE, measured_section, replace_section
from droneoffline.data.ids import parse_dataset_id
from droneoffline.data.recipes import load_recipes
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.plots import ResultsError
from droneoffline.experiments.report import plain_cpu_runs
from droneoffline.files import write_text


def _alias(dataset: str) -> str | None:
    try:
        return parse_dataset_id(dataset).alias
    except DroneOfflineError:
        return None


def _gap_report(path: Path) -> dict[str, Any]:
    try:
        report = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ResultsError(f"{path} is not a gap report ({err})") from None
    needed = {"gap_teacher_data", "gap_teacher_data_se", "gap_teacher_uniform", "gap_teacher_uniform_se"}
    missing = needed - set(report)
    if missing:
        raise ResultsError(f"{path} is not a gap report (no {', '.join(sorted(missing))})")
    return dict(report)


def measured_baselines(
    runs_dir: Path, gap_dir: Path, recipes_dir: Path, evaluation: int = 20
) -> dict[str, dict[str, Any]]:
    """Per dataset alias of ``recipes_dir``: BC's and 10%-BC's final scores over their seeds
    (plain runs of the cpu preset under ``runs_dir``) and the gap report ``gap_dir/<alias>.json``."""
    runs = plain_cpu_runs(runs_dir, tuple(CARD_BASELINES), evaluation) if runs_dir.is_dir() else []
    measured: dict[str, dict[str, Any]] = {}
    for did in sorted(load_recipes(recipes_dir), key=lambda d: d.alias):
        entry: dict[str, Any] = {}
        for algo in CARD_BASELINES:
            group = sorted(
                (r for r in runs if r.algo == algo and _alias(r.dataset) == did.alias), key=lambda r: r.seed
            )
            if group:
                scores = np.array([r.final_score for r in group])
                entry[algo] = {
                    "mean": round(float(scores.mean()), 3),
                    "std": round(float(scores.std()), 3),
                    "seeds": [r.seed for r in group],
                    "scores": [round(float(x), 3) for x in scores],
                }
        gap = gap_dir / f"{did.alias}.json"
        if gap.is_file():
            entry["gap"] = _gap_report(gap)
        if entry:
            measured[did.alias] = entry
    return measured


def write_cards(recipes_dir: Path, runs_dir: Path, gap_dir: Path, evaluation: int = 20) -> list[Path]:
    """Write ``measured.json`` and refresh the measured section of every committed card; returns
    the files that changed."""
    measured = measured_baselines(runs_dir, gap_dir, recipes_dir, evaluation)
    changed: list[Path] = []
    target = recipes_dir / MEASURED_FILE
    text = json.dumps(measured, indent=1, sort_keys=True) + "\n"
    if not target.is_file() or target.read_text() != text:
        write_text(target, text)
        changed.append(target)
    for did, recipe in sorted(load_recipes(recipes_dir).items(), key=lambda item: item[0].alias):
        card = recipes_dir / f"{did.alias}.md"
        if not card.is_file():
            continue
        old = card.read_text()
        new = replace_section(old, measured_section(recipe, measured.get(did.alias)))
        if new != old:
            write_text(card, new)
            changed.append(card)
    return changed
