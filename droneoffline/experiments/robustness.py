"""The robustness table: each final model's nominal score beside its scores in the dynamics-shift
scenarios it was flown in, and which shifts cost the models most. The results page, the budget
note and the ablation note each carry one."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from droneoffline.evaluate import final_evaluation, scenario_evaluations
from droneoffline.experiments.plots import (
    ResultsError,
    Run,
    find_runs,
    group_runs,
    is_plain,
    split_finished,
    trains_online,
    use_saved_evaluations,
)


def flown_runs(folders: tuple[Path, ...], evaluation: int | None) -> list[Run]:
    """The finished runs of the ``--robustness`` folders (each must exist)."""
    flown: list[Run] = []
    for folder in folders:
        if not folder.is_dir():
            raise ResultsError(f"no folder {folder} (runs flown in the scenarios, e.g. benchmarks/scenarios)")
        found = split_finished(find_runs(folder))[0]
        if evaluation is not None:
            use_saved_evaluations(found, evaluation)
        flown += found
    return flown


def flown_over(runs: list[Run], flown: list[Run]) -> list[Run]:
    """``runs`` with the runs ``flown`` in the scenarios in place of the same seed and settings
    (trained again with the scenario evaluation on, they stand for those runs in the table)."""

    def key(r: Run) -> tuple[str, str, str, int, str]:
        return (r.task, r.dataset, r.algo, r.seed, repr(sorted(r.settings.items())))

    again = {key(r) for r in flown}
    return [*(r for r in runs if key(r) not in again), *flown]


def robustness_section(
    runs: list[Run],
    episodes: int,
    *,
    heading: str = "## Robustness",
    plain_only: bool = True,
    docs: str = "",
    variant: Callable[[Run], str] | None = None,
    row_datasets: tuple[str, ...] = (),
    shifted_data: tuple[str, ...] = (),
) -> list[str]:
    """Per dataset and algorithm (default settings): the final model's nominal normalised score
    and its score in each named scenario it was flown in (``evaluate --scenario``, ``sweep
    --scenario``; each against the reference scores measured in that scenario), mean over the
    seeds that have it, on ``episodes`` episodes. Runs of one dataset and algorithm that differ in
    their settings are rows of their own, named by what differs (or by ``variant(run)``); under
    the table, which scenarios cost the models most (:func:`scenario_cost_lines`), over all of
    them and, with ``row_datasets``, over the models of those datasets alone, said beside the
    scenarios the suite's shifted-task data fly (``shifted_data``)."""
    from droneoffline.envs.scenarios import SCENARIOS  # noqa: PLC0415  (the physics of the shifts)

    found = flown_cells(runs, episodes, plain_only=plain_only, variant=variant)
    lines = [heading, ""]
    if not found:
        return [
            *lines,
            "No committed run was flown in the dynamics-shift scenarios yet: `droneoffline sweep ... "
            "--scenario standard` records them as each run finishes, `droneoffline evaluate RUN "
            f"--scenario standard` for one run with its model ([scenarios]({docs}scenarios.md)).",
            "",
        ]
    names = [n for n in SCENARIOS if any(n in sc for cell in found.values() for _, sc in cell)]
    lines += [
        f"Each final model flown in every named scenario ({episodes} episodes, the evaluation "
        "seeds), normalised with the random policy's and the PID expert's returns measured in "
        "that scenario; mean over the seeds (in brackets where a scenario has fewer seeds than "
        f"the cell), beside its nominal score. The [scenarios page]({docs}scenarios.md) says what each "
        "one shifts and by how much.",
        "",
        "| dataset | algo | seeds | nominal | " + " | ".join(names) + " |",
        "|---|---|---:|---:|" + "---:|" * len(names),
    ]
    for (dataset, algo, label), cell in sorted(found.items()):
        row = [f"{np.mean([n for n, _ in cell]):.1f}"]
        for name in names:
            got = [sc[name] for _, sc in cell if name in sc]
            text = f"{np.mean(got):.1f}" if got else ""
            row.append(text + (f" ({len(got)})" if got and len(got) < len(cell) else ""))
        shown = f"{algo} ({label})" if label else algo
        lines.append(f"| {dataset} | {shown} | {len(cell)} | " + " | ".join(row) + " |")
    lines += ["", *scenario_cost_lines([m for cell in found.values() for m in cell], names)]
    in_row = [m for (d, _, _), cell in found.items() if d in row_datasets for m in cell]
    in_row = [m for m in in_row if set(names) <= m[1].keys()]
    ranked = costliest(in_row, names)
    if row_datasets and ranked:
        top = sorted(n for n, _ in ranked[:2])
        data = sorted(shifted_data)
        said = (
            f"the suite's shifted-task data and the transfer study fly these two ({' and '.join(top)})"
            if data == top
            else f"the suite's shifted-task data fly {' and '.join(data) or 'none'}, not these two"
        )
        lines += [
            "",
            f"Over the {len(in_row)} models of {' and '.join(row_datasets)} alone, largest first: "
            + ", ".join(f"{n} {loss:+.1f}" for n, loss in ranked)
            + f". Of the two costliest here, {said} "
            f"([scenarios]({docs}scenarios.md#the-data-of-shifted-tasks)).",
            "",
            *loss_by_algorithm(found, names, row_datasets),
        ]
    return [*lines, ""]


