"""The advice ablation's table: ADV-CQL's readings of the paper beside CQL with aggregation.

Each variant's runs are committed in a folder of their own (the state reading's and CQL with
aggregation's are the reference table's, reused); the table goes between the markers of a
note (``docs/notes/advice-ablation.md``), made again by ``make results-page``. The criterion
that picks the default was written before the runs were read: among the new readings (the
candidates of :data:`VARIANTS`), the one with the best mean normalised score over the three
datasets, a difference under :data:`TIE` points counting as a tie, which the simpler variant
wins (:data:`VARIANTS` is in order of simplicity). The state reading is the reference it is
measured against, not a candidate: its advice can carry nothing of the teacher, which is what
the new readings replace.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from droneoffline.algos.registry import FINAL_EPISODES
from droneoffline.evaluate import final_evaluation
from droneoffline.experiments.plots import ResultsError, find_runs, split_finished, use_saved_evaluations
from droneoffline.experiments.robustness import robustness_section
from droneoffline.experiments.stats import paired_spread
from droneoffline.files import replace_between

BEGIN = "<!-- advice ablation: made by `make results-page` from benchmarks/cpu; do not edit -->"
END = "<!-- end of advice ablation -->"
DATASETS = ("hover-medium-replay-v0", "flythrugate-medium-replay-v0", "hover-noisy-expert-v1")


def _folders(dataset: str) -> list[str]:
    """Where a dataset's runs are kept: under its id, or an id it had before a rename (the
    ablation's hover-noisy-expert-v1 runs were swept as hover-medium-v1)."""
    from droneoffline.data.ids import parse_dataset_id  # noqa: PLC0415  (the recipes, only here)
    from droneoffline.data.suite.recipes import predecessors  # noqa: PLC0415  (the same)

    return [dataset, *(old.alias for old in predecessors(parse_dataset_id(dataset)))]


#: the folder of ``benchmarks/cpu`` whose subfolders hold one variant's runs each
ABLATION = "ablation"


def variant_name(run: Path, cpu: Path) -> str | None:
    """The variant of a run kept as ``cpu/ablation/NAME/...``: NAME; None for any other run."""
    parts = run.relative_to(cpu).parts
    return parts[1] if len(parts) > 1 and parts[0] == ABLATION else None


SEEDS = (0, 1, 2)
EPISODES = 20
#: differences in the mean over the datasets below this many points are ties
TIE = 1.0


@dataclass(frozen=True)
class Variant:
    name: str
    folder: str  # under benchmarks/cpu
    algo: str
    candidate: bool  # can become ADV-CQL's default


#: simplest first: a tie goes to the earlier
VARIANTS = (
    # the reference: the reading whose advice is a bound on a mutual information that is zero
    Variant("state, 0.1 (the first implementation)", "ablation/state-0.1", "adv-cql", False),
    Variant("marginal, 0.1", "ablation/marginal-0.1", "adv-cql", True),
    Variant(
        "teacher in the conservative term (advice weight 0)", "ablation/conservative-teacher", "adv-cql", True
    ),
    Variant("marginal, temperature", "ablation/marginal-temperature", "adv-cql", True),
    Variant("both (marginal and the teacher in the conservative term)", "ablation/both", "adv-cql", True),
    Variant("CQL with aggregation (no advice)", "aggregation", "cql", False),
    # written after the criterion: a diagnostic of how much of the marginal advice's effect is its
    # per-step constant, not a candidate
    Variant(
        "marginal, 0.1, centred on the batch mean (diagnostic)",
        "ablation/marginal-0.1-centred",
        "adv-cql",
        False,
    ),
    # also after the criterion: the marginal reading with the mixture density in place of the
    # batch's Gaussian (how much the Gaussian's negentropy moves the results)
    Variant(
        "marginal, 0.1, mixture density (diagnostic)",
        "ablation/marginal-0.1-mixture",
        "adv-cql",
        False,
    ),
)


def _final_r_int(run: Path) -> float | None:
    try:
        with (run / "metrics.csv").open() as f:
            values = [r.get("r_int") for r in csv.DictReader(f)]
        found = [float(v) for v in values if v not in (None, "")]
    except (OSError, ValueError):
        return None
    return found[-1] if found else None


