"""Online SAC (d3rlpy's SAC), trained by ``droneoffline teach``: the ``sac:`` teachers and replay data."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC
from droneoffline.algos.networks import network
from droneoffline.algos.registry import Algorithm, Setting, register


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


#: What a teach run may set beside its preset (``teach --initial-temperature`` etc.); declared
#: here so that results, plots and reports keep teach runs that differ in them apart.
SAC_SETTINGS = (
    Setting(
        "initial_temperature",
        float,
        "SAC's entropy temperature at the start (default: the paper's fixed 0.001).",
        field="initial_temperature",
        min=1e-6,
    ),
    Setting(
        "temp_learning_rate",
        float,
        "Adam's learning rate for the temperature; above 0 it is learned (default: 0, fixed).",
        field="temp_learning_rate",
        min=0.0,
    ),
    Setting(
        "updates_per_step",
        int,
        "SAC updates after each environment step (the paper: 2 on takeoff).",
        default=1,
        min=1,
    ),
)


SAC = register(
    Algorithm(
        name="sac",
        summary="soft actor-critic, online (droneoffline teach)",
        config="d3rlpy.algos:SACConfig",
        presets={p: _preset(p) for p in ("cpu", "paper")},
        encoders=ACTOR_CRITIC,
        settings=SAC_SETTINGS,
        online=True,
    )
)
