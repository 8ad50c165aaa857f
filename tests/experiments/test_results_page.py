"""The committed results page is exactly what ``report`` makes from the committed runs."""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from droneoffline.experiments import plots
from droneoffline.experiments.cards import write_cards
from droneoffline.experiments.note_blocks import fill_cells
from droneoffline.experiments.plots import Run
from droneoffline.experiments.plots import suite_checksums as the_suites_checksums  # before conftest's patch
from droneoffline.experiments.report import write_report
from droneoffline.experiments.stats import paired_spread
from droneoffline.experiments.summary import (
    SUMMARY_BEGIN,
    SUMMARY_END,
    best_offline_leads,
    headline_table,
    lead_cell,
    summary_block,
)

REPO = Path(__file__).resolve().parents[2]


def test_the_results_page_is_the_report_of_the_committed_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(REPO)  # the page names the runs by their paths in the repository
    # every committed run that records its data trained on the content the suite records now
    monkeypatch.setattr(plots, "suite_checksums", the_suites_checksums)
    # as `make results-page` passes them: each transfer study that exists
    transfer = tuple(sorted(p for p in Path("benchmarks").glob("transfer*") if p.is_dir()))
    # and the scenario runs' folder, where it exists
    robustness = tuple(p for p in (Path("benchmarks/scenarios"),) if p.is_dir())
    made = write_report(
        Path("benchmarks/cpu"),
        tmp_path / "results.md",
        evaluation=20,
        transfer=transfer,
        table=Path("benchmarks/table.toml"),
        sections=((Path("benchmarks/long"), Path("benchmarks/table-long.toml")),),
        timing=Path("benchmarks/budget"),
        robustness=robustness,
        wide=True,
    )
    committed = REPO / "docs" / "results.md"
    assert made.read_text() == committed.read_text(), "run `make results-page` and commit docs/results.md"
    linked = re.findall(r"\]\((figures/[^)]+)\)", committed.read_text())
    for figure in linked:
        assert (committed.parent / figure).is_file(), figure
        assert (tmp_path / figure).is_file(), figure
    # the figures folder holds the page's figures and no others (none left from older runs)
    kept = {f"figures/{p.name}" for p in (committed.parent / "figures").iterdir()}
    assert kept == set(linked), f"not on the page: {sorted(kept - set(linked))}"


def test_the_readmes_summary_table_is_made_from_the_committed_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    text = (REPO / "README.md").read_text()
    block = text.split(SUMMARY_BEGIN, 1)[1].split(SUMMARY_END, 1)[0].strip()
    made = summary_block(
        Path("benchmarks/cpu"),
        evaluation=20,
        table=Path("benchmarks/table.toml"),
        sections=((Path("benchmarks/long"), Path("benchmarks/table-long.toml")),),
    )
    assert block == made, "run `make results-page`"
    assert headline_table(Path("benchmarks/cpu"), 20, Path("benchmarks/table.toml")) in block


