"""The blocks of generated figures in the notes, and the baseline runs they and the cards read.

A note quotes committed results between markers that ``make results-page`` fills again: a
``<!-- cells: DATASETS ALGOS -->`` block (each cell's seeds, mean, std and range, from the
default-settings cpu runs), a ``<!-- paired: DATASETS ALGOS minus BASELINE -->`` block (each
algorithm's final score minus the baseline's on the same seeds: the mean difference, the
seeds' range or from 5 seeds a 95% interval, the seeds won; ``cql+aggregation`` names CQL
aggregating as ADV-CQL does, ``adv-cql@NAME`` the ADV-CQL runs of the ablation folder
``ablation/NAME``, a baseline ``bc,bc-10`` the better of the two on each seed; ending ``at long``,
from the long preset's runs) or a
``<!-- card figures: DATASETS -->`` block (each dataset's own score beside BC's and 10%-BC's,
from its card). Tests hold the committed notes to them.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from droneoffline.algos.registry import names as registry_names
from droneoffline.algos.registry import run_preset
from droneoffline.experiments.ablation_page import variant_name
from droneoffline.experiments.plots import (
    ResultsError,
    Run,
    find_runs,
    is_plain,
    split_finished,
    use_saved_evaluations,
)
from droneoffline.experiments.stats import paired_spread, spread
from droneoffline.experiments.table import Column, column_of, dataset_alias
from droneoffline.files import write_text


def plain_runs(
    runs_dir: Path,
    algos: tuple[str, ...],
    evaluation: int | None = None,
    preset: str = "cpu",
    steps: int | None = None,
) -> list[Run]:
    """The finished runs of ``algos`` under ``runs_dir`` with their default settings and the
    ``preset``'s length (by default the cpu preset's; ``steps``: that many updates instead):
    the baseline runs the summary and the cards report (their final scores from the saved
    ``evaluation``-episode evaluations, where given)."""
    runs, _ = split_finished(find_runs(runs_dir)) if runs_dir.is_dir() else ([], [])
    length = run_preset(preset)
    runs = [
        r
        for r in runs
        if r.algo in algos
        and is_plain(r)
        and r.settings.get("preset") == preset
        and r.settings.get("steps") == (steps if steps is not None else length.steps_for(r.task))
    ]
    if evaluation is not None:
        use_saved_evaluations(runs, evaluation)
    return runs


CELLS_BEGIN = re.compile(r"<!-- cells: (?P<datasets>[a-z0-9_,-]+) (?P<algos>[a-z0-9+,-]+) -->")
CELLS_END = "<!-- end of cells -->"


def cells_table(runs: list[Run], datasets: list[str], algos: list[str]) -> str:
    """The final scores of the plain runs (default settings, the cpu preset's length) of each
    dataset and algorithm: seeds, mean +- std and the seeds' range."""
    lines = ["| dataset | algorithm | seeds | mean +- std | range |", "|---|---|---|---|---|"]
    for dataset in datasets:
        for algo in algos:
            scores = np.array([r.final_score for r in runs if r.dataset == dataset and r.algo == algo])
            if not len(scores):
                lines.append(f"| {dataset} | {algo} | 0 | no committed run | |")
                continue
            cell = spread(scores)
            lines.append(
                f"| {dataset} | {algo} | {cell.n} | {cell.mean:.1f} +- {cell.std:.1f} | "
                f"[{cell.low:.1f}, {cell.high:.1f}] |"
            )
    return "\n".join(lines)


def _fill(
    text: str, what: str, begin: re.Pattern[str], end: str, table: Callable[[re.Match[str]], str]
) -> str:
    """``text`` with every block between ``begin`` and ``end`` made again by ``table``."""
    out, rest = [], text
    while (match := begin.search(rest)) is not None:
        stop = rest.find(end, match.end())
        if stop < 0:
            raise ResultsError(f"a {what} block ({match.group(0)}) has no {end}")
        out += [rest[: match.end()], "\n", table(match), "\n"]
        rest = rest[stop:]
    return "".join(out) + rest


def fill_cells(text: str, runs: list[Run]) -> str:
    """``text`` with every block of committed cells made again from ``runs``."""
    return _fill(
        text,
        "cells",
        CELLS_BEGIN,
        CELLS_END,
        lambda m: cells_table(runs, m.group("datasets").split(","), m.group("algos").split(",")),
    )


PAIRED_BEGIN = re.compile(
    r"<!-- paired: (?P<datasets>[a-z0-9_,-]+) (?P<algos>[a-z0-9+,@.-]+) "
    r"minus (?P<baseline>[a-z0-9+,@.-]+)(?: at (?P<preset>[a-z]+))? -->"
)
PAIRED_END = "<!-- end of paired -->"
_AGGREGATING = "+aggregation"
_VARIANT = "@"


def _column(token: str) -> Column:
    """``cql``, ``cql+aggregation`` or ``adv-cql@NAME`` (the runs of ``ablation/NAME``) as a column."""
    if _VARIANT in token:
        algo, variant = token.split(_VARIANT, 1)
        return Column(algo, variant=variant)
    if token.endswith(_AGGREGATING):
        return Column(token.removesuffix(_AGGREGATING), aggregate=True)
    return Column(token)


Cells = dict[tuple[str, Column], dict[int, float]]


def cpu_cells(runs_dir: Path, evaluation: int | None = None) -> Cells:
    """Each (dataset, column) of the finished cpu runs of the preset's length: its final score
    by seed (the saved ``evaluation``-episode evaluations, where given). A run kept under
    ``ablation/NAME`` counts in the column of its variant, and in its table column as well where
    its settings are one's (the default's own ablation runs are table cells)."""
    return preset_cells(runs_dir, "cpu", evaluation)


def preset_cells(runs_dir: Path, preset: str, evaluation: int | None = None) -> Cells:
    """:func:`cpu_cells` for the runs of another preset (``long``: those under ``benchmarks/long``),
    of that preset's length; the runs of any other preset or length in the folder count in none."""
    runs, _ = split_finished(find_runs(runs_dir)) if runs_dir.is_dir() else ([], [])
    length = run_preset(preset)
    runs = [
        r
        for r in runs
        if (r.settings.get("preset"), r.settings.get("steps")) == (preset, length.steps_for(r.task))
    ]
    cells: dict[tuple[str, Column], dict[int, float]] = {}
    for r in runs:
        alias = dataset_alias(r.dataset)
        columns = [c for c in (column_of(r, preset), _variant_of(r, runs_dir)) if c is not None]
        if not columns or alias is None:
            continue
        if evaluation is not None:
            use_saved_evaluations([r], evaluation)
        for column in columns:
            cells.setdefault((alias, column), {})[r.seed] = r.final_score
    return cells


def _variant_of(run: Run, runs_dir: Path) -> Column | None:
    """The ablation column of a run kept under ``runs_dir/ablation/NAME``, else None."""
    variant = variant_name(run.path, runs_dir)
    return Column(run.algo, variant=variant) if variant is not None else None


def paired_block(
    cells: dict[tuple[str, Column], dict[int, float]], datasets: list[str], algos: list[str], baseline: str
) -> str:
    """Each algorithm minus ``baseline`` (the better of its algorithms on each seed) on the seeds
    both ran, per dataset: the mean difference, its range or interval, the seeds won; then, per
    algorithm, a line counting the datasets it leads or trails on every seed (:func:`tally`)."""
    base_columns = [_column(b) for b in baseline.split(",")]
    wins: dict[str, dict[str, tuple[int, int, int]]] = {token: {} for token in algos}
    lines = [
        f"| dataset | algorithm | seeds | minus {baseline.replace(',', ' or ')} | range, or 95% CI | wins |",
        "|---|---|---|---|---|---|",
    ]
    for dataset in datasets:
        bases = [cells.get((dataset, c), {}) for c in base_columns]
        best = {s: max(b[s] for b in bases) for s in set.intersection(*(set(b) for b in bases))}
        for token in algos:
            mine = cells.get((dataset, _column(token)), {})
            seeds = sorted(set(mine) & set(best))
            if not seeds:
                lines.append(f"| {dataset} | {token} | 0 | no seed of both committed | | |")
                continue
            differences = np.array([mine[s] - best[s] for s in seeds])
            paired = paired_spread(differences)
            wins[token][dataset] = (paired.wins, int((differences < 0).sum()), paired.n)
            lines.append(
                f"| {dataset} | {token} | {paired.n} | {paired.mean:+.1f} | {paired.interval_text()} "
                f"| {paired.wins}/{paired.n} |"
            )
    tallies = [tally(token, baseline, wins[token], len(datasets)) for token in algos]
    return "\n".join([*lines, "", "\n\n".join(tallies)])


#: the seeds a cell has when it is complete (the reference table's 0-2)
FULL_SEEDS = 3


def tally(token: str, baseline: str, wins: dict[str, tuple[int, int, int]], datasets: int) -> str:
    """One line of a paired block: on how many of the datasets whose cells are complete on both
    sides (:data:`FULL_SEEDS` paired seeds) ``token`` is ahead on every seed, behind on every
    seed, or either way (a tie on a seed counts as neither), and how many are not complete yet."""
    full = {d: (w, lost, n) for d, (w, lost, n) in wins.items() if n >= FULL_SEEDS}
    ahead = [d for d, (w, _, n) in full.items() if w == n]
    behind = [d for d, (_, lost, n) in full.items() if lost == n]

    def named(ds: list[str]) -> str:
        return f" ({', '.join(ds)})" if ds else ""

    line = (
        f"{token} against {baseline.replace(',', ' or ')}, on the {len(full)} of {datasets} datasets with "
        f"{FULL_SEEDS} seeds of both: ahead on every seed on {len(ahead)}{named(ahead)}, behind on every "
        f"seed on {len(behind)}{named(behind)}, either way on {len(full) - len(ahead) - len(behind)}."
    )
    return line + ("" if len(full) == datasets else f" {datasets - len(full)} not complete yet.")


def fill_paired(text: str, cells: Cells, others: Mapping[str, Cells] | None = None) -> str:
    """``text`` with every block of paired differences made again from ``cells`` (the cpu
    runs'), or, for a block ending ``at PRESET``, from ``others[PRESET]``."""

    def of(preset: str | None) -> Cells:
        if preset in (None, "cpu"):
            return cells
        if others is None or preset not in others:
            raise ResultsError(
                f"a note's paired block reads the {preset} preset's runs: give their folder "
                f"(report --preset-section RUNS:PLAN with a plan of preset {preset!r})"
            )
        return others[preset]

    return _fill(
        text,
        "paired",
        PAIRED_BEGIN,
        PAIRED_END,
        lambda m: paired_block(
            of(m.group("preset")),
            m.group("datasets").split(","),
            m.group("algos").split(","),
            m.group("baseline"),
        ),
    )


CARDS_BEGIN = re.compile(r"<!-- card figures: (?P<datasets>[a-z0-9_,-]+) -->")
CARDS_END = "<!-- end of card figures -->"
_CARD_SCORE = re.compile(r"^\| Normalised score \| (?P<score>-?[0-9.]+) \|$", re.M)


def card_figures_table(recipes_dir: Path, datasets: list[str]) -> str:
    """Each dataset's own normalised score (its card's) beside BC's and 10%-BC's mean final
    score over their seeds (the cards' measured baselines, ``measured.json``)."""
    from droneoffline.data.suite.baselines import load_measured  # noqa: PLC0415  (only for notes)

    measured = load_measured(recipes_dir)
    lines = ["| dataset | data | BC | 10%-BC |", "|---|---|---|---|"]
    for dataset in datasets:
        card = recipes_dir / f"{dataset}.md"
        found = _CARD_SCORE.search(card.read_text()) if card.is_file() else None
        data = found.group("score") if found else "no card"
        cells = [
            f"{measured[dataset][algo]['mean']:.1f}" if algo in measured.get(dataset, {}) else "not measured"
            for algo in ("bc", "bc-10")
        ]
        lines.append(f"| {dataset} | {data} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fill_card_figures(text: str, recipes_dir: Path) -> str:
    """``text`` with every block of card figures made again from the cards in ``recipes_dir``."""
    return _fill(
        text,
        "card figures",
        CARDS_BEGIN,
        CARDS_END,
        lambda m: card_figures_table(recipes_dir, m.group("datasets").split(",")),
    )


def write_note_cells(
    notes: Path,
    runs_dir: Path,
    evaluation: int | None = None,
    recipes_dir: Path | None = None,
    presets: Mapping[str, Path] | None = None,
) -> list[Path]:
    """Make every block of committed cells in the notes under ``notes`` again (and, with
    ``recipes_dir``, every block of card figures); a paired block ``at PRESET`` reads the runs
    under ``presets[PRESET]``. The notes changed."""
    runs = plain_runs(runs_dir, tuple(registry_names()), evaluation)
    cells: Cells | None = None
    others = {name: preset_cells(folder, name, evaluation) for name, folder in (presets or {}).items()}
    changed = []
    for note in sorted(notes.glob("*.md")):
        text = note.read_text(encoding="utf-8")
        made = fill_cells(text, runs)
        if PAIRED_BEGIN.search(made):
            cells = cpu_cells(runs_dir, evaluation) if cells is None else cells
            made = fill_paired(made, cells, others)
        if recipes_dir is not None:
            made = fill_card_figures(made, recipes_dir)
        if made != text:
            write_text(note, made)
            changed.append(note)
    return changed
