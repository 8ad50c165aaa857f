"""``droneoffline datasets``: the benchmark suite and local datasets: build, verify, inspect, share."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.cli import building, getting, own_datasets
from droneoffline.cli._common import (
    Progress,
    Quiet,
    resolve_noted,
    user_errors,
)
from droneoffline.cli.building import RecipesOption
from droneoffline.data import (
    datasets_root,
    list_local,
    parse_dataset_id,
    suite,
    unlisted_local,
)
from droneoffline.data.share import mirrors
from droneoffline.data.storage import metadata
from droneoffline.data.suite.card import dataset_card
from droneoffline.data.suite.recipes import default_recipes_dir
from droneoffline.errors import MAX_SEED, DroneOfflineError, read_json, refuse_existing, refuse_non_folder
from droneoffline.files import write_text

app = typer.Typer(
    help="Datasets: get the benchmark suite (download or build), list, show, verify, combine, "
    "aggregate, pack, release.",
    no_args_is_help=True,
)
app.command("get")(getting.get)
app.command("release")(getting.release)
app.command("clean")(getting.clean)
app.command("delete")(getting.delete)


@app.command("list")
def list_datasets(
    available: Annotated[
        bool,
        typer.Option(
            "--available",
            help="Every dataset of the suite, with its state here (verified, different, missing).",
        ),
    ] = False,
    recipes: RecipesOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object a dataset.")] = False,
) -> None:
    """List the droneoffline datasets under $MINARI_DATASETS_PATH (the suite's and local/ ones)."""
    if available:
        with user_errors():
            states = mirrors.available(recipes or default_recipes_dir())
        if as_json:
            for did, state in states:
                typer.echo(json.dumps({"id": did.full, "alias": did.alias, "state": state}))
            return
        wide = max([len("alias"), *(len(did.alias) for did, _ in states)]) + 2
        typer.echo(f"{'alias':<{wide}}{'state':<26}get it with")
        for did, state in states:
            hint = f"droneoffline datasets get {did.alias}" if state == "missing" else ""
            typer.echo(f"{did.alias:<{wide}}{state:<26}{hint}".rstrip())
        counts = {s: sum(1 for _, x in states if x == s) for s in sorted({x for _, x in states})}
        typer.echo(", ".join(f"{n} {s}" for s, n in counts.items()) + f" of {len(states)} in the suite")
        return
    with user_errors():
        local = list_local()
        unlisted = unlisted_local(local)
    for folder in unlisted:
        typer.echo(f"skipped {folder}: {_why_unlisted(folder)}", err=True)
    if as_json:
        for did in local:
            meta = metadata(did)
            row = {"id": did.full, "alias": did.alias, "suite": did.is_suite}
            row |= {"episodes": meta.get("total_episodes"), "steps": meta.get("total_steps")}
            typer.echo(json.dumps(row))
        return
    if not local:
        typer.echo(
            f"no datasets under {datasets_root()}; `droneoffline datasets list --available` lists the suite, "
            "`droneoffline datasets get ID` gets one"
        )
        return
    # columns as wide as their longest entry, so a long id never runs into its alias
    ids, aliases = (
        max(len(h), *(len(x) for x in col)) + 2
        for h, col in (("id", [d.full for d in local]), ("alias", [d.alias for d in local]))
    )
    typer.echo(f"{'id':<{ids}}{'alias':<{aliases}}{'episodes':>9}{'steps':>9}")
    for did in local:
        meta = metadata(did)
        episodes, steps = meta.get("total_episodes", "?"), meta.get("total_steps", "?")
        typer.echo(f"{did.full:<{ids}}{did.alias:<{aliases}}{episodes:>9}{steps:>9}")


def _why_unlisted(folder: Path) -> str:
    full = folder.relative_to(datasets_root()).as_posix()
    try:
        parse_dataset_id(full)
    except DroneOfflineError:
        return "its path is no droneoffline dataset id (task, kind, version); remove the folder yourself"
    return f"its data/metadata.json is unreadable; `droneoffline datasets delete {full}` removes it"


@app.command("show")
def show(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias, e.g. hover-expert-v0.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Episodes, steps, returns, success rate, normalised score and teacher of one dataset."""
    with user_errors():
        summary = suite.summary(resolve_noted(dataset_id))
    if as_json:
        typer.echo(json.dumps(summary))
        return
    for key, value in summary.items():
        typer.echo(f"{key:<18}{value:.2f}" if isinstance(value, float) else f"{key:<18}{value}")


app.command("build")(building.build)
app.command("verify")(building.verify)
app.command("freeze")(building.freeze)


@app.command("card")
def card(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias.")],
    out: Annotated[Path | None, typer.Option(help="Write the card here instead of printing it.")] = None,
) -> None:
    """A markdown card generated from the dataset: episodes, steps, returns, reference scores."""
    with user_errors():
        did = resolve_noted(dataset_id)
        if out is not None:
            refuse_existing(out)
        text = dataset_card(did)
        if out is not None:
            write_text(out, text)
            typer.echo(f"wrote {out}")
            return
    typer.echo(text)


app.command("combine")(own_datasets.combine)
app.command("aggregate")(own_datasets.aggregate)
app.command("pack")(own_datasets.pack)
app.command("unpack")(own_datasets.unpack)
app.command("publish")(own_datasets.publish)


@app.command("gap")
def gap(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias, e.g. hover-medium-v1.")],
    states: Annotated[int, typer.Option(min=2, help="Dataset states to branch from.")] = 100,
    draws: Annotated[int, typer.Option(min=1, help="Noise draws of the behaviour after each action.")] = 8,
    seed: Annotated[int, typer.Option(min=0, max=MAX_SEED, help="Seed of the state and draw choice.")] = 0,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    out: Annotated[
        Path | None,
        typer.Option(help="Also save the report as JSON here (a new file), e.g. benchmarks/gap/ID.json."),
    ] = None,
    quiet: Quiet = False,
) -> None:
    """The true value of one step's action: replay episodes, branch, follow the behaviour.

    Candidates: the data's teacher's mean action (uniform random data: the task's PID expert's),
    the data's own action and a uniform one.
    """
    from droneoffline.data.suite.gap import GAMMA, action_gap  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        did = resolve_noted(dataset_id)
        if out is not None:
            refuse_existing(out)
            refuse_non_folder(out.parent)
        with Progress(states, f"gap {did.alias}", "states", quiet=quiet) as bar:
            report = action_gap(did, states, draws, seed, on_state=bar.advance)
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            write_text(out, json.dumps({**report.as_dict(), "seed": seed}, indent=1) + "\n")
    if as_json:
        typer.echo(json.dumps({**report.as_dict(), "seed": seed}))
        return
    typer.echo(
        f"{report.dataset}: {report.states} states x {report.draws} draws of the behaviour, "
        f"discount {GAMMA}; discounted return from the state after each action"
    )
    for name, value in report.q.items():
        typer.echo(f"  {name:<10}{value:>9.2f}")
    for label, (mean, se) in (
        ("teacher - data", report.gap_teacher_data),
        ("teacher - uniform", report.gap_teacher_uniform),
    ):
        typer.echo(f"  {label:<18}{mean:>+8.2f} +- {se:.2f} (standard error)")
    typer.echo(f"  return noise over the draws (std, mean over states) {report.return_noise:.2f}")


@app.command("from-teach")
def from_teach(
    run: Annotated[Path, typer.Argument(help="A finished `droneoffline teach` run folder.")],
    recipes: RecipesOption = None,
    name: Annotated[
        str | None,
        typer.Option(
            "--name",
            help="What the run ships as (default: its task): teachers sac:NAME and sac:NAME-medium, "
            "buffer replay/NAME-sac.npz. A second run of a task needs its own, such as hover-learned.",
        ),
    ] = None,
) -> None:
    """Ship a SAC run's policies and buffer and write the recipes of its learned-policy datasets.

    Flies every kept policy (20 stochastic episodes each, cached in RUN/checkpoints.json),
    takes the first that scores 30-50 normalised (else the nearest 40) as the medium
    checkpoint, ships it and the final policy as teachers sac:NAME-medium and sac:NAME,
    ships the buffer to <recipes>/replay/NAME-sac.npz, records the medium checkpoint's own
    draws to <recipes>/actions/<medium id>.npz (what a build flies), and writes the recipes of medium,
    medium-replay (to the medium checkpoint, and to where the run held that level),
    full-replay and medium-expert; `datasets build` makes them. A task's first run takes
    <task>-medium-v2, -medium-replay-v0/-v1, -full-replay-v0 and -medium-expert-v2; a run
    with another --name the next free version of each kind. Exporting the same run again
    rewrites its own files; a name shipped from another run is refused.
    """
    from droneoffline.data.suite.learned import export  # noqa: PLC0415  (loaded when the command runs: --help stays fast)
    from droneoffline.data.suite.medium import MEDIUM_TARGET, range_words  # noqa: PLC0415  (the same)
    from droneoffline.runs import RunConfig  # noqa: PLC0415  (loaded when the command runs: --help stays fast)

    with user_errors():
        folder = recipes or default_recipes_dir()

        def progress(row: dict[str, object]) -> None:
            typer.echo(
                f"  step {row['step']:>7}  normalised {row['normalized_score']:6.1f}  "
                f"success {row['success_rate']:.0%}",
                err=True,
            )

        config = run / "config.json"
        if not config.is_file():
            raise DroneOfflineError(f"{run} is not a teach run (no config.json)")
        settings = RunConfig.from_json(read_json(config, "the run's config")).settings
        chosen = export(run, folder, name=name, on_checkpoint=progress, settings=settings)
    medium = chosen["medium"]
    note = "" if medium["in_range"] else f" (none in {range_words()}: nearest {MEDIUM_TARGET:g})"
    typer.echo(
        f"{chosen['task']}: medium checkpoint step {medium['step']}, "
        f"normalised {medium['normalized_score']:.1f}"
        f"{note}; final policy {chosen['final']['normalized_score']:.1f}; recipes in {folder}"
    )
    typer.echo(f"  shipped sac:{chosen['name']} and sac:{chosen['name']}-medium; datasets:")
    for role, alias in chosen["datasets"].items():
        typer.echo(f"    {alias:<32}{role}")