def test_the_cards_measured_sections_are_made_from_the_committed_runs_and_gap_reports(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(REPO)
    recipes = tmp_path / "datasets"
    recipes.mkdir()
    for path in (REPO / "datasets").iterdir():
        if path.suffix in (".toml", ".md", ".json"):
            shutil.copy(path, recipes)
    (recipes / "replay").symlink_to(REPO / "datasets" / "replay")
    changed = write_cards(recipes, Path("benchmarks/cpu"), Path("benchmarks/gap"))
    assert not changed, f"run `make results-page` and commit {', '.join(p.name for p in changed)}"


def test_with_a_plan_the_summary_has_the_plans_datasets_in_its_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(REPO)
    plan = tmp_path / "table.toml"
    datasets = ["zigzag-medium-replay-v0", "hover-expert-v0", "hover-nothing-v9"]  # the last: no runs
    plan.write_text(f"seeds = [0]\n[[group]]\ndatasets = {datasets}\nalgos = ['bc']\n".replace("'", '"'))
    rows = headline_table(Path("benchmarks/cpu"), evaluation=20, table=plan).splitlines()[2:]
    assert [row.split(" | ")[0].lstrip("| ") for row in rows] == datasets[:2]


def test_the_summarys_lead_is_the_best_pure_offline_method_paired_with_the_better_baseline() -> None:
    """ADV-CQL adds teacher episodes, and a variant is not the algorithm: neither is the lead."""

    def run(algo: str, seed: int, score: float, **settings: object) -> Run:
        plain = {"preset": "cpu", "steps": 10_000}
        return Run(
            Path(f"{algo}-{seed}"), "hover", algo, "hover-medium-replay-v0", seed,
            np.array([10_000]), np.array([score]), np.array([0.0]), 10_000, 10_000,
            {**plain, **settings},
        )  # fmt: skip

    runs = [run("bc", 0, 10.0), run("bc", 1, 30.0), run("bc-10", 0, 20.0), run("bc-10", 1, 20.0)]
    runs += [run("cql", 0, 24.0), run("cql", 1, 31.0), run("td3+bc", 0, 21.0), run("td3+bc", 1, 25.0)]
    runs += [run("adv-cql", 0, 90.0), run("adv-cql", 1, 90.0)]
    runs += [run("cql", 0, 80.0, initial_temperature=0.5), run("cql", 1, 80.0, initial_temperature=0.5)]
    lead = best_offline_leads(runs)["hover-medium-replay-v0"]
    # cql: 24 - max(10, 20) = +4, 31 - max(30, 20) = +1; td3+bc: +1 and -5
    assert (lead["algo"], lead["differences"], lead["wins"]) == ("cql", [4.0, 1.0], 2)
    assert lead["mean_difference"] == 2.5


def test_a_lead_shows_its_seeds_range_below_five_seeds_and_an_interval_from_five() -> None:
    one = {
        "algo": "cql",
        "mean_difference": 4.8,
        "wins": 1,
        "seeds": [0],
        "paired": paired_spread(np.array([4.8])),
    }
    assert lead_cell(one) == "cql +4.8, 1 seed so far"
    diffs = np.array([1.0, 8.6])
    two = {**one, "mean_difference": 4.8, "seeds": [0, 1], "paired": paired_spread(diffs)}
    assert lead_cell(two) == "cql +4.8, range [+1.0, +8.6], 1/2"
    five = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    many = {**one, "mean_difference": 3.0, "seeds": list(range(5)), "wins": 5, "paired": paired_spread(five)}
    assert lead_cell(many).startswith("cql +3.0, 95% CI [+") and lead_cell(many).endswith(", 5/5")
    assert lead_cell(None) == ""


def test_every_committed_offline_run_records_the_content_hash_it_trained_on() -> None:
    from droneoffline.algos import registry  # noqa: PLC0415
    from droneoffline.runs import recorded_data  # noqa: PLC0415

    checksums = the_suites_checksums()
    untied, stale = [], []
    for cfg_path in sorted((REPO / "benchmarks").rglob("config.json")):
        run = cfg_path.parent
        algo = json.loads(cfg_path.read_text())["algo"]
        if registry.get(algo).online:
            continue  # SAC teachers train online: no dataset
        record = recorded_data(run)
        if record is None:
            untied.append(str(run.relative_to(REPO)))
            continue
        alias = str(record["dataset"]).removeprefix("droneoffline/").replace("/", "-")
        kept_apart = "first-recording" in run.parts  # runs on a replaced recording, kept for the record
        if not kept_apart and checksums.get(alias) != record["sha256"]:
            stale.append(str(run.relative_to(REPO)))
    assert not untied, f"{len(untied)} runs without data.json, e.g. {untied[:3]}"
    assert not stale, f"{len(stale)} runs trained on content the suite no longer records, e.g. {stale[:3]}"


def _blocks_hold(begin: re.Pattern[str], fill: Callable[[str], str]) -> int:
    """How many blocks of ``begin`` the committed notes hold; each note as ``fill`` makes it again."""
    blocks = 0
    for note in sorted((REPO / "docs" / "notes").glob("*.md")):
        text = note.read_text()
        blocks += len(begin.findall(text))
        assert fill(text) == text, f"run `make results-page` and commit {note.name}"
    return blocks


def test_the_cells_the_notes_quote_are_the_committed_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    from droneoffline.algos.registry import names  # noqa: PLC0415
    from droneoffline.experiments.note_blocks import CELLS_BEGIN, fill_cells, plain_runs  # noqa: PLC0415

    monkeypatch.chdir(REPO)
    monkeypatch.setattr(plots, "suite_checksums", the_suites_checksums)
    runs = plain_runs(Path("benchmarks/cpu"), tuple(names()), 20)
    assert _blocks_hold(CELLS_BEGIN, lambda text: fill_cells(text, runs)) >= 1


def test_the_paired_differences_the_notes_quote_are_the_committed_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from droneoffline.experiments.note_blocks import (  # noqa: PLC0415
        PAIRED_BEGIN,
        cpu_cells,
        fill_paired,
        preset_cells,
    )

    monkeypatch.chdir(REPO)
    monkeypatch.setattr(plots, "suite_checksums", the_suites_checksums)
    cells = cpu_cells(Path("benchmarks/cpu"), 20)
    # as `make results-page` passes them: the long preset's runs for the blocks `at long`
    others = {"long": preset_cells(Path("benchmarks/long"), "long", 20)}
    assert _blocks_hold(PAIRED_BEGIN, lambda text: fill_paired(text, cells, others)) >= 5


def test_a_paired_block_pairs_by_seed_with_the_better_baseline_on_each() -> None:
    from droneoffline.experiments.note_blocks import fill_paired  # noqa: PLC0415
    from droneoffline.experiments.table import Column  # noqa: PLC0415

    d = "hover-expert-v0"
    cells = {
        (d, Column("bc")): {0: 50.0, 1: 60.0, 2: 70.0},
        (d, Column("bc-10")): {0: 55.0, 1: 40.0},  # seed 2 not run: left out against both
        (d, Column("cql")): {0: 58.0, 1: 66.0, 2: 80.0},
        (d, Column("cql", aggregate=True)): {0: 45.0},
    }

    def block(algos: str, base: str) -> str:
        return fill_paired(f"<!-- paired: {d} {algos} minus {base} -->\nold\n<!-- end of paired -->", cells)

    assert f"| {d} | cql | 3 | +8.0 | range [+6.0, +10.0] | 3/3 |" in block("cql", "bc")
    best = block("cql,cql+aggregation", "bc,bc-10")
    assert f"| {d} | cql | 2 | +4.5 | range [+3.0, +6.0] | 2/2 |" in best  # 58-55, 66-60
    assert f"| {d} | cql+aggregation | 1 | -10.0 | range [-10.0, -10.0] | 0/1 |" in best
    assert "old" not in best and f"| {d} | iql | 0 | no seed of both committed | | |" in block("iql", "bc")
    # the tally counts complete cells alone: cql's 3 seeds against bc, not its 2 against the better
    tally_bc = (
        "cql against bc, on the 1 of 1 datasets with 3 seeds of both: ahead on every seed on 1 "
        "(hover-expert-v0), behind on every seed on 0, either way on 0."
    )
    tally_best = (
        "cql against bc or bc-10, on the 0 of 1 datasets with 3 seeds of both: ahead on every seed "
        "on 0, behind on every seed on 0, either way on 0. 1 not complete yet."
    )
    assert tally_bc in block("cql", "bc") and tally_best in best


def test_an_ablation_folders_runs_pair_as_their_variant_and_the_defaults_as_a_table_cell_too(
    tmp_path: Path,
) -> None:
    from droneoffline.experiments.note_blocks import cpu_cells, fill_paired  # noqa: PLC0415
    from droneoffline.experiments.table import Column  # noqa: PLC0415

    d = "hover-medium-replay-v0"
    for variant in ("state-0.1", "marginal-temperature"):  # the first reading, and the default's own runs
        src = REPO / "benchmarks/cpu/ablation" / variant / d / "adv-cql/seed-0"
        shutil.copytree(src, tmp_path / "ablation" / variant / d / "adv-cql/seed-0")
    cells = cpu_cells(tmp_path, 20)
    assert set(cells) == {
        (d, Column("adv-cql", variant="state-0.1")),
        (d, Column("adv-cql", variant="marginal-temperature")),
        (d, Column("adv-cql")),  # the default's runs are the table's cell as well
    }
    state = cells[(d, Column("adv-cql", variant="state-0.1"))][0]
    default = cells[(d, Column("adv-cql"))][0]
    assert cells[(d, Column("adv-cql", variant="marginal-temperature"))][0] == default != state
    text = f"<!-- paired: {d} adv-cql@state-0.1 minus adv-cql -->\nold\n<!-- end of paired -->"
    row = f"| {d} | adv-cql@state-0.1 | 1 | {state - default:+.1f} |"
    assert row in fill_paired(text, cells)


def test_the_card_figures_the_notes_quote_are_the_committed_cards() -> None:
    from droneoffline.experiments.note_blocks import CARDS_BEGIN, fill_card_figures  # noqa: PLC0415

    assert _blocks_hold(CARDS_BEGIN, lambda text: fill_card_figures(text, REPO / "datasets")) >= 3
    made = fill_card_figures(
        "<!-- card figures: hover-noisy-expert-v1,hover-nowhere-v9 -->\nold\n<!-- end of card figures -->",
        REPO / "datasets",
    )
    assert "| hover-nowhere-v9 | no card | not measured | not measured |" in made and "old" not in made


def test_a_cells_block_is_made_from_the_runs_it_names() -> None:
    def run(dataset: str, algo: str, seed: int, score: float) -> Run:
        one = np.array([1000])
        return Run(Path(f"/r/{algo}/{seed}"), "hover", algo, dataset, seed, one, np.array([score]), one * 0)

    runs = [run("hover-expert-v0", "bc", s, v) for s, v in ((0, 90.0), (1, 100.0))]
    text = "a\n<!-- cells: hover-expert-v0 bc,cql -->\nstale\n<!-- end of cells -->\nb\n"
    made = fill_cells(text, runs)
    assert "| hover-expert-v0 | bc | 2 | 95.0 +- 5.0 | [90.0, 100.0] |" in made
    assert "| hover-expert-v0 | cql | 0 | no committed run | |" in made
    assert "stale" not in made and made.startswith("a\n") and made.endswith("<!-- end of cells -->\nb\n")


def test_a_wide_page_opens_with_the_front_matter_and_report_may_write_it_again(tmp_path: Path) -> None:
    from droneoffline.experiments.plots import ResultsError  # noqa: PLC0415
    from droneoffline.experiments.report import PAGE_HEAD, WIDE_FRONT, check_page_target  # noqa: PLC0415

    page = (REPO / "docs" / "results.md").read_text()
    assert page.startswith(WIDE_FRONT + PAGE_HEAD)  # as `make results-page` writes it
    ours, theirs = tmp_path / "ours.md", tmp_path / "theirs.md"
    ours.write_text(WIDE_FRONT + PAGE_HEAD + "benchmarks/cpu\n")
    check_page_target(ours)  # a page report made, wide or not, is replaced
    theirs.write_text(WIDE_FRONT + "# Notes of mine\n")
    with pytest.raises(ResultsError, match="is not a page `report` made"):
        check_page_target(theirs)


def test_a_paired_block_at_a_preset_reads_that_presets_runs_alone(tmp_path: Path) -> None:
    from droneoffline.experiments.note_blocks import fill_paired, preset_cells  # noqa: PLC0415
    from droneoffline.experiments.plots import ResultsError  # noqa: PLC0415
    from droneoffline.experiments.table import Column  # noqa: PLC0415

    d = "hover-medium-replay-v0"
    cpu = {(d, Column("cql")): {0: 20.0}, (d, Column("bc")): {0: 10.0}}
    long = {(d, Column("cql")): {0: 35.0}, (d, Column("bc")): {0: 12.0}}

    def block(suffix: str, others: dict | None) -> str:
        text = f"<!-- paired: {d} cql minus bc{suffix} -->\nold\n<!-- end of paired -->"
        return fill_paired(text, cpu, others)

    assert f"| {d} | cql | 1 | +10.0 |" in block("", {"long": long})
    assert f"| {d} | cql | 1 | +23.0 |" in block(" at long", {"long": long})
    with pytest.raises(ResultsError, match="the long preset's runs"):
        block(" at long", None)
    # a folder of cpu runs holds no cell of the long preset, and the cpu cells it does
    src = REPO / "benchmarks/cpu" / d / "bc/seed-0"
    shutil.copytree(src, tmp_path / d / "bc/seed-0")
    assert preset_cells(tmp_path, "long", 20) == {}
    assert set(preset_cells(tmp_path, "cpu", 20)) == {(d, Column("bc"))}
