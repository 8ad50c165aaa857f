"""Lineworld's qualitative claims (paper section 4): the study, its figures and its command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.lineworld import LineworldConfig, run_agent, study

CFG = LineworldConfig(iterations=150)


def test_the_offline_agents_regret_grows_faster_with_the_number_of_states() -> None:
    result = study([10, 30, 60], seeds=3, cfg=CFG, curve_states=30)
    online, offline = result["online_regret"].mean(1), result["offline_regret"].mean(1)
    assert (offline > online).all()
    assert np.all(np.diff(offline) > np.diff(online))  # the gap widens
    assert np.all(np.diff(online) > 0)  # both grow with the number of states


def test_both_agents_eventually_reach_the_optimal_return() -> None:
    for agent in ("online", "offline"):
        returns = run_agent(40, agent, seed=0, cfg=CFG)
        assert returns[-1] == 39.0, agent
        assert returns[0] < 39.0


def test_the_offline_agent_follows_its_dataset_until_it_collects() -> None:
    returns = run_agent(40, "offline", seed=0, cfg=CFG)
    assert (returns[: CFG.warmup] == -1.0).all()  # always left, as the dataset does
    assert run_agent(40, "online", seed=0, cfg=CFG)[CFG.warmup] > returns[CFG.warmup]


def test_the_command_writes_two_figures_and_a_csv(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["lineworld", "--out", str(tmp_path), "--states", "10,20", "--seeds", "2", "--iterations", "60"]
    )
    assert result.exit_code == 0, result.output
    for name in ("lineworld_returns.png", "lineworld_regret.png", "lineworld.csv"):
        assert (tmp_path / name).stat().st_size > 1000
    rows = (tmp_path / "lineworld.csv").read_text().splitlines()
    assert rows[0] == "kind,agent,x,mean,std" and sum(r.startswith("regret") for r in rows) == 4
    mine = tmp_path / "mine.txt"
    mine.write_text("mine")
    for args, message in [
        (["--states", "ten"], "comma-separated integers"),
        (["--states", "10,,20"], "comma-separated integers"),
        (["--states", "10,10"], "names a chain length twice"),
        (["--states", "99999999999"], "chain lengths of 2 to 10,000"),
        (["--out", str(mine)], f"{mine} is a file, not a folder"),
    ]:
        bad = CliRunner().invoke(app, ["lineworld", *args, "--iterations", "1", "--seeds", "1"])
        assert bad.exit_code == 2 and message in bad.stderr, bad.output
        assert "chain lengths x 2 agents" not in bad.stdout  # nothing computed
    assert mine.read_text() == "mine"
    plotted = CliRunner().invoke(app, ["plot", str(tmp_path), "--out", str(mine / "figures")])
    assert plotted.exit_code == 2 and f"{mine} is a file, not a folder" in plotted.stderr
