"""``droneoffline render``, ``plot`` and ``results``: look at flights and at folders of runs."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from droneoffline.algos.registry import FINAL_EPISODES
from droneoffline.cli import _common as opt
from droneoffline.cli._common import RunLog, quiet_d3rlpy, user_errors
from droneoffline.errors import DroneOfflineError

if TYPE_CHECKING:
    from droneoffline.experiments.plots import Run


def render(
    run: Annotated[Path | None, typer.Argument(help="A run directory (its policy flies).")] = None,
    teacher: Annotated[str | None, typer.Option(help="Fly a teacher instead of a run, e.g. pid.")] = None,
    task: Annotated[str | None, typer.Option(help="Task to fly (default: the run's).")] = None,
    out: Annotated[Path | None, typer.Option(help="GIF to write (e.g. flight.gif).")] = None,
    plot: Annotated[Path | None, typer.Option(help="3-D trajectory PNG to write.")] = None,
    seed: Annotated[int, typer.Option(min=0, help="Episode seed.")] = 0,
    device: opt.Device = None,
) -> None:
    """A GIF of one episode from the PyBullet camera, and/or a 3-D trajectory plot with the targets."""
    from droneoffline import envs  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.render import fly, plot_trajectory, write_gif  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.teachers import make_teacher  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors():
        if (run is None) == (teacher is None):
            raise DroneOfflineError("give a run directory or --teacher SPEC (one of them)")
        if out is None and plot is None:
            raise DroneOfflineError("nothing to write: pass --out FLIGHT.gif and/or --plot TRAJECTORY.png")
        if run is not None:
            from droneoffline.runs import load_run  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
            from droneoffline.train import check_device, default_device  # noqa: PLC0415  (the same)

            cfg, algo = load_run(run, check_device(device or default_device()))
            name = envs.task_name(task or cfg.task)

            def policy(obs):  # type: ignore[no-untyped-def]
                return algo.predict(obs[None])[0]
        else:
            flyer = make_teacher(str(teacher))
            if task is None:
                raise DroneOfflineError("--task is needed with --teacher")
            name = envs.task_name(task)

            def policy(obs):  # type: ignore[no-untyped-def]
                return flyer.act(obs, deterministic=True)

        flight = fly(name, policy, seed=seed, frames=out is not None)
    outcome = "success" if flight["success"] else ("crash" if flight["crashed"] else "no success")
    typer.echo(f"{name}: return {flight['return']:.1f}, {outcome}")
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
    out: Annotated[Path | None, typer.Option(help="Folder for the PNGs (default: RUNS_DIR/plots).")] = None,
) -> None:
    """Learning curves per task: normalised score, mean +- std over seeds, a line per algorithm."""
    from droneoffline.experiments.figures import plot_learning_curves  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        runs = _finished_runs(runs_dir)
    for path in plot_learning_curves(runs, out or runs_dir / "plots"):
        typer.echo(f"wrote {path}")


def _print_results(rows: list[dict[str, Any]], baseline: str | None) -> None:
    # as wide as the longest dataset name (flythrugate-medium-replay-v0 is 28), two spaces after it
    name = max([26, *(len(str(r["dataset"])) + 2 for r in rows)])
    head = (
        f"{'dataset':<{name}}{'algo':<10}{'seeds':>6}{'mean':>8}{'std':>7}{'IQM':>8}{'95% CI':>17}"
        f"{'success':>9}"
    )
    width = max(10, len(baseline or "") + 6)
    if baseline is not None:
        head += f"  {'minus ' + baseline:>{width}}{'95% CI':>17}{'wins':>7}"
    with_settings = any(r["settings"] for r in rows)
    typer.echo(head + ("  settings" if with_settings else ""))
    for r in rows:
        ci = f"[{r['iqm_ci_low']:.1f}, {r['iqm_ci_high']:.1f}]"
        line = (
            f"{r['dataset']:<{name}}{r['algo']:<10}{r['seeds']:>6}{r['mean']:>8.1f}{r['std']:>7.1f}"
            f"{r['iqm']:>8.1f}{ci:>17}{r['success_rate']:>9.0%}"
        )
        if "mean_difference" in r:
            dci = f"[{r['difference_ci_low']:+.1f}, {r['difference_ci_high']:+.1f}]"
            wins = f"{r['wins']}/{len(r['paired_seeds'])}"
            line += f"  {r['mean_difference']:>+{width}.1f}{dci:>17}{wins:>7}"
        elif baseline is not None:
            line += " " * (width + 26)
        typer.echo(line + (f"  {r['settings']}" if with_settings else ""))


def results(
    runs_dir: Annotated[Path, typer.Argument(help="A folder of runs (searched recursively).")],
    as_json: Annotated[
        bool, typer.Option("--json", help="One JSON object per dataset, algorithm and settings.")
    ] = False,
    baseline: Annotated[
        str | None,
        typer.Option(
            help="Also each algorithm minus this one (e.g. bc), paired by seed: mean, 95% CI, wins; "
            "several (bc,bc-10): the better of them on each seed."
        ),
    ] = None,
    evaluation: Annotated[
        int | None,
        typer.Option(min=1, help="Final scores from each run's saved `evaluate --episodes N`."),
    ] = None,
) -> None:
    """Final normalised score per dataset, algorithm and settings: mean, std, IQM (bootstrap 95% CI),
    success, seeds; with --baseline, the paired difference from that algorithm.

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
            typer.echo(json.dumps(row))
        return
    _print_results(rows, baseline)


