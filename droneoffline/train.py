"""Train one offline agent on one dataset, top to bottom: build, fit, evaluate, checkpoint, resume.

A run lives in ``runs/<task>/<algo>/<seed>-<time>/`` (or under ``--out``):
``config.json`` (the resolved run config), ``model.d3`` (the last checkpoint, loadable with
``d3rlpy.load_learnable``), ``state.json`` (the step it was taken at) and ``metrics.csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline import envs
from droneoffline.algos.presets import algo_config, check_algo, get_preset
from droneoffline.data import collect_episodes, load, parse_dataset_id, resolve, to_replay_buffer
from droneoffline.data.ids import DatasetId
from droneoffline.data.reference import ReferenceScores, normalized_score
from droneoffline.data.storage import metadata, recorded_noise, recorded_teacher
from droneoffline.envs.rollout import run_episodes, summarise
from droneoffline.errors import DroneOfflineError
from droneoffline.teachers import make_teacher

logger = logging.getLogger(__name__)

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
#: Seeds of evaluation episodes, far from those of every dataset.
EVAL_SEED = 5_000_000
#: Where ADV-CQL's aggregated episodes come from (RunConfig.aggregate_from).
AGGREGATE_FROM: tuple[str, ...] = ("teacher", "dataset")
#: Seeds of the teacher episodes aggregated during training.
AGGREGATE_SEED = 7_000_000


class TrainingError(DroneOfflineError):
    """Training stopped: a loss or an observation is not finite, or the run cannot resume."""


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


def build_algo(cfg: RunConfig) -> Any:
    """The d3rlpy algorithm of a run, with its teacher attached (ADV-CQL)."""
    overrides: dict[str, Any] = {}
    if cfg.algo == "adv-cql":
        overrides = dict(
            advice_weight=cfg.advice_weight,
            aggregate_every=cfg.aggregate_every,
            aggregate_episodes=cfg.aggregate_episodes,
            advice_seed=cfg.seed,
        )
    algo = algo_config(
        cfg.algo,
        get_preset(cfg.preset),
        initial_temperature=cfg.initial_temperature,
        temp_learning_rate=cfg.temp_learning_rate,
        n_action_samples=cfg.action_samples,
        **overrides,
    ).create(device=cfg.device)
    if cfg.algo == "adv-cql":
        algo.attach_teacher(make_teacher(cfg.teacher))
    return algo


def evaluate_policy(algo: Any, cfg: RunConfig, episodes: int, seed: int = EVAL_SEED) -> dict[str, float]:
    """Mean and std of return, normalised score, success and crash rates over seeded episodes."""
    return evaluate_algo(algo, cfg.task, cfg.reference, episodes, seed)


def evaluate_algo(
    algo: Any, task: str, reference: ReferenceScores, episodes: int, seed: int
) -> dict[str, float]:
    """:func:`evaluate_policy` for any d3rlpy algorithm on ``task`` (the SAC teacher's too)."""
    env = envs.make(task, disable_env_checker=True)
    try:
        results = run_episodes(env, lambda obs: algo.predict(obs[None])[0], range(seed, seed + episodes))
    finally:
        env.close()
    s = summarise(results)
    return {
        "mean_return": s.mean_return,
        "std_return": s.std_return,
        "normalized_score": float(normalized_score(s.mean_return, reference)),
        "success_rate": s.success_rate,
        "crash_rate": s.crash_rate,
    }


class _Aggregator:
    """Rolls teacher episodes into the replay buffer (ADV-CQL's step 5), seeded by their index."""

    def __init__(self, cfg: RunConfig, buffer: Any) -> None:
        self.cfg, self.buffer, self.done = cfg, buffer, 0
        self.noise: float | None = None
        self.noise_mode = "clip"
        if cfg.aggregate_from == "dataset":
            self.noise, self.noise_mode = recorded_noise(metadata(resolve(cfg.dataset)))

    def __call__(self, n: int) -> None:
        import d3rlpy  # noqa: PLC0415

        first = AGGREGATE_SEED + 1000 * self.cfg.seed + self.done
        episodes = collect_episodes(
            self.cfg.task,
            self.cfg.teacher,
            n,
            first,
            noise=self.noise,
            noise_mode=self.noise_mode,
            workers=1,
        )
        for ep in episodes:
            self.buffer.append_episode(
                d3rlpy.dataset.components.Episode(
                    observations=ep.observations[:-1],
                    actions=ep.actions,
                    rewards=ep.rewards[:, None].astype(np.float32),
                    terminated=bool(ep.terminations[-1]),
                )
            )
        self.done += n
        logger.info("aggregated %d teacher episodes (%d in all)", n, self.done)


def _load_model(path: Path, cfg: RunConfig) -> Any:
    """A saved model, with the run's teacher attached again (ADV-CQL: it is not pickled)."""
    import d3rlpy  # noqa: PLC0415

    algo = d3rlpy.load_learnable(str(path), device=cfg.device)
    if cfg.algo == "adv-cql":
        algo.attach_teacher(make_teacher(cfg.teacher))
    return algo


def _save_checkpoint(algo: Any, run_dir: Path, step: int, aggregated: int) -> None:
    tmp = run_dir / "model.d3.part"
    algo.save(str(tmp))
    os.replace(tmp, run_dir / "model.d3")
    state = run_dir / "state.json.part"
    state.write_text(json.dumps({"step": step, "aggregated_episodes": aggregated}))
    os.replace(state, run_dir / "state.json")


def _check_spaces(cfg: RunConfig, buffer: Any) -> None:
    env = envs.make(cfg.task, disable_env_checker=True)
    want = (env.observation_space.shape, env.action_space.shape)
    env.close()
    info = buffer.dataset_info
    have = (tuple(info.observation_signature.shape[0]), tuple(info.action_signature.shape[0]))
    if have != want:
        raise TrainingError(
            f"dataset {cfg.dataset} has observations {have[0]} and actions {have[1]}, but "
            f"{envs.env_id(cfg.task)} has observations {want[0]} and actions {want[1]}"
        )


def _prepare(cfg: RunConfig, run_dir: Path, resume: bool) -> tuple[Any, Any, int, _Aggregator | None]:
    """The algorithm, the replay buffer, the step to start at and the aggregator of a run."""
    import d3rlpy  # noqa: PLC0415

    buffer = to_replay_buffer(load(parse_dataset_id(cfg.dataset)))
    _check_spaces(cfg, buffer)
    start_step, aggregated = 0, 0
    if resume:
        state_path = run_dir / "state.json"
        if not state_path.exists() or not (run_dir / "model.d3").exists():
            raise TrainingError(f"no checkpoint to resume in {run_dir}")
        state = json.loads(state_path.read_text())
        start_step, aggregated = int(state["step"]), int(state.get("aggregated_episodes", 0))
        algo = _load_model(run_dir / "model.d3", cfg)
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2))
        d3rlpy.seed(cfg.seed)
        if cfg.init_from:
            source = Path(cfg.init_from) / "model.d3"
            if not source.exists():
                raise TrainingError(f"no model to start from at {source}")
            algo = _load_model(source, cfg)
        else:
            algo = build_algo(cfg)
            algo.build_with_dataset(buffer)
    aggregator = None
    if cfg.algo == "adv-cql":
        aggregator = _Aggregator(cfg, buffer)
        if aggregated:  # put back the teacher episodes the run had added: they are seeded
            aggregator(aggregated)
        algo.attach_aggregator(aggregator)
        algo.updates = start_step
    return algo, buffer, start_step, aggregator


