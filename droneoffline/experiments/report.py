"""A markdown report of a folder of runs: results table, figures, the commands and versions behind them."""

from __future__ import annotations

import dataclasses
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos.registry import FINAL_EPISODES, command_line, preset_summary, run_preset
from droneoffline.errors import read_json
from droneoffline.experiments.figures import plot_exp_cql, plot_learning_curves
from droneoffline.experiments.plots import (
    ResultsError,
    Run,
    describe_unfinished,
    find_runs,
    is_plain,
    paired_table,
    results_table,
    split_finished,
    use_saved_evaluations,
)
from droneoffline.experiments.robustness import flown_cells, flown_over, flown_runs, robustness_section
from droneoffline.experiments.score_tables import compact_section, paired_section
from droneoffline.experiments.stats import MIN_SEEDS
from droneoffline.experiments.table import TablePlan, coverage_section, load_plan
from droneoffline.experiments.transfer_page import TRANSFER_TO_RUN, transfer_runs, transfer_section
from droneoffline.files import write_text
from droneoffline.runs import RunConfig, run_versions

#: The reference table's row every algorithm is flown in the scenarios on (``benchmarks/scenarios``):
#: its ranking of the shifts picks the scenarios of the shifted-task data.
HOVER_ROW = ("hover-medium-replay-v0", "hover-expert-v0")


def shifted_scenarios() -> tuple[str, ...]:
    """The scenarios the suite's shifted-task recipes fly (``scenario = ...``), each once."""
    from droneoffline.data.storage import default_recipes_dir  # noqa: PLC0415  (the recipes, only here)
    from droneoffline.data.suite.recipes import load_recipes  # noqa: PLC0415  (the same)

    book = load_recipes(default_recipes_dir())
    return tuple(sorted({r.scenario for r in book.values() if r.scenario is not None}))


def run_versions_table(runs: list[Run]) -> list[tuple[str, str]]:
    """Each recorded version and the runs made with it: one value, or each value with its count."""
    seen: dict[str, dict[str, int]] = {}
    for run in runs:
        recorded = run_versions(run.path) or {"python": "not recorded"}
        for key, value in recorded.items():
            seen.setdefault(key, {})
            seen[key][value] = seen[key].get(value, 0) + 1
    rows = []
    for key, values in seen.items():
        if len(values) == 1:
            rows.append((key, next(iter(values))))
        else:
            shown = (f"{v} ({n} run{'s' if n > 1 else ''})" for v, n in sorted(values.items()))
            rows.append((key, "; ".join(shown)))
    return rows


def command_of(run: Run) -> str:
    """The ``droneoffline train`` command that reproduces a run, from its config.json, with the
    dataset's current id (a deprecated id's new name holds the same episodes)."""
    cfg = RunConfig.from_json(read_json(run.path / "config.json", "the run's config"))
    return command_line(dataclasses.replace(cfg, dataset=run.dataset))


def write_report(
    runs_dir: Path,
    out: Path,
    evaluation: int | None = None,
    transfer: Path | tuple[Path, ...] | None = None,
    table: Path | None = None,
    *,
    sections: tuple[tuple[Path, Path], ...] = (),
    timing: Path | None = None,
    robustness: tuple[Path, ...] = (),
    wide: bool = False,
) -> Path:
    """Results table, learning curves (drawn into ``<out dir>/figures``) and reproduction details.

    ``evaluation``: take final scores from each run's saved ``evaluate --episodes N``.
    ``table``: a reference-table plan (:mod:`droneoffline.experiments.table`); the page's
    section of its preset opens with the compact table, then the plan's coverage by the
    finished runs. ``sections``: another preset's ``(runs folder, plan)`` each, a section of its
    own before the main one's; the runs left in it are estimated, where a column has no
    finished run yet, from the time per update of ``timing``'s runs (the budget study's).
    ``robustness``: folders of runs flown in the scenarios whose rows join the robustness table
    (kept apart from ``runs_dir`` because their cells would count twice in the score tables).
    ``wide``: the page opens with :data:`WIDE_FRONT`, so that on the site it takes the width of
    the side bars too (its tables fit a 1,300-pixel window).
    Raises :class:`~droneoffline.experiments.plots.ResultsError` where there are no finished
    runs, or a run has no such evaluation.
    """
    # figures are drawn into a hidden folder beside the page, and moved beside it at the end
    staged = out.parent / f".figures-{uuid.uuid4().hex}"
    made = [d for d in (out.parent, *out.parent.parents) if not d.exists()]
    try:
        return _write_report(
            runs_dir,
            out,
            staged,
            evaluation=evaluation,
            transfer=transfer,
            table=table,
            sections=sections,
            timing=timing,
            robustness=robustness,
            wide=wide,
        )
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        for folder in made:  # the folders made for a page that was not written
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise
    finally:
        shutil.rmtree(staged, ignore_errors=True)


