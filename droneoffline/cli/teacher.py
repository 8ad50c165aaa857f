"""``droneoffline teacher``: check how well a teacher solves the tasks."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
import typer
from tqdm import tqdm

from droneoffline import envs
from droneoffline.cli._common import user_errors
from droneoffline.envs.rollout import EpisodeResult, run_episodes, summarise
from droneoffline.errors import MAX_SEED
from droneoffline.teachers import make_teacher

app = typer.Typer(
    help="Teachers: the privileged PID controller, random actions, shipped SAC policies (sac:TASK).",
    no_args_is_help=True,
)


@app.command("check")
def check(
    task: Annotated[
        str,
        typer.Option(
            help="Task name (takeoff, hover, zigzag, flythrugate, hover_downfall), env id, or 'all'."
        ),
    ] = "all",
    episodes: Annotated[
        int, typer.Option(min=1, help="Seeded episodes per task (seeds SEED..SEED+N-1).")
    ] = 20,
    teacher: Annotated[
        str, typer.Option(help="Teacher spec, e.g. pid, pid:std=0.1, random, sac:hover.")
    ] = "pid",
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="First episode seed.")] = 0,
    stochastic: Annotated[bool, typer.Option(help="Sample from the teacher instead of its mean.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="One JSON object per task instead of a table.")
    ] = False,
) -> None:
    """Fly a teacher for N seeded episodes per task; print success rate and return."""
    with user_errors():
        tasks = list(envs.TASKS) if task == "all" else [envs.task_name(task)]
        policy_teacher = make_teacher(teacher)
    if not as_json:
        typer.echo(f"{'task':<16}{'episodes':>9}{'success':>9}{'crash':>8}{'return':>16}")
    for name in tasks:
        env = envs.make(name)
        rng = np.random.default_rng(seed)

        def policy(obs: np.ndarray, rng: np.random.Generator = rng) -> np.ndarray:
            return policy_teacher.act(obs, deterministic=not stochastic, rng=rng)

        with tqdm(total=episodes, desc=name, unit="ep", leave=False, disable=None) as bar:

            def advance(_result: EpisodeResult, bar: tqdm = bar) -> None:
                bar.update(1)

            results = run_episodes(env, policy, range(seed, seed + episodes), on_episode=advance)
        env.close()
        s = summarise(results)
        if as_json:
            typer.echo(
                json.dumps(
                    {
                        "task": name,
                        "teacher": policy_teacher.spec,
                        "episodes": s.episodes,
                        "success_rate": s.success_rate,
                        "mean_return": round(s.mean_return, 4),
                        "std_return": round(s.std_return, 4),
                        "crash_rate": s.crash_rate,
                    }
                )
            )
        else:
            ret = f"{s.mean_return:.1f} +- {s.std_return:.1f}"
            typer.echo(f"{name:<16}{s.episodes:>9}{s.success_rate:>9.0%}{s.crash_rate:>8.0%}{ret:>16}")
