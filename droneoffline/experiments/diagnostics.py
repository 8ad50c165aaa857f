"""Diagnostics of trained runs: what a critic thinks of the data's, the teacher's and the policy's actions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from droneoffline.data import load, resolve
from droneoffline.data.convert import to_arrays
from droneoffline.data.storage import metadata, recorded_teacher
from droneoffline.runs import TrainingError, load_run
from droneoffline.teachers import make_teacher


def probe_critic(
    run_dir: Path, teacher: str | None = None, samples: int = 2048, seed: int = 0, device: str = "cpu:0"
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
    cfg, algo = load_run(run_dir, device)
    if cfg.algo == "bc":
        raise TrainingError(f"{run_dir} is a BC run: it has no critic to probe")
    spec = teacher or cfg.settings.get("teacher") or recorded_teacher(metadata(resolve(cfg.dataset)))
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
