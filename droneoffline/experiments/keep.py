"""Keeping finished runs' small files, the ones a results page is made from, apart from their models.

``benchmarks/cpu`` holds every seed behind the results page this way: each finished run's
``config.json``, ``metrics.csv``, ``evaluations.json``, ``versions.json`` and ``data.json`` (kilobytes), in
the sweep's layout, and no model or checkpoint (megabytes, and nothing a table reads).
"""

from __future__ import annotations

import functools
import json
import shutil
from collections.abc import Callable
from pathlib import Path

from droneoffline.errors import DroneOfflineError
from droneoffline.evaluate import (
    EVALUATION_KEY,
    EVALUATIONS,
    EvaluationsError,
    has_final_evaluation,
    stored_evaluations,
)
from droneoffline.files import write_text, write_with
from droneoffline.runs import RunConfig, load_config, saved_step

#: What a results page, its figures and the commands it prints are made from.
SMALL_FILES = ("config.json", "metrics.csv", "evaluations.json", "versions.json", "data.json")


def is_finished(run_dir: Path, cfg: RunConfig) -> bool:
    """Trained to its last update, with an evaluation of its final model saved (on any number
    of episodes: unlike a sweep's ``finished``, which a sweep with ``--final-episodes 0`` meets
    without one, a copy without its final score would be a run the results page cannot place)."""
    return saved_step(run_dir) >= cfg.steps and has_final_evaluation(run_dir, cfg.steps)


class KeepError(DroneOfflineError):
    """A copy that would overwrite another run's files."""


#: The files that tell one run from another: a run copied again (resumed, evaluated once more)
#: has the same ones, a different run of the same name does not.
IDENTITY_FILES = ("config.json", "metrics.csv")


def conflict(run_dir: Path, target: Path) -> str | None:
    """Why ``target`` cannot take a copy of ``run_dir``: it holds another run's files
    (None: it holds nothing yet, or a copy of this very run)."""
    for name in IDENTITY_FILES:
        theirs, mine = target / name, run_dir / name
        if theirs.is_file() and not mine.is_file():
            return (
                f"{target} holds a run ({name}) where {run_dir} has none: "
                "remove it or keep into another folder"
            )
        if theirs.is_file() and mine.read_bytes() != theirs.read_bytes():
            return (
                f"{target} holds another run ({name} differs from {mine}): "
                "remove it or keep into another folder"
            )
    return None


def keep(run_dir: Path, target: Path) -> Path:
    """Copy one run's small files to the folder ``target``; returns it.

    Each file is written beside its place and renamed in, so a copy is never half-made. A
    copy there of another run (other config or metrics) is never overwritten: :class:`KeepError`.
    """
    absent = [name for name in IDENTITY_FILES if not (run_dir / name).is_file()]
    if absent:
        raise KeepError(
            f"cannot keep {run_dir}: no {' or '.join(absent)} there (a sweep on a cluster keeps "
            "only runs whose out folder this machine shares)"
        )
    why = conflict(run_dir, target)
    if why:
        raise KeepError(why)
    # read before anything is written: a copy's unreadable evaluations stop the copy whole
    merged = _merged_evaluations(run_dir, target) if (target / EVALUATIONS).is_file() else None
    target.mkdir(parents=True, exist_ok=True)
    for name in SMALL_FILES:
        source = run_dir / name
        if name == EVALUATIONS and merged is not None:
            write_text(target / name, json.dumps(merged, indent=1))
        elif source.is_file():
            write_with(target / name, functools.partial(_copy, source))
    return target


def _copy(source: Path, tmp: Path) -> None:
    shutil.copyfile(source, tmp)


def _merged_evaluations(run_dir: Path, target: Path) -> list[dict]:
    """The copy's saved evaluations with the run's added: one of the same model step, episodes
    and seed is the run's; an evaluation only the copy holds (its run's was lost) stays."""
    try:
        mine = stored_evaluations(run_dir / EVALUATIONS)
        theirs = stored_evaluations(target / EVALUATIONS)
    except EvaluationsError as err:
        raise KeepError(str(err)) from None
    ours = {tuple(e.get(k) for k in EVALUATION_KEY) for e in mine}
    return [e for e in theirs if tuple(e.get(k) for k in EVALUATION_KEY) not in ours] + mine


def keep_finished(
    runs_root: Path, dest: Path, on_skipped: Callable[[Path, str], None] | None = None
) -> list[Path]:
    """Every finished run under ``runs_root`` (a folder with a config.json), copied to ``dest``.

    Nothing is copied where any copy would overwrite another run's files (:class:`KeepError`).
    ``on_skipped(folder, why)``: each folder whose config.json is no offline run's, and no teach
    run's either (those are left out quietly), so a broken run is not passed over unseen.
    """
    finished = []
    for config in sorted(runs_root.rglob("config.json")):
        run_dir = config.parent
        if dest.resolve() in run_dir.resolve().parents:
            continue
        try:
            cfg = load_config(run_dir)
        except DroneOfflineError as err:  # not an offline run's config (a teach run has its own)
            if on_skipped is not None and not _is_teach_config(config):
                on_skipped(run_dir, str(err))
            continue
        if is_finished(run_dir, cfg):
            finished.append(run_dir)
    for run_dir in finished:
        target = dest / run_dir.relative_to(runs_root)
        why = conflict(run_dir, target)
        if why:
            raise KeepError(f"{why}; nothing was copied")
        try:
            stored_evaluations(target / EVALUATIONS)
        except EvaluationsError as err:
            raise KeepError(f"{err}; nothing was copied") from None
    return [keep(run_dir, dest / run_dir.relative_to(runs_root)) for run_dir in finished]


def _is_teach_config(path: Path) -> bool:
    """Whether ``path`` is the config.json of a ``teach`` run (online SAC)."""
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(raw, dict) and raw.get("algo") == "sac"
