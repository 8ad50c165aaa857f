"""The results page's score tables: the compact D4RL-style table that opens a preset's section,
the IQM over datasets with its interval, and the tables of differences paired by seed."""

from __future__ import annotations

from typing import Any

import numpy as np

from droneoffline.experiments.plots import Run, is_plain, trains_online
from droneoffline.experiments.stats import MIN_SEEDS, aggregate_iqm
from droneoffline.experiments.summary import HEADLINE_ALGOS


def paired_section(paired: list[dict[str, Any]], title: str, against: str, column: str) -> list[str]:
    """A paired-differences table of the page (none where nothing pairs)."""
    if not paired:
        return []
    lines = [
        "",
        f"### {title}",
        "",
        f"Each algorithm's final normalised score minus {against} on the same seed (same dataset, "
        f"preset and updates): the mean difference, the seeds' range (from {MIN_SEEDS} seeds a 95% "
        "percentile-bootstrap interval of the mean), and the seeds won (a tie is not a win).",
        "",
        f"| dataset | algo | settings | seeds | {column} | range, or 95% CI | wins | differences |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in paired:
        diffs = ", ".join(f"{d:+.1f}" for d in p["differences"])
        lines.append(
            f"| {p['dataset']} | {p['algo']} | {p['settings']} | {len(p['seeds'])} | "
            f"{p['mean_difference']:+.1f} | {p['paired'].interval_text()} | "
            f"{p['wins']}/{len(p['seeds'])} | {diffs} |"
        )
    return lines


def compact_section(runs: list[Run], datasets: list[str] | None, source: str) -> list[str]:
    """The D4RL-style table that opens the results: a row a dataset, a column an algorithm, each
    cell the mean +- std of the default-settings runs over their seeds (seeds in brackets where
    fewer than the row's most), the best mean of a row in bold; then each algorithm's IQM over
    the datasets where it has every seed, with a stratified-bootstrap interval."""
    plain = [r for r in runs if is_plain(r) and not trains_online(r.algo)]
    if not plain:
        return []
    order = datasets or sorted({r.dataset for r in plain})
    order = [d for d in order if any(r.dataset == d for r in plain)]
    algos = [a for a in HEADLINE_ALGOS if any(r.algo == a for r in plain)]
    algos += sorted({r.algo for r in plain} - set(algos))
    cells: dict[tuple[str, str], list[float]] = {}
    for r in plain:
        if r.dataset in order:
            cells.setdefault((r.dataset, r.algo), []).append(r.final_score)
    lines = [
        f"Final normalised score, mean +- std over seeds (population std, ddof 0; {source}; the "
        "algorithms' default "
        "settings), the best of a row in bold; a cell with fewer seeds than its row's most says "
        "how many it has.",
        "",
        "| dataset | " + " | ".join(algos) + " |",
        "|---|" + "---:|" * len(algos),
    ]
    for dataset in order:
        scores = {a: cells[(dataset, a)] for a in algos if (dataset, a) in cells}
        most = max(len(v) for v in scores.values())
        best = max(float(np.mean(v)) for v in scores.values())
        row = []
        for a in algos:
            if a not in scores:
                row.append("")
                continue
            v = np.asarray(scores[a])
            text = f"{v.mean():.1f} +- {v.std():.1f}" + (f" ({len(v)})" if len(v) < most else "")
            row.append(f"**{text}**" if float(v.mean()) == best else text)
        lines.append(f"| {dataset} | " + " | ".join(row) + " |")
    lines += ["", *aggregate_lines(cells, order, algos), ""]
    return lines


def aggregate_lines(
    cells: dict[tuple[str, str], list[float]], order: list[str], algos: list[str]
) -> list[str]:
    """Each algorithm's IQM over the (dataset, seed) final scores of the datasets where every
    algorithm has the same seeds as the others (the most common count), with a 95%
    stratified-bootstrap interval (:func:`~droneoffline.experiments.stats.aggregate_iqm`)."""
    counts = [len(cells.get((d, a), [])) for d in order for a in algos]
    seeds = max(set(counts), key=counts.count) if counts else 0
    complete = [d for d in order if all(len(cells.get((d, a), [])) == seeds for a in algos)]
    if seeds == 0 or not complete:
        return []
    matrix = {a: np.array([[cells[(d, a)][i] for d in complete] for i in range(seeds)]) for a in algos}
    estimates = aggregate_iqm(matrix)
    return [
        f"Across the {len(complete)} datasets where every algorithm has {seeds} seeds: the IQM of the "
        f"{seeds * len(complete)} (dataset, seed) final scores, with a 95% stratified-bootstrap "
        "interval (seeds resampled within each dataset, as rliable's StratifiedBootstrap does; "
        "computed with numpy and scipy by `droneoffline.experiments.stats`, since rliable does not "
        "repeat its draws from a seed here).",
        "",
        "| | " + " | ".join(algos) + " |",
        "|---|" + "---:|" * len(algos),
        "| IQM [95% CI] | "
        + " | ".join(f"{estimates[a][0]:.1f} [{estimates[a][1]:.1f}, {estimates[a][2]:.1f}]" for a in algos)
        + " |",
    ]
