"""``droneoffline datasets get``, ``release``, ``clean`` and ``delete``: getting the benchmark."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from tqdm import tqdm

from droneoffline.cli._common import DEFAULT_WORKERS, note_deprecated, user_errors
from droneoffline.data import parse_dataset_id
from droneoffline.data.ids import DatasetId
from droneoffline.data.share import mirrors
from droneoffline.data.share.fetch import Policy
from droneoffline.data.storage import datasets_root
from droneoffline.data.suite.recipes import default_recipes_dir, load_recipes
from droneoffline.errors import DroneOfflineError

RecipesOption = Annotated[
    Path | None, typer.Option(help="Recipes folder (default: the suite's, shipped with the package).")
]


def _select(
    dataset_ids: list[str] | None, all_: bool, task: str | None, kind: str | None, recipes: Path
) -> list[DatasetId]:
    """The datasets named, or the suite's datasets that match --all/--task/--kind."""
    book = load_recipes(recipes)
    if dataset_ids and (all_ or task or kind):
        raise DroneOfflineError("name datasets, or select them with --all, --task or --kind (not both)")
    if dataset_ids:
        return [parse_dataset_id(d) for d in dataset_ids]
    if not (all_ or task or kind):
        raise DroneOfflineError("name the datasets, or select them with --all, --task or --kind")
    chosen = [d for d in sorted(book) if task in (None, d.task) and kind in (None, d.kind)]
    if not book:
        raise DroneOfflineError(f"no recipes in {recipes}: nothing to get")
    if not chosen:
        tasks = sorted({d.task for d in book})
        kinds = sorted({d.kind for d in book})
        raise DroneOfflineError(
            "no dataset of the suite matches "
            + " ".join(f"--{name} {value}" for name, value in (("task", task), ("kind", kind)) if value)
            + "; "
            f"tasks: {', '.join(tasks)}; kinds: {', '.join(kinds)}"
        )
    return chosen


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def get(
    dataset_ids: Annotated[list[str] | None, typer.Argument(help="Dataset ids or aliases.")] = None,
    all_: Annotated[bool, typer.Option("--all", help="Every dataset of the suite.")] = False,
    task: Annotated[str | None, typer.Option(help="The suite's datasets of this task.")] = None,
    kind: Annotated[
        str | None, typer.Option(help="The suite's datasets of this kind, e.g. medium-replay.")
    ] = None,
    mirror: Annotated[
        list[str] | None,
        typer.Option(
            help="A mirror to try, in order (repeatable): https://HOST/PATH, http://..., "
            "file:///FOLDER (made by `datasets release`) or hf://ORG (a Minari remote). "
            "Default: $DRONEOFFLINE_MIRRORS, comma-separated."
        ),
    ] = None,
    build: Annotated[
        bool, typer.Option("--build/--no-build", help="Build from the recipe where no mirror has it.")
    ] = True,
    timeout: Annotated[float, typer.Option(min=0.1, help="Seconds without data that end a try.")] = 30.0,
    tries: Annotated[int, typer.Option(min=1, help="Tries per file and mirror.")] = 5,
    backoff: Annotated[
        float, typer.Option(min=0.0, help="Seconds before the second try; doubled before each next one.")
    ] = 1.0,
    workers: Annotated[int, typer.Option(min=1, help="Worker processes of a build.")] = DEFAULT_WORKERS,
    recipes: RecipesOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object a dataset.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress, only the result lines.")] = False,
) -> None:
    """Get suite datasets: download from the first mirror that has each, else build from the recipe.

    Either way the dataset's content hash is checked against the suite's before it is
    installed: the same dataset from any route, with no network too. Partial downloads wait
    in a cache beside the datasets (`datasets clean` removes it) and the next get resumes them.
    """
    folder = recipes or default_recipes_dir()
    failed: list[str] = []
    with user_errors("interrupted: nothing partial was installed; a partial download is kept to resume"):
        targets = _select(dataset_ids, all_, task, kind, folder)
        note_deprecated(dataset_ids or [])
        chosen = mirrors.parse_mirrors(mirror)
        bars: list[Any] = []

        def on_bytes(alias: str, total: int, have: int) -> Any:
            bar = tqdm(
                total=total,
                initial=have,
                desc=f"get {alias}",
                unit="B",
                unit_scale=True,
                leave=False,
                disable=None if not quiet else True,
            )
            bars.append(bar)
            return bar.update

        def say(line: str) -> None:
            if not quiet:
                typer.echo(line, err=True)

        getter = mirrors.Getter(
            folder,
            chosen,
            Policy(timeout=timeout, tries=tries, backoff=backoff),
            build=build,
            workers=workers,
            on_message=say,
            on_bytes=on_bytes,
        )
        for did in targets:
            try:
                got = getter.get(did)
            except DroneOfflineError as err:
                if len(targets) == 1:
                    raise
                typer.echo(f"error: {err}", err=True)
                failed.append(did.alias)
                continue
            finally:
                for bar in bars:
                    bar.close()
                bars.clear()
            if as_json:
                typer.echo(json.dumps(got.__dict__))
                continue
            route = {
                "here": "already here",
                "built": f"built from its recipe in {got.seconds:.1f} s",
            }.get(got.source, f"downloaded from {got.source}, {_mb(got.bytes)} in {got.seconds:.1f} s")
            typer.echo(f"{got.alias:<32} {route}; content hash {got.content_hash[:12]}... verified")
    if failed:
        typer.echo(
            f"error: {len(failed)} of {len(targets)} were not installed: {', '.join(failed)}", err=True
        )
        raise typer.Exit(1)


