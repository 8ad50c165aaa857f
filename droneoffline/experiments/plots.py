"""Runs and their results tables: final scores over seeds, IQM with CI, paired differences."""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos import registry
from droneoffline.algos.aggregation import DEFAULT_TEACHER
from droneoffline.algos.registry import format_value
from droneoffline.errors import DroneOfflineError, read_json
from droneoffline.evaluate import final_evaluation
from droneoffline.experiments import stats
from droneoffline.runs import RunConfig


@dataclass
class Run:
    path: Path
    task: str
    algo: str
    dataset: str
    seed: int
    steps: np.ndarray
    scores: np.ndarray
    success: np.ndarray
    #: updates done and updates the run was configured for
    done: int = 0
    total: int = 0
    #: the settings that make the algorithm's result (see :func:`algo_settings`)
    settings: dict[str, Any] = field(default_factory=dict)

    #: the final score and success rate tables use: the last periodic evaluation, unless
    #: :func:`use_saved_evaluations` put a saved ``evaluate`` result here
    final: tuple[float, float] | None = None
    #: crash rate of each evaluation, and of the final one where a saved evaluation is used
    crash: np.ndarray = field(default_factory=lambda: np.zeros(0))
    final_crash_rate: float | None = None
    #: wall time of the training, seconds (metrics.csv's last ``seconds``)
    seconds: float = 0.0

    @property
    def finished(self) -> bool:
        return self.done >= self.total

    @property
    def final_score(self) -> float:
        return self.final[0] if self.final is not None else float(self.scores[-1])

    @property
    def final_success(self) -> float:
        return self.final[1] if self.final is not None else float(self.success[-1])

    @property
    def final_crash(self) -> float:
        if self.final_crash_rate is not None:
            return self.final_crash_rate
        return float(self.crash[-1]) if len(self.crash) else float("nan")


class ResultsError(DroneOfflineError):
    """A table that cannot be made: runs without the saved evaluation it was asked to use, or no
    runs of the baseline it was asked to compare with."""


def use_saved_evaluations(runs: list[Run], episodes: int) -> None:
    """Make each run's final score its saved ``evaluate --episodes N`` of the final model (an
    online run, trained by ``teach``, keeps its last periodic evaluation).

    Raises :class:`ResultsError` naming the runs that have none.
    """
    missing = []
    for run in runs:
        if trains_online(run.algo):  # a teach run: its evaluations are in its metrics.csv
            continue
        found = final_evaluation(run.path, run.done, episodes)
        if found is None:
            missing.append(run)
            continue
        try:
            run.final = (float(found["normalized_score"]), float(found["success_rate"]))
            run.final_crash_rate = float(found.get("crash_rate", float("nan")))
        except (KeyError, TypeError, ValueError):
            raise ResultsError(
                f"{run.path / 'evaluations.json'}: its evaluation of the final model on {episodes} episodes "
                "has no numeric normalized_score and success_rate; evaluate the run again"
            ) from None
    if missing:
        shown = ", ".join(str(r.path) for r in missing[:3]) + (
            f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        )
        raise ResultsError(
            f"{len(missing)} run{'s' if len(missing) > 1 else ''} without a {episodes}-episode evaluation of "
            f"the final model: {shown}; run `droneoffline evaluate RUN --episodes {episodes}` on each"
        )


def algo_settings(cfg: dict[str, Any]) -> dict[str, Any]:
    """The settings of a run's config.json that make its result, beside dataset and seed: steps,
    preset, every setting its algorithm declares and any ``--set`` field (evaluation aside).

    A setting an older config.json lacks is the default it was made with.
    """
    return RunConfig.from_json(cfg).describe()


def find_runs(root: Path) -> list[Run]:
    """Every run (a folder with config.json and a non-empty metrics.csv) below ``root``.

    A run whose files are there but do not read as a run's (a config that is not a run's, a
    step or a score that is not a number) is one :class:`ResultsError` naming it.
    """
    runs = []
    for cfg_path in sorted(root.rglob("config.json")):
        try:
            run = _read_run(cfg_path)
        except DroneOfflineError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            what = f"no {err}" if isinstance(err, KeyError) else str(err)
            raise ResultsError(
                f"{cfg_path.parent} does not read as a run ({what}): remove or repair that run"
            ) from None
        if run is not None:
            runs.append(run)
    _check_data(runs, root)
    return runs


