"""Learning curves and results tables from a folder of runs (mean +- std over seeds, IQM with CI)."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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

    @property
    def finished(self) -> bool:
        return self.done >= self.total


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
    """Interquartile mean: the mean of the middle 50% (Agarwal et al., 2021)."""
    v = np.sort(np.asarray(values, dtype=float))
    n = len(v)
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return float(v[lo:hi].mean()) if hi > lo else float(v.mean())


def bootstrap_ci(values: np.ndarray, stat: object = iqm, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95% percentile bootstrap interval of ``stat`` over seeds."""
    rng = np.random.default_rng(seed)
    v = np.asarray(values, dtype=float)
    samples = [stat(rng.choice(v, size=len(v), replace=True)) for _ in range(n)]  # type: ignore[operator]
    return float(np.percentile(samples, 2.5)), float(np.percentile(samples, 97.5))


def results_table(runs: list[Run]) -> list[dict[str, object]]:
    """Per dataset and algorithm: final normalised score mean, std, IQM and its 95% CI, success, seeds."""
    groups: dict[tuple[str, str, str], list[Run]] = {}
    for r in runs:
        groups.setdefault((r.task, r.dataset, r.algo), []).append(r)
    rows = []
    for (task, dataset, algo), group in sorted(groups.items()):
        final = np.array([r.scores[-1] for r in group])
        lo, hi = bootstrap_ci(final)
        rows.append(
            {
                "task": task,
                "dataset": dataset,
                "algo": algo,
                "seeds": len(group),
                "mean": float(final.mean()),
                "std": float(final.std()),
                "iqm": iqm(final),
                "iqm_ci_low": lo,
                "iqm_ci_high": hi,
                "success_rate": float(np.mean([r.success[-1] for r in group])),
            }
        )
    return rows


ALGO_COLOURS = {"bc": "tab:grey", "cql": "tab:blue", "exp-cql": "tab:green", "adv-cql": "tab:red"}


def plot_learning_curves(runs: list[Run], out: Path) -> list[Path]:
    """One PNG per dataset: normalised score against updates, mean +- std over seeds, a line per algo.

    EXP-CQL trains on the task's expert data whatever the others get; its runs join every
    figure of their task, as the paper's ablation (figure 4) compares them.
    """
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for dataset in sorted({r.dataset for r in runs if r.algo != "exp-cql"} or {r.dataset for r in runs}):
        task = next(r.task for r in runs if r.dataset == dataset)
        members = [r for r in runs if r.dataset == dataset or (r.algo == "exp-cql" and r.task == task)]
        fig, ax = plt.subplots(figsize=(6, 4))
        for algo in sorted({r.algo for r in members}):
            group = [r for r in members if r.algo == algo]
            n = min(len(r.steps) for r in group)
            steps = group[0].steps[:n]
            scores = np.array([r.scores[:n] for r in group])
            colour = ALGO_COLOURS.get(algo)
            label = f"{algo} ({len(group)} seed{'s' if len(group) > 1 else ''})"
            if group[0].dataset != dataset:
                label = f"{algo} on {group[0].dataset} ({len(group)} seed{'s' if len(group) > 1 else ''})"
            ax.plot(steps, scores.mean(0), color=colour, label=label)
            ax.fill_between(
                steps, scores.mean(0) - scores.std(0), scores.mean(0) + scores.std(0), color=colour, alpha=0.2
            )
        ax.set(xlabel="updates", ylabel="normalised score", title=dataset)
        ax.axhline(100, color="black", lw=0.8, ls=":")
        ax.axhline(0, color="black", lw=0.8, ls=":")
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(out / f"curves_{dataset}.png")
        fig.savefig(paths[-1], dpi=120)
        plt.close(fig)
    return paths
