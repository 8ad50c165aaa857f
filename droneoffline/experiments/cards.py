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

from droneoffline.data.ids import parse_dataset_id
from droneoffline.data.suite.baselines import (
    CARD_BASELINES,
    GAP_KEYS,
    MEASURED_FILE,
    measured_section,
    replace_section,
)
from droneoffline.data.suite.recipes import load_recipes, predecessors
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.note_blocks import plain_runs
from droneoffline.experiments.plots import ResultsError
from droneoffline.files import write_text


def _alias(dataset: str) -> str | None:
    try:
        return parse_dataset_id(dataset).alias
    except DroneOfflineError:
        return None


def _gap_report(path: Path, alias: str) -> dict[str, Any]:
    try:
        report = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ResultsError(f"{path} is not a gap report ({err})") from None
    if not isinstance(report, dict):
        raise ResultsError(f"{path} is not a gap report (not a JSON object)")
    missing = [key for key in GAP_KEYS if key not in report]
    if missing:
        raise ResultsError(f"{path} is not a gap report (no {', '.join(missing)})")
    if _alias(str(report["dataset"])) != alias:
        raise ResultsError(f"{path} is the gap report of {report['dataset']}, not of {alias}")
    return dict(report)


def measured_baselines(
    runs_dir: Path, gap_dir: Path, recipes_dir: Path, evaluation: int = 20
) -> dict[str, dict[str, Any]]:
    """Per dataset alias of ``recipes_dir``: BC's and 10%-BC's final scores over their seeds
    (plain runs of the cpu preset under ``runs_dir``, each final model's ``evaluation``-episode
    evaluation) and the gap report ``gap_dir/<alias>.json``."""
    if not gap_dir.is_dir():
        raise ResultsError(f"no gap reports folder {gap_dir} (pass --gaps DIR)")
    runs = plain_runs(runs_dir, tuple(CARD_BASELINES), evaluation) if runs_dir.is_dir() else []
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
                    "steps": int(group[0].settings["steps"]),
                    "episodes": evaluation,
                }
        # a renamed id's report counts for its new name: the same episodes
        for named in (did, *predecessors(did, recipes_dir)):
            gap = gap_dir / f"{named.alias}.json"
            if gap.is_file():
                entry["gap"] = _gap_report(gap, named.alias)
                break
        if entry:
            measured[did.alias] = entry
    return measured


def write_cards(recipes_dir: Path, runs_dir: Path, gap_dir: Path, evaluation: int = 20) -> list[Path]:
    """Write ``measured.json`` and refresh the measured section of every committed card; returns
    the files that changed. Every new text is made before any file is written."""
    measured = measured_baselines(runs_dir, gap_dir, recipes_dir, evaluation)
    texts: dict[Path, str] = {
        recipes_dir / MEASURED_FILE: json.dumps(measured, indent=1, sort_keys=True) + "\n"
    }
    for did, recipe in sorted(load_recipes(recipes_dir).items(), key=lambda item: item[0].alias):
        card = recipes_dir / f"{did.alias}.md"
        if card.is_file():
            try:
                texts[card] = replace_section(
                    card.read_text(), measured_section(recipe, measured.get(did.alias))
                )
            except DroneOfflineError as err:
                raise ResultsError(f"{card}: {err}") from None
    changed = [path for path, text in texts.items() if not path.is_file() or path.read_text() != text]
    for path in changed:
        write_text(path, texts[path])
    return changed
