"""A run folder: its config (``config.json``), checkpoints with every random state, its metrics.

A run lives in ``runs/<task>/<algo>/<seed>-<time>/`` (or under ``--out``):
``config.json`` (the resolved run config), ``model.d3`` (the last checkpoint's model, loadable
with ``d3rlpy.load_learnable``), ``state.json`` (the step it was taken at), ``metrics.csv``
and ``checkpoint/`` (what an exact resume needs: the random states and running sums).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import pickle
import random
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos.presets import check_algo, get_preset
from droneoffline.data import resolve
from droneoffline.data.ids import DatasetId
from droneoffline.data.reference import ReferenceScores
from droneoffline.data.storage import metadata, recorded_teacher
from droneoffline.errors import DroneOfflineError
from droneoffline.files import existing_dir, write_text, write_with
from droneoffline.teachers import make_teacher

#: Where ADV-CQL's aggregated episodes come from (RunConfig.aggregate_from).
AGGREGATE_FROM: tuple[str, ...] = ("teacher", "dataset")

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


@dataclasses.dataclass
class RunConfig:
    """Everything that defines a run; saved as ``config.json`` beside the model."""

    task: str
    algo: str
    dataset: str
    preset: str = "cpu"
    steps: int = 0
    seed: int = 0
    teacher: str = ""
    advice_weight: float = 0.1
    #: where CQL's and ADV-CQL's learned entropy temperature starts (d3rlpy's default 1.0)
    initial_temperature: float = 1.0
    #: Adam's learning rate for that temperature (both presets: 1e-4, d3rlpy's default)
    temp_learning_rate: float = 1e-4
    #: CQL's and ADV-CQL's sampled actions per state in the conservative log-sum-exp
    #: (None: the preset's, which is what a config.json older than this field was made with)
    action_samples: int | None = None
    aggregate_every: int = 0
    aggregate_episodes: int = 0
    #: ADV-CQL's aggregated episodes: "teacher" (its own sampling, the paper's) or "dataset"
    #: (the teacher with the dataset's recorded action noise, as `datasets aggregate` does)
    aggregate_from: str = "teacher"
    eval_every: int = 0
    eval_episodes: int = 0
    device: str = "cpu"
    ref_min_score: float = 0.0
    ref_max_score: float = 1.0
    #: a run whose last model starts this one (fine-tuning, the transfer study)
    init_from: str = ""

    def __post_init__(self) -> None:
        if self.action_samples is None:
            self.action_samples = get_preset(self.preset).n_action_samples

    @classmethod
    def resolve(
        cls,
        algo: str,
        dataset: str,
        *,
        preset: str = "cpu",
        steps: int | None = None,
        seed: int = 0,
        teacher: str | None = None,
        advice_weight: float | None = None,
        initial_temperature: float | None = None,
        temp_learning_rate: float | None = None,
        action_samples: int | None = None,
        aggregate_every: int | None = None,
        aggregate_episodes: int | None = None,
        aggregate_from: str | None = None,
        eval_every: int | None = None,
        eval_episodes: int | None = None,
        device: str = "cpu",
        init_from: str = "",
    ) -> RunConfig:
        """Fill every default from the preset and the dataset; check every name."""
        check_algo(algo)
        p = get_preset(preset)
        aggregate_from = aggregate_from if aggregate_from is not None else "teacher"
        if aggregate_from not in AGGREGATE_FROM:
            raise TrainingError(
                f"unknown aggregation source {aggregate_from!r}; valid: {', '.join(AGGREGATE_FROM)}"
            )
        if action_samples is not None and action_samples < 1:
            raise TrainingError(f"action samples must be at least 1, got {action_samples}")
        did = resolve(dataset)
        if algo == "exp-cql" and did.kind != "expert":
            # EXP-CQL is CQL on the task's expert data, whatever data the others get: the
            # suite's expert-v0 (there is one expert recipe per task; medium has a v1 too)
            did = resolve(DatasetId(did.task, "expert", 0).alias)
        meta = metadata(did)
        if meta.get("ref_min_score") is None or meta.get("ref_max_score") is None:
            raise TrainingError(f"dataset {did.alias} has no reference scores (ref_min_score, ref_max_score)")
        recorded = recorded_teacher(meta)
        teacher_spec = teacher if teacher is not None else (recorded if algo == "adv-cql" else "")
        if algo == "adv-cql":
            if not teacher_spec:
                raise TrainingError(f"{did.alias} records no teacher; pass --teacher SPEC")
            make_teacher(teacher_spec)
        return cls(
            task=did.task,
            algo=algo,
            dataset=did.alias,
            preset=preset,
            steps=steps if steps is not None else p.steps_for(did.task),
            seed=seed,
            teacher=teacher_spec,
            advice_weight=advice_weight if advice_weight is not None else 0.1,
            initial_temperature=initial_temperature if initial_temperature is not None else 1.0,
            temp_learning_rate=temp_learning_rate if temp_learning_rate is not None else p.temp_lr,
            action_samples=action_samples,  # None: the preset's (__post_init__)
            aggregate_every=aggregate_every if aggregate_every is not None else p.aggregate_every,
            aggregate_episodes=aggregate_episodes if aggregate_episodes is not None else p.aggregate_episodes,
            aggregate_from=aggregate_from,
            eval_every=eval_every if eval_every is not None else p.eval_every,
            eval_episodes=eval_episodes if eval_episodes is not None else p.eval_episodes,
            device=device,
            ref_min_score=float(meta["ref_min_score"]),
            ref_max_score=float(meta["ref_max_score"]),
            init_from=init_from,
        )

    @property
    def reference(self) -> ReferenceScores:
        return ReferenceScores(self.ref_min_score, self.ref_max_score)


def default_run_dir(cfg: RunConfig, root: Path = Path("runs")) -> Path:
    return root / cfg.task / cfg.algo / f"{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def load_config(run_dir: Path) -> RunConfig:
    """A run's config (``config.json``)."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.exists():
        raise TrainingError(f"{run_dir} is not a run directory (no config.json)")
    return RunConfig(**json.loads(cfg_path.read_text()))


