"""``droneoffline lineworld``: the paper's motivating example (section 4, figure 1)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer


def lineworld(
    out: Annotated[
        Path, typer.Option(help="Folder for the two PNG figures and the CSV (made there before: replaced).")
    ] = Path("lineworld"),
    seeds: Annotated[int, typer.Option(min=1, help="Seeds per agent and chain length.")] = 5,
    states: Annotated[str, typer.Option(help="Chain lengths of the regret figure, comma-separated.")] = (
        "10,25,50,100,150,200"
    ),
    iterations: Annotated[int, typer.Option(min=1, help="Iterations of each agent.")] = 600,
) -> None:
    """Average return in the 200-state chain and average regret against the number of states."""
    from droneoffline.experiments.lineworld import LineworldConfig, study, write_outputs  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    try:
        sizes = [int(x) for x in states.split(",") if x.strip()]
    except ValueError:
        typer.echo(f"error: --states must be comma-separated integers, got {states!r}", err=True)
        raise typer.Exit(2) from None
    if not sizes or min(sizes) < 2:
        typer.echo(f"error: --states needs chain lengths of at least 2, got {states!r}", err=True)
        raise typer.Exit(2)
    start = time.perf_counter()
    result = study(sizes, seeds=seeds, cfg=LineworldConfig(iterations=iterations))
    paths = write_outputs(result, out)
    elapsed = time.perf_counter() - start
    typer.echo(f"lineworld: {len(sizes)} chain lengths x 2 agents x {seeds} seeds in {elapsed:.1f} s")
    for agent in ("online", "offline"):
        regret = ", ".join(
            f"{n}: {r:.1f}" for n, r in zip(sizes, result[f"{agent}_regret"].mean(1), strict=True)
        )
        typer.echo(f"  {agent:<8} average regret by states  {regret}")
    for p in paths:
        typer.echo(f"  wrote {p}")
