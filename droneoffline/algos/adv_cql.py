"""ADV-CQL: Conservative Q-Learning with advice from a live teacher (a d3rlpy algorithm)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import torch
from d3rlpy.algos.qlearning.cql import CQL, CQLConfig
from d3rlpy.base import DeviceArg, register_learnable
from d3rlpy.dataset import TransitionMiniBatch
from d3rlpy.types import Shape

from droneoffline.algos.torch.adv_cql_impl import ADVCQLImpl, ADVCQLModules, BatchTeacher, GaussianPosterior

__all__ = ["ADVCQL", "ADVCQLConfig"]


@dataclasses.dataclass()
class ADVCQLConfig(CQLConfig):
    r"""Config of ADV-CQL ("No Imitation for Me: Advice-based Offline RL for Aerial Control").

    Every update on a batch :math:`(s, a, r, s', d)`:

    1. :math:`a'_s \sim \pi_\theta(\cdot|s')` and :math:`a'_t \sim \pi_b(\cdot|s')`, the teacher
       queried live.
    2. The variational posterior :math:`q_\psi(a_s | a_t, s)`, a diagonal Gaussian MLP, takes one
       step on :math:`\max_\psi \log q_\psi(a'_s | a'_t, s')` (eq. 7).
    3. :math:`r_{int} = \log q_\psi(a'_s | a'_t, s') - \log \pi_\theta(a'_s | s')`, the lower bound
       on :math:`I(\pi_\theta; \pi_b)`, detached, clipped to :math:`[-c, c]`, zero where :math:`d`.
    4. :math:`r_{total} = r + \alpha_{adv}\, r_{int}` (eq. 8), and the CQL(H) critic and actor
       updates of :class:`d3rlpy.algos.CQL` (eq. 6) run on :math:`r_{total}`.
    5. Every ``aggregate_every`` updates, ``aggregate_episodes`` teacher episodes are rolled out
       and appended to the replay buffer (Algorithm 1), through the aggregator the training
       loop attaches.

    With ``advice_weight = 0`` ADV-CQL equals CQL exactly (the advice uses random generators
    of its own). The teacher is not part of the model: attach it with
    :meth:`ADVCQL.attach_teacher` after building or loading.

    Args (beyond :class:`d3rlpy.algos.CQLConfig`):
        advice_weight: :math:`\alpha_{adv}`, the weight of the intrinsic reward.
        advice_clip: :math:`c`, the clip of the intrinsic reward.
        posterior_learning_rate: Adam learning rate of :math:`q_\psi`.
        posterior_hidden_units: hidden layers of :math:`q_\psi`.
        aggregate_every: updates between two aggregations (0: never).
        aggregate_episodes: teacher episodes added at each aggregation.
        advice_seed: seed of the advice's own random generators.
    """

    advice_weight: float = 0.1
    advice_clip: float = 10.0
    posterior_learning_rate: float = 3e-4
    posterior_hidden_units: list[int] = dataclasses.field(default_factory=lambda: [256, 256])
    aggregate_every: int = 10_000
    aggregate_episodes: int = 10
    advice_seed: int = 0

    def create(self, device: DeviceArg = False, enable_ddp: bool = False) -> ADVCQL:
        return ADVCQL(self, device, enable_ddp)

    @staticmethod
    def get_type() -> str:
        return "adv_cql"


class ADVCQL(CQL):
    """CQL whose critic learns from the reward plus the teacher's advice; see :class:`ADVCQLConfig`."""

    _config: ADVCQLConfig
    _impl: ADVCQLImpl | None

    def inner_create_impl(self, observation_shape: Shape, action_size: int) -> None:
        super().inner_create_impl(observation_shape, action_size)
        base = self._impl
        assert base is not None and len(observation_shape) == 1
        # Built under a forked RNG so that CQL's own networks and samples are as in CQL.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self._config.advice_seed)
            posterior = GaussianPosterior(
                int(observation_shape[0]), action_size, list(self._config.posterior_hidden_units)
            ).to(self._device)
        posterior_optim = self._config.actor_optim_factory.create(
            posterior.named_modules(), lr=self._config.posterior_learning_rate, compiled=self.compiled
        )
        cql_modules = base._modules
        modules = ADVCQLModules(
            **{f.name: getattr(cql_modules, f.name) for f in dataclasses.fields(cql_modules)},
            posterior=posterior,
            posterior_optim=posterior_optim,
        )
        self._impl = ADVCQLImpl(
            observation_shape=observation_shape,
            action_size=action_size,
            modules=modules,
            q_func_forwarder=base._q_func_forwarder,
            targ_q_func_forwarder=base._targ_q_func_forwarder,
            gamma=self._config.gamma,
            tau=self._config.tau,
            alpha_threshold=self._config.alpha_threshold,
            conservative_weight=self._config.conservative_weight,
            n_action_samples=self._config.n_action_samples,
            soft_q_backup=self._config.soft_q_backup,
            max_q_backup=self._config.max_q_backup,
            compiled=self.compiled,
            device=self._device,
            advice_weight=self._config.advice_weight,
            advice_clip=self._config.advice_clip,
            advice_seed=self._config.advice_seed,
        )
        self._updates = 0

    # -- the live teacher and the aggregation, attached at run time and never saved --
    _teacher: BatchTeacher | None = None
    _aggregator: Callable[[int], None] | None = None

    def attach_teacher(self, teacher: BatchTeacher | None) -> None:
        """The teacher to query for advice (before or after the networks are built)."""
        self._teacher = teacher
        if self._impl is not None:
            self._impl.attach_teacher(teacher)

    def attach_aggregator(self, aggregator: Callable[[int], None] | None) -> None:
        """``aggregator(n)`` rolls out n teacher episodes into the replay buffer being trained on."""
        self._aggregator = aggregator

    def create_impl(self, observation_shape: Shape, action_size: int) -> None:
        super().create_impl(observation_shape, action_size)
        if self._impl is not None:
            self._impl.attach_teacher(self._teacher)

    def update(self, batch: TransitionMiniBatch) -> dict[str, float]:
        if self._impl is not None and self._impl.teacher is None and self._config.advice_weight != 0:
            raise RuntimeError("ADV-CQL needs a teacher: call attach_teacher(teacher) before training")
        metrics = super().update(batch)
        self._updates = getattr(self, "_updates", 0) + 1
        every = self._config.aggregate_every
        if self._aggregator is not None and every > 0 and self._updates % every == 0:
            self._aggregator(self._config.aggregate_episodes)
        return metrics

    @property
    def updates(self) -> int:
        """Updates made since the networks were built (or the counter was restored on resume)."""
        return getattr(self, "_updates", 0)

    @updates.setter
    def updates(self, value: int) -> None:
        self._updates = value


register_learnable(ADVCQLConfig)
