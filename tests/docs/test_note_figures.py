"""The figures the notes' prose quotes, computed again from the committed files they come from.

Tables are generated between markers (``make results-page``); the sentences around them quote
figures too. Each test here computes a sentence's figures from the committed record (the
cards' ``datasets/measured.json``, the shipped SAC records, the runs' ``metrics.csv``) and
asserts the note says exactly that: a changed record, or a figure typed wrong, fails here.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NOTES = ROOT / "docs" / "notes"


@pytest.fixture(scope="module")
def measured() -> dict:
    return json.loads((ROOT / "datasets" / "measured.json").read_text())


def _note(name: str) -> str:
    # the prose wraps at any space: compare with every run of whitespace as one space
    return " ".join((NOTES / name).read_text().split())


def _says(note: str, *phrases: str) -> None:
    text = _note(note)
    missing = [p for p in phrases if p not in text]
    assert not missing, f"docs/notes/{note} should say (from the committed files): {missing}"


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
