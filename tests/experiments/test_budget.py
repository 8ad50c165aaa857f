"""The plateau rule of the budget study, on curves whose shape is known."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from droneoffline.experiments.budget import (
    PEAKED,
    PLATEAU,
    RISING,
    budget,
    plateau_step,
    settled_at,
    study_budget,
    verdict,
)

STEPS = np.arange(1, 21) * 5000  # 5,000 to 100,000


def test_a_curve_still_climbing_is_rising_and_never_plateaus() -> None:
    scores = 0.4 * STEPS / 1000 + np.random.default_rng(0).normal(0, 0.5, len(STEPS))
    assert verdict(STEPS, scores).verdict == RISING
    assert plateau_step(STEPS, scores) is None


def test_a_curve_that_levels_off_plateaus_where_it_levels() -> None:
    rng = np.random.default_rng(1)
    scores = np.minimum(STEPS / 1000, 40.0) + rng.normal(0, 1.0, len(STEPS))  # flat from 40,000
    got = verdict(STEPS, scores)
    assert got.verdict == PLATEAU and got.slope_low <= 0 <= got.slope_high
    step = plateau_step(STEPS, scores)
    assert step is not None and 40_000 <= step <= 80_000


def test_a_curve_that_peaks_and_collapses_is_said_to_have_fallen_from_its_peak() -> None:
    scores = np.concatenate([np.linspace(5, 31, 6), np.linspace(25, 6, 14)])
    got = verdict(STEPS, scores)
    assert got.verdict in (PEAKED, "falling") and got.best_step == 30_000
    flat_but_low = np.concatenate([np.linspace(5, 31, 6), np.full(14, 20.0)])
    assert verdict(STEPS, flat_but_low).verdict == PEAKED  # flat now, but 11 below its best


def test_the_budget_is_the_latest_plateau_rounded_up() -> None:
    assert budget([35_000, 55_000, 20_000]) == 60_000
    assert budget([35_000, None]) is None


def test_a_run_settles_at_its_plateau_or_its_peak_and_a_rising_one_keeps_the_budget_open() -> None:
    rng = np.random.default_rng(1)
    levels = np.minimum(STEPS / 1000, 40.0) + rng.normal(0, 1.0, len(STEPS))
    peaks = np.concatenate([np.linspace(5, 31, 6), np.full(14, 20.0)])
    rising = 0.4 * STEPS / 1000
    assert settled_at(STEPS, levels) == plateau_step(STEPS, levels)
    assert settled_at(STEPS, peaks) == 30_000
    assert settled_at(STEPS, rising) is None
    study = study_budget([("a", STEPS, levels), ("b", STEPS, peaks)])
    assert study.per_algo["b"] == 30_000 and study.budget == budget([plateau_step(STEPS, levels), 30_000])
    assert study_budget([("a", STEPS, levels), ("b", STEPS, rising)]).budget is None


def test_the_long_preset_trains_for_the_budget_the_committed_study_finds() -> None:
    from droneoffline.algos.registry import run_preset  # noqa: PLC0415
    from droneoffline.experiments.budget_page import study_of  # noqa: PLC0415
    from droneoffline.experiments.plots import find_runs, split_finished  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    runs, _ = split_finished(find_runs(root / "benchmarks" / "budget"))
    found = study_of(runs).budget
    assert found is not None, "a budget run is still rising: resume it to 200,000 updates"
    long = run_preset("long")
    assert (long.steps, long.gate_steps) == (found, found), (
        f"the budget study now finds {found:,} updates: set the long preset to it"
    )
    assert (long.eval_every, long.eval_episodes) == (5000, 10)  # the study's evaluation


def test_the_budget_note_is_made_again_from_the_committed_runs(tmp_path: Path) -> None:
    import csv  # noqa: PLC0415
    import shutil  # noqa: PLC0415

    from droneoffline.experiments import budget_page  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    committed = root / "docs" / "notes" / "budget.md"
    note = tmp_path / "budget.md"
    shutil.copy(committed, note)
    budget_page.write_budget_note(note, root / "benchmarks" / "budget", tmp_path / "budget")
    assert note.read_text() == committed.read_text(), (
        "run `make results-page` and commit docs/notes/budget.md"
    )
    assert not budget_page.write_budget_note(note, root / "benchmarks" / "budget", tmp_path / "budget")
    # each row's verdict is the rule's on that run's own curve
    for metrics in sorted((root / "benchmarks" / "budget").glob("*/*/seed-*/metrics.csv")):
        rows = [r for r in csv.DictReader(metrics.open()) if r.get("normalized_score")]
        steps = np.array([int(r["step"]) for r in rows])
        scores = np.array([float(r["normalized_score"]) for r in rows])
        dataset, algo, seed = metrics.parts[-4], metrics.parts[-3], metrics.parts[-2].removeprefix("seed-")
        row = f"| {dataset} | {algo} | {seed} | {steps[-1]:,} | {verdict(steps, scores).verdict} |"
        assert row in note.read_text(), row
        assert (tmp_path / "budget" / f"curves_{dataset}.png").is_file()
    plain = tmp_path / "plain.md"
    plain.write_text("# no markers\n")
    assert not budget_page.write_budget_note(plain, root / "benchmarks" / "budget", tmp_path / "x")
    assert plain.read_text() == "# no markers\n"


def test_the_advice_ablation_note_is_made_again_from_the_committed_runs(tmp_path: Path) -> None:
    import shutil  # noqa: PLC0415

    from droneoffline.experiments import ablation_page  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    committed = root / "docs" / "notes" / "advice-ablation.md"
    note = tmp_path / "advice-ablation.md"
    shutil.copy(committed, note)
    ablation_page.write_ablation_note(note, root / "benchmarks" / "cpu")
    assert note.read_text() == committed.read_text(), "run `make results-page` and commit the note"
    assert not ablation_page.write_ablation_note(note, root / "benchmarks" / "cpu")


def test_the_ablation_criterion_takes_the_best_mean_and_gives_ties_to_the_simpler() -> None:
    from droneoffline.experiments.ablation_page import TIE, VARIANTS, pick  # noqa: PLC0415

    state, marginal, conservative = (v.name for v in VARIANTS[:3])
    cql = next(v.name for v in VARIANTS if v.algo == "cql")
    assert pick({state: 50.0, marginal: 55.0, conservative: 54.5}) == marginal
    assert pick({marginal: 50.0, conservative: 50.0 + TIE / 2}) == marginal  # a tie: the simpler
    assert pick({marginal: 50.0, conservative: 50.0 + 2 * TIE}) == conservative
    # the references are not defaults: the state reading (whose advice carries nothing of the
    # teacher) and CQL with aggregation
    assert pick({state: 90.0, marginal: 50.0}) == marginal
    assert pick({state: 50.0, cql: 90.0}) is None
    # the reading the note's first list gave, reported beside: the state reading as the simplest
    assert pick({state: 50.0, marginal: 50.0 + TIE / 2}, with_state=True) == state
    assert pick({state: 50.0, marginal: 50.0 + 2 * TIE}, with_state=True) == marginal
    assert pick({}) is None


def test_the_ablation_pairs_each_variant_with_cql_aggregating(monkeypatch: pytest.MonkeyPatch) -> None:
    from droneoffline.experiments import ablation_page  # noqa: PLC0415

    state, marginal = ablation_page.VARIANTS[0].name, ablation_page.VARIANTS[1].name
    a, b, c = ablation_page.DATASETS
    found = {
        (ablation_page.BASELINE, a): [(0, 10.0, None), (1, 20.0, None), (2, 30.0, None)],
        (ablation_page.BASELINE, b): [(0, 50.0, None), (1, 50.0, None), (2, 50.0, None)],
        (ablation_page.BASELINE, c): [(0, 80.0, None), (2, 80.0, None)],
        # the seeds come in another order: the pairing is by seed, not by position
        (state, a): [(2, 31.0, -0.5), (0, 14.0, -0.5), (1, 18.0, -0.5)],
        (state, b): [(0, 40.0, -0.5), (1, 60.0, -0.5), (2, 50.0, -0.5)],
        (state, c): [(0, 81.0, -0.5), (1, 99.0, -0.5), (2, 82.0, -0.5)],
        (marginal, a): [(0, 12.0, 0.5)],
    }
    monkeypatch.setattr(ablation_page, "cells", lambda cpu: found)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in ablation_page.paired_lines(Path("unused"))}
    # a: +4, -2, +1 -> mean +1.0, range [-2, +4], 2 of 3 won; b: -10, +10, 0 -> 0.0, 1 of 3;
    # c: seed 1 has no baseline, so 2 seeds: +1, +2
    assert rows[state] == (
        f"| {state} | +1.0 range [-2.0, +4.0] 2/3 | +0.0 range [-10.0, +10.0] 1/3 "
        "| +1.5 range [+1.0, +2.0] 2/2 | (incomplete) |"
    )
    assert rows[marginal].startswith(f"| {marginal} | +2.0 range [+2.0, +2.0] 1/1 |  |  |")
    assert ablation_page.BASELINE not in rows


def test_the_ablation_says_its_pick_and_what_counting_the_state_reading_would_pick(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from droneoffline.experiments import ablation_page as ab  # noqa: PLC0415

    def complete(scores: dict[str, float]) -> dict:
        return {
            (v.name, d): [(s, scores.get(v.name, 40.0), None) for s in ab.SEEDS]
            for v in ab.VARIANTS
            for d in ab.DATASETS
        }

    state, marginal, temperature = ab.VARIANTS[0].name, ab.VARIANTS[1].name, ab.VARIANTS[3].name
    monkeypatch.setattr(ab, "cells", lambda cpu: complete({state: 53.5, temperature: 51.2}))
    text = "\n".join(ab.ablation_lines(Path("unused")))
    assert f"The criterion picks: **{temperature}**." in text
    assert "the state reading (53.5) would be picked." in text
    monkeypatch.setattr(ab, "cells", lambda cpu: complete({state: 45.0, marginal: 51.2}))
    text = "\n".join(ab.ablation_lines(Path("unused")))
    assert f"The criterion picks: **{marginal}**." in text
    assert f"the state reading (45.0) would not be picked: the pick would be {marginal}." in text


def test_the_sac_teachers_note_is_made_again_from_the_shipped_records(tmp_path: Path) -> None:
    import shutil  # noqa: PLC0415

    from droneoffline.experiments import sac_page  # noqa: PLC0415
    from droneoffline.teachers import SHIPPED_DIR  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    committed = root / "docs" / "notes" / "sac-teachers.md"
    note = tmp_path / "sac-teachers.md"
    shutil.copy(committed, note)
    sac_page.write_sac_note(note, SHIPPED_DIR, root / "benchmarks" / "cpu" / "sac")
    assert note.read_text() == committed.read_text(), "run `make results-page` and commit the note"
    # a shipped record's figure that changes reaches the table
    shipped = tmp_path / "shipped"
    shutil.copytree(SHIPPED_DIR, shipped, ignore=shutil.ignore_patterns("*.pt"))
    record = json.loads((shipped / "hover.json").read_text())
    record["final"]["normalized_score"] = 12.34
    (shipped / "hover.json").write_text(json.dumps(record))
    assert sac_page.write_sac_note(note, shipped, root / "benchmarks" / "cpu" / "sac")
    row = "| `sac:hover` | paper's (temperature fixed at 0.001) | 71.5 min | 12.3, 15% success"
    assert row in note.read_text()


def test_adv_cqls_default_is_the_variant_the_ablation_picks() -> None:
    """Until every variant has all its runs the criterion picks nothing and the default stays the
    first implementation; once it picks, the preset's default must be that variant's settings."""
    from droneoffline.algos.registry import PRESETS, get  # noqa: PLC0415
    from droneoffline.experiments.ablation_page import FIRST, chosen_settings  # noqa: PLC0415

    root = Path(__file__).resolve().parents[2]
    chosen = chosen_settings(root / "benchmarks" / "cpu") or FIRST
    for preset in PRESETS:
        config = get("adv-cql").make_config(preset, {}, {})
        assert {k: getattr(config, k) for k in FIRST} == chosen, preset


def test_the_chosen_variants_settings_come_from_its_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from droneoffline.experiments import ablation_page as ab  # noqa: PLC0415

    def complete(best: str) -> dict:
        return {
            (v.name, d): [(s, 60.0 if v.name == best else 50.0, None) for s in ab.SEEDS]
            for v in ab.VARIANTS
            for d in ab.DATASETS
        }

    def kept(folder: str, settings: dict) -> None:
        for d in ab.DATASETS:
            for seed in ab.SEEDS:
                run = tmp_path / folder / d / "adv-cql" / f"seed-{seed}"
                run.mkdir(parents=True)
                (run / "config.json").write_text(json.dumps({"steps": 10000, **settings}))

    marginal, temperature = ab.VARIANTS[1], ab.VARIANTS[3]
    kept(marginal.folder, {"advice": "marginal", "advice_weight": 0.1, "conservative_teacher": 0.0})
    kept(
        temperature.folder,
        {"advice": "marginal", "advice_weight": "temperature", "conservative_teacher": 0.0},
    )
    kept("", {"advice_weight": 0.1})  # the state reading's runs were made before the settings existed
    monkeypatch.setattr(ab, "cells", lambda cpu: complete(marginal.name))
    assert ab.chosen_settings(tmp_path) == {
        "advice": "marginal",
        "advice_weight": 0.1,
        "advice_temperature": False,
        "advice_baseline": "none",
        "advice_density": "gaussian",
        "conservative_teacher": 0.0,
    }
    monkeypatch.setattr(ab, "cells", lambda cpu: complete(temperature.name))
    assert ab.chosen_settings(tmp_path) == {
        "advice": "marginal",
        "advice_weight": 1.0,
        "advice_temperature": True,
        "advice_baseline": "none",
        "advice_density": "gaussian",
        "conservative_teacher": 0.0,
    }
    # the state reading best: a reference, not a candidate; the candidates tie, so the simplest
    monkeypatch.setattr(ab, "cells", lambda cpu: complete(ab.VARIANTS[0].name))
    assert ab.chosen_settings(tmp_path)["advice"] == "marginal"
    assert ab.chosen_settings(tmp_path)["advice_weight"] == 0.1
    # one variant short of a seed: no choice yet
    short = complete(marginal.name)
    short[(ab.VARIANTS[3].name, ab.DATASETS[0])] = short[(ab.VARIANTS[3].name, ab.DATASETS[0])][:2]
    monkeypatch.setattr(ab, "cells", lambda cpu: short)
    assert ab.chosen_settings(tmp_path) is None


def _budget_run(path: str, dataset: str, algo: str, steps: np.ndarray, scores: np.ndarray) -> Any:
    """A finished seed-10 budget run of hover with the curve ``scores`` at ``steps``."""
    from droneoffline.experiments.plots import Run  # noqa: PLC0415

    return Run(
        path=Path(path),
        task="hover",
        algo=algo,
        dataset=dataset,
        seed=10,
        steps=steps,
        scores=scores,
        success=np.zeros(len(steps)),
        done=100_000,
        total=100_000,
        final=(float(scores[-1]), 0.0),
        seconds=600.0,
    )


def test_the_fixed_weight_runs_are_labelled_and_left_out_of_the_studys_budget() -> None:
    from droneoffline.experiments import budget_page  # noqa: PLC0415
    from droneoffline.experiments.plots import Run  # noqa: PLC0415

    steps = np.arange(5_000, 100_001, 5_000)
    flat = np.full(len(steps), 40.0)
    rising = np.linspace(0.0, 60.0, len(steps))

    def run(path: str, scores: np.ndarray) -> Run:
        return _budget_run(path, "hover-medium-replay-v0", "cql", steps, scores)

    table = run("budget/hover-medium-replay-v0/cql/seed-10", flat)
    fixed = run("budget/fixed-weight/hover-medium-replay-v0/cql/seed-10", rising)
    lines = budget_page.budget_lines([table, fixed], 20)
    assert any(line.startswith("| hover-medium-replay-v0 | cql | 10 |") for line in lines)
    assert any(line.startswith("| hover-medium-replay-v0 | cql (fixed weight) | 10 |") for line in lines)
    # the fixed weight's run still rises, yet the study's budget is the table's setting's alone
    assert budget_page.study_of([table, fixed]).per_algo == budget_page.study_of([table]).per_algo
    assert budget_page.study_of([fixed]).per_algo == {}


def test_the_note_shows_how_the_verdicts_lean_on_the_tolerance_and_which_runs_settled_last() -> None:
    from droneoffline.experiments import budget_page  # noqa: PLC0415
    from droneoffline.experiments.plots import Run  # noqa: PLC0415

    # best three at 32, last three at 29.5: 2.5 below, so "plateaued" at the rule's 3 points,
    # "peaked and fell" at 2
    close = np.array([20.0] * 14 + [32.0, 32.0, 32.0, 29.5, 29.5, 29.5])
    # its best evaluation is its last, after a dip: it settles there, where the run stops
    last_best = np.array([20.0] * 9 + [30.0, 20.0, 30.0] + [20.0] * 6 + [17.0, 31.0])
    assert verdict(STEPS, close).verdict == PLATEAU and verdict(STEPS, close, 2.0).verdict == PEAKED
    assert settled_at(STEPS, close, 2.0) == 75_000 and settled_at(STEPS, last_best) == 100_000

    def run(dataset: str, scores: np.ndarray) -> Run:
        return _budget_run(f"budget/{dataset}/bc/seed-10", dataset, "bc", STEPS, scores)

    text = " ".join(budget_page.sensitivity_lines([run("a-v0", close), run("b-v0", last_best)]))
    assert "at 2 points 1 of the 2 verdicts read otherwise (a-v0 bc)" in text
    assert "at 4 points 0 of the 2 verdicts read otherwise" in text
    assert "1 run settled at its last evaluation (b-v0 bc)" in text
    assert "-7.7 to -2.5 points" in text  # the last three against the best three: 22.7 - 30.3, 29.5 - 32
