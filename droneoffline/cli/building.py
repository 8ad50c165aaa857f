"""``datasets build``, ``verify`` and ``freeze``: making the suite from its recipes, and checking
and freezing its content hashes (the maintainers' side of the suite)."""

from __future__ import annotations

import datetime as dt
import re
import shutil
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.cli._common import (
    DEFAULT_WORKERS,
    Progress,
    Quiet,
    note_deprecated,
    user_errors,
)
from droneoffline.data import (
    list_local,
    parse_dataset_id,
    resolve,
    suite,
)
from droneoffline.data.storage import dataset_path, exists, metadata, set_aside
from droneoffline.data.suite import frozen
from droneoffline.data.suite.baselines import load_measured
from droneoffline.data.suite.card import dataset_card
from droneoffline.data.suite.recipes import Recipe, default_recipes_dir, load_recipes
from droneoffline.errors import DroneOfflineError
from droneoffline.files import write_text

RecipesOption = Annotated[
    Path | None, typer.Option(help="Recipes folder (default: the suite's, shipped with the package).")
]
WorkersOption = Annotated[int, typer.Option(min=1, help="Worker processes.")]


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
