"""``droneoffline train`` and ``droneoffline evaluate``: offline agents on datasets."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from tqdm import tqdm

from droneoffline.cli import _common as opt
from droneoffline.cli._common import quiet_d3rlpy, terminate_as_interrupt, user_errors


def _default_device() -> str:
    import torch  # noqa: PLC0415

    return "cuda:0" if torch.cuda.is_available() else "cpu"


def train(
    algo: Annotated[str, typer.Option(help="bc, cql, exp-cql (CQL on the task's expert data) or adv-cql.")],
    dataset: Annotated[str, typer.Option(help="Dataset id or alias, e.g. hover-expert-v0.")] = "",
    steps: Annotated[int | None, typer.Option(min=1, help="Updates (default: the preset's).")] = None,
    seed: Annotated[int, typer.Option(help="Seed of networks, batches and advice.")] = 0,
    preset: Annotated[
        str, typer.Option(help="cpu (2 x 256, batch 256) or paper (2 x 1024, batch 1024).")
    ] = "cpu",
    teacher: Annotated[
        str | None, typer.Option(help="ADV-CQL's teacher spec (default: the dataset's).")
    ] = None,
    advice_weight: opt.AdviceWeight = None,
    initial_temperature: opt.InitialTemperature = None,
    temp_learning_rate: opt.TempLearningRate = None,
    action_samples: opt.ActionSamples = None,
    aggregate_every: opt.AggregateEvery = None,
    aggregate_episodes: opt.AggregateEpisodes = None,
    aggregate_from: opt.AggregateFrom = "teacher",
    eval_every: opt.EvalEvery = None,
    eval_episodes: opt.EvalEpisodes = None,
    device: Annotated[str | None, typer.Option(help="cpu or cuda:N (default: cuda:0 if present).")] = None,
    out: Annotated[
        Path | None, typer.Option(help="Run directory (default: runs/<task>/<algo>/<seed>-<time>).")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option(help="Continue this run directory from its checkpoint.")
    ] = None,
) -> None:
    """Train an offline agent on a dataset; metrics.csv, config.json and model.d3 go to the run directory."""
    from droneoffline import runs  # noqa: PLC0415
    from droneoffline import train as training  # noqa: PLC0415

    quiet_d3rlpy()
    with user_errors("interrupted"), terminate_as_interrupt():
        if resume is not None:
            cfg = runs.load_config(resume)
            run_dir = resume
        else:
            if not dataset:
                raise runs.TrainingError("--dataset is required (or --resume RUN)")
            cfg = runs.RunConfig.resolve(
                algo,
                dataset,
                preset=preset,
                steps=steps,
                seed=seed,
                teacher=teacher,
                advice_weight=advice_weight,
                initial_temperature=initial_temperature,
                temp_learning_rate=temp_learning_rate,
                action_samples=action_samples,
                aggregate_every=aggregate_every,
                aggregate_episodes=aggregate_episodes,
                aggregate_from=aggregate_from,
                eval_every=eval_every,
                eval_episodes=eval_episodes,
                device=device or _default_device(),
            )
            run_dir = out or runs.default_run_dir(cfg)
        typer.echo(f"run {run_dir}: {cfg.algo} on {cfg.dataset}, {cfg.steps} steps, preset {cfg.preset}")
        with tqdm(total=cfg.steps, desc=f"{cfg.algo} {cfg.task}", unit="step", disable=None) as bar:
            shown = {"step": 0}

            def progress(step: int, last: dict[str, float]) -> None:
                bar.update(step - shown["step"])
                shown["step"] = step
                if step % 50 == 0:
                    keys = ("critic_loss", "actor_loss", "loss", "r_int", "normalized_score")
                    bar.set_postfix({k: f"{last[k]:.3g}" for k in keys if k in last})

            try:
                result = training.train(cfg, run_dir, resume=resume is not None, on_step=progress)
            except KeyboardInterrupt:
                typer.echo(
                    f"interrupted; the last checkpoint is in {run_dir}; continue with "
                    f"`droneoffline train --algo {cfg.algo} --resume {run_dir}`",
                    err=True,
                )
                raise typer.Exit(130) from None
    score = result.get("normalized_score")
    typer.echo(
        f"done: {run_dir}"
        + (
            f"  normalised score {score:.1f}  success {result['success_rate']:.0%}"
            if score is not None
            else ""
        )
    )


def evaluate(
    run: Annotated[Path, typer.Argument(help="A run directory made by `droneoffline train`.")],
    episodes: Annotated[int, typer.Option(min=1, help="Seeded evaluation episodes.")] = 10,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    save: Annotated[
        bool, typer.Option(help="Keep the result in RUN/evaluations.json (for `results --evaluation N`).")
    ] = True,
) -> None:
    """Mean and std of return, normalised score, success and crash rates of a trained run."""
    from droneoffline.evaluate import evaluate_run, save_evaluation  # noqa: PLC0415

    quiet_d3rlpy()
    with user_errors():
        result = evaluate_run(run, episodes)
    if save:
        try:
            save_evaluation(run, result)
        except OSError as err:
            typer.echo(f"note: the evaluation was not saved in {run}: {err.strerror}", err=True)
    if as_json:
        typer.echo(json.dumps(result))
        return
    typer.echo(f"{'run':<10}{result['run']}\n{'algo':<10}{result['algo']} on {result['dataset']}")
    typer.echo(f"{'episodes':>9}{'return':>18}{'normalised':>12}{'success':>9}{'crash':>8}")
    ret = f"{result['mean_return']:.1f} +- {result['std_return']:.1f}"
    typer.echo(
        f"{result['episodes']:>9}{ret:>18}{result['normalized_score']:>12.1f}"
        f"{result['success_rate']:>9.0%}{result['crash_rate']:>8.0%}"
    )


def probe(
    run: Annotated[Path, typer.Argument(help="A CQL, EXP-CQL or ADV-CQL run directory.")],
    teacher: Annotated[
        str | None, typer.Option(help="Teacher spec (default: the run's, else the dataset's).")
    ] = None,
    samples: Annotated[int, typer.Option(min=1, help="Dataset states to probe.")] = 2048,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """The critic's Q at the data's, the teacher's, the policy's, uniform and bound actions."""
    from droneoffline.evaluate import probe_critic  # noqa: PLC0415

    quiet_d3rlpy()
    with user_errors():
        result = probe_critic(run, teacher, samples)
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


def teach(
    task: Annotated[str, typer.Option(help="Task name or env id.")] = "",
    steps: Annotated[
        int | None, typer.Option(min=100, help="Environment steps (default: the paper's, 2e5; gate 5e5).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of networks, exploration and episodes.")] = 0,
    preset: Annotated[str, typer.Option(help="Network sizes and learning rates: cpu or paper.")] = "cpu",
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
) -> None:
    """Train a SAC teacher online; use it with --teacher sac:PATH in collect and train."""
    from droneoffline.runs import TrainingError  # noqa: PLC0415
    from droneoffline.teach import TeachConfig  # noqa: PLC0415
    from droneoffline.teach import teach as run_teach  # noqa: PLC0415

    quiet_d3rlpy()
    with user_errors("interrupted"):
        if resume is not None:
            config = resume / "config.json"
            if not config.is_file():
                raise TrainingError(f"{resume} is not a teach run (no config.json)")
            cfg = TeachConfig(**json.loads(config.read_text()))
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
                device=device or _default_device(),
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

            try:
                path = run_teach(cfg, folder, resume=resume is not None, on_eval=report, on_step=progress)
            except KeyboardInterrupt:
                typer.echo(
                    f"interrupted; the last checkpoint is in {folder}; continue with "
                    f"`droneoffline teach --resume {folder}`",
                    err=True,
                )
                raise typer.Exit(130) from None
    typer.echo(f"teacher saved: {path}  (use --teacher sac:{path})")
