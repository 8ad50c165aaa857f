"""Learning curves and results tables from a folder of runs (mean +- std over seeds, IQM with CI)."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from droneoffline.algos import registry
from droneoffline.algos.aggregation import DEFAULT_TEACHER
from droneoffline.algos.registry import format_value
from droneoffline.data.ids import parse_dataset_id
from droneoffline.errors import DroneOfflineError
from droneoffline.evaluate import final_evaluation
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
        if _online(run.algo):  # a teach run: its evaluations are in its metrics.csv
            continue
        found = final_evaluation(run.path, run.done, episodes)
        if found is None:
            missing.append(run)
            continue
        run.final = (float(found["normalized_score"]), float(found["success_rate"]))
        run.final_crash_rate = float(found.get("crash_rate", float("nan")))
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
    """Every run (a folder with config.json and a non-empty metrics.csv) below ``root``."""
    runs = []
    for cfg_path in sorted(root.rglob("config.json")):
        metrics = cfg_path.parent / "metrics.csv"
        if not metrics.exists():
            continue
        cfg = json.loads(cfg_path.read_text())
        with metrics.open() as f:
            rows = [r for r in csv.DictReader(f) if r.get("normalized_score")]
        if not rows:
            continue
        state = cfg_path.parent / "state.json"
        done = int(json.loads(state.read_text())["step"]) if state.exists() else int(rows[-1]["step"])
        runs.append(
            Run(
                cfg_path.parent,
                cfg["task"],
                cfg["algo"],
                cfg["dataset"],
                int(cfg["seed"]),
                np.array([int(r["step"]) for r in rows]),
                np.array([float(r["normalized_score"]) for r in rows]),
                np.array([float(r["success_rate"]) for r in rows]),
                done,
                int(cfg.get("steps") or done),
                algo_settings(cfg),
                crash=np.array([float(r.get("crash_rate") or "nan") for r in rows]),
                seconds=float(rows[-1].get("seconds") or 0.0),
            )
        )
    return runs


def split_finished(runs: list[Run]) -> tuple[list[Run], list[Run]]:
    """The finished runs, and the ones still training or interrupted (left out of tables and plots)."""
    return [r for r in runs if r.finished], [r for r in runs if not r.finished]


def describe_unfinished(runs: list[Run]) -> str:
    shown = ", ".join(f"{r.path} ({r.done} of {r.total} updates)" for r in runs[:3])
    more = f" and {len(runs) - 3} more" if len(runs) > 3 else ""
    return f"left out {len(runs)} unfinished run{'s' if len(runs) > 1 else ''}: {shown}{more}"


def iqm(values: np.ndarray) -> float:
    """Interquartile mean (Agarwal et al., 2021): the mean of the middle 50%, ``scipy.stats.trim_mean``."""
    return float(stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def bootstrap_ci(
    values: np.ndarray, stat: Callable[..., Any] = iqm, n: int = 2000, seed: int = 0
) -> tuple[float, float]:
    """95% percentile-bootstrap interval of ``stat`` over seeds (``scipy.stats.bootstrap``).

    One value has no spread to resample: its interval is the value itself.
    """
    v = np.asarray(values, dtype=float)
    if len(v) < 2 or np.all(v == v[0]):
        return float(stat(v)), float(stat(v))
    result = stats.bootstrap(
        (v,),
        stat,
        n_resamples=n,
        confidence_level=0.95,
        method="percentile",
        vectorized=False,
        rng=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def _groups(runs: list[Run]) -> dict[tuple[str, str, str, str], list[Run]]:
    """Runs by task, dataset, algorithm and settings label, in sorted order.

    The label names the settings in which runs of one dataset and algorithm differ (e.g.
    ``steps=20000``), and is empty where they all share their settings.
    """
    variants: dict[tuple[str, str, str], set[tuple]] = {}
    for r in runs:
        variants.setdefault((r.task, r.dataset, r.algo), set()).add(tuple(r.settings.items()))
    groups: dict[tuple[str, str, str, str], list[Run]] = {}
    for r in runs:
        seen = [dict(v) for v in variants[(r.task, r.dataset, r.algo)]]
        varying = [k for k in r.settings if len({repr(v.get(k)) for v in seen}) > 1]
        label = ", ".join(f"{k}={format_value(r.settings[k])}" for k in varying)
        groups.setdefault((r.task, r.dataset, r.algo, label), []).append(r)
    return dict(sorted(groups.items()))


def results_table(runs: list[Run]) -> list[dict[str, Any]]:
    """Per dataset, algorithm and settings: final normalised score mean, std, IQM and its 95% CI,
    success, seeds."""
    rows = []
    for (task, dataset, algo, label), group in _groups(runs).items():
        final = np.array([r.final_score for r in group])
        lo, hi = bootstrap_ci(final)
        rows.append(
            {
                "task": task,
                "dataset": dataset,
                "algo": algo,
                "settings": label,
                "seeds": len(group),
                "mean": float(final.mean()),
                "std": float(final.std()),
                "iqm": iqm(final),
                "iqm_ci_low": lo,
                "iqm_ci_high": hi,
                "success_rate": float(np.mean([r.final_success for r in group])),
                "crash_rate": float(np.mean([r.final_crash for r in group])),
                "seconds": float(np.mean([r.seconds for r in group])),
            }
        )
    return rows


def _online(algo: str) -> bool:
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
    normalised score, their mean with a 95% bootstrap interval, and the seeds won.

    ``baseline`` is an algorithm, or several separated by commas (``bc,bc-10``): then the better
    of them on each seed, as CORL compares with the better of BC and 10%-BC. A group is paired
    with the baseline's plain runs (default settings) of the same dataset, preset and number of
    updates; seeds that not all of them ran are left out, as are the baselines' own rows.
    """
    names = tuple(baseline.split(","))
    groups = _groups(runs)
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
        lo, hi = bootstrap_ci(diffs, stat=np.mean)
        rows.append(
            {
                "task": task,
                "dataset": dataset,
                "algo": algo,
                "settings": label,
                "baseline": baseline,
                "seeds": [s for s, _ in pairs],
                "differences": [float(d) for d in diffs],
                "mean_difference": float(diffs.mean()),
                "ci_low": lo,
                "ci_high": hi,
                "wins": int((diffs > 0).sum()),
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
            )


ALGO_COLOURS = {
    "bc": "tab:grey",
    "bc-10": "tab:brown",
    "cql": "tab:blue",
    "exp-cql": "tab:green",
    "adv-cql": "tab:red",
    "sac": "tab:purple",
    "iql": "tab:cyan",
    "td3+bc": "tab:orange",
}


def _seeds(group: list[Run]) -> str:
    return f"{len(group)} seed{'s' if len(group) > 1 else ''}"


def _draw_mean_std(ax: Any, group: list[Run], colour: str | None, style: str, label: str) -> None:
    """A group's normalised score against updates: the mean over its runs and a +- std band
    (over the evaluations all of them reached)."""
    n = min(len(r.steps) for r in group)
    steps = group[0].steps[:n]
    scores = np.array([r.scores[:n] for r in group])
    ax.plot(steps, scores.mean(0), color=colour, ls=style, label=label)
    ax.fill_between(
        steps, scores.mean(0) - scores.std(0), scores.mean(0) + scores.std(0), color=colour, alpha=0.2
    )


def _finish(fig: Any, ax: Any, path: Path) -> Path:
    """The expert's and random actions' levels, the legend; the figure saved to ``path`` and closed."""
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    ax.axhline(100, color="black", lw=0.8, ls=":")
    ax.axhline(0, color="black", lw=0.8, ls=":")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _alias(dataset: str) -> str:
    try:
        return parse_dataset_id(dataset).alias
    except DroneOfflineError:
        return dataset


def plot_exp_cql(runs: list[Run], out: Path) -> list[Path]:
    """The paper's figure 4, one PNG per dataset that ADV-CQL trained on: ADV-CQL and CQL on it
    beside EXP-CQL, CQL trained on the task's expert data (``<task>-expert-v0``, or runs of the
    ``exp-cql`` algorithm). Plain runs only (each algorithm's default settings); a dataset whose
    task has no EXP-CQL runs gets no figure."""
    import matplotlib  # noqa: PLC0415  (matplotlib: slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    paths = []
    for dataset in sorted({r.dataset for r in runs if r.algo == "adv-cql" and is_plain(r)}):
        first = next(r for r in runs if r.dataset == dataset and r.algo == "adv-cql" and is_plain(r))
        task, length = first.task, (first.settings.get("preset"), first.settings.get("steps"))
        # runs of the same preset and length as ADV-CQL's, so that the three lines compare
        plain = [
            r for r in runs if is_plain(r) and (r.settings.get("preset"), r.settings.get("steps")) == length
        ]
        # CQL on the expert data, each seed once: a cql run on expert-v0, else an exp-cql one
        expert = [
            r
            for r in plain
            if r.task == task and r.algo == "cql" and _alias(r.dataset) == f"{task}-expert-v0"
        ]
        have = {r.seed for r in expert}
        expert += [r for r in plain if r.task == task and r.algo == "exp-cql" and r.seed not in have]
        if not expert or _alias(dataset) == f"{task}-expert-v0":
            continue
        lines = [
            ("ADV-CQL", [r for r in plain if r.dataset == dataset and r.algo == "adv-cql"], "adv-cql"),
            ("CQL", [r for r in plain if r.dataset == dataset and r.algo == "cql"], "cql"),
            (f"EXP-CQL (CQL on {task}-expert-v0)", expert, "exp-cql"),
        ]
        out.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(6, 4))
        for name, group, colour in lines:
            if group:
                _draw_mean_std(ax, group, ALGO_COLOURS[colour], "-", f"{name} ({_seeds(group)})")
        ax.set(
            xlabel="updates", ylabel="normalised score", title=f"ADV-CQL, CQL and EXP-CQL: {_alias(dataset)}"
        )
        paths.append(_finish(fig, ax, out / f"exp_cql_{dataset.replace('/', '_')}.png"))
    return paths


