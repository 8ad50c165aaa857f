r"""ADV-CQL's losses: CQL(H) with the teacher's advice in the reward and, if asked, in the conservative term.

The paper's advice (eq. 7) is a variational lower bound on the mutual information between
the student's and the teacher's actions, :math:`E[\log q_\psi(a_s|a_t)] + H(p(a_s))`, added
to the reward with weight :math:`\alpha` (eq. 8). Two readings are computed here, on the
batch's next states :math:`s'`, with :math:`a_s \sim \pi_\theta(\cdot|s')` and
:math:`a_t \sim \pi_b(\cdot|s')` the teacher queried live:

``state`` (the first implementation, kept for the ablation)
    :math:`r_{int} = \log q_\psi(a_s|a_t,s') - \log\pi_\theta(a_s|s')`. Given :math:`s'` the
    two samples are independent, so the best :math:`q_\psi` ignores :math:`a_t` and the
    expected reward is :math:`-KL(\pi_\theta \| q_\psi) \le 0`: a bound on the conditional
    mutual information :math:`I(a_s; a_t | s') = 0`, whatever the teacher does.

``marginal`` (eq. 7 as written: no state)
    :math:`r_{int} = \log q_\psi(a_s|a_t) - \log \hat p(a_s)`, with :math:`q_\psi` a Gaussian
    whose mean an MLP of :math:`a_t` gives and whose covariance :math:`LL^\top` is learned, and
    :math:`\hat p` the Gaussian of the batch's student actions (their mean and covariance).
    Its batch mean estimates :math:`I(a_s; a_t)` over the data's states: positive when the
    student's actions vary with the state as the teacher's do, near 0 when they do not.
    :math:`\hat p` is a Gaussian, fitted in closed form to the same samples, because it then
    needs no model of its own to lag behind the policy, and because with :math:`q_\psi` of the
    same family the estimate is exact for jointly Gaussian actions and, for independent
    ones, 0 once :math:`q_\psi` has learned that :math:`a_t` says nothing (a learned mixture
    or flow would fit a multimodal marginal better, but its fitting error would enter the
    reward as a bias of its own).

Either is detached, clipped to :math:`[-c, c]` and zero on terminal rows. The weight
:math:`\alpha` is a number or, with ``advice_temperature``, the learned entropy temperature
of CQL's actor, read at each update (appendix B.2: "the temperature parameter for extrinsic
motivation was kept same as the entropy temperature for CQL").

The teacher in the conservative term (``conservative_teacher = w > 0``): the paper writes
CQL(H)'s data term as :math:`E_{a\sim\pi_b(a|s)}[Q(s,a)]` with :math:`\pi_b` the teacher, and
calls the teacher's samples "a soft generalization of the hard dataset transitions". With
:math:`w` the data term becomes :math:`(1-w)\,Q(s, a_{data}) + w\,Q(s, a_t)`,
:math:`a_t \sim \pi_b(\cdot|s)` at the batch's states: :math:`w=1` is the paper's eq. 6 with
the teacher as :math:`\pi_b`. The TD error stays on the data's actions.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np
import torch
from d3rlpy.algos.qlearning.torch.cql_impl import CQLModules
from d3rlpy.models.torch import ActionOutput, get_parameter
from d3rlpy.optimizers import OptimizerWrapper
from d3rlpy.torch_utility import TorchMiniBatch
from torch import nn

from droneoffline.algos.torch.fused_cql import FusedCQLImpl

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_LOG_2PI = math.log(2 * math.pi)
#: The advice's readings of eq. 7.
ADVICE = ("state", "marginal")
#: what r_int is measured from: nothing, or its mean over the batch's live rows
ADVICE_BASELINES = ("none", "batch-mean")
#: the model of the student's marginal action density p(a_s) of the ``marginal`` reading
ADVICE_DENSITIES = ("gaussian", "mixture")
#: Added to the variance of the batch's student actions before their Gaussian is fitted.
MARGINAL_JITTER = 1e-4


class BatchTeacher(Protocol):
    """What ADV-CQL needs of a teacher: sampled actions for a batch of observations."""

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...


def _mlp(inputs: int, hidden_units: list[int], outputs: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = inputs
    for units in hidden_units:
        layers += [nn.Linear(width, units), nn.ReLU()]
        width = units
    return nn.Sequential(*layers, nn.Linear(width, outputs))


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, scale_tril: torch.Tensor) -> torch.Tensor:
    """log N(x; mean, L L^T) for rows of ``x`` ``[B, A]``: ``[B, 1]``."""
    diff = (x - mean).unsqueeze(-1)
    tril = scale_tril.expand(x.shape[0], -1, -1) if scale_tril.dim() == 2 else scale_tril
    z = torch.linalg.solve_triangular(tril, diff, upper=False).squeeze(-1)
    log_det = torch.diagonal(tril, dim1=-2, dim2=-1).log().sum(dim=-1, keepdim=True)
    return -0.5 * z.pow(2).sum(dim=1, keepdim=True) - log_det - 0.5 * x.shape[1] * _LOG_2PI


class GaussianPosterior(nn.Module):
    """``state``: q_psi(a_student | a_teacher, s), a diagonal Gaussian whose mean and log-std an MLP gives."""

    def __init__(self, observation_size: int, action_size: int, hidden_units: list[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = observation_size + action_size
        for units in hidden_units:
            layers += [nn.Linear(width, units), nn.ReLU()]
            width = units
        self.body = nn.Sequential(*layers)
        self.head = nn.Linear(width, 2 * action_size)

    def log_prob(self, student: torch.Tensor, teacher: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """log q_psi(student | teacher, obs), summed over action dimensions: shape [B, 1]."""
        mean, log_std = self.head(self.body(torch.cat([obs, teacher], dim=1))).chunk(2, dim=1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        z = (student - mean) * torch.exp(-log_std)
        return (-0.5 * z.pow(2) - log_std - 0.5 * _LOG_2PI).sum(dim=1, keepdim=True)


class MarginalPosterior(nn.Module):
    """``marginal``: q_psi(a_student | a_teacher) = N(mu_psi(a_teacher), L L^T), no state input."""

    def __init__(self, action_size: int, hidden_units: list[int]) -> None:
        super().__init__()
        self.mean = _mlp(action_size, hidden_units, action_size)
        self.log_diag = nn.Parameter(torch.zeros(action_size))
        self.lower = nn.Parameter(torch.zeros(action_size, action_size))

    def scale_tril(self) -> torch.Tensor:
        diag = torch.diag(self.log_diag.clamp(LOG_STD_MIN, LOG_STD_MAX).exp())
        return diag + torch.tril(self.lower, diagonal=-1)

    def log_prob(self, student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
        """log q_psi(student | teacher): shape [B, 1]."""
        return gaussian_log_prob(student, self.mean(teacher), self.scale_tril())


def batch_gaussian_log_prob(x: torch.Tensor, live: torch.Tensor) -> torch.Tensor:
    """log p_hat(x) for every row of ``x`` ``[B, A]``, p_hat the Gaussian of the ``live`` rows'
    mean and covariance (plus :data:`MARGINAL_JITTER` on the diagonal)."""
    weights = live / live.sum().clamp(min=1.0)
    mean = (weights * x).sum(dim=0, keepdim=True)
    centred = x - mean
    cov = (weights * centred).T @ centred + MARGINAL_JITTER * torch.eye(x.shape[1], device=x.device)
    return gaussian_log_prob(x, mean, torch.linalg.cholesky(cov))


def _log_tanh_jacobian(pre_tanh: torch.Tensor) -> torch.Tensor:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2) per element, in a form that stays finite."""
    return 2 * (math.log(2) - pre_tanh - nn.functional.softplus(-2 * pre_tanh))


