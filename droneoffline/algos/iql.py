"""Implicit Q-Learning (Kostrikov et al., 2021; d3rlpy's IQL): expectile 0.7, temperature 3.0."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC
from droneoffline.algos.networks import network
from droneoffline.algos.registry import PRESETS, Algorithm, register


def _preset(name: str) -> dict[str, Any]:
    """Both presets are the paper's own settings (its locomotion tasks): 2 x 256 networks, batch
    256, learning rates 3e-4, expectile 0.7, inverse temperature 3.0, advantage weights capped
    at 100, discount 0.99, target update 0.005. ``paper`` differs from ``cpu`` only in the run's
    length (the toolkit's paper preset: 200,000 updates; the paper trains 1,000,000). Not
    taken from the paper: its cosine decay of the actor's learning rate, and its reward scaling
    (by 1000 over the dataset's return range; the rewards here are already in [0, 1])."""
    return dict(
        network("cpu"),  # the paper's networks under both presets
        actor_learning_rate=3e-4,
        critic_learning_rate=3e-4,
        expectile=0.7,
        weight_temp=3.0,
        max_weight=100.0,
    )


IQL = register(
    Algorithm(
        name="iql",
        summary="implicit Q-learning: an expectile value, advantage-weighted policy extraction",
        config="d3rlpy.algos:IQLConfig",
        presets={p: _preset(p) for p in PRESETS},
        encoders=(*ACTOR_CRITIC, "value_encoder_factory"),
    )
)
