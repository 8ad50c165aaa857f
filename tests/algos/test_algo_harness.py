"""One harness every algorithm passes: build, fit a few updates, save, load, predict."""

from __future__ import annotations

from pathlib import Path

import d3rlpy
import numpy as np
import pytest
import torch
from conftest import make_dataset

from droneoffline.algos import registry
from droneoffline.data import load, to_replay_buffer
from droneoffline.runs import RunConfig
from droneoffline.train import build_algo, build_for


@pytest.mark.parametrize("algo_name", registry.names(offline=True))
def test_fit_save_load_predict(algo_name: str, tmp_path: Path) -> None:
    hover_expert = make_dataset("hover-expert-v0", episodes=10)
    cfg = RunConfig.resolve(algo_name, hover_expert, steps=5)
    buffer = to_replay_buffer(load(hover_expert))
    d3rlpy.seed(0)
    algo = build_algo(cfg)
    build_for(algo, buffer)
    before = algo.predict(buffer.episodes[0].observations[:8])
    for _ in range(5):
        losses = algo.update(buffer.sample_transition_batch(32))
        assert losses and all(np.isfinite(v) for v in losses.values())
    after = algo.predict(buffer.episodes[0].observations[:8])
    assert after.shape == (8, 4) and np.abs(after).max() <= 1.0
    assert not np.array_equal(before, after)  # the updates changed the policy

    path = tmp_path / "model.d3"
    algo.save(str(path))
    loaded = d3rlpy.load_learnable(str(path))
    assert type(loaded) is type(algo)
    for name, module in vars(algo.impl.modules).items():
        if isinstance(module, torch.nn.Module):
            for p, q in zip(
                module.parameters(), getattr(loaded.impl.modules, name).parameters(), strict=True
            ):
                assert torch.equal(p, q), name
    np.testing.assert_array_equal(loaded.predict(buffer.episodes[0].observations[:8]), after)
    loaded.update(buffer.sample_transition_batch(32))  # a loaded model goes on training