def _joins_task(algo: str) -> bool:
    """Whether an algorithm's runs join every figure of their task: EXP-CQL (it trains on the
    task's expert data whatever the others get) and online SAC (it has no dataset)."""
    algorithm = registry.get(algo) if algo in registry.names() else None
    return algorithm is not None and (algorithm.dataset_kind is not None or algorithm.online)


def plot_learning_curves(runs: list[Run], out: Path) -> list[Path]:
    """One PNG per dataset: normalised score against updates, mean +- std over seeds, a line per
    algorithm and settings (see :func:`results_table`).

    EXP-CQL trains on the task's expert data whatever the others get, and online SAC
    (``teach``) on no dataset; their runs join every figure of their task, as the paper's
    figures 3 and 4 compare them. SAC's steps are environment steps, one update each.
    """
    import matplotlib  # noqa: PLC0415  (matplotlib: slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    # a figure per dataset; a task with only joining runs (SAC alone) gets one of its own
    own = {r.dataset for r in runs if not _joins_task(r.algo)}
    covered = {r.task for r in runs if r.dataset in own}
    alone = {r.dataset for r in runs if _joins_task(r.algo) and r.task not in covered}
    for dataset in sorted(own | alone):
        task = next(r.task for r in runs if r.dataset == dataset)
        members = [r for r in runs if r.dataset == dataset or (_joins_task(r.algo) and r.task == task)]
        fig, ax = plt.subplots(figsize=(6, 4))
        styles = ("-", "--", "-.", ":")
        drawn: dict[str, int] = {}
        for (_, group_dataset, algo, settings), group in _groups(members).items():
            colour = ALGO_COLOURS.get(algo)
            style = styles[drawn.get(algo, 0) % len(styles)]
            drawn[algo] = drawn.get(algo, 0) + 1
            online = _online(algo)
            name = (
                f"{algo} (online)"
                if online
                else algo
                if group_dataset == dataset
                else f"{algo} on {group_dataset}"
            )
            extra = f", {settings}" if settings else ""
            _draw_mean_std(ax, group, colour, style, f"{name} ({_seeds(group)}{extra})")
        ax.set(xlabel="updates", ylabel="normalised score", title=dataset)
        lengths = [int(r.steps[-1]) for r in members if len(r.steps)]
        if lengths and max(lengths) > 10 * min(lengths):
            # online SAC's 200,000 steps beside 10,000 offline updates: both readable on a log axis
            ax.set_xscale("log")
            ax.set_xlabel("updates (log scale)")
        paths.append(_finish(fig, ax, out / f"curves_{dataset.replace('/', '_')}.png"))
    return paths
