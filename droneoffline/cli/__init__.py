"""The ``droneoffline`` command: one Typer app, one sub-app a command group."""

from __future__ import annotations

import logging
import sys

import typer

from droneoffline import __version__
from droneoffline.cli import algos, bench, datasets, envs, teacher
from droneoffline.cli._common import EXIT_USER_ERROR, with_settings
from droneoffline.cli.collect import collect
from droneoffline.cli.experiments import plot, render, report, results
from droneoffline.cli.lineworld import lineworld
from droneoffline.cli.sweeps import keep, sweep, transfer
from droneoffline.cli.train import evaluate, probe, teach, train
from droneoffline.signals import terminate_as_interrupt


def build_app() -> typer.Typer:
    """The ``droneoffline`` app; ``train`` and ``sweep`` take an option for every setting of every
    algorithm registered by then (a test that registers a toy algorithm builds its own)."""
    app = typer.Typer(
        name="droneoffline",
        help="Offline RL for quadcopter control: tasks, teachers, datasets, training, experiments.",
        no_args_is_help=True,
        add_completion=True,
        pretty_exceptions_enable=False,
        rich_markup_mode=None,
    )
    app.callback()(_root)
    app.add_typer(envs.app, name="envs")
    app.add_typer(teacher.app, name="teacher")
    app.command("collect")(collect)
    app.add_typer(datasets.app, name="datasets")
    app.add_typer(algos.app, name="algos")
    app.command("teach")(teach)
    app.command("train")(with_settings(train))
    app.command("evaluate")(evaluate)
    app.command("probe")(probe)
    app.command("lineworld")(lineworld)
    app.command("sweep")(with_settings(sweep))
    app.command("render")(render)
    app.command("plot")(plot)
    app.command("results")(results)
    app.command("report")(report)
    app.command("keep")(keep)
    app.command("transfer")(transfer)
    app.add_typer(bench.app, name="bench")
    return app


def _version(value: bool) -> None:
    if value:
        typer.echo(f"droneoffline {__version__}")
        raise typer.Exit()


def _root(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log at INFO level."),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
    )


def _click_class(name: str) -> type[Exception]:
    """Click's exception ``name`` (Typer carries its own copy of click, so it is found here)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == name)


_CLICK_ERROR = _click_class("ClickException")
_USAGE_ERROR = _click_class("UsageError")


def main() -> None:
    """Entry point of the installed ``droneoffline`` script.

    A usage error (an unknown option, a value out of range, a missing argument) is one
    ``error: ...`` line and exit code 2, as every other bad input is; ``--help`` says the rest.
    """
    try:
        with terminate_as_interrupt():  # SIGTERM stops a command as Ctrl-C does
            code = app(standalone_mode=False)
    except typer.Abort:
        typer.echo("aborted", err=True)
        sys.exit(1)
    except _CLICK_ERROR as err:
        if type(err).__name__ == "NoArgsIsHelpError":  # a command group alone: its help
            err.show()  # type: ignore[attr-defined]
            sys.exit(0)
        message = err.format_message()  # type: ignore[attr-defined]
        if isinstance(err, _USAGE_ERROR):
            ctx = getattr(err, "ctx", None)
            command = ctx.command_path if ctx is not None else "droneoffline"
            typer.echo(f"error: {message} (`{command} --help` lists the options)", err=True)
            sys.exit(EXIT_USER_ERROR)
        typer.echo(f"error: {message}", err=True)
        sys.exit(getattr(err, "exit_code", 1))
    sys.exit(code if isinstance(code, int) else 0)


app = build_app()