def squashed_sample_pre_tanh(
    policy: ActionOutput, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`squashed_sample`, and the sample before its tanh ``[B, A]``."""
    assert policy.logstd is not None
    noise = torch.randn(policy.mu.shape, generator=generator, device=policy.mu.device)
    pre_tanh = policy.mu + policy.logstd.exp() * noise
    log_pi = (-0.5 * noise.pow(2) - policy.logstd - 0.5 * _LOG_2PI).sum(dim=1, keepdim=True)
    jacobian = _log_tanh_jacobian(pre_tanh)
    return torch.tanh(pre_tanh), log_pi - jacobian.sum(dim=1, keepdim=True), pre_tanh


def squashed_sample(policy: ActionOutput, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """a = tanh(mu + sigma eps) from ``policy`` with noise from ``generator``, and log pi(a): the
    Gaussian log-density minus the tanh Jacobian. Shapes [B, A], [B, 1]."""
    action, log_pi, _ = squashed_sample_pre_tanh(policy, generator)
    return action, log_pi


def batch_mixture_log_prob(pre_tanh: torch.Tensor, policy: ActionOutput, live: torch.Tensor) -> torch.Tensor:
    """log p_hat(a_i) for every row, a_i = tanh(``pre_tanh``_i), p_hat the mixture of the
    squashed policies of the batch's other live rows: the mean over j != i of pi(a_i | s'_j).
    Densities in the squashed space, as q_psi's and :func:`batch_gaussian_log_prob`'s: ``[B, 1]``.
    A row with no other live row takes its own policy (its reward is zeroed anyway if it is not live)."""
    assert policy.logstd is not None
    u = pre_tanh.unsqueeze(1)  # [B (i), 1, A]
    mu, log_std = policy.mu.unsqueeze(0), policy.logstd.unsqueeze(0)  # [1, B (j), A]
    z = (u - mu) * torch.exp(-log_std)
    log_n = (-0.5 * z.pow(2) - log_std - 0.5 * _LOG_2PI).sum(dim=2)  # [B, B]
    others = (live.view(1, -1) > 0) & ~torch.eye(len(pre_tanh), dtype=torch.bool, device=u.device)
    alone = ~others.any(dim=1, keepdim=True)
    mask = others | (alone & torch.eye(len(pre_tanh), dtype=torch.bool, device=u.device))
    count = mask.sum(dim=1, keepdim=True).clamp(min=1)
    log_mix = torch.logsumexp(log_n.masked_fill(~mask, float("-inf")), dim=1, keepdim=True) - count.log()
    return log_mix - _log_tanh_jacobian(pre_tanh).sum(dim=1, keepdim=True)


def state_reward(
    posterior: GaussianPosterior,
    student: torch.Tensor,
    log_pi: torch.Tensor,
    teacher: torch.Tensor,
    obs: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``state``: (log q_psi(a_s | a_t, s), the unclipped reward log q - log pi), both [B, 1]."""
    log_q = posterior.log_prob(student, teacher, obs)
    return log_q, log_q.detach() - log_pi


