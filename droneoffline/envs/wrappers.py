"""Wrappers applied by the registration."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class TerminationOverTruncation(
    gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray], gym.utils.RecordConstructorArgs
):
    """A crash on the time limit's last step is a termination, not a truncation.

    Gymnasium's ``TimeLimit`` sets ``truncated`` at the limit even when the env terminated
    on that step; offline RL must see such a step as terminal, so never both are true.
    """

    def __init__(self, env: gym.Env[np.ndarray, np.ndarray]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(reward), terminated, truncated and not terminated, info