def cells(cpu: Path) -> dict[tuple[str, str], list[tuple[int, float, float | None]]]:
    """(variant, dataset) -> (seed, final score, last batch-mean r_int) of each finished run."""
    found: dict[tuple[str, str], list[tuple[int, float, float | None]]] = {}
    for v in VARIANTS:
        for dataset in DATASETS:
            for seed in SEEDS:
                run = _kept(cpu, v, dataset, seed)
                if run is None:
                    continue
                cfg = run / "config.json"
                steps = int(json.loads(cfg.read_text())["steps"])
                final = final_evaluation(run, steps, EPISODES)
                if final is not None:
                    found.setdefault((v.name, dataset), []).append(
                        (seed, float(final["normalized_score"]), _final_r_int(run))
                    )
    return found


#: The reference the candidates replace (the first implementation's reading).
STATE = VARIANTS[0].name


def pick(means: dict[str, float], *, with_state: bool = False) -> str | None:
    """The criterion: the best mean among the candidates, ties (under :data:`TIE`) to the simpler;
    ``with_state``: with the state reading counted as the simplest candidate too (the reading of
    the criterion the note's first list of variants gave, reported beside the criterion's pick)."""
    order = [
        v.name for v in VARIANTS if (v.candidate or (with_state and v.name == STATE)) and v.name in means
    ]
    if not order:
        return None
    best = max(means[n] for n in order)
    return next(n for n in order if means[n] > best - TIE)


#: the config fields of the first implementation, which runs made before the settings existed had
FIRST = {
    "advice": "state",
    "advice_weight": 0.1,
    "advice_temperature": False,
    "advice_baseline": "none",
    "advice_density": "gaussian",
    "conservative_teacher": 0.0,
}


def variant_means(cpu: Path) -> dict[str, float]:
    """Each variant complete on every dataset and seed: its mean over the datasets."""
    found = cells(cpu)
    means = {}
    for v in VARIANTS:
        per = [found.get((v.name, d), []) for d in DATASETS]
        if all(len(got) == len(SEEDS) for got in per):
            means[v.name] = float(np.mean([np.mean([s for _, s, _ in got]) for got in per]))
    return means


def _kept(cpu: Path, v: Variant, dataset: str, seed: int) -> Path | None:
    """The run of a variant, dataset and seed: the first of the dataset's folders that holds one."""
    kept = [cpu / v.folder / f / v.algo / f"seed-{seed}" for f in _folders(dataset)]
    return next((r for r in kept if (r / "config.json").is_file()), None)


def _advice_fields(config: dict) -> dict[str, object]:
    """A run's advice settings as ADV-CQL's config fields (a weight ``temperature`` is the flag)."""
    from droneoffline.algos.adv_cql import advice_weight_fields  # noqa: PLC0415  (the algorithm, only here)

    return {
        "advice": config.get("advice", FIRST["advice"]),
        **advice_weight_fields(config.get("advice_weight", FIRST["advice_weight"])),
        "advice_baseline": config.get("advice_baseline", FIRST["advice_baseline"]),
        "advice_density": config.get("advice_density", FIRST["advice_density"]),
        "conservative_teacher": float(config.get("conservative_teacher", FIRST["conservative_teacher"])),
    }


def chosen_settings(cpu: Path) -> dict[str, object] | None:
    """The config fields of the variant the criterion picks, read from the runs it scored (None
    until every variant is complete): what ADV-CQL's preset defaults must be."""
    means = variant_means(cpu)
    if any(v.candidate and v.name not in means for v in VARIANTS):
        return None
    chosen = next(v for v in VARIANTS if v.name == pick(means))
    runs = [_kept(cpu, chosen, d, seed) for d in DATASETS for seed in SEEDS]
    settings = [_advice_fields(json.loads((r / "config.json").read_text())) for r in runs if r is not None]
    if any(s != settings[0] for s in settings):
        raise ResultsError(f"the runs of {chosen.name!r} differ in their advice settings: {settings}")
    return settings[0]


