"""The reference table's plan (``benchmarks/table.toml``) and how much of it the finished runs cover.

A plan names groups of datasets and algorithms, each to be run at the plan's seeds on its
preset, for the preset's number of updates (or the plan's ``steps``); a group with
``aggregate = true`` asks for BC or CQL with the teacher's episodes aggregated into the data as
ADV-CQL aggregates them (BC as the paper runs it, CQL as ADV-CQL at advice weight 0). A run
counts in a cell only with its algorithm's default settings (the aggregation aside, in an
aggregating column). The results page shows, per dataset and column, the seeds finished, and
what is left.
"""

from __future__ import annotations

import json
import math
import shlex
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from droneoffline.algos import registry
from droneoffline.algos.aggregation import AGGREGATION_SETTINGS, DEFAULT_TEACHER
from droneoffline.data.ids import parse_dataset_id
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.plots import ResultsError, Run, is_plain

#: the algorithms an ``aggregate = true`` group may name, and the settings of their aggregation
AGGREGATING = ("bc", "cql")
_AGGREGATION = tuple(s.name for s in AGGREGATION_SETTINGS)
#: where the commands the page prints train the runs, before they are kept in the page's folder
RUNS_OUT = Path("runs/table")
#: a sweep's default episodes of each final evaluation (``sweep --final-episodes``)
FINAL_EPISODES = registry.FINAL_EPISODES


@dataclass(frozen=True)
class Column:
    """An algorithm as the table runs it: its defaults, or (``aggregate``) with aggregation; or
    (``variant``) the runs of one ablation folder, ``benchmarks/cpu/ablation/<variant>``, which
    the notes pair with the table's columns but no plan holds."""

    algo: str
    aggregate: bool = False
    variant: str | None = None

    @property
    def label(self) -> str:
        if self.variant is not None:
            return f"{self.algo} ({self.variant})"
        return f"{self.algo} + aggregation" if self.aggregate else self.algo


@dataclass(frozen=True)
class TablePlan:
    seeds: tuple[int, ...]
    preset: str
    #: the updates a run must be configured for to count (exactly); None: the preset's for its task
    steps: int | None
    #: the (dataset, column) cells in the plan's order
    cells: tuple[tuple[str, Column], ...]
    #: the scenarios each final model is flown in too (``sweep --scenario``), or None
    scenario: str | None = None

    @property
    def runs_out(self) -> Path:
        """Where the plan's sweeps train (each preset its own folder: a sweep refuses to mix them)."""
        return RUNS_OUT if self.preset == "cpu" else RUNS_OUT.with_name(f"{RUNS_OUT.name}-{self.preset}")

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
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ResultsError(f"table plan {path} is unreadable: {err}") from None

    def bad(what: str) -> ResultsError:
        return ResultsError(f"table plan {path}: {what}")

    seeds = raw.get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise bad("`seeds` must be a list of seeds, e.g. [0, 1, 2]")
    preset = raw.get("preset", "cpu")
    if preset not in registry.PRESETS:
        raise bad(f"unknown preset {preset!r}; valid: {', '.join(registry.PRESETS)}")
    steps = raw.get("steps")
    if steps is not None and (not isinstance(steps, int) or isinstance(steps, bool) or steps < 1):
        raise bad("`steps`, where given, must be a positive number of updates")
    scenario = raw.get("scenario")
    if scenario is not None:
        from droneoffline.evaluate import scenario_names  # noqa: PLC0415  (the physics, only where asked)

        try:
            scenario_names(str(scenario))
        except DroneOfflineError as err:
            raise bad(f"`scenario`: {err}") from None
    groups = raw.get("group")
    if not isinstance(groups, list) or not groups:
        raise bad("no [[group]] of datasets and algos")
    cells: list[tuple[str, Column]] = []
    for k, group in enumerate(groups, 1):
        cells += _group_cells(k, group, bad)
    return TablePlan(
        tuple(sorted(set(seeds))),
        str(preset),
        steps,
        tuple(dict.fromkeys(cells)),
        None if scenario is None else str(scenario),
    )


