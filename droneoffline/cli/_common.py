"""What every command shares: turning user errors into one line and exit code 2."""

from __future__ import annotations

import functools
import inspect
import logging
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated, Any

import typer

from droneoffline.data.suite.collect import default_workers
from droneoffline.errors import DroneOfflineError

if TYPE_CHECKING:
    from pathlib import Path

    from droneoffline.algos.registry import Algorithm, Setting
    from droneoffline.data.ids import DatasetId

EXIT_USER_ERROR = 2
#: Worker processes of collecting commands when --workers is not given: every core (at most 8).
DEFAULT_WORKERS = default_workers()


EXIT_INTERRUPTED = 130


@contextmanager
def user_errors(interrupted: str = "interrupted") -> Iterator[None]:
    """Report a :class:`DroneOfflineError` as ``error: ...`` on stderr and exit with 2; so too
    a file or folder the system refuses (an --out that is a file, a folder that cannot be
    made, no space left), named with the system's reason.

    Ctrl-C prints ``interrupted`` (what the command leaves behind) and exits with 130.
    """
    try:
        yield
    except DroneOfflineError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(EXIT_USER_ERROR) from None
    except OSError as err:
        typer.echo(f"error: {describe_os_error(err)}", err=True)
        raise typer.Exit(EXIT_USER_ERROR) from None
    except KeyboardInterrupt:
        typer.echo(interrupted, err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None


def describe_os_error(err: OSError) -> str:
    """The path the system refused and why, in one line (a rename names its target)."""
    path = err.filename2 if err.filename2 is not None else err.filename
    reason = err.strerror or type(err).__name__
    return f"{path}: {reason}" if path is not None else reason


class RunLog:
    """What a long command prints, also appended to a log file, each line timestamped.

    The file is made only once the command starts work (:meth:`start`): a command stopped by
    bad input leaves no file behind. Lines said before are written then.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._held: list[str] = []
        self._started = False

    def say(self, line: str) -> None:
        typer.echo(line)
        if self._started:
            self._append([line])
        else:
            self._held.append(line)

    def start(self) -> None:
        if not self._started:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise DroneOfflineError(f"cannot make {self.path.parent}: {err.strerror}") from None
            self._started = True
            self._append(self._held)
            self._held = []

    def end(self, line: str) -> None:
        """The last line (an error, an interruption), in the file only: it is printed elsewhere."""
        if self._started:
            self._append([line])

    def _append(self, lines: list[str]) -> None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        try:
            with self.path.open("a") as f:
                f.writelines(f"{stamp} {line}\n" for line in lines)
        except OSError as err:
            raise DroneOfflineError(f"cannot write {self.path}: {err.strerror}") from None


@contextmanager
def resumable(folder: object, resume_command: str) -> Iterator[None]:
    """Ctrl-C or SIGTERM inside: say where the checkpoint is and how to go on, exit with 130."""
    try:
        yield
    except KeyboardInterrupt:
        typer.echo(
            f"interrupted; the last checkpoint is in {folder}; continue with `{resume_command}`", err=True
        )
        raise typer.Exit(EXIT_INTERRUPTED) from None


def quiet_d3rlpy() -> None:
    """d3rlpy logs INFO lines (signatures, action size) to stdout through structlog; keep warnings."""
    import structlog  # noqa: PLC0415  (d3rlpy's logger, configured once d3rlpy is used)

    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))


def _setting_help(setting: Setting, algos: list[Algorithm]) -> str:
    """The setting's help, its choices, and which algorithms use it with which defaults."""
    from droneoffline.algos.registry import PRESETS, format_value  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    users = [a for a in algos if a.setting(setting.name) is not None]
    groups: dict[str, list[str]] = {}
    for algo in users:
        defaults = {p: format_value(algo.default(setting, p)) for p in PRESETS if p in algo.presets}
        shown = set(defaults.values())
        if not shown or shown == {""}:
            text = ""
        elif len(shown) == 1:
            text = shown.pop()
        else:
            text = ", ".join(f"{p} {v}" for p, v in defaults.items())
        groups.setdefault(text, []).append(algo.name)
    choices = f" ({', '.join(setting.choices)})" if setting.choices else ""
    if len(groups) == 1:
        ((text, names),) = groups.items()
        return f"{setting.help}{choices} ({', '.join(names)}{f'; default {text}' if text else ''})"
    parts = [f"{', '.join(names)}{f' {text}' if text else ''}" for text, names in groups.items()]
    return f"{setting.help}{choices} (default: {'; '.join(parts)})"


def note_deprecated(aliases: Iterable[str]) -> None:
    """One line on stderr for each deprecated suite id among ``aliases`` (it still works)."""
    from droneoffline.data.ids import parse_dataset_id  # noqa: PLC0415  (loaded when the command runs)
    from droneoffline.data.suite.recipes import deprecation_note  # noqa: PLC0415  (the same)

    for alias in dict.fromkeys(aliases):
        try:
            note = deprecation_note(parse_dataset_id(alias))
        except DroneOfflineError:
            continue  # a bad id: the command's own check says so
        if note:
            typer.echo(note, err=True)


def resolve_noted(dataset_id: str) -> DatasetId:
    """The dataset ``dataset_id`` names (a local one, or the suite's under its current id), with
    the line naming the new id where it is a deprecated one: what a command taking one id does
    first."""
    from droneoffline.data import resolve  # noqa: PLC0415  (loaded when the command runs)

    note_deprecated([dataset_id])
    return resolve(dataset_id)


def preset_help() -> str:
    """The help of ``--preset``: each preset's networks and batch, per algorithm, from the registry."""
    from droneoffline.algos import registry  # noqa: PLC0415  (the algorithms register on import)

    parts = [f"{name}: {registry.preset_summary(name)}" for name in registry.PRESETS]
    return f"The preset, networks and batch ({'. '.join(parts)}). Default: cpu."


def steps_help(what: str = "Updates") -> str:
    """The help of ``--steps``: each preset's number of updates (and the gate task's), from the registry."""
    from droneoffline.algos import registry  # noqa: PLC0415  (the algorithms register on import)

    parts = []
    for name in registry.PRESETS:
        run = registry.run_preset(name)
        gate = f" (gate {run.gate_steps})" if run.gate_steps != run.steps else ""
        parts.append(f"{name} {run.steps}{gate}")
    return f"{what} (default: the preset's, {', '.join(parts)})."


def with_settings(func: Callable[..., Any]) -> Callable[..., Any]:
    """Give a command one option per run setting of the registry's algorithms.

    ``func`` takes ``settings`` (a dict: setting name -> the value given, or None) in place of
    the options; the options, their types, bounds and help come from each setting's one
    declaration in ``droneoffline.algos``. Made when the app is built, so an algorithm
    registered before that gets its options too.
    """
    from droneoffline.algos import registry  # noqa: PLC0415  (the algorithms register on import)

    own = inspect.signature(func, eval_str=True)
    params = [p for p in own.parameters.values() if p.name != "settings"]
    algos = [a for a in registry.algorithms() if not a.online]
    declared = registry.all_settings(algos)
    taken = {p.name for p in params}
    extra = [
        inspect.Parameter(
            s.name,
            inspect.Parameter.KEYWORD_ONLY,
            default=None,
            annotation=Annotated[
                s.kind | None,
                typer.Option(s.option, help=_setting_help(s, algos), min=s.min, show_default=False),
            ],
        )
        for s in declared
        if s.name not in taken
    ]

    @functools.wraps(func)
    def command(**kwargs: Any) -> Any:
        settings = {s.name: kwargs.pop(s.name, None) for s in declared}
        return func(settings=settings, **kwargs)

    signature = own.replace(parameters=[*params, *extra], return_annotation=None)
    command.__signature__ = signature  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in signature.parameters.values()}
    del command.__wrapped__  # typer would read func's signature through it
    return command