def suite_checksums() -> dict[str, str]:
    """The suite's recorded content hashes, by alias (the package's ``datasets/checksums``)."""
    from droneoffline.data.suite import read_checksums  # noqa: PLC0415  (h5py: the same)
    from droneoffline.data.suite.recipes import default_recipes_dir  # noqa: PLC0415  (only where runs are read)

    return read_checksums(default_recipes_dir())


def _check_data(runs: list[Run], root: Path) -> None:
    """One :class:`ResultsError` where a run records a suite dataset's content other than the
    suite's recorded hash (data.json): its scores are not results on that dataset."""
    from droneoffline.data.ids import parse_dataset_id  # noqa: PLC0415  (only where runs are read)
    from droneoffline.runs import recorded_data  # noqa: PLC0415  (the same)

    checksums: dict[str, str] | None = None
    stale: list[str] = []
    for run in runs:
        record = recorded_data(run.path)
        if record is None:
            continue  # made before runs recorded their data
        did = parse_dataset_id(str(record.get("dataset", run.dataset)))
        if not did.is_suite:
            continue
        if checksums is None:
            checksums = suite_checksums()
        recorded = checksums.get(did.alias)
        if recorded is not None and recorded != record["sha256"]:
            ours = f"{did.alias} {record['sha256'][:12]}..., the suite's {recorded[:12]}..."
            stale.append(f"{run.path} ({ours})")
    if stale:
        shown = ", ".join(stale[:3]) + (f" and {len(stale) - 3} more" if len(stale) > 3 else "")
        many = len(stale) > 1
        raise ResultsError(
            f"{len(stale)} run{'s' if many else ''} under {root} trained on other content than the "
            f"suite records for {'their datasets' if many else 'its dataset'}: {shown}; "
            f"{'they are not results on these datasets' if many else 'it is no result on that dataset'}, "
            f"move {'them' if many else 'it'} out of {root}"
        )


def current_name(alias: str) -> str:
    """A dataset's alias as the suite names it now: a run on a deprecated id (renamed at release
    1.0, the same episodes) counts for its new id; any other alias is itself."""
    from droneoffline.data.ids import parse_dataset_id  # noqa: PLC0415  (only where runs are read)
    from droneoffline.data.suite.recipes import successor  # noqa: PLC0415  (the same)

    try:
        did = parse_dataset_id(alias)
    except DroneOfflineError:
        return alias  # an online run names its env
    return successor(did).alias if did.is_suite else alias


def _read_run(cfg_path: Path) -> Run | None:
    """The run whose config is ``cfg_path``; None where it has no evaluation rows yet."""
    metrics = cfg_path.parent / "metrics.csv"
    if not metrics.exists():
        return None
    cfg = read_json(cfg_path, "the run config")
    if not isinstance(cfg, dict):
        raise TypeError("its config.json is not an object")
    try:
        with metrics.open(encoding="utf-8") as f:
            rows = [r for r in csv.DictReader(f) if r.get("normalized_score")]
    except (UnicodeDecodeError, csv.Error) as err:
        raise ResultsError(f"{metrics} is unreadable ({type(err).__name__}): remove that run") from None
    if not rows:
        return None
    state = cfg_path.parent / "state.json"
    done = int(read_json(state, "the run state")["step"]) if state.exists() else int(rows[-1]["step"])
    total = int(cfg.get("steps") or done)
    end = cfg_path.parent / "finished.json"
    if end.exists():  # a teach run that has ended, early where its stop rule held, at that step
        total = min(total, int(read_json(end, "the run's end record")["step"]))
    return Run(
        cfg_path.parent,
        cfg["task"],
        cfg["algo"],
        current_name(str(cfg["dataset"])),
        int(cfg["seed"]),
        np.array([int(r["step"]) for r in rows]),
        np.array([float(r["normalized_score"]) for r in rows]),
        np.array([float(r["success_rate"]) for r in rows]),
        done,
        total,
        algo_settings(cfg),
        crash=np.array([float(r.get("crash_rate") or "nan") for r in rows]),
        seconds=float(rows[-1].get("seconds") or 0.0),
    )