def loss_by_algorithm(
    found: dict[tuple[str, str, str], Models], names: list[str], datasets: tuple[str, ...]
) -> list[str]:
    """Which shifts cost which learner: per algorithm (default settings), over its models of
    ``datasets`` flown in every scenario, each scenario's mean loss (nominal minus the
    scenario's score), its largest in bold."""
    by_algo: dict[str, Models] = {}
    for (dataset, algo, label), cell in found.items():
        if dataset in datasets and not label:
            by_algo.setdefault(algo, []).extend(m for m in cell if set(names) <= m[1].keys())
    rows = []
    for algo, models in sorted(by_algo.items()):
        if not models:
            continue
        loss = {n: float(np.mean([base - sc[n] for base, sc in models])) for n in names}
        worst = max(names, key=lambda n: loss[n])
        shown = [f"**{loss[n]:+.1f}**" if n == worst else f"{loss[n]:+.1f}" for n in names]
        nominal = float(np.mean([base for base, _ in models]))
        rows.append(f"| {algo} | {len(models)} | {nominal:.1f} | " + " | ".join(shown) + " |")
    if not rows:
        return []
    return [
        f"Each algorithm's mean loss in each scenario over its models of {' and '.join(datasets)} "
        "(nominal score minus the scenario's, normalised points; its largest in bold):",
        "",
        "| algo | models | nominal | " + " | ".join(names) + " |",
        "|---|---:|---:|" + "---:|" * len(names),
        *rows,
    ]


Models = list[tuple[float, dict[str, float]]]


def flown_cells(
    runs: list[Run], episodes: int, *, plain_only: bool = True, variant: Callable[[Run], str] | None = None
) -> dict[tuple[str, str, str], Models]:
    """Per (dataset, algorithm, settings label): each model flown in the scenarios, as its
    nominal normalised score and its score in each scenario, on ``episodes`` episodes."""
    plain = [r for r in runs if (is_plain(r) or not plain_only) and not trains_online(r.algo)]
    found: dict[tuple[str, str, str], list[tuple[float, dict[str, float]]]] = {}
    for (_, dataset, algo, label), group in group_runs(plain).items():
        for r in group:
            shifted = scenario_evaluations(r.path, r.done, episodes)
            if not shifted:
                continue
            nominal = final_evaluation(r.path, r.done, episodes)  # the same episodes as the scenarios'
            try:
                scores = {name: float(e["normalized_score"]) for name, e in shifted.items()}
                base = float(nominal["normalized_score"]) if nominal is not None else r.final_score
            except (KeyError, TypeError, ValueError):
                raise ResultsError(
                    f"{r.path / 'evaluations.json'}: an evaluation in a scenario has no numeric "
                    "normalized_score; evaluate the run again"
                ) from None
            found.setdefault((dataset, algo, variant(r) if variant else label), []).append((base, scores))
    return found


def row_costs(
    runs: list[Run], episodes: int, datasets: tuple[str, ...]
) -> tuple[int, list[tuple[str, float]]]:
    """How many models of ``datasets`` (default settings) were flown in every scenario, and each
    scenario's mean loss over them, largest first: the ranking that picks the shifted-task data."""
    from droneoffline.envs.scenarios import SCENARIOS  # noqa: PLC0415  (the physics of the shifts)

    cells = flown_cells(runs, episodes)
    models = [m for (dataset, _, _), cell in cells.items() if dataset in datasets for m in cell]
    names = [n for n in SCENARIOS if any(n in sc for _, sc in models)]
    full = [m for m in models if all(n in m[1] for n in names)]
    return len(full), costliest(full, names)


def costliest(models: list[tuple[float, dict[str, float]]], names: list[str]) -> list[tuple[str, float]]:
    """Each scenario of ``names`` with its mean loss (nominal score minus the scenario's) over the
    ``models`` flown in every one of them, largest first; empty when fewer than two are."""
    full = [(base, sc) for base, sc in models if all(n in sc for n in names)]
    if len(full) < 2 or not names:
        return []
    loss = {n: float(np.mean([base - sc[n] for base, sc in full])) for n in names}
    return sorted(loss.items(), key=lambda kv: -kv[1])


def scenario_cost_lines(models: list[tuple[float, dict[str, float]]], names: list[str]) -> list[str]:
    """Which shifts cost the models most: over the models flown in every one of ``names``, each
    scenario's mean loss (nominal score minus the scenario's), largest first, and how many
    models scored lowest in it."""
    full = [(base, sc) for base, sc in models if all(n in sc for n in names)]
    ranked = costliest(full, names)
    if not ranked:
        return []
    lowest: dict[str, int] = {}
    for _, sc in full:
        worst = min(names, key=lambda n: sc[n])
        lowest[worst] = lowest.get(worst, 0) + 1
    counts = sorted(lowest.items(), key=lambda kv: (-kv[1], names.index(kv[0])))
    return [
        f"Over the {len(full)} models flown in every scenario, each scenario's mean loss (the "
        "nominal score minus the scenario's, normalised points), largest first: "
        + ", ".join(f"{n} {loss:+.1f}" for n, loss in ranked)
        + ". The scenario of each model's lowest score: "
        + ", ".join(f"{n} {k}" for n, k in counts)
        + "."
    ]
