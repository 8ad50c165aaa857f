"""``droneoffline algos``: the registered algorithms, their settings and defaults per preset."""

from __future__ import annotations

import dataclasses
import json
from typing import Annotated, Any

import typer

from droneoffline.cli._common import user_errors

app = typer.Typer(help="The algorithms: their settings and defaults per preset.", no_args_is_help=True)


def _describe(name: str) -> dict[str, Any]:
    from droneoffline.algos import registry  # noqa: PLC0415  (the registry's modules)

    algorithm = registry.get(name)
    presets = [p for p in registry.PRESETS if p in algorithm.presets]
    return {
        "algo": algorithm.name,
        "summary": algorithm.summary,
        "config": algorithm.config,
        "trained_by": "droneoffline teach" if algorithm.online else "droneoffline train",
        "data": (
            "its task's environment, online"
            if algorithm.online
            else f"the task's {algorithm.dataset_kind}-v0"
            if algorithm.dataset_kind
            else "the dataset given"
        ),
        "settings": [
            {
                "name": s.name,
                "option": s.option,
                "type": s.kind.__name__,
                "help": s.help,
                **({"choices": list(s.choices)} if s.choices else {}),
                "defaults": {p: algorithm.default(s, p) for p in presets},
            }
            for s in algorithm.settings
        ],
        "presets": {
            p: {k: list(v) if isinstance(v, tuple) else v for k, v in algorithm.presets[p].items()}
            for p in presets
        },
        "runs": {p: dataclasses.asdict(registry.run_preset(p)) for p in presets},
    }


#: The rows of a preset's run in ``algos show``: its length and its evaluation.
RUN_ROWS = (
    ("steps", "updates"),
    ("gate_steps", "updates on flythrugate"),
    ("eval_every", "evaluation every"),
    ("eval_episodes", "episodes an evaluation"),
)


@app.command("list")
def list_algos(
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per algorithm.")] = False,
) -> None:
    """Every registered algorithm, what trains it and the settings it takes."""
    from droneoffline.algos import registry  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    for name in registry.names():
        info = _describe(name)
        if as_json:
            typer.echo(json.dumps(info))
            continue
        options = " ".join(s["option"] for s in info["settings"]) or "-"
        typer.echo(f"{name:<9} {info['summary']}")
        typer.echo(f"{'':<9} trained by `{info['trained_by']}` on {info['data']}; settings: {options}")


@app.command("show")
def show(
    name: Annotated[str, typer.Argument(help="An algorithm, e.g. adv-cql.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of tables.")] = False,
) -> None:
    """One algorithm: its settings with their defaults per preset, the preset's config values and the
    fields that ``--set FIELD=VALUE`` reaches."""
    from droneoffline.algos import registry  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        info = _describe(name)
        algorithm = registry.get(name)
        # `teach` takes no --set: an online algorithm's fields are its settings alone
        settable = [] if algorithm.online else registry.settable_fields(algorithm)
    if as_json:
        typer.echo(json.dumps({**info, "settable": dict(settable)}))
        return
    presets = list(info["presets"])
    typer.echo(
        f"{info['algo']}: {info['summary']}\nconfig {info['config']}; trained by `{info['trained_by']}`"
    )
    if info["settings"]:
        typer.echo(f"\n  {'setting':<22}" + "".join(f"{p:>14}" for p in presets))
    for s in info["settings"]:
        values = "".join(f"{s['defaults'][p]!s:>14}" for p in presets)
        typer.echo(f"  {s['option']:<22}{values}  {s['help']}")
    typer.echo(f"\n  {'preset value':<26}" + "".join(f"{p:>20}" for p in presets))
    keys = sorted({k for p in presets for k in info["presets"][p]})
    for key in keys:
        typer.echo(f"  {key:<26}" + "".join(f"{info['presets'][p].get(key, '-')!s:>20}" for p in presets))
    if not algorithm.online:  # `teach` runs until its teacher is good enough, not for a preset's length
        typer.echo(f"\n  {'run':<26}" + "".join(f"{p:>20}" for p in presets))
        for key, label in RUN_ROWS:
            typer.echo(f"  {label:<26}" + "".join(f"{info['runs'][p][key]:>20,}" for p in presets))
    if settable:
        typer.echo("\n--set FIELD=VALUE takes: " + ", ".join(f"{f} ({t})" for f, t in settable))
    else:
        typer.echo(f"\n`{info['trained_by']}` takes no --set: the settings above are all it changes")
