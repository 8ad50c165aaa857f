"""ADV-CQL's advice against known answers: synthetic Gaussian students and teachers.

Each state s draws the student's action and the teacher's independently given s, as ADV-CQL
draws them. A student that copies the teacher (its mean, its own noise) shares information
with the teacher only through s: the mutual information of their actions over the states,
which the ``marginal`` advice estimates, is that of a joint Gaussian, known in closed form;
given s it is zero, which is all the ``state`` advice can bound.
"""

from __future__ import annotations

import math
from typing import Any

import d3rlpy
import numpy as np
import pytest
import torch
from conftest import make_dataset
from d3rlpy.models.torch import get_parameter

from droneoffline.algos import registry
from droneoffline.algos.torch.adv_cql_impl import (
    GaussianPosterior,
    MarginalPosterior,
    batch_gaussian_log_prob,
    batch_mixture_log_prob,
    marginal_reward,
    squashed_sample_pre_tanh,
    state_reward,
)
from droneoffline.data import load, to_replay_buffer
from droneoffline.teachers import make_teacher

ACTIONS = 4
GAIN, NOISE = 0.3, 0.1  # a = GAIN * s + NOISE * eps


def _gaussian_mi(gain: float, student_noise: float, teacher_noise: float, shared: bool) -> float:
    """I(a_s; a_t) in nats for a_s = gain s_1 + noise, a_t = gain s_k + noise (k = 1 when shared)."""
    if not shared:
        return 0.0
    var_s, var_t, cov = gain**2 + student_noise**2, gain**2 + teacher_noise**2, gain**2
    per_dim = -0.5 * math.log(1 - cov**2 / (var_s * var_t))
    return ACTIONS * per_dim


