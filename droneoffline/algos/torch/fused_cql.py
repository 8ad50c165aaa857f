r"""d3rlpy's CQL(H) update, the same losses computed in fewer passes (``update="fused"``).

d3rlpy's :class:`~d3rlpy.algos.qlearning.torch.cql_impl.CQLImpl` evaluates each critic
separately for each group of actions: the batch's actions twice (once for the TD error, once
for the conservative term), the n policy samples at s, the n at s', the n uniform ones; it
runs the policy at s twice and at s' twice; and the actor's loss back-propagates into the
critics' weights, gradients the next critic update throws away. :class:`FusedCQLImpl`
computes every one of the same terms once:

1. the policy at s (kept, with its graph, for the actor) and at s';
2. the TD target, from the target critics' minimum at the policy's mean action at s' (or,
   with ``soft_q_backup``, at one sample, minus :math:`\lambda \log\pi`);
3. one pass of both critics (:class:`~droneoffline.algos.torch.critic_ensemble.CriticEnsemble`)
   over every action a state is paired with: the batch's, n policy samples at s, n at s'
   (valued at s, as d3rlpy values them) and n uniform ones, the state's part of the first
   layer computed once;
4. the TD error :math:`\sum_e \mathrm{mean}(Q_e(s,a) - y)^2` and the conservative term
   :math:`w\,(\mathrm{mean}[\log\sum_j \exp(Q_e(s,a_j) - \log\mu(a_j)) - Q_e(s,a)] - \tau)`
   from that pass, scaled by the clipped Lagrangian :math:`\alpha` after its own step;
5. the actor's loss :math:`\mathrm{mean}[\lambda\log\pi(\tilde a|s) - \min_e Q_e(s,\tilde a)]`
   with the updated critics, their weights frozen.

The random draws are d3rlpy's, in d3rlpy's order, from the same generator, so a fused and a
d3rlpy model built from the same seed take the same samples and stay within float32 rounding
of each other (``tests/algos/test_fused_cql.py``). Subclasses add to the reward
(:meth:`FusedCQLImpl.reward_bonus`) and to the conservative term's data actions
(:meth:`FusedCQLImpl.anchor_actions`): ADV-CQL's advice.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from d3rlpy.algos.qlearning.torch.cql_impl import CQLImpl
from d3rlpy.models.torch import ActionOutput, build_squashed_gaussian_distribution, get_parameter
from d3rlpy.torch_utility import TorchMiniBatch

from droneoffline.algos.torch.critic_ensemble import CriticEnsemble

#: The update paths of the CQL family: d3rlpy's own, this module's, and this module's with the
#: critics' pass compiled by torch.compile.
UPDATES = ("d3rlpy", "fused", "fused-compiled")


class FusedCQLImpl(CQLImpl):
    """CQLImpl whose update is this module's when ``fused``, else d3rlpy's own."""

    def __init__(self, *, fused: bool, compile_critics: bool = False, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._fused = fused
        if fused and self._max_q_backup:
            raise ValueError("the fused CQL update does not take max_q_backup; use update='d3rlpy'")
        obs_size = int(self._observation_shape[0])
        self._critics = CriticEnsemble(self._modules.q_funcs, obs_size, compiled=compile_critics)
        self._targets = CriticEnsemble(self._modules.targ_q_funcs, obs_size, compiled=compile_critics)

    @property
    def fused(self) -> bool:
        return self._fused

    # -- what a subclass may add: ADV-CQL's advice --

    def reward_bonus(self, batch: TorchMiniBatch, next_policy: ActionOutput) -> torch.Tensor | None:
        """Added to the batch's rewards before the TD target (``[B, 1]``), or None."""
        return None

    def anchor_actions(self, batch: TorchMiniBatch) -> tuple[torch.Tensor, float] | None:
        """Actions ``[B, m, A]`` at the batch's states whose mean Q enters the conservative term's
        data part with this weight (the batch's actions keep ``1 - weight``), or None."""
        return None

    # -- the update --

    def inner_update(self, batch: TorchMiniBatch, grad_step: int) -> dict[str, float]:
        if not self._fused:
            return super().inner_update(batch, grad_step)
        metrics, policy_at_s = self._update_critic(batch)
        metrics.update(self._update_actor(batch, policy_at_s))
        self.update_critic_target()
        return metrics

    def _update_critic(self, batch: TorchMiniBatch) -> tuple[dict[str, float], ActionOutput]:
        modules = self._modules
        obs, next_obs = batch.observations, batch.next_observations
        assert isinstance(obs, torch.Tensor) and isinstance(next_obs, torch.Tensor)
        n, size = self._n_action_samples, obs.shape[0]
        modules.critic_optim.zero_grad()
        policy_at_s = modules.policy(obs)
        with torch.no_grad():
            policy_at_next = modules.policy(next_obs)
            if self._soft_q_backup:
                action, log_prob = build_squashed_gaussian_distribution(policy_at_next).sample_with_log_prob()
                target = self._targets.values(next_obs, action[:, None]).min(dim=0).values
                target = target - get_parameter(modules.log_temp).exp() * log_prob
            else:
                target = self._targets.values(next_obs, policy_at_next.squashed_mu[:, None]).min(dim=0).values
            detached = ActionOutput(
                policy_at_s.mu.detach(),
                policy_at_s.squashed_mu.detach(),
                None if policy_at_s.logstd is None else policy_at_s.logstd.detach(),
            )
            acts_s, logp_s = build_squashed_gaussian_distribution(detached).sample_n_with_log_prob(n)
            acts_next, logp_next = build_squashed_gaussian_distribution(
                policy_at_next
            ).sample_n_with_log_prob(n)
            uniform = torch.zeros((size * n, self._action_size), device=obs.device).uniform_(-1.0, 1.0)
            bonus = self.reward_bonus(batch, policy_at_next)
            anchors = self.anchor_actions(batch)

        groups = [batch.actions[:, None], acts_s, acts_next, uniform.view(size, n, -1)]
        if anchors is not None:
            groups.append(anchors[0])
        values = self._critics.values(obs, torch.cat(groups, dim=1))  # [E, B, K]
        q_data = values[:, :, :1]

        rewards = batch.rewards if bonus is None else batch.rewards + bonus
        y = rewards + (self._gamma**batch.intervals) * target * (1 - batch.terminals)
        td_loss = (q_data - y).pow(2).mean(dim=(1, 2)).sum()

        log_density = torch.cat(
            [
                logp_s.view(1, size, n),
                logp_next.view(1, size, n),
                torch.full((1, size, n), math.log(0.5**self._action_size), device=obs.device),
            ],
            dim=2,
        )
        logsumexp = torch.logsumexp(values[:, :, 1 : 1 + 3 * n] - log_density, dim=2, keepdim=True)
        data_term = q_data
        if anchors is not None:
            weight = anchors[1]
            data_term = (1.0 - weight) * q_data + weight * values[:, :, 1 + 3 * n :].mean(dim=2, keepdim=True)
        conservative = self._conservative_weight * (
            (logsumexp - data_term).mean(dim=(1, 2)) - self._alpha_threshold
        )
        if modules.alpha_optim:
            self.update_alpha(conservative.detach())
        alpha = get_parameter(modules.log_alpha).exp().clamp(0, 1e6)[0][0]
        scaled = (alpha * conservative).sum()
        critic_loss = td_loss + scaled
        critic_loss.backward()
        modules.critic_optim.step()
        metrics = {
            "critic_loss": float(critic_loss.detach()),
            "conservative_loss": float(scaled.detach()),
            "alpha": float(alpha.detach()),
        }
        return metrics, policy_at_s

    def _update_actor(self, batch: TorchMiniBatch, policy_at_s: ActionOutput) -> dict[str, float]:
        modules = self._modules
        modules.q_funcs.eval()
        modules.actor_optim.zero_grad()
        action, log_prob = build_squashed_gaussian_distribution(policy_at_s).sample_with_log_prob()
        if modules.temp_optim:
            temp_loss = self.update_temp(log_prob)
        else:
            temp_loss = torch.tensor(0.0, device=action.device)
        temp = get_parameter(modules.log_temp).exp()
        obs = batch.observations
        assert isinstance(obs, torch.Tensor)
        q_t = self._critics.values(obs, action[:, None], frozen=True).min(dim=0).values
        actor_loss = (temp * log_prob - q_t).mean()
        actor_loss.backward()
        modules.actor_optim.step()
        return {
            "actor_loss": float(actor_loss.detach()),
            "temp_loss": float(temp_loss.detach()),
            "temp": float(temp.detach()[0][0]),
        }


