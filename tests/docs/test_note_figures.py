"""The figures the notes' prose (and the other user pages') quotes, computed again from the
committed files they come from.

Tables are generated between markers (``make results-page``); the sentences around them quote
figures too. Each test here computes a sentence's figures from the committed record (the
cards' ``datasets/measured.json``, the shipped SAC records, the runs' ``metrics.csv``) and
asserts the note says exactly that: a changed record, or a figure typed wrong, fails here.
"""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from droneoffline.experiments.plots import find_runs, split_finished, use_saved_evaluations
from droneoffline.experiments.report import HOVER_ROW, shifted_scenarios
from droneoffline.experiments.robustness import flown_over, flown_runs, row_costs

ROOT = Path(__file__).resolve().parents[2]
NOTES = ROOT / "docs" / "notes"


@pytest.fixture(scope="module")
def measured() -> dict:
    return json.loads((ROOT / "datasets" / "measured.json").read_text())


def _note(name: str) -> str:
    """A page under docs/notes (or, named ``../page.md``, any page under docs)."""
    # the prose wraps at any space: compare with every run of whitespace as one space
    return " ".join((NOTES / name).read_text().split())


def _says(note: str, *phrases: str) -> None:
    text = _note(note)
    missing = [p for p in phrases if p not in text]
    shown = (NOTES / note).resolve().relative_to(ROOT)
    assert not missing, f"{shown} should say (from the committed files): {missing}"


def _scores(measured: dict, dataset: str, algo: str = "bc") -> dict[int, float]:
    entry = measured[dataset][algo]
    return dict(zip(entry["seeds"], entry["scores"], strict=True))


def _kind(measured: dict, marker: str) -> list[str]:
    return sorted(d for d in measured if marker in d)


def test_the_cards_note_quotes_the_noisy_experts_bc_seeds(measured: dict) -> None:
    z0, z1 = _scores(measured, "zigzag-noisy-expert-v0"), _scores(measured, "zigzag-noisy-expert-v1")
    good = [z[s] for z in (z0, z1) for s in (0, 2)]
    f0, f1 = (
        sorted(_scores(measured, d).values())
        for d in ("flythrugate-noisy-expert-v0", "flythrugate-noisy-expert-v1")
    )
    _says(
        "cards.md",
        f"seed 1 at {z0[1]:.1f} and {z1[1]:.1f}, seeds 0 and 2 at {min(good):.0f}-{max(good):.0f}",
        f"on noisy-expert-v0 {f0[0]:.1f} to {f0[-1]:.1f}, on noisy-expert-v1 {f1[0]:.1f} to {f1[-1]:.1f}",
    )


def test_the_cards_note_quotes_the_action_gaps(measured: dict) -> None:
    def gaps(datasets: list[str]) -> list[float]:
        return sorted(measured[d]["gap"]["gap_teacher_data"] for d in datasets if "gap" in measured[d])

    noisy = gaps([d for d in measured if "-noisy-expert-v" in d])
    sac = gaps([d for d in measured if "-medium-v2" in d or "-medium-v3" in d])
    random = {
        d.split("-")[0]: measured[d]["gap"]["gap_teacher_data"]
        for d in _kind(measured, "-random-v0")
        if "gap" in measured[d]
    }
    moving = sorted(v for task, v in random.items() if task in ("hover", "zigzag", "flythrugate"))
    _says(
        "cards.md",
        f"worth {noisy[0]:+.2f} to {noisy[-1]:+.2f} (discounted return)",
        f"no more than its own draw ({sac[0]:+.2f} to {sac[-1]:+.2f})",
        f"{moving[0]:+.2f} to {moving[-1]:+.2f} on hover, zigzag and flythrugate, "
        f"{random['takeoff']:+.2f} on takeoff",
    )


def test_the_cards_note_quotes_the_mixes_and_medium_expert(measured: dict) -> None:
    mixes = {d: measured[d]["bc"]["mean"] for d in _kind(measured, "-noisy-expert-mix-v")}
    collapsed = _scores(measured, "zigzag-noisy-expert-mix-v1")
    others = sorted(v for d, v in mixes.items() if d != "zigzag-noisy-expert-mix-v1")
    gate = measured["flythrugate-medium-expert-v2"]["bc"]
    by_score = sorted(gate["scores"], reverse=True)
    success = [
        json.loads(
            (
                ROOT
                / "benchmarks"
                / "cpu"
                / "flythrugate-medium-expert-v2"
                / "bc"
                / f"seed-{s}"
                / "evaluations.json"
            ).read_text()
        )[0]
        for s in gate["seeds"]
    ]
    partial = [e["success_rate"] for e in sorted(success, key=lambda e: -e["normalized_score"])[1:]]
    stds = {d: measured[d]["bc"]["std"] for d in _kind(measured, "-medium-expert-v2")}
    assert max(stds, key=stds.get) == "flythrugate-medium-expert-v2"  # "the widest of the kind"
    v3 = [measured[f"{t}-medium-expert-v3"] for t in ("hover", "zigzag")]
    _says(
        "cards.md",
        f"BC scores {others[0]:.0f} to {others[-1]:.0f}",
        f"as on zigzag's noisy-expert data: {collapsed[1]:.1f})",
        f"every time ({by_score[0]:.1f}), the other two in {partial[0]:.0%} and {partial[1]:.0%} "
        f"of the episodes ({by_score[1]:.1f}, {by_score[2]:.1f})",
        f"the spread over seeds ({gate['std']:.1f})",
        f"BC {v3[0]['bc']['mean']:.1f} and {v3[1]['bc']['mean']:.1f}, "
        f"10%-BC {v3[0]['bc-10']['mean']:.1f} and {v3[1]['bc-10']['mean']:.1f}",
    )


def test_the_cards_note_quotes_the_replay_filters_lead(measured: dict) -> None:
    def lead(d: str) -> float:
        return measured[d]["bc-10"]["mean"] - measured[d]["bc"]["mean"]

    replay = {d: lead(d) for d in _kind(measured, "-medium-replay-v")}
    full = sorted(lead(d) for d in _kind(measured, "-full-replay-v"))
    below = [d for d, v in replay.items() if v < 0]
    assert below == ["takeoff-medium-replay-v1"] and min(full) > 0  # "on every replay dataset but one"
    above = sorted(v for v in replay.values() if v >= 0)
    one = measured["takeoff-medium-replay-v1"]
    z, h = measured["zigzag-full-replay-v0"], measured["hover-full-replay-v0"]
    random = [measured[d][a]["mean"] for d in _kind(measured, "-random-v0") for a in ("bc", "bc-10")]
    _says(
        "cards.md",
        f"by {above[0]:.0f}-{above[-1]:.0f} points on medium-replay and "
        f"{full[0]:.0f}-{full[-1]:.0f} on full-replay",
        f"it is {-replay['takeoff-medium-replay-v1']:.1f} below, {one['bc-10']['mean']:.1f} against "
        f"{one['bc']['mean']:.1f})",
        f"zigzag-full-replay-v0 gives BC {z['bc']['mean']:.1f} and 10%-BC {z['bc-10']['mean']:.1f}, "
        f"hover-full-replay-v0 {h['bc']['mean']:.1f} and {h['bc-10']['mean']:.1f}",
        f"BC and 10%-BC on them reach {min(random):.0f}-{max(random):.0f}",
    )


def _temps(run: str) -> dict[int, float]:
    with (ROOT / "benchmarks" / "cpu" / "sac" / run / "seed-0" / "metrics.csv").open() as f:
        return {int(r["step"]): float(r["temp"]) for r in csv.DictReader(f) if r.get("temp")}


def test_the_sac_note_quotes_the_learned_temperature_and_its_gain() -> None:
    hover, zigzag = _temps("hover-learned-temperature"), _temps("zigzag-learned-temperature")
    shipped = ROOT / "droneoffline" / "teachers" / "shipped"

    def final(name: str) -> float:
        return json.loads((shipped / f"{name}.json").read_text())["final"]["normalized_score"]

    late = [v for temps in (hover, zigzag) for step, v in temps.items() if step >= 40_000]
    # "0.14 by step 10,000 and 0.02 by 20,000": both runs, to the figures' precision
    for temps in (hover, zigzag):
        assert (f"{temps[10_000]:.2f}", f"{temps[20_000]:.2f}") == ("0.14", "0.02")
    _says(
        "sac-teachers.md",
        "0.14 by step 10,000 and 0.02 by 20,000",
        f"stays between {min(late):.3f} and {max(late):.3f} from step 40,000 to the end",
        f"({hover[200_000]:.3f} on hover, {zigzag[200_000]:.3f} on zigzag at step 200,000)",
        f"(hover {final('hover-learned') - final('hover'):+.1f}, zigzag "
        f"{final('zigzag-learned') - final('zigzag'):+.1f} normalised",
    )