def keep(
    runs: Annotated[Path, typer.Argument(help="A folder of runs (searched recursively).")],
    into: Annotated[Path, typer.Option(help="Where the copies go, in the same layout, e.g. benchmarks/cpu.")],
) -> None:
    """Copy every finished run's small files (config, metrics, evaluations, versions; no model) elsewhere.

    This is how the runs behind the results page go into the repository: `droneoffline keep
    runs/sweep --into benchmarks/cpu`, then `droneoffline report benchmarks/cpu`.
    """
    from droneoffline.experiments.keep import keep_finished  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        if not runs.is_dir():
            raise DroneOfflineError(f"no runs folder at {runs}")
        kept = keep_finished(runs, into)
    typer.echo(f"kept {len(kept)} finished runs from {runs} in {into}")


def sweep(
    algos: Annotated[str, typer.Option(help="Comma-separated algorithms, e.g. bc,cql,exp-cql,adv-cql.")],
    tasks: Annotated[
        str, typer.Option(help="Comma-separated tasks, e.g. hover,zigzag (runs in OUT/<task>/<algo>/seed-N).")
    ] = "",
    datasets: Annotated[
        str,
        typer.Option(
            help="Comma-separated datasets instead of --tasks, e.g. hover-medium-replay-v0,hover-expert-v0 "
            "(runs in OUT/<dataset>/<algo>/seed-N)."
        ),
    ] = "",
    seeds: Annotated[str, typer.Option(help="Seeds: 0-15, or 0,1,2.")] = "0-3",
    steps: Annotated[int | None, typer.Option(min=1, help="Updates per run (default: the preset's).")] = None,
    out: Annotated[Path, typer.Option(help="Runs folder: OUT/<task>/<algo>/seed-<seed>.")] = Path(
        "runs/sweep"
    ),
    dataset_kind: Annotated[
        str, typer.Option(help="Data of BC, CQL and ADV-CQL (EXP-CQL: expert).")
    ] = "medium",
    dataset_version: Annotated[
        int, typer.Option(min=0, help="Version of the --dataset-kind datasets (EXP-CQL: expert-v0).")
    ] = 0,
    preset: Annotated[str, typer.Option(help="cpu or paper.")] = "cpu",
    eval_every: opt.EvalEvery = None,
    eval_episodes: opt.EvalEpisodes = None,
    overrides: opt.Overrides = None,
    final_episodes: Annotated[
        int,
        typer.Option(
            min=0, help="Episodes of each final model's evaluation, saved before a run counts as finished."
        ),
    ] = FINAL_EPISODES,
    address: Annotated[
        str | None, typer.Option(help="An existing Ray cluster (default: a local instance).")
    ] = None,
    num_cpus: Annotated[
        int | None, typer.Option(min=1, help="CPUs of the local instance (default: all).")
    ] = None,
    keep: Annotated[
        Path | None,
        typer.Option(
            help="Copy each finished run's small files (config, metrics, evaluations, versions; no "
            "model) here, as KEEP/<dataset>/<algo>/seed-N, e.g. benchmarks/cpu; runs already kept "
            "here are not trained again, and another run's files here are never overwritten."
        ),
    ] = None,
    settings: dict[str, Any] | None = None,
) -> None:
    """Every (task, algo, seed) as a Ray task; finished runs are skipped, interrupted ones resumed.

    Each algorithm takes the settings it uses and ignores the others; --set applies to every
    algorithm whose config has the field. What it prints (each run as it is queued, every evaluation
    while it trains, its final score) is also appended to OUT/sweep.log, timestamped.
    """
    from droneoffline.algos import run_preset  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.data import resolve  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.sweep import (  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
        Keep,
        SweepError,
        SweepOptions,
        parse_seeds,
        plan,
        plan_datasets,
        run_sweep,
    )

    quiet_d3rlpy()
    log = RunLog(out / "sweep.log")
    stopped = "interrupted: finished runs are kept; start the same sweep again to go on"
    with user_errors(stopped), _logged_end(log, stopped):
        algo_list = [a for a in algos.split(",") if a]
        if not algo_list:
            raise SweepError("--algos names no algorithm: give e.g. bc,cql")
        if bool(tasks) == bool(datasets):
            raise SweepError("give --tasks or --datasets (one of them)")
        for flag, folder in (("--out", out), ("--keep", keep)):
            if folder is not None and folder.exists() and not folder.is_dir():
                raise SweepError(f"{flag} {folder} is a file: give a folder")
        if datasets:
            runs = plan_datasets([d for d in datasets.split(",") if d], algo_list, parse_seeds(seeds), out)
        else:
            runs = plan(
                [t for t in tasks.split(",") if t],
                algo_list,
                parse_seeds(seeds),
                dataset_kind,
                out,
                version=dataset_version,
            )
        for dataset in sorted({r.dataset for r in runs}):
            resolve(dataset)  # every dataset exists before a single run starts
        run_preset(preset)
        options = SweepOptions(
            preset=preset,
            steps=steps,
            eval_every=eval_every,
            eval_episodes=eval_episodes,
            settings=dict(settings or {}),
            overrides=list(overrides or []),
            final_episodes=final_episodes,
        )
        log.say(f"sweep: {len(runs)} runs ({tasks or datasets} x {algos} x seeds {seeds}) into {out}")
        count = {"done": 0}

        def named(run: Any) -> str:
            return f"{run.dataset}/{run.algo}/seed-{run.seed}"

        def started(run: Any, step: int) -> None:
            log.start()
            log.say(f"  {named(run)}: queued" + (f", resumes from update {step:,}" if step else ""))

        def progress(run: Any, step: int, steps: int, score: float | None) -> None:
            shown = "" if score is None else f", normalised score {score:.1f}"
            log.say(f"  {named(run)}: update {step:,} of {steps:,}{shown}")

        def report(result: dict[str, object]) -> None:
            count["done"] += 1
            score = result["normalized_score"]
            resumed = f" (resumed from update {result['resumed_from']})" if result.get("resumed") else ""
            name = f"{result.get('dataset', result['task'])}/{result['algo']}/seed-{result['seed']}"
            shown = score if score is None else f"{score:.1f}"
            log.say(f"  [{count['done']}] {name}: finished, normalised score {shown}{resumed}")
            if "kept" in result:
                log.say(f"      kept {result['kept']}")
            if "not_kept" in result:
                log.say(f"      not kept: {result['not_kept']}")

        def kept_earlier(copy: Path) -> None:
            log.start()
            log.say(f"  kept {copy} (finished earlier)")

        results = run_sweep(
            runs,
            options,
            address=address,
            num_cpus=num_cpus,
            on_result=report,
            keep=None if keep is None else Keep(keep),
            on_kept=kept_earlier,
            on_progress=progress,
            on_start=started,
        )
        unkept = sum("not_kept" in r for r in results)
        log.say(
            f"done: {len(results)} runs trained"
            + (f" ({unkept} not kept: above, why)" if unkept else "")
            + f", {len(runs) - len(results)} already finished; `droneoffline results {out}` for the table"
        )


