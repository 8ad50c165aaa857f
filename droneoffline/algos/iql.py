"""Implicit Q-Learning (Kostrikov et al., 2021; d3rlpy's IQL): expectile 0.7, temperature 3.0."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC
from droneoffline.algos.networks import network
from droneoffline.algos.registry import Algorithm, register


def _preset(name: str) -> dict[str, Any]:
    """The paper's locomotion settings: 2 x 256 networks, batch 256, learning rates 3e-4,
    expectile 0.7, inverse temperature 3.0, advantage weights capped at 100. ``paper`` takes the
    toolkit's paper networks (2 x 1024, batch 1024). The paper's reward scaling (by 1000 over
    the dataset's return range) is not applied: the rewards here are already in [0, 1]."""
    return dict(
        network(name),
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
        presets={p: _preset(p) for p in ("cpu", "paper")},
        encoders=(*ACTOR_CRITIC, "value_encoder_factory"),
    )
)
