"""Conservative Q-Learning (d3rlpy's CQL(H)) and EXP-CQL, the same algorithm on expert data."""

from __future__ import annotations

from typing import Any

from droneoffline.algos.aggregation import (
    AGGREGATION_SETTINGS,
    aggregation_preset,
    configure_aggregation,
    teacher_when_aggregating,
)
from droneoffline.algos.networks import network
from droneoffline.algos.registry import PRESETS, Algorithm, Setting, register

#: CQL's learned entropy temperature. From d3rlpy's 1.0: with the SAC teacher's fixed 0.001
#: the CQL policy collapses onto full throttle on hover-medium-v0; from 0.1 CQL beats BC on
#: hover-medium-v1 but learns hover-expert-v0 far more slowly (docs: measurements).
INITIAL_TEMPERATURE = Setting(
    "initial_temperature",
    float,
    "Start of the CQL family's learned entropy temperature.",
    field="initial_temperature",
    min=1e-6,
)
TEMP_LEARNING_RATE = Setting(
    "temp_learning_rate",
    float,
    "Adam's learning rate for that temperature.",
    field="temp_learning_rate",
    min=0.0,
)
ACTION_SAMPLES = Setting(
    "action_samples",
    int,
    "Sampled actions per state in the conservative log-sum-exp.",
    field="n_action_samples",
    min=1,
)
CQL_SETTINGS = (INITIAL_TEMPERATURE, TEMP_LEARNING_RATE, ACTION_SAMPLES)
#: The config fields that get the preset's MLP: actor and critic.
ACTOR_CRITIC = ("actor_encoder_factory", "critic_encoder_factory")


def cql_preset(name: str) -> dict[str, Any]:
    """The CQL family's config under a preset.

    ``paper``: 2 x 1024, batch 1024, actor and critic learning rates 1e-4, 10 sampled
    actions. ``cpu``: 2 x 256, batch 256, critic learning rate 3e-4, 4 sampled actions (the
    log-sum-exp is most of an update's time; with 10 CQL did no better on hover-medium-v1).
    The temperature starts at 1.0 and moves at 1e-4 (d3rlpy's defaults) in both.
    """
    paper = name == "paper"
    return dict(
        network(name),
        actor_learning_rate=1e-4,
        critic_learning_rate=1e-4 if paper else 3e-4,
        n_action_samples=10 if paper else 4,
        initial_temperature=1.0,
        temp_learning_rate=1e-4,
        # d3rlpy's losses in fewer passes (droneoffline.algos.torch.fused_cql); the configs'
        # own default stays d3rlpy's update, for the models saved before this one existed
        update="fused",
    )


CQL = register(
    Algorithm(
        name="cql",
        summary="conservative Q-learning, CQL(H) (and aggregation of teacher episodes, if asked)",
        config="droneoffline.algos.torch.aggregation:AggregatingCQLConfig",
        presets={p: {**cql_preset(p), **aggregation_preset(p, 0)} for p in PRESETS},
        encoders=ACTOR_CRITIC,
        settings=(*CQL_SETTINGS, *AGGREGATION_SETTINGS),
        configure=configure_aggregation,
        prepare=teacher_when_aggregating,
    )
)
EXP_CQL = register(
    Algorithm(
        name="exp-cql",
        summary="CQL on the task's expert data, whatever data the others get (the paper's ablation)",
        config="droneoffline.algos.torch.aggregation:AggregatingCQLConfig",
        presets={p: cql_preset(p) for p in PRESETS},
        encoders=ACTOR_CRITIC,
        settings=CQL_SETTINGS,
        dataset_kind="expert",
    )
)
