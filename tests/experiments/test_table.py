"""The reference-table plan: its cells' finished seeds on the results page, and bad plans refused."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.plots import ResultsError, find_runs
from droneoffline.experiments.table import Column, coverage, load_plan
from droneoffline.runs import RunConfig
from droneoffline.train import train

runner = CliRunner()

PLAN = """
seeds = [0, 1, 2]
[[group]]
datasets = ["hover-expert-v0"]
algos = ["bc", "td3+bc"]
"""


def test_the_page_opens_with_each_cells_finished_seeds(hover_expert: str, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    short = dict(steps=4, eval_every=2, eval_episodes=1)
    for seed in (0, 1):
        cfg = RunConfig.resolve("bc", hover_expert, seed=seed, **short)  # type: ignore[arg-type]
        train(cfg, runs / hover_expert / "bc" / f"seed-{seed}")
    # another batch size is not the table's BC: it counts nowhere
    odd = RunConfig.resolve("bc", hover_expert, seed=2, overrides={"batch_size": 64}, **short)  # type: ignore[arg-type]
    train(odd, runs / "odd" / "bc" / "seed-2")
    plan_file = tmp_path / "table.toml"
    plan_file.write_text(PLAN)
    plan = load_plan(plan_file)
    found = coverage(plan, find_runs(runs))
    assert sorted(r.seed for r in found[("hover-expert-v0", Column("bc"))]) == [0, 1]
    assert found[("hover-expert-v0", Column("td3+bc"))] == []

    page = tmp_path / "page" / "results.md"
    made = runner.invoke(app, ["report", str(runs), "--out", str(page), "--table", str(plan_file)])
    assert made.exit_code == 0, made.output
    text = page.read_text()
    assert "| dataset | bc | td3+bc |" in text and "| hover-expert-v0 | 2/3 | 0/3 |" in text
    assert "0 of 2 cells are complete; 4 runs are left" in text
    assert "(none finished yet of td3+bc)" in text
    assert text.index("## The reference table") < text.index("## Results")


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        ('seeds = [0]\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["dqn"]\n', "unknown algo"),
        ("seeds = []\n", "`seeds` must be a list"),
        ("seeds = [0, 1]\n", "no [[group]]"),
        ('seeds = [0]\n[[group]]\ndatasets = ["hover"]\nalgos = ["bc"]\n', "group 1"),
        ("seeds = [0\n", "unreadable"),
    ],
)
def test_a_bad_plan_is_one_line(plan: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "table.toml"
    path.write_text(plan)
    with pytest.raises(ResultsError, match="table plan") as err:
        load_plan(path)
    assert message in str(err.value)
    refused = runner.invoke(
        app, ["report", str(tmp_path), "--out", str(tmp_path / "page.md"), "--table", str(path)]
    )
    assert refused.exit_code == 2 and "table plan" in refused.stderr
    assert not (tmp_path / "page.md").exists()