def _group_cells(k: int, group: Any, bad: Callable[[str], ResultsError]) -> list[tuple[str, Column]]:
    """The cells of the plan's ``k``-th group; a malformed group is ``bad``'s error."""
    cells: list[tuple[str, Column]] = []
    if not isinstance(group, dict):
        raise bad(f"group {k} is not a table of `datasets` and `algos`")
    datasets, algos = group.get("datasets"), group.get("algos")
    if not isinstance(datasets, list) or not datasets or not isinstance(algos, list) or not algos:
        raise bad(f"group {k} needs `datasets` and `algos` lists")
    aggregate = group.get("aggregate", False)
    if not isinstance(aggregate, bool):
        raise bad(f"group {k}: `aggregate` must be true or false")
    for algo in algos:
        try:
            registry.get(str(algo), offline=True)
        except DroneOfflineError as err:
            raise bad(f"group {k}: {err}") from None
        if aggregate and algo not in AGGREGATING:
            raise bad(f"group {k}: only {' and '.join(AGGREGATING)} run with aggregation here, not {algo!r}")
    for dataset in datasets:
        try:
            alias = parse_dataset_id(str(dataset)).alias
        except DroneOfflineError as err:
            raise bad(f"group {k}: {err}") from None
        cells += [(alias, Column(str(a), aggregate)) for a in algos]
    return cells


def dataset_alias(dataset: str) -> str | None:
    """A run's dataset as its alias, or None for an online run's env."""
    try:
        return parse_dataset_id(dataset).alias
    except DroneOfflineError:
        return None  # an online run's env, not a dataset


def column_of(run: Run, preset: str) -> Column | None:
    """The table column a run counts in: its algorithm with its defaults, or an aggregating
    BC or CQL that aggregates as ADV-CQL does; None for any other settings."""
    if is_plain(run):
        return Column(run.algo)
    if run.algo not in AGGREGATING:
        return None
    # aggregating as ADV-CQL does on this preset (its live teacher, every and how many episodes)
    adv = {**registry.get("adv-cql").defaults(preset), "teacher": DEFAULT_TEACHER}
    if any(run.settings.get(k) != adv[k] for k in _AGGREGATION):
        return None
    own = registry.get(run.algo).defaults(preset)
    rest = replace(run, settings={**run.settings, **{k: own[k] for k in _AGGREGATION if k in run.settings}})
    return Column(run.algo, aggregate=True) if is_plain(rest) else None


def coverage(plan: TablePlan, runs: list[Run]) -> dict[tuple[str, Column], list[Run]]:
    """The finished runs of each cell: of its dataset, column, preset and length, at the plan's seeds."""
    found: dict[tuple[str, Column], list[Run]] = {cell: [] for cell in plan.cells}
    preset = registry.run_preset(plan.preset)
    for run in runs:
        if str(run.settings.get("preset", "cpu")) != plan.preset or run.seed not in plan.seeds:
            continue
        steps = plan.steps if plan.steps is not None else preset.steps_for(run.task)
        if run.settings.get("steps") != steps:
            continue
        column, alias = column_of(run, plan.preset), dataset_alias(run.dataset)
        if column is not None and alias is not None and (alias, column) in found:
            found[(alias, column)].append(run)
    return found


def _seeds_text(seeds: tuple[int, ...]) -> str:
    contiguous = len(seeds) > 2 and seeds == tuple(range(seeds[0], seeds[-1] + 1))
    return f"{seeds[0]}-{seeds[-1]}" if contiguous else ",".join(map(str, seeds))


def _evaluation_flags(runs: list[Run], preset: str) -> list[str]:
    """``--eval-every``/``--eval-episodes`` where the counted runs all evaluated otherwise than the
    preset does (a sweep refuses to join runs made with other evaluation settings). Runs of one
    column evaluated in more than one way cannot all be joined: the preset's settings then."""
    made = set()
    for run in runs:
        cfg = json.loads((run.path / "config.json").read_text())
        made.add((cfg.get("eval_every"), cfg.get("eval_episodes")))
    own = registry.run_preset(preset)
    if len(made) != 1 or made == {(own.eval_every, own.eval_episodes)} or None in next(iter(made)):
        return []
    ((every, episodes),) = made
    return [f"--eval-every {every}", f"--eval-episodes {episodes}"]


