"""A markdown report of a folder of runs: results table, figures, the commands and versions behind them."""

from __future__ import annotations

import json
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from droneoffline.algos.registry import command_line
from droneoffline.experiments.plots import (
    ResultsError,
    Run,
    describe_unfinished,
    find_runs,
    paired_table,
    plot_learning_curves,
    results_table,
    split_finished,
    use_saved_evaluations,
)
from droneoffline.runs import RunConfig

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
    return command_line(RunConfig.from_json(json.loads((run.path / "config.json").read_text())))


def write_report(runs_dir: Path, out: Path, evaluation: int | None = None) -> Path:
    """Results table, learning curves (drawn into ``<out dir>/figures``) and reproduction details.

    ``evaluation``: take final scores from each run's saved ``evaluate --episodes N``.
    Raises :class:`~droneoffline.experiments.plots.ResultsError` where there are no finished
    runs, or a run has no such evaluation.
    """
    runs, unfinished = split_finished(find_runs(runs_dir))
    if not runs:
        raise ResultsError(f"no finished runs with evaluations under {runs_dir}")
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    source = (
        f"`droneoffline evaluate RUN --episodes {evaluation}` of each final model"
        if evaluation is not None
        else "each run's last periodic evaluation"
    )
    figures = plot_learning_curves(runs, out.parent / "figures")
    lines = [
        f"# droneoffline report: {runs_dir}",
        "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')} from {len(runs)} runs"
        + (f"; {describe_unfinished(unfinished)}." if unfinished else "."),
        "",
        "## Results",
        "",
        "Final normalised score (100 = the expert teacher, 0 = random actions; from "
        f"{source}) over seeds; IQM with a 95% percentile-bootstrap interval.",
        "",
        "| dataset | algo | settings | seeds | mean | std | IQM | IQM 95% CI | success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results_table(runs):
        lines.append(
            f"| {r['dataset']} | {r['algo']} | {r['settings']} | {r['seeds']} | {r['mean']:.1f} | "
            f"{r['std']:.1f} | {r['iqm']:.1f} | [{r['iqm_ci_low']:.1f}, {r['iqm_ci_high']:.1f}] | "
            f"{r['success_rate']:.0%} |"
        )
    paired = paired_table(runs, "bc")
    if paired:
        lines += [
            "",
            "### Paired with BC",
            "",
            "Each algorithm's final normalised score minus BC's on the same seed (same dataset, "
            "preset and updates); the mean with a 95% percentile-bootstrap interval, and the seeds won.",
            "",
            "| dataset | algo | settings | seeds | minus BC | 95% CI | wins | differences |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for p in paired:
            diffs = ", ".join(f"{d:+.1f}" for d in p["differences"])
            lines.append(
                f"| {p['dataset']} | {p['algo']} | {p['settings']} | {len(p['seeds'])} | "
                f"{p['mean_difference']:+.1f} | [{p['ci_low']:+.1f}, {p['ci_high']:+.1f}] | "
                f"{p['wins']}/{len(p['seeds'])} | {diffs} |"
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