def _write_report(
    runs_dir: Path,
    out: Path,
    staged: Path,
    *,
    evaluation: int | None,
    transfer: Path | tuple[Path, ...] | None,
    table: Path | None,
    sections: tuple[tuple[Path, Path], ...] = (),
    timing: Path | None = None,
    robustness: tuple[Path, ...] = (),
    wide: bool = False,
) -> Path:
    """:func:`write_report`, its figures drawn into ``staged`` first."""
    if not runs_dir.is_dir():
        raise ResultsError(f"no folder {runs_dir}")
    check_page_target(out)
    studies = (transfer,) if isinstance(transfer, Path) else transfer or ()
    finetuned = [(folder, transfer_runs(folder)) for folder in studies]  # checked before anything is drawn
    plan = load_plan(table) if table is not None else None
    runs, unfinished = split_finished(find_runs(runs_dir))
    if not runs:
        raise ResultsError(f"no finished runs with evaluations under {runs_dir}")
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    source = (
        f"`droneoffline evaluate RUN --episodes {evaluation}` of each final model (online SAC: its "
        "last periodic evaluation)"
        if evaluation is not None
        else "each run's last periodic evaluation"
    )
    clock = seconds_per_update([r for r in runs if is_plain(r)])
    if timing is not None and timing.is_dir():
        clock.update(seconds_per_update(split_finished(find_runs(timing))[0]))
    others = [_preset_part(d, p, evaluation, source, clock) for d, p in sections]  # checked first
    flown = flown_runs(robustness, evaluation)  # checked first too
    figures = plot_learning_curves(runs, staged)
    lines = [
        f"{PAGE_HEAD}{', '.join(str(d) for d in (runs_dir, *(d for d, _ in sections)))}",
        "",
        f"Generated by `droneoffline report` from {len(runs)} runs"
        + (f" under {runs_dir}" if sections else "")
        + (f"; {describe_unfinished(unfinished)}." if unfinished else "."),
        "",
    ]
    for part in others:
        lines += part
    if plan is not None and table is not None:
        lines += [
            preset_heading(plan),
            "",
            *compact_section(runs, plan.datasets, source),
            *coverage_section(plan, runs, table, runs_dir, evaluation, heading="### The reference table"),
        ]
    else:
        lines += ["## Results", "", *compact_section(runs, None, source)]
    lines += preset_cells(runs, source)
    lines += [
        "",
        *robustness_section(
            flown_over(runs, flown),
            evaluation or FINAL_EPISODES,
            row_datasets=HOVER_ROW if flown else (),
            shifted_data=shifted_scenarios(),
        ),
    ]
    lines += paired_section(
        paired_table(runs, "bc"),
        "Paired with BC",
        "plain BC's (no aggregation)",
        "minus BC",
    )
    lines += paired_section(
        paired_table(runs, "bc,bc-10"),
        "Paired with the better of BC and 10%-BC",
        "the better of plain BC's and 10%-BC's on that seed (10%-BC is CORL's filtered BC; the "
        "seed's higher of the two is stricter than either baseline alone)",
        "minus best",
    )
    lines += ["", "## Learning curves", ""]
    for fig in figures:
        lines += [f"![{fig.stem}](figures/{fig.name})", ""]
    exp_cql = plot_exp_cql(runs, staged)
    lines += [
        "## ADV-CQL, CQL and EXP-CQL",
        "",
        "The paper's figure 4: ADV-CQL and CQL on a dataset beside EXP-CQL, CQL on the task's "
        "expert data (`<task>-expert-v0`); plain runs, mean +- std over seeds.",
        "",
    ]
    if not exp_cql:
        lines += [
            "No figure yet: it needs CQL runs on a task's expert-v0 beside ADV-CQL and CQL on its "
            "other data.",
            "",
        ]
    for fig in exp_cql:
        lines += [f"![{fig.stem}](figures/{fig.name})", ""]
    for folder, runs_there in finetuned:
        lines += transfer_section(folder, runs_there, staged)
    if not finetuned and table is not None:
        lines += TRANSFER_TO_RUN
    lines += [
        "## Commands",
        "",
        "Each run, as `droneoffline train` (online SAC: `droneoffline teach`) reproduces it (datasets: "
        "`droneoffline datasets get ID`):",
        "",
        "```",
    ]
    lines += sorted({command_of(r) + f"  # {r.path}" for r in runs})
    lines += ["```", "", "## Versions", "", "As the runs recorded them (`RUN/versions.json`).", ""]
    lines += ["| | |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in run_versions_table(runs)]
    _move_figures(staged, out)
    write_text(out, (WIDE_FRONT if wide else "") + "\n".join(lines) + "\n")
    return out


def preset_heading(plan: TablePlan) -> str:
    """A plan's section heading: its preset and its number of updates."""
    run = run_preset(plan.preset)
    if plan.steps is not None:
        return f"## The {plan.preset} preset: {plan.steps:,} updates"
    gate = f" ({run.gate_steps:,} on the gate task)" if run.gate_steps != run.steps else ""
    return f"## The {plan.preset} preset: {run.steps:,} updates{gate}"


def cell_lines(rows: list[dict[str, Any]], source: str, heading: str = "### Every cell") -> list[str]:
    """The long table of every (dataset, algorithm, settings) cell of :func:`results_table`."""
    lines = [
        heading,
        "",
        "Final normalised score (100 = the expert teacher, 0 = random actions; from "
        f"{source}) over seeds: mean +- std (the seeds' population std, ddof 0), and the seeds' "
        f"range (lowest, highest) below {MIN_SEEDS} seeds; from {MIN_SEEDS} seeds the IQM (the mean "
        "after cutting a quarter of the seeds at each end, scipy's trim_mean) with a 95% "
        "percentile-bootstrap interval instead.",
        "",
        "| dataset | algo | settings | seeds | mean +- std | range, or IQM [95% CI] | success | crash "
        "| wall time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['algo']} | {r['settings']} | {r['seeds']} | {r['mean']:.1f} +- "
            f"{r['std']:.1f} | {r['spread'].interval_text()} | {r['success_rate']:.0%} | "
            f"{r['crash_rate']:.0%} | {r['seconds'] / 60:.1f} min |"
        )
    lines += [
        "",
        "Seeds: the finished runs of the row (a row whose runs are still training shows the seeds "
        "done so far). Wall time: the mean training time of one run, evaluations included, on the "
        "machine that ran it.",
    ]
    most = max(r["seeds"] for r in rows)
    short = [r for r in rows if r["seeds"] < most and r["algo"] != "sac"]
    if short:
        shown = ", ".join(
            f"{r['dataset']} {r['algo']}"
            + (f" ({r['settings']})" if r["settings"] else "")
            + f": {r['seeds']}"
            for r in short
        )
        lines += [
            "",
            f"Partial: {len(short)} rows have fewer than {most} seeds so far ({shown}).",
        ]
    if any(r["settings"] for r in rows):
        lines += [
            "Runs of one dataset and algorithm that differ in their settings are kept apart: the "
            "settings column names what differs (e.g. BC with aggregation beside plain BC).",
        ]
    return lines


def preset_cells(runs: list[Run], source: str) -> list[str]:
    """The every-cell table; runs of more than one preset get one each, said so above them."""
    by_preset: dict[str, list[Run]] = {}
    for r in runs:
        by_preset.setdefault(str(r.settings.get("preset", "cpu")), []).append(r)
    if len(by_preset) == 1:
        return cell_lines(results_table(runs), source)
    lines = [
        f"The runs are of {len(by_preset)} presets ({', '.join(sorted(by_preset))}): each has a table "
        "of its own below, since a run's score depends on its preset's networks and length.",
        "",
    ]
    for preset, members in sorted(by_preset.items()):
        lines += [
            *cell_lines(results_table(members), source, heading=f"### Every cell: the {preset} preset"),
            "",
        ]
    return lines


def seconds_per_update(runs: list[Run]) -> dict[str, float]:
    """Each algorithm's mean wall time per update over ``runs`` (evaluations included)."""
    per: dict[str, list[float]] = {}
    for r in runs:
        if r.done:
            per.setdefault(r.algo, []).append(r.seconds / r.done)
    return {algo: float(np.mean(v)) for algo, v in per.items()}


def _preset_part(
    runs_dir: Path, plan_path: Path, evaluation: int | None, source: str, clock: dict[str, float]
) -> list[str]:
    """Another preset's section: its compact table (or that none has finished), the coverage of
    its plan, and its every-cell table; its runs folder may not exist yet."""
    plan = load_plan(plan_path)
    runs, unfinished = split_finished(find_runs(runs_dir)) if runs_dir.is_dir() else ([], [])
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    run = run_preset(plan.preset)
    lines = [
        preset_heading(plan),
        "",
        f"The runs kept under `{runs_dir}`, for the plan `{plan_path}`: {preset_summary(plan.preset)}, "
        f"evaluated on {run.eval_episodes} episodes every {run.eval_every:,} updates"
        + (f", each final model flown in the `{plan.scenario}` scenarios too" if plan.scenario else "")
        + "."
        + (f" Still training: {describe_unfinished(unfinished)}." if unfinished else ""),
        "",
    ]
    compact = compact_section(runs, plan.datasets, source)
    lines += compact or ["No run of this preset has finished yet.", ""]
    lines += coverage_section(
        plan,
        runs,
        plan_path,
        runs_dir,
        evaluation,
        heading=f"### The {plan.preset} table",
        timing=clock,
        timing_source="the budget study's runs where the algorithm has them, else the main table's",
    )
    if runs:
        lines += [*cell_lines(results_table(runs), source, heading=f"### Every {plan.preset} cell"), ""]
    episodes = evaluation or FINAL_EPISODES
    if flown_cells(runs, episodes):  # its runs flown in the scenarios, as each finishes
        lines += robustness_section(runs, episodes, heading=f"### Robustness at the {plan.preset} preset")
    return lines


def _move_figures(staged: Path, out: Path) -> None:
    """The figures drawn into ``staged`` into ``<out dir>/figures``; a figure there already is
    replaced only where a page ``report`` made in that folder shows it, so nothing of the user's
    is written over."""
    drawn = sorted(staged.iterdir()) if staged.is_dir() else []
    target = out.parent / "figures"
    shown = "".join(_page_text(page) for page in sorted(out.parent.glob("*.md")))
    theirs = [f.name for f in drawn if (target / f.name).exists() and f"](figures/{f.name})" not in shown]
    if theirs:
        raise ResultsError(
            f"{target} holds {', '.join(theirs)}, which no page `report` made in {out.parent} shows: "
            "move them or give another --out (nothing was written)"
        )
    target.mkdir(parents=True, exist_ok=True)
    for figure in drawn:
        os.replace(figure, target / figure.name)


#: How a page ``report`` writes begins: a file that begins otherwise is not written over.
PAGE_HEAD = "# Results: "
#: MkDocs Material's front matter hiding both side bars: the page's tables get their width
WIDE_FRONT = "---\nhide:\n  - navigation\n  - toc\n---\n\n"


def _made_by_report(text: str) -> bool:
    """Whether ``text`` opens as a page ``report`` writes (with or without :data:`WIDE_FRONT`)."""
    return text.startswith(PAGE_HEAD) or text.startswith(WIDE_FRONT + PAGE_HEAD)


def check_page_target(out: Path) -> None:
    """Refuse an ``out`` that ``report`` would lose something by writing: a folder, or a file
    that is not a page it made (a page it made is replaced, as after new runs)."""
    if out.is_dir():
        raise ResultsError(f"--out {out} is a folder: give the page's file, e.g. {out / 'results.md'}")
    if out.exists():
        try:
            with out.open(encoding="utf-8") as f:
                first = f.read(len(WIDE_FRONT) + len(PAGE_HEAD))
        except (OSError, UnicodeDecodeError):
            first = ""
        if not _made_by_report(first):
            raise ResultsError(
                f"{out} exists and is not a page `report` made: remove it or give another --out"
            )


def _page_text(path: Path) -> str:
    """The text of ``path`` where it is a page ``report`` made, else nothing."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""
    return text if _made_by_report(text) else ""