def train(
    cfg: RunConfig,
    run_dir: Path,
    resume: bool = False,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> dict[str, float]:
    """Fit ``cfg.algo`` for ``cfg.steps`` updates, evaluating every ``eval_every`` and checkpointing.

    Ctrl-C (KeyboardInterrupt) saves a checkpoint at the last completed step before it
    propagates; ``resume=True`` continues a run from its checkpoint to the same final step.
    """
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)  # small MLPs run several times slower with two threads contending
    algo, buffer, step, aggregator = _prepare(cfg, run_dir, resume)

    def checkpoint() -> None:
        _save_checkpoint(algo, run_dir, step, aggregator.done if aggregator else 0)

    rng = np.random.default_rng([cfg.seed, step])
    metrics_path = run_dir / "metrics.csv"
    new_file = not metrics_path.exists()
    last: dict[str, float] = {}
    # losses in metrics.csv are means over the updates since the previous row, not one update's
    sums: dict[str, float] = {}
    counted = 0
    started = time.perf_counter()
    fields: Sequence[str] = METRICS_FIELDS
    if not new_file:  # a resumed run keeps the columns its file started with
        with metrics_path.open(newline="") as f:
            fields = next(csv.reader(f), []) or METRICS_FIELDS
    with metrics_path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new_file:
            writer.writeheader()
        try:
            while step < cfg.steps:
                # d3rlpy samples batches with numpy's global RNG; seed it from the run's own
                np.random.seed(int(rng.integers(2**31)))  # noqa: NPY002
                losses = algo.update(buffer.sample_transition_batch(algo.config.batch_size))
                bad = [k for k, v in losses.items() if not math.isfinite(v)]
                if bad:
                    raise TrainingError(
                        f"{bad[0]} is {losses[bad[0]]} at step {step + 1}; "
                        f"the last checkpoint in {run_dir} is from before it"
                    )
                step += 1
                last.update(losses)
                for key, value in losses.items():
                    sums[key] = sums.get(key, 0.0) + value
                counted += 1
                if cfg.eval_every and (step % cfg.eval_every == 0 or step == cfg.steps):
                    last.update(evaluate_policy(algo, cfg, cfg.eval_episodes))
                    means = {key: total / counted for key, total in sums.items()}
                    sums, counted = {}, 0
                    writer.writerow(
                        {
                            **last,
                            **means,
                            "step": step,
                            "seconds": round(time.perf_counter() - started, 2),
                            "eval_return": last["mean_return"],
                            "transitions": buffer.transition_count,
                        }
                    )
                    f.flush()
                    checkpoint()
                if on_step:
                    on_step(step, last)
        except KeyboardInterrupt:
            checkpoint()
            raise
    checkpoint()
    return last


def load_config(run_dir: Path) -> RunConfig:
    """A run's config (``config.json``)."""
    cfg_path = run_dir / "config.json"
    if not cfg_path.exists():
        raise TrainingError(f"{run_dir} is not a run directory (no config.json)")
    return RunConfig(**json.loads(cfg_path.read_text()))


def load_run(run_dir: Path) -> tuple[RunConfig, Any]:
    """A run's config and its model, with the teacher reattached (ADV-CQL)."""
    cfg = load_config(run_dir)
    if not (run_dir / "model.d3").exists():
        raise TrainingError(f"{run_dir} has no model.d3 yet")
    return cfg, _load_model(run_dir / "model.d3", cfg)
