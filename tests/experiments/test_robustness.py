"""Robustness: a model flown in named dynamics-shift scenarios, scored with each one's reference."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import collect_shifted, make_dataset
from typer.testing import CliRunner

from droneoffline.algos.registry import FINAL_EPISODES
from droneoffline.cli import app
from droneoffline.envs import scenarios
from droneoffline.evaluate import (
    EVALUATIONS,
    final_evaluation,
    scenario_evaluations,
    scenario_reference,
)
from droneoffline.experiments.existing import finished
from droneoffline.experiments.robustness import flown_cells, flown_runs, robustness_section, row_costs
from droneoffline.runs import RunConfig
from droneoffline.train import train

runner = CliRunner()


def _run(tmp_path: Path, dataset: str) -> Path:
    run = tmp_path / "run"
    train(RunConfig.resolve("bc", dataset, steps=20, eval_every=20, eval_episodes=1, seed=0), run)
    return run


def test_evaluate_flies_the_model_in_each_scenario_with_that_scenarios_reference(
    hover_expert: str, tmp_path: Path
) -> None:
    run = _run(tmp_path, hover_expert)
    shown = runner.invoke(
        app, ["evaluate", str(run), "--episodes", "2", "--scenario", "wind-constant,motor-lag"]
    )
    assert shown.exit_code == 0, shown.output
    assert "nominal" in shown.stdout and "wind-constant" in shown.stdout and "motor-lag" in shown.stdout
    saved = json.loads((run / EVALUATIONS).read_text())
    assert [e.get("scenario") for e in saved] == [None, "wind-constant", "motor-lag"]
    nominal, wind, lag = saved
    # the shift changes the flight, and the score is against the scenario's own reference
    assert wind["mean_return"] != nominal["mean_return"] and lag["mean_return"] != nominal["mean_return"]
    ref = scenario_reference("hover", "wind-constant")
    expected = 100 * (wind["mean_return"] - ref.ref_min_score) / (ref.ref_max_score - ref.ref_min_score)
    assert abs(wind["normalized_score"] - expected) < 1e-6
    # the nominal final evaluation is still the nominal one; the scenarios' are found by name
    assert final_evaluation(run, 20, 2) == nominal
    assert set(scenario_evaluations(run, 20, 2)) == {"wind-constant", "motor-lag"}
    again = runner.invoke(app, ["evaluate", str(run), "--episodes", "2", "--scenario", "motor-lag", "--json"])
    assert again.exit_code == 0 and len(again.stdout.strip().splitlines()) == 2
    assert len(json.loads((run / EVALUATIONS).read_text())) == 3  # the same evaluations, replaced


def test_evaluate_refuses_an_unknown_scenario_in_one_line_and_writes_nothing(
    hover_expert: str, tmp_path: Path
) -> None:
    run = _run(tmp_path, hover_expert)
    before = (run / EVALUATIONS).read_bytes() if (run / EVALUATIONS).exists() else None
    bad = runner.invoke(app, ["evaluate", str(run), "--scenario", "wind-gusts,hurricane"])
    assert bad.exit_code == 2
    assert bad.stderr.count("\n") == 1 and "unknown scenario 'hurricane'" in bad.stderr
    assert "wind-gusts" in bad.stderr and "standard" in bad.stderr
    after = (run / EVALUATIONS).read_bytes() if (run / EVALUATIONS).exists() else None
    assert after == before


def test_standard_names_every_scenario() -> None:
    from droneoffline.evaluate import scenario_names  # noqa: PLC0415

    assert scenario_names("standard") == list(scenarios.SCENARIOS)
    assert scenario_names("motor-lag, payload,motor-lag") == ["motor-lag", "payload"]
    for name in scenarios.SCENARIOS:  # every named one is scored on every task
        for task in ("hover", "zigzag", "takeoff", "hover_downfall", "flythrugate"):
            ref = scenario_reference(task, name)
            assert ref.ref_max_score > ref.ref_min_score


def test_a_sweep_records_the_scenarios_before_a_run_counts_as_finished(tmp_path: Path) -> None:
    make_dataset("hover-medium-v0", episodes=2)
    out = tmp_path / "sweep"
    args = ["sweep", "--datasets", "hover-medium-v0", "--algos", "bc", "--seeds", "0", "--steps", "4"]
    args += ["--eval-every", "4", "--eval-episodes", "1", "--final-episodes", "2", "--num-cpus", "1"]
    args += ["--out", str(out)]
    plain = runner.invoke(app, args)
    assert plain.exit_code == 0, plain.output
    run = out / "hover-medium-v0" / "bc" / "seed-0"
    assert finished(run, 4, 2) and not finished(run, 4, 2, ("sensor-delay", "payload"))
    shifted = runner.invoke(app, [*args, "--scenario", "sensor-delay,payload"])
    assert shifted.exit_code == 0, shifted.output
    assert set(scenario_evaluations(run, 4, 2)) == {"sensor-delay", "payload"}
    assert finished(run, 4, 2, ("sensor-delay", "payload"))
    assert final_evaluation(run, 4, 2) is not None and FINAL_EPISODES == 20
    bad = runner.invoke(app, [*args, "--scenario", "payload", "--final-episodes", "0"])
    assert bad.exit_code == 2 and "needs --final-episodes above 0" in bad.stderr


def test_a_run_on_data_flown_in_a_scenario_is_evaluated_and_aggregates_in_it(tmp_path: Path) -> None:
    from droneoffline.evaluate import evaluate_algo, evaluate_run  # noqa: PLC0415
    from droneoffline.runs import load_run  # noqa: PLC0415

    dataset = collect_shifted("hover-shifted-v0", episodes=3)
    run = tmp_path / "bc"
    train(RunConfig.resolve("bc", dataset, steps=10, eval_every=10, eval_episodes=1, seed=0), run)
    cfg, algo = load_run(run)
    assert cfg.scenario == "offset-payload"
    assert json.loads((run / "config.json").read_text())["scenario"] == "offset-payload"
    own = evaluate_run(run, episodes=2)
    shifted = evaluate_run(run, episodes=2, scenario="offset-payload")
    nominal = evaluate_algo(algo, "hover", cfg.reference, 2, own["seed"])
    assert own["mean_return"] == shifted["mean_return"] != nominal["mean_return"]
    assert "scenario" not in own  # the run's own task: its final evaluation
    ref = scenario_reference("hover", "offset-payload")
    assert (cfg.ref_min_score, cfg.ref_max_score) == (ref.ref_min_score, ref.ref_max_score)
    cql = RunConfig.resolve("cql", dataset, steps=2, settings={"aggregate_every": 1})
    assert cql.algo_config().aggregate_scenario == "offset-payload"


def test_a_nominal_runs_config_has_no_scenario_key(hover_expert: str) -> None:
    cfg = RunConfig.resolve("cql", hover_expert, steps=2, settings={"aggregate_every": 1})
    assert cfg.scenario is None and "scenario" not in cfg.to_json()
    assert cfg.algo_config().aggregate_scenario == ""


def test_a_kept_run_without_the_scenarios_is_flown_in_them_where_its_model_is(tmp_path: Path) -> None:
    make_dataset("hover-medium-v0", episodes=2)
    keep = tmp_path / "kept"
    args = ["sweep", "--datasets", "hover-medium-v0", "--algos", "bc", "--seeds", "0", "--steps", "4"]
    args += ["--eval-every", "4", "--eval-episodes", "1", "--final-episodes", "2", "--num-cpus", "1"]
    args += ["--keep", str(keep)]
    first = runner.invoke(app, [*args, "--out", str(tmp_path / "a")])
    assert first.exit_code == 0, first.output
    copy = keep / "hover-medium-v0" / "bc" / "seed-0"
    again = runner.invoke(app, [*args, "--out", str(tmp_path / "a"), "--scenario", "motor-lag"])
    assert again.exit_code == 0, again.output
    assert set(scenario_evaluations(copy, 4, 2)) == {"motor-lag"}  # flown where the model is, kept again
    elsewhere = runner.invoke(app, [*args, "--out", str(tmp_path / "b"), "--scenario", "payload"])
    assert elsewhere.exit_code == 2 and "holds no model to fly" in elsewhere.stderr
    assert set(scenario_evaluations(copy, 4, 2)) == {"motor-lag"}


def test_aggregating_a_dataset_flown_in_a_scenario_flies_the_new_episodes_in_it() -> None:
    from droneoffline.data import load  # noqa: PLC0415  (minari)

    collect = ["collect", "--task", "hover", "--episodes", "2", "--workers", "1"]
    made = runner.invoke(app, [*collect, "--scenario", "wind-constant", "--dataset-id", "hover-windy-v0"])
    assert made.exit_code == 0, made.output
    grown = runner.invoke(
        app, ["datasets", "aggregate", "local/hover-windy-v0", "--episodes", "1", "--workers", "1"]
    )
    assert grown.exit_code == 0, grown.output
    assert load("local/hover-windy-v1").spec.env_spec.kwargs["scenario"] == "wind-constant"


def test_the_ranking_of_the_shifts_follows_the_models_losses() -> None:
    from droneoffline.experiments.robustness import scenario_cost_lines  # noqa: PLC0415

    names = ["wind-gusts", "offset-payload", "sensor-delay"]
    models = [
        (50.0, {"wind-gusts": 49.0, "offset-payload": 30.0, "sensor-delay": 45.0}),
        (40.0, {"wind-gusts": 41.0, "offset-payload": 38.0, "sensor-delay": 30.0}),
        (20.0, {"wind-gusts": 20.0, "offset-payload": 10.0}),  # not flown in every one: left out
    ]
    (line,) = scenario_cost_lines(models, names)
    assert line.startswith("Over the 2 models flown in every scenario")
    assert "largest first: offset-payload +11.0, sensor-delay +7.5, wind-gusts +0.0." in line
    assert line.endswith("lowest score: offset-payload 1, sensor-delay 1.")
    # a model that loses most to another shift moves the ranking
    worse = [*models[:2], (60.0, {"wind-gusts": 20.0, "offset-payload": 59.0, "sensor-delay": 58.0})]
    assert "largest first: wind-gusts +13.3, offset-payload +7.7" in scenario_cost_lines(worse, names)[0]
    assert scenario_cost_lines(models[:1], names) == []  # one model ranks nothing


def test_the_page_takes_the_robustness_rows_of_runs_kept_apart(tmp_path: Path) -> None:
    """Runs flown in the scenarios, kept outside the page's runs (their cells would count twice):
    ``report --robustness FOLDER`` puts their rows into the robustness table alone."""
    make_dataset("hover-medium-v0", episodes=2)
    args = ["sweep", "--datasets", "hover-medium-v0", "--algos", "bc", "--seeds", "0", "--steps", "4"]
    args += ["--eval-every", "4", "--eval-episodes", "1", "--final-episodes", "2", "--num-cpus", "1"]
    main, flown = tmp_path / "main", tmp_path / "flown"
    assert runner.invoke(app, [*args, "--out", str(main)]).exit_code == 0
    made = runner.invoke(
        app, [*args[:6], "0-1", *args[7:], "--out", str(flown), "--scenario", "sensor-delay,payload"]
    )
    assert made.exit_code == 0, made.output

    def robustness(*extra: str) -> str:
        page = tmp_path / "page" / "results.md"
        shown = runner.invoke(app, ["report", str(main), "--out", str(page), "--evaluation", "2", *extra])
        assert shown.exit_code == 0, shown.output
        text = page.read_text()
        return text[text.index("## Robustness") :].split("\n## ")[0]

    assert "No committed run was flown" in robustness()
    table = robustness("--robustness", str(flown))
    assert "| dataset | algo | seeds | nominal | payload | sensor-delay |" in table
    assert "| hover-noisy-expert-v0 | bc | 2 |" in table  # the id hover-medium-v0 is an alias of
    missing = runner.invoke(
        app, ["report", str(main), "--out", str(tmp_path / "x.md"), "--robustness", "nowhere"]
    )
    assert missing.exit_code == 2 and "no folder nowhere" in missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.md").exists()


def test_a_rows_ranking_of_the_shifts_says_whether_the_shifted_data_fly_its_two_costliest(
    tmp_path: Path,
) -> None:
    """The results page ranks the shifts over the hover row alone, and says whether the suite's
    shifted-task data fly the two costliest there: the sentence follows the models' scores."""
    make_dataset("hover-medium-v0", episodes=2)
    args = ["sweep", "--datasets", "hover-medium-v0", "--algos", "bc", "--seeds", "0-1", "--steps", "4"]
    args += ["--eval-every", "4", "--eval-episodes", "1", "--final-episodes", "2", "--num-cpus", "1"]
    made = runner.invoke(
        app, [*args, "--out", str(tmp_path), "--scenario", "sensor-delay,payload,wind-gusts"]
    )
    assert made.exit_code == 0, made.output
    runs, row = flown_runs((tmp_path,), 2), ("hover-noisy-expert-v0",)
    models, ranked = row_costs(runs, 2, row)
    assert models == 2 and len(ranked) == 3
    top = sorted(n for n, _ in ranked[:2])
    said = " ".join(robustness_section(runs, 2, row_datasets=row, shifted_data=tuple(top)))
    assert "Over the 2 models of hover-noisy-expert-v0 alone, largest first: " + ranked[0][0] in said
    assert f"the transfer study fly these two ({' and '.join(top)})" in said
    last = ranked[-1][0]
    other = " ".join(robustness_section(runs, 2, row_datasets=row, shifted_data=(last,)))
    assert f"the suite's shifted-task data fly {last}, not these two" in other
    # and each algorithm's mean loss per scenario over the row, its largest in bold
    lines = robustness_section(runs, 2, row_datasets=row)
    assert "| algo | models | nominal | wind-gusts | payload | sensor-delay |" in lines
    bc = next(line for line in lines if line.startswith("| bc | 2 |")).strip("| ").split(" | ")
    (models_,) = flown_cells(runs, 2).values()
    want = [
        np.mean([base - sc[n] for base, sc in models_]) for n in ("wind-gusts", "payload", "sensor-delay")
    ]
    shown = [float(c.replace("*", "")) for c in bc[3:]]
    assert np.allclose(shown, want, atol=0.051) and float(bc[2]) == pytest.approx(
        np.mean([b for b, _ in models_]), abs=0.051
    )
    assert [("**" in c) for c in bc[3:]] == [w == max(want) for w in want]
    # a row no model belongs to ranks nothing, and says nothing
    assert "alone" not in " ".join(robustness_section(runs, 2, row_datasets=("hover-expert-v0",)))


