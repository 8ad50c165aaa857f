"""A run folder's files: checkpoints with every random state, ``metrics.csv``, ``config.json``
and ``versions.json`` as written, and ``data.json`` (the content the run trains on)."""

from __future__ import annotations

import csv
import io
import json
import pickle
import platform
import random
import shutil
import sys
from collections.abc import Callable, Sequence
from importlib import metadata as package_metadata
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.data import resolve
from droneoffline.data.storage import metadata
from droneoffline.errors import DroneOfflineError
from droneoffline.files import existing_dir, replace_dir, write_text, write_with

METRICS_FIELDS = (
    "step",
    "seconds",
    "critic_loss",
    "actor_loss",
    "loss",
    "r_int",
    "posterior_loss",
    "eval_return",
    "normalized_score",
    "success_rate",
    "crash_rate",
    "transitions",
    "conservative_loss",
    "alpha",
    "temp",
)


class TrainingError(DroneOfflineError):
    """A run cannot start, go on or load: a bad setting, a missing checkpoint, a non-finite loss."""


# -- random states: everything a resumed run needs to draw what the unbroken run drew --


def capture_random_state(generators: dict[str, np.random.Generator]) -> dict[str, Any]:
    """torch's, numpy's global, Python's and the named generators' states, picklable."""
    import torch  # noqa: PLC0415  (heavy)

    return {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002  (d3rlpy samples batches with it)
        "python": random.getstate(),
        "generators": {name: g.bit_generator.state for name, g in generators.items()},
    }


def restore_random_state(state: dict[str, Any], generators: dict[str, np.random.Generator]) -> None:
    """Put back what :func:`capture_random_state` took, into the same named generators."""
    import torch  # noqa: PLC0415  (heavy)

    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    random.setstate(state["python"])
    for name, g in generators.items():
        g.bit_generator.state = state["generators"][name]


def save_pickle(path: Path, value: Any) -> None:
    write_with(path, lambda tmp: tmp.write_bytes(pickle.dumps(value)))


def load_pickle(path: Path) -> Any:
    return pickle.loads(path.read_bytes())


def write_checkpoint(run_dir: Path, fill: Callable[[Path], None]) -> None:
    """A new ``run_dir/checkpoint/``: ``fill(folder)`` writes a staged folder, which then replaces
    the old checkpoint whole (a run killed mid-write keeps the old one)."""
    staged = run_dir / "checkpoint.part"
    if staged.exists():
        shutil.rmtree(staged)
    staged.mkdir()
    fill(staged)
    replace_dir(staged, run_dir / "checkpoint")


def saved_step(run_dir: Path) -> int:
    """The update of a run's last checkpoint, from its ``state.json`` (0 if there is none)."""
    try:
        return int(json.loads((run_dir / "state.json").read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):  # none, or not a state a run wrote
        return 0


def checkpoint_dir(run_dir: Path) -> Path | None:
    """The run's last complete checkpoint folder, if it has one."""
    return existing_dir(run_dir / "checkpoint")


# -- metrics.csv --


class MetricsLog:
    """``metrics.csv`` of a run: a row per evaluation, flushed as it is written.

    A resumed run keeps the columns its file started with, and drops the rows after the
    checkpoint it resumes from (a run killed between a row and its checkpoint wrote them),
    so that its file reads as the unbroken run's.
    """

    def __init__(self, path: Path, fields: Sequence[str] = METRICS_FIELDS, resume_step: int | None = None):
        self.path = path
        self.fields: Sequence[str] = fields
        rows: list[dict[str, str]] = []
        #: training seconds the rows kept from before a resume had counted (wall time goes on)
        self.seconds_before = 0.0
        if resume_step is not None and path.exists():
            try:
                with path.open(newline="") as f:
                    reader = csv.DictReader(f)
                    self.fields = reader.fieldnames or fields
                    rows = [r for r in reader if int(float(r["step"])) <= resume_step]
                if rows and rows[-1].get("seconds"):
                    self.seconds_before = float(rows[-1]["seconds"])
            except (KeyError, TypeError, ValueError, UnicodeDecodeError, csv.Error) as err:
                raise TrainingError(
                    f"{path} does not read as a run's metrics ({type(err).__name__}: {err}); "
                    "nothing was changed"
                ) from None
            write_text(path, _csv_text(self.fields, rows))
        self._file = path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields, extrasaction="ignore")
        if resume_step is None or (not rows and path.stat().st_size == 0):
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _csv_text(fields: Sequence[str], rows: list[dict[str, str]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore", lineterminator="\r\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def write_config(run_dir: Path, values: dict[str, Any]) -> None:
    """``config.json``, and ``versions.json``: the Python and package versions the run is made with."""
    write_text(run_dir / "config.json", json.dumps(values, indent=2))
    write_text(run_dir / "versions.json", json.dumps(versions(), indent=1))


#: What a run records of the data it trains on (its dataset's id, content hash and size): a
#: run never goes on on data other than those it began with, and ``results``/``report`` leave
#: no run on a suite id in a table unless it trained on the content the suite records.
DATA_FILE = "data.json"


def data_record(dataset: str) -> dict[str, Any]:
    """The id, content hash (``datasets verify``'s) and size of a local dataset, as a run records it."""
    from droneoffline.data.suite import content_hash  # noqa: PLC0415  (h5py: only when a run starts)

    did = resolve(dataset)
    meta = metadata(did)
    return {
        "dataset": did.full,
        "sha256": content_hash(did),
        "episodes": int(meta.get("total_episodes", 0)),
        "steps": int(meta.get("total_steps", 0)),
    }


def recorded_data(run_dir: Path) -> dict[str, Any] | None:
    """What a run's ``data.json`` says (None for a run made before runs recorded their data)."""
    path = run_dir / DATA_FILE
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
        if not isinstance(record, dict) or not isinstance(record.get("sha256"), str):
            raise ValueError("no sha256")
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise TrainingError(f"{path} does not read as a run's data record ({err})") from None
    return record


def check_same_data(run_dir: Path, now: dict[str, Any]) -> None:
    """One line unless the dataset here is the content ``run_dir`` was trained on so far."""
    then = recorded_data(run_dir)
    if then is not None and then["sha256"] != now["sha256"]:
        raise TrainingError(
            f"{run_dir} was trained on {then.get('dataset', now['dataset'])} with content hash "
            f"{then['sha256'][:12]}..., and that dataset here now hashes {now['sha256'][:12]}...: "
            "going on would train one run on two datasets; rebuild the data it began with, or "
            "start a new run (nothing was changed)"
        )


#: The packages whose versions a run records (``versions.json``) and ``report`` prints.
PACKAGES = ("droneoffline", "d3rlpy", "torch", "gymnasium", "minari", "pybullet", "numpy", "scipy", "ray")


def versions() -> dict[str, str]:
    """Python's version, the platform and the versions of :data:`PACKAGES` here."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in PACKAGES:
        try:
            out[name] = package_metadata.version(name)
        except package_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def run_versions(run_dir: Path) -> dict[str, str]:
    """What a run's ``versions.json`` records (empty for a run made before runs recorded them)."""
    path = run_dir / "versions.json"
    try:
        return dict(json.loads(path.read_text())) if path.exists() else {}
    except (OSError, ValueError):
        return {}
