"""TD3+BC (Fujimoto and Gu, 2021; d3rlpy's TD3PlusBC): TD3 with a BC term, alpha 2.5, normalised states."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC
from droneoffline.algos.networks import network
from droneoffline.algos.registry import PRESETS, Algorithm, register


def _preset(name: str) -> dict[str, Any]:
    """Both presets are the paper's own settings: 2 x 256 networks, batch 256, learning rates
    3e-4, alpha 2.5, policy noise 0.2 clipped at 0.5, the actor updated every 2 critic updates,
    discount 0.99, target update 0.005, and observations normalised by the dataset's mean and
    std (the paper's state normalisation). ``paper`` differs from ``cpu`` only in the run's
    length (the toolkit's paper preset: 200,000 updates; the paper trains 1,000,000)."""
    return dict(
        network("cpu"),  # the paper's networks under both presets
        actor_learning_rate=3e-4,
        critic_learning_rate=3e-4,
        alpha=2.5,
        target_smoothing_sigma=0.2,
        target_smoothing_clip=0.5,
        update_actor_interval=2,
    )


TD3_PLUS_BC = register(
    Algorithm(
        name="td3+bc",
        summary="TD3+BC: TD3 whose actor also regresses the data's actions (alpha 2.5)",
        config="d3rlpy.algos:TD3PlusBCConfig",
        presets={p: _preset(p) for p in PRESETS},
        encoders=ACTOR_CRITIC,
        observation_scaler="standard",
    )
)
