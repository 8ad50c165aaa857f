"""Recipes flown in a dynamics-shift scenario: the suite's datasets of shifted tasks."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.data import load, parse_dataset_id, suite
from droneoffline.data.suite.recipes import RecipeError, load_recipe, what_it_tests
from droneoffline.envs.scenarios import scenario_reference

runner = CliRunner()


def _recipe(folder: Path, kind: str, extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"hover-{kind}-v0.toml"
    path.write_text(
        f'task = "hover"\nkind = "{kind}"\nteacher = "pid:std=0.1"\nnoise = 0.1\n'
        f"episodes = 3\nseed = 7\n{extra}"
    )
    return path


def test_a_scenario_recipe_flies_in_it_and_its_dataset_makes_the_env_again(tmp_path: Path) -> None:
    folder = tmp_path / "recipes"
    _recipe(folder, "offset-payload-expert", 'scenario = "offset-payload"\n')
    _recipe(folder, "expert")  # the same teacher, noise and seeds, nominal
    made = runner.invoke(
        app,
        ["datasets", "build", "hover-offset-payload-expert-v0", "hover-expert-v0", "--recipes", str(folder)],
    )
    assert made.exit_code == 0, made.output
    shifted, nominal = parse_dataset_id("hover-offset-payload-expert-v0"), parse_dataset_id("hover-expert-v0")
    assert suite.episodes_hash(shifted) != suite.episodes_hash(nominal)  # other flights from the same seeds
    data = load(shifted)
    assert data.spec.env_spec.kwargs["scenario"] == "offset-payload"
    assert data.recover_environment().unwrapped.scenario.label == "offset-payload"
    low, high = scenario_reference("hover", "offset-payload")
    assert (data.storage.metadata["ref_min_score"], data.storage.metadata["ref_max_score"]) == (low, high)
    assert "offset-payload" in what_it_tests(load_recipe(folder / "hover-offset-payload-expert-v0.toml"))
    # the action gap branches from its states where they were flown: in the scenario (in the
    # nominal env its episodes would not replay)
    gap = runner.invoke(
        app, ["datasets", "gap", "hover-offset-payload-expert-v0", "--states", "2", "--draws", "1"]
    )
    assert gap.exit_code == 0, gap.output
    assert "teacher - data" in gap.stdout


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('scenario = "hurricane"\n', "unknown scenario 'hurricane'"),
        ('scenario = "payload+motor-lag"\n', "has no measured reference scores"),
        ('scenario = "payload"\nactions = "actions/x.npz"\n', "no 'scenario' with them"),
    ],
)
def test_a_bad_scenario_in_a_recipe_is_one_line(tmp_path: Path, extra: str, message: str) -> None:
    path = _recipe(tmp_path, "payload-expert", extra)
    with pytest.raises(RecipeError, match=r"field 'scenario'|no 'scenario'") as err:
        load_recipe(path)
    assert message in str(err.value) and str(path) in str(err.value)