def check_update(update: str) -> bool:
    """Whether ``update`` names the fused path; a ValueError in one line if it names neither."""
    if update not in UPDATES:
        raise ValueError(f"update {update!r} is not one of: {', '.join(UPDATES)}")
    return update.startswith("fused")


def compiles(update: str) -> bool:
    """Whether ``update`` compiles the critics' pass (``fused-compiled``)."""
    return check_update(update) and update == "fused-compiled"


def impl_arguments(base: CQLImpl, config: Any, device: str, compiled: bool) -> dict[str, Any]:
    """The keyword arguments that rebuild ``base`` (a d3rlpy CQLImpl) as a subclass, on the same
    modules: what :meth:`d3rlpy.algos.CQL.inner_create_impl` passed it."""
    return dict(
        observation_shape=base.observation_shape,
        action_size=base.action_size,
        modules=base._modules,
        q_func_forwarder=base._q_func_forwarder,
        targ_q_func_forwarder=base._targ_q_func_forwarder,
        gamma=config.gamma,
        tau=config.tau,
        alpha_threshold=config.alpha_threshold,
        conservative_weight=config.conservative_weight,
        n_action_samples=config.n_action_samples,
        soft_q_backup=config.soft_q_backup,
        max_q_backup=config.max_q_backup,
        compiled=compiled,
        device=device,
    )
