"""ADV-CQL as a d3rlpy algorithm: its config, the algorithm and the aggregation of teacher episodes.

The algorithm is whole here: the advice (``adv_cql_impl.py``) and the aggregation of
teacher episodes into the replay buffer it trains on. The config's own defaults for the
advice and the update path are the first implementation's (the state reading on d3rlpy's
update: what a model saved before those settings existed was trained with), not the presets'.
To train from Python what ``droneoffline train`` trains, take the config from the registry:
``registry.get("adv-cql").make_config("cpu", {}, {"task": "hover", "teacher": "pid:std=0.1"})``
(``droneoffline algos show adv-cql`` prints each preset's defaults).
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import torch
from d3rlpy.algos.qlearning.cql import CQL, CQLConfig
from d3rlpy.base import DeviceArg, register_learnable
from d3rlpy.dataset import TransitionMiniBatch
from d3rlpy.types import Shape

from droneoffline.algos.torch.adv_cql_impl import (
    ADVICE,
    ADVICE_BASELINES,
    ADVICE_DENSITIES,
    ADVCQLImpl,
    ADVCQLModules,
    Advice,
    BatchTeacher,
    GaussianPosterior,
    MarginalPosterior,
)
from droneoffline.algos.torch.aggregation import AGGREGATE_SEED, Aggregating, AggregationConfig
from droneoffline.algos.torch.fused_cql import check_update, compiles, impl_arguments
from droneoffline.teachers import make_teacher

__all__ = ["ADVCQL", "AGGREGATE_SEED", "ADVCQLConfig"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass()
class ADVCQLConfig(CQLConfig, AggregationConfig):
    r"""Config of ADV-CQL ("No Imitation for Me: Advice-based Offline RL for Aerial Control").

    Every update on a batch :math:`(s, a, r, s', d)`:

    1. :math:`a'_s \sim \pi_\theta(\cdot|s')` and :math:`a'_t \sim \pi_b(\cdot|s')`, the teacher
       queried live.
    2. The variational posterior takes one step on eq. 7's :math:`\max_\psi \log q_\psi`:
       :math:`q_\psi(a_s | a_t, s)` (``advice="state"``) or :math:`q_\psi(a_s | a_t)`
       (``advice="marginal"``).
    3. :math:`r_{int}` = :math:`\log q_\psi - \log \pi_\theta(a'_s | s')` (``state``: a bound on
       the mutual information given the state, which is zero) or
       :math:`\log q_\psi(a'_s|a'_t) - \log \hat p(a'_s)` (``marginal``: eq. 7 as written, the
       mutual information over the data's states, :math:`\hat p` the Gaussian of the batch's
       student actions); detached, clipped to :math:`[-c, c]`, zero where :math:`d`.
    4. :math:`r_{total} = r + \alpha\, r_{int}` (eq. 8), :math:`\alpha` a number or the actor's
       learned temperature (``advice_temperature``), and the CQL(H) critic and actor updates
       of :class:`d3rlpy.algos.CQL` (eq. 6) run on :math:`r_{total}`; with
       ``conservative_teacher = w`` the conservative term's data part is
       :math:`(1-w) Q(s, a) + w Q(s, a_t)`, :math:`a_t \sim \pi_b(\cdot|s)`.
    5. Every ``aggregate_every`` updates, ``aggregate_episodes`` teacher episodes are rolled out
       on ``task`` and appended to the replay buffer being trained on (Algorithm 1): the one
       ``fit`` was given, or the one :meth:`ADVCQL.attach_buffer` names.

    With ``advice_weight = 0`` and no conservative teacher ADV-CQL equals CQL exactly (the
    advice uses random generators of its own). The teacher is not part of the model: the
    config keeps its spec and the algorithm makes it when built or loaded (or takes one from
    :meth:`ADVCQL.attach_teacher`). The dataclass defaults are what models saved before the
    variants existed were trained with; the presets (``droneoffline algos show adv-cql``)
    are what new runs get. See :mod:`droneoffline.algos.torch.adv_cql_impl` for each
    reading, equation by equation.

    Args (beyond :class:`d3rlpy.algos.CQLConfig`):
        advice: ``state`` or ``marginal``, the reading of eq. 7.
        advice_weight: :math:`\alpha`, the weight of the intrinsic reward.
        advice_temperature: :math:`\alpha` follows the actor's learned temperature instead.
        advice_clip: :math:`c`, the clip of the intrinsic reward.
        advice_density: the ``marginal`` reading's model of the student's marginal density
            p(a_s): ``gaussian`` (the batch's, fitted each update) or ``mixture`` (the mean of the
            squashed policies at the batch's other states).
        advice_baseline: ``none``, or ``batch-mean``: :math:`r_{int}` minus its mean over the
            batch's live rows, so that the advice has no per-step constant part (what is left
            is how much more one state's student action says of the teacher than another's).
        conservative_teacher: :math:`w`, the teacher's share of the conservative term's data part.
        posterior_learning_rate: Adam learning rate of :math:`q_\psi`.
        posterior_hidden_units: hidden layers of :math:`q_\psi`.
        advice_seed: seed of the advice's own random generators and of the aggregated
            episodes (``aggregate_seed`` is not used).
        teacher: the teacher's spec (``pid:std=0.1``); made when the networks are built.
        update: ``fused`` (:mod:`droneoffline.algos.torch.fused_cql`), ``fused-compiled`` (the
            same, the critics' pass compiled by torch.compile) or ``d3rlpy``.
        aggregate_every (default 2000), aggregate_episodes, task, aggregate_noise,
        aggregate_noise_mode, aggregate_scenario: the aggregation, as in
        :class:`droneoffline.algos.torch.aggregation.AggregationConfig`.
    """

    n_action_samples: int = 4
    advice: str = "state"
    advice_weight: float = 0.1
    advice_temperature: bool = False
    advice_clip: float = 10.0
    advice_baseline: str = "none"
    advice_density: str = "gaussian"
    conservative_teacher: float = 0.0
    posterior_learning_rate: float = 3e-4
    posterior_hidden_units: list[int] = dataclasses.field(default_factory=lambda: [256, 256])
    aggregate_every: int = 2000
    advice_seed: int = 0
    update: str = "d3rlpy"

    def __post_init__(self) -> None:
        """Refuse, in one line, a config no ADV-CQL can train with."""
        if self.advice not in ADVICE:
            raise ValueError(f"advice {self.advice!r} is not one of: {', '.join(ADVICE)}")
        if self.advice_baseline not in ADVICE_BASELINES:
            raise ValueError(
                f"advice_baseline {self.advice_baseline!r} is not one of: {', '.join(ADVICE_BASELINES)}"
            )
        if self.advice_density not in ADVICE_DENSITIES:
            raise ValueError(
                f"advice_density {self.advice_density!r} is not one of: {', '.join(ADVICE_DENSITIES)}"
            )
        if self.advice_density != "gaussian" and self.advice != "marginal":
            raise ValueError("advice_density is the marginal reading's: give advice=marginal with it")
        if not 0.0 <= self.conservative_teacher <= 1.0:
            raise ValueError(f"conservative_teacher must lie in [0, 1], got {self.conservative_teacher}")
        if self.advice_temperature and self.advice_weight != 1.0:
            raise ValueError(
                f"advice_weight {self.advice_weight:g} would be ignored: the weight follows the "
                "learned temperature (advice_temperature); give the weight as a setting "
                "(--advice-weight N, or temperature) rather than the field alone"
            )
        variant = (
            self.advice != "state"
            or self.advice_temperature
            or self.conservative_teacher > 0
            or self.advice_baseline != "none"
            or self.advice_density != "gaussian"
        )
        if not check_update(self.update) and variant:
            raise ValueError(
                "the marginal advice, the temperature weight, the advice's baseline and the "
                "conservative teacher run on the fused update only (update=fused or fused-compiled)"
            )

    def create(self, device: DeviceArg = False, enable_ddp: bool = False) -> ADVCQL:
        if self.compile_graph:
            raise ValueError(
                "ADV-CQL cannot compile its graph: the live teacher is called in every update, "
                "outside what a CUDA graph can capture; leave compile_graph off"
            )
        return ADVCQL(self, device, enable_ddp)

    @staticmethod
    def get_type() -> str:
        return "adv_cql"


class ADVCQL(Aggregating, CQL):
    """CQL whose critic learns from the reward plus the teacher's advice; see :class:`ADVCQLConfig`."""

    _config: ADVCQLConfig
    _impl: ADVCQLImpl | None

    def inner_create_impl(self, observation_shape: Shape, action_size: int) -> None:
        super().inner_create_impl(observation_shape, action_size)
        base = self._impl
        assert base is not None and len(observation_shape) == 1
        config = self._config
        # Built under a forked RNG so that CQL's own networks and samples are as in CQL.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(config.advice_seed)
            hidden = list(config.posterior_hidden_units)
            posterior: torch.nn.Module
            if config.advice == "marginal":
                posterior = MarginalPosterior(action_size, hidden)
            else:
                posterior = GaussianPosterior(int(observation_shape[0]), action_size, hidden)
            posterior = posterior.to(self._device)
        posterior_optim = config.actor_optim_factory.create(
            posterior.named_modules(), lr=config.posterior_learning_rate, compiled=self.compiled
        )
        arguments = impl_arguments(base, config, self._device, self.compiled)
        cql_modules = arguments.pop("modules")
        modules = ADVCQLModules(
            **{f.name: getattr(cql_modules, f.name) for f in dataclasses.fields(cql_modules)},
            posterior=posterior,
            posterior_optim=posterior_optim,
        )
        self._impl = ADVCQLImpl(
            modules=modules,
            fused=check_update(config.update),
            compile_critics=compiles(config.update),
            advice=Advice(
                advice=config.advice,
                weight=config.advice_weight,
                temperature=config.advice_temperature,
                clip=config.advice_clip,
                baseline=config.advice_baseline,
                density=config.advice_density,
                seed=config.advice_seed,
                conservative_teacher=config.conservative_teacher,
            ),
            **arguments,
        )
        self._updates = 0

    # -- the live teacher, attached at run time and never saved --
    _teacher: BatchTeacher | None = None

    def attach_teacher(self, teacher: BatchTeacher | None) -> None:
        """The teacher to query for advice (before or after the networks are built)."""
        self._teacher = teacher
        if self._impl is not None:
            self._impl.attach_teacher(teacher)

    def create_impl(self, observation_shape: Shape, action_size: int) -> None:
        super().create_impl(observation_shape, action_size)
        if self._teacher is None and self._config.teacher:
            self._teacher = make_teacher(self._config.teacher)
        if self._impl is not None:
            self._impl.attach_teacher(self._teacher)

    def update(self, batch: TransitionMiniBatch) -> dict[str, float]:
        needs = (
            self._config.advice_weight != 0
            or self._config.advice_temperature
            or self._config.conservative_teacher
        )
        if self._impl is not None and self._impl.teacher is None and needs:
            raise RuntimeError("ADV-CQL needs a teacher: set ADVCQLConfig(teacher=SPEC) or attach_teacher()")
        return super().update(batch)

    def aggregation_seed(self) -> int:
        return int(self._config.advice_seed)

    def aggregation_teacher(self) -> str:
        return self._config.teacher or str(getattr(self._teacher, "spec", ""))

    def run_state(self) -> dict[str, Any]:
        """What an exact resume needs beyond the weights: counters and the advice's generators."""
        assert self._impl is not None
        return {**super().run_state(), **self._impl.random_state()}

    def set_run_state(self, state: dict[str, Any]) -> None:
        """Put back :meth:`run_state`; the aggregated episodes (seeded) go back into the buffer."""
        assert self._impl is not None
        self._impl.set_random_state(state)
        super().set_run_state(state)


register_learnable(ADVCQLConfig)
