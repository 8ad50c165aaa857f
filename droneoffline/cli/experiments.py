"""``droneoffline render``, ``plot``, ``results`` and ``report``: look at flights and at folders of runs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from droneoffline.cli import _common as opt
from droneoffline.cli._common import quiet_d3rlpy, user_errors
from droneoffline.errors import MAX_SEED, DroneOfflineError, refuse_new_file, refuse_non_folder

if TYPE_CHECKING:
    from droneoffline.experiments.plots import Run


#: ``render --scenario``'s name for the nominal env (a run of shifted data flies its own by default)
NOMINAL = "nominal"


def render(
    run: Annotated[Path | None, typer.Argument(help="A run directory (its policy flies).")] = None,
    teacher: Annotated[str | None, typer.Option(help="Fly a teacher instead of a run, e.g. pid.")] = None,
    task: Annotated[str | None, typer.Option(help="Task to fly (default: the run's).")] = None,
    out: Annotated[Path | None, typer.Option(help="GIF to write (e.g. flight.gif).")] = None,
    plot: Annotated[Path | None, typer.Option(help="3-D trajectory PNG to write.")] = None,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Episode seed.")] = 0,
    device: opt.Device = None,
    scenario: Annotated[
        str | None,
        typer.Option(
            help="Fly in a dynamics-shift scenario: a name (`droneoffline envs scenarios` lists them), "
            "names joined by '+', a JSON object of kinds to parameters, or nominal (default: a run's "
            "own, the scenario its data were flown in, as its evaluations; a teacher: nominal).",
            show_default=False,
        ),
    ] = None,
) -> None:
    """A GIF of one episode from the PyBullet camera, and/or a 3-D trajectory plot with the targets."""
    from droneoffline import envs  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.envs.scenarios import scenario_from_text  # noqa: PLC0415  (the same)
    from droneoffline.experiments.render import fly, plot_trajectory, write_gif  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.teachers import make_teacher  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors():
        if (run is None) == (teacher is None):
            raise DroneOfflineError("give a run directory or --teacher SPEC (one of them)")
        if out is None and plot is None:
            raise DroneOfflineError("nothing to write: pass --out FLIGHT.gif and/or --plot TRAJECTORY.png")
        if out is not None:
            refuse_new_file(out, "--out", (".gif",))
        if plot is not None:
            refuse_new_file(plot, "--plot", (".png", ".pdf", ".svg"))
        nominal = scenario is not None and scenario.strip() == NOMINAL
        shift = scenario_from_text(scenario) if scenario is not None and not nominal else None
        if run is not None:
            from droneoffline.runs import load_run  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
            from droneoffline.train import check_device, default_device  # noqa: PLC0415  (the same)

            cfg, algo = load_run(run, check_device(device or default_device()))
            name = envs.task_name(task or cfg.task)
            if scenario is None and cfg.scenario is not None:  # where its evaluations fly
                scenario, shift = cfg.scenario, cfg.scenario

            def policy(obs):  # type: ignore[no-untyped-def]
                return algo.predict(obs[None])[0]
        else:
            flyer = make_teacher(str(teacher))
            if task is None:
                raise DroneOfflineError("--task is needed with --teacher")
            name = envs.task_name(task)

            def policy(obs):  # type: ignore[no-untyped-def]
                return flyer.act(obs, deterministic=True)

        flight = fly(name, policy, seed=seed, frames=out is not None, scenario=shift)
        outcome = "success" if flight["success"] else ("crash" if flight["crashed"] else "no success")
        where = f" in {scenario}" if shift is not None else ""
        typer.echo(f"{name}{where}: return {flight['return']:.1f}, {outcome}")
        if out is not None:
            typer.echo(f"wrote {write_gif(flight['frames'], out)}")  # type: ignore[arg-type]
        if plot is not None:
            typer.echo(f"wrote {plot_trajectory(flight, plot)}")


def _finished_runs(runs_dir: Path) -> list[Run]:
    """The finished runs under ``runs_dir``; the unfinished ones named on stderr; none: exit 2."""
    from droneoffline.experiments.plots import describe_unfinished, find_runs, split_finished  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    if not runs_dir.is_dir():
        typer.echo(f"error: no folder {runs_dir}", err=True)
        raise typer.Exit(2)
    runs, unfinished = split_finished(find_runs(runs_dir))
    if unfinished:
        typer.echo(f"note: {describe_unfinished(unfinished)}", err=True)
    if not runs:
        typer.echo(f"error: no finished runs with evaluations under {runs_dir}", err=True)
        raise typer.Exit(2)
    return runs


def plot(
    runs_dir: Annotated[Path, typer.Argument(help="A folder of runs (searched recursively).")],
    out: Annotated[
        Path | None,
        typer.Option(
            help="Folder for the PNGs (default: RUNS_DIR/plots); figures made there before, of the "
            "same names, are replaced."
        ),
    ] = None,
) -> None:
    """Learning curves per task: normalised score, mean +- std over seeds, a line per algorithm."""
    from droneoffline.experiments.figures import plot_learning_curves  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        refuse_non_folder(out or runs_dir / "plots")
        runs = _finished_runs(runs_dir)
        for path in plot_learning_curves(runs, out or runs_dir / "plots"):
            typer.echo(f"wrote {path}")


def _print_results(rows: list[dict[str, Any]], baseline: str | None) -> None:
    from droneoffline.experiments.stats import MIN_SEEDS  # noqa: PLC0415  (scipy: loaded when the command runs)

    # as wide as the longest dataset name (flythrugate-medium-replay-v0 is 28), two spaces after it
    name = max([26, *(len(str(r["dataset"])) + 2 for r in rows)])
    head = f"{'dataset':<{name}}{'algo':<10}{'seeds':>6}{'mean':>8}{'std':>7}"
    head += f"  {'range, or IQM [95% CI]':<26}{'success':>8}"
    width = max(10, len(baseline or "") + 6)
    if baseline is not None:
        head += f"  {'minus ' + baseline:>{width}}  {'range, or 95% CI':<24}{'wins':>5}"
    with_settings = any(r["settings"] for r in rows)
    typer.echo(head + ("  settings" if with_settings else ""))
    for r in rows:
        line = (
            f"{r['dataset']:<{name}}{r['algo']:<10}{r['seeds']:>6}{r['mean']:>8.1f}{r['std']:>7.1f}"
            f"  {r['spread'].interval_text():<26}{r['success_rate']:>8.0%}"
        )
        if "mean_difference" in r:
            wins = f"{r['wins']}/{len(r['paired_seeds'])}"
            line += f"  {r['mean_difference']:>+{width}.1f}  {r['paired'].interval_text():<24}{wins:>5}"
        elif baseline is not None:
            line += " " * (width + 31)
        typer.echo(line + (f"  {r['settings']}" if with_settings else ""))
    typer.echo(
        f"range: the lowest and highest seed (below {MIN_SEEDS} seeds no interval or IQM is shown); "
        f"from {MIN_SEEDS} seeds, the IQM and a 95% percentile-bootstrap interval"
    )


def results(
    runs_dir: Annotated[Path, typer.Argument(help="A folder of runs (searched recursively).")],
    as_json: Annotated[
        bool, typer.Option("--json", help="One JSON object per dataset, algorithm and settings.")
    ] = False,
    baseline: Annotated[
        str | None,
        typer.Option(
            help="Also each algorithm minus this one (e.g. bc), paired by seed: mean, the seeds' range "
            "(from 5 seeds a 95% CI), wins; several (bc,bc-10): the better of them on each seed."
        ),
    ] = None,
    evaluation: Annotated[
        int | None,
        typer.Option(min=1, help="Final scores from each run's saved `evaluate --episodes N`."),
    ] = None,
) -> None:
    """Final normalised score per dataset, algorithm and settings: mean, std, the seeds' range (from
    5 seeds the IQM with a bootstrap 95% CI), success, seeds; with --baseline, the paired
    difference from that algorithm.

    The final score is each run's last periodic evaluation (metrics.csv), or with
    --evaluation N its saved `droneoffline evaluate RUN --episodes N` of the final model.
    """
    from droneoffline.algos import registry  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.plots import add_paired, results_table, use_saved_evaluations  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        if baseline is not None:
            for name in baseline.split(","):
                registry.get(name)
        runs = _finished_runs(runs_dir)
        if evaluation is not None:
            use_saved_evaluations(runs, evaluation)
        rows = results_table(runs)
        if baseline is not None:
            add_paired(rows, runs, baseline)
    if as_json:
        for row in rows:
            typer.echo(json.dumps({k: v for k, v in row.items() if k not in ("spread", "paired")}))
        return
    _print_results(rows, baseline)


def _runs_and_plan(text: str) -> tuple[Path, Path]:
    """``RUNS:PLAN`` of ``--preset-section``, the plan a file (its runs folder may be empty)."""
    runs, sep, plan = text.rpartition(":")
    if not sep or not runs or not plan:
        raise DroneOfflineError(
            f"--preset-section {text!r}: give RUNS:PLAN, e.g. benchmarks/long:benchmarks/table-long.toml"
        )
    if not Path(plan).is_file():
        raise DroneOfflineError(f"--preset-section {text!r}: no plan file {plan}")
    return Path(runs), Path(plan)


def report(
    runs_dir: Annotated[Path, typer.Argument(help="A folder of runs (searched recursively).")],
    out: Annotated[Path, typer.Option(help="Markdown file to write; figures go beside it.")] = Path(
        "report.md"
    ),
    evaluation: Annotated[
        int | None,
        typer.Option(min=1, help="Final scores from each run's saved `evaluate --episodes N`."),
    ] = None,
    summary_into: Annotated[
        Path | None,
        typer.Option(
            help="Also put the headline table (mean score per dataset and baseline) into this "
            "file, between its results-summary markers (the README)."
        ),
    ] = None,
    cards_into: Annotated[
        Path | None,
        typer.Option(
            help="Also gather each dataset's BC and 10%-BC runs and its gap report into "
            "<recipes>/measured.json and refresh the measured section of its card there (datasets/).",
            metavar="RECIPES",
        ),
    ] = None,
    gaps: Annotated[
        Path, typer.Option(help="The gap reports for --cards-into: <dir>/<dataset>.json.")
    ] = Path("benchmarks/gap"),
    notes_into: Annotated[
        Path | None,
        typer.Option(
            help="Also make again the blocks of committed cells (<!-- cells: DATASETS ALGOS -->) in "
            "the notes of this folder (docs/notes), from the runs' default-settings cpu cells.",
            metavar="NOTES",
        ),
    ] = None,
    budget: Annotated[
        Path | None,
        typer.Option(
            help="The budget study's runs (benchmarks/budget): their plateau table and curves into "
            "NOTES/budget.md (with --notes-into).",
            metavar="RUNS",
        ),
    ] = None,
    transfer: Annotated[
        list[Path] | None,
        typer.Option(
            help="A `droneoffline transfer` folder: its runs make a transfer figure and table "
            "(repeatable: a section each)."
        ),
    ] = None,
    robustness: Annotated[
        list[Path] | None,
        typer.Option(
            help="A folder of runs flown in the scenarios (benchmarks/scenarios): their rows join "
            "the robustness table, and their cells stay out of the score tables (repeatable)."
        ),
    ] = None,
    table: Annotated[
        Path | None,
        typer.Option(
            help="A reference-table plan (benchmarks/table.toml): the page opens with the seeds "
            "finished in each of its cells and the runs left; the summary has its datasets alone."
        ),
    ] = None,
    preset_section: Annotated[
        list[str] | None,
        typer.Option(
            help="Another preset's section before the main one: RUNS:PLAN, its runs folder and "
            "its table plan (benchmarks/long:benchmarks/table-long.toml); repeatable. Its runs "
            "left are estimated from --budget's runs where a column has none finished.",
            metavar="RUNS:PLAN",
        ),
    ] = None,
    wide: Annotated[
        bool,
        typer.Option(
            "--wide",
            help="Open the page with MkDocs Material's front matter hiding the side bars, so that "
            "on the site its tables take the full width.",
        ),
    ] = False,
) -> None:
    """A markdown report: results table, learning curves, the exact commands and the versions used."""
    from droneoffline.experiments.cards import measured_baselines, write_cards  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.note_blocks import write_note_cells  # noqa: PLC0415  (the same)
    from droneoffline.experiments.report import write_report  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.summary import check_summary_target, write_summary  # noqa: PLC0415  (the same)

    with user_errors():
        if budget is not None and notes_into is None:
            raise DroneOfflineError("--budget writes into NOTES/budget.md: give --notes-into NOTES")
        # the cards' figures are gathered (and their inputs checked) before anything is written
        measured = measured_baselines(runs_dir, gaps, cards_into, evaluation or 20) if cards_into else None
        if summary_into is not None:
            check_summary_target(summary_into)  # before the page is written
        sections = tuple(_runs_and_plan(text) for text in preset_section or ())
        path = write_report(
            runs_dir,
            out,
            evaluation,
            tuple(transfer or ()),
            table,
            sections=sections,
            timing=budget,
            robustness=tuple(robustness or ()),
            wide=wide,
        )
        if summary_into is not None:
            write_summary(summary_into, runs_dir, evaluation, table, sections)
        changed = (
            write_cards(cards_into, runs_dir, gaps, evaluation or 20) if cards_into is not None else None
        )
        if notes_into is not None:
            from droneoffline.experiments.table import load_plan  # noqa: PLC0415  (the same)

            presets = {load_plan(plan).preset: folder for folder, plan in sections}
            notes = write_note_cells(notes_into, runs_dir, evaluation, cards_into, presets)
        else:
            notes = []
        if notes_into is not None:
            from droneoffline.experiments.ablation_page import write_ablation_note  # noqa: PLC0415  (the same)

            if write_ablation_note(notes_into / "advice-ablation.md", runs_dir):
                notes.append(notes_into / "advice-ablation.md")
            from droneoffline.experiments.sac_page import write_sac_note  # noqa: PLC0415  (the same)
            from droneoffline.teachers import SHIPPED_DIR  # noqa: PLC0415  (the same)

            if write_sac_note(notes_into / "sac-teachers.md", SHIPPED_DIR, runs_dir / "sac"):
                notes.append(notes_into / "sac-teachers.md")
        if budget is not None:
            from droneoffline.experiments.budget_page import write_budget_note  # noqa: PLC0415  (the same)

            note = (notes_into or Path()) / "budget.md"
            if write_budget_note(note, budget, note.parent / "budget", evaluation or 20):
                notes.append(note)
    typer.echo(f"wrote {path}" + (f" and the summary in {summary_into}" if summary_into else ""))
    for note in notes:
        typer.echo(f"made again the committed cells in {note}")
    if measured is not None and changed is not None:
        with_runs = sum(1 for entry in measured.values() if set(entry) - {"gap"})
        with_gap = sum(1 for entry in measured.values() if "gap" in entry)
        typer.echo(
            f"cards in {cards_into}: BC/10%-BC runs of {with_runs} datasets, gap reports of {with_gap} "
            f"(from {gaps}); {len(changed)} files changed"
        )
