"""``droneoffline datasets``: the benchmark suite and local datasets: build, verify, inspect, share."""

from __future__ import annotations

import datetime as dt
import json
import re
import shutil
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.cli import getting, own_datasets
from droneoffline.cli._common import (
    DEFAULT_WORKERS,
    Progress,
    Quiet,
    note_deprecated,
    resolve_noted,
    user_errors,
)
from droneoffline.data import (
    datasets_root,
    list_local,
    parse_dataset_id,
    resolve,
    suite,
    unlisted_local,
)
from droneoffline.data.share import mirrors
from droneoffline.data.storage import dataset_path, exists, metadata, set_aside
from droneoffline.data.suite import frozen
from droneoffline.data.suite.baselines import load_measured
from droneoffline.data.suite.card import dataset_card
from droneoffline.data.suite.recipes import Recipe, default_recipes_dir, load_recipes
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

RecipesOption = Annotated[
    Path | None, typer.Option(help="Recipes folder (default: the suite's, shipped with the package).")
]
WorkersOption = Annotated[int, typer.Option(min=1, help="Worker processes.")]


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
        typer.echo(f"{'alias':<32}{'state':<26}get it with")
        for did, state in states:
            hint = f"droneoffline datasets get {did.alias}" if state == "missing" else ""
            typer.echo(f"{did.alias:<32}{state:<26}{hint}".rstrip())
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
    typer.echo(f"{'id':<40}{'alias':<36}{'episodes':>9}{'steps':>9}")
    for did in local:
        meta = metadata(did)
        episodes, steps = meta.get("total_episodes", "?"), meta.get("total_steps", "?")
        typer.echo(f"{did.full:<40}{did.alias:<36}{episodes:>9}{steps:>9}")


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


@app.command("build")
def build(
    dataset_ids: Annotated[list[str] | None, typer.Argument(help="Dataset ids or aliases to build.")] = None,
    all_: Annotated[bool, typer.Option("--all", help="Build every recipe.")] = False,
    recipes: RecipesOption = None,
    workers: WorkersOption = DEFAULT_WORKERS,
    record: Annotated[
        bool,
        typer.Option(
            help="Record the content hashes in <recipes>/checksums, replacing those there, write "
            "the cards into <recipes>, and record a recipe's missing actions file by flying its "
            "teacher (the suite's maintainers)."
        ),
    ] = False,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Rebuild the named datasets that exist (each is replaced only once its new build "
            "is complete; a failed build leaves it as it was).",
        ),
    ] = False,
    quiet: Quiet = False,
) -> None:
    """Make datasets from their recipes (sources of combined ones first), write their cards, check hashes.

    A dataset that exists already is skipped (--force rebuilds the named ones). A hash that
    differs from the recorded one is an error (the dataset is kept, for inspection; `datasets
    get` would not install it).
    Cards go beside the datasets (<dataset>/card.md); with --record, into <recipes> too.
    A recipe that names recorded actions (the SAC-policy kinds) flies them; with --record,
    where that file is missing, its teacher flies first and the actions it drew are recorded.
    """
    with user_errors():
        folder = recipes or default_recipes_dir()
        book = load_recipes(folder)
        if all_ == bool(dataset_ids):
            raise DroneOfflineError("name the datasets to build, or --all (not both)")
        targets = sorted(book) if all_ else [parse_dataset_id(d) for d in dataset_ids or []]
        note_deprecated(dataset_ids or [])
        order = suite.build_order(targets, book)
        checksums = suite.read_checksums(folder)
        load_measured(folder)  # the cards' measured figures: a bad file stops the build before it starts
    mismatched = []
    named = set(targets)
    for did in order:
        recipe = book[did]
        try:
            _make(recipe, record=record, workers=workers, quiet=quiet, force=force and did in named)
        except frozen.ReleaseError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(1) from None
        digest = suite.content_hash(did)
        recorded = checksums.get(did.alias)
        if record:
            checksums[did.alias] = digest
            state = "recorded"
        elif recorded is None:
            state = "no recorded hash (--record records it)"
        elif recorded == digest:
            state = "matches checksums"
        else:
            state = f"DIFFERS from checksums ({recorded[:12]}...)"
            mismatched.append(did.alias)
        text = dataset_card(did, recipe, digest)
        write_text(dataset_path(did) / suite.CARD_FILE, text)
        if record:
            write_text(folder / f"{did.alias}.md", text)
        steps = metadata(did).get("total_steps")
        typer.echo(f"{did.alias:<32} {steps:>8} steps  sha256 {digest[:12]}...  {state}")
    if record:
        suite.write_checksums(folder, checksums)
    if mismatched:
        typer.echo(f"error: content differs from the recorded checksums: {', '.join(mismatched)}", err=True)
        raise typer.Exit(1)


