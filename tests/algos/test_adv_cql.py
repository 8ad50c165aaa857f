"""ADV-CQL against its specification (SPEC section 4), with real d3rlpy updates."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import d3rlpy
import numpy as np
import pytest
import torch
from d3rlpy.torch_utility import TorchMiniBatch

from droneoffline.algos import registry
from droneoffline.algos.torch.adv_cql import AGGREGATE_SEED, ADVCQLConfig
from droneoffline.data import collect_episodes, load, to_replay_buffer
from droneoffline.teachers import PIDTeacher, make_teacher


def _config(name: str, settings: dict[str, object] | None = None, **overrides: object) -> object:
    """The cpu preset's config, with run ``settings`` (as ``--advice-weight``) and field overrides
    (as ``--set``)."""
    return registry.get(name).make_config("cpu", settings or {}, overrides)


def _build(
    dataset: str, settings: dict[str, object] | None = None, **overrides: object
) -> tuple[d3rlpy.algos.QLearningAlgoBase, object]:
    buffer = to_replay_buffer(load(dataset))
    d3rlpy.seed(3)
    algo = _config("adv-cql", settings, **overrides).create()  # type: ignore[attr-defined]
    algo.build_with_dataset(buffer)
    return algo, buffer


def _fit(algo: d3rlpy.algos.QLearningAlgoBase, buffer: object, n: int) -> list[dict[str, float]]:
    np.random.seed(0)  # noqa: NPY002  (d3rlpy samples batches with the global RNG)
    return [algo.update(buffer.sample_transition_batch(32)) for _ in range(n)]  # type: ignore[attr-defined]


def test_with_zero_advice_weight_adv_cql_is_exactly_cql(hover_expert: str) -> None:
    buffer = to_replay_buffer(load(hover_expert))
    d3rlpy.seed(3)
    cql = _config("cql").create()  # type: ignore[attr-defined]
    cql.build_with_dataset(buffer)
    cql_losses = _fit(cql, buffer, 8)
    adv, _ = _build(hover_expert, {"advice_weight": 0.0, "conservative_teacher": 0.0})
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
    weighted, _ = _build(hover_expert, {"advice_weight": 1.0})
    weighted.attach_teacher(make_teacher("pid"))
    assert _fit(weighted, buffer, 2)[-1]["critic_loss"] != adv_losses[1]["critic_loss"]


class CountingTeacher:
    def __init__(self, inner: object) -> None:
        self.inner, self.calls, self.batch_sizes = inner, 0, []
        self.spec = getattr(inner, "spec", "")

    def act(
        self, obs: np.ndarray, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        self.calls += 1
        self.batch_sizes.append(len(obs))
        return self.inner.act(obs, deterministic, rng)  # type: ignore[attr-defined]


def _same_episodes(added: list[object], expected: list[object]) -> None:
    assert len(added) == len(expected)
    for got, want in zip(added, expected, strict=True):
        np.testing.assert_array_equal(got.actions, want.actions)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(got.observations, want.observations[:-1])  # type: ignore[attr-defined]


def test_the_teacher_is_queried_on_every_update_and_the_algorithm_aggregates_seeded_episodes(
    hover_expert: str,
) -> None:
    algo, buffer = _build(hover_expert, aggregate_every=5, aggregate_episodes=2, task="hover", advice_seed=4)
    teacher = CountingTeacher(PIDTeacher())
    algo.attach_teacher(teacher)
    algo.attach_buffer(buffer)  # type: ignore[attr-defined]
    episodes_before = len(buffer.episodes)  # type: ignore[attr-defined]
    _fit(algo, buffer, 12)
    assert teacher.calls == 12 and set(teacher.batch_sizes) == {32}
    assert algo.aggregated == 4  # type: ignore[attr-defined]  # after updates 5 and 10
    first = AGGREGATE_SEED + 1000 * 4
    _same_episodes(
        buffer.episodes[episodes_before:],  # type: ignore[attr-defined]
        collect_episodes("hover", "pid", 4, seed=first, workers=1),
    )


def test_a_plain_fit_from_python_aggregates_what_train_would(hover_expert: str) -> None:
    buffer = to_replay_buffer(load(hover_expert))
    before = len(buffer.episodes)
    config = ADVCQLConfig(
        task="hover", teacher="pid:std=0.1", aggregate_every=3, aggregate_episodes=1, batch_size=32
    )
    algo = config.create()
    algo.fit(
        buffer,
        n_steps=7,
        n_steps_per_epoch=7,
        show_progress=False,
        save_interval=10**6,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
    )
    assert algo.aggregated == 2 and algo.updates == 7
    _same_episodes(
        buffer.episodes[before:], collect_episodes("hover", "pid:std=0.1", 2, seed=AGGREGATE_SEED, workers=1)
    )


def test_adv_cql_config_defaults_are_the_cpu_presets() -> None:
    preset = registry.get("adv-cql").preset_kwargs("cpu")
    config = ADVCQLConfig()
    for key in ("aggregate_every", "aggregate_episodes", "n_action_samples", "batch_size"):
        assert getattr(config, key) == preset[key], key
    # the advice's own defaults are the first implementation's, whatever the presets' default:
    # a model saved before the advice settings existed loads as it was trained (as the update
    # path defaults to d3rlpy's, for the models saved before the fused one)
    from droneoffline.experiments.ablation_page import FIRST  # noqa: PLC0415

    assert {k: getattr(config, k) for k in FIRST} == FIRST
    assert config.update == "d3rlpy"
    assert list(config.posterior_hidden_units) == list(preset["posterior_hidden_units"])


def test_a_preset_may_hold_the_temperature_as_the_advice_weight() -> None:
    """What `temperature` means on the command line it means in a preset: the weight follows the
    learned temperature, and the run records `temperature`, not the 1.0 the config holds."""
    adv = registry.get("adv-cql")
    presets = {**adv.presets, "cpu": {**adv.presets["cpu"], "advice_weight": "temperature"}}
    changed = dataclasses.replace(adv, presets=presets)
    config = changed.make_config("cpu", {}, {})
    assert (config.advice_weight, config.advice_temperature) == (1.0, True)
    assert changed.defaults("cpu")["advice_weight"] == "temperature"
    assert changed.make_config("cpu", {"advice_weight": 0.1}, {}).advice_temperature is False
    # a number stays a number, with the flag off
    paper = dataclasses.replace(
        adv, presets={**adv.presets, "paper": {**adv.presets["paper"], "advice_weight": 0.3}}
    )
    assert (paper.make_config("paper", {}, {}).advice_weight, paper.defaults("paper")["advice_weight"]) == (
        0.3,
        0.3,
    )
    assert paper.make_config("paper", {}, {}).advice_temperature is False


def test_a_weight_the_temperature_would_override_is_refused() -> None:
    with pytest.raises(ValueError, match=r"advice_weight 0\.3 would be ignored"):
        ADVCQLConfig(advice_temperature=True, advice_weight=0.3, update="fused")
    assert ADVCQLConfig(advice_temperature=True, advice_weight=1.0, update="fused").advice_temperature


def test_compiling_the_graph_is_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="cannot compile its graph"):
        ADVCQLConfig(compile_graph=True).create()


def test_the_posterior_learns_nothing_from_terminal_rows(hover_expert: str) -> None:
    algo, buffer = _build(hover_expert)
    algo.attach_teacher(PIDTeacher())
    impl = algo._impl
    np.random.seed(2)  # noqa: NPY002
    numpy_batch = buffer.sample_transition_batch(64)  # type: ignore[attr-defined]
    batch = TorchMiniBatch.from_batch(
        numpy_batch, gamma=0.99, compute_returns_to_go=False, device=impl.device
    )
    terminal = torch.zeros_like(batch.terminals)
    terminal[::2] = 1.0
    batch = dataclasses.replace(batch, terminals=terminal)
    state = impl.random_state()
    impl.compute_advice(batch, train=False)
    loss = impl.last_advice["posterior_loss"]
    garbage = batch.next_observations.clone()
    garbage[::2] = 7.0  # what a terminal row's next observation holds must not matter
    impl.set_random_state(state)
    impl.compute_advice(dataclasses.replace(batch, next_observations=garbage, numpy_batch=None), train=False)
    assert impl.last_advice["posterior_loss"] == pytest.approx(loss, rel=1e-6)
    impl.set_random_state(state)
    impl.compute_advice(dataclasses.replace(batch, terminals=torch.zeros_like(terminal)), train=False)
    assert impl.last_advice["posterior_loss"] != pytest.approx(loss, rel=1e-6)  # they would count otherwise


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
    algo, buffer = _build(
        hover_expert, {"advice": "state", "advice_weight": 0.1}
    )  # the state reading's q_psi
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


def test_save_and_load_keep_every_weight_and_make_the_teacher_from_its_spec(
    hover_expert: str, tmp_path: Path
) -> None:
    algo, buffer = _build(hover_expert, teacher="pid")
    _fit(algo, buffer, 3)
    obs = buffer.episodes[0].observations[:16]  # type: ignore[attr-defined]
    algo.save(str(tmp_path / "m.d3"))
    loaded = d3rlpy.load_learnable(str(tmp_path / "m.d3"))
    assert isinstance(loaded.config, ADVCQLConfig) and loaded._impl.teacher.spec == make_teacher("pid").spec
    np.testing.assert_array_equal(loaded.predict(obs), algo.predict(obs))
    for name in ("posterior", "policy", "q_funcs"):
        mine, theirs = getattr(algo._impl._modules, name), getattr(loaded._impl._modules, name)
        for p, q in zip(mine.parameters(), theirs.parameters(), strict=True):
            assert torch.equal(p, q), name
    loaded.update(buffer.sample_transition_batch(32))  # type: ignore[attr-defined]

    bare, _ = _build(hover_expert)  # no teacher in the config: the spec is not made up
    bare.save(str(tmp_path / "bare.d3"))
    reloaded = d3rlpy.load_learnable(str(tmp_path / "bare.d3"))
    assert reloaded._impl.teacher is None
    with pytest.raises(RuntimeError, match="needs a teacher"):
        reloaded.update(buffer.sample_transition_batch(32))  # type: ignore[attr-defined]


def test_the_registry_and_the_algorithm_agree_on_the_advice_baselines() -> None:
    from droneoffline.algos import adv_cql as declared  # noqa: PLC0415
    from droneoffline.algos.torch import adv_cql_impl  # noqa: PLC0415

    assert declared.ADVICE_BASELINES == adv_cql_impl.ADVICE_BASELINES
    assert declared.ADVICE_DENSITIES == adv_cql_impl.ADVICE_DENSITIES
    with pytest.raises(ValueError, match="advice_density is the marginal reading's"):
        ADVCQLConfig(advice="state", advice_density="mixture", update="fused")
    assert declared.ADVICE_VARIANTS == adv_cql_impl.ADVICE
    with pytest.raises(ValueError, match="advice_baseline 'median' is not one of: none, batch-mean"):
        ADVCQLConfig(advice_baseline="median")
