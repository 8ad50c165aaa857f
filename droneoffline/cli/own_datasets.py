"""``droneoffline datasets combine``, ``aggregate``, ``pack``, ``unpack`` and ``publish``: a
user's own datasets, made from others or shared."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from droneoffline.cli._common import DEFAULT_WORKERS, Progress, note_deprecated, resolve_noted, user_errors
from droneoffline.data import datasets_root, resolve, share, suite
from droneoffline.data.ids import parse_output_id
from droneoffline.data.storage import metadata
from droneoffline.errors import DroneOfflineError

WorkersOption = Annotated[int, typer.Option(min=1, help="Worker processes.")]

NEW_ID_HELP = (
    "Id of the new dataset: an alias goes to local/ (hover-mix-v0: local/hover/mix-v0); only "
    "droneoffline/<task>/<kind>-v<N> writes into the suite's namespace."
)
#: the old name of --dataset-id on combine and aggregate, still taken
OldOutOption = Annotated[str | None, typer.Option("--out", hidden=True, help="Deprecated: --dataset-id.")]


def _new_id(dataset_id: str | None, out: str | None) -> str | None:
    """--dataset-id, or the deprecated --out (with a line saying so); both given: refused."""
    if out is not None and dataset_id is not None:
        raise DroneOfflineError("--out is the old name of --dataset-id: give one of them")
    if out is not None:
        typer.echo("note: --out is deprecated here; it is --dataset-id, as in `collect`", err=True)
    return dataset_id if dataset_id is not None else out


def combine(
    dataset_ids: Annotated[list[str], typer.Argument(help="Two or more datasets of one task.")],
    new_id: Annotated[str | None, typer.Option("--dataset-id", help=NEW_ID_HELP)] = None,
    out: OldOutOption = None,
) -> None:
    """A new dataset with the episodes of the given ones, reference scores kept."""
    with user_errors():
        given = _new_id(new_id, out)
        if given is None:
            raise DroneOfflineError("--dataset-id is required: the id of the new dataset")
        note_deprecated(dataset_ids)
        target = parse_output_id(given)
        path = suite.combine([resolve(d) for d in dataset_ids], target)
    typer.echo(f"{target.full}: written to {path}")


def aggregate(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias.")],
    episodes: Annotated[int, typer.Option(min=1, help="Teacher episodes to add.")],
    new_id: Annotated[
        str | None,
        typer.Option(
            "--dataset-id",
            help="Id of the new version (default: the first free local/ one above the source's).",
        ),
    ] = None,
    out: OldOutOption = None,
    workers: WorkersOption = DEFAULT_WORKERS,
) -> None:
    """A new version with more episodes of the teacher the dataset records (DAgger-style growth)."""
    with user_errors("interrupted: no new version was written"):
        out = _new_id(new_id, out)
        did = resolve_noted(dataset_id)
        with Progress(episodes, f"aggregate {did.alias}", "episodes") as bar:
            target, path = share.aggregate(
                did,
                episodes,
                workers=workers,
                out=parse_output_id(out) if out else None,
                on_episodes=bar.advance,
            )
    meta = metadata(target)
    typer.echo(
        f"{target.full}: {meta['total_episodes']} episodes, {meta['total_steps']} steps, written to {path}"
    )


def pack(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias.")],
    out: Annotated[Path | None, typer.Option(help="Archive path (default: ./<alias>.tar.gz).")] = None,
) -> None:
    """One .tar.gz with the dataset's files, a manifest and their checksums."""
    with user_errors():
        path = share.pack(resolve_noted(dataset_id), out)
    typer.echo(f"packed {path} ({path.stat().st_size / 1e6:.1f} MB)")


def unpack(archive: Annotated[Path, typer.Argument(help="A .tar.gz made by `datasets pack`.")]) -> None:
    """Check an archive against its manifest and install the dataset (never overwrites)."""
    with user_errors():
        did = share.unpack(archive)
    typer.echo(f"installed {did.full} under {datasets_root()}")


RemoteOption = Annotated[str, typer.Option(help="Minari remote, hf://ORG (Hugging Face) or gcp://BUCKET.")]


def publish(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias.")], remote: RemoteOption
) -> None:
    """Upload a dataset with Minari's remote support; the token comes from HF_TOKEN or MINARI_TOKEN.

    `datasets get ID --mirror hf://ORG` downloads it again (and checks its content hash).
    """
    with user_errors():
        did = resolve_noted(dataset_id)
        share.publish(did, remote, os.environ.get("HF_TOKEN") or os.environ.get("MINARI_TOKEN"))
    typer.echo(f"published {did.full} to {remote}")
