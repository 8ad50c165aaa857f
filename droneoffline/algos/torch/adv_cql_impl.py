"""ADV-CQL's losses: CQL(H) on a reward with advice, and the variational posterior q_psi."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Protocol

import numpy as np
import torch
from d3rlpy.algos.qlearning.torch.cql_impl import CQLImpl, CQLModules
from d3rlpy.optimizers import OptimizerWrapper
from d3rlpy.torch_utility import TorchMiniBatch
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
_LOG_2PI = math.log(2 * math.pi)


class BatchTeacher(Protocol):
    """What ADV-CQL needs of a teacher: sampled actions for a batch of observations."""

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray: ...


class GaussianPosterior(nn.Module):
    """q_psi(a_student | a_teacher, s): a diagonal Gaussian whose mean and log-std an MLP gives."""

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


@dataclasses.dataclass(frozen=True)
class ADVCQLModules(CQLModules):
    posterior: GaussianPosterior
    posterior_optim: OptimizerWrapper


class ADVCQLImpl(CQLImpl):
    """CQLImpl whose critic sees ``r + advice_weight * r_int`` (paper eq. 8).

    The advice draws its randomness from generators of its own (torch and numpy), so with
    ``advice_weight = 0`` every loss and weight equals CQL's exactly.
    """

    _modules: ADVCQLModules

    def __init__(self, *, advice_weight: float, advice_clip: float, advice_seed: int, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._advice_weight = advice_weight
        self._advice_clip = advice_clip
        self._teacher: BatchTeacher | None = None
        self._torch_gen = torch.Generator(device=self._device)
        self._torch_gen.manual_seed(advice_seed)
        self._np_rng = np.random.default_rng(advice_seed)
        self.last_advice: dict[str, float] = {}

    def attach_teacher(self, teacher: BatchTeacher | None) -> None:
        self._teacher = teacher

    def random_state(self) -> dict[str, Any]:
        """The advice's generators, for an exact resume."""
        return {"advice_torch": self._torch_gen.get_state(), "advice_numpy": self._np_rng.bit_generator.state}

    def set_random_state(self, state: dict[str, Any]) -> None:
        self._torch_gen.set_state(state["advice_torch"])
        self._np_rng.bit_generator.state = state["advice_numpy"]

    @property
    def teacher(self) -> BatchTeacher | None:
        return self._teacher

    def compute_advice(self, batch: TorchMiniBatch, train: bool = True) -> torch.Tensor:
        """Train q_psi one step on this batch and return r_int ``[B, 1]`` (detached, clipped, 0 if done).

        ``train=False`` only evaluates r_int, for diagnostics.

        1. a'_s ~ pi_theta(.|s'), a'_t ~ pi_b(.|s') (the teacher, queried live);
        2. maximise log q_psi(a'_s | a'_t, s') (paper eq. 7);
        3. r_int = log q_psi(a'_s | a'_t, s') - log pi_theta(a'_s | s').
        """
        assert self._teacher is not None
        next_obs = batch.next_observations
        assert isinstance(next_obs, torch.Tensor)
        with torch.no_grad():
            dist = self._modules.policy(next_obs)
            assert dist.logstd is not None
            std = dist.logstd.exp()
            noise = torch.randn(dist.mu.shape, generator=self._torch_gen, device=dist.mu.device)
            pre_tanh = dist.mu + std * noise
            student = torch.tanh(pre_tanh)
            # density of the squashed sample: Gaussian log-prob minus the tanh Jacobian
            log_pi = (-0.5 * noise.pow(2) - dist.logstd - 0.5 * _LOG_2PI).sum(dim=1, keepdim=True)
            log_pi = log_pi - (2 * (math.log(2) - pre_tanh - nn.functional.softplus(-2 * pre_tanh))).sum(
                dim=1, keepdim=True
            )
            raw_next = batch.numpy_batch.next_observations if batch.numpy_batch is not None else None
            obs_np = np.asarray(raw_next) if raw_next is not None else next_obs.cpu().numpy()
            teacher_np = self._teacher.act(obs_np, deterministic=False, rng=self._np_rng)
            teacher = torch.as_tensor(np.asarray(teacher_np, dtype=np.float32), device=next_obs.device)

        # a terminal row's next observation is d3rlpy's all-zero stand-in, not a state: the
        # posterior learns only from the others (and r_int is zero there)
        live = 1.0 - batch.terminals
        with torch.set_grad_enabled(train):
            log_q = self._modules.posterior.log_prob(student, teacher, next_obs)
            posterior_loss = -(log_q * live).sum() / live.sum().clamp(min=1.0)
        if train:
            self._modules.posterior_optim.zero_grad()
            posterior_loss.backward()
            self._modules.posterior_optim.step()

        r_int = (log_q.detach() - log_pi).clamp(-self._advice_clip, self._advice_clip) * live
        self.last_advice = {"posterior_loss": float(posterior_loss.detach()), "r_int": float(r_int.mean())}
        return r_int

    def compute_critic_loss(self, batch: TorchMiniBatch, q_tpn: torch.Tensor) -> Any:
        if self._teacher is None:
            return super().compute_critic_loss(batch, q_tpn)
        r_int = self.compute_advice(batch)
        advised = dataclasses.replace(batch, rewards=batch.rewards + self._advice_weight * r_int)
        return super().compute_critic_loss(advised, q_tpn)

    def inner_update(self, batch: TorchMiniBatch, grad_step: int) -> dict[str, float]:
        metrics = super().inner_update(batch, grad_step)
        metrics.update(self.last_advice)
        return metrics