def release(
    dataset_ids: Annotated[list[str] | None, typer.Argument(help="Dataset ids or aliases.")] = None,
    out: Annotated[Path, typer.Option(help="A new (or empty) folder for the release.")] = Path("release"),
    all_: Annotated[
        bool, typer.Option("--all", help="Every dataset of the suite (each must be here).")
    ] = False,
    task: Annotated[str | None, typer.Option(help="The suite's datasets of this task.")] = None,
    kind: Annotated[str | None, typer.Option(help="The suite's datasets of this kind.")] = None,
    recipes: RecipesOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object an archive.")] = False,
) -> None:
    """Archives, index.json and cards of verified suite datasets in one flat folder for a static host.

    Upload the folder's files as they are (GitHub Releases, Zenodo, a bucket, a web server);
    `datasets get --mirror URL` reads the index there.
    """
    folder = recipes or default_recipes_dir()
    with user_errors("interrupted: no release was written"):
        targets = _select(dataset_ids, all_, task, kind, folder)

        def report(entry: mirrors.IndexEntry) -> None:
            if as_json:
                typer.echo(json.dumps(entry.__dict__))
            else:
                size = _mb(entry.bytes)
                typer.echo(f"{entry.alias:<32} {entry.file}  {size}  sha256 {entry.sha256[:12]}...")

        entries = mirrors.release(targets, out, folder, on_dataset=report)
    if not as_json:
        total = sum(e.bytes for e in entries)
        typer.echo(f"release: {len(entries)} archives ({_mb(total)}), {mirrors.INDEX} and cards in {out}")


def clean() -> None:
    """Remove the download cache beside the datasets (partial downloads and locks)."""
    with user_errors():
        freed = mirrors.clean()
    typer.echo(f"removed {mirrors.cache_dir()} ({_mb(freed)})" if freed else "the download cache is empty")


def delete(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias.")],
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask for confirmation.")] = False,
) -> None:
    """Remove a local dataset (the suite's can be got again; a local/ one is gone for good)."""
    with user_errors():
        note_deprecated([dataset_id])
        did = parse_dataset_id(dataset_id)
        if not yes:
            if not sys.stdin.isatty():
                raise DroneOfflineError(f"delete {did.alias}: confirm with --yes (no terminal to ask on)")
            typer.confirm(f"delete {did.full} under {datasets_root()}?", abort=True)
        path = mirrors.delete(did)
    typer.echo(f"deleted {did.full} ({path})")
