"""Behaviour cloning (d3rlpy's BC, a deterministic policy), as in the paper's appendix; with
aggregation (``--aggregate-every``) it is the paper's BC, which adds teacher episodes too."""

from __future__ import annotations

from droneoffline.algos.aggregation import (
    AGGREGATION_SETTINGS,
    aggregation_preset,
    configure_aggregation,
    teacher_when_aggregating,
)
from droneoffline.algos.networks import network
from droneoffline.algos.registry import PRESETS, Algorithm, register

#: both presets: learning rate 1e-3 (the paper's BC)
BC_PRESETS = {p: {**network(p), "learning_rate": 1e-3, "policy_type": "deterministic"} for p in PRESETS}

BC = register(
    Algorithm(
        name="bc",
        summary="behaviour cloning: regress the data's actions (and aggregate teacher episodes, if asked)",
        config="droneoffline.algos.torch.aggregation:AggregatingBCConfig",
        presets={p: {**BC_PRESETS[p], **aggregation_preset(p, 0)} for p in BC_PRESETS},
        encoders=("encoder_factory",),
        settings=AGGREGATION_SETTINGS,
        configure=configure_aggregation,
        prepare=teacher_when_aggregating,
    )
)

#: 10%-BC (CORL's filtered BC): BC on the best 10% of the dataset's episodes by return, which
#: shows how much of what an offline RL method gains a good filter of the data also gains.
BC_10 = register(
    Algorithm(
        name="bc-10",
        summary="10%-BC: behaviour cloning on the best 10% of the episodes by return (CORL's filtered BC)",
        config="d3rlpy.algos:BCConfig",
        presets=BC_PRESETS,
        encoders=("encoder_factory",),
        best_episodes=0.1,
        min_episodes=10,
    )
)
