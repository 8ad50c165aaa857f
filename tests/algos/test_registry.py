"""The algorithm registry: one declaration gives an algorithm train, sweep, results and algos show."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import make_dataset
from typer.testing import CliRunner

from droneoffline.algos import registry
from droneoffline.algos.registry import Algorithm, Setting
from droneoffline.cli import build_app
from droneoffline.runs import RunConfig

runner = CliRunner()


@pytest.fixture
def toy() -> Iterator[Algorithm]:
    """A toy algorithm: a registry entry around d3rlpy's BC config, with a setting of its own."""
    algorithm = registry.register(
        Algorithm(
            name="toy-bc",
            summary="a toy: BC under another name",
            config="d3rlpy.algos:BCConfig",
            presets={
                "cpu": {"hidden_units": (32,), "batch_size": 16, "learning_rate": 3e-3},
                "paper": {"hidden_units": (64,), "batch_size": 64, "learning_rate": 1e-3},
            },
            encoders=("encoder_factory",),
            settings=(
                Setting("toy_rate", float, "The toy's learning rate.", field="learning_rate", min=0.0),
            ),
        )
    )
    yield algorithm
    registry.unregister("toy-bc")


def test_a_toy_algorithm_gets_train_sweep_results_and_algos_show(toy: Algorithm, tmp_path: Path) -> None:
    app = build_app()
    make_dataset("hover-medium-v0", episodes=2)
    run = tmp_path / "run"
    args = ["train", "--algo", "toy-bc", "--dataset", "hover-medium-v0", "--steps", "4"]
    result = runner.invoke(
        app, [*args, "--eval-every", "2", "--eval-episodes", "1", "--toy-rate", "0.01", "--out", str(run)]
    )
    assert result.exit_code == 0, result.output
    saved = json.loads((run / "config.json").read_text())
    assert saved["algo"] == "toy-bc" and saved["toy_rate"] == 0.01
    cfg = RunConfig.from_json(saved)
    assert cfg.algo_config().learning_rate == 0.01 and cfg.algo_config().batch_size == 16

    out = tmp_path / "sweep"
    sweep = ["sweep", "--tasks", "hover", "--dataset-kind", "medium", "--algos", "toy-bc", "--seeds", "0,1"]
    sweep += ["--steps", "2"]
    sweep += ["--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1", "--num-cpus", "1"]
    sweep += ["--out", str(out)]
    swept = runner.invoke(app, [*sweep, "--toy-rate", "0.02"])
    assert swept.exit_code == 0, swept.output
    rows = [
        json.loads(line) for line in runner.invoke(app, ["results", str(out), "--json"]).stdout.splitlines()
    ]
    assert [(r["algo"], r["seeds"]) for r in rows] == [("toy-bc", 2)]
    again = runner.invoke(
        app,
        [*sweep[:7], "--seeds", "0", "--steps", "2", "--out", str(out)],
    )
    assert again.exit_code == 2 and "toy_rate=0.02 (this sweep: 0.003)" in again.stderr

    shown = runner.invoke(app, ["algos", "show", "toy-bc", "--json"])
    info = json.loads(shown.stdout)
    assert info["settings"][0]["defaults"] == {"cpu": 0.003, "paper": 0.001}
    assert "learning_rate" not in dict(info["settable"]) and "gamma" in dict(info["settable"])
    listed = runner.invoke(app, ["algos", "list"]).stdout
    assert "toy-bc" in listed and "--toy-rate" in listed


def test_every_algorithm_lists_its_settings_with_defaults_per_preset() -> None:
    app = build_app()
    result = runner.invoke(app, ["algos", "show", "adv-cql"])
    assert result.exit_code == 0, result.output
    lines = {line.split()[0]: line.split() for line in result.stdout.splitlines() if line.startswith("  --")}
    assert lines["--action-samples"][1:4] == ["4", "4", "10"]  # cpu, long, paper
    assert lines["--aggregate-every"][1:4] == ["2000", "10000", "10000"]
    updates = next(line.split()[1:] for line in result.stdout.splitlines() if line.startswith("  updates  "))
    assert updates == ["10,000", "100,000", "200,000"]
    names = [
        json.loads(line)["algo"]
        for line in runner.invoke(app, ["algos", "list", "--json"]).stdout.splitlines()
    ]
    assert names == ["bc", "bc-10", "cql", "exp-cql", "adv-cql", "td3+bc", "iql", "sac"]
    unknown = runner.invoke(app, ["algos", "show", "iqll"])
    assert unknown.exit_code == 2 and "unknown algo 'iqll'" in unknown.stderr


def test_settings_reach_only_the_algorithms_that_declare_them(tmp_path: Path) -> None:
    make_dataset("hover-expert-v0", episodes=1)
    bc = RunConfig.resolve("bc", "hover-expert-v0", settings={"advice_weight": 0.3, "action_samples": 2})
    assert set(bc.settings) == {"teacher", "aggregate_every", "aggregate_episodes", "aggregate_from"}
    assert "advice_weight" not in bc.to_json() and "action_samples" not in bc.to_json()
    adv = RunConfig.resolve("adv-cql", "hover-expert-v0", settings={"advice_weight": 0.3})
    assert adv.settings["advice_weight"] == 0.3 and adv.algo_config().advice_weight == 0.3
    assert adv.settings["teacher"] == "pid:std=0.1"  # the dataset's, when none is given
    assert RunConfig.from_json(adv.to_json()) == adv