@contextmanager
def _logged_end(log: RunLog, interrupted: str) -> Iterator[None]:
    """An error or an interruption inside goes into the log as its last line, then on."""
    try:
        yield
    except DroneOfflineError as err:
        log.end(f"error: {err}")
        raise
    except KeyboardInterrupt:
        log.end(interrupted)
        raise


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
    transfer: Annotated[
        Path | None,
        typer.Option(help="A `droneoffline transfer` folder: its fine-tuning runs make the transfer figure."),
    ] = None,
    table: Annotated[
        Path | None,
        typer.Option(
            help="A reference-table plan (benchmarks/table.toml): the page opens with the seeds "
            "finished in each of its cells and the runs left; the summary has its datasets alone."
        ),
    ] = None,
) -> None:
    """A markdown report: results table, learning curves, the exact commands and the versions used."""
    from droneoffline.experiments.cards import measured_baselines, write_cards  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.report import (  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
        check_summary_target,
        write_report,
        write_summary,
    )

    with user_errors():
        # the cards' figures are gathered (and their inputs checked) before anything is written
        measured = measured_baselines(runs_dir, gaps, cards_into, evaluation or 20) if cards_into else None
        if summary_into is not None:
            check_summary_target(summary_into)  # before the page is written
        path = write_report(runs_dir, out, evaluation, transfer, table)
        if summary_into is not None:
            write_summary(summary_into, runs_dir, evaluation, table)
        changed = (
            write_cards(cards_into, runs_dir, gaps, evaluation or 20) if cards_into is not None else None
        )
    typer.echo(f"wrote {path}" + (f" and the summary in {summary_into}" if summary_into else ""))
    if measured is not None and changed is not None:
        with_runs = sum(1 for entry in measured.values() if set(entry) - {"gap"})
        with_gap = sum(1 for entry in measured.values() if "gap" in entry)
        typer.echo(
            f"cards in {cards_into}: BC/10%-BC runs of {with_runs} datasets, gap reports of {with_gap} "
            f"(from {gaps}); {len(changed)} files changed"
        )


