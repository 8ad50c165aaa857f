"""Evaluate a trained run: seeded episodes of its deterministic policy on its task."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline import envs
from droneoffline.data.reference import ReferenceScores, normalized_score
from droneoffline.envs.rollout import run_episodes, summarise
from droneoffline.runs import RunConfig, TrainingError, load_run

#: Seeds of evaluation episodes, far from those of every dataset.
EVAL_SEED = 5_000_000

#: Where ``evaluate`` keeps a run's evaluations, beside its model.
EVALUATIONS = "evaluations.json"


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


def saved_evaluations(run_dir: Path) -> list[dict[str, Any]]:
    """The evaluations ``evaluate`` saved in a run directory (none: an empty list)."""
    path = run_dir / EVALUATIONS
    if not path.exists():
        return []
    try:
        entries = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    return entries if isinstance(entries, list) else []


def _model_step(run_dir: Path) -> int | None:
    state = run_dir / "state.json"
    return int(json.loads(state.read_text())["step"]) if state.exists() else None


def save_evaluation(run_dir: Path, result: dict[str, Any]) -> Path:
    """Add ``result`` to the run's evaluations.json, replacing only an evaluation of the same
    model step, episodes and seed (the same evaluation again); the write is atomic."""
    key = ("step", "episodes", "seed")
    kept = [e for e in saved_evaluations(run_dir) if any(e.get(k) != result.get(k) for k in key)]
    path = run_dir / EVALUATIONS
    tmp = path.with_suffix(".json.part")
    tmp.write_text(json.dumps([*kept, result], indent=1))
    os.replace(tmp, path)
    return path


def evaluate_run(run_dir: Path, episodes: int = 10, seed: int = EVAL_SEED) -> dict[str, Any]:
    """Mean and std of return, normalised score, success and crash rates of a run's model."""
    cfg, algo = load_run(run_dir)
    result = evaluate_policy(algo, cfg, episodes, seed=seed)
    return {
        "run": str(run_dir),
        "task": cfg.task,
        "algo": cfg.algo,
        "dataset": cfg.dataset,
        "step": _model_step(run_dir),
        "episodes": episodes,
        "seed": seed,
        **result,
    }


def probe_critic(
    run_dir: Path, teacher: str | None = None, samples: int = 2048, seed: int = 0
) -> dict[str, float | str | int]:
    """What a run's critic thinks of four actions on states drawn from its dataset.

    Mean Q at the data's actions, the teacher's mean actions, the policy's and uniform
    random ones; the fraction of states where the teacher's action scores above the
    policy's; and the mean absolute gap between the two actions. A critic that cannot tell
    the teacher's action from the noisy data's gives the actor nothing to improve on.

    Also the bound ridge: Q at the teacher's action with one motor (drawn per state) set
    to a bound (sign drawn too), minus Q with that motor at 0.9 of the way there, and the
    share of the data's action coordinates that lie on a bound. Clipped action noise puts
    many actions exactly on +-1; CQL raises Q where data is dense, so its critic can learn
    a ridge on the bounds that the actor then climbs.
    """
    from droneoffline.data import load, resolve  # noqa: PLC0415
    from droneoffline.data.convert import to_arrays  # noqa: PLC0415
    from droneoffline.data.storage import metadata, recorded_teacher  # noqa: PLC0415
    from droneoffline.teachers import make_teacher  # noqa: PLC0415

    cfg, algo = load_run(run_dir)
    if cfg.algo == "bc":
        raise TrainingError(f"{run_dir} is a BC run: it has no critic to probe")
    spec = teacher or cfg.teacher or recorded_teacher(metadata(resolve(cfg.dataset)))
    if not spec:
        raise TrainingError(f"{cfg.dataset} records no teacher; pass --teacher SPEC")
    pi_b = make_teacher(spec)
    arrays = to_arrays(load(cfg.dataset))
    observations, actions = arrays["observations"], arrays["actions"]
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(observations), size=min(samples, len(observations)), replace=False)
    obs = observations[idx]
    candidates = {
        "data": actions[idx],
        "teacher": pi_b.act(obs, deterministic=True).astype(np.float32),
        "policy": np.asarray(algo.predict(obs), dtype=np.float32),
        "uniform": rng.uniform(-1.0, 1.0, size=actions[idx].shape).astype(np.float32),
    }
    rows = np.arange(len(idx))
    motor = rng.integers(0, actions.shape[1], size=len(idx))
    sign = rng.choice([-1.0, 1.0], size=len(idx))
    for name, level in (("bound", 1.0), ("near_bound", 0.9)):
        action = candidates["teacher"].copy()
        action[rows, motor] = sign * level
        candidates[name] = action
    q = {name: np.asarray(algo.predict_value(obs, a), dtype=np.float64) for name, a in candidates.items()}
    return {
        "run": str(run_dir),
        "algo": cfg.algo,
        "dataset": cfg.dataset,
        "teacher": spec,
        "states": len(idx),
        **{f"q_{name}": float(values.mean()) for name, values in q.items()},
        "teacher_over_policy": float(np.mean(q["teacher"] > q["policy"])),
        "policy_teacher_gap": float(np.mean(np.abs(candidates["policy"] - candidates["teacher"]))),
        "bound_ridge": float((q["bound"] - q["near_bound"]).mean()),
        "data_on_bound": float(np.mean(np.abs(actions) >= 1.0)),
    }
