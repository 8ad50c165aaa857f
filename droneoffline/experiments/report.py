"""A markdown report of a folder of runs: results table, figures, the commands and versions behind them."""

from __future__ import annotations

import json
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from droneoffline.experiments.plots import (
    Run,
    describe_unfinished,
    find_runs,
    plot_learning_curves,
    results_table,
    split_finished,
)

PACKAGES = ("droneoffline", "d3rlpy", "torch", "gymnasium", "minari", "pybullet", "numpy", "ray")


def versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def command_of(run: Run) -> str:
    """The ``droneoffline train`` command that reproduces a run, from its config.json."""
    cfg = json.loads((run.path / "config.json").read_text())
    parts = [
        "droneoffline train",
        f"--algo {cfg['algo']}",
        f"--dataset {cfg['dataset']}",
        f"--seed {cfg['seed']}",
        f"--steps {cfg['steps']}",
        f"--preset {cfg['preset']}",
        f"--eval-every {cfg['eval_every']}",
        f"--eval-episodes {cfg['eval_episodes']}",
    ]
    if cfg["algo"] == "adv-cql":
        parts += [
            f"--teacher {cfg['teacher']}",
            f"--advice-weight {cfg['advice_weight']:g}",
            f"--aggregate-every {cfg['aggregate_every']}",
            f"--aggregate-episodes {cfg['aggregate_episodes']}",
        ]
    return " ".join(parts)


def write_report(runs_dir: Path, out: Path) -> Path:
    """Results table, learning curves (drawn into ``<out dir>/figures``) and reproduction details."""
    runs, unfinished = split_finished(find_runs(runs_dir))
    if not runs:
        raise FileNotFoundError(f"no finished runs with evaluations under {runs_dir}")
    figures = plot_learning_curves(runs, out.parent / "figures")
    lines = [
        f"# droneoffline report: {runs_dir}",
        "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')} from {len(runs)} runs"
        + (f"; {describe_unfinished(unfinished)}." if unfinished else "."),
        "",
        "## Results",
        "",
        "Final normalised score (100 = the expert teacher, 0 = random actions) over seeds; IQM with a "
        "95% percentile-bootstrap interval.",
        "",
        "| dataset | algo | seeds | mean | std | IQM | IQM 95% CI | success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results_table(runs):
        lines.append(
            f"| {r['dataset']} | {r['algo']} | {r['seeds']} | {r['mean']:.1f} | {r['std']:.1f} | "
            f"{r['iqm']:.1f} | [{r['iqm_ci_low']:.1f}, {r['iqm_ci_high']:.1f}] | {r['success_rate']:.0%} |"
        )
    lines += ["", "## Learning curves", ""]
    for fig in figures:
        lines += [f"![{fig.stem}]({fig.relative_to(out.parent)})", ""]
    lines += [
        "## Commands",
        "",
        "Each run, as `droneoffline train` reproduces it (datasets: `droneoffline datasets build ID`):",
        "",
        "```",
    ]
    lines += sorted({command_of(r) + f"  # {r.path}" for r in runs})
    lines += ["```", "", "## Versions", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in versions().items()]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out
