"""The README's results summary: each baseline's mean final score per dataset, and the best pure
offline RL method's paired lead on the better of BC and 10%-BC."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from droneoffline.algos.registry import run_preset
from droneoffline.experiments.note_blocks import plain_runs
from droneoffline.experiments.plots import (
    ResultsError,
    Run,
    find_runs,
    paired_table,
    split_finished,
    use_saved_evaluations,
)
from droneoffline.experiments.table import TablePlan, coverage, load_plan
from droneoffline.files import write_text

#: The columns of the headline table, in the order the field reads them.
HEADLINE_ALGOS = ("bc", "bc-10", "td3+bc", "iql", "cql", "adv-cql")
SUMMARY_BEGIN = "<!-- results summary: made by `make results-page` from benchmarks/cpu; do not edit -->"
SUMMARY_END = "<!-- end of results summary -->"


def headline_table(runs_dir: Path, evaluation: int | None = None, table: Path | None = None) -> str:
    """Per dataset, each baseline's mean final normalised score over its seeds, a markdown table
    for the README: plain runs (the algorithms' default settings) of the cpu preset's length;
    with a reference-table plan (``table``), the plan's datasets alone, in its order, at its
    preset's length. The last
    column is the best pure offline RL method's paired lead on the better of BC and 10%-BC
    (:func:`best_offline_leads`)."""
    plan = load_plan(table) if table is not None else None
    runs = (
        plain_runs(runs_dir, HEADLINE_ALGOS, evaluation, plan.preset, plan.steps)
        if plan is not None
        else plain_runs(runs_dir, HEADLINE_ALGOS, evaluation)
    )
    order = sorted({r.dataset for r in runs})
    if plan is not None:
        order = [d for d in plan.datasets if d in order]
        runs = [r for r in runs if r.dataset in order]
    if not runs:
        raise ResultsError(f"no finished runs of {', '.join(HEADLINE_ALGOS)} under {runs_dir}")
    algos = [a for a in HEADLINE_ALGOS if any(r.algo == a for r in runs)]
    lead = best_offline_leads(runs)
    head = ["dataset", *algos, "best offline RL minus max(BC, 10%-BC): mean, seeds' range, seeds ahead"]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---|" * (len(head) - 1)]
    for dataset in order:
        cells = []
        for algo in algos:
            scores = [r.final_score for r in runs if r.dataset == dataset and r.algo == algo]
            cells.append(f"{sum(scores) / len(scores):.1f} ({len(scores)})" if scores else "")
        cells.append(lead_cell(lead.get(dataset)))
        lines.append(f"| {dataset} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lead_cell(best: dict[str, Any] | None) -> str:
    """The summary's last cell: the lead, its interval and the seeds ahead; one seed has no
    interval to show (a bootstrap over one difference is that difference)."""
    if best is None:
        return ""
    lead = f"{best['algo']} {best['mean_difference']:+.1f}"
    if len(best["seeds"]) < 2:
        return f"{lead}, 1 seed so far"
    return f"{lead}, {best['paired'].interval_text()}, {best['wins']}/{len(best['seeds'])}"


#: The pure offline RL algorithms of the summary's last column (ADV-CQL adds teacher episodes
#: while it trains, so it is not compared with imitation of the data alone).
OFFLINE_RL = ("td3+bc", "iql", "cql")


def best_offline_leads(runs: list[Run]) -> dict[str, dict[str, Any]]:
    """Per dataset, the pure offline RL algorithm with the largest mean paired difference from
    the better of BC and 10%-BC on each seed (as :func:`paired_table` computes it)."""
    best: dict[str, dict[str, Any]] = {}
    for row in paired_table(runs, "bc,bc-10"):
        if row["algo"] in OFFLINE_RL and not row["settings"]:
            now = best.get(row["dataset"])
            if now is None or row["mean_difference"] > now["mean_difference"]:
                best[row["dataset"]] = row
    return best


def check_summary_target(readme: Path) -> str:
    """The text of ``readme``, which must hold the summary markers (else one line)."""
    try:
        text = readme.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ResultsError(f"cannot read {readme}: {getattr(err, 'strerror', None) or err}") from None
    if SUMMARY_BEGIN not in text or SUMMARY_END not in text:
        raise ResultsError(f"{readme} has no results summary markers ({SUMMARY_BEGIN} ... {SUMMARY_END})")
    return text


def _length(preset: str, steps: int | None = None) -> str:
    """A preset's updates, or a plan's own (``steps``)."""
    run = run_preset(preset)
    if steps is not None:
        return f"{steps:,} updates"
    gate = f", {run.gate_steps:,} on the gate task" if run.gate_steps != run.steps else ""
    return f"{run.steps:,} updates{gate}"


def plan_progress(plan: TablePlan, runs_dir: Path, evaluation: int | None = None) -> tuple[int, int]:
    """How many of ``plan``'s cells have every seed finished under ``runs_dir``, and how many
    cells it has."""
    runs, _ = split_finished(find_runs(runs_dir)) if runs_dir.is_dir() else ([], [])
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    found = coverage(plan, runs)
    want = set(plan.seeds)
    return sum({r.seed for r in group} == want for group in found.values()), len(plan.cells)


def summary_block(
    runs_dir: Path,
    evaluation: int | None = None,
    table: Path | None = None,
    sections: tuple[tuple[Path, Path], ...] = (),
) -> str:
    """What goes between the README's summary markers: each other preset's table (``sections``:
    its runs folder and plan) once every cell of its plan is complete, else a line saying how
    far it is; then the main table (:func:`headline_table`)."""
    parts = []
    for other_runs, other_plan in sections:
        other = load_plan(other_plan)
        done, cells = plan_progress(other, other_runs, evaluation)
        label = f"the {other.preset} preset (`{other_plan}`: {_length(other.preset, other.steps)})"
        if done == cells:
            parts += [f"At {label}:", "", headline_table(other_runs, evaluation, other_plan), ""]
        else:
            seeds = f"{len(other.seeds)} seed{'s' if len(other.seeds) != 1 else ''}"
            parts += [
                f"The table at {label} takes this place once every cell has its {seeds}: "
                f"{done} of {cells} cells have them so far; the [results page](docs/results.md) "
                "shows its runs as they land.",
                "",
            ]
    plan = load_plan(table) if table is not None else None
    preset = plan.preset if plan is not None else "cpu"
    where = f"`{table}`: " if table is not None else ""
    length = _length(preset, plan.steps if plan is not None else None)
    parts += [f"At the {preset} preset ({where}{length}):", "", headline_table(runs_dir, evaluation, table)]
    return "\n".join(parts)


def write_summary(
    readme: Path,
    runs_dir: Path,
    evaluation: int | None = None,
    table: Path | None = None,
    sections: tuple[tuple[Path, Path], ...] = (),
) -> None:
    """Put :func:`summary_block` between the summary markers of ``readme``."""
    text = check_summary_target(readme)
    head, rest = text.split(SUMMARY_BEGIN, 1)
    _, tail = rest.split(SUMMARY_END, 1)
    made = summary_block(runs_dir, evaluation, table, sections)
    write_text(readme, f"{head}{SUMMARY_BEGIN}\n{made}\n{SUMMARY_END}{tail}")