def _make(recipe: Recipe, *, record: bool, workers: int | None, quiet: bool, force: bool = False) -> bool:
    """Build one dataset of ``datasets build`` (with ``record``, its missing actions recorded
    first), or say it exists (with ``force``, build it again in its place); True if it built.

    A build of a released id whose content differs from the release's is removed again, and
    :class:`~droneoffline.data.suite.frozen.ReleaseError` raised (with ``force``, the dataset that was
    there is put back)."""
    did = recipe.dataset_id
    if exists(did) and force:
        with set_aside(did):
            return _make(recipe, record=record, workers=workers, quiet=quiet)
    if exists(did):
        typer.echo(f"{did.alias:<32} exists, skipped (--force builds it again)")
        if record and suite.needs_recording(recipe):
            typer.echo(
                f"warning: {did.alias} exists, so its actions were not recorded "
                f"(`datasets delete {did.alias}`, then build it with --record)",
                err=True,
            )
        return False
    total = recipe.episodes or 0
    if record and suite.needs_recording(recipe):
        with (
            user_errors(f"interrupted: the actions of {did.alias} were not recorded"),
            Progress(total, f"record {did.alias}'s actions", "episodes", quiet=quiet) as bar,
        ):
            suite.record_actions(recipe, workers=workers, on_episodes=bar.advance)
    with (
        user_errors(f"interrupted: {did.alias} was not written"),
        Progress(total, f"build {did.alias}", "episodes", quiet=quiet or not total) as bar,
    ):
        suite.build(recipe, workers=workers, on_episodes=bar.advance)
    try:
        frozen.check_released(did, suite.content_hash(did), recipe.path.parent)
    except frozen.ReleaseError as err:
        shutil.rmtree(dataset_path(did), ignore_errors=True)
        raise frozen.ReleaseError(f"{err} (this build was not installed)") from None
    return True


@app.command("verify")
def verify(
    dataset_ids: Annotated[
        list[str] | None, typer.Argument(help="Dataset ids or aliases (default: all built).")
    ] = None,
    recipes: RecipesOption = None,
) -> None:
    """Check local datasets against the content hashes in <recipes>/checksums."""
    with user_errors():
        note_deprecated(dataset_ids or [])
        folder = recipes or default_recipes_dir()
        if recipes is not None and not (recipes / suite.CHECKSUMS_FILE).is_file():
            raise DroneOfflineError(
                f"--recipes {recipes}: no {suite.CHECKSUMS_FILE} file there to verify against"
            )
        checksums = suite.read_checksums(folder)
        targets = (
            [resolve(d) for d in dataset_ids]
            if dataset_ids
            else [d for d in list_local() if d.alias in checksums]
        )
    if not targets:
        typer.echo(
            f"nothing to verify: no local dataset has a checksum in {folder / suite.CHECKSUMS_FILE}", err=True
        )
        raise typer.Exit(1)
    failed = 0
    for did in targets:
        try:
            digest = suite.verify(did, checksums)
            typer.echo(f"{did.alias:<32} OK  {digest[:12]}...")
        except suite.ChecksumError as err:
            typer.echo(f"{did.alias:<32} FAILED  {err}")
            failed += 1
    if failed:
        typer.echo(f"error: {failed} of {len(targets)} datasets failed verification", err=True)
        raise typer.Exit(1)


@app.command("freeze")
def freeze(
    version: Annotated[str, typer.Argument(help="The release, e.g. 1.0.0.")],
    recipes: RecipesOption = None,
) -> None:
    """Maintainers: freeze the suite as release VERSION, <recipes>/releases/VERSION.toml: every
    recipe's id, content hash, episodes, transitions and size on disk.

    Every dataset of the suite must be built here and match its checksum (`datasets build
    --all`). A release that exists is never written again; every id an earlier release froze
    must still be there with its content."""
    with user_errors():
        folder = recipes or default_recipes_dir()
        if not re.fullmatch(r"[0-9]+\.[0-9]+\.[0-9]+", version):
            raise DroneOfflineError(f"release {version!r}: give <major>.<minor>.<patch>, e.g. 1.0.0")
        target = frozen.releases_dir(folder) / f"{version}.toml"
        if target.exists():
            raise DroneOfflineError(
                f"release {version} is frozen already ({target}): a release is never made again"
            )
        book = load_recipes(folder)
        checksums = suite.read_checksums(folder)
        missing = [d.alias for d in sorted(book) if not exists(d)]
        if missing:
            shown = ", ".join(missing[:3]) + ("..." if len(missing) > 3 else "")
            raise DroneOfflineError(
                f"{len(missing)} datasets are not built here ({shown}): `datasets build --all` first"
            )
        entries = []
        for did in sorted(book):
            suite.verify(did, checksums)
            meta = metadata(did)
            size = frozen.dataset_size(dataset_path(did))
            entries.append(frozen.release_entry(book[did], checksums, meta, size))
        earlier = frozen.released_hashes(folder)
        lost = [a for a, (h, _) in earlier.items() if checksums.get(a) != h]
        if lost:
            raise DroneOfflineError(
                f"released ids changed or gone: {', '.join(lost)}; a release only adds ids"
            )
        target.parent.mkdir(parents=True, exist_ok=True)
        write_text(target, frozen.manifest_text(version, entries, dt.date.today()))
    typer.echo(f"release {version}: {len(entries)} datasets frozen in {target}")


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
