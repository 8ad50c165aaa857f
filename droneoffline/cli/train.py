"""``droneoffline train`` and ``droneoffline evaluate``: offline agents on datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from tqdm import tqdm

from droneoffline.algos.registry import FINAL_EPISODES
from droneoffline.cli import _common as opt
from droneoffline.cli._common import quiet_d3rlpy, resumable, user_errors
from droneoffline.errors import MAX_SEED
from droneoffline.runs import TrainingError


def _check_resume(cfg: Any, given: dict[str, Any]) -> None:
    """Refuse options given with --resume that differ from the run's own (it keeps its own)."""
    differ = [
        f"--{name.replace('_', '-')} {value} (the run's: {ours})"
        for name, value in given.items()
        if value is not None and value != (ours := _run_value(cfg, name))
    ]
    if differ:
        raise TrainingError(f"--resume continues a run with its own settings; drop {', '.join(differ)}")


def _run_value(cfg: Any, name: str) -> Any:
    if name in cfg.settings:
        return cfg.settings[name]
    if name == "overrides":
        return [f"{k}={v}" for k, v in cfg.overrides.items()] or None
    return getattr(cfg, name, None)


def train(
    algo: Annotated[str | None, typer.Option(help="The algorithm: `droneoffline algos list`.")] = None,
    dataset: Annotated[str | None, typer.Option(help="Dataset id or alias, e.g. hover-expert-v0.")] = None,
    steps: Annotated[
        int | None,
        typer.Option(min=1, help=opt.steps_help()),
    ] = None,
    seed: Annotated[
        int | None, typer.Option(min=0, help="Seed of networks, batches and advice (default 0).")
    ] = None,
    preset: Annotated[str | None, typer.Option(help=opt.preset_help())] = None,
    eval_every: opt.EvalEvery = None,
    eval_episodes: opt.EvalEpisodes = None,
    overrides: opt.Overrides = None,
    device: Annotated[
        str | None, typer.Option(help="cpu or cuda:N (default: cuda:0 if there is one).")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Run directory (default: runs/<task>/<algo>/<seed>-<time>).")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option(help="Continue this run from its checkpoint, with its own settings.")
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="End with one JSON line: the run, its final score and rates.")
    ] = False,
    quiet: opt.Quiet = False,
    settings: dict[str, Any] | None = None,
) -> None:
    """Train an offline agent on a dataset; metrics.csv, config.json and model.d3 go to the run directory.

    Progress is a bar on a terminal and a line per evaluation in a log file (-q: neither).
    """
    from droneoffline import runs  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline import train as training  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.algos import registry  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    settings = settings or {}
    with user_errors("interrupted"):  # SIGTERM: main() makes it Ctrl-C for every command
        where = training.check_device(device or training.default_device())
        if resume is not None:
            cfg = runs.load_config(resume)
            given = dict(
                algo=algo,
                steps=steps,
                seed=seed,
                preset=preset,
                eval_every=eval_every,
                eval_episodes=eval_episodes,
                overrides=overrides,
                **settings,
            )
            if dataset is not None and resolve_alias(dataset) != cfg.dataset:
                given["dataset"] = dataset
            _check_resume(cfg, given)
            if out is not None and out != resume:
                raise runs.TrainingError("--out with --resume: a run resumes in its own folder")
            run_dir = resume
        else:
            if not algo or not dataset:
                raise runs.TrainingError("--algo and --dataset are required (or --resume RUN)")
            algorithm = registry.get(algo, offline=True)
            opt.note_deprecated([dataset])
            cfg = runs.RunConfig.resolve(
                algo,
                dataset,
                preset=preset or "cpu",
                steps=steps,
                seed=seed or 0,
                eval_every=eval_every,
                eval_episodes=eval_episodes,
                settings=settings,
                overrides=registry.parse_overrides(algorithm, overrides or []),
            )
            run_dir = out or runs.default_run_dir(cfg)
        if not as_json:
            typer.echo(f"run {run_dir}: {cfg.algo} on {cfg.dataset}, {cfg.steps} steps, preset {cfg.preset}")
        every = cfg.eval_every or max(1, cfg.steps // 10)
        with opt.Progress(cfg.steps, f"{cfg.algo} {cfg.dataset}", "updates", every=every, quiet=quiet) as bar:

            def progress(step: int, last: dict[str, float]) -> None:
                if step % 50 == 0 or step % every == 0 or step == cfg.steps:
                    keys = ("critic_loss", "actor_loss", "loss", "r_int", "normalized_score")
                    shown = {"normalized_score": "normalised"}
                    bar.update_to(
                        step, ", ".join(f"{shown.get(k, k)} {last[k]:.3g}" for k in keys if k in last)
                    )

            with resumable(run_dir, f"droneoffline train --resume {run_dir}"):
                result = training.train(
                    cfg, run_dir, resume=resume is not None, on_step=progress, device=where
                )
    score = result.get("normalized_score")
    if as_json:
        final = {
            "run": str(run_dir),
            "algo": cfg.algo,
            "dataset": cfg.dataset,
            "steps": cfg.steps,
            "seed": cfg.seed,
        }
        keys = ("normalized_score", "mean_return", "success_rate", "crash_rate")
        typer.echo(json.dumps({**final, **{k: result[k] for k in keys if k in result}}))
        return
    typer.echo(
        f"done: {run_dir}"
        + (
            f"  normalised score {score:.1f}  success {result['success_rate']:.0%}"
            if score is not None
            else ""
        )
    )


def resolve_alias(dataset: str) -> str:
    from droneoffline.data import resolve  # noqa: PLC0415  (minari)

    return resolve(dataset).alias


def evaluate(
    run: Annotated[Path, typer.Argument(help="A run directory made by `droneoffline train`.")],
    episodes: Annotated[
        int, typer.Option(min=1, help="Seeded evaluation episodes (the tables' final score takes 20).")
    ] = FINAL_EPISODES,
    scenario: Annotated[
        str | None,
        typer.Option(
            help="Also fly the model in these named dynamics-shift scenarios, comma-separated, or "
            "standard (all of them; `droneoffline envs scenarios` lists them): each scored with "
            "the reference scores measured in it."
        ),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of a table (one line a scenario).")
    ] = False,
    save: Annotated[
        bool, typer.Option(help="Keep the result in RUN/evaluations.json (for `results --evaluation N`).")
    ] = True,
    device: Annotated[
        str | None, typer.Option(help="cpu or cuda:N (default: cuda:0 if there is one).")
    ] = None,
) -> None:
    """Mean and std of return, normalised score, success and crash rates of a trained run,
    on its task and, with --scenario, in each dynamics-shift scenario named."""
    from droneoffline.evaluate import (  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
        EVALUATIONS,
        evaluate_run,
        save_evaluation,
        scenario_names,
        scenario_reference,
        stored_evaluations,
    )
    from droneoffline.runs import load_config  # noqa: PLC0415  (the same)
    from droneoffline.train import check_device, default_device  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    results = []
    with user_errors():
        shifts: list[str | None] = [None, *(scenario_names(scenario) if scenario is not None else [])]
        if save and run.is_dir():
            stored_evaluations(run / EVALUATIONS)  # one that cannot take the result: before the episodes
        if len(shifts) > 1 and run.is_dir():
            task = load_config(run).task
            for name in shifts[1:]:  # every scenario scored: before the first episode
                scenario_reference(task, str(name))
        where = check_device(device or default_device())
        unsaved: str | None = None
        for name in shifts:  # each kept as it finishes: a Ctrl-C loses only the one under way
            results.append(evaluate_run(run, episodes, device=where, scenario=name))
            if save and unsaved is None:
                try:
                    save_evaluation(run, results[-1])
                except OSError as err:
                    unsaved = err.strerror
    if unsaved is not None:
        typer.echo(f"note: the evaluation was not saved in {run}: {unsaved}", err=True)
    if as_json:
        for result in results:
            typer.echo(json.dumps(result))
        return
    first = results[0]
    typer.echo(f"{'run':<10}{first['run']}\n{'algo':<10}{first['algo']} on {first['dataset']}")
    typer.echo(f"{'scenario':<16}{'episodes':>9}{'return':>18}{'normalised':>12}{'success':>9}{'crash':>8}")
    for result in results:
        ret = f"{result['mean_return']:.1f} +- {result['std_return']:.1f}"
        typer.echo(
            f"{result.get('scenario', 'nominal'):<16}{result['episodes']:>9}{ret:>18}"
            f"{result['normalized_score']:>12.1f}{result['success_rate']:>9.0%}{result['crash_rate']:>8.0%}"
        )


def probe(
    run: Annotated[Path, typer.Argument(help="A CQL, EXP-CQL or ADV-CQL run directory.")],
    teacher: Annotated[
        str | None, typer.Option(help="Teacher spec (default: the run's, else the dataset's).")
    ] = None,
    samples: Annotated[int, typer.Option(min=1, help="Dataset states to probe.")] = 2048,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    device: Annotated[
        str | None, typer.Option(help="cpu or cuda:N (default: cuda:0 if there is one).")
    ] = None,
) -> None:
    """The critic's Q at the data's, the teacher's, the policy's, uniform and bound actions."""
    from droneoffline.experiments.diagnostics import probe_critic  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.train import check_device, default_device  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors():
        result = probe_critic(run, teacher, samples, device=check_device(device or default_device()))
    if as_json:
        typer.echo(json.dumps(result))
        return
    typer.echo(
        f"{result['algo']} on {result['dataset']}, {result['states']} states, teacher {result['teacher']}"
    )
    typer.echo(f"{'action':<12}{'mean Q':>10}")
    for name in ("data", "teacher", "policy", "uniform", "bound", "near_bound"):
        typer.echo(f"{name:<12}{result[f'q_{name}']:>10.2f}")
    typer.echo(
        f"teacher's action above the policy's on {result['teacher_over_policy']:.0%} of the states; "
        f"mean |policy - teacher| {result['policy_teacher_gap']:.2f}"
    )
    typer.echo(
        f"bound ridge (Q with one motor on a bound minus at 0.9 of it) {result['bound_ridge']:+.2f}; "
        f"{result['data_on_bound']:.0%} of the data's action coordinates lie on a bound"
    )


def _sac_help(name: str) -> str:
    from droneoffline.algos.sac import SAC_SETTINGS  # noqa: PLC0415  (the declaration: no torch)

    return next(s.help for s in SAC_SETTINGS if s.name == name)


def teach(
    task: Annotated[str, typer.Option(help="Task name or env id.")] = "",
    steps: Annotated[
        int | None, typer.Option(min=100, help="Environment steps (default: the paper's, 2e5; gate 5e5).")
    ] = None,
    seed: Annotated[
        int, typer.Option(min=0, max=MAX_SEED, help="Seed of networks, exploration and episodes.")
    ] = 0,
    preset: Annotated[
        str, typer.Option(help="Network sizes and learning rates: cpu or paper (SAC has no long preset).")
    ] = "cpu",
    eval_every: Annotated[int, typer.Option(min=1, help="Steps between evaluations.")] = 1000,
    eval_episodes: Annotated[int, typer.Option(min=1, help="Episodes per evaluation.")] = 5,
    early_stop: Annotated[
        bool,
        typer.Option(help="Stop after 3 evaluations in a row within 2 points of the PID expert."),
    ] = True,
    out: Annotated[
        Path | None, typer.Option(help="Run folder (default: teachers/<task>-sac-<seed>).")
    ] = None,
    resume: Annotated[Path | None, typer.Option(help="Continue this teach run from its checkpoint.")] = None,
    device: Annotated[str | None, typer.Option(help="cpu or cuda:N.")] = None,
    initial_temperature: Annotated[
        float | None, typer.Option(min=1e-6, help=_sac_help("initial_temperature"))
    ] = None,
    temp_learning_rate: Annotated[
        float | None, typer.Option(min=0.0, help=_sac_help("temp_learning_rate"))
    ] = None,
    updates_per_step: Annotated[int, typer.Option(min=1, help=_sac_help("updates_per_step"))] = 1,
) -> None:
    """Train a SAC teacher online; use it with --teacher sac:PATH in collect and train."""
    from droneoffline.runs import TrainingError  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.teach import TeachConfig  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.teach import teach as run_teach  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.train import check_device, default_device  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors("interrupted"):
        if resume is not None:
            config = resume / "config.json"
            if not config.is_file():
                raise TrainingError(f"{resume} is not a teach run (no config.json)")
            try:
                cfg = TeachConfig(**json.loads(config.read_text()))
            except (ValueError, TypeError) as err:  # not JSON, not a mapping, not a teach run's fields
                why = f"{type(err).__name__}: {err}"
                raise TrainingError(f"{config} is not a teach run config ({why})") from None
            folder = resume
        else:
            if not task:
                raise TrainingError("--task is required (or --resume RUN)")
            cfg = TeachConfig.resolve(
                task,
                steps,
                seed=seed,
                preset=preset,
                eval_every=eval_every,
                eval_episodes=eval_episodes,
                early_stop=early_stop,
                device=check_device(device or default_device()),
                initial_temperature=initial_temperature,
                temp_learning_rate=temp_learning_rate,
                updates_per_step=updates_per_step,
            )
            folder = out or Path("teachers") / f"{cfg.task}-sac-{seed}"
        typer.echo(f"teach {folder}: SAC on {cfg.task}, up to {cfg.steps} steps, preset {cfg.preset}")
        with tqdm(total=cfg.steps, desc=f"teach {cfg.task}", unit="step", disable=None) as bar:

            def report(step: int, row: dict[str, float]) -> None:
                tqdm.write(
                    f"step {step:>8}  return {row['mean_return']:8.2f}  normalised "
                    f"{row['normalized_score']:6.1f}  success {row['success_rate']:.0%}"
                )

            def progress(step: int) -> None:
                bar.update(step - bar.n)

            with resumable(folder, f"droneoffline teach --resume {folder}"):
                path = run_teach(cfg, folder, resume=resume is not None, on_eval=report, on_step=progress)
    typer.echo(f"teacher saved: {path}  (use --teacher sac:{path})")
