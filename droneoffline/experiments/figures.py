"""The figures of a folder of runs: learning curves per dataset (the paper's figure 3) and
ADV-CQL, CQL and EXP-CQL side by side (its figure 4), mean +- std over seeds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos import registry
from droneoffline.data.ids import parse_dataset_id
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.plots import Run, group_runs, is_plain, trains_online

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
    try:
        algorithm = registry.get(algo)
    except DroneOfflineError:  # an algorithm this version does not know joins nothing
        return False
    return algorithm.dataset_kind is not None or algorithm.online


def plot_learning_curves(runs: list[Run], out: Path) -> list[Path]:
    """One PNG per dataset: normalised score against updates, mean +- std over seeds, a line per
    algorithm and settings (see :func:`results_table`).

    EXP-CQL trains on the task's expert data whatever the others get, and online SAC
    (``teach``) on no dataset; their runs join every figure of their task, as the paper's
    figures 3 and 4 compare them. SAC's steps are environment steps (the x axis says so), one
    update each or ``updates_per_step``.
    """
    import matplotlib  # noqa: PLC0415  (matplotlib: slow to import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: slow to import)

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    # a figure per dataset; a task with only joining runs (SAC, EXP-CQL) gets one of its own,
    # named after the first of their datasets
    own = {r.dataset for r in runs if not _joins_task(r.algo)}
    covered = {r.task for r in runs if r.dataset in own}
    alone: dict[str, str] = {}
    for r in sorted(runs, key=lambda r: r.dataset):
        if _joins_task(r.algo) and r.task not in covered:
            alone.setdefault(r.task, r.dataset)
    for dataset in sorted(own | set(alone.values())):
        task = next(r.task for r in runs if r.dataset == dataset)
        members = [r for r in runs if r.dataset == dataset or (_joins_task(r.algo) and r.task == task)]
        fig, ax = plt.subplots(figsize=(6, 4))
        styles = ("-", "--", "-.", ":")
        drawn: dict[str, int] = {}
        for (_, group_dataset, algo, settings), group in group_runs(members).items():
            colour = ALGO_COLOURS.get(algo)
            style = styles[drawn.get(algo, 0) % len(styles)]
            drawn[algo] = drawn.get(algo, 0) + 1
            online = trains_online(algo)
            name = (
                f"{algo} (online)"
                if online
                else algo
                if group_dataset == dataset
                else f"{algo} on {group_dataset}"
            )
            extra = f", {settings}" if settings else ""
            _draw_mean_std(ax, group, colour, style, f"{name} ({_seeds(group)}{extra})")
        # online SAC counts environment steps (a run may make more than one update a step)
        xlabel = (
            "updates; online SAC: environment steps"
            if any(trains_online(r.algo) for r in members)
            else "updates"
        )
        ax.set(xlabel=xlabel, ylabel="normalised score", title=dataset)
        lengths = [int(r.steps[-1]) for r in members if len(r.steps)]
        if lengths and max(lengths) > 10 * min(lengths):
            # online SAC's 200,000 steps beside 10,000 offline updates: both readable on a log axis
            ax.set_xscale("log")
            ax.set_xlabel(f"{xlabel} (log scale)")
        paths.append(_finish(fig, ax, out / f"curves_{dataset.replace('/', '_')}.png"))
    return paths
