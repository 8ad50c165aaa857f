"""The fused CQL-family update computes d3rlpy's losses and gradients (float32 rounding apart)."""

from __future__ import annotations

from typing import Any

import d3rlpy
import numpy as np
import pytest
import torch

from droneoffline.algos import registry
from droneoffline.algos.torch.critic_ensemble import CriticEnsemble
from droneoffline.batches import TransitionSampler
from droneoffline.data import load, to_replay_buffer

CASES = {
    "cql": ("cql", {}),
    "cql-soft-backup": ("cql", {"soft_q_backup": True}),
    "cql-fixed-weight": ("cql", {"alpha_learning_rate": 0.0}),
    # d3rlpy's update path runs the first implementation's advice alone (the state reading at a
    # fixed weight), so the two paths are compared there
    "adv-cql-state": (
        "adv-cql",
        {
            "teacher": "pid:std=0.1",
            "task": "hover",
            "advice": "state",
            "advice_weight": 0.1,
            "advice_temperature": False,
        },
    ),
}
#: ADV-CQL at its preset's advice (the ablation's pick), for the fused paths compared with each other
ADV_DEFAULT = {"teacher": "pid:std=0.1", "task": "hover"}


def _build(name: str, update: str, dataset: str, **extra: Any) -> tuple[Any, Any]:
    config = registry.get(name).make_config("cpu", {}, {"batch_size": 64, "update": update, **extra})
    buffer = to_replay_buffer(load(dataset))
    d3rlpy.seed(9)
    algo = config.create()
    algo.build_with_dataset(buffer)
    return algo, buffer


def _recording_grads(algo: Any) -> dict[str, list[torch.Tensor]]:
    """Wrap the critic's and the actor's optimiser steps to keep the gradients they apply."""
    modules = algo._impl._modules
    seen: dict[str, list[torch.Tensor]] = {}
    for name, optim, params in (
        ("critic", modules.critic_optim, modules.q_funcs.parameters),
        ("actor", modules.actor_optim, modules.policy.parameters),
    ):
        step = optim.step

        def recorded(name: str = name, step: Any = step, params: Any = params) -> None:
            seen[name] = [p.grad.detach().clone() for p in params()]
            step()

        optim.step = recorded
    return seen


def _weights(algo: Any) -> list[torch.Tensor]:
    modules = algo._impl._modules
    return [
        p.detach().clone()
        for m in (modules.q_funcs, modules.targ_q_funcs, modules.policy)
        for p in m.parameters()
    ]


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_one_update_gives_d3rlpys_losses_and_gradients(hover_expert: str, case: str) -> None:
    name, extra = CASES[case]
    ours, buffer = _build(name, "fused", hover_expert, **extra)
    theirs, _ = _build(name, "d3rlpy", hover_expert, **extra)
    for a, b in zip(_weights(ours), _weights(theirs), strict=True):
        assert torch.equal(a, b)  # built from the same seed
    grads = {"fused": _recording_grads(ours), "d3rlpy": _recording_grads(theirs)}
    targets = {
        name: [p.detach().clone() for p in algo._impl._modules.targ_q_funcs.parameters()]
        for name, algo in (("fused", ours), ("d3rlpy", theirs))
    }
    np.random.seed(0)  # noqa: NPY002
    batch = buffer.sample_transition_batch(64)
    torch.manual_seed(1)
    losses_ours = ours.update(batch)
    torch.manual_seed(1)
    losses_theirs = theirs.update(batch)
    assert losses_ours.keys() == losses_theirs.keys()
    for key, value in losses_theirs.items():
        assert losses_ours[key] == pytest.approx(value, rel=1e-5, abs=1e-5), key
    for part in ("critic", "actor"):
        for g_ours, g_theirs in zip(grads["fused"][part], grads["d3rlpy"][part], strict=True):
            torch.testing.assert_close(g_ours, g_theirs, rtol=1e-4, atol=1e-6)
    # and where the step left every network; the target critics move by tau times the critics'
    # step, too little for the weights' tolerance, so their moves are compared
    for w_ours, w_theirs in zip(_weights(ours), _weights(theirs), strict=True):
        torch.testing.assert_close(w_ours, w_theirs, rtol=1e-4, atol=1e-6)
    moves = {}
    for name, algo in (("fused", ours), ("d3rlpy", theirs)):
        after = [p.detach() for p in algo._impl._modules.targ_q_funcs.parameters()]
        moves[name] = torch.cat([(a - b).flatten() for a, b in zip(after, targets[name], strict=True)])
    assert float(moves["d3rlpy"].abs().max()) > 1e-7  # the soft update moved them
    torch.testing.assert_close(moves["fused"], moves["d3rlpy"], rtol=1e-2, atol=1e-7)


