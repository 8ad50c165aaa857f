"""ADV-CQL against its specification (SPEC section 4), with real d3rlpy updates."""

from __future__ import annotations

from pathlib import Path

import d3rlpy
import numpy as np
import pytest
import torch
from d3rlpy.torch_utility import TorchMiniBatch

from droneoffline.algos import ADVCQLConfig, algo_config, get_preset
from droneoffline.data import collect_episodes, load, to_replay_buffer
from droneoffline.teachers import PIDTeacher, make_teacher

SMALL = get_preset("cpu")


def _build(dataset: str, **overrides: object) -> tuple[d3rlpy.algos.QLearningAlgoBase, object]:
    buffer = to_replay_buffer(load(dataset))
    d3rlpy.seed(3)
    algo = algo_config("adv-cql", SMALL, **overrides).create()
    algo.build_with_dataset(buffer)
    return algo, buffer


def _fit(algo: d3rlpy.algos.QLearningAlgoBase, buffer: object, n: int) -> list[dict[str, float]]:
    np.random.seed(0)  # noqa: NPY002  (d3rlpy samples batches with the global RNG)
    return [algo.update(buffer.sample_transition_batch(32)) for _ in range(n)]  # type: ignore[attr-defined]


def test_with_zero_advice_weight_adv_cql_is_exactly_cql(hover_expert: str) -> None:
    buffer = to_replay_buffer(load(hover_expert))
    d3rlpy.seed(3)
    cql = algo_config("cql", SMALL).create()
    cql.build_with_dataset(buffer)
    cql_losses = _fit(cql, buffer, 8)
    adv, _ = _build(hover_expert, advice_weight=0.0)
    adv.attach_teacher(make_teacher("pid"))
    adv_losses = _fit(adv, buffer, 8)
    for a, b in zip(cql_losses, adv_losses, strict=True):
        assert {k: a[k] for k in a} == {k: b[k] for k in a}
    assert adv_losses[-1]["r_int"] != 0.0  # the advice was computed, with weight 0
    for name in ("q_funcs", "policy"):
        for p, q in zip(
            getattr(cql._impl._modules, name).parameters(),
            getattr(adv._impl._modules, name).parameters(),
            strict=True,
        ):
            assert torch.equal(p, q)
    weighted, _ = _build(hover_expert, advice_weight=1.0)
    weighted.attach_teacher(make_teacher("pid"))
    assert _fit(weighted, buffer, 2)[-1]["critic_loss"] != adv_losses[1]["critic_loss"]


class CountingTeacher:
    def __init__(self, inner: object) -> None:
        self.inner, self.calls, self.batch_sizes = inner, 0, []

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        self.calls += 1
        self.batch_sizes.append(len(obs))
        return self.inner.act(obs, deterministic, rng)  # type: ignore[attr-defined]


def test_the_teacher_is_queried_on_every_update_and_aggregation_is_exact(hover_expert: str) -> None:
    algo, buffer = _build(hover_expert, aggregate_every=5, aggregate_episodes=2)
    teacher = CountingTeacher(PIDTeacher())
    algo.attach_teacher(teacher)
    added: list[int] = []

    def aggregator(n: int) -> None:
        added.append(n)
        for ep in collect_episodes("hover", "pid", n, seed=100 + len(added), workers=1):
            buffer.append_episode(
                d3rlpy.dataset.components.Episode(  # type: ignore[attr-defined]
                    observations=ep.observations[:-1],
                    actions=ep.actions,
                    rewards=ep.rewards[:, None].astype(np.float32),
                    terminated=bool(ep.terminations[-1]),
                )
            )

    algo.attach_aggregator(aggregator)
    episodes_before = len(buffer.episodes)  # type: ignore[attr-defined]
    _fit(algo, buffer, 12)
    assert teacher.calls == 12 and set(teacher.batch_sizes) == {32}
    assert added == [2, 2]  # after updates 5 and 10
    assert len(buffer.episodes) == episodes_before + 4  # type: ignore[attr-defined]


class PolicyMeanTeacher:
    """A teacher whose actions are the learner's own mean actions: the learner acts like it."""

    def __init__(self, algo: object) -> None:
        self.algo = algo

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        return self.algo.predict(obs)  # type: ignore[attr-defined]


def test_advice_is_larger_where_the_learner_acts_like_the_teacher(hover_expert: str) -> None:
    """r_int on the same transitions, for teacher actions the learner's match and for ones they do not.

    q_psi is first trained while the teacher's actions are the learner's own mean actions;
    then r_int is evaluated (without training) once with those and once with the PID's
    actions, which the untrained learner does not follow.
    """
    algo, buffer = _build(hover_expert)
    impl = algo._impl
    logstd = impl._modules.policy._logstd
    with torch.no_grad():  # a near-deterministic learner: std 0.05 everywhere
        logstd.weight.zero_()
        logstd.bias.fill_(-3.0)
    matching = PolicyMeanTeacher(algo)
    algo.attach_teacher(matching)
    np.random.seed(1)  # noqa: NPY002  (d3rlpy samples batches with the global RNG)

    def batch(size: int) -> TorchMiniBatch:
        numpy_batch = buffer.sample_transition_batch(size)  # type: ignore[attr-defined]
        return TorchMiniBatch.from_batch(
            numpy_batch, gamma=0.99, compute_returns_to_go=False, device=impl.device
        )

    for _ in range(150):
        impl.compute_advice(batch(64))
    test = batch(512)
    r_match = impl.compute_advice(test, train=False)
    algo.attach_teacher(PIDTeacher())
    r_mismatch = impl.compute_advice(test, train=False)
    assert float(r_match.mean()) > float(r_mismatch.mean()) + 1.0, (r_match.mean(), r_mismatch.mean())
    assert (r_match > r_mismatch).float().mean() > 0.5  # for most transitions, not only on average


def test_save_load_reattach_gives_the_same_predictions(hover_expert: str, tmp_path: Path) -> None:
    algo, buffer = _build(hover_expert)
    algo.attach_teacher(make_teacher("pid"))
    _fit(algo, buffer, 3)
    obs = buffer.episodes[0].observations[:16]  # type: ignore[attr-defined]
    algo.save(str(tmp_path / "m.d3"))
    loaded = d3rlpy.load_learnable(str(tmp_path / "m.d3"))
    assert isinstance(loaded.config, ADVCQLConfig) and loaded._impl.teacher is None  # not pickled
    np.testing.assert_array_equal(loaded.predict(obs), algo.predict(obs))
    with pytest.raises(RuntimeError, match="needs a teacher"):
        loaded.update(buffer.sample_transition_batch(32))  # type: ignore[attr-defined]
    loaded.attach_teacher(make_teacher("pid"))
    loaded.update(buffer.sample_transition_batch(32))  # type: ignore[attr-defined]
    for p, q in zip(
        loaded._impl._modules.posterior.parameters(), algo._impl._modules.posterior.parameters(), strict=True
    ):
        assert p.shape == q.shape
