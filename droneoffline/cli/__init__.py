"""The ``droneoffline`` command: one Typer app, one sub-app a command group."""

from __future__ import annotations

import logging

import typer

from droneoffline import __version__
from droneoffline.cli import algos, bench, datasets, envs, teacher
from droneoffline.cli._common import with_settings
from droneoffline.cli.collect import collect
from droneoffline.cli.experiments import plot, render, report, results, sweep, transfer
from droneoffline.cli.lineworld import lineworld
from droneoffline.cli.train import evaluate, probe, teach, train


def build_app() -> typer.Typer:
    """The ``droneoffline`` app; ``train`` and ``sweep`` take an option for every setting of every
    algorithm registered by then (a test that registers a toy algorithm builds its own)."""
    app = typer.Typer(
        name="droneoffline",
        help="Offline RL for quadcopter control: tasks, teachers, datasets, training, experiments.",
        no_args_is_help=True,
        add_completion=False,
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


def main() -> None:
    """Entry point of the installed ``droneoffline`` script."""
    app()


app = build_app()
