"""``droneoffline sweep``, ``keep`` and ``transfer``: the commands that make and keep runs."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from droneoffline.algos.registry import DEFAULT_SEEDS, FINAL_EPISODES
from droneoffline.cli import _common as opt
from droneoffline.cli._common import RunLog, quiet_d3rlpy, user_errors
from droneoffline.errors import DroneOfflineError


def _robustness(scenario: str | None, final_episodes: int, tasks: set[str]) -> tuple[str, ...]:
    """The named scenarios of ``--scenario``, each with reference scores on every task of the
    sweep, checked before a run starts."""
    from droneoffline.evaluate import scenario_names, scenario_reference  # noqa: PLC0415  (the physics)
    from droneoffline.experiments.sweep import SweepError  # noqa: PLC0415  (the same)

    if scenario is None:
        return ()
    shifts = tuple(scenario_names(scenario))
    if not final_episodes:
        raise SweepError("--scenario evaluates the final model: it needs --final-episodes above 0")
    for task in sorted(tasks):
        for name in shifts:
            scenario_reference(task, name)
    return shifts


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
        if into.resolve() == runs.resolve() or runs.resolve() in into.resolve().parents:
            # the copies would be runs of the folder too, each seed then counted twice
            raise DroneOfflineError(
                f"--into {into} is inside {runs}: keep the copies outside the runs folder"
            )
        kept = keep_finished(
            runs, into, on_skipped=lambda run, why: typer.echo(f"skipped {run}: {why}", err=True)
        )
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
    seeds: Annotated[str, typer.Option(help="Seeds: 0-4, or 0,1,2 (default: the table's).")] = DEFAULT_SEEDS,
    steps: Annotated[int | None, typer.Option(min=1, help=opt.steps_help("Updates per run"))] = None,
    out: Annotated[Path, typer.Option(help="Runs folder: OUT/<task>/<algo>/seed-<seed>.")] = Path(
        "runs/sweep"
    ),
    dataset_kind: Annotated[
        str,
        typer.Option(help="Kind of the --tasks' datasets (EXP-CQL: expert); the table's is medium-replay."),
    ] = "medium-replay",
    dataset_version: Annotated[
        int, typer.Option(min=0, help="Version of the --dataset-kind datasets (EXP-CQL: expert-v0).")
    ] = 0,
    preset: Annotated[str, typer.Option(help=opt.preset_help())] = "cpu",
    eval_every: opt.EvalEvery = None,
    eval_episodes: opt.EvalEpisodes = None,
    overrides: opt.Overrides = None,
    final_episodes: opt.FinalEpisodes = FINAL_EPISODES,
    scenario: opt.Robustness = None,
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
        opt.note_deprecated(r.dataset for r in runs)
        run_preset(preset)
        shifts = _robustness(scenario, final_episodes, {resolve(r.dataset).task for r in runs})
        options = SweepOptions(
            preset=preset,
            steps=steps,
            eval_every=eval_every,
            eval_episodes=eval_episodes,
            settings=dict(settings or {}),
            overrides=list(overrides or []),
            final_episodes=final_episodes,
            scenarios=shifts,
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


def transfer(
    out: Annotated[Path, typer.Option(help="Folder of the pre-training and fine-tuning runs.")] = Path(
        "runs/transfer"
    ),
    algos: Annotated[str, typer.Option(help="Comma-separated algorithms.")] = "cql,adv-cql",
    seeds: Annotated[str, typer.Option(help="Seeds: 0-4, or 0,1 (default: the table's).")] = DEFAULT_SEEDS,
    source: Annotated[str, typer.Option(help="Pre-training dataset.")] = "hover-expert-v0",
    target: Annotated[str, typer.Option(help="Fine-tuning dataset.")] = "hover_downfall-expert-v0",
    pretrain_steps: Annotated[int, typer.Option(min=1, help="Updates on the source data.")] = 10_000,
    steps: Annotated[int, typer.Option(min=1, help="Fine-tuning updates on the target data.")] = 5_000,
    scratch_steps: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Updates of the from-scratch baseline (default: as many as --steps; give "
            "--pretrain-steps + --steps to match the pre-trained arm's updates in all).",
        ),
    ] = None,
    eval_every: Annotated[
        int, typer.Option(min=1, help="Updates between evaluations (and loss points).")
    ] = 500,
    eval_episodes: Annotated[int, typer.Option(min=1, help="Episodes of each periodic evaluation.")] = 3,
    final_episodes: opt.FinalEpisodes = FINAL_EPISODES,
    arms: Annotated[
        str,
        typer.Option(
            help="Which runs: all; transfer (pre-training and fine-tuning); scratch (the baseline "
            "trained on the target data from scratch, as many updates as the fine-tuning)."
        ),
    ] = "all",
) -> None:
    """The offline-transfer study (paper figure 5): pre-train on --source, fine-tune on --target.

    Beside each fine-tuning, the same algorithm trained on the target data from scratch says
    what the pre-training buys (OUT/scratch). Each run's evaluations print as they come and
    go, timestamped, to OUT/transfer.log too. Stopped (Ctrl-C), the same command resumes where
    the runs were; finished runs are reused.
    """
    from droneoffline.data import resolve  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.sweep import parse_seeds  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.experiments.transfer import plot_transfer, run_transfer  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    log = RunLog(out / "transfer.log")
    stopped = "interrupted: finished runs are kept; the same command goes on"
    with user_errors(stopped), _logged_end(log, stopped):
        resolve(source)
        resolve(target)
        if out.exists() and not out.is_dir():
            raise DroneOfflineError(f"--out {out} is a file: give a folder")
        log.say(
            f"transfer: {algos} x seeds {seeds}, {source} ({pretrain_steps:,} updates) "
            f"then {target} ({steps:,}"
            + ("" if scratch_steps in (None, steps) or arms == "transfer" else f"; scratch {scratch_steps:,}")
            + f") into {out}"
            + ("" if arms == "all" else f", {arms} runs only")
        )

        def say(line: str) -> None:  # the log file appears with the first run, after every check
            log.start()
            log.say(line)

        runs = run_transfer(
            out,
            algos=tuple(a for a in algos.split(",") if a),
            seeds=tuple(parse_seeds(seeds)),
            source=source,
            target=target,
            pretrain_steps=pretrain_steps,
            finetune_steps=steps,
            scratch_steps=scratch_steps,
            eval_every=eval_every,
            eval_episodes=eval_episodes,
            final_episodes=final_episodes,
            arms=arms,
            say=say,
        )
        log.say(f"wrote {plot_transfer(runs, out / 'transfer_policy_loss.png')}")