def transfer(
    out: Annotated[Path, typer.Option(help="Folder of the pre-training and fine-tuning runs.")] = Path(
        "runs/transfer"
    ),
    algos: Annotated[str, typer.Option(help="Comma-separated algorithms.")] = "cql,adv-cql",
    seeds: Annotated[str, typer.Option(help="Seeds: 0-3, or 0,1.")] = "0",
    source: Annotated[str, typer.Option(help="Pre-training dataset.")] = "hover-expert-v0",
    target: Annotated[str, typer.Option(help="Fine-tuning dataset.")] = "hover_downfall-expert-v0",
    pretrain_steps: Annotated[int, typer.Option(min=1, help="Updates on the source data.")] = 10_000,
    steps: Annotated[int, typer.Option(min=1, help="Fine-tuning updates on the target data.")] = 5_000,
    eval_every: Annotated[
        int, typer.Option(min=1, help="Updates between evaluations (and loss points).")
    ] = 500,
) -> None:
    """The offline-transfer study (paper figure 5): fine-tune hover-trained agents on HoverDownfall."""
    from droneoffline.data import resolve  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.sweep import parse_seeds  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.transfer import plot_transfer, run_transfer  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors("interrupted: finished runs are kept; the same command goes on"):
        resolve(source)
        resolve(target)
        runs = run_transfer(
            out,
            algos=tuple(a for a in algos.split(",") if a),
            seeds=tuple(parse_seeds(seeds)),
            source=source,
            target=target,
            pretrain_steps=pretrain_steps,
            finetune_steps=steps,
            eval_every=eval_every,
            on_run=typer.echo,
        )
    typer.echo(f"wrote {plot_transfer(runs, out / 'transfer_policy_loss.png')}")