Overrides = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="FIELD=VALUE",
        help="Set any scalar field of the algorithm's d3rlpy config (repeatable); "
        "`droneoffline algos show NAME` lists them.",
        show_default=False,
    ),
]
#: their defaults are typed out here (the registry loads only when a command runs); a test holds
#: them to ``registry.RUN_PRESETS``
EvalEvery = Annotated[
    int | None,
    typer.Option(
        min=0,
        help="Updates between evaluations (default: the preset's, cpu 1000, long 5000, paper 1000).",
        show_default=False,
    ),
]
EvalEpisodes = Annotated[
    int | None,
    typer.Option(min=1, help="Episodes per evaluation (default: the preset's, cpu 5, long 10, paper 5)."),
]
FinalEpisodes = Annotated[
    int,
    typer.Option(
        min=0, help="Episodes of each final model's evaluation, saved before a run counts as finished."
    ),
]
Device = Annotated[str | None, typer.Option(help="cpu or cuda:N (default: cuda:0 if there is one).")]
Robustness = Annotated[
    str | None,
    typer.Option(
        "--scenario",
        help="Also fly each final model in these named dynamics-shift scenarios (comma-separated, "
        "or standard: every named one), saved beside its nominal evaluation in evaluations.json, "
        "before the run counts as finished.",
    ),
]


def _duration(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s" if minutes else f"{secs}s"


class Progress:
    """Progress of a long command: a bar on a terminal; elsewhere (a log file under nohup or a
    batch scheduler) one line on stderr every ``every`` units, with the rate and the time left;
    nothing at all when ``quiet``."""

    def __init__(self, total: int, desc: str, unit: str, *, every: int = 0, quiet: bool = False) -> None:
        from tqdm import tqdm  # noqa: PLC0415  (loaded when a command runs: --help stays fast)

        self.total, self.desc, self.unit, self.quiet = total, desc, unit, quiet
        self.lines = not quiet and not sys.stderr.isatty()
        self.every = every or max(1, total // 10)
        self.bar = tqdm(total=total, desc=desc, unit=unit, disable=True if quiet or self.lines else None)
        self.done = 0
        self._next = self.every
        self._start = time.perf_counter()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.close()

    def update_to(self, done: int, note: str = "") -> None:
        """``done`` of ``total`` units so far; ``note`` goes on the log line (e.g. the last score)."""
        self.bar.update(done - self.done)
        self.done = done
        if note and not self.lines:
            self.bar.set_postfix_str(note, refresh=False)
        if self.lines and (done >= self._next or done >= self.total):
            while self._next <= done:
                self._next += self.every
            elapsed = time.perf_counter() - self._start
            rate = done / elapsed if elapsed > 0 else 0.0
            left = (self.total - done) / rate if rate > 0 else 0.0
            typer.echo(
                f"{self.desc}: {done}/{self.total} {self.unit} ({done / max(self.total, 1):.0%}), "
                f"{rate:.1f} {self.unit}/s, {_duration(left)} left" + (f", {note}" if note else ""),
                err=True,
            )

    def advance(self, n: int = 1) -> None:
        self.update_to(self.done + n)


Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar or progress lines.")]
