"""The figures typed into the user pages outside the notes (quickstart, getting data, the ADV-CQL
page), computed again from the committed files they come from."""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"


def _page(name: str) -> str:
    # the prose wraps at any space: compare with every run of whitespace as one space
    return " ".join((DOCS / name).read_text().split())


def _says(name: str, *phrases: str) -> None:
    text = _page(name)
    missing = [p for p in phrases if p not in text]
    assert not missing, f"docs/{name} should say (from the committed files): {missing}"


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
        "quickstart.md",
        f"a seed of CQL, its three arms, took {min(minutes):.0f}-{max(minutes):.0f} minutes on one core",
    )


def test_getting_data_counts_the_release_and_what_was_added_since() -> None:
    released = tomllib.loads((ROOT / "datasets" / "releases" / "1.0.0.toml").read_text())
    ids = {"-".join(d["id"].split("/")[1:]) for d in released["dataset"]}
    recipes = {p.stem for p in (ROOT / "datasets").glob("*.toml")}
    added = sorted(recipes - ids)
    assert added and all("offset-payload" in a for a in added)
    _says(
        "getting-data.md",
        f"the {len(ids)} datasets of release 1.0.0 and the {_words(len(added))} offset-payload datasets "
        "added since",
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
        "algorithms/adv-cql.md",
        f"which reads as the second ({min(temps):.2f}-{max(temps):.2f} at 10,000 updates in the "
        "ablation's seed-0 runs, from its start at 1.0)",
    )