def ablation_lines(cpu: Path) -> list[str]:
    found = cells(cpu)
    lines = [
        f"Final normalised score of each variant (cpu preset, each final model flown {EPISODES} "
        "episodes), mean +- std over the seeds finished (population std; their number in brackets "
        f"where fewer than {len(SEEDS)}); r_int: the batch mean of the advice reward at the last "
        "update, averaged over the seeds (ADV-CQL variants; with the teacher in the conservative "
        "term alone it is computed but weighted 0, so it does not reach the critic).",
        "",
        "| variant | " + " | ".join(DATASETS) + " | mean over the datasets | r_int |",
        "|---|" + "---:|" * (len(DATASETS) + 2),
    ]
    means = variant_means(cpu)
    for v in VARIANTS:
        row, r_ints = [], []
        for dataset in DATASETS:
            got = found.get((v.name, dataset), [])
            scores = np.array([s for _, s, _ in got])
            r_ints += [r for _, _, r in got if r is not None]
            if not got:
                row.append("")
                continue
            shown = f"{scores.mean():.1f} +- {scores.std():.1f}"
            row.append(shown + (f" ({len(got)})" if len(got) < len(SEEDS) else ""))
        mean = f"{means[v.name]:.1f}" if v.name in means else "(incomplete)"
        r_int = f"{np.mean(r_ints):+.2f}" if r_ints and v.algo == "adv-cql" else ""
        lines.append(f"| {v.name} | " + " | ".join(row) + f" | {mean} | {r_int} |")
    chosen = pick(means)
    done = [v.name for v in VARIANTS if v.candidate and v.name in means]
    waiting = [v.name for v in VARIANTS if v.candidate and v.name not in means]
    lines.append("")
    if waiting:
        lines.append(
            f"Not every variant has all {len(SEEDS)} seeds on all three datasets yet (waiting: "
            + "; ".join(waiting)
            + "): the criterion picks no default until they do."
            + (f" Of those complete, the criterion would pick: {chosen}" if chosen and len(done) > 1 else "")
            + (
                f" (counting the state reading as a candidate, as the note's first list did: "
                f"{pick(means, with_state=True)})."
                if chosen and len(done) > 1 and STATE in means
                else "."
                if chosen and len(done) > 1
                else ""
            )
        )
    else:
        lines.append(f"The criterion picks: **{chosen}**.")
        if STATE in means:
            inclusive = pick(means, with_state=True)
            lines += [
                "",
                "Counted as a candidate too, as this note's first list of the variants had it (see the "
                f"correction above), the state reading ({means[STATE]:.1f}) would "
                + ("be picked." if inclusive == STATE else f"not be picked: the pick would be {inclusive}."),
            ]
    return lines


BASELINE = "CQL with aggregation (no advice)"


def paired_lines(cpu: Path) -> list[str]:
    """Each ADV-CQL variant minus CQL with aggregation on the same seeds: what the advice adds
    to the aggregated episodes, which both have."""
    found = cells(cpu)
    lines = [
        "### The advice's own effect",
        "",
        "Each variant's final score minus CQL with aggregation's on the same seed (the aggregated "
        "teacher episodes are in both, so the difference is what the advice and the teacher in the "
        "conservative term add): the mean difference, the seeds' range (below 5 seeds no interval "
        "is more than that), and the seeds on which the variant scored higher.",
        "",
        "| variant | " + " | ".join(DATASETS) + " | mean over the datasets |",
        "|---|" + "---:|" * (len(DATASETS) + 1),
    ]
    for v in VARIANTS:
        if v.name == BASELINE:
            continue
        row, means = [], []
        for dataset in DATASETS:
            mine = {seed: score for seed, score, _ in found.get((v.name, dataset), [])}
            base = {seed: score for seed, score, _ in found.get((BASELINE, dataset), [])}
            seeds = sorted(set(mine) & set(base))
            if not seeds:
                row.append("")
                continue
            d = paired_spread(np.array([mine[s] - base[s] for s in seeds]))
            row.append(f"{d.mean:+.1f} {d.interval_text()} {d.wins}/{d.n}")
            if d.n == len(SEEDS):
                means.append(d.mean)
        mean = f"{np.mean(means):+.1f}" if len(means) == len(DATASETS) else "(incomplete)"
        lines.append(f"| {v.name} | " + " | ".join(row) + f" | {mean} |")
    return lines


def write_ablation_note(note: Path, cpu: Path) -> bool:
    """Make the table between the note's markers again; whether the note changed."""
    if not note.is_file() or BEGIN not in note.read_text():
        return False
    if END not in note.read_text():
        raise ResultsError(f"{note}: its ablation table has no {END}")
    body = "\n".join([*ablation_lines(cpu), "", *paired_lines(cpu), "", *robustness_lines(cpu)]).rstrip()
    return replace_between(note, BEGIN, END, body)


def robustness_lines(cpu: Path) -> list[str]:
    """The ablation runs' final models flown in every scenario, each variant a row."""
    folder = cpu / ABLATION
    runs = split_finished(find_runs(folder))[0] if folder.is_dir() else []
    if not runs:
        return []
    use_saved_evaluations(runs, FINAL_EPISODES)
    return robustness_section(
        runs,
        FINAL_EPISODES,
        heading="### Robustness",
        plain_only=False,
        docs="../",
        variant=lambda r: variant_name(r.path, cpu) or "",
    )