def split_finished(runs: list[Run]) -> tuple[list[Run], list[Run]]:
    """The finished runs, and the ones still training or interrupted (left out of tables and plots)."""
    return [r for r in runs if r.finished], [r for r in runs if not r.finished]


def describe_unfinished(runs: list[Run]) -> str:
    shown = ", ".join(f"{r.path} ({r.done} of {r.total} updates)" for r in runs[:3])
    more = f" and {len(runs) - 3} more" if len(runs) > 3 else ""
    return f"left out {len(runs)} unfinished run{'s' if len(runs) > 1 else ''}: {shown}{more}"


# the statistics live in droneoffline.experiments.stats; these names stay for the tests and users
iqm = stats.iqm


def bootstrap_ci(values: np.ndarray, stat: Callable[..., Any] | None = None) -> tuple[float, float]:
    """95% percentile-bootstrap interval of the IQM (``stat=np.mean``: of the mean) over seeds."""
    return stats.percentile_interval(values, "mean" if stat is np.mean else "iqm")


def group_runs(runs: list[Run]) -> dict[tuple[str, str, str, str], list[Run]]:
    """Runs by task, dataset, algorithm and settings label, in sorted order.

    The label names the settings in which runs of one dataset and algorithm differ (e.g.
    ``steps=20000``; an empty value is ``none``), and is empty where they all share their settings.
    One seed twice in a group (a run kept in two places) is refused: :class:`DroneOfflineError`.
    """
    variants: dict[tuple[str, str, str], set[tuple]] = {}
    for r in runs:
        variants.setdefault((r.task, r.dataset, r.algo), set()).add(tuple(r.settings.items()))
    groups: dict[tuple[str, str, str, str], list[Run]] = {}
    for r in runs:
        seen = [dict(v) for v in variants[(r.task, r.dataset, r.algo)]]
        varying = [k for k in r.settings if len({repr(v.get(k)) for v in seen}) > 1]
        # an empty setting (no teacher) reads as "none", not as a dangling "teacher="
        label = ", ".join(f"{k}={format_value(r.settings[k]) or 'none'}" for k in varying)
        group = groups.setdefault((r.task, r.dataset, r.algo, label), [])
        twin = next((other for other in group if other.seed == r.seed), None)
        if twin is not None:
            raise DroneOfflineError(
                f"{twin.path} and {r.path} are both seed {r.seed} of {r.algo} on {r.dataset} with "
                "the same settings: a table would count that run twice; remove one, or give a folder "
                "that holds one of them"
            )
        group.append(r)
    return dict(sorted(groups.items()))


def results_table(runs: list[Run]) -> list[dict[str, Any]]:
    """Per dataset, algorithm and settings: final normalised score mean, std and the seeds' range;
    from :data:`~droneoffline.experiments.stats.MIN_SEEDS` seeds the IQM and its 95% interval
    (None below); success, crash, seeds. ``spread`` holds the :class:`~stats.Spread`."""
    rows = []
    for (task, dataset, algo, label), group in group_runs(runs).items():
        final = np.array([r.final_score for r in group])
        cell = stats.spread(final)
        rows.append(
            {
                "task": task,
                "dataset": dataset,
                "algo": algo,
                "settings": label,
                **cell.as_dict(),
                "spread": cell,
                "success_rate": float(np.mean([r.final_success for r in group])),
                "crash_rate": float(np.mean([r.final_crash for r in group])),
                "seconds": float(np.mean([r.seconds for r in group])),
            }
        )
    return rows


def trains_online(algo: str) -> bool:
    """Whether an algorithm trains online (``teach``: SAC); an unknown name does not."""
    try:
        return registry.get(algo).online
    except DroneOfflineError:
        return False


