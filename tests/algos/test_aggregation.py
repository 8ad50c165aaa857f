"""Aggregation as a setting of BC and CQL: off, they are d3rlpy's; on, they add ADV-CQL's episodes."""

from __future__ import annotations

import json
from pathlib import Path

import d3rlpy
import numpy as np
import torch
from typer.testing import CliRunner

from droneoffline.algos import registry
from droneoffline.algos.torch.aggregation import AGGREGATE_SEED
from droneoffline.cli import app
from droneoffline.data import collect_episodes, load, to_replay_buffer
from droneoffline.runs import RunConfig

runner = CliRunner()


def _fit(config: object, dataset: str, n: int) -> tuple[object, object]:
    buffer = to_replay_buffer(load(dataset))
    d3rlpy.seed(5)
    algo = config.create()  # type: ignore[attr-defined]
    algo.build_with_dataset(buffer)
    if hasattr(algo, "attach_buffer"):
        algo.attach_buffer(buffer)
    np.random.seed(1)  # noqa: NPY002  (d3rlpy samples batches with the global RNG)
    for _ in range(n):
        algo.update(buffer.sample_transition_batch(32))
    return algo, buffer


def _same_weights(a: object, b: object) -> None:
    modules_a, modules_b = vars(a._impl.modules), vars(b._impl.modules)  # type: ignore[attr-defined]
    nets = [k for k, v in modules_a.items() if isinstance(v, torch.nn.Module)]
    assert nets
    for name in nets:
        for p, q in zip(modules_a[name].parameters(), modules_b[name].parameters(), strict=True):
            assert torch.equal(p, q), name


def test_bc_and_cql_without_aggregation_are_d3rlpys_update_for_update(hover_expert: str) -> None:
    # on d3rlpy's update path, bit for bit (the fused path's own test allows float rounding)
    for name, stock, path in (
        ("bc", d3rlpy.algos.BCConfig, {}),
        ("cql", d3rlpy.algos.CQLConfig, {"update": "d3rlpy"}),
    ):
        ours = registry.get(name).make_config("cpu", {}, {"batch_size": 32, **path})
        assert ours.aggregate_every == 0
        fields = {k: getattr(ours, k) for k in stock.__dataclass_fields__}  # every stock field, ours
        theirs = stock(**fields)
        mine, _ = _fit(ours, hover_expert, 6)
        plain, _ = _fit(theirs, hover_expert, 6)
        _same_weights(mine, plain)


def test_cql_with_aggregation_is_adv_cql_at_advice_weight_zero(hover_expert: str) -> None:
    common = {"batch_size": 32, "aggregate_every": 4, "aggregate_episodes": 1, "task": "hover"}
    cql = registry.get("cql").make_config("cpu", {}, {**common, "teacher": "pid", "aggregate_seed": 2})
    adv = registry.get("adv-cql").make_config(
        "cpu",
        {},
        {**common, "teacher": "pid", "advice_seed": 2, "advice_weight": 0.0, "advice_temperature": False},
    )
    a, buffer_a = _fit(cql, hover_expert, 9)
    b, _ = _fit(adv, hover_expert, 9)
    assert a.aggregated == b.aggregated == 2  # type: ignore[attr-defined]
    _same_weights_of = [
        (a._impl._modules.q_funcs, b._impl._modules.q_funcs),
        (a._impl._modules.policy, b._impl._modules.policy),
    ]  # type: ignore[attr-defined]
    for x, y in _same_weights_of:
        for p, q in zip(x.parameters(), y.parameters(), strict=True):
            assert torch.equal(p, q)
    added = buffer_a.episodes[-2:]  # type: ignore[attr-defined]
    expected = collect_episodes("hover", "pid", 2, seed=AGGREGATE_SEED + 2000, workers=1)
    for got, want in zip(added, expected, strict=True):
        np.testing.assert_array_equal(got.actions, want.actions)


def test_bc_and_cql_take_the_aggregation_settings_and_plain_runs_keep_their_configs(
    hover_expert: str, tmp_path: Path
) -> None:
    # (exact resume of an aggregating BC run: tests/algos/test_train.py)
    for algo in ("bc", "cql"):
        plain = RunConfig.resolve(algo, hover_expert)
        assert plain.settings["aggregate_every"] == 0 and plain.settings["teacher"] == ""
        # a teacher given to every algorithm of a sweep changes nothing where it is not used
        given = RunConfig.resolve(
            algo, hover_expert, settings={"teacher": "pid:std=0.2", "aggregate_from": "dataset"}
        )
        assert given.settings == plain.settings
        # an older config.json, made before BC and CQL could aggregate, reads as the same run
        aggregation = {"teacher", "aggregate_every", "aggregate_episodes", "aggregate_from"}
        old = {k: v for k, v in plain.to_json().items() if k not in aggregation}
        assert RunConfig.from_json(old).describe() == plain.describe()
    result = runner.invoke(
        app,
        [
            *("train", "--algo", "bc", "--dataset", hover_expert, "--steps", "8", "--eval-every", "0"),
            *("--aggregate-every", "4", "--aggregate-episodes", "1", "--out", str(tmp_path / "run")),
        ],
    )
    assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "run/config.json").read_text())
    assert config["aggregate_every"] == 4 and config["teacher"] == "pid:std=0.1"
    assert json.loads((tmp_path / "run/state.json").read_text())["aggregated_episodes"] == 2
