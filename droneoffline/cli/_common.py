"""What every command shares: turning user errors into one line and exit code 2."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Annotated

import typer

from droneoffline.data.collect import default_workers
from droneoffline.errors import DroneOfflineError

EXIT_USER_ERROR = 2
#: Worker processes of collecting commands when --workers is not given: every core (at most 8).
DEFAULT_WORKERS = default_workers()


EXIT_INTERRUPTED = 130


@contextmanager
def user_errors(interrupted: str = "interrupted") -> Iterator[None]:
    """Report a :class:`DroneOfflineError` as ``error: ...`` on stderr and exit with 2.

    Ctrl-C prints ``interrupted`` (what the command leaves behind) and exits with 130.
    """
    try:
        yield
    except DroneOfflineError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_USER_ERROR) from None
    except KeyboardInterrupt:
        typer.echo(interrupted, err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM (``kill``, ``timeout``, a batch scheduler's notice) like Ctrl-C inside.

    A background job started from a script ignores SIGINT, so SIGTERM is the signal that
    reaches it; this way it too leaves the last checkpoint behind.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(_signum: int, _frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def quiet_d3rlpy() -> None:
    """d3rlpy logs INFO lines (signatures, action size) to stdout through structlog; keep warnings."""
    import logging  # noqa: PLC0415

    import structlog  # noqa: PLC0415

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


# Options that `train` and `sweep` share. None means: the preset's value, or the default named.
AdviceWeight = Annotated[float | None, typer.Option(help="ADV-CQL: weight of the intrinsic reward (0.1).")]
InitialTemperature = Annotated[
    float | None,
    typer.Option(min=1e-6, help="Start of CQL's and ADV-CQL's learned entropy temperature (1.0)."),
]
TempLearningRate = Annotated[
    float | None,
    typer.Option(min=0.0, help="Adam's learning rate for that temperature (the preset's: 1e-4)."),
]
ActionSamples = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="CQL's and ADV-CQL's sampled actions per state in the conservative log-sum-exp "
        "(the preset's: cpu 4, paper 10).",
    ),
]
AggregateEvery = Annotated[
    int | None, typer.Option(min=0, help="ADV-CQL: updates between aggregations (0: none).")
]
AggregateEpisodes = Annotated[
    int | None, typer.Option(min=0, help="ADV-CQL: teacher episodes per aggregation.")
]
AggregateFrom = Annotated[
    str,
    typer.Option(
        help="ADV-CQL's aggregated episodes: teacher (its own sampling) or dataset "
        "(with the dataset's recorded action noise)."
    ),
]
EvalEvery = Annotated[int | None, typer.Option(min=0, help="Updates between evaluations.")]
EvalEpisodes = Annotated[int | None, typer.Option(min=1, help="Episodes per evaluation.")]
