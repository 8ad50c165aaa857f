"""``droneoffline bench``: timed benchmarks, one JSON object a line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.bench import (
    TRAIN_ALGOS,
    bench_collect,
    bench_env,
    bench_profile,
    bench_sample,
    bench_sweep,
    bench_train,
    save_bench_buffer,
)
from droneoffline.cli._common import quiet_d3rlpy, user_errors
from droneoffline.cli.envs import ScenarioOption
from droneoffline.envs.scenarios import scenario_from_text
from droneoffline.errors import DroneOfflineError, refuse_existing

app = typer.Typer(
    help="Benchmarks: print what they timed on this machine, as JSON lines.", no_args_is_help=True
)


@app.command("env")
def env(
    task: Annotated[str, typer.Option(help="Task name or env id.")] = "hover",
    steps: Annotated[int, typer.Option(min=100, help="Control steps to time.")] = 20_000,
    scenario: ScenarioOption = None,
) -> None:
    """Control and physics steps per second of one env on one core."""
    with user_errors():
        shift = scenario_from_text(scenario) if scenario is not None else None
        result = bench_env(task, steps=steps, scenario=shift)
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


@app.command("train")
def train(
    preset: Annotated[
        list[str] | None, typer.Option(help="Preset(s) to time (default: cpu and paper).")
    ] = None,
    scale: Annotated[float, typer.Option(min=0.01, help="Multiply the number of timed updates.")] = 1.0,
    algos: Annotated[
        str, typer.Option(help="Algorithms to time, comma-separated (stock d3rlpy CQL comes with cql).")
    ] = ",".join(TRAIN_ALGOS),
    device: Annotated[str, typer.Option(help="cpu or cuda:N: where the updates run.")] = "cpu:0",
    buffer: Annotated[
        Path | None,
        typer.Option(
            help="Sample batches from this file (made by --save-buffer) instead of collecting "
            "the data here: for a machine without PyBullet."
        ),
    ] = None,
    save_buffer: Annotated[
        Path | None,
        typer.Option(help="Only write the data the batches come from to this .npz file, and stop."),
    ] = None,
    default_allocator: Annotated[
        bool,
        typer.Option("--default-allocator", help="Keep glibc's allocator thresholds (training raises them)."),
    ] = False,
    compiled: Annotated[
        bool,
        typer.Option(
            "--compiled",
            help="Time CQL and ADV-CQL with the critics' pass compiled by torch.compile too "
            "(update=fused-compiled; compiling takes a minute or so before the timing).",
        ),
    ] = False,
) -> None:
    """Updates per second of BC, CQL, ADV-CQL, TD3+BC, IQL and SAC, one torch thread; CQL and ADV-CQL
    on their fused update and on d3rlpy's, timed in the same rounds, with the ratios; the batch
    sampler against d3rlpy's. On a GPU (--device cuda:0) without PyBullet, time from a --buffer
    made here."""
    from droneoffline.algos import run_preset  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors():
        if save_buffer is not None:
            refuse_existing(save_buffer, "--save-buffer")
            if not save_buffer.parent.is_dir():
                raise DroneOfflineError(f"no folder {save_buffer.parent} for --save-buffer {save_buffer}")
            typer.echo(
                json.dumps(
                    {
                        "bench": "buffer",
                        "path": str(save_buffer),
                        "transitions": save_bench_buffer(save_buffer),
                    }
                )
            )
            return
        names = tuple(preset or ("cpu", "paper"))
        for name in names:
            run_preset(name)
        rows = bench_train(
            names,
            scale=scale,
            algos=tuple(dict.fromkeys(a.strip() for a in algos.split(",") if a.strip())),
            device=device,
            buffer=buffer,
            allocator=not default_allocator,
            compiled=compiled,
        )
        rows.append(bench_sample(buffer=buffer))
    for row in rows:
        typer.echo(json.dumps(row))


@app.command("profile")
def profile(
    algo: Annotated[str, typer.Option(help="cql or adv-cql.")] = "cql",
    preset: Annotated[str, typer.Option(help="The preset's networks and batch.")] = "cpu",
    updates: Annotated[int, typer.Option(min=1, help="Updates profiled on each path.")] = 200,
    top: Annotated[int, typer.Option(min=1, help="Operators listed, by self CPU time.")] = 10,
    buffer: Annotated[
        Path | None, typer.Option(help="Sample batches from this file (made by `bench train --save-buffer`).")
    ] = None,
) -> None:
    """torch.profiler over the CQL family's update on d3rlpy's path and on the fused one, one torch
    thread: each path's top operators by self CPU time, one JSON line a path."""
    from droneoffline.algos import run_preset  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    quiet_d3rlpy()
    with user_errors():
        run_preset(preset)
        rows = bench_profile(algo, preset, updates, top, buffer)
    for row in rows:
        typer.echo(json.dumps(row))


@app.command("sweep")
def sweep(
    runs: Annotated[int, typer.Option(min=1, help="Runs in the sweep.")] = 4,
    steps: Annotated[int, typer.Option(min=10, help="CQL updates per run.")] = 800,
    workers: Annotated[int, typer.Option(min=1, help="CPUs of the local Ray instance.")] = 2,
) -> None:
    """Wall time of a sweep on a local Ray instance against the same runs one after another."""
    quiet_d3rlpy()
    with user_errors():
        result = bench_sweep(runs, steps, workers)
    typer.echo(json.dumps(result))
