"""The SAC teacher: a d3rlpy SAC policy trained online (``droneoffline teach``), loaded from a checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.teachers.base import GaussianTeacher, as_batch


class SACTeacher(GaussianTeacher):
    """A trained SAC policy; its Gaussian head gives the mean (squashed) and std of the actions.

    The std is the policy's pre-squash std, a close approximation of the action std where
    the mean is away from the box's edges.
    """

    def __init__(self, path: str | Path) -> None:
        import contextlib  # noqa: PLC0415
        import io  # noqa: PLC0415

        with contextlib.redirect_stderr(io.StringIO()):  # d3rlpy's old-gym import banner
            import d3rlpy  # noqa: PLC0415
        import torch  # noqa: PLC0415

        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"no SAC checkpoint at {self.path}")
        self._algo: Any = d3rlpy.load_learnable(str(self.path), device="cpu:0")
        if type(self._algo).__name__ != "SAC":
            raise ValueError(f"{self.path} holds a {type(self._algo).__name__} model, not SAC")
        self._torch = torch
        self.spec = f"sac:{self.path}"
        self._obs_dim = int(self._algo.impl.observation_shape[0])

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, _ = as_batch(obs, self._obs_dim)
        torch = self._torch
        with torch.no_grad():
            out = self._algo.impl.policy(torch.as_tensor(x, dtype=torch.float32))
            mean = out.squashed_mu.cpu().numpy().astype(np.float64)
            std = out.logstd.exp().cpu().numpy().astype(np.float64)
        return mean, std
