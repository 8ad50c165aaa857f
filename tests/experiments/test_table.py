"""The reference-table plan: its cells' finished seeds on the results page, and bad plans refused."""

from __future__ import annotations

import json
import re
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.plots import ResultsError, find_runs
from droneoffline.experiments.summary import SUMMARY_BEGIN, SUMMARY_END
from droneoffline.experiments.table import Column, coverage, load_plan, sweep_commands
from droneoffline.runs import RunConfig
from droneoffline.train import train

runner = CliRunner()

PLAN = """
seeds = [0, 1, 2]
steps = 4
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
    # without `steps` a cell wants the preset's 10,000 updates: these 4-update runs count nowhere
    full = tmp_path / "full.toml"
    full.write_text(PLAN.replace("steps = 4\n", ""))
    assert all(not cell for cell in coverage(load_plan(full), find_runs(runs)).values())

    page = tmp_path / "page" / "results.md"
    made = runner.invoke(app, ["report", str(runs), "--out", str(page), "--table", str(plan_file)])
    assert made.exit_code == 0, made.output
    text = page.read_text()
    assert "| dataset | bc | td3+bc | core-hours left |" in text
    assert "| hover-expert-v0 | 2/3 | 0/3 | 0+ |" in text  # TD3+BC has no run to time yet
    assert "0 of 2 cells are complete; 4 runs are left" in text
    assert "(none finished yet of td3+bc)" in text
    # the one sweep that fills both cells, skipping the seeds kept in the page's folder and
    # evaluating as the counted runs did (a sweep refuses to join runs evaluated otherwise)
    sweep = (
        "droneoffline sweep --datasets hover-expert-v0 --algos bc,td3+bc --seeds 0-2 --steps 4 "
        f"--eval-every 2 --eval-episodes 1 --out runs/table --keep {runs}"
    )
    assert f"skipping the seeds already kept in {runs} (each takes every core" in text
    assert f"one a core):\n\n```\n{sweep}\n```" in text
    # the preset's section opens with its compact table, the plan's grid after it
    compact = re.search(r"\| hover-expert-v0 \| \**-?\d+\.\d \+- ", text)
    assert compact is not None and text.index("## The cpu preset: 4 updates") < compact.start()
    assert compact.start() < text.index("### The reference table")

    # another preset's section comes first: its plan's grid, estimated from the main runs' BC
    long_plan = tmp_path / "long.toml"
    long_plan.write_text(
        PLAN.replace("seeds = [0, 1, 2]", 'seeds = [0]\npreset = "long"\nscenario = "wind-gusts"')
    )
    both = runner.invoke(
        app,
        [
            *("report", str(runs), "--out", str(page), "--table", str(plan_file)),
            *("--preset-section", f"{tmp_path / 'long-runs'}:{long_plan}"),
        ],
    )
    assert both.exit_code == 0, both.output
    text = page.read_text()
    assert text.index("## The long preset: 4 updates") < text.index("## The cpu preset")
    long_part = text[text.index("## The long preset") : text.index("## The cpu preset")]
    assert "No run of this preset has finished yet." in long_part
    assert "| hover-expert-v0 | 0/1 | 0/1 | 0+ |" in long_part
    assert "(none finished yet of td3+bc)" in long_part
    assert "its algorithm's wall time per update in" in long_part  # BC's, from the cpu runs
    assert "--preset long --steps 4 --scenario wind-gusts --out runs/table-long --keep" in long_part
    for bad in ("no-colon", f"{runs}:{tmp_path / 'missing.toml'}"):
        refused = runner.invoke(app, ["report", str(runs), "--out", str(page), "--preset-section", bad])
        assert refused.exit_code == 2 and refused.stderr.startswith("error: --preset-section")

    # a plan the runs fill says so, and lists no sweep
    done = tmp_path / "done.toml"
    done.write_text(PLAN.replace("[0, 1, 2]", "[0, 1]").replace(', "td3+bc"', ""))
    made = runner.invoke(app, ["report", str(runs), "--out", str(page), "--table", str(done)])
    assert made.exit_code == 0, made.output
    text = page.read_text()
    assert "1 of 1 cells are complete: every run it asks for is finished." in text
    assert "droneoffline sweep" not in text.split("### Every cell")[0]


@pytest.mark.parametrize(
    ("plan", "message"),
    [
        ('seeds = [0]\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["dqn"]\n', "unknown algo"),
        ("seeds = []\n", "`seeds` must be a list"),
        ("seeds = [0, 1]\n", "no [[group]]"),
        ('seeds = [0]\n[[group]]\ndatasets = ["hover"]\nalgos = ["bc"]\n', "group 1"),
        ("seeds = [0\n", "unreadable"),
        (
            'seeds = [0]\npreset = "gpu"\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["bc"]\n',
            "unknown preset",
        ),
        ('seeds = [0]\nsteps = 0\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["bc"]\n', "`steps`"),
        ("seeds = [0]\ngroup = [1]\n", "group 1 is not a table"),
        (
            'seeds = [0]\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["iql"]\naggregate = true\n',
            "only bc and cql run with aggregation",
        ),
        (
            'seeds = [0]\n[[group]]\ndatasets = ["hover-expert-v0"]\nalgos = ["bc"]\naggregate = "false"\n',
            "`aggregate` must be true or false",
        ),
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


def test_a_plan_that_is_not_text_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "table.toml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    with pytest.raises(ResultsError, match="unreadable"):
        load_plan(path)


def test_the_aggregation_column_takes_bc_aggregating_as_adv_cql_does_and_nothing_else(
    hover_expert: str, tmp_path: Path
) -> None:
    runs = tmp_path / "runs"
    short = dict(steps=4, eval_every=2, eval_episodes=1)
    as_adv_cql = {"teacher": "pid:std=0.1", "aggregate_every": 2000}
    variants = {
        "paper-bc": as_adv_cql,  # the column's run (4 updates: it never reaches an aggregation)
        "fewer-episodes": {**as_adv_cql, "aggregate_episodes": 3},
        "other-teacher": {**as_adv_cql, "teacher": "pid"},
    }
    for seed, (name, settings) in enumerate(variants.items()):
        cfg = RunConfig.resolve("bc", hover_expert, seed=seed, settings=settings, **short)  # type: ignore[arg-type]
        train(cfg, runs / name / "bc" / f"seed-{seed}")
    plan_file = tmp_path / "table.toml"
    plan_file.write_text(PLAN.replace('"bc", "td3+bc"', '"bc"') + "aggregate = true\n")
    found = coverage(load_plan(plan_file), find_runs(runs))
    assert [r.path.parent.parent.name for r in found[("hover-expert-v0", Column("bc", aggregate=True))]] == [
        "paper-bc"
    ]
    assert found[("hover-expert-v0", Column("bc", aggregate=True))][0].seed == 0
    # its sweep asks for what ADV-CQL does that BC does not by default, and keeps the runs apart
    assert sweep_commands(load_plan(plan_file), found, Path("kept"), final_episodes=10) == [
        "droneoffline sweep --datasets hover-expert-v0 --algos bc --seeds 0-2 --steps 4 "
        "--eval-every 2 --eval-episodes 1 --final-episodes 10 "
        "--teacher pid:std=0.1 --aggregate-every 2000 --out runs/table/aggregation --keep kept/aggregation"
    ]
    cell = ("hover-expert-v0", Column("bc", aggregate=True))
    all_seeds = {cell: [replace(found[cell][0], seed=seed) for seed in (0, 1, 2)]}
    assert sweep_commands(load_plan(plan_file), all_seeds, Path("kept")) == []  # nothing left, no sweep


def test_each_dataset_is_swept_as_its_runs_so_far_were_evaluated(hover_expert: str, tmp_path: Path) -> None:
    """A column whose runs on one dataset evaluated otherwise than on another gets one sweep
    for each: one sweep for both would refuse the runs it did not evaluate alike."""
    cfg = RunConfig.resolve("bc", hover_expert, seed=0, steps=4, eval_every=2, eval_episodes=1)  # type: ignore[arg-type]
    train(cfg, tmp_path / "short" / "bc" / "seed-0")
    (short,) = find_runs(tmp_path / "short")
    preset = tmp_path / "preset" / "bc" / "seed-0"  # a run evaluated as the cpu preset does
    preset.mkdir(parents=True)
    made = json.loads((short.path / "config.json").read_text())
    (preset / "config.json").write_text(json.dumps({**made, "eval_every": 1000, "eval_episodes": 5}))
    plan_file = tmp_path / "table.toml"
    three = '["hover-expert-v0", "hover-medium-v0", "hover-medium-replay-v0"]'
    plan_file.write_text(PLAN.replace('["hover-expert-v0"]', three).replace('"bc", "td3+bc"', '"bc"'))
    plan = load_plan(plan_file)
    bc = Column("bc")
    found = {
        ("hover-expert-v0", bc): [short],
        ("hover-medium-v0", bc): [replace(short, path=preset, dataset="hover-medium-v0")],
        ("hover-medium-replay-v0", bc): [],
    }
    assert sweep_commands(plan, found, Path("kept")) == [
        "droneoffline sweep --datasets hover-expert-v0,hover-medium-replay-v0 --algos bc --seeds 0-2 "
        "--steps 4 --eval-every 2 --eval-episodes 1 --out runs/table --keep kept",
        "droneoffline sweep --datasets hover-medium-v0 --algos bc --seeds 0-2 --steps 4 "
        "--out runs/table --keep kept",
    ]


def test_a_report_keeps_each_presets_runs_in_a_table_of_its_own(hover_expert: str, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    short = dict(steps=4, eval_every=2, eval_episodes=1)
    for preset in ("cpu", "long"):
        cfg = RunConfig.resolve("bc", hover_expert, seed=0, preset=preset, **short)  # type: ignore[arg-type]
        train(cfg, runs / preset / "bc" / "seed-0")
    page = tmp_path / "page" / "results.md"
    made = runner.invoke(app, ["report", str(runs), "--out", str(page)])
    assert made.exit_code == 0, made.output
    text = page.read_text()
    assert "The runs are of 2 presets (cpu, long): each has a table of its own below" in text
    cpu, long = text.index("### Every cell: the cpu preset"), text.index("### Every cell: the long preset")
    assert cpu < long
    assert text[cpu:long].count(f"| {hover_expert} | bc |") == 1  # one row each, not one row of both
    assert text[long:].count(f"| {hover_expert} | bc |") >= 1


def test_the_readmes_summary_puts_another_presets_table_first_once_its_plan_is_complete(
    hover_expert: str, tmp_path: Path
) -> None:
    short = dict(steps=4, eval_every=2, eval_episodes=1)
    runs, long_runs = tmp_path / "runs", tmp_path / "long-runs"
    train(RunConfig.resolve("bc", hover_expert, seed=0, **short), runs / "bc" / "seed-0")  # type: ignore[arg-type]
    cfg = RunConfig.resolve("bc", hover_expert, seed=0, preset="long", **short)  # type: ignore[arg-type]
    train(cfg, long_runs / "bc" / "seed-0")
    plan, long_plan = tmp_path / "table.toml", tmp_path / "table-long.toml"
    plan.write_text(PLAN.replace("[0, 1, 2]", "[0]").replace(', "td3+bc"', ""))
    long_plan.write_text(PLAN.replace("seeds = [0, 1, 2]", 'seeds = [0]\npreset = "long"'))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{SUMMARY_BEGIN}\n{SUMMARY_END}\n\nafter\n")
    args = ["report", str(runs), "--out", str(tmp_path / "page" / "results.md"), "--table", str(plan)]
    args += ["--summary-into", str(readme), "--preset-section", f"{long_runs}:{long_plan}"]

    def block() -> str:
        made = runner.invoke(app, args)
        assert made.exit_code == 0, made.output
        return readme.read_text().split(SUMMARY_BEGIN)[1].split(SUMMARY_END)[0]

    # one of the long plan's two cells complete: a line says how far it is, the cpu table follows
    text = block()
    assert (
        f"The table at the long preset (`{long_plan}`: 4 updates) takes this place once every cell "
        "has its 1 seed: 1 of 2 cells have them so far"
    ) in text
    assert f"At the cpu preset (`{plan}`: 4 updates):" in text and "| bc | td3+bc |" not in text
    # its last cell done: the long table comes first, with both its columns
    train(
        RunConfig.resolve("td3+bc", hover_expert, seed=0, preset="long", **short),  # type: ignore[arg-type]
        long_runs / "td3+bc" / "seed-0",
    )
    text = block()
    assert "takes this place" not in text
    head = f"At the long preset (`{long_plan}`: 4 updates):"
    assert text.index(head) < text.index("| dataset | bc | td3+bc |") < text.index("At the cpu preset")
    assert readme.read_text().endswith(f"{SUMMARY_END}\n\nafter\n")