#: one sweep: aggregating or not, its datasets, its evaluation flags
_SweepKey = tuple[bool, tuple[str, ...], tuple[str, ...]]


def _sweeps(
    plan: TablePlan, found: dict[tuple[str, Column], list[Run]], missing: dict[Column, tuple[str, ...]]
) -> dict[_SweepKey, list[str]]:
    """The algorithms of each sweep: columns missing runs on the same datasets, whose runs there
    so far evaluated alike (a sweep refuses to join runs evaluated otherwise), go in one."""
    grouped: dict[_SweepKey, list[str]] = {}
    unrun = []
    place = {d: k for k, d in enumerate(plan.datasets)}
    for column, datasets in missing.items():
        by_flags: dict[tuple[str, ...], list[str]] = {}
        fresh = []
        for d in datasets:
            if found[(d, column)]:
                by_flags.setdefault(tuple(_evaluation_flags(found[(d, column)], plan.preset)), []).append(d)
            else:
                fresh.append(d)
        if not by_flags:
            unrun.append(column)  # no run yet to join: it goes with any sweep of its datasets
            continue
        first = next(iter(by_flags))  # a dataset with no run yet can take any evaluation
        by_flags[first] = sorted(by_flags[first] + fresh, key=place.__getitem__)
        for flags, ds in by_flags.items():
            grouped.setdefault((column.aggregate, tuple(ds), flags), []).append(column.algo)
    for column in unrun:
        like = [k for k in grouped if k[:2] == (column.aggregate, missing[column])]
        key = like[0] if like else (column.aggregate, missing[column], ())
        grouped.setdefault(key, []).append(column.algo)
    return grouped


def _aggregation_flags(algos: list[str], preset: str) -> list[str]:
    """What makes ``algos`` aggregate as ADV-CQL does: each setting where its default differs
    from ADV-CQL's (with the table's teacher) for any of them."""
    adv = {**registry.get("adv-cql").defaults(preset), "teacher": DEFAULT_TEACHER}
    owns = [registry.get(a).defaults(preset) for a in algos]
    return [
        f"{setting.option} {shlex.quote(str(adv[setting.name]))}"
        for setting in AGGREGATION_SETTINGS
        if any(adv[setting.name] != own.get(setting.name) for own in owns)
    ]


def sweep_commands(
    plan: TablePlan,
    found: dict[tuple[str, Column], list[Run]],
    keep: Path,
    final_episodes: int | None = None,
) -> list[str]:
    """The sweeps that finish the table: one per set of columns missing runs on the same datasets.

    Each trains into the plan's :attr:`~TablePlan.runs_out` and keeps its runs in ``keep``
    (aggregating columns: in ``keep/aggregation``), evaluating as the runs counted so far on its datasets did
    (``final_episodes``: the episodes of the final evaluations the page reads); a sweep skips
    the seeds kept there already (at ``<dataset>/<algo>/seed-N``), so each command can be run
    as it stands, again after an interruption, or beside the others on another core.
    """
    want = len(plan.seeds)
    done = {cell: len({r.seed for r in group}) for cell, group in found.items()}
    missing: dict[Column, tuple[str, ...]] = {}
    for column in plan.columns:
        short = tuple(d for d in plan.datasets if (d, column) in done and done[(d, column)] < want)
        if short:
            missing[column] = short
    order: dict[str, int] = {}
    for k, c in enumerate(plan.columns):
        order.setdefault(c.algo, k)
    commands = []
    for (aggregate, datasets, flags), unordered in _sweeps(plan, found, missing).items():
        algos = sorted(unordered, key=order.__getitem__)
        words = ["droneoffline sweep", f"--datasets {','.join(datasets)}", f"--algos {','.join(algos)}"]
        words.append(f"--seeds {_seeds_text(plan.seeds)}")
        if plan.preset != "cpu":
            words.append(f"--preset {plan.preset}")
        if plan.steps is not None:
            words.append(f"--steps {plan.steps}")
        words += flags
        if final_episodes is not None and final_episodes != FINAL_EPISODES:
            words.append(f"--final-episodes {final_episodes}")
        if plan.scenario is not None:
            words.append(f"--scenario {shlex.quote(plan.scenario)}")
        out, into = plan.runs_out, keep
        if aggregate:
            words += _aggregation_flags(algos, plan.preset)
            out, into = out / "aggregation", into / "aggregation"
        words += [f"--out {shlex.quote(str(out))}", f"--keep {shlex.quote(str(into))}"]
        commands.append(" ".join(words))
    return commands


