"""Roll a policy out for seeded episodes and summarise returns, success and crashes."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

Policy = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class EpisodeResult:
    """One episode: undiscounted return, length, and the last step's success and crash flags."""

    seed: int
    episode_return: float
    length: int
    success: bool
    crashed: bool


def run_episode(env: gym.Env, policy: Policy, seed: int) -> EpisodeResult:
    """One episode of ``policy`` from ``env.reset(seed=seed)`` to termination or truncation."""
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return EpisodeResult(seed, total, steps, bool(info["success"]), bool(info["crashed"]))


def run_episodes(
    env: gym.Env,
    policy: Policy,
    seeds: Iterable[int],
    on_episode: Callable[[EpisodeResult], None] | None = None,
) -> list[EpisodeResult]:
    """``run_episode`` for every seed; ``on_episode`` is called after each (progress bars)."""
    results = []
    for seed in seeds:
        result = run_episode(env, policy, seed)
        results.append(result)
        if on_episode is not None:
            on_episode(result)
    return results


@dataclass(frozen=True)
class Summary:
    """Mean and std of return, success and crash rates over a set of episodes."""

    episodes: int
    mean_return: float
    std_return: float
    success_rate: float
    crash_rate: float
    mean_length: float


def summarise(results: list[EpisodeResult]) -> Summary:
    """Aggregate episode results."""
    returns = np.array([r.episode_return for r in results], dtype=np.float64)
    return Summary(
        episodes=len(results),
        mean_return=float(returns.mean()) if len(results) else float("nan"),
        std_return=float(returns.std()) if len(results) else float("nan"),
        success_rate=float(np.mean([r.success for r in results])) if results else float("nan"),
        crash_rate=float(np.mean([r.crashed for r in results])) if results else float("nan"),
        mean_length=float(np.mean([r.length for r in results])) if results else float("nan"),
    )