def marginal_reward(
    posterior: MarginalPosterior,
    student: torch.Tensor,
    teacher: torch.Tensor,
    live: torch.Tensor,
    log_p: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``marginal``: (log q_psi(a_s | a_t), the unclipped reward log q - log p_hat(a_s)), both
    [B, 1]; p_hat the batch's Gaussian (:func:`batch_gaussian_log_prob`) unless ``log_p`` gives it."""
    log_q = posterior.log_prob(student, teacher)
    if log_p is None:
        log_p = batch_gaussian_log_prob(student, live)
    return log_q, log_q.detach() - log_p


@dataclasses.dataclass(frozen=True)
class ADVCQLModules(CQLModules):
    """CQL's modules and the posterior q_psi (:class:`GaussianPosterior` or :class:`MarginalPosterior`)."""

    posterior: nn.Module
    posterior_optim: OptimizerWrapper


@dataclasses.dataclass(frozen=True)
class Advice:
    """What an ADV-CQL impl takes of its config: the advice, its weight, the conservative term's teacher."""

    advice: str = "state"
    weight: float = 0.1
    temperature: bool = False
    clip: float = 10.0
    baseline: str = "none"
    density: str = "gaussian"
    seed: int = 0
    conservative_teacher: float = 0.0


class ADVCQLImpl(FusedCQLImpl):
    """CQL(H) whose critic sees ``r + alpha * r_int`` (paper eq. 8) and, with a conservative
    teacher, the teacher's actions in its data term.

    The advice draws its randomness from generators of its own (torch and numpy), so with
    ``weight = 0`` and no conservative teacher every loss and weight equals CQL's exactly.
    Off the fused path (``update="d3rlpy"``) only the ``state`` advice at a fixed weight runs
    (the models trained before the other variants existed).
    """

    _modules: ADVCQLModules

    def __init__(self, *, advice: Advice, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        if advice.advice not in ADVICE:
            raise ValueError(f"advice {advice.advice!r} is not one of: {', '.join(ADVICE)}")
        if not self.fused and (advice.advice != "state" or advice.temperature or advice.conservative_teacher):
            raise ValueError(
                "ADV-CQL's marginal advice, temperature weight and conservative teacher need "
                "update='fused' (or 'fused-compiled')"
            )
        self._advice = advice
        self._teacher: BatchTeacher | None = None
        self._torch_gen = torch.Generator(device=self._device)
        self._torch_gen.manual_seed(advice.seed)
        self._np_rng = np.random.default_rng(advice.seed)
        self.last_advice: dict[str, float] = {}

    def attach_teacher(self, teacher: BatchTeacher | None) -> None:
        self._teacher = teacher

    @property
    def teacher(self) -> BatchTeacher | None:
        return self._teacher

    @property
    def advice(self) -> Advice:
        return self._advice

    def random_state(self) -> dict[str, Any]:
        """The advice's generators, for an exact resume."""
        return {"advice_torch": self._torch_gen.get_state(), "advice_numpy": self._np_rng.bit_generator.state}

    def set_random_state(self, state: dict[str, Any]) -> None:
        self._torch_gen.set_state(state["advice_torch"])
        self._np_rng.bit_generator.state = state["advice_numpy"]

    def _teacher_actions(self, obs: torch.Tensor, raw: Any) -> torch.Tensor:
        assert self._teacher is not None
        obs_np = np.asarray(raw) if raw is not None else obs.cpu().numpy()
        actions = self._teacher.act(obs_np, deterministic=False, rng=self._np_rng)
        return torch.as_tensor(np.asarray(actions, dtype=np.float32), device=obs.device)

    def advice_weight(self) -> float:
        """alpha of eq. 8 now: the number, or the actor's learned temperature."""
        if self._advice.temperature:
            return float(get_parameter(self._modules.log_temp).exp().detach()[0][0])
        return self._advice.weight

    def compute_advice(
        self, batch: TorchMiniBatch, next_policy: ActionOutput | None = None, train: bool = True
    ) -> torch.Tensor:
        """Train q_psi one step on this batch and return r_int ``[B, 1]`` (detached, clipped, 0 if done).

        ``train=False`` only evaluates r_int, for diagnostics.

        1. a'_s ~ pi_theta(.|s'), a'_t ~ pi_b(.|s') (the teacher, queried live);
        2. maximise log q_psi(a'_s | a'_t[, s']) (eq. 7);
        3. r_int = log q_psi - log pi_theta(a'_s|s') (``state``) or - log p_hat(a'_s) (``marginal``).
        """
        next_obs = batch.next_observations
        assert isinstance(next_obs, torch.Tensor)
        with torch.no_grad():
            policy = self._modules.policy(next_obs) if next_policy is None else next_policy
            student, log_pi, pre_tanh = squashed_sample_pre_tanh(policy, self._torch_gen)
            raw = batch.numpy_batch.next_observations if batch.numpy_batch is not None else None
            teacher = self._teacher_actions(next_obs, raw)

        # a terminal row's next observation is d3rlpy's all-zero stand-in, not a state: the
        # posterior learns only from the others (and r_int is zero there)
        live = 1.0 - batch.terminals
        with torch.set_grad_enabled(train):
            if self._advice.advice == "state":
                assert isinstance(self._modules.posterior, GaussianPosterior)
                log_q, reward = state_reward(self._modules.posterior, student, log_pi, teacher, next_obs)
            else:
                assert isinstance(self._modules.posterior, MarginalPosterior)
                mixture = self._advice.density == "mixture"
                with torch.no_grad():
                    log_p = batch_mixture_log_prob(pre_tanh, policy, live) if mixture else None
                log_q, reward = marginal_reward(self._modules.posterior, student, teacher, live, log_p)
            posterior_loss = -(log_q * live).sum() / live.sum().clamp(min=1.0)
        if train:
            self._modules.posterior_optim.zero_grad()
            posterior_loss.backward()
            self._modules.posterior_optim.step()

        clip = self._advice.clip
        r_int = reward.detach().clamp(-clip, clip) * live
        # logged before any baseline: the batch mean estimates the bound itself
        self.last_advice = {"posterior_loss": float(posterior_loss.detach()), "r_int": float(r_int.mean())}
        if self._advice.baseline == "batch-mean":
            r_int = (r_int - r_int.sum() / live.sum().clamp(min=1.0)) * live
        return r_int

    # -- the fused path's hooks --

    def reward_bonus(self, batch: TorchMiniBatch, next_policy: ActionOutput) -> torch.Tensor | None:
        if self._teacher is None:
            return None
        r_int = self.compute_advice(batch, next_policy)
        weight = self.advice_weight()
        if self._advice.temperature:
            self.last_advice["advice_weight"] = weight
        return weight * r_int

    def anchor_actions(self, batch: TorchMiniBatch) -> tuple[torch.Tensor, float] | None:
        w = self._advice.conservative_teacher
        if self._teacher is None or w <= 0:
            return None
        obs = batch.observations
        assert isinstance(obs, torch.Tensor)
        raw = batch.numpy_batch.observations if batch.numpy_batch is not None else None
        return self._teacher_actions(obs, raw)[:, None, :], w

    # -- d3rlpy's path: the state advice in the reward --

    def compute_critic_loss(self, batch: TorchMiniBatch, q_tpn: torch.Tensor) -> Any:
        if self._teacher is None:
            return super().compute_critic_loss(batch, q_tpn)
        r_int = self.compute_advice(batch)
        advised = dataclasses.replace(batch, rewards=batch.rewards + self._advice.weight * r_int)
        return super().compute_critic_loss(advised, q_tpn)

    def inner_update(self, batch: TorchMiniBatch, grad_step: int) -> dict[str, float]:
        self.last_advice = {}
        metrics = super().inner_update(batch, grad_step)
        metrics.update(self.last_advice)
        return metrics
