"""``droneoffline lineworld``: the paper's motivating example (section 4, figure 1)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.cli._common import user_errors
from droneoffline.errors import DroneOfflineError, refuse_non_folder

#: The longest chain ``--states`` takes (the paper's figure goes to 200; the tables grow with it).
MAX_STATES = 10_000


def _chain_lengths(states: str) -> list[int]:
    """``--states`` as distinct chain lengths of 2 to :data:`MAX_STATES` (else one line)."""
    try:
        sizes = [int(x) for x in states.split(",")]
    except ValueError:
        raise DroneOfflineError(f"--states must be comma-separated integers, got {states!r}") from None
    if min(sizes) < 2 or max(sizes) > MAX_STATES:
        raise DroneOfflineError(f"--states needs chain lengths of 2 to {MAX_STATES:,}, got {states!r}")
    if len(set(sizes)) < len(sizes):
        raise DroneOfflineError(f"--states names a chain length twice: {states!r}")
    return sizes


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

    with user_errors():
        sizes = _chain_lengths(states)
        refuse_non_folder(out)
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
