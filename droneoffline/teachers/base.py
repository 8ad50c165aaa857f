"""The Teacher protocol: a batch of observations in, a Gaussian over actions out."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Teacher(Protocol):
    """What collection and ADV-CQL need of a teacher.

    ``distribution`` maps observations ``[B, D]`` to the mean and standard deviation
    ``[B, 4]`` of a diagonal Gaussian over normalised motor commands; ``act`` samples from
    it (or returns the mean) and clips to the action box. ``spec`` is the string that
    rebuilds the teacher with :func:`droneoffline.teachers.make_teacher`.
    """

    spec: str

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...


def as_batch(obs: np.ndarray, obs_dim: int | None = None) -> tuple[np.ndarray, bool]:
    """``obs`` as a float64 ``[B, D]`` array, and whether it was a single observation."""
    arr = np.asarray(obs, dtype=np.float64)
    single = arr.ndim == 1
    if single:
        arr = arr[None, :]
    if arr.ndim != 2 or (obs_dim is not None and arr.shape[1] != obs_dim):
        want = f"[B, {obs_dim}] or [{obs_dim}]" if obs_dim is not None else "[B, D] or [D]"
        raise ValueError(f"observations must have shape {want}, got {list(np.shape(obs))}")
    return arr, single


class GaussianTeacher:
    """Shared ``act`` for teachers whose action distribution is a diagonal Gaussian."""

    spec: str = ""

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        single = np.ndim(obs) == 1
        mean, std = self.distribution(obs)
        if deterministic:
            action = mean
        else:
            rng = rng if rng is not None else np.random.default_rng()
            action = mean + std * rng.standard_normal(mean.shape)
        action = np.clip(action, -1.0, 1.0).astype(np.float32)
        return action[0] if single else action