def is_plain(run: Run) -> bool:
    """Whether a run has its algorithm's default settings (no aggregation, no ``--set``): a
    baseline run of its preset."""
    preset = str(run.settings.get("preset", "cpu"))
    try:
        defaults = registry.get(run.algo).defaults(preset)
    except DroneOfflineError:
        return False
    own = {k: v for k, v in run.settings.items() if k not in ("steps", "preset")}
    if defaults.get("teacher") == "" and own.get("teacher") == DEFAULT_TEACHER:
        own["teacher"] = ""  # the default teacher, as a run that aggregates records it
    return own == {k: v for k, v in defaults.items() if k in own} and set(own) <= set(defaults)


def paired_table(runs: list[Run], baseline: str) -> list[dict[str, Any]]:
    """Each algorithm minus ``baseline`` on the seeds both ran: the paired differences of the final
    normalised score, their mean, their range (and from 5 seeds a 95% bootstrap interval of the
    mean), and the seeds won.

    ``baseline`` is an algorithm, or several separated by commas (``bc,bc-10``): then the better
    of them on each seed (stricter than any one of them: the seed's maximum sits above each one's
    mean; CORL reports BC and 10%-BC apart). A group is paired
    with the baseline's plain runs (default settings) of the same dataset, preset and number of
    updates; seeds that not all of them ran are left out, as are the baselines' own rows.
    """
    names = tuple(baseline.split(","))
    groups = group_runs(runs)
    rows = []
    for (task, dataset, algo, label), group in groups.items():
        if algo in names and all(is_plain(r) for r in group):
            continue  # a baseline's own plain runs (its variants, e.g. with aggregation, stay)
        budget = (group[0].settings.get("preset"), group[0].settings.get("steps"))
        per_algo: dict[str, dict[int, Run]] = {name: {} for name in names}
        for key, members in groups.items():
            if key[:2] == (task, dataset) and key[2] in names:
                for r in members:
                    if (r.settings.get("preset"), r.settings.get("steps")) == budget and is_plain(r):
                        per_algo[key[2]][r.seed] = r
        seeds = set.intersection(*(set(m) for m in per_algo.values()))
        base = {
            seed: max((m[seed] for m in per_algo.values()), key=lambda r: r.final_score) for seed in seeds
        }
        pairs = sorted((r.seed, r.final_score - base[r.seed].final_score) for r in group if r.seed in base)
        if not pairs:
            continue
        diffs = np.array([d for _, d in pairs])
        paired = stats.paired_spread(diffs)
        rows.append(
            {
                "task": task,
                "dataset": dataset,
                "algo": algo,
                "settings": label,
                "baseline": baseline,
                "seeds": [s for s, _ in pairs],
                "differences": [float(d) for d in diffs],
                "mean_difference": paired.mean,
                "min_difference": paired.low,
                "max_difference": paired.high,
                "ci_low": None if paired.ci is None else paired.ci[0],
                "ci_high": None if paired.ci is None else paired.ci[1],
                "wins": paired.wins,
                "paired": paired,
            }
        )
    return rows


def add_paired(rows: list[dict[str, Any]], runs: list[Run], baseline: str) -> None:
    """Add :func:`paired_table`'s comparison with ``baseline`` to the matching rows of
    :func:`results_table` (keys ``baseline``, ``paired_seeds``, ``differences``, ``mean_difference``,
    ``difference_ci_low``, ``difference_ci_high``, ``wins``).

    Raises :class:`ResultsError` where there are no ``baseline`` runs at all.
    """
    for name in baseline.split(","):
        if not any(r.algo == name for r in runs):
            raise ResultsError(f"no finished {name} runs to compare with")
    paired = {(p["dataset"], p["algo"], p["settings"]): p for p in paired_table(runs, baseline)}
    for row in rows:
        p = paired.get((row["dataset"], row["algo"], row["settings"]))
        if p is not None:
            row.update(
                baseline=baseline,
                paired_seeds=p["seeds"],
                differences=p["differences"],
                mean_difference=p["mean_difference"],
                difference_ci_low=p["ci_low"],
                difference_ci_high=p["ci_high"],
                wins=p["wins"],
                paired=p["paired"],
            )
