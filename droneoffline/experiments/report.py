"""A markdown report of a folder of runs: results table, figures, the commands and versions behind them."""

from __future__ import annotations

import csv
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos.registry import command_line, run_preset
from droneoffline.errors import DroneOfflineError, read_json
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
from droneoffline.experiments.table import coverage_section, load_plan
from droneoffline.files import write_text
from droneoffline.runs import RunConfig, run_versions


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
    """The ``droneoffline train`` command that reproduces a run, from its config.json."""
    return command_line(RunConfig.from_json(read_json(run.path / "config.json", "the run's config")))


def _trained_to_the_end(run: Path) -> bool:
    """Whether a run's metrics reach the updates its config asks for (a kept copy has no state)."""
    with (run / "metrics.csv").open(newline="") as f:
        steps = [int(row["step"]) for row in csv.DictReader(f) if row.get("step")]
    return bool(steps) and steps[-1] >= int(read_json(run / "config.json", "the run's config")["steps"])


def transfer_runs(folder: Path, stage: str = "finetune") -> list[Path]:
    """The finished runs of one stage of a ``droneoffline transfer`` folder: ``<stage>/<algo>/seed-N``."""
    if not folder.is_dir():
        raise ResultsError(f"no transfer folder {folder}")
    found = sorted(
        p.parent for p in folder.glob(f"{stage}/*/seed-*/metrics.csv") if (p.parent / "config.json").is_file()
    )
    return [run for run in found if _trained_to_the_end(run)]


