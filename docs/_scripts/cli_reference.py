"""The CLI reference and the presets page, from the Typer app itself (``droneoffline.cli.build_app``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import typer
from typer.testing import CliRunner

from droneoffline.cli import build_app

WIDTH = 100


def root_command() -> Any:
    return typer.main.get_command(build_app())


def walk(
    command: Any, path: tuple[str, ...] = (), parent: Any = None
) -> Iterator[tuple[tuple[str, ...], Any, Any]]:
    """Every command and group under ``command``, depth first, with a context for its help.

    Typer 0.29 carries its own copy of click, so commands are duck-typed: a group is a
    command with ``list_commands``.
    """
    ctx = command.context_class(
        command,
        info_name=path[-1] if path else "droneoffline",
        parent=parent,
        terminal_width=WIDTH,
        max_content_width=WIDTH,
    )
    yield path, command, ctx
    if hasattr(command, "list_commands"):
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is not None and not sub.hidden:
                yield from walk(sub, (*path, name), ctx)


def cli_page() -> str:
    lines = [
        "# CLI reference",
        "",
        "Generated at build time from the Typer app (`droneoffline.cli.build_app()`): each "
        "command's own `--help`. Every command exits with code 2 and one line naming the bad "
        "value on bad input.",
        "",
    ]
    for path, command, ctx in walk(root_command()):
        name = " ".join(("droneoffline", *path))
        depth = min(1 + max(len(path), 1), 4)
        lines += [f"{'#' * depth} `{name}`", "", "```text", command.get_help(ctx).rstrip(), "```", ""]
    return "\n".join(lines)


def _run(*args: str) -> str:
    result = CliRunner().invoke(build_app(), list(args), terminal_width=WIDTH)
    if result.exit_code != 0:
        raise RuntimeError(f"droneoffline {' '.join(args)} exited {result.exit_code}: {result.output}")
    return result.output.rstrip()


def presets_page() -> str:
    from droneoffline.algos import registry  # noqa: PLC0415  (the registry's modules)

    lines = [
        "# Presets and settings",
        "",
        "Generated at build time from the algorithm registry (`droneoffline.algos.registry`), "
        "with the output of `droneoffline algos list` and `droneoffline algos show NAME`. "
        "`cpu` is the default (the reference table's first regime); `long` trains the same "
        "networks to where the budget study finds the learners level off "
        "([the budget note](../notes/budget.md)); `paper` is the paper's appendix.",
        "",
        "| preset | networks and batch | updates | on flythrugate | evaluation |",
        "|---|---|---:|---:|---|",
        *(
            f"| `{name}` | {registry.preset_summary(name)} | {run.steps:,} | {run.gate_steps:,} | "
            f"{run.eval_episodes} episodes every {run.eval_every:,} updates |"
            for name in registry.PRESETS
            for run in [registry.run_preset(name)]
        ),
        "",
        "## droneoffline algos list",
        "",
        "```text",
        _run("algos", "list"),
        "```",
        "",
    ]
    for name in registry.names():
        lines += [
            f"## {name}",
            "",
            "```text",
            f"$ droneoffline algos show {name}",
            _run("algos", "show", name),
            "```",
            "",
        ]
    return "\n".join(lines)
