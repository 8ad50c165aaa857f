"""The random teacher: uniform motor commands."""

from __future__ import annotations

import math

import numpy as np

from droneoffline.teachers.base import as_batch


class RandomTeacher:
    """Uniform actions in [-1, 1]^4; ``distribution`` gives the uniform's mean and std."""

    spec = "random"

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, _ = as_batch(obs)
        mean = np.zeros((x.shape[0], 4))
        return mean, np.full_like(mean, 1.0 / math.sqrt(3.0))

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        x, single = as_batch(obs)
        rng = rng if rng is not None else np.random.default_rng()
        action = rng.uniform(-1.0, 1.0, size=(x.shape[0], 4)).astype(np.float32)
        return action[0] if single else action
