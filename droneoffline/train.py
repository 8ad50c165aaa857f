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
from droneoffline.algos.presets import algo_config, get_preset
from droneoffline.data import collect_episodes, load, parse_dataset_id, resolve, to_replay_buffer
from droneoffline.data.storage import metadata, recorded_noise
from droneoffline.evaluate import evaluate_policy
from droneoffline.runs import (
    METRICS_FIELDS,
    RunConfig,
    TrainingError,
    load_model,
)
from droneoffline.teachers import make_teacher

logger = logging.getLogger(__name__)

#: Seeds of the teacher episodes aggregated during training.
AGGREGATE_SEED = 7_000_000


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
        algo = load_model(run_dir / "model.d3", cfg)
    else:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=2))
        d3rlpy.seed(cfg.seed)
        if cfg.init_from:
            source = Path(cfg.init_from) / "model.d3"
            if not source.exists():
                raise TrainingError(f"no model to start from at {source}")
            algo = load_model(source, cfg)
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
