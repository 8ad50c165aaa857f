"""Behaviour cloning (d3rlpy's BC, a deterministic policy), as in the paper's appendix."""

from __future__ import annotations

from droneoffline.algos.networks import network
from droneoffline.algos.registry import Algorithm, register

BC = register(
    Algorithm(
        name="bc",
        summary="behaviour cloning: regress the data's actions",
        config="d3rlpy.algos:BCConfig",
        # both presets: learning rate 1e-3 (the paper's BC)
        presets={
            p: {**network(p), "learning_rate": 1e-3, "policy_type": "deterministic"} for p in ("cpu", "paper")
        },
        encoders=("encoder_factory",),
    )
)
