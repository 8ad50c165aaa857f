"""Flight renders, learning curves and results tables, on real flights and real (short) runs."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import stats
from typer.testing import CliRunner

from droneoffline.cli import app
from droneoffline.experiments.keep import SMALL_FILES
from droneoffline.experiments.plots import Run, bootstrap_ci, group_runs, iqm
from droneoffline.runs import RunConfig
from droneoffline.train import train

runner = CliRunner()


def test_render_a_teacher_flight_as_gif_and_trajectory(tmp_path: Path) -> None:
    gif, png = tmp_path / "flight.gif", tmp_path / "flight.png"
    result = runner.invoke(
        app, ["render", "--teacher", "pid", "--task", "flythrugate", "--out", str(gif), "--plot", str(png)]
    )
    assert result.exit_code == 0, result.output
    assert "flythrugate: return" in result.stdout and "success" in result.stdout
    with Image.open(gif) as im:
        assert im.n_frames == 288 // 2 + 1 and im.size == (320, 240)
    with Image.open(png) as im:
        assert im.size[0] > 300 and np.asarray(im.convert("L")).std() > 10


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["render", "--task", "hover", "--out", "x.gif"], "give a run directory or --teacher"),
        (["render", "--teacher", "pid", "--out", "x.gif"], "--task is needed"),
        (["render", "--teacher", "pid", "--task", "hover"], "nothing to write"),
        (["render", "--teacher", "pdi", "--task", "hover", "--out", "x.gif"], "unknown teacher 'pdi'"),
    ],
)
def test_render_bad_input(args: list[str], message: str) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and message in result.stderr


def test_render_refuses_an_output_it_cannot_write_before_it_flies(tmp_path: Path) -> None:
    mine = tmp_path / "mine.png"
    mine.write_text("my own figure")
    fly = ["render", "--teacher", "pid", "--task", "hover"]
    for args, message in [
        (["--plot", str(mine)], f"{mine} exists: remove it or give another --plot"),
        (["--plot", str(tmp_path / "x.txt")], "the file must end in .png or .pdf or .svg"),
        (["--out", str(tmp_path / "flight.png")], "the file must end in .gif"),
        (["--out", str(mine / "flight.gif")], f"{mine} is a file, not a folder"),
    ]:
        result = runner.invoke(app, [*fly, *args])
        assert result.exit_code == 2 and message in result.stderr, result.output
        assert "return" not in result.stdout  # refused before the episode was flown
    assert mine.read_text() == "my own figure" and sorted(p.name for p in tmp_path.iterdir()) == ["mine.png"]


def test_a_run_of_shifted_data_flies_its_own_scenario_unless_told_nominal(tmp_path: Path) -> None:
    """``render RUN`` flies where the run's evaluations fly: in the scenario its data were
    flown in; ``--scenario nominal`` flies the nominal env, and the two flights differ."""
    from conftest import collect_shifted  # noqa: PLC0415  (a dataset flown in a scenario)

    shifted = collect_shifted("hover-offset-payload-expert-v0", episodes=2)
    run = tmp_path / "run"
    train(RunConfig.resolve("bc", shifted, steps=20, eval_every=20, eval_episodes=1), run)
    own = runner.invoke(app, ["render", str(run), "--plot", str(tmp_path / "own.png"), "--device", "cpu"])
    assert own.exit_code == 0, own.output
    assert own.stdout.startswith("hover in offset-payload: return")
    plain = runner.invoke(
        app,
        [
            "render",
            str(run),
            "--plot",
            str(tmp_path / "plain.png"),
            "--scenario",
            "nominal",
            "--device",
            "cpu",
        ],
    )
    assert plain.exit_code == 0, plain.output
    assert plain.stdout.startswith("hover: return")
    returns = [float(r.stdout.split("return ")[1].split(",")[0]) for r in (own, plain)]
    assert returns[0] != returns[1]
    teacher = runner.invoke(
        app,
        [
            "render",
            "--teacher",
            "pid",
            "--task",
            "hover",
            "--scenario",
            "nominal",
            "--plot",
            str(tmp_path / "t.png"),
        ],
    )
    assert teacher.exit_code == 0 and teacher.stdout.startswith("hover: return"), teacher.output


def test_iqm_and_its_bootstrap_interval() -> None:
    values = np.array([0.0, 10.0, 20.0, 30.0, 1000.0, -1000.0, 15.0, 25.0])
    assert iqm(values) == pytest.approx(np.mean([10.0, 15.0, 20.0, 25.0]))
    lo, hi = bootstrap_ci(values)
    assert lo <= iqm(values) <= hi
    assert bootstrap_ci(values, stat=iqm) == (lo, hi)  # the public IQM names the same statistic


@pytest.mark.parametrize("stat", ["iqm", "mean"])
def test_the_bootstrap_reduces_all_resamples_at_once_to_the_interval_of_one_at_a_time(stat: str) -> None:
    one_at_a_time = {"iqm": lambda x: float(stats.trim_mean(x, 0.25)), "mean": lambda x: float(np.mean(x))}[
        stat
    ]
    rng = np.random.default_rng(7)
    for size in (2, 3, 5, 10):
        values = rng.normal(20.0, 8.0, size)
        slow = stats.bootstrap(
            (values,),
            one_at_a_time,
            n_resamples=2000,
            method="percentile",
            vectorized=False,
            rng=np.random.default_rng(0),
        ).confidence_interval
        fast = bootstrap_ci(values) if stat == "iqm" else bootstrap_ci(values, stat=np.mean)
        assert fast == (slow.low, slow.high)


def test_plot_and_results_over_seeds(hover_expert: str, tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    for algo in ("bc", "cql"):
        for seed in (0, 1):
            result = runner.invoke(
                app,
                [
                    "train",
                    "--algo",
                    algo,
                    "--dataset",
                    hover_expert,
                    "--steps",
                    "6",
                    "--eval-every",
                    "3",
                    "--eval-episodes",
                    "1",
                    "--seed",
                    str(seed),
                    "--out",
                    str(runs / f"{algo}-{seed}"),
                ],
            )
            assert result.exit_code == 0, result.output
    # one CQL run with another starting temperature: a variant of its own, not a third cql seed
    variant = ["train", "--algo", "cql", "--dataset", hover_expert, "--steps", "6", "--eval-every", "3"]
    variant += ["--eval-episodes", "1", "--initial-temperature", "0.5", "--out", str(runs / "cql-t")]
    assert runner.invoke(app, variant).exit_code == 0

    def stop(step: int, _last: dict[str, float]) -> None:
        if step == 6:
            raise KeyboardInterrupt

    interrupted = RunConfig.resolve("bc", hover_expert, steps=12, eval_every=3, eval_episodes=1, seed=2)
    with pytest.raises(KeyboardInterrupt):
        train(interrupted, runs / "bc-2", on_step=stop)
    table = runner.invoke(app, ["results", str(runs), "--json"])
    rows = [json.loads(line) for line in table.stdout.splitlines()]
    assert [(r["algo"], r["settings"], r["seeds"]) for r in rows] == [
        ("bc", "", 2),  # bc-2 is left out
        ("cql", "initial_temperature=0.5", 1),
        ("cql", "initial_temperature=1", 2),
    ]
    assert "left out 1 unfinished run" in table.stderr and "bc-2 (6 of 12 updates)" in table.stderr
    # two seeds at most: the seeds' range, and no IQM or interval (from 5 seeds: docs/protocol.md)
    assert all(
        r["min"] <= r["mean"] <= r["max"] and r["iqm"] is None and r["iqm_ci_low"] is None for r in rows
    )

    def final(run: str) -> float:
        with (runs / run / "metrics.csv").open() as f:
            return float(list(csv.DictReader(f))[-1]["normalized_score"])

    vs_bc = runner.invoke(app, ["results", str(runs), "--json", "--baseline", "bc"])
    paired = {r["settings"]: r for r in map(json.loads, vs_bc.stdout.splitlines()) if r["algo"] == "cql"}
    want = [final(f"cql-{s}") - final(f"bc-{s}") for s in (0, 1)]
    assert paired["initial_temperature=1"]["paired_seeds"] == [0, 1]
    assert paired["initial_temperature=1"]["differences"] == pytest.approx(want)
    assert paired["initial_temperature=1"]["mean_difference"] == pytest.approx(np.mean(want))
    assert paired["initial_temperature=1"]["wins"] == sum(d > 0 for d in want)
    assert paired["initial_temperature=0.5"]["paired_seeds"] == [0]  # cql-t ran seed 0 only
    # against the better of two baselines on each seed (CORL's best of BC and 10%-BC)
    best = runner.invoke(app, ["results", str(runs), "--json", "--baseline", "bc,cql"])
    (tuned,) = [r for r in map(json.loads, best.stdout.splitlines()) if r.get("baseline") == "bc,cql"]
    assert tuned["settings"] == "initial_temperature=0.5"  # plain CQL is a baseline itself here
    assert tuned["differences"] == pytest.approx([final("cql-t") - max(final("bc-0"), final("cql-0"))])
    # --evaluation N: final scores from `evaluate --episodes N`, saved in each run directory
    lacking = runner.invoke(app, ["results", str(runs), "--evaluation", "2"])
    assert lacking.exit_code == 2 and "5 runs without a 2-episode evaluation" in lacking.stderr
    saved = {}
    for name in ("bc-0", "bc-1", "cql-0", "cql-1", "cql-t"):
        for episodes in (2, 1, 2):  # another episode count is kept; the same one again replaces
            out = runner.invoke(app, ["evaluate", str(runs / name), "--episodes", str(episodes), "--json"])
            assert out.exit_code == 0, out.output
        saved[name] = json.loads(out.stdout)["normalized_score"]
        kept = json.loads((runs / name / "evaluations.json").read_text())
        assert [(e["episodes"], e["step"]) for e in kept] == [(1, 6), (2, 6)]
    from_saved = runner.invoke(app, ["results", str(runs), "--evaluation", "2", "--json", "--baseline", "bc"])
    assert from_saved.exit_code == 0, from_saved.output
    by = {r["algo"] + r["settings"]: r for r in map(json.loads, from_saved.stdout.splitlines())}
    assert by["bc"]["mean"] == pytest.approx(np.mean([saved["bc-0"], saved["bc-1"]]))
    assert by["cqlinitial_temperature=1"]["mean_difference"] == pytest.approx(
        np.mean([saved["cql-0"] - saved["bc-0"], saved["cql-1"] - saved["bc-1"]])
    )
    shown = runner.invoke(app, ["results", str(runs), "--baseline", "bc"])
    assert shown.exit_code == 0 and "minus bc" in shown.stdout and "initial_temperature=0.5" in shown.stdout
    for bad, message in (
        (["--baseline", "dqn"], "unknown algo 'dqn'"),
        (["--baseline", "adv-cql"], "no finished adv-cql"),
    ):
        refused = runner.invoke(app, ["results", str(runs), *bad])
        assert refused.exit_code == 2 and message in refused.stderr
    plotted = runner.invoke(app, ["plot", str(runs)])
    assert plotted.exit_code == 0, plotted.output
    assert (runs / "plots" / "curves_hover-expert-v0.png").stat().st_size > 5000
    for command in ("results", "plot"):
        missing = runner.invoke(app, [command, str(tmp_path / "nothing")])
        assert missing.exit_code == 2 and f"no folder {tmp_path / 'nothing'}" in missing.stderr, command
    (tmp_path / "empty").mkdir()
    empty = runner.invoke(app, ["results", str(tmp_path / "empty")])
    assert empty.exit_code == 2 and "no finished runs" in empty.stderr
    broken = tmp_path / "broken" / "run"  # a run whose config.json is not JSON
    broken.mkdir(parents=True)
    shutil.copy(runs / "bc-0" / "metrics.csv", broken)
    (broken / "config.json").write_text("{not json")
    for command in ("results", "plot", "report"):
        refused = runner.invoke(app, [command, str(broken.parent)])
        assert refused.exit_code == 2 and "config.json is unreadable" in refused.stderr, command

    report = tmp_path / "report" / "report.md"
    recorded = json.loads((runs / "bc-0" / "versions.json").read_text())
    (runs / "bc-0" / "versions.json").write_text(json.dumps({**recorded, "torch": "9.9.9"}))
    written = runner.invoke(app, ["report", str(runs), "--out", str(report)])
    assert written.exit_code == 0, written.output
    text = report.read_text()
    assert "left out 1 unfinished run" in text
    assert (
        "| hover-expert-v0 | bc |  | 2 |" in text
        and "| hover-expert-v0 | cql | initial_temperature=1 | 2 |" in text
    )
    assert "### Paired with BC" in text and "| hover-expert-v0 | cql | initial_temperature=0.5 | 1 |" in text
    # no 10%-BC runs here: nothing pairs with the better of BC and 10%-BC, and the page has no such table
    assert "### Paired with the better of BC and 10%-BC" not in text
    assert "![curves_hover-expert-v0](figures/curves_hover-expert-v0.png)" in text
    assert (report.parent / "figures" / "curves_hover-expert-v0.png").exists()
    assert "droneoffline train --algo cql --dataset hover-expert-v0 --seed 1 --steps 6" in text
    assert "--seed 0 --steps 6 --preset cpu --initial-temperature 0.5 --temp-learning-rate 0.0001" in text
    assert "| d3rlpy | 2.8.1 |" in text  # the versions the runs recorded, not this machine's
    assert f"| torch | {recorded['torch']} (4 runs); 9.9.9 (1 run) |" in text
    again = tmp_path / "again.md"
    runner.invoke(app, ["report", str(runs), "--out", str(again)])
    assert again.read_text() == text  # the same runs, the same page
    from_saved = runner.invoke(app, ["report", str(runs), "--out", str(report), "--evaluation", "2"])
    assert from_saved.exit_code == 0, from_saved.output
    assert "from `droneoffline evaluate RUN --episodes 2` of each final model" in report.read_text()
    lacking = runner.invoke(app, ["report", str(runs), "--out", str(report), "--evaluation", "3"])
    assert lacking.exit_code == 2 and "5 runs without a 3-episode evaluation" in lacking.stderr
    missing = runner.invoke(app, ["report", str(tmp_path / "nothing")])
    assert missing.exit_code == 2 and "no folder" in missing.stderr
    assert "differ in their settings are kept apart" in text

    # the finished runs' small files, kept apart from their models, make the same table
    kept = runner.invoke(app, ["keep", str(runs), "--into", str(tmp_path / "kept")])
    assert kept.exit_code == 0 and "kept 5 finished runs" in kept.stdout, kept.output
    copies = sorted(p.relative_to(tmp_path / "kept") for p in (tmp_path / "kept").rglob("*") if p.is_file())
    assert {p.name for p in copies} == set(SMALL_FILES)
    from_kept = tmp_path / "from-kept.md"
    assert (
        runner.invoke(
            app, ["report", str(tmp_path / "kept"), "--out", str(from_kept), "--evaluation", "2"]
        ).exit_code
        == 0
    )
    table = [line for line in report.read_text().splitlines() if line.startswith("| hover-expert-v0")]
    assert table and table == [
        line for line in from_kept.read_text().splitlines() if line.startswith("| hover-expert-v0")
    ]
    # a run and its copy in one folder are one run twice: no table counts it twice
    shutil.copytree(tmp_path / "kept", runs / "kept")
    for args in (["results", str(runs)], ["report", str(runs), "--out", str(tmp_path / "twice.md")]):
        twice = runner.invoke(app, args)
        assert twice.exit_code == 2 and "are both seed 0 of bc on hover-expert-v0" in twice.stderr, args
        assert "a table would count that run twice" in twice.stderr
    assert not (tmp_path / "twice.md").exists()


def test_online_sac_is_a_row_of_results_and_a_line_in_its_tasks_figures(
    hover_expert: str, tmp_path: Path
) -> None:
    from droneoffline.teach import TeachConfig, teach  # noqa: PLC0415  (only this test)

    runs = tmp_path / "runs"
    teach(
        TeachConfig.resolve("hover", steps=400, eval_every=200, eval_episodes=1, random_steps=100),
        runs / "sac",
    )
    train(RunConfig.resolve("bc", hover_expert, steps=4, eval_every=2, eval_episodes=1), runs / "bc")
    rows = [
        json.loads(line) for line in runner.invoke(app, ["results", str(runs), "--json"]).stdout.splitlines()
    ]
    assert {(r["algo"], r["dataset"]) for r in rows} == {
        ("bc", "hover-expert-v0"),
        ("sac", "droneoffline/Hover-v0"),
    }
    plotted = runner.invoke(app, ["plot", str(runs), "--out", str(tmp_path / "plots")])
    assert plotted.exit_code == 0, plotted.output
    # one figure, the dataset's: SAC joins it instead of getting a figure of its own
    assert sorted(p.name for p in (tmp_path / "plots").glob("*.png")) == ["curves_hover-expert-v0.png"]
    # a task whose only run is SAC's still gets its figure beside the others'
    teach(
        TeachConfig.resolve("zigzag", steps=400, eval_every=200, eval_episodes=1, random_steps=100),
        runs / "sac-zigzag",
    )
    both = runner.invoke(app, ["plot", str(runs), "--out", str(tmp_path / "both")])
    assert both.exit_code == 0, both.output
    assert sorted(p.name for p in (tmp_path / "both").glob("*.png")) == [
        "curves_droneoffline_ZigZag-v0.png",
        "curves_hover-expert-v0.png",
    ]
    alone = runner.invoke(app, ["plot", str(runs / "sac"), "--out", str(tmp_path / "alone")])
    assert alone.exit_code == 0, alone.output  # SAC alone: a figure named after its env
    assert [p.name for p in (tmp_path / "alone").glob("*.png")] == ["curves_droneoffline_Hover-v0.png"]
    # SAC and EXP-CQL, both joining runs, alone for their task: still one figure, not one each
    joining = tmp_path / "joining"
    shutil.copytree(runs / "sac", joining / "sac")
    train(RunConfig.resolve("exp-cql", hover_expert, steps=4, eval_every=2, eval_episodes=1), joining / "exp")
    joined = runner.invoke(app, ["plot", str(joining), "--out", str(tmp_path / "joined")])
    assert joined.exit_code == 0, joined.output
    assert [p.name for p in (tmp_path / "joined").glob("*.png")] == ["curves_droneoffline_Hover-v0.png"]


def test_figure_4_puts_adv_cql_and_cql_beside_cql_on_the_tasks_expert_data(
    hover_expert: str, tmp_path: Path
) -> None:
    from conftest import make_dataset  # noqa: PLC0415  (only this test)

    from droneoffline.experiments.figures import plot_exp_cql  # noqa: PLC0415  (only this test)
    from droneoffline.experiments.plots import find_runs  # noqa: PLC0415  (only this test)

    medium = make_dataset("hover-noisy-expert-v1", episodes=2, noise=1.0)
    runs = tmp_path / "runs"
    short = dict(steps=4, eval_every=2, eval_episodes=1)
    train(RunConfig.resolve("adv-cql", medium, **short), runs / medium / "adv-cql")  # type: ignore[arg-type]
    train(RunConfig.resolve("cql", medium, **short), runs / medium / "cql")  # type: ignore[arg-type]
    figures = tmp_path / "figures"
    assert plot_exp_cql(find_runs(runs), figures) == []  # no CQL on hover-expert-v0 yet: no figure
    train(RunConfig.resolve("cql", hover_expert, **short), runs / hover_expert / "cql")  # type: ignore[arg-type]
    made = plot_exp_cql(find_runs(runs), figures)
    assert [p.name for p in made] == [f"exp_cql_{medium}.png"]  # none for the expert data themselves
    assert Image.open(made[0]).size[0] > 300
    report = runner.invoke(app, ["report", str(runs), "--out", str(tmp_path / "page" / "report.md")])
    assert report.exit_code == 0, report.output
    page = (tmp_path / "page" / "report.md").read_text()
    assert f"![exp_cql_{medium}](figures/exp_cql_{medium}.png)" in page
    assert (tmp_path / "page" / "figures" / f"exp_cql_{medium}.png").is_file()


def test_runs_apart_in_their_settings_are_labelled_by_what_differs_and_no_teacher_reads_none() -> None:
    def run(seed: int, teacher: str, every: int) -> Run:
        settings = {"steps": 10, "preset": "cpu", "teacher": teacher, "aggregate_every": every}
        one = np.array([1.0])
        return Run(
            Path(f"r{seed}{every}"),
            "hover",
            "bc",
            "hover-medium-replay-v0",
            seed,
            one,
            one,
            one,
            settings=settings,
        )

    groups = group_runs([run(0, "", 0), run(1, "", 0), run(0, "pid:std=0.1", 2000)])
    assert {label: len(g) for (*_, label), g in groups.items()} == {
        "teacher=none, aggregate_every=0": 2,
        "teacher=pid:std=0.1, aggregate_every=2000": 1,
    }
