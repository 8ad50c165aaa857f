"""It must learn: real training on the cpu preset, ``make test-slow``.

The claims about the medium data (which algorithm beats which, by how much) are measured
over many seeds and reported in the docs (docs/measurements.md), from committed runs; a
single live seed cannot decide them. What a single run can show is that the training
pipeline learns: BC and ADV-CQL fly the hover expert data well. This test runs seed 3, not
seed 0, on which the cpu preset's settings were first tried. By hand:

    droneoffline datasets build hover-expert-v0
    droneoffline train --algo bc      --dataset hover-expert-v0 --seed 3
    droneoffline train --algo adv-cql --dataset hover-expert-v0 --seed 3
    droneoffline evaluate RUN --episodes 20

BC takes about a minute and ADV-CQL about 10 minutes on one core of the development machine.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.evaluate import evaluate_run
from droneoffline.runs import RunConfig
from droneoffline.train import train

REPO = Path(__file__).resolve().parents[1]
SEED = 3


@pytest.fixture
def hover_expert_data(tmp_path: Path) -> None:
    recipes = tmp_path / "recipes"
    shutil.copytree(REPO / "datasets", recipes)
    result = CliRunner().invoke(app, ["datasets", "build", "hover-expert-v0", "--recipes", str(recipes)])
    assert result.exit_code == 0, result.output


@pytest.mark.slow
@pytest.mark.usefixtures("hover_expert_data")
@pytest.mark.parametrize("algo", ["bc", "adv-cql"])
def test_bc_and_adv_cql_reach_70_on_hover_expert(algo: str, tmp_path: Path) -> None:
    run = tmp_path / algo
    train(RunConfig.resolve(algo, "hover-expert-v0", seed=SEED), run)
    score = float(evaluate_run(run, episodes=20)["normalized_score"])
    assert score >= 70, score
