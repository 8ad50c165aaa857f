"""``droneoffline bench``: timed benchmarks, one JSON object a line."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from droneoffline.bench import bench_collect, bench_env
from droneoffline.cli._common import user_errors

app = typer.Typer(
    help="Benchmarks: print what they timed on this machine, as JSON lines.", no_args_is_help=True
)


@app.command("env")
def env(
    task: Annotated[str, typer.Option(help="Task name or env id.")] = "hover",
    steps: Annotated[int, typer.Option(min=100, help="Control steps to time.")] = 20_000,
) -> None:
    """Control and physics steps per second of one env on one core."""
    with user_errors():
        result = bench_env(task, steps=steps)
    typer.echo(json.dumps(result))


@app.command("collect")
def collect(
    task: Annotated[str, typer.Option(help="Task name or env id.")] = "hover",
    episodes: Annotated[int, typer.Option(min=1, help="Episodes to collect.")] = 200,
    workers: Annotated[int | None, typer.Option(min=1, help="Worker processes (default: all cores).")] = None,
) -> None:
    """Transitions per second from the PID teacher into a Minari dataset."""
    with user_errors():
        result = bench_collect(task, episodes=episodes, workers=workers)
    typer.echo(json.dumps(result))
