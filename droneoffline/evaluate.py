"""Evaluate a trained run: seeded episodes of its deterministic policy on its task."""

from __future__ import annotations

from pathlib import Path

from droneoffline.train import EVAL_SEED, evaluate_policy, load_run


def evaluate_run(run_dir: Path, episodes: int = 10, seed: int = EVAL_SEED) -> dict[str, float | str | int]:
    """Mean and std of return, normalised score, success and crash rates of a run's model."""
    cfg, algo = load_run(run_dir)
    result = evaluate_policy(algo, cfg, episodes, seed=seed)
    return {
        "run": str(run_dir),
        "task": cfg.task,
        "algo": cfg.algo,
        "dataset": cfg.dataset,
        "episodes": episodes,
        **result,
    }
