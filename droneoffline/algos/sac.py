"""Online SAC (d3rlpy's SAC), trained by ``droneoffline teach``: the ``sac:`` teachers and replay data."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC
from droneoffline.algos.networks import network
from droneoffline.algos.registry import Algorithm, register


def _preset(name: str) -> dict[str, Any]:
    """The paper's SAC: a fixed temperature of 0.001 and learning rate 3e-5 on 2 x 1024, batch
    1024; ``cpu`` keeps the temperature and takes 3e-4 on 2 x 256, batch 256."""
    return dict(
        network(name),
        actor_learning_rate=3e-5 if name == "paper" else 3e-4,
        critic_learning_rate=3e-5 if name == "paper" else 3e-4,
        initial_temperature=0.001,
        temp_learning_rate=0.0,
    )


SAC = register(
    Algorithm(
        name="sac",
        summary="soft actor-critic, online (droneoffline teach)",
        config="d3rlpy.algos:SACConfig",
        presets={p: _preset(p) for p in ("cpu", "paper")},
        encoders=ACTOR_CRITIC,
        online=True,
    )
)
