"""``droneoffline datasets``: list and inspect local datasets."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
import typer

from droneoffline.cli._common import user_errors
from droneoffline.data import datasets_root, list_local, load, normalized_score, resolve
from droneoffline.data.reference import ReferenceScores
from droneoffline.data.storage import episode_returns, metadata

app = typer.Typer(help="Datasets: list and show local Minari datasets.", no_args_is_help=True)


@app.command("list")
def list_datasets() -> None:
    """List the droneoffline datasets under $MINARI_DATASETS_PATH."""
    local = list_local()
    if not local:
        typer.echo(f"no datasets under {datasets_root()}; make one with `droneoffline collect --task hover`")
        return
    typer.echo(f"{'id':<40}{'alias':<30}{'episodes':>9}{'steps':>9}")
    for did in local:
        meta = metadata(did)
        episodes, steps = meta.get("total_episodes", "?"), meta.get("total_steps", "?")
        typer.echo(f"{did.full:<40}{did.alias:<30}{episodes:>9}{steps:>9}")


@app.command("show")
def show(
    dataset_id: Annotated[str, typer.Argument(help="Dataset id or alias, e.g. hover-expert-v0.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Episodes, steps, returns, normalised score and metadata of one dataset."""
    with user_errors():
        did = resolve(dataset_id)
        dataset = load(did)
        meta = metadata(did)
    returns = episode_returns(dataset)
    refs = ReferenceScores(float(meta["ref_min_score"]), float(meta["ref_max_score"]))
    summary = {
        "id": did.full,
        "alias": did.alias,
        "env_id": dataset.spec.env_spec.id if dataset.spec.env_spec else None,
        "episodes": int(dataset.total_episodes),
        "steps": int(dataset.total_steps),
        "mean_return": float(returns.mean()),
        "std_return": float(returns.std()),
        "min_return": float(returns.min()),
        "max_return": float(returns.max()),
        "normalized_score": float(np.mean(normalized_score(returns, refs))),
        "ref_min_score": refs.ref_min_score,
        "ref_max_score": refs.ref_max_score,
        "teacher": meta.get("algorithm_name"),
        "description": meta.get("description"),
    }
    if as_json:
        typer.echo(json.dumps(summary))
        return
    for key, value in summary.items():
        typer.echo(f"{key:<18}{value:.2f}" if isinstance(value, float) else f"{key:<18}{value}")