def write_report(
    runs_dir: Path,
    out: Path,
    evaluation: int | None = None,
    transfer: Path | None = None,
    table: Path | None = None,
) -> Path:
    """Results table, learning curves (drawn into ``<out dir>/figures``) and reproduction details.

    ``evaluation``: take final scores from each run's saved ``evaluate --episodes N``.
    ``table``: a reference-table plan (:mod:`droneoffline.experiments.table`), whose coverage
    by the finished runs opens the page.
    Raises :class:`~droneoffline.experiments.plots.ResultsError` where there are no finished
    runs, or a run has no such evaluation.
    """
    # figures are drawn into a hidden folder beside the page, and moved beside it at the end
    staged = out.parent / f".figures-{uuid.uuid4().hex}"
    made = [d for d in (out.parent, *out.parent.parents) if not d.exists()]
    try:
        return _write_report(runs_dir, out, staged, evaluation=evaluation, transfer=transfer, table=table)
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
    transfer: Path | None,
    table: Path | None,
) -> Path:
    """:func:`write_report`, its figures drawn into ``staged`` first."""
    if not runs_dir.is_dir():
        raise ResultsError(f"no folder {runs_dir}")
    check_page_target(out)
    finetuned = transfer_runs(transfer) if transfer is not None else None  # checked before anything is drawn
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
    figures = plot_learning_curves(runs, staged)
    lines = [
        f"{PAGE_HEAD}{runs_dir}",
        "",
        f"Generated by `droneoffline report` from {len(runs)} runs"
        + (f"; {describe_unfinished(unfinished)}." if unfinished else "."),
        "",
        *(
            coverage_section(plan, runs, table, runs_dir, evaluation)
            if plan is not None and table is not None
            else []
        ),
        "## Results",
        "",
        "Final normalised score (100 = the expert teacher, 0 = random actions; from "
        f"{source}) over seeds; IQM with a 95% percentile-bootstrap interval. The IQM trims a "
        "quarter of the seeds from each end (scipy's trim_mean), so with fewer than 4 seeds it "
        "trims none and equals the mean.",
        "",
        "| dataset | algo | settings | seeds | mean | std | IQM | IQM 95% CI | success | crash | wall time |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = results_table(runs)
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['algo']} | {r['settings']} | {r['seeds']} | {r['mean']:.1f} | "
            f"{r['std']:.1f} | {r['iqm']:.1f} | [{r['iqm_ci_low']:.1f}, {r['iqm_ci_high']:.1f}] | "
            f"{r['success_rate']:.0%} | {r['crash_rate']:.0%} | {r['seconds'] / 60:.1f} min |"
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
    lines += _paired_section(
        paired_table(runs, "bc"),
        "Paired with BC",
        "plain BC's (no aggregation)",
        "minus BC",
    )
    lines += _paired_section(
        paired_table(runs, "bc,bc-10"),
        "Paired with the better of BC and 10%-BC",
        "the better of plain BC's and 10%-BC's (CORL's filtered BC)",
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
    if transfer is not None and finetuned is not None:
        lines += _transfer_section(transfer, finetuned, staged)
    elif table is not None:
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
    write_text(out, "\n".join(lines) + "\n")
    return out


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


#: What a page with a table plan says while no transfer runs are committed (the paper's figure 5).
TRANSFER_TO_RUN = [
    "## Offline transfer to HoverDownfall",
    "",
    "The paper's figure 5 (CQL and ADV-CQL trained on hover-expert-v0, then on "
    "hover_downfall-expert-v0) has no committed runs yet. These make them, three seeds, and keep "
    "their small files where `make results-page` draws the figure from:",
    "",
    "```",
    "droneoffline transfer --algos cql,adv-cql --seeds 0-2 --out runs/transfer",
    "droneoffline keep runs/transfer --into benchmarks/transfer",
    "```",
    "",
]


def _transfer_section(folder: Path, finetuned: list[Path], figures: Path) -> list[str]:
    """The paper's figure 5 from the finished transfer runs under ``folder``."""
    from droneoffline.experiments.transfer import plot_transfer  # noqa: PLC0415  (matplotlib: slow to import)

    def datasets(runs: list[Path]) -> str:
        names = sorted({read_json(r / "config.json", "the run's config")["dataset"] for r in runs})
        return ", ".join(f"`{n}`" for n in names) or "(none kept)"

    lines = [
        "## Transfer",
        "",
        "The paper's figure 5: agents trained on one task's data, then trained on from that model with "
        f"another's (`droneoffline transfer`; the runs under `{folder}`: trained on "
        f"{datasets(transfer_runs(folder, 'pretrain'))}, then on {datasets(finetuned)}): the policy loss "
        "and the normalised score of the fine-tuning, mean +- std over seeds.",
        "",
    ]
    if not finetuned:
        return [*lines, f"No figure yet: `{folder}` holds no finished fine-tuning runs.", ""]
    fig = plot_transfer(finetuned, figures / "transfer_policy_loss.png")
    return [*lines, f"![{fig.stem}](figures/{fig.name})", "", *_transfer_table(folder, finetuned)]


#: The study the page reports: these algorithms, these seeds (``droneoffline transfer``'s defaults
#: but for the seeds).
TRANSFER_ALGOS = ("cql", "adv-cql")
TRANSFER_SEEDS = (0, 1, 2)


def _final_evaluation(run: Path) -> dict[str, Any] | None:
    """The largest saved evaluation of a run's final model (``evaluations.json``), if any."""
    try:
        saved = read_json(run / "evaluations.json", "the run's evaluations")
    except DroneOfflineError:
        return None
    return max(saved, key=lambda e: e.get("episodes", 0), default=None) if isinstance(saved, list) else None


def _transfer_table(folder: Path, finetuned: list[Path]) -> list[str]:
    """Per algorithm: the pre-trained model's score on its own data, then the fine-tuned one's
    after the first evaluation and at the end (saved final evaluations), over the kept seeds;
    and the seeds the study still needs, with the command that runs them."""

    def cell(values: list[float]) -> str:
        return f"{np.mean(values):.1f} +- {np.std(values):.1f}" if values else "-"

    def rate(evaluations: list[dict[str, Any]], key: str) -> str:
        return f"{100 * np.mean([e[key] for e in evaluations]):.0f}%" if evaluations else "-"

    from droneoffline.experiments.transfer import metric_series  # noqa: PLC0415  (loaded with the section)

    def first_score(run: Path) -> float | None:
        _, scores = metric_series(run, "normalized_score")
        return float(scores[0]) if len(scores) else None

    by_algo: dict[str, list[Path]] = {}
    for run in finetuned:
        by_algo.setdefault(read_json(run / "config.json", "the run's config")["algo"], []).append(run)
    lines = [
        "Normalised scores, mean +- std over seeds: the pre-trained model on its own data and the "
        "fine-tuned one on the new task, each from its saved final evaluation; the fine-tuning's "
        "first periodic evaluation shows where it starts.",
        "",
        "| algorithm | seeds | pre-trained, on its data | fine-tuning, first evaluation | fine-tuned "
        "| success | crash |",
        "|---|---|---|---|---|---|---|",
    ]
    missing: dict[str, list[int]] = {}
    for algo in [*TRANSFER_ALGOS, *sorted(set(by_algo) - set(TRANSFER_ALGOS))]:
        runs = sorted(by_algo.get(algo, []))
        seeds = [int(read_json(r / "config.json", "the run's config")["seed"]) for r in runs]
        missing_here = [s for s in TRANSFER_SEEDS if s not in seeds]
        if missing_here and algo in TRANSFER_ALGOS:
            missing[algo] = missing_here
        if not runs:
            continue
        pre = [_final_evaluation(folder / "pretrain" / algo / f"seed-{s}") for s in seeds]
        fine = [_final_evaluation(r) for r in runs]
        first = [v for v in (first_score(r) for r in runs) if v is not None]
        got = [e for e in fine if e]
        lines.append(
            f"| {algo} | {', '.join(map(str, seeds))} "
            f"| {cell([e['normalized_score'] for e in pre if e])} | {cell(first)} "
            f"| {cell([e['normalized_score'] for e in got])} "
            f"| {rate(got, 'success_rate')} | {rate(got, 'crash_rate')} |"
        )
    lines.append("")
    if missing:
        todo = ", ".join(f"{algo} seeds {', '.join(map(str, s))}" for algo, s in missing.items())
        needed = ",".join(map(str, sorted({s for v in missing.values() for s in v})))
        lines += [
            f"Still to run: {todo} (finished runs in the folder are reused):",
            "",
            "```",
            f"droneoffline transfer --algos {','.join(missing)} --seeds {needed} --out runs/transfer",
            f"droneoffline keep runs/transfer --into {folder}",
            "```",
            "",
        ]
    return lines


#: The columns of the headline table, in the order the field reads them.
HEADLINE_ALGOS = ("bc", "bc-10", "td3+bc", "iql", "cql", "adv-cql")
SUMMARY_BEGIN = "<!-- results summary: made by `make results-page` from benchmarks/cpu; do not edit -->"
SUMMARY_END = "<!-- end of results summary -->"


def plain_cpu_runs(runs_dir: Path, algos: tuple[str, ...], evaluation: int | None = None) -> list[Run]:
    """The finished runs of ``algos`` under ``runs_dir`` with their default settings and the cpu
    preset's length: the baseline runs the summary and the cards report (their final scores
    from the saved ``evaluation``-episode evaluations, where given)."""
    runs, _ = split_finished(find_runs(runs_dir))
    cpu = run_preset("cpu")
    runs = [
        r
        for r in runs
        if r.algo in algos
        and is_plain(r)
        and (r.settings.get("preset"), r.settings.get("steps")) == ("cpu", cpu.steps_for(r.task))
    ]
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    return runs


def headline_table(runs_dir: Path, evaluation: int | None = None, table: Path | None = None) -> str:
    """Per dataset, each baseline's mean final normalised score over its seeds, a markdown table
    for the README: plain runs (the algorithms' default settings) of the cpu preset's length;
    with a reference-table plan (``table``), the plan's datasets alone, in its order. The last
    column is the best pure offline RL method's paired lead on the better of BC and 10%-BC
    (:func:`best_offline_leads`)."""
    runs = plain_cpu_runs(runs_dir, HEADLINE_ALGOS, evaluation)
    order = sorted({r.dataset for r in runs})
    if table is not None:
        order = [d for d in load_plan(table).datasets if d in order]
        runs = [r for r in runs if r.dataset in order]
    if not runs:
        raise ResultsError(f"no finished runs of {', '.join(HEADLINE_ALGOS)} under {runs_dir}")
    algos = [a for a in HEADLINE_ALGOS if any(r.algo == a for r in runs)]
    lead = best_offline_leads(runs)
    head = ["dataset", *algos, "best offline RL minus max(BC, 10%-BC): 95% CI, seeds ahead"]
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
    return f"{lead} [{best['ci_low']:+.1f}, {best['ci_high']:+.1f}], {best['wins']}/{len(best['seeds'])}"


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


#: How a page ``report`` writes begins: a file that begins otherwise is not written over.
PAGE_HEAD = "# Results: "


def check_page_target(out: Path) -> None:
    """Refuse an ``out`` that ``report`` would lose something by writing: a folder, or a file
    that is not a page it made (a page it made is replaced, as after new runs)."""
    if out.is_dir():
        raise ResultsError(f"--out {out} is a folder: give the page's file, e.g. {out / 'results.md'}")
    if out.exists():
        try:
            with out.open(encoding="utf-8") as f:
                first = f.readline()
        except (OSError, UnicodeDecodeError):
            first = ""
        if not first.startswith(PAGE_HEAD):
            raise ResultsError(
                f"{out} exists and is not a page `report` made: remove it or give another --out"
            )


def _page_text(path: Path) -> str:
    """The text of ``path`` where it is a page ``report`` made, else nothing."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""
    return text if text.startswith(PAGE_HEAD) else ""


def check_summary_target(readme: Path) -> str:
    """The text of ``readme``, which must hold the summary markers (else one line)."""
    try:
        text = readme.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ResultsError(f"cannot read {readme}: {getattr(err, 'strerror', None) or err}") from None
    if SUMMARY_BEGIN not in text or SUMMARY_END not in text:
        raise ResultsError(f"{readme} has no results summary markers ({SUMMARY_BEGIN} ... {SUMMARY_END})")
    return text


def write_summary(
    readme: Path, runs_dir: Path, evaluation: int | None = None, table: Path | None = None
) -> None:
    """Put :func:`headline_table` between the summary markers of ``readme``."""
    text = check_summary_target(readme)
    head, rest = text.split(SUMMARY_BEGIN, 1)
    _, tail = rest.split(SUMMARY_END, 1)
    made = headline_table(runs_dir, evaluation, table)
    write_text(readme, f"{head}{SUMMARY_BEGIN}\n{made}\n{SUMMARY_END}{tail}")


def _paired_section(paired: list[dict[str, Any]], title: str, against: str, column: str) -> list[str]:
    """A paired-differences table of the page (none where nothing pairs)."""
    if not paired:
        return []
    lines = [
        "",
        f"### {title}",
        "",
        f"Each algorithm's final normalised score minus {against} on the same seed (same dataset, "
        "preset and updates); the mean with a 95% percentile-bootstrap interval, and the seeds won.",
        "",
        f"| dataset | algo | settings | seeds | {column} | 95% CI | wins | differences |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in paired:
        diffs = ", ".join(f"{d:+.1f}" for d in p["differences"])
        lines.append(
            f"| {p['dataset']} | {p['algo']} | {p['settings']} | {len(p['seeds'])} | "
            f"{p['mean_difference']:+.1f} | [{p['ci_low']:+.1f}, {p['ci_high']:+.1f}] | "
            f"{p['wins']}/{len(p['seeds'])} | {diffs} |"
        )
    return lines
