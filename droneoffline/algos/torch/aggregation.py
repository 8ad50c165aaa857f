"""Aggregating teacher episodes into the replay buffer while training (the paper's Algorithm 1).

ADV-CQL aggregates; so can BC (the paper's BC does: 5 teacher episodes every 10,000 steps)
and CQL (which is then ADV-CQL at advice weight 0), so that a table can tell what the advice
adds apart from what the teacher's extra episodes add. :class:`Aggregating` is the part they
share; :class:`AggregatingBC` and :class:`AggregatingCQL` are d3rlpy's BC and CQL with it.
With ``aggregate_every = 0`` (their default) they are d3rlpy's BC and CQL, update for update.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
from d3rlpy.algos.qlearning.bc import BC, BCConfig
from d3rlpy.algos.qlearning.cql import CQL, CQLConfig
from d3rlpy.base import DeviceArg, register_learnable
from d3rlpy.dataset import Episode, ReplayBufferBase, TransitionMiniBatch
from d3rlpy.types import Shape

from droneoffline.algos.torch.fused_cql import FusedCQLImpl, check_update, compiles, impl_arguments
from droneoffline.data import collect_episodes

__all__ = [
    "AGGREGATE_SEED",
    "Aggregating",
    "AggregatingBC",
    "AggregatingBCConfig",
    "AggregatingCQL",
    "AggregatingCQLConfig",
    "AggregationConfig",
]

logger = logging.getLogger(__name__)

#: Seeds of the aggregated teacher episodes: seed s, episode i -> AGGREGATE_SEED + 1000 s + i.
AGGREGATE_SEED = 7_000_000


@dataclasses.dataclass()
class AggregationConfig:
    """The aggregation's fields, shared by the configs of the algorithms that aggregate.

    Args:
        aggregate_every: updates between two aggregations (0: never).
        aggregate_episodes: teacher episodes added at each aggregation.
        aggregate_seed: the aggregated episodes are seeded ``AGGREGATE_SEED + 1000 * seed + i``.
        teacher: the teacher's spec (``pid:std=0.1``).
        task: the task the aggregated episodes are flown on.
        aggregate_noise: action noise of the aggregated episodes (None: the teacher's own
            sampling; a number: the teacher's mean plus this noise, as a dataset records it).
        aggregate_noise_mode: how that noise meets the action box (clip or truncate).
    """

    aggregate_every: int = 0
    aggregate_episodes: int = 5
    aggregate_seed: int = 0
    teacher: str = ""
    task: str = ""
    aggregate_noise: float | None = None
    aggregate_noise_mode: str = "clip"
    #: the dynamics-shift scenario the episodes are flown in ("": the nominal task)
    aggregate_scenario: str = ""


def _scenario(text: str) -> str | dict[str, Any] | None:
    """The aggregation's scenario: "" nominal, else a name or a JSON object of kinds."""
    from droneoffline.envs.scenarios import scenario_from_text  # noqa: PLC0415  (the physics of the shifts)

    return scenario_from_text(text) if text else None


class Aggregating:
    """Every ``aggregate_every`` updates, ``aggregate_episodes`` seeded teacher episodes are rolled
    out on ``task`` and appended to the replay buffer being trained on: the one ``fit`` was
    given, or the one :meth:`attach_buffer` names. Mixed in before a d3rlpy algorithm."""

    _config: Any
    _buffer: ReplayBufferBase | None = None
    _aggregated: int = 0
    _updates: int = 0

    def attach_buffer(self, buffer: ReplayBufferBase | None) -> None:
        """The replay buffer the aggregated teacher episodes go into (``fit`` attaches its own)."""
        self._buffer = buffer

    def fitter(self, dataset: ReplayBufferBase, *args: Any, **kwargs: Any) -> Any:
        self.attach_buffer(dataset)
        return super().fitter(dataset, *args, **kwargs)  # type: ignore[misc]

    def update(self, batch: TransitionMiniBatch) -> dict[str, float]:
        metrics: dict[str, float] = super().update(batch)  # type: ignore[misc]
        self._updates = self.updates + 1
        every, episodes = self._config.aggregate_every, self._config.aggregate_episodes
        if every > 0 and episodes > 0 and self._updates % every == 0:
            self.aggregate(episodes)
        return metrics

    def aggregation_seed(self) -> int:
        return int(self._config.aggregate_seed)

    def aggregation_teacher(self) -> str:
        return str(self._config.teacher)

    def aggregate(self, episodes: int) -> None:
        """Roll out the next ``episodes`` seeded teacher episodes into the attached buffer."""
        cfg = self._config
        name = type(self).__name__
        if self._buffer is None:
            raise RuntimeError(f"{name} aggregates into a replay buffer: train with fit() or attach_buffer()")
        if not cfg.task:
            raise RuntimeError(f"{name} aggregates teacher episodes on its task: set task=... in its config")
        spec = self.aggregation_teacher()
        if not spec:
            raise RuntimeError(f"{name} aggregates teacher episodes: set teacher=SPEC in its config")
        first = AGGREGATE_SEED + 1000 * self.aggregation_seed() + self._aggregated
        for ep in collect_episodes(
            cfg.task,
            spec,
            episodes,
            first,
            noise=cfg.aggregate_noise,
            noise_mode=cfg.aggregate_noise_mode,
            workers=1,
            scenario=_scenario(getattr(cfg, "aggregate_scenario", "")),
        ):
            self._buffer.append_episode(
                Episode(
                    observations=ep.observations[:-1],
                    actions=ep.actions,
                    rewards=ep.rewards[:, None].astype(np.float32),
                    terminated=bool(ep.terminations[-1]),
                )
            )
        self._aggregated += episodes
        logger.info("aggregated %d teacher episodes (%d in all)", episodes, self._aggregated)

    @property
    def aggregated(self) -> int:
        """Teacher episodes aggregated so far."""
        return self._aggregated

    @property
    def updates(self) -> int:
        """Updates made since the networks were built (or since the state was restored)."""
        return self._updates

    def run_state(self) -> dict[str, Any]:
        """What an exact resume needs beyond the weights: the counters."""
        return {"updates": self.updates, "aggregated": self._aggregated}

    def set_run_state(self, state: dict[str, Any]) -> None:
        """Put back :meth:`run_state`; the aggregated episodes (seeded) go back into the buffer."""
        self._aggregated = 0
        total = int(state["aggregated"])
        # in the chunks training aggregated them: on a task whose episodes depend on the ones
        # flown before them in an env (HoverDownfall-v0), one call for all would batch them
        # differently (data.collect.batch_size) and give other episodes
        per = int(self._config.aggregate_episodes) or total
        while self._aggregated < total:
            self.aggregate(min(per, total - self._aggregated))
        self._updates = int(state["updates"])


@dataclasses.dataclass()
class AggregatingBCConfig(BCConfig, AggregationConfig):
    """d3rlpy's BC, aggregating teacher episodes as :class:`AggregationConfig` says."""

    def create(self, device: DeviceArg = False, enable_ddp: bool = False) -> AggregatingBC:
        return AggregatingBC(self, device, enable_ddp)

    @staticmethod
    def get_type() -> str:
        return "aggregating_bc"


class AggregatingBC(Aggregating, BC):
    """BC with :class:`Aggregating`."""


@dataclasses.dataclass()
class AggregatingCQLConfig(CQLConfig, AggregationConfig):
    """d3rlpy's CQL, aggregating teacher episodes as :class:`AggregationConfig` says.

    Args (beyond :class:`d3rlpy.algos.CQLConfig` and :class:`AggregationConfig`):
        update: ``fused`` computes d3rlpy's losses in fewer passes
            (:mod:`droneoffline.algos.torch.fused_cql`; the presets' choice), ``fused-compiled``
            the same with the critics' pass compiled by torch.compile; ``d3rlpy`` runs
            d3rlpy's own update (the default here, so that models saved before the fused
            update existed resume on the path they were trained on).
    """

    update: str = "d3rlpy"

    def __post_init__(self) -> None:
        check_update(self.update)

    def create(self, device: DeviceArg = False, enable_ddp: bool = False) -> AggregatingCQL:
        return AggregatingCQL(self, device, enable_ddp)

    @staticmethod
    def get_type() -> str:
        return "aggregating_cql"


class AggregatingCQL(Aggregating, CQL):
    """CQL with :class:`Aggregating`, on the update path its config names."""

    _config: AggregatingCQLConfig
    _impl: FusedCQLImpl | None

    def inner_create_impl(self, observation_shape: Shape, action_size: int) -> None:
        super().inner_create_impl(observation_shape, action_size)
        base = self._impl
        assert base is not None
        self._impl = FusedCQLImpl(
            fused=check_update(self._config.update),
            compile_critics=compiles(self._config.update),
            **impl_arguments(base, self._config, self._device, self.compiled),
        )


register_learnable(AggregatingBCConfig)
register_learnable(AggregatingCQLConfig)
