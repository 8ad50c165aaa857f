"""Presets (paper, cpu) and the one function that builds any algorithm of the toolkit from one."""

from __future__ import annotations

import dataclasses
from typing import Any

import d3rlpy
from d3rlpy.models.encoders import VectorEncoderFactory

from droneoffline.algos.adv_cql import ADVCQLConfig
from droneoffline.errors import DroneOfflineError

ALGOS: tuple[str, ...] = ("bc", "cql", "exp-cql", "adv-cql")
PRESETS: tuple[str, ...] = ("cpu", "paper")


class UnknownAlgoError(DroneOfflineError):
    """An algorithm or preset name that is not one of the toolkit's."""


@dataclasses.dataclass(frozen=True)
class Preset:
    """Network sizes, batch sizes, learning rates, steps and evaluation of a family of runs.

    ``paper`` is the paper's appendix: 2 x 1024 networks, batch 1024, CQL learning rate 1e-4,
    SAC learning rate 3e-5 with a fixed temperature of 0.001, BC batch 1024 and learning
    rate 1e-3, 2e5 steps (5e5 for the gate), 5 evaluation episodes every 1000 steps. The
    fixed temperature is the SAC teacher's; CQL's (and ADV-CQL's) temperature is learned,
    with Adam at ``temp_lr`` (1e-4, d3rlpy's default, in both presets).
    ``cpu`` keeps the method and shrinks the cost for a 2-core machine without a GPU:
    2 x 256 networks, batch 256, 4 sampled actions in CQL's log-sum-exp instead of 10
    (that sum is most of CQL's update time; with 10, ``--action-samples 10``, CQL did no
    better on hover-medium-v1: README, Measured) and fewer steps.
    """

    name: str
    hidden_units: tuple[int, ...]
    batch_size: int
    cql_actor_lr: float
    cql_critic_lr: float
    n_action_samples: int
    temperature: float
    temp_lr: float
    sac_lr: float
    bc_batch_size: int
    bc_lr: float
    steps: int
    gate_steps: int
    eval_every: int
    eval_episodes: int
    aggregate_every: int
    aggregate_episodes: int

    def steps_for(self, task: str) -> int:
        return self.gate_steps if task == "flythrugate" else self.steps


PAPER = Preset(
    name="paper",
    hidden_units=(1024, 1024),
    batch_size=1024,
    cql_actor_lr=1e-4,
    cql_critic_lr=1e-4,
    n_action_samples=10,
    temperature=0.001,
    temp_lr=1e-4,
    sac_lr=3e-5,
    bc_batch_size=1024,
    bc_lr=1e-3,
    steps=200_000,
    gate_steps=500_000,
    eval_every=1000,
    eval_episodes=5,
    aggregate_every=10_000,
    aggregate_episodes=10,
)
CPU = Preset(
    name="cpu",
    hidden_units=(256, 256),
    batch_size=256,
    cql_actor_lr=1e-4,
    cql_critic_lr=3e-4,
    n_action_samples=4,
    temperature=0.001,
    temp_lr=1e-4,
    sac_lr=3e-4,
    bc_batch_size=256,
    bc_lr=1e-3,
    steps=10_000,
    gate_steps=20_000,
    eval_every=1000,
    eval_episodes=5,
    aggregate_every=2000,
    aggregate_episodes=5,
)
_PRESETS = {"cpu": CPU, "paper": PAPER}


def get_preset(name: str) -> Preset:
    if name not in _PRESETS:
        raise UnknownAlgoError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)}")
    return _PRESETS[name]


def check_algo(name: str) -> str:
    if name not in ALGOS:
        raise UnknownAlgoError(f"unknown algo {name!r}; valid: {', '.join(ALGOS)}")
    return name


def algo_config(
    algo: str,
    preset: Preset,
    *,
    initial_temperature: float = 1.0,
    temp_learning_rate: float | None = None,
    n_action_samples: int | None = None,
    **overrides: Any,
) -> d3rlpy.base.LearnableConfig:
    """The d3rlpy config of ``algo`` under ``preset``; ``overrides`` set config fields (ADV-CQL's).

    ``initial_temperature`` is where the CQL family's learned entropy temperature starts and
    ``temp_learning_rate`` (default: the preset's ``temp_lr``) how fast Adam moves it;
    ``n_action_samples`` (default: the preset's) is how many actions per state, from the
    policy and uniform, enter the conservative log-sum-exp.
    """
    check_algo(algo)
    encoder = VectorEncoderFactory(hidden_units=list(preset.hidden_units))
    if algo == "bc":
        return d3rlpy.algos.BCConfig(
            batch_size=preset.bc_batch_size,
            learning_rate=preset.bc_lr,
            encoder_factory=encoder,
            policy_type="deterministic",
        )
    common: dict[str, Any] = dict(
        batch_size=preset.batch_size,
        actor_learning_rate=preset.cql_actor_lr,
        critic_learning_rate=preset.cql_critic_lr,
        actor_encoder_factory=encoder,
        critic_encoder_factory=encoder,
        n_action_samples=preset.n_action_samples if n_action_samples is None else n_action_samples,
        # CQL's own entropy temperature is learned (by default from 1.0, d3rlpy's default):
        # with the SAC teacher's fixed 0.001 the CQL policy collapses onto full throttle on
        # hover-medium-v0 (normalised score 7.2 after 3000 updates, against 23.5 learned).
        # From 0.1 (`train --initial-temperature 0.1`) CQL beats BC on hover-medium-v1 but
        # learns hover-expert-v0 far more slowly; a faster rate (`--temp-learning-rate 1e-3`)
        # settles it near 0.45 on the expert data and 0.01-0.02 on the medium data, too low
        # there (README, Measured).
        initial_temperature=initial_temperature,
        temp_learning_rate=preset.temp_lr if temp_learning_rate is None else temp_learning_rate,
    )
    if algo in ("cql", "exp-cql"):
        return d3rlpy.algos.CQLConfig(**common)
    advice: dict[str, Any] = dict(
        posterior_hidden_units=list(preset.hidden_units),
        aggregate_every=preset.aggregate_every,
        aggregate_episodes=preset.aggregate_episodes,
    )
    return ADVCQLConfig(**common, **{**advice, **overrides})


def sac_config(preset: Preset) -> d3rlpy.algos.SACConfig:
    """Online SAC for the teacher (``droneoffline teach``)."""
    encoder = VectorEncoderFactory(hidden_units=list(preset.hidden_units))
    return d3rlpy.algos.SACConfig(
        batch_size=preset.batch_size,
        actor_learning_rate=preset.sac_lr,
        critic_learning_rate=preset.sac_lr,
        actor_encoder_factory=encoder,
        critic_encoder_factory=encoder,
        initial_temperature=preset.temperature,
        temp_learning_rate=0.0,
    )