class _World:
    """States, and the student's and the teacher's independent draws given each state."""

    def __init__(self, shared: bool, seed: int = 0) -> None:
        self.shared = shared
        self.gen = torch.Generator().manual_seed(seed)

    def draw(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        obs = torch.randn(n, 2 * ACTIONS, generator=self.gen)
        s_student = obs[:, :ACTIONS]
        s_teacher = s_student if self.shared else obs[:, ACTIONS:]
        student = GAIN * s_student + NOISE * torch.randn(n, ACTIONS, generator=self.gen)
        teacher = GAIN * s_teacher + NOISE * torch.randn(n, ACTIONS, generator=self.gen)
        # the student's own density at its action: N(GAIN s, NOISE^2 I)
        z = (student - GAIN * s_student) / NOISE
        log_pi = (-0.5 * z.pow(2) - math.log(NOISE) - 0.5 * math.log(2 * math.pi)).sum(dim=1, keepdim=True)
        return obs, student, teacher, log_pi


def _trained_mean_reward(advice: str, world: _World, steps: int = 1500) -> float:
    torch.manual_seed(0)
    posterior: torch.nn.Module
    if advice == "marginal":
        posterior = MarginalPosterior(ACTIONS, [64, 64])
    else:
        posterior = GaussianPosterior(2 * ACTIONS, ACTIONS, [64, 64])
    optim = torch.optim.Adam(posterior.parameters(), lr=3e-3)
    live = torch.ones(256, 1)

    def reward(n: int, live: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        obs, student, teacher, log_pi = world.draw(n)
        if advice == "marginal":
            assert isinstance(posterior, MarginalPosterior)
            return marginal_reward(posterior, student, teacher, live)
        assert isinstance(posterior, GaussianPosterior)
        return state_reward(posterior, student, log_pi, teacher, obs)

    for _ in range(steps):
        log_q, _ = reward(256, live)
        optim.zero_grad()
        (-log_q.mean()).backward()
        optim.step()
    with torch.no_grad():
        _, r = reward(8192, torch.ones(8192, 1))
    return float(r.mean())


def test_the_marginal_advice_of_a_copying_student_is_the_gaussian_mutual_information() -> None:
    expected = _gaussian_mi(GAIN, NOISE, NOISE, shared=True)
    assert expected > 1.0  # a case where the teacher says a lot
    got = _trained_mean_reward("marginal", _World(shared=True))
    assert got > 0
    assert got == pytest.approx(expected, rel=0.1)


def test_the_marginal_advice_of_a_student_independent_of_the_teacher_is_near_zero() -> None:
    got = _trained_mean_reward("marginal", _World(shared=False))
    assert abs(got) < 0.05


@pytest.mark.parametrize("shared", [True, False], ids=["copying", "independent"])
def test_the_state_advice_is_at_most_zero_whatever_the_student_shares_with_the_teacher(shared: bool) -> None:
    # the defect the marginal reading removes: given s the two draws are independent, so the
    # best posterior ignores the teacher and the reward is minus a KL divergence
    got = _trained_mean_reward("state", _World(shared=shared))
    assert got <= 0.02


def test_another_teacher_moves_the_marginal_advice_by_the_information_and_the_state_advice_not_at_all() -> (
    None
):
    marginal = {s: _trained_mean_reward("marginal", _World(shared=s)) for s in (True, False)}
    state = {s: _trained_mean_reward("state", _World(shared=s)) for s in (True, False)}
    assert marginal[True] - marginal[False] > 0.8 * _gaussian_mi(GAIN, NOISE, NOISE, shared=True)
    assert abs(state[True] - state[False]) < 0.05


def _adv(
    dataset: str, teacher: str, overrides: dict[str, object] | None = None, **settings: object
) -> tuple[object, object]:
    algorithm = registry.get("adv-cql")
    values = {k: algorithm.setting(k).check(v) for k, v in settings.items()}  # type: ignore[union-attr]
    fields = {"teacher": teacher, "task": "hover", "batch_size": 64, **(overrides or {})}
    config = algorithm.make_config("cpu", values, fields)
    buffer = to_replay_buffer(load(dataset))
    d3rlpy.seed(4)
    algo = config.create()
    algo.build_with_dataset(buffer)
    return algo, buffer


def _one_batch(buffer: object) -> object:
    """The same batch of 64 from ``buffer`` each time (numpy's global seed 0), on the CPU."""
    from d3rlpy.torch_utility import TorchMiniBatch  # noqa: PLC0415

    np.random.seed(0)  # noqa: NPY002
    return TorchMiniBatch.from_batch(
        buffer.sample_transition_batch(64),  # type: ignore[attr-defined]
        gamma=0.99,
        compute_returns_to_go=False,
        device="cpu:0",
    )


def _critic_terms(dataset: str, teacher: str, **settings: object) -> tuple[torch.Tensor, torch.Tensor]:
    """The advised rewards of the critic's target and the conservative term's data part, on one batch."""
    algo, buffer = _adv(dataset, teacher, **settings)
    batch = _one_batch(buffer)
    impl = algo._impl  # type: ignore[attr-defined]
    with torch.no_grad():
        next_policy = impl._modules.policy(batch.next_observations)
        bonus = impl.reward_bonus(batch, next_policy)
        anchors = impl.anchor_actions(batch)
    rewards = batch.rewards + (0 if bonus is None else bonus)
    anchor = torch.zeros(1) if anchors is None else anchors[0]
    return rewards, anchor


@pytest.mark.parametrize(
    "settings",
    [
        {"advice": "marginal"},
        {"advice": "marginal", "advice_weight": "temperature"},
        {"conservative_teacher": 1.0, "advice_weight": 0.0},
        {"advice": "marginal", "advice_baseline": "batch-mean"},
        {"advice": "marginal", "advice_density": "mixture"},
    ],
    ids=["marginal", "marginal-temperature", "conservative-teacher", "marginal-centred", "marginal-mixture"],
)
def test_another_teacher_changes_what_the_critic_learns_from_under_each_new_variant(
    hover_expert: str, settings: dict[str, object]
) -> None:
    pid_rewards, pid_anchor = _critic_terms(hover_expert, "pid:std=0.1", **settings)
    random_rewards, random_anchor = _critic_terms(hover_expert, "random", **settings)
    if settings.get("conservative_teacher"):
        assert pid_anchor.shape == (64, 1, 4)
        assert not torch.allclose(pid_anchor, random_anchor)
        np.testing.assert_array_equal(pid_rewards.numpy(), random_rewards.numpy())  # weight 0: the data's
    else:
        assert not torch.allclose(pid_rewards, random_rewards)


def test_the_temperature_weight_follows_the_actors_learned_temperature(hover_expert: str) -> None:
    algo, buffer = _adv(hover_expert, "pid:std=0.1", advice="marginal", advice_weight="temperature")
    np.random.seed(0)  # noqa: NPY002
    weights = [algo.update(buffer.sample_transition_batch(64))["advice_weight"] for _ in range(30)]  # type: ignore[attr-defined]
    temps = float(get_parameter(algo._impl._modules.log_temp).exp().detach())  # type: ignore[attr-defined]
    assert weights[0] == pytest.approx(1.0, abs=1e-3)  # the temperature starts at 1.0
    assert weights[-1] < weights[0]  # and moves: the weight with it
    assert temps == pytest.approx(weights[-1], abs=5e-4)


def test_a_teacher_in_the_conservative_term_pulls_the_policy_towards_the_teacher() -> None:
    # data of random actions; the teacher is the PID expert: raising Q at its actions in place
    # of the data's must bring the policy nearer the teacher than CQL's own term does
    random_data = make_dataset("hover-random-v0", episodes=20, teacher="random", noise=None)
    obs = np.concatenate([ep.observations for ep in load(random_data).iterate_episodes()])[::7]
    teacher = make_teacher("pid:std=0.1").act(obs, deterministic=True)
    far = {}
    for w in (0.0, 1.0):
        algo, buffer = _adv(random_data, "pid:std=0.1", conservative_teacher=w, advice_weight=0.0)
        np.random.seed(1)  # noqa: NPY002
        for _ in range(200):
            algo.update(buffer.sample_transition_batch(64))  # type: ignore[attr-defined]
        far[w] = float(np.abs(algo.predict(obs) - teacher).mean())  # type: ignore[attr-defined]
    assert far[1.0] < 0.8 * far[0.0]


def test_the_batch_mean_baseline_takes_out_the_advices_constant_and_keeps_its_differences(
    hover_expert: str,
) -> None:
    rewards = {}
    for baseline in ("none", "batch-mean"):
        algo, buffer = _adv(hover_expert, "pid:std=0.1", advice="marginal", advice_baseline=baseline)
        batch: Any = _one_batch(buffer)
        impl = algo._impl  # type: ignore[attr-defined]
        rewards[baseline] = impl.compute_advice(batch, train=False)
        logged = impl.last_advice["r_int"]
    live = 1.0 - batch.terminals
    plain, centred = rewards["none"], rewards["batch-mean"]
    mean = float(plain.sum() / live.sum())
    assert abs(mean) > 1e-3  # the advice has a constant part to take out
    assert logged == pytest.approx(float(plain.mean()), rel=1e-6)  # the log keeps the bound's estimate
    assert float(centred.sum()) == pytest.approx(0.0, abs=1e-4)
    torch.testing.assert_close(centred, (plain - mean) * live)  # the differences stay, the constant goes


def test_the_conservative_teacher_moves_the_data_term_by_its_formula(hover_expert: str) -> None:
    """w = 1 puts Q at the teacher's sample in place of Q at the data's action: on one update from
    the same weights and draws, the conservative loss moves by exactly
    alpha * conservative_weight * sum over critics of mean(Q(s, a) - Q(s, a_t))."""
    losses, expected = {}, 0.0
    for w in (0.0, 1.0):
        algo, buffer = _adv(
            hover_expert,
            "pid:std=0.1",
            {"alpha_learning_rate": 0.0},  # alpha fixed: its step would see the two terms differ
            advice="marginal",
            advice_weight=0.0,
            conservative_teacher=w,
        )
        impl: Any = algo._impl  # type: ignore[attr-defined]
        batch: Any = _one_batch(buffer)
        if w == 1.0:
            # the teacher's samples the update draws: after the advice's own draws at s'
            state = impl.random_state()
            impl.compute_advice(batch, train=False)
            anchors = impl.anchor_actions(batch)[0]
            impl.set_random_state(state)
            with torch.no_grad():
                q_data = impl._critics.values(batch.observations, batch.actions[:, None])
                q_teacher = impl._critics.values(batch.observations, anchors)
            expected = float((q_data - q_teacher).mean(dim=(1, 2)).sum())
        torch.manual_seed(7)  # the update's own samples (the log-sum-exp's) alike on both
        metrics = impl.inner_update(batch, 0)
        losses[w] = metrics["conservative_loss"]
        alpha = metrics["alpha"]
    weight = algo._config.conservative_weight  # type: ignore[attr-defined]
    assert losses[1.0] != losses[0.0]
    assert losses[1.0] - losses[0.0] == pytest.approx(alpha * weight * expected, rel=1e-4, abs=1e-4)


def _policy(mu: torch.Tensor, log_std: torch.Tensor) -> Any:
    from d3rlpy.models.torch import ActionOutput  # noqa: PLC0415

    return ActionOutput(mu, torch.tanh(mu), log_std)


def test_the_mixture_of_one_policy_is_that_policys_squashed_density() -> None:
    from d3rlpy.models.torch import build_squashed_gaussian_distribution  # noqa: PLC0415

    torch.manual_seed(0)
    b, a = 32, 4
    mu, log_std = torch.randn(1, a).expand(b, a), torch.full((b, a), -0.7)
    policy = _policy(mu, log_std)
    action, _, pre_tanh = squashed_sample_pre_tanh(policy, torch.Generator().manual_seed(1))
    live = torch.ones(b, 1)
    mixture = batch_mixture_log_prob(pre_tanh, policy, live)
    exact = build_squashed_gaussian_distribution(policy).log_prob(action)
    torch.testing.assert_close(mixture, exact.view(b, 1), rtol=1e-4, atol=1e-3)
    # a row leaves itself and the dead rows out: they can be anything
    dead = live.clone()
    dead[::2] = 0.0
    scrambled = _policy(torch.where(dead.bool(), mu, torch.full_like(mu, 9.0)), log_std)
    torch.testing.assert_close(
        batch_mixture_log_prob(pre_tanh, scrambled, dead), mixture, rtol=1e-4, atol=1e-3
    )


def test_the_mixture_follows_a_two_mode_marginal_the_gaussian_spreads_over() -> None:
    """Half the states' policies near -0.6, half near +0.6 (narrow): the student's marginal has
    two modes. The batch's Gaussian puts its mass between them, so its log-density at the
    samples is lower: the Gaussian reading adds that negentropy to the advice, the mixture not."""
    gen = torch.Generator().manual_seed(2)
    b, a = 256, 2
    side = torch.where(torch.arange(b) % 2 == 0, 1.0, -1.0).view(b, 1)
    mu = (torch.atanh(torch.tensor(0.6)) * side).expand(b, a)
    policy = _policy(mu, torch.full((b, a), -3.0))
    action, log_pi, pre_tanh = squashed_sample_pre_tanh(policy, gen)
    live = torch.ones(b, 1)
    mixture = batch_mixture_log_prob(pre_tanh, policy, live)
    gaussian = batch_gaussian_log_prob(action, live)
    # the mixture is the right density here: each sample's own mode, halved (one of two modes)
    torch.testing.assert_close(mixture, log_pi - math.log(2), rtol=1e-3, atol=5e-2)
    assert float((mixture - gaussian).mean()) > 2.0  # nats of negentropy the Gaussian adds