def _card(dataset: str) -> dict[str, str]:
    """The rows of a dataset card's table (``datasets/<dataset>.md``), by their label."""
    rows = {}
    for line in (ROOT / "datasets" / f"{dataset}.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and cells[0]:
            rows[cells[0]] = cells[1]
    return rows


def _checkpoints(run: str) -> dict[int, dict]:
    path = ROOT / "benchmarks" / "cpu" / "sac" / run / "seed-0" / "checkpoints.json"
    return {int(c["step"]): c for c in json.loads(path.read_text())}


def _last_temps(datasets: tuple[str, ...]) -> list[float]:
    """The last ``temp`` of every committed CQL run of the datasets."""
    temps = []
    for metrics in sorted(
        m for d in datasets for m in (ROOT / "benchmarks" / "cpu" / d).glob("cql/seed-*/metrics.csv")
    ):
        with metrics.open() as f:
            temps.append(float([r for r in csv.DictReader(f) if r.get("temp")][-1]["temp"]))
    return temps


def _data_row(c: dict[str, str]) -> str:
    """The note's data-table columns after the cut: transitions, episodes, mean length, crashes, score."""
    cols = ("Steps (transitions)", "Episodes", "Mean episode length", "Crash rate", "Normalised score")
    return "| " + " | ".join(c[k] for k in cols) + " |"


def test_the_medium_replay_check_quotes_its_buffers_cards() -> None:
    hover, zigzag = _card("hover-medium-replay-v0"), _card("zigzag-medium-replay-v0")
    phrases = [
        f"hover {hover['Crash rate']} of {hover['Episodes']} episodes, zigzag {zigzag['Crash rate']} of "
        f"{zigzag['Episodes']}; the data score {hover['Normalised score']} and {zigzag['Normalised score']}",
    ]
    for dataset in ("hover-medium-replay-v0", "hover-medium-replay-v1", "zigzag-medium-replay-v1"):
        phrases.append(_data_row(_card(dataset)))
    learned = {
        "hover": _checkpoints("hover-learned-temperature"),
        "zigzag": _checkpoints("zigzag-learned-temperature"),
    }
    for task, cut in (("hover", 40_000), ("zigzag", 46_000)):
        c = _card(f"{task}-medium-replay-v2")
        assert c["Steps (transitions)"] == f"{cut:,}"
        phrases.append(
            f"| {task}-medium-replay-v2 | step {cut:,} ({learned[task][cut]['normalized_score']:.1f}) "
            + _data_row(c)
        )
    crashes = sorted(
        float(_card(d)["Crash rate"].rstrip("%"))
        for d in (
            "hover-medium-replay-v0",
            "zigzag-medium-replay-v0",
            "hover-medium-replay-v2",
            "zigzag-medium-replay-v2",
        )
    )
    phrases.append(f"buffers are {crashes[0]:.1f}-{crashes[-1]:.1f}% crashes")
    _says("medium-replay-check.md", *phrases)


def test_the_medium_replay_check_quotes_the_checkpoints_and_the_runs() -> None:
    sac = _checkpoints("hover")
    at = {step: sac[step] for step in (52_000, 53_000, 54_000, 55_000)}
    assert round(at[53_000]["crash_rate"] * at[53_000]["episodes"]) == 1  # "with one crash in 20 episodes"
    assert at[52_000]["crash_rate"] == 1.0  # "crashed in all 20"
    with (
        ROOT / "benchmarks" / "cpu" / "zigzag-medium-replay-v0" / "iql" / "seed-1" / "metrics.csv"
    ).open() as f:
        iql = {int(r["step"]): float(r["normalized_score"]) for r in csv.DictReader(f)}
    v0 = _last_temps(("hover-medium-replay-v0", "zigzag-medium-replay-v0"))
    five = tuple(
        f"{t}-medium-replay-{v}"
        for t, v in (("hover", "v0"), ("hover", "v1"), ("hover", "v2"), ("zigzag", "v0"), ("zigzag", "v2"))
    )
    every = _last_temps(five)
    assert len(v0) == 6 and len(every) == 15  # 3 seeds of hover v0 and zigzag v0; of the five datasets

    def crash(algos: tuple[str, ...]) -> list[float]:
        means = []
        for task in ("hover", "zigzag"):
            for algo in algos:
                runs = sorted(
                    (ROOT / "benchmarks" / "cpu" / f"{task}-medium-replay-v2" / algo).glob("seed-*")
                )
                finals = [json.loads((r / "evaluations.json").read_text())[0]["crash_rate"] for r in runs]
                means.append(100 * sum(finals) / len(finals))
        return sorted(means)

    learners, baselines = crash(("cql", "iql", "td3+bc")), crash(("bc", "bc-10"))
    _says(
        "medium-replay-check.md",
        f"step 53,000 scored {at[53_000]['normalized_score']:.1f} with one crash in 20 episodes",
        f"(52,000: {at[52_000]['normalized_score']:.1f})",
        f"in {at[54_000]['crash_rate']:.0%} and {at[55_000]['crash_rate']:.0%} (54,000: "
        f"{at[54_000]['normalized_score']:.1f}; 55,000: {at[55_000]['normalized_score']:.1f})",
        f"is still {min(v0):.2f}-{max(v0):.2f}",
        f"zigzag seed 1: {iql[7000]:.1f} at 7,000 updates, {iql[8000]:.1f} at 8,000",
        f"CQL's temperature ends at {min(every):.2f}-{max(every):.2f} in every CQL run of the five datasets",
        f"crash in {learners[0]:.0f}-{learners[-1]:.0f}% of their 20 evaluation episodes, the baselines in "
        f"{baselines[0]:.0f}-{baselines[-1]:.0f}%",
    )


def _timings(name: str) -> dict[str, str]:
    """A committed timing script's output: one ``key value`` line a figure."""
    found = {}
    for line in (ROOT / "benchmarks" / "timings" / f"{name}.txt").read_text().splitlines():
        words = line.split()
        if not words:
            continue
        # keys are one word ("build 324 s") or two ("built bytes 1250000000")
        key_len = 2 if len(words) >= 3 and not words[1][0].isdigit() else 1
        found[" ".join(words[:key_len])] = " ".join(words[key_len:])
    return found


def test_the_getting_data_page_quotes_its_committed_timings() -> None:
    t = _timings("getting-data")
    page = " ".join((ROOT / "docs" / "getting-data.md").read_text().split())
    built, archives = int(t["built datasets"]), int(t["archives"])
    assert int(t["build matches"]) == built and int(t["verify matches"]) == archives  # "every one matched"
    phrases = [
        f"Measured on {t['date']} on the {t['cores']}-core development machine",
        f"({built} datasets, {int(t['built bytes']) / 1e9:.2f} GB)",
        f"({archives} archives, {int(t['release bytes']) / 1e6:.0f} MB)",
        f"`droneoffline datasets build --all --workers 2` | {t['build']} |",
        f"`droneoffline datasets release --all --out release` | {t['release']} |",
        f"`droneoffline datasets get --all --mirror http://127.0.0.1:8765/` | {t['get']} |",
        f"`droneoffline datasets verify` | {t['verify']} |",
        f"`droneoffline datasets get hover-noisy-expert-v1` | {t['get-one']} |",
        f"Every one of the {built} built datasets matched its recorded content hash, and so did every one "
        f"of the {archives} downloaded ones",
    ]
    missing = [p for p in phrases if p not in page]
    assert not missing, (
        f"docs/getting-data.md should say (from benchmarks/timings/getting-data.txt): {missing}"
    )


def test_the_test_suites_time_is_the_committed_measurement() -> None:
    t = _timings("make-test")
    seconds = int(t["wall"].split()[0])
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"(about {round(seconds / 60)} minutes on {t['cores']} cores)" in readme
    _says("speed.md", f"{t['passed']} tests in {seconds} s on {t['date']}")


def test_the_demos_time_is_the_committed_measurement() -> None:
    t = _timings("make-demo")
    first, again = (int(t[key].split()[0]) for key in ("install", "pipeline"))
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert (
        f"about {round(first / 60)} minutes on {t['cores']} cores in a fresh clone, with the "
        f"install, and {again} s once the environment is in place"
    ) in readme


@pytest.mark.slow
def test_clipping_puts_the_share_the_docs_say_of_hovers_noisy_actions_on_a_bound() -> None:
    """Built from its recipe (a few seconds): the share of hover-noisy-expert-v0's action
    coordinates exactly on +-1, the reason its v1 truncates instead."""
    import minari  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415
    from typer.testing import CliRunner  # noqa: PLC0415

    from droneoffline.cli import app  # noqa: PLC0415

    built = CliRunner().invoke(app, ["datasets", "build", "hover-noisy-expert-v0", "--workers", "1"])
    assert built.exit_code == 0, built.output
    data = minari.load_dataset("droneoffline/hover/noisy-expert-v0")
    actions = np.concatenate([ep.actions for ep in data.iterate_episodes()])
    share = f"{np.mean(np.abs(actions) >= 1.0):.0%}"
    _says("medium-data.md", f"{share} of hover-noisy-expert-v0's action coordinates")
    versioning = " ".join((ROOT / "docs" / "versioning.md").read_text().split())
    assert f"clipping put {share} of hover's action coordinates on a bound" in versioning


#: Where the reference table's ADV-CQL runs of the state reading (the first implementation) are
#: kept, which the notes' ADV-CQL figures are about.
STATE_RUNS = ROOT / "benchmarks" / "cpu" / "ablation/state-0.1"


def _run(folder: str, algo: str, seed: int) -> Path:
    return (STATE_RUNS if algo == "adv-cql" else ROOT / "benchmarks" / "cpu") / folder / algo / f"seed-{seed}"


def _curve(folder: str, algo: str, seed: int) -> list[dict[str, float]]:
    path = _run(folder, algo, seed) / "metrics.csv"
    with path.open() as f:
        return [{k: float(v) for k, v in r.items() if v not in (None, "")} for r in csv.DictReader(f)]


def _final(folder: str, algo: str, seed: int) -> dict:
    path = _run(folder, algo, seed) / "evaluations.json"
    return next(e for e in json.loads(path.read_text()) if e["episodes"] == 20 and not e.get("scenario"))


#: the reference table's nine datasets, by the folders their cpu runs are kept in (ids before 1.0)
TABLE_FOLDERS = (
    "hover-medium-replay-v0",
    "zigzag-medium-replay-v0",
    "takeoff-medium-replay-v0",
    "hover_downfall-medium-replay-v0",
    "flythrugate-medium-replay-v0",
    "hover-medium-v1",
    "hover-medium-v2",
    "hover-medium-expert-v1",
    "hover-expert-v0",
)
SEEDS = (0, 1, 2)


def test_the_reference_table_notes_findings_are_the_committed_runs() -> None:
    ahead = [
        f
        for f in TABLE_FOLDERS
        if all(
            _final(f, "adv-cql", s)["normalized_score"] > _final(f, "cql", s)["normalized_score"]
            for s in SEEDS
        )
    ]
    # "ADV-CQL is ahead of CQL on every seed on one dataset of the nine, the gate task's replay data"
    assert ahead == ["flythrugate-medium-replay-v0"], ahead
    # takeoff: below random, every final episode a crash; ADV-CQL's evaluations crash-free for a while
    for algo in ("cql", "adv-cql"):
        for s in SEEDS:
            final = _final("takeoff-medium-replay-v0", algo, s)
            assert final["normalized_score"] < 0 and final["crash_rate"] == 1.0
    held = []
    for s in SEEDS:
        curve = _curve("takeoff-medium-replay-v0", "adv-cql", s)
        first_crash = next((i for i, r in enumerate(curve) if r["crash_rate"] > 0), None)
        assert first_crash is not None and first_crash > 0, f"seed {s}: 'then crash' needs a crash-free start"
        held.append(int(curve[first_crash - 1]["step"]))
    iql = [_curve("hover-medium-expert-v1", "iql", s) for s in SEEDS]
    peaks = [max(c, key=lambda r: r["normalized_score"]) for c in iql]
    for s, c in zip(SEEDS, iql, strict=True):  # "then falls far below BC by 10,000"
        assert c[-1]["normalized_score"] < _final("hover-medium-expert-v1", "bc", s)["normalized_score"] - 20
    cql = [
        {int(r["step"]): r["normalized_score"] for r in _curve("hover-medium-expert-v1", "cql", s)}
        for s in SEEDS
    ]
    early, late = sorted(c[1000] for c in cql), sorted(c[10_000] for c in cql)
    scores, steps = sorted(p["normalized_score"] for p in peaks), sorted(int(p["step"]) for p in peaks)
    _says(
        "reference-table.md",
        f"hold with no crash for {min(held):,}-{max(held):,} updates on each seed",
        f"IQL peaks at {scores[0]:.0f}-{scores[-1]:.0f} after {steps[0]:,}-{steps[-1]:,} updates",
        f"go from {early[0]:.0f}-{early[-1]:.0f} at 1,000 updates to {late[0]:.0f}-{late[-1]:.0f} at 10,000",
    )


def _speed_rows() -> list[dict]:
    """The committed output of ``benchmarks/timings/speed.sh``: one JSON object a line."""
    lines = (ROOT / "benchmarks" / "timings" / "speed.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.startswith("{")]


def _rates(rows: list[dict]) -> dict[tuple[str, str | None], float]:
    """Updates per second by (algo, update) from `bench train` rows. ADV-CQL's fused rate is its
    default advice's; its d3rlpy rate is at the state reading, the only advice that path runs
    (rows made before `bench train` tagged the advice have one ADV-CQL row a path: that one)."""
    out: dict[tuple[str, str | None], float] = {}
    for r in rows:
        if r.get("bench") != "train" or "algo" not in r:
            continue
        if r.get("advice") == "state, 0.1" and r.get("update") != "d3rlpy":
            continue  # the state reading on the fused path: the two paths' comparison, not the rate
        out[(r["algo"], r.get("update"))] = r["updates_per_s"]
    return out


def test_the_speed_note_quotes_the_compiled_paths_committed_timing() -> None:
    rows = _speed_rows()
    machine = next(r for r in rows if r["bench"] == "machine")
    # the first `bench train` call is the one with the compiled path (it ends at its sampler row)
    first = rows[: next(i for i, r in enumerate(rows) if r["bench"] == "sample")]
    rate = {k: v for k, v in _rates(first).items() if k[1]}
    ratios = next(r for r in first if "cql_compiled_over_fused" in r)
    phrases = [f"On {machine['date']}, both cores idle, `benchmarks/timings/speed.sh`"]
    for algo, key, name in (("cql", "cql", "CQL"), ("adv-cql", "adv_cql", "ADV-CQL")):
        phrases.append(
            f"{name} {rate[(algo, 'fused')]:.2f} updates/s fused, "
            if algo == "cql"
            else f"{name} {rate[(algo, 'fused')]:.2f} fused, "
        )
        phrases.append(
            f"{rate[(algo, 'd3rlpy')]:.2f} on d3rlpy's update ({ratios[f'{key}_fused_over_d3rlpy']:.2f}x)"
            if algo == "cql"
            else f"{rate[(algo, 'd3rlpy')]:.2f} on d3rlpy's ({ratios[f'{key}_fused_over_d3rlpy']:.2f}x)"
        )
        phrases.append(
            f"{rate[(algo, 'fused-compiled')]:.2f} compiled ({ratios[f'{key}_compiled_over_fused']:.2f} of"
        )
    assert ratios["cql_compiled_over_fused"] < 1  # "Compiled, the pass is slower on this CPU"
    _says("speed.md", *phrases)


def test_the_speed_notes_first_table_is_the_committed_benches() -> None:
    rows = _speed_rows()
    env = next(r for r in rows if r["bench"] == "env")
    collect = {r["workers"]: r for r in rows if r["bench"] == "collect"}
    sweep = next(r for r in rows if r["bench"] == "sweep")
    _says(
        "speed.md",
        f"`droneoffline bench env --task hover` | {env['control_steps_per_s']:,.0f} "
        f"({env['env_over_bare']:.2f} of",
        f"`droneoffline bench collect --task hover` | {collect[2]['transitions_per_s']:,.0f} transitions/s "
        f"({collect[1]['transitions_per_s']:,.0f} with `--workers 1`)",
        f"`droneoffline bench sweep` | {sweep['sweep_s']:.1f} s against {sweep['sequential_s']:.1f} s "
        f"(ratio {sweep['sweep_over_sequential']:.3f})",
    )


def test_the_speed_notes_training_table_is_the_committed_bench() -> None:
    rows = _speed_rows()
    # the second `bench train` call times every algorithm; it follows the first one's sampler row
    second = rows[next(i for i, r in enumerate(rows) if r["bench"] == "sample") + 1 :]
    second = second[: next(i for i, r in enumerate(second) if r["bench"] == "sample") + 1]
    phrases = []
    ratios = {}
    for preset in ("cpu", "paper"):
        rate = _rates([r for r in second if r.get("preset") == preset])
        ratios[preset] = next(r for r in second if r.get("preset") == preset and "adv_cql_over_cql" in r)
        cells = [
            f"{rate[('bc', None)]:.1f}" if preset == "cpu" else f"{rate[('bc', None)]:.2f}",
            *(f"{rate[(a, None)]:.2f}" for a in ("td3+bc", "iql", "sac")),
            *(f"{rate[(a, 'fused')]:.2f} ({rate[(a, 'd3rlpy')]:.2f})" for a in ("cql", "adv-cql")),
            f"{ratios[preset]['adv_cql_over_cql']:.3f}",
        ]
        phrases.append(" | ".join(cells) + " |")
    cpu, paper = ratios["cpu"], ratios["paper"]
    low, high = sorted(round(100 * (r["adv_cql_over_cql"] - 1)) for r in (cpu, paper))
    cql_rounds = next(r["updates"] for r in second if r.get("algo") == "cql" and r.get("preset") == "cpu")
    sampler = second[-1]
    _says(
        "speed.md",
        *phrases,
        f"takes {cpu['cql_over_stock_d3rlpy']:.3f} of stock d3rlpy CQL's update time "
        f"({cpu['stock_d3rlpy_cql_updates_per_s']:.2f} updates/s)",
        f"on the paper preset {paper['cql_over_stock_d3rlpy']:.3f}",
        f"cost ADV-CQL {low}-{high}% over CQL",
        f"drew {sampler['ratio']:.1f} times as many batches of {sampler['batch_size']}",
        f"({cql_rounds} CQL updates on the cpu preset",
    )


def test_the_medium_replay_check_counts_the_medium_checkpoints_that_crash() -> None:
    shipped = ROOT / "droneoffline" / "teachers" / "shipped"
    runs = {
        "hover": "hover",
        "zigzag": "zigzag",
        "hover-learned": "hover-learned-temperature",
        "zigzag-learned": "zigzag-learned-temperature",
    }
    medium = {}
    for name, run in runs.items():
        step = json.loads((shipped / f"{name}.json").read_text())["medium"]["step"]
        medium[name] = _checkpoints(run)[step]
    mostly = [n for n, c in medium.items() if c["crash_rate"] > 0.5]
    always = medium["hover-learned"]
    assert always["crash_rate"] == 1.0
    words = {3: "three", 4: "four"}
    _says(
        "medium-replay-check.md",
        f"{words[len(mostly)]} of the {words[len(medium)]} medium checkpoints crash in most of their "
        f"{always['episodes']} episodes (hover-learned's at step {always['step']:,} in all "
        f"{always['episodes']};",
    )


def test_the_speed_notes_other_figures_are_the_committed_outputs() -> None:
    rows = _speed_rows()
    paper_rounds = next(r["updates"] for r in rows if r.get("algo") == "cql" and r.get("preset") == "paper")
    gains = [
        r[k] for r in rows if "cql_compiled_over_fused" in r for k in r if k.endswith("_fused_over_d3rlpy")
    ]
    build = _timings("getting-data")["build"].split()[0]
    _says(
        "speed.md",
        "4 on the paper one)" if paper_rounds == 4 else f"{paper_rounds} on the paper one)",
        f"the gain is the {min(gains):.1f}-{max(gains):.1f}x below",
        f"rebuild alone is the {build} s of [getting data]",
    )


def _last_seconds(metrics: Path) -> float:
    with metrics.open() as f:
        return float(list(csv.DictReader(f))[-1]["seconds"])


def test_the_quickstart_gives_the_transfer_studys_time_a_seed() -> None:
    study = ROOT / "benchmarks" / "transfer"
    arms = sorted(p.name for p in study.iterdir() if p.is_dir())
    assert arms == ["finetune", "pretrain", "scratch"]
    seeds = sorted(p.name for p in (study / "pretrain" / "cql").iterdir())
    minutes = [sum(_last_seconds(study / a / "cql" / s / "metrics.csv") for a in arms) / 60 for s in seeds]
    _says(
        "../quickstart.md",
        f"a seed of CQL, its three arms, took {min(minutes):.0f}-{max(minutes):.0f} minutes on one core",
    )


def test_getting_data_counts_the_release_and_what_was_added_since() -> None:
    released = tomllib.loads((ROOT / "datasets" / "releases" / "1.0.0.toml").read_text())
    ids = {"-".join(d["id"].split("/")[1:]) for d in released["dataset"]}
    recipes = {p.stem for p in (ROOT / "datasets").glob("*.toml")}
    added = sorted(recipes - ids)
    payload = [a for a in added if "-offset-payload-" in a]
    wear = [a for a in added if "-motor-wear-" in a]
    assert payload and wear and sorted(payload + wear) == added
    # the timings were measured before the motor-wear data existed: the suite was the rest
    measured = len(ids) + len(payload)
    _says(
        "../getting-data.md",
        f"Every one of the {measured} built datasets matched",
        f"the {len(ids)} datasets of release 1.0.0 and the {_words(len(payload))} offset-payload datasets "
        f"added since; the {_words(len(wear))} motor-wear datasets came after the measurement",
    )


def _words(n: int) -> str:
    return {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}.get(n, str(n))


def test_the_adv_cql_page_gives_the_temperature_the_ablation_learned() -> None:
    temps = []
    for metrics in sorted(
        (ROOT / "benchmarks" / "cpu" / "ablation" / "marginal-temperature").glob(
            "*/adv-cql/seed-0/metrics.csv"
        )
    ):
        with metrics.open() as f:
            temps.append(next(float(r["temp"]) for r in csv.DictReader(f) if r["step"] == "10000"))
    assert len(temps) == 3
    _says(
        "../algorithms/adv-cql.md",
        f"which reads as the second ({min(temps):.2f}-{max(temps):.2f} at 10,000 updates in the "
        "ablation's seed-0 runs, from its start at 1.0)",
    )


SHIPPED = ROOT / "droneoffline" / "teachers" / "shipped"
SAC_RUNS = ROOT / "benchmarks" / "cpu" / "sac"

#: the counts the pages spell out
WORDS = {3: "three", 7: "seven"}


def _mb(size: float) -> str:
    return f"{size / 1e6:.1f} MB"


def _kb_range(sizes: list[int]) -> str:
    return f"{min(sizes) / 1e3:.0f}-{max(sizes) / 1e3:.0f} kB"


def _files(folder: str, pattern: str) -> dict[str, int]:
    return {p.name: p.stat().st_size for p in sorted((ROOT / folder).glob(pattern))}


def _records() -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(SHIPPED.glob("*.json"))}


def _metrics(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


# --- docs/notes/design.md and docs/versioning.md ------------------------------------------------


def test_the_design_note_sizes_are_the_shipped_binaries() -> None:
    replay = _files("datasets/replay", "*.npz")
    actions = _files("datasets/actions", "*.npz")
    weights = _files("droneoffline/teachers/shipped", "*.pt")
    steps = {name: np.load(ROOT / "datasets" / "replay" / name)["actions"].shape[0] for name in replay}
    assert len(replay) == len(actions) == len(_records()) == 7  # "seven buffers, one a SAC run"
    full = [replay[n] for n, s in steps.items() if s == 200_000]
    short = {n: s for n, s in steps.items() if s != 200_000}
    assert list(short) == ["flythrugate-sac.npz"], short  # the one run that stopped early
    assert len(weights) == 2 * len(replay)  # each run's final policy and its medium checkpoint
    rollout_steps, raw = [], []
    for name in actions:
        corrections = np.load(ROOT / "datasets" / "actions" / name)["steps"]
        rollout_steps.append(corrections.shape[0])
        raw.append(corrections.shape[0] * corrections.shape[1] * np.dtype(np.float32).itemsize)
    assert all(abs(s - 100_000) < 1_000 for s in rollout_steps)  # "of about 100,000 steps"
    assert len({_mb(r) for r in raw}) == 1, raw  # one figure holds for every rollout
    words = WORDS[len(replay)]
    _says(
        "design.md",
        f"`datasets/replay/<task>-sac.npz`, {min(full) / 1e6:.1f}-{max(full) / 1e6:.1f} MB for 200,000 steps",
        f"{_kb_range(list(actions.values()))} a rollout of about 100,000 steps, whose float32 actions "
        f"take {_mb(raw[0])} as raw values",
        f"{words} buffers, one a SAC run, {_mb(sum(replay.values()))} (flythrugate's, of "
        f"{short['flythrugate-sac.npz']:,} steps, {_mb(replay['flythrugate-sac.npz'])}), and {words} medium "
        f"rollouts, {_mb(sum(actions.values()))}: {_mb(sum(replay.values()) + sum(actions.values()))} in "
        f"all, beside {_mb(sum(weights.values()))} of shipped policy weights",
    )
    _says(
        "../versioning.md",
        f"The {words} files under `datasets/actions/` take {_mb(sum(actions.values()))} in all "
        f"({_kb_range(list(actions.values()))} each)",
    )


def test_the_design_notes_sac_run_times_are_the_runs_clocks() -> None:
    # a run's wall time, as the SAC teachers' table gives it: the last `seconds` of its metrics.csv
    minutes = sorted(float(_metrics(run)[-1]["seconds"]) / 60 for run in SAC_RUNS.glob("*/seed-0"))
    assert len(minutes) == len(_records())
    _says("design.md", f"SAC runs of {minutes[0]:.0f}-{minutes[-1]:.0f} minutes each on the cpu preset")


def test_the_design_notes_whole_suite_build_is_the_committed_timing() -> None:
    found = _timings("getting-data")
    built, matched = int(found["built datasets"]), int(found["build matches"])
    assert matched == built  # "matches the recorded hashes"
    _says("design.md", f"counts {built} datasets built and {matched} hashes matched")


def test_the_design_notes_teacher_figures_are_the_measured_and_shipped_records() -> None:
    refs = json.loads((ROOT / "droneoffline" / "envs" / "scenario_references.json").read_text())
    nominal = refs["nominal"]
    others = [t for t in nominal if t != "hover_downfall"]
    # "succeeds on every one of 20 seeded episodes of every task but hover_downfall"
    assert refs["range_episodes"] == refs["reference_episodes"] == 20
    assert all(nominal[t]["success"] == nominal[t]["teacher_success"] == 1.0 for t in others)
    assert "seeds 0-19" in refs["about"] and "seeds 1000000-1000019" in refs["about"]
    downfall = nominal["hover_downfall"]
    records = _records()
    finals = [r["final"] for r in records.values()]
    assert all(f["crash_rate"] == 0.0 for f in finals)  # "fly without crashing"
    assert sum(f["success_rate"] < 0.5 for f in finals) > len(finals) / 2  # "most miss ... on many"
    scores = sorted(f["normalized_score"] for f in finals)
    _says(
        "design.md",
        f"succeeds on every one of {refs['range_episodes']} seeded episodes of every task but hover_downfall",
        f"it succeeds on {downfall['success']:.0%} of seeds 0-19 (`success`",
        f"and {downfall['teacher_success']:.0%} of seeds 1000000-1000019 (`teacher_success`, the "
        f"{refs['reference_episodes']} episodes",
        f"The {WORDS[len(records)]} shipped SAC policies",
        f"score {scores[0]:.0f}-{scores[-1]:.0f} normalised",
        f"(hover's first run {records['hover']['final']['success_rate']:.0%}, zigzag's "
        f"{records['zigzag']['final']['success_rate']:.0%})",
    )


# --- docs/notes/medium-data.md -----------------------------------------------------------------


def _recipe(dataset: str) -> dict:
    return tomllib.loads((ROOT / "datasets" / f"{dataset}.toml").read_text())


def test_the_medium_data_note_quotes_its_recipes_and_cards() -> None:
    tasks = sorted(p.name.split("-")[0] for p in (ROOT / "datasets").glob("*-noisy-expert-v0.toml"))
    assert len(tasks) == 5, tasks
    v0 = [_recipe(f"{t}-noisy-expert-v0") for t in tasks]
    v1 = [_recipe(f"{t}-noisy-expert-v1") for t in tasks]
    assert all(r.get("noise_mode", "clip") == "clip" for r in v0)  # *clipped* to the action box
    assert all(r["noise_mode"] == "truncate" for r in v1)
    noise = sorted(r["noise"] for r in v0)
    scores = sorted(float(_card(f"{t}-noisy-expert-v1")["Normalised score"]) for t in tasks)
    _says(
        "medium-data.md",
        f"(std {noise[0]:g}-{noise[-1]:g}, the `noise` field of each `datasets/<task>-noisy-expert-v0.toml`",
        f"keep the normalised score at {scores[0]:.1f}-{scores[-1]:.1f} (the cards "
        "`datasets/<task>-noisy-expert-v1.md`)",
    )


def test_the_medium_data_note_quotes_the_committed_action_gaps() -> None:
    gaps = ROOT / "benchmarks" / "gap"
    gap = {v: json.loads((gaps / f"hover-medium-{v}.json").read_text()) for v in ("v0", "v1")}
    measured = json.loads((ROOT / "datasets" / "measured.json").read_text())
    # the cards' record holds the same measurement under the dataset's new id
    assert measured["hover-noisy-expert-v1"]["gap"] == gap["v1"]
    g0, g1 = gap["v0"], gap["v1"]
    _says(
        "medium-data.md",
        f"the discounted return is only {g0['gap_teacher_data']:.2f} +- {g0['gap_teacher_data_se']:.2f} "
        f"(standard error over {g0['states']} states) above that after the data's own action "
        f"({g0['gap_teacher_uniform']:.2f} +- {g0['gap_teacher_uniform_se']:.2f} above a uniform one), "
        f"against a level of {g0['q_teacher']:.1f} and a spread of {g0['return_noise']:.1f} over the noise",
        f"measures the teacher's action {g1['gap_teacher_data']:+.2f} +- {g1['gap_teacher_data_se']:.2f} "
        "above the data's (`benchmarks/gap/hover-medium-v1.json`)",
        f"datasets gap hover-noisy-expert-v0 --states {g0['states']} --draws {g0['draws']}",
        f"datasets gap hover-noisy-expert-v1 --states {g1['states']} --draws {g1['draws']}",
    )


# --- docs/notes/sac-teachers.md ----------------------------------------------------------------


def test_the_sac_note_quotes_flythrugates_early_stop_and_its_replay_data() -> None:
    from droneoffline.data.suite.recipes import MEDIUM_REPLAY_STEPS  # noqa: PLC0415
    from droneoffline.teach import STOP_STREAK, STOP_WITHIN  # noqa: PLC0415

    records = _records()
    assert [n for n, r in records.items() if r["early_stop"]] == ["flythrugate"]  # "Only flythrugate's"
    run = SAC_RUNS / "flythrugate" / "seed-0"
    assert json.loads((run / "finished.json").read_text())["early_stop"] is True
    config = json.loads((run / "config.json").read_text())
    last = _metrics(run)[-STOP_STREAK:]
    scores = [float(r["normalized_score"]) for r in last]
    assert all(s >= 100.0 - STOP_WITHIN for s in scores)
    assert int(last[-1]["step"]) == records["flythrugate"]["steps"]
    card = _card("flythrugate-medium-replay-v0")
    transitions = int(card["Steps (transitions)"].replace(",", ""))
    assert 2 * transitions == MEDIUM_REPLAY_STEPS  # "half of what the kind aims at"
    _says(
        "sac-teachers.md",
        f"({WORDS[STOP_STREAK]} evaluations in a row within {STOP_WITHIN:g} points of the PID expert: "
        f"{scores[0]:.1f}, {scores[1]:.1f} and {scores[2]:.1f} normalised at steps "
        f"{int(last[0]['step']):,}-{int(last[-1]['step']):,}, {config['eval_episodes']} episodes each)",
        f"its medium-replay-v0 holds {transitions:,} transitions, half of what the kind aims at",
    )


def test_the_sac_note_quotes_the_medium_checkpoints_of_both_runs() -> None:
    from droneoffline.data.suite.medium import MEDIUM_RANGE  # noqa: PLC0415

    records = _records()
    low, high = MEDIUM_RANGE
    medium = {}
    for name, folder in (
        ("hover", "hover"),
        ("hover-learned", "hover-learned-temperature"),
        ("zigzag", "zigzag"),
        ("zigzag-learned", "zigzag-learned-temperature"),
    ):
        checkpoints = json.loads((SAC_RUNS / folder / "seed-0" / "checkpoints.json").read_text())
        first = next(c for c in checkpoints if low <= c["normalized_score"] <= high)
        assert first["step"] == records[name]["medium"]["step"], name  # "its first checkpoint at 30-50"
        medium[name] = first["step"]
    assert medium["hover-learned"] < medium["hover"] and medium["zigzag-learned"] > medium["zigzag"]
    _says(
        "sac-teachers.md",
        f"(its first checkpoint at {low:.0f}-{high:.0f}: step {medium['hover-learned']:,} against "
        f"{medium['hover']:,}), zigzag's a little later ({medium['zigzag-learned']:,} against "
        f"{medium['zigzag']:,})",
    )


def test_the_sac_note_quotes_the_takeoff_runs() -> None:
    diagnostic = ROOT / "benchmarks" / "diagnostics" / "takeoff-sac-learned-temperature"
    settings = json.loads((diagnostic / "config.json").read_text())
    assert (settings["initial_temperature"], settings["temp_learning_rate"]) == (1.0, 3e-4)
    rows = _metrics(diagnostic)
    temp = {int(r["step"]): float(r["temp"]) for r in rows if r["temp"]}
    stopped = rows[-1]

    run = SAC_RUNS / "takeoff" / "seed-0"
    config = json.loads((run / "config.json").read_text())
    assert config["updates_per_step"] == 2  # "With 2 updates a step"
    curve = [(int(r["step"]), float(r["normalized_score"]), float(r["crash_rate"])) for r in _metrics(run)]
    grounded, flying = 123_000, 126_000  # the steps the note names; the scores are the curve's
    before = max(score for step, score, _ in curve if step <= grounded)
    after = [(score, crash) for step, score, crash in curve if step >= flying]
    low = min(score for score, _ in after)
    assert low > before  # it left the ground between the two
    crashed = sum(crash > 0 for _, crash in after)
    final = _records()["takeoff"]["final"]
    assert final["crash_rate"] == 0.0  # "without a crash"
    _says(
        "sac-teachers.md",
        f"the temperature fell to {temp[45_000]:.3f} by step 45,000 and the policy sat at "
        f"{float(stopped['normalized_score']):.1f} normalised when it was stopped at step "
        f"{int(stopped['step']):,}",
        f"none of its {config['eval_episodes']}-episode evaluations scored above {before:.1f} normalised "
        f"up to step {grounded:,}, none below {low:.1f} from step {flying:,} to the end, yet at least one "
        f"episode crashed in {crashed} of those last {len(after)} evaluations",
        f"its final policy scored {final['normalized_score']:.1f} without a crash in "
        f"{final['episodes']} episodes",
    )


def test_the_speed_notes_profile_is_the_committed_one() -> None:
    lines = (ROOT / "benchmarks" / "timings" / "profile.jsonl").read_text().splitlines()
    rows = [json.loads(line) for line in lines if line.startswith("{")]
    machine = next(r for r in rows if r["bench"] == "machine")
    prof = {(r["algo"], r["update"]): r for r in rows if r["bench"] == "profile"}
    products = ("aten::mm", "aten::addmm")

    def calls(r: dict) -> float:
        return sum(o["calls_per_update"] for o in r["top"] if o["op"] in products)

    def share(r: dict) -> float:
        return sum(o["share"] for o in r["top"] if o["op"] in products)

    phrases = [f"on {machine['date']} with both cores idle, ran `droneoffline bench profile`"]
    for algo in ("cql", "adv-cql"):
        before, after = prof[(algo, "d3rlpy")], prof[(algo, "fused")]
        assert before["updates"] == after["updates"] == 200
        b, a = ({o["op"]: o for o in r["top"]} for r in (before, after))
        phrases.append(f"| {algo.upper()} operator | d3rlpy's update: share, calls | fused: share, calls |")
        for op in dict.fromkeys([*b, *a]):
            cells = [
                f"{d[op]['share']:.1%}, {d[op]['calls_per_update']:g}" if op in d else "-" for d in (b, a)
            ]
            phrases.append(f"| `{op}` | {cells[0]} | {cells[1]} |")
    c0, c1, a0, a1 = (
        prof[k] for k in [("cql", "d3rlpy"), ("cql", "fused"), ("adv-cql", "d3rlpy"), ("adv-cql", "fused")]
    )
    phrases += [
        f"take {share(c0):.0%} of CQL's profiled time before and {share(c1):.0%} after, but in "
        f"{calls(c1):g} calls an update instead of {calls(c0):g} (ADV-CQL: {calls(a1):g} instead of "
        f"{calls(a0):g})",
        f"makes {c1['calls_per_update']:,.0f} operator calls instead of {c0['calls_per_update']:,.0f} "
        f"(ADV-CQL: {a1['calls_per_update']:,.0f} instead of {a0['calls_per_update']:,.0f})",
        f"at most {1 / share(c1):.2f}x faster, short of the 1.5x goal",
        f"the fused CQL update took {c1['ms_per_update']:.1f} ms against d3rlpy's {c0['ms_per_update']:.1f})",
    ]
    assert 1 / share(c1) < 1.5  # "short of the 1.5x goal"
    _says("speed.md", *phrases)


def test_the_ablation_notes_state_reading_never_rewards_above_zero() -> None:
    runs = sorted(STATE_RUNS.glob("*/adv-cql/seed-*/metrics.csv"))
    highest = []
    for metrics in runs:
        config = json.loads((metrics.parent / "config.json").read_text())
        assert config.get("advice", "state") == "state"  # the table's runs: the state reading
        with metrics.open() as f:
            highest.append(max(float(r["r_int"]) for r in csv.DictReader(f) if r.get("r_int")))
    assert max(highest) < 0
    _says(
        "advice-ablation.md",
        f"its batch mean is below 0 at every logged update of the {len(runs)} committed runs of that reading",
    )


def test_the_protocol_gives_the_long_presets_budget() -> None:
    from droneoffline.algos.registry import run_preset  # noqa: PLC0415

    long = run_preset("long")
    gate = (
        "(the gate task too)" if long.gate_steps == long.steps else f"({long.gate_steps:,} on the gate task)"
    )
    _says(
        "../protocol.md",
        f"`long`: the same networks and batch, {long.steps:,} updates {gate}, {long.eval_episodes} "
        f"evaluation episodes every {long.eval_every:,}.",
    )


def test_the_adv_cql_page_quotes_the_state_readings_mean_advice() -> None:
    row = next(
        line
        for line in (NOTES / "advice-ablation.md").read_text().splitlines()
        if line.startswith("| state, 0.1")
    )
    r_int = row.strip().strip("|").split("|")[-1].strip()
    assert float(r_int) < 0
    _says("../algorithms/adv-cql.md", f"`state` reading's negative mean ({r_int} in its committed runs")


def test_the_ablations_correction_quotes_the_means_it_was_made_after() -> None:
    from droneoffline.experiments.ablation_page import VARIANTS, variant_means  # noqa: PLC0415

    means = variant_means(ROOT / "benchmarks" / "cpu")
    state, marginal, temperature = (VARIANTS[i].name for i in (0, 1, 3))
    _says(
        "advice-ablation.md",
        f"({means[state]:.1f} against {means[temperature]:.1f} and {means[marginal]:.1f}, "
        "mean over the datasets)",
    )


#: the advice ablation's three datasets, by the folders their runs are kept in
ABLATION_FOLDERS = ("hover-medium-replay-v0", "flythrugate-medium-replay-v0", "hover-medium-v1")
ABLATION = ROOT / "benchmarks" / "cpu" / "ablation"


def _ablation_finals(variant: str, folder: str) -> dict[int, dict]:
    """Seed -> the final nominal 20-episode evaluation of an ablation variant's committed runs."""
    base = (
        (ABLATION / variant) if variant != "cql+aggregation" else ROOT / "benchmarks" / "cpu" / "aggregation"
    )
    algo = "cql" if variant == "cql+aggregation" else "adv-cql"
    out = {}
    for run in sorted((base / folder / algo).glob("seed-*")):
        if (run / "evaluations.json").is_file():
            found = [
                e
                for e in json.loads((run / "evaluations.json").read_text())
                if e["episodes"] == 20 and not e.get("scenario")
            ]
            if found:
                out[int(run.name.split("-")[1])] = found[-1]
    return out


def test_the_adv_cql_pages_reasons_for_its_default_are_the_ablations_runs() -> None:
    teacher_in_term = ("conservative-teacher", "both")
    marginal = ("marginal-0.1", "marginal-temperature")
    hover, gate, noisy = ABLATION_FOLDERS
    crash = {
        (v, f): [e["crash_rate"] for e in _ablation_finals(v, f).values()]
        for v in (*teacher_in_term, *marginal)
        for f in ABLATION_FOLDERS
    }
    score = {
        (v, f): [e["normalized_score"] for e in _ablation_finals(v, f).values()]
        for v in (*teacher_in_term, *marginal, "cql+aggregation")
        for f in ABLATION_FOLDERS
    }
    mean = {k: float(np.mean(v)) for k, v in score.items()}
    # "the only variants whose final episodes on hover's replay data never crash, and it leads there"
    assert all(max(crash[v, hover]) == 0 for v in teacher_in_term)
    assert all(max(crash[v, hover]) > 0 for v in marginal)
    assert max(m for (_, d), m in mean.items() if d == hover) == mean["conservative-teacher", hover]
    # "every one of their final episodes on the gate task is a crash"
    assert all(min(crash[v, gate]) == 1.0 for v in teacher_in_term)
    # "on the noisy expert every episode of one seed of three (of two of three with the advice),
    # where the marginal readings crash in none"
    assert sorted(crash["conservative-teacher", noisy]).count(1.0) == 1
    assert sorted(crash["both", noisy]).count(1.0) == 2
    assert all(max(crash[v, noisy]) == 0 for v in marginal)
    # "following the temperature is ahead on the gate task, level on the noisy expert and behind
    # on hover's replay data, and its mean over the three is the higher"
    t, f = "marginal-temperature", "marginal-0.1"
    assert (
        mean[t, gate] > mean[f, gate]
        and abs(mean[t, noisy] - mean[f, noisy]) < 1
        and mean[t, hover] < mean[f, hover]
    )
    assert sum(mean[t, d] for d in ABLATION_FOLDERS) > sum(mean[f, d] for d in ABLATION_FOLDERS)

    # paired by seed with CQL aggregating the same episodes (every seed of both, so the means
    # below are of complete cells)
    def diffs(v: str, d: str) -> list[float]:
        mine, base = _ablation_finals(v, d), _ablation_finals("cql+aggregation", d)
        assert sorted(mine) == sorted(base) == [0, 1, 2], (v, d)
        return [mine[s]["normalized_score"] - base[s]["normalized_score"] for s in SEEDS]

    # "the default is behind on hover's replay data on every seed and on the gate task's mean,
    # and level with it on the noisy expert"
    assert max(diffs(t, hover)) < 0 and np.mean(diffs(t, gate)) < 0 and abs(np.mean(diffs(t, noisy))) < 2
    # "CQL with aggregation's mean over the three datasets is above every variant's, the first
    # implementation's included"
    state = {
        d: [e["normalized_score"] for e in _ablation_finals("state-0.1", d).values()]
        for d in ABLATION_FOLDERS
    }
    assert all(len(s) == 3 for s in state.values())
    over = {
        v: np.mean([mean[v, d] for d in ABLATION_FOLDERS])
        for v in (*teacher_in_term, *marginal, "cql+aggregation")
    }
    over["state-0.1"] = np.mean([np.mean(s) for s in state.values()])
    assert max(over, key=over.get) == "cql+aggregation", over
    # "the teacher in the conservative term ... ahead on hover's replay data on every seed and far
    # behind it on the other two"
    for v in teacher_in_term:
        assert min(diffs(v, hover)) > 0 and np.mean(diffs(v, gate)) < -25 and np.mean(diffs(v, noisy)) < -25
    _says(
        "../algorithms/adv-cql.md",
        "**The default is `marginal` at `temperature`**",
        "every one of their final episodes on the gate task is a crash",
    )


def test_adv_cqls_lead_on_hover_downfalls_replay_data_is_the_committed_runs() -> None:
    # "HoverDownfall's replay data, by about 36 points": ahead on every seed, mean 35-37
    folder = ROOT / "benchmarks" / "cpu" / "hover_downfall-medium-replay-v0"
    adv = {int(r.name[5:]): _final_of(r) for r in sorted((folder / "adv-cql").glob("seed-*"))}
    cql = {int(r.name[5:]): _final_of(r) for r in sorted((folder / "cql").glob("seed-*"))}
    assert sorted(adv) == sorted(cql) == list(SEEDS)
    differences = [adv[s] - cql[s] for s in SEEDS]
    assert min(differences) > 0 and 35 <= np.mean(differences) <= 37, differences
    _says(
        "reference-table.md",
        "It is ahead on every seed on one dataset of the nine, HoverDownfall's replay data, "
        "by about 36 points",
    )


def test_the_defaults_two_large_losses_and_its_change_from_the_first_reading_are_the_committed_runs() -> None:
    from droneoffline.experiments.note_blocks import cpu_cells  # noqa: PLC0415
    from droneoffline.experiments.table import Column  # noqa: PLC0415

    cells = cpu_cells(ROOT / "benchmarks" / "cpu", 20)

    def paired(dataset: str, algo: Column, base: Column) -> list[float]:
        mine, theirs = cells[(dataset, algo)], cells[(dataset, base)]
        assert sorted(mine) == sorted(theirs) == list(SEEDS), dataset
        return [mine[s] - theirs[s] for s in SEEDS]

    default, state, cql = Column("adv-cql"), Column("adv-cql", variant="state-0.1"), Column("cql")
    centring = Column("adv-cql", variant="marginal-temperature-centred")
    # "Two are large, about 23 points each: on hover-medium-v2 and on hover-noisy-expert-mix-v1"
    for dataset in ("hover-medium-v2", "hover-noisy-expert-mix-v1"):
        assert 22 <= -np.mean(paired(dataset, default, cql)) <= 24, dataset
    _says(
        "reference-table.md",
        "Two are large, about 23 points each: on hover-medium-v2 and on hover-noisy-expert-mix-v1",
    )
    # "CQL aggregating the same episodes stays within about 2 points of CQL on every seed, and ADV-CQL is
    # ahead of that control on every seed, by about 35 points"
    d, aggregating = "hover_downfall-medium-replay-v0", Column("cql", aggregate=True)
    assert max(abs(x) for x in paired(d, aggregating, cql)) <= 2.5
    own = paired(d, default, aggregating)
    assert min(own) > 0 and 34 <= np.mean(own) <= 36, own
    _says(
        "reference-table.md",
        "CQL aggregating the same episodes stays within about 2 points of CQL on every seed, and ADV-CQL is "
        "ahead of that control on every seed, by about 35 points",
    )
    # "the centred advice keeps most of the lead: it is ahead of CQL with aggregation on every seed,
    # by about 28 points on average, against the default's 35 ... The bonus adds the rest, and that
    # on one seed of three"
    centred = paired(d, centring, aggregating)
    assert min(centred) > 0 and 27 <= np.mean(centred) <= 29 and np.mean(centred) > np.mean(own) / 2
    bonus = paired(d, default, centring)
    assert sum(b > 2 for b in bonus) == 1, bonus
    _says(
        "reference-table.md",
        "the centred advice keeps most of the lead: it is ahead of CQL with aggregation on every seed, "
        "by about 28 points on average, against the default's 35",
        "The bonus adds the rest, and that on one seed of three",
    )
    # "the two large losses are the advice's too. There CQL aggregating the same episodes is level
    # with CQL on average, either way by seed. ADV-CQL is behind that control on every seed, by
    # about 24 and 22 points"
    for dataset, loss in (("hover-medium-v2", 24), ("hover-noisy-expert-mix-v1", 22)):
        episodes = paired(dataset, aggregating, cql)
        assert abs(np.mean(episodes)) < 2 and min(episodes) < 0 < max(episodes), (dataset, episodes)
        advice = paired(dataset, default, aggregating)
        assert max(advice) < 0 and loss - 1 <= -np.mean(advice) <= loss + 1, (dataset, advice)
    _says(
        "reference-table.md",
        "On hover-medium-v2 and on the noisy-expert mix the two large losses are the advice's too. There "
        "CQL aggregating the same episodes is level with CQL on average, either way by seed. ADV-CQL is "
        "behind that control on every seed, by about 24 and 22 points.",
    )
    # "The centred advice is behind CQL with aggregation on every seed, by about 23 points, and the
    # default is within about 1.5 points of it"
    centred_v2 = paired("hover-medium-v2", centring, aggregating)
    assert max(centred_v2) < 0 and 22 <= -np.mean(centred_v2) <= 24, centred_v2
    gap = paired("hover-medium-v2", default, centring)
    assert abs(np.mean(gap)) <= 1.5, gap
    _says(
        "reference-table.md",
        "The centred advice is behind CQL with aggregation on every seed, by about 23 points, and the "
        "default is within about 1.5 points of it.",
    )
    # "The default gained on HoverDownfall's replay data, by about 35 points on every seed"
    gain = paired("hover_downfall-medium-replay-v0", default, state)
    assert min(gain) > 0 and 34 <= np.mean(gain) <= 36, gain
    _says(
        "reference-table.md",
        "The default gained on HoverDownfall's replay data, by about 35 points on every seed",
    )


def _final_of(run: Path) -> float:
    found = [
        e
        for e in json.loads((run / "evaluations.json").read_text())
        if e["episodes"] == 20 and not e.get("scenario")
    ]
    return found[-1]["normalized_score"]


def test_adv_cql_at_its_default_collapses_on_takeoffs_replay_data_too() -> None:
    # "At the default ... it collapses too: every final episode a crash, on every seed"
    runs = sorted((ROOT / "benchmarks" / "cpu" / "takeoff-medium-replay-v0" / "adv-cql").glob("seed-*"))
    assert [r.name for r in runs] == [f"seed-{s}" for s in SEEDS]
    for run in runs:
        final = [
            e
            for e in json.loads((run / "evaluations.json").read_text())
            if e["episodes"] == 20 and not e.get("scenario")
        ][-1]
        assert final["crash_rate"] == 1.0 and final["normalized_score"] < 0, run
    _says("reference-table.md", "At the default (the ADV-CQL row of the cells above) it collapses too")


def test_the_shifted_task_data_fly_the_hover_rows_two_costliest_shifts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The scenarios page says the suite's shifted-task data fly the two shifts that cost the
    hover row most; computed again from the committed runs the results page shows (the table's
    own runs, with the hover row's runs flown in the scenarios in place of the same seeds)."""
    monkeypatch.chdir(ROOT)
    runs = split_finished(find_runs(Path("benchmarks/cpu")))[0]
    use_saved_evaluations(runs, 20)
    models, ranked = row_costs(
        flown_over(runs, flown_runs((Path("benchmarks/scenarios"),), 20)), 20, HOVER_ROW
    )
    assert models >= 18  # the page's "18 of the row's 30 models" when the second was picked
    top = sorted(name for name, _ in ranked[:2])
    assert top == list(shifted_scenarios()) == ["motor-wear", "offset-payload"]
    _says("../scenarios.md", "`<task>-offset-payload-expert-v0`", "`<task>-motor-wear-expert-v0`")


def test_the_reference_table_notes_shift_findings_are_the_hover_rows_committed_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """'Under a shift of the dynamics': which shifts cost which learner over the hover row's 36
    models, and what the gate task's ADV-CQL models lose, computed again from the committed runs
    the results page's robustness section shows."""
    from droneoffline.envs.scenarios import SCENARIOS  # noqa: PLC0415  (the named shifts)
    from droneoffline.experiments.robustness import flown_cells  # noqa: PLC0415

    monkeypatch.chdir(ROOT)
    runs = split_finished(find_runs(Path("benchmarks/cpu")))[0]
    use_saved_evaluations(runs, 20)
    found = flown_cells(flown_over(runs, flown_runs((Path("benchmarks/scenarios"),), 20)), 20)
    names = list(SCENARIOS)
    by_algo: dict[str, list[tuple[float, dict[str, float]]]] = {}
    for (dataset, algo, label), cell in found.items():
        if dataset in HOVER_ROW and not label:
            by_algo.setdefault(algo, []).extend(m for m in cell if set(names) <= m[1].keys())
    assert {a: len(m) for a, m in by_algo.items()} == {
        a: 6 for a in ("adv-cql", "bc", "bc-10", "cql", "iql", "td3+bc")
    }
    loss = {a: {n: float(np.mean([b - s[n] for b, s in m])) for n in names} for a, m in by_algo.items()}
    imitators = ("bc", "bc-10", "iql", "td3+bc")
    worst = max(max(loss[a].values()) for a in imitators)
    assert worst <= 2.55, worst  # "no shift costs BC, 10%-BC, IQL or TD3+BC more than 2.5"
    assert max(loss["iql"], key=loss["iql"].__getitem__) == "motor-wear"
    for algo in ("cql", "adv-cql"):
        top = sorted(names, key=lambda n: -loss[algo][n])[:2]
        assert top == ["offset-payload", "motor-wear"], (algo, top)
    quiet = ("wind-constant", "wind-gusts", "motor-lag", "sensor-delay", "sensor-noise")
    assert all(loss[a][n] < 1.0 for a in loss for n in quiet)
    cql_offset = [b - s["offset-payload"] for b, s in by_algo["cql"]]
    assert min(cql_offset) > 0  # "on every one of its six models"
    on_expert = {
        (d, a): sorted(b - s["offset-payload"] for b, s in cell)
        for (d, a, label), cell in found.items()
        if d == "hover-expert-v0" and not label and a in ("cql", "bc", "iql")
    }
    imitated = on_expert[("hover-expert-v0", "bc")] + on_expert[("hover-expert-v0", "iql")]
    assert max(imitated) < min(on_expert[("hover-expert-v0", "cql")])
    gate = [
        m
        for (d, a, label), cell in found.items()
        if (d, a, label) == ("flythrugate-medium-replay-v0", "adv-cql", "")
        for m in cell
        if set(names) <= m[1].keys()
    ]
    assert len(gate) == 2
    nominal = sorted(b for b, _ in gate)
    span = {
        key: (min(b - s[n] for b, s in gate for n in group), max(b - s[n] for b, s in gate for n in group))
        for key, group in {
            "mass": ("payload", "offset-payload"),
            "motor": ("motor-wear",),
            "wind": ("wind-constant", "wind-gusts"),
        }.items()
    }
    _says(
        "reference-table.md",
        f"IQL's worst is the worn motor, {loss['iql']['motor-wear']:.1f}",
        f"which score {nominal[0]:.0f} and {nominal[1]:.0f} there",
        f"CQL loses {loss['cql']['offset-payload']:.1f} points on average under the offset payload and "
        f"{loss['cql']['motor-wear']:.1f} under the worn motor, ADV-CQL "
        f"{loss['adv-cql']['offset-payload']:.1f} and {loss['adv-cql']['motor-wear']:.1f}",
        f"every one of its six models ({min(cql_offset):.1f} to {max(cql_offset):.1f} points)",
        f"its three lose {on_expert[('hover-expert-v0', 'cql')][0]:.1f}-"
        f"{on_expert[('hover-expert-v0', 'cql')][-1]:.1f} where BC's and IQL's lose "
        f"{min(imitated):.1f}-{max(imitated):.1f}",
        f"10%-BC's by {-loss['bc-10']['wind-constant']:.1f}, CQL's by {-loss['cql']['wind-constant']:.1f}",
        f"lose {span['mass'][0]:.1f}-{span['mass'][1]:.1f} points under the payload and the offset payload, "
        f"{span['motor'][0]:.1f}-{span['motor'][1]:.1f} under the worn motor and "
        f"{span['wind'][0]:.1f}-{span['wind'][1]:.1f} in wind",
    )


def test_the_budget_notes_wall_time_in_all_is_the_committed_runs_clocks() -> None:
    """'the 16 non-CQL runs took 6.7 core-hours in all': the sum of each kept run's last
    ``seconds`` (its updates and periodic evaluations, one core)."""
    runs = sorted((ROOT / "benchmarks" / "budget").glob("*/*/seed-*/metrics.csv"))
    outside = [p for p in runs if p.parts[-3] not in ("cql", "adv-cql")]
    with_clock = []
    for path in outside:
        with path.open(newline="") as f:
            with_clock.append(float(list(csv.DictReader(f))[-1]["seconds"]))
    _says("budget.md", f"the {len(outside)} non-CQL runs took {sum(with_clock) / 3600:.1f} core-hours in all")


def test_the_reference_table_notes_transfer_under_a_shift_is_the_committed_study() -> None:
    """'Transfer under a shift': the gate task's offset-payload study, seeds 0 and 1, read from
    its kept runs (saved final evaluations on 20 episodes; the from-scratch arm's periodic
    evaluation at the fine-tuning's 5,000 updates)."""
    study = ROOT / "benchmarks" / "transfer-flythrugate-offset-payload"

    def final(arm: str, algo: str, seed: int, scenario: str | None = None) -> dict:
        saved = json.loads((study / arm / algo / f"seed-{seed}" / "evaluations.json").read_text())
        return next(e for e in saved if e.get("scenario") == scenario and e["episodes"] == 20)

    def at_5000(algo: str, seed: int) -> float:
        with (study / "scratch" / algo / f"seed-{seed}" / "metrics.csv").open(newline="") as f:
            return next(float(r["normalized_score"]) for r in csv.DictReader(f) if r["step"] == "5000")

    seeds = (0, 1)
    got = {
        (algo, s): {
            "nominal": final("pretrain", algo, s)["normalized_score"],
            "zero": final("pretrain", algo, s, "offset-payload")["normalized_score"],
            "fine": final("finetune", algo, s),
            "scratch": final("scratch", algo, s),
            "at": at_5000(algo, s),
        }
        for algo in ("cql", "adv-cql")
        for s in seeds
    }
    adv, cql = (got[("adv-cql", s)] for s in seeds), (got[("cql", s)] for s in seeds)
    adv0, adv1 = adv
    cql0, cql1 = cql
    assert adv1["nominal"] - adv1["zero"] > 40  # the gap: ADV-CQL's seed 1
    assert all(abs(c["nominal"] - c["zero"]) < 3 or c["zero"] > c["nominal"] for c in (cql0, cql1))
    lead = [
        got[("adv-cql", s)]["fine"]["normalized_score"] - got[("cql", s)]["fine"]["normalized_score"]
        for s in seeds
    ]
    assert min(lead) > 0
    fine = {k: v["fine"]["normalized_score"] for k, v in got.items()}
    scratch = {k: v["scratch"]["normalized_score"] for k, v in got.items()}
    crashed = adv0["fine"]["crash_rate"]
    _says(
        "reference-table.md",
        f"ADV-CQL's seed 1 flies the gate at {adv1['nominal']:.1f} and at {adv1['zero']:.1f} "
        "with the offset payload",
        f"its seed 0 at {adv0['nominal']:.1f} and {adv0['zero']:.1f}",
        f"CQL's, at {cql0['nominal']:.1f} and {cql1['nominal']:.1f}, "
        f"fly at {cql0['zero']:.1f} and {cql1['zero']:.1f}",
        f"seed 1 ends at {fine[('adv-cql', 1)]:.1f}",
        f"seed 0 at {fine[('adv-cql', 0)]:.1f}, crashing in {crashed:.0%} of its episodes",
        f"CQL's fine-tuning ends at {fine[('cql', 0)]:.1f} and {fine[('cql', 1)]:.1f}",
        f"ahead by {lead[0]:.1f} and {lead[1]:.1f}",
        f"CQL {cql0['at']:.1f} and {cql1['at']:.1f}, ADV-CQL {adv0['at']:.1f} and {adv1['at']:.1f}",
        f"CQL {scratch[('cql', 0)]:.1f} and {scratch[('cql', 1)]:.1f}, "
        f"ADV-CQL {scratch[('adv-cql', 0)]:.1f} and {scratch[('adv-cql', 1)]:.1f}",
        f"nominal policy lost {adv1['nominal'] - adv1['zero']:.0f} points",
    )
    # "all below the fine-tuned models" at 5,000 updates; "the best arm of the study"
    assert all(got[k]["at"] < fine[k] for k in got)
    means = {
        (arm, algo): np.mean([scores[(algo, s)] for s in seeds])
        for arm, scores in (("fine", fine), ("scratch", scratch))
        for algo in ("cql", "adv-cql")
    }
    assert max(means, key=means.__getitem__) == ("scratch", "adv-cql"), means
