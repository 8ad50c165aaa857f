"""Keeping finished runs' small files, the ones a results page is made from, apart from their models.

``benchmarks/cpu`` holds every seed behind the results page this way: each finished run's
``config.json``, ``metrics.csv``, ``evaluations.json`` and ``versions.json`` (kilobytes), in
the sweep's layout, and no model or checkpoint (megabytes, and nothing a table reads).
"""

from __future__ import annotations

import functools
import shutil
from pathlib import Path

from droneoffline.errors import DroneOfflineError
from droneoffline.evaluate import has_final_evaluation
from droneoffline.files import write_with
from droneoffline.runs import RunConfig, load_config, saved_step

#: What a results page, its figures and the commands it prints are made from.
SMALL_FILES = ("config.json", "metrics.csv", "evaluations.json", "versions.json")


def is_finished(run_dir: Path, cfg: RunConfig) -> bool:
    """Trained to its last update, with an evaluation of its final model saved."""
    return saved_step(run_dir) >= cfg.steps and has_final_evaluation(run_dir, cfg.steps)


def keep(run_dir: Path, runs_root: Path, dest: Path) -> Path:
    """Copy one run's small files to ``dest``, at its path under ``runs_root``; returns the copy.

    Each file is written beside its place and renamed in, so a copy is never half-made.
    """
    target = dest / run_dir.relative_to(runs_root)
    target.mkdir(parents=True, exist_ok=True)
    for name in SMALL_FILES:
        source = run_dir / name
        if source.is_file():
            write_with(target / name, functools.partial(_copy, source))
    return target


def _copy(source: Path, tmp: Path) -> None:
    shutil.copyfile(source, tmp)


def keep_finished(runs_root: Path, dest: Path) -> list[Path]:
    """Every finished run under ``runs_root`` (a folder with a config.json), copied to ``dest``."""
    kept = []
    for config in sorted(runs_root.rglob("config.json")):
        run_dir = config.parent
        if dest.resolve() in run_dir.resolve().parents:
            continue
        try:
            cfg = load_config(run_dir)
        except DroneOfflineError:  # not an offline run's config (a teach run has its own)
            continue
        if is_finished(run_dir, cfg):
            kept.append(keep(run_dir, runs_root, dest))
    return kept