@pytest.mark.parametrize("case", ["cql", "adv-cql-state"])
def test_two_hundred_updates_from_one_seed_end_where_d3rlpys_do(hover_expert: str, case: str) -> None:
    # Adam turns the last bits of a gradient near zero into a step of lr either way, so single
    # weights drift apart: what must agree is where the networks went, and what they do
    name, extra = CASES[case]
    ends = {}
    for update in ("fused", "d3rlpy"):
        algo, buffer = _build(name, update, hover_expert, **extra)
        start = _weights(algo)
        sampler = TransitionSampler(buffer)
        np.random.seed(3)  # noqa: NPY002
        torch.manual_seed(3)
        losses = [algo.update(sampler.sample(64)) for _ in range(200)]
        obs = np.concatenate([ep.observations for ep in buffer.episodes])[::5]
        ends[update] = (start, _weights(algo), losses[-1], algo.predict(obs))
    start, fused, fused_losses, fused_actions = ends["fused"]
    _, theirs, their_losses, their_actions = ends["d3rlpy"]
    apart = sum(float((a - b).pow(2).sum()) for a, b in zip(fused, theirs, strict=True)) ** 0.5
    moved = sum(float((b - s).pow(2).sum()) for b, s in zip(theirs, start, strict=True)) ** 0.5
    assert apart < 0.01 * moved
    assert float(np.abs(fused_actions - their_actions).max()) < 5e-3
    for key, value in their_losses.items():
        assert fused_losses[key] == pytest.approx(value, rel=1e-3, abs=1e-3), key


def test_the_ensemble_reads_every_critic_as_d3rlpy_evaluates_it(hover_expert: str) -> None:
    algo, _ = _build("cql", "fused", hover_expert)
    q_funcs = algo._impl._modules.q_funcs
    ensemble = CriticEnsemble(q_funcs, 24)
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(16, 24, generator=gen)
    actions = torch.rand(16, 5, 4, generator=gen) * 2 - 1
    values = ensemble.values(obs, actions)
    for e, q in enumerate(q_funcs):
        expected = q(obs.repeat_interleave(5, dim=0), actions.reshape(-1, 4)).q_value.view(16, 5)
        torch.testing.assert_close(values[e], expected, rtol=1e-5, atol=1e-5)
    frozen = ensemble.values(obs, actions.requires_grad_(), frozen=True)
    frozen.sum().backward()
    assert actions.grad is not None and all(p.grad is None for p in q_funcs.parameters())


def test_a_saved_fused_model_loads_and_resumes_on_its_own_path(hover_expert: str, tmp_path: Any) -> None:
    algo, buffer = _build("cql", "fused", hover_expert)
    np.random.seed(0)  # noqa: NPY002
    algo.update(buffer.sample_transition_batch(64))
    algo.save(str(tmp_path / "model.d3"))
    loaded = d3rlpy.load_learnable(str(tmp_path / "model.d3"))
    assert loaded.config.update == "fused" and loaded._impl.fused
    for a, b in zip(_weights(algo), _weights(loaded), strict=True):
        assert torch.equal(a, b)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cql", "adv-cql"])
def test_the_compiled_critic_pass_gives_the_fused_updates_losses(hover_expert: str, name: str) -> None:
    """``update="fused-compiled"`` (torch.compile of the critics' pass; about a minute to compile
    here) computes what the fused update computes: the same losses and gradients, float32 apart."""
    extra = ADV_DEFAULT if name == "adv-cql" else {}
    ours, buffer = _build(name, "fused-compiled", hover_expert, **extra)
    theirs, _ = _build(name, "fused", hover_expert, **extra)
    grads = {"compiled": _recording_grads(ours), "fused": _recording_grads(theirs)}
    from torch._dynamo.utils import counters  # noqa: PLC0415  (torch.compile's own count)

    graphs = []
    for step in range(3):  # the first call compiles; the later ones run the compiled graphs
        np.random.seed(step)  # noqa: NPY002
        batch = buffer.sample_transition_batch(64)
        torch.manual_seed(step)
        losses_ours = ours.update(batch)
        torch.manual_seed(step)
        losses_theirs = theirs.update(batch)
        for key, value in losses_theirs.items():
            assert losses_ours[key] == pytest.approx(value, rel=1e-4, abs=1e-4), (step, key)
        for part in ("critic", "actor"):
            for g_ours, g_theirs in zip(grads["compiled"][part], grads["fused"][part], strict=True):
                torch.testing.assert_close(g_ours, g_theirs, rtol=1e-3, atol=1e-5)
        graphs.append(counters["stats"]["unique_graphs"])
    # the pass is compiled (graphs were made) once: the later updates made no new ones
    assert graphs[0] > 0 and graphs[1] == graphs[2] == graphs[0]