def test_a_presets_section_carries_the_robustness_of_its_runs_flown_in_the_scenarios(
    hover_expert: str, tmp_path: Path
) -> None:
    """The long preset's runs record the scenarios as each finishes: its section of the page
    shows their robustness table, and a preset none of whose runs was flown shows none."""
    main, long_runs = tmp_path / "main", tmp_path / "long"
    short = dict(steps=4, eval_every=4, eval_episodes=1)
    for folder, preset in ((main, "cpu"), (long_runs, "long")):
        run = folder / hover_expert / "bc" / "seed-0"
        train(RunConfig.resolve("bc", hover_expert, preset=preset, **short), run)  # type: ignore[arg-type]
        assert runner.invoke(app, ["evaluate", str(run), "--episodes", "2"]).exit_code == 0
    plan = tmp_path / "long.toml"
    plan.write_text(
        'seeds = [0]\nsteps = 4\npreset = "long"\nscenario = "wind-gusts"\n'
        f'[[group]]\ndatasets = ["{hover_expert}"]\nalgos = ["bc"]\n'
    )

    def long_part() -> str:
        page = tmp_path / "page" / "results.md"
        report = ["report", str(main), "--out", str(page), "--evaluation", "2"]
        shown = runner.invoke(app, [*report, "--preset-section", f"{long_runs}:{plan}"])
        assert shown.exit_code == 0, shown.output
        text = page.read_text()
        part = text[text.index("## The long preset") :]
        return part[: part.index("\n## ")]

    assert "Robustness at the long preset" not in long_part()
    flown = long_runs / hover_expert / "bc" / "seed-0"
    shown = runner.invoke(app, ["evaluate", str(flown), "--episodes", "2", "--scenario", "wind-gusts"])
    assert shown.exit_code == 0, shown.output
    part = long_part()
    table = part[part.index("### Robustness at the long preset") :]
    assert "| dataset | algo | seeds | nominal | wind-gusts |" in table
    score = scenario_evaluations(flown, 4, 2)["wind-gusts"]["normalized_score"]
    nominal = final_evaluation(flown, 4, 2)["normalized_score"]
    assert f"| {hover_expert} | bc | 1 | {nominal:.1f} | {score:.1f} |" in table