def load_model(path: Path, cfg: RunConfig, device: str = "cpu:0") -> Any:
    """A saved model, with the run's teacher attached again (ADV-CQL: it is not pickled)."""
    import d3rlpy  # noqa: PLC0415  (torch: heavy)

    algo = d3rlpy.load_learnable(str(path), device=device)
    if cfg.algo == "adv-cql":
        algo.attach_teacher(make_teacher(cfg.teacher))
    return algo


def load_run(run_dir: Path, device: str = "cpu:0") -> tuple[RunConfig, Any]:
    """A run's config and its model, with the teacher reattached (ADV-CQL)."""
    cfg = load_config(run_dir)
    if not (run_dir / "model.d3").exists():
        raise TrainingError(f"{run_dir} has no model.d3 yet")
    return cfg, load_model(run_dir / "model.d3", cfg, device)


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
        if resume_step is not None and path.exists():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.fields = reader.fieldnames or fields
                rows = [r for r in reader if int(float(r["step"])) <= resume_step]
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
    write_text(run_dir / "config.json", json.dumps(values, indent=2))


class Interrupts:
    """Ctrl-C and SIGTERM held until the loop is between two steps, then KeyboardInterrupt.

    A signal that lands inside an update would leave the networks half-updated; checked
    with :meth:`check` at the top of every step, it stops the run where a checkpoint is
    exact. Outside the main thread (a Ray worker's thread, say) signals are not caught here.
    """

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, _signum: int, _frame: Any) -> None:
        self.requested = True

    def check(self) -> None:
        if self.requested:
            self.requested = False
            raise KeyboardInterrupt

    def __exit__(self, *_exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
