"""Shared pieces of the task definitions: start jitter and windowed success."""

from __future__ import annotations

import numpy as np

Vec3 = tuple[float, float, float]


def jittered(rng: np.random.Generator, centre: Vec3, half_width: Vec3) -> list[float]:
    """A point drawn uniformly from the box ``centre +- half_width``."""
    return [
        float(c + rng.uniform(-h, h)) if h > 0 else float(c) for c, h in zip(centre, half_width, strict=True)
    ]


class WindowSuccess:
    """Success as "within ``tolerance`` of the target for the last ``window`` steps"."""

    def __init__(self, tolerance: float, window: int) -> None:
        self.tolerance = tolerance
        self.window = window
        self.streak = 0

    def reset(self) -> None:
        self.streak = 0

    def update(self, distance: float) -> bool:
        self.streak = self.streak + 1 if distance < self.tolerance else 0
        return self.streak >= self.window