def coverage_section(
    plan: TablePlan,
    runs: list[Run],
    source: Path,
    keep: Path,
    final_episodes: int | None = None,
    *,
    heading: str = "## The reference table",
    timing: dict[str, float] | None = None,
    timing_source: str = "",
) -> list[str]:
    """The page's section: a matrix of seeds done per cell, the cells complete, the runs left,
    their compute at the mean wall time of each column's finished runs (a column with none yet:
    ``timing``'s seconds per update of its algorithm, times the cell's updates), and the sweeps
    that run them, keeping them in ``keep``."""
    found = coverage(plan, runs)
    want = len(plan.seeds)
    done = {cell: len({r.seed for r in group}) for cell, group in found.items()}
    complete = sum(n == want for n in done.values())
    left = sum(want - n for n in done.values())
    columns = plan.columns
    lines = [
        heading,
        "",
        f"What `{source}` asks for: each dataset with each algorithm at seeds "
        f"{', '.join(map(str, plan.seeds))} ({plan.preset} preset), and the seeds finished so far. "
        f"{complete} of {len(plan.cells)} cells are complete"
        + (
            f"; {left} run{' is' if left == 1 else 's are'} left."
            if left
            else ": every run it asks for is finished."
        ),
        "",
    ]
    preset = registry.run_preset(plan.preset)
    hours: dict[tuple[str, Column], float | None] = {}
    guessed = False  # an estimate from ``timing`` rather than the column's own runs
    for column in columns:
        cells = [c for c in plan.cells if c[1] == column]
        timed = [r.seconds for c in cells for r in found[c]]
        for c in cells:
            missing = want - done[c]
            if not missing:
                hours[c] = 0.0
            elif timed:
                hours[c] = missing * sum(timed) / len(timed) / 3600
            elif timing and column.algo in timing:
                steps = (
                    plan.steps if plan.steps is not None else preset.steps_for(parse_dataset_id(c[0]).task)
                )
                hours[c] = missing * steps * timing[column.algo] / 3600
                guessed = True
            else:
                hours[c] = None
    unknown = list(dict.fromkeys(c[1].label for c in plan.cells if hours[c] is None))
    total = sum(h for h in hours.values() if h)
    extra = " | core-hours left" if left else ""
    lines += [
        "| dataset | " + " | ".join(c.label for c in columns) + extra + " |",
        "|---|" + "---|" * len(columns) + ("---:|" if left else ""),
    ]
    for dataset in plan.datasets:
        shown = []
        for column in columns:
            n = done.get((dataset, column))
            shown.append("" if n is None else f"**{n}/{want}**" if n == want else f"{n}/{want}")
        row = [h for c, h in hours.items() if c[0] == dataset]
        tail = ""
        if left:
            known = sum(h for h in row if h)
            tail = f" | {known:.0f}" + ("+" if any(h is None for h in row) else "") + " |"
        lines.append(f"| {dataset} | " + " | ".join(shown) + (tail or " |"))
    if left:
        estimate = (
            f"about {math.ceil(total)} core-hours at the mean wall time of each column's finished runs"
            + (
                f" (a column with none finished yet: its algorithm's wall time per update in {timing_source})"
                if guessed
                else ""
            )
            if total
            else "no estimate yet"
        )
        lines += [
            "",
            f"The {left} runs left take {estimate}"
            + (f" (none finished yet of {', '.join(unknown)})" if unknown else "")
            + f". These sweeps run them, skipping the seeds already kept in {keep} (each takes every "
            "core; with `--num-cpus 1` they run side by side, one a core):",
            "",
            "```",
            *sweep_commands(plan, found, keep, final_episodes),
            "```",
        ]
    return [*lines, ""]
