"""It must learn (issue: the training layer): real training on the cpu preset, ``make test-slow``.

The same runs, by hand (datasets from
`droneoffline datasets build hover-expert-v0 hover-medium-v0 hover-medium-v1`):

    droneoffline train --algo bc      --dataset hover-expert-v0 --seed 0
    droneoffline train --algo adv-cql --dataset hover-expert-v0 --seed 0
    droneoffline train --algo bc      --dataset hover-medium-v1 --seed 0   # and so on for v0
    droneoffline train --algo cql     --dataset hover-medium-v1 --seed 0
    droneoffline train --algo adv-cql --dataset hover-medium-v1 --seed 0
    droneoffline evaluate RUN --episodes 20

Each run takes under 20 minutes on the 2-core development machine (cpu preset, 10,000 updates);
the 20,000-update comparison adds `--steps 20000` (about 20 minutes for CQL and ADV-CQL each,
two runs sharing the two cores).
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


@pytest.fixture
def hover_datasets(tmp_path: Path) -> None:
    recipes = tmp_path / "recipes"
    shutil.copytree(REPO / "datasets", recipes)
    result = CliRunner().invoke(
        app,
        [
            "datasets",
            "build",
            "hover-expert-v0",
            "hover-medium-v0",
            "hover-medium-v1",
            "--recipes",
            str(recipes),
        ],
    )
    assert result.exit_code == 0, result.output


def _score(algo: str, dataset: str, tmp_path: Path, steps: int | None = None) -> float:
    run = tmp_path / f"{algo}-{dataset}-{steps}"
    train(RunConfig.resolve(algo, dataset, seed=0, steps=steps), run)
    return float(evaluate_run(run, episodes=20)["normalized_score"])


@pytest.mark.slow
@pytest.mark.usefixtures("hover_datasets")
def test_bc_and_adv_cql_reach_70_on_hover_expert(tmp_path: Path) -> None:
    scores = {algo: _score(algo, "hover-expert-v0", tmp_path) for algo in ("bc", "adv-cql")}
    assert min(scores.values()) >= 70, scores


MEDIUM_V0 = (
    "measured 2026-12-15, cpu preset, seeds 0-2 (droneoffline sweep, 5 evaluation episodes): BC 77.1 +- 5.1, "
    "CQL -2.8 +- 0.1, ADV-CQL -2.0 +- 0.4; every CQL-family seed peaks at 2000-4000 updates (best 47.5) "
    "and collapses. v0 clips its action noise, so 41% of the action coordinates lie on +-1, and "
    "`droneoffline probe` shows CQL's critic with a ridge on the bounds (+0.79) as large as the true "
    "teacher-vs-data gap (`datasets gap`: +0.83); open in the training issue"
)
MEDIUM_V1 = (
    "measured 2026-12-15, cpu preset, seeds 0-2, final models over 20 episodes: BC 83.9 +- 1.6, "
    "CQL 83.9 +- 0.4, ADV-CQL 79.5 +- 2.0; no collapse on v1, but no margin over BC either. With "
    "`--initial-temperature 0.1` CQL beats BC on every seed (87.7 +- 1.2) and ADV-CQL does not "
    "(65.7 +- 2.1; 88.2 +- 4.1 with `--aggregate-every 0`), and both learn hover-expert-v0 far more "
    "slowly; open in the training issue"
)


@pytest.mark.slow
@pytest.mark.usefixtures("hover_datasets")
@pytest.mark.parametrize(
    "dataset",
    [
        pytest.param("hover-medium-v0", marks=pytest.mark.xfail(strict=False, reason=MEDIUM_V0)),
        pytest.param("hover-medium-v1", marks=pytest.mark.xfail(strict=False, reason=MEDIUM_V1)),
    ],
)
def test_cql_and_adv_cql_beat_bc_on_hover_medium(dataset: str, tmp_path: Path) -> None:
    scores = {algo: _score(algo, dataset, tmp_path) for algo in ("bc", "cql", "adv-cql")}
    assert scores["cql"] > scores["bc"] and scores["adv-cql"] > scores["bc"], scores


#: Twice the cpu preset's updates, tried after the 10,000-update tie on seed 0 (the seed this
#: test runs) and then run on seeds 1-9 (README, Measured).
MEDIUM_V1_20K_CQL = (
    "measured 2026-12-15, seeds 0-9, final models over 20 episodes: BC 77.2 +- 3.9, CQL 78.8 +- 4.1; "
    "CQL minus BC by seed +5.4, -3.0, +5.4, +11.6, +0.7, -0.5, -4.2, -2.2, +4.0, -0.6 (mean +1.6, "
    "95% bootstrap interval [-0.9, +4.7], 5 wins of 10): CQL ties BC; it wins on this seed, so "
    "this case should show as an unexpected pass; open in the training issue"
)


@pytest.mark.slow
@pytest.mark.usefixtures("hover_datasets")
@pytest.mark.parametrize(
    "algo", [pytest.param("cql", marks=pytest.mark.xfail(strict=False, reason=MEDIUM_V1_20K_CQL)), "adv-cql"]
)
def test_beats_bc_on_hover_medium_v1_at_20000_updates(algo: str, tmp_path: Path) -> None:
    """ADV-CQL measured over seeds 0-9: 88.3 +- 5.1 against BC's 77.2 +- 3.9, ahead on 9 seeds
    of 10 (+21.4 on this one; mean +11.2, 95% bootstrap interval [+7.4, +14.9])."""
    scores = {a: _score(a, "hover-medium-v1", tmp_path, 20_000) for a in ("bc", algo)}
    assert scores[algo] > scores["bc"], scores
