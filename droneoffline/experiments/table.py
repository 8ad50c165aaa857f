"""The reference table's plan (``benchmarks/table.toml``) and how much of it the finished runs cover.

A plan names groups of datasets and algorithms, each to be run at the plan's seeds on its
preset; a group with ``aggregate = true`` asks for the algorithms with the teacher's episodes
aggregated into the data (BC as the paper runs it, CQL as ADV-CQL at advice weight 0). The
results page shows, per dataset and column, the seeds finished, and what is left.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from droneoffline.algos import registry
from droneoffline.data.ids import parse_dataset_id
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.plots import ResultsError, Run, is_plain


@dataclass(frozen=True)
class Column:
    """An algorithm as the table runs it: its defaults, or (``aggregate``) with aggregation."""

    algo: str
    aggregate: bool = False

    @property
    def label(self) -> str:
        return f"{self.algo} + aggregation" if self.aggregate else self.algo


@dataclass(frozen=True)
class TablePlan:
    seeds: tuple[int, ...]
    preset: str
    #: the (dataset, column) cells in the plan's order
    cells: tuple[tuple[str, Column], ...]

    @property
    def datasets(self) -> list[str]:
        return list(dict.fromkeys(d for d, _ in self.cells))

    @property
    def columns(self) -> list[Column]:
        return list(dict.fromkeys(c for _, c in self.cells))


def load_plan(path: Path) -> TablePlan:
    """Read a plan; anything malformed is a :class:`ResultsError` naming the file."""
    try:
        raw: dict[str, Any] = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ResultsError(f"table plan {path} is unreadable: {err}") from None

    def bad(what: str) -> ResultsError:
        return ResultsError(f"table plan {path}: {what}")

    seeds = raw.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise bad("`seeds` must be a list of seeds, e.g. [0, 1, 2]")
    preset = raw.get("preset", "cpu")
    groups = raw.get("group")
    if not isinstance(groups, list) or not groups:
        raise bad("no [[group]] of datasets and algos")
    cells: list[tuple[str, Column]] = []
    for k, group in enumerate(groups, 1):
        datasets, algos = group.get("datasets"), group.get("algos")
        if not isinstance(datasets, list) or not datasets or not isinstance(algos, list) or not algos:
            raise bad(f"group {k} needs `datasets` and `algos` lists")
        for algo in algos:
            try:
                registry.get(str(algo), offline=True)
            except DroneOfflineError as err:
                raise bad(f"group {k}: {err}") from None
        for dataset in datasets:
            try:
                alias = parse_dataset_id(str(dataset)).alias
            except DroneOfflineError as err:
                raise bad(f"group {k}: {err}") from None
            cells += [(alias, Column(str(a), bool(group.get("aggregate", False)))) for a in algos]
    return TablePlan(tuple(sorted(set(seeds))), str(preset), tuple(dict.fromkeys(cells)))


def _alias(dataset: str) -> str | None:
    try:
        return parse_dataset_id(dataset).alias
    except DroneOfflineError:
        return None  # an online run's env, not a dataset


def _column_of(run: Run) -> Column | None:
    if is_plain(run):
        return Column(run.algo)
    if run.settings.get("aggregate_every") and run.algo in ("bc", "cql"):
        return Column(run.algo, aggregate=True)
    return None


def coverage(plan: TablePlan, runs: list[Run]) -> dict[tuple[str, Column], list[Run]]:
    """The finished runs of each cell: of its dataset, column and preset, at the plan's seeds."""
    found: dict[tuple[str, Column], list[Run]] = {cell: [] for cell in plan.cells}
    for run in runs:
        if str(run.settings.get("preset", "cpu")) != plan.preset or run.seed not in plan.seeds:
            continue
        column, alias = _column_of(run), _alias(run.dataset)
        if column is not None and alias is not None and (alias, column) in found:
            found[(alias, column)].append(run)
    return found


def coverage_section(plan: TablePlan, runs: list[Run], source: Path) -> list[str]:
    """The page's section: a matrix of seeds done per cell, the cells complete, the runs left,
    and their compute at the mean wall time of each column's finished runs."""
    found = coverage(plan, runs)
    want = len(plan.seeds)
    done = {cell: len({r.seed for r in group}) for cell, group in found.items()}
    complete = sum(n == want for n in done.values())
    left = sum(want - n for n in done.values())
    columns = plan.columns
    lines = [
        "## The reference table",
        "",
        f"What `{source}` asks for: each dataset with each algorithm at seeds "
        f"{', '.join(map(str, plan.seeds))} ({plan.preset} preset), and the seeds finished so far. "
        f"{complete} of {len(plan.cells)} cells are complete; {left} runs are left.",
        "",
        "| dataset | " + " | ".join(c.label for c in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for dataset in plan.datasets:
        shown = []
        for column in columns:
            n = done.get((dataset, column))
            shown.append("" if n is None else f"**{n}/{want}**" if n == want else f"{n}/{want}")
        lines.append(f"| {dataset} | " + " | ".join(shown) + " |")
    hours = 0.0
    unknown = []
    for column in columns:
        missing = sum(want - done[c] for c in plan.cells if c[1] == column)
        timed = [r.seconds for c in plan.cells if c[1] == column for r in found[c]]
        if missing and timed:
            hours += missing * sum(timed) / len(timed) / 3600
        elif missing:
            unknown.append(column.label)
    if left:
        estimate = (
            f"about {math.ceil(hours)} core-hours at the mean wall time of each column's finished runs"
            if hours
            else "no estimate yet"
        )
        lines += [
            "",
            f"The {left} runs left take {estimate}"
            + (f" (none finished yet of {', '.join(unknown)})" if unknown else "")
            + "; `droneoffline sweep --datasets ... --algos ... --seeds ... --keep benchmarks/cpu` runs "
            "them, skipping the finished ones.",
        ]
    return [*lines, ""]
