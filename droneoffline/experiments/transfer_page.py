"""The results page's transfer section: the paper's figure 5 and a table of the study's final scores.

Read from a ``droneoffline transfer`` folder of kept runs (``pretrain/<algo>/seed-N`` and
``finetune/<algo>/seed-N``), as ``report --transfer`` passes it.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.errors import DroneOfflineError, read_json
from droneoffline.experiments.plots import ResultsError


def _trained_to_the_end(run: Path) -> bool:
    """Whether a run's metrics reach the updates its config asks for (a kept copy has no state)."""
    with (run / "metrics.csv").open(newline="") as f:
        steps = [int(row["step"]) for row in csv.DictReader(f) if row.get("step")]
    return bool(steps) and steps[-1] >= int(read_json(run / "config.json", "the run's config")["steps"])


def transfer_runs(folder: Path, stage: str = "finetune") -> list[Path]:
    """The finished runs of one stage of a ``droneoffline transfer`` folder: ``<stage>/<algo>/seed-N``."""
    if not folder.is_dir():
        raise ResultsError(f"no transfer folder {folder}")
    found = sorted(
        p.parent for p in folder.glob(f"{stage}/*/seed-*/metrics.csv") if (p.parent / "config.json").is_file()
    )
    return [run for run in found if _trained_to_the_end(run)]


#: What a page with a table plan says while no transfer runs are committed (the paper's figure 5).
TRANSFER_TO_RUN = [
    "## Offline transfer to HoverDownfall",
    "",
    "The paper's figure 5 (CQL and ADV-CQL trained on hover-expert-v0, then on "
    "hover_downfall-expert-v0) has no committed runs yet. These make them, three seeds, and keep "
    "their small files where `make results-page` draws the figure from:",
    "",
    "```",
    "droneoffline transfer --algos cql,adv-cql --seeds 0-2 --out runs/transfer",
    "droneoffline keep runs/transfer --into benchmarks/transfer",
    "```",
    "",
]


def _datasets_of(runs: list[Path]) -> list[str]:
    return sorted({read_json(r / "config.json", "the run's config")["dataset"] for r in runs})


def transfer_section(folder: Path, finetuned: list[Path], figures: Path) -> list[str]:
    """The paper's figure 5 from the finished transfer runs under ``folder``: a section named
    by the study's target data, its figure named by the folder."""
    from droneoffline.experiments.transfer import plot_transfer  # noqa: PLC0415  (matplotlib: slow to import)

    def datasets(runs: list[Path]) -> str:
        return ", ".join(f"`{n}`" for n in _datasets_of(runs)) or "(none kept)"

    targets = _datasets_of(finetuned)
    scratch = transfer_runs(folder, "scratch")
    lines = [
        "## Transfer" + (f" to {', '.join(targets)}" if targets and targets != [DEFAULT_TARGET] else ""),
        "",
        "The paper's figure 5: agents trained on one task's data, then trained on from that model with "
        f"another's (`droneoffline transfer`; the runs under `{folder}`: trained on "
        f"{datasets(transfer_runs(folder, 'pretrain'))}, then on {datasets(finetuned)}): the policy loss "
        "and the normalised score of the fine-tuning, mean +- std over seeds; dashed, the same "
        f"algorithm trained on the new task's data from scratch {_scratch_length(finetuned, scratch)}, "
        "which says what the pre-training buys. "
        "The policy loss is the actor's, temperature x log pi - Q: its level follows the critics' "
        "scale, and a fine-tuned run starts from the pre-trained critics (and their temperature "
        "and conservative weight; the optimisers start afresh), so compare its shape across arms, "
        "not its level.",
        "",
    ]
    if not finetuned:
        return [*lines, f"No figure yet: `{folder}` holds no finished fine-tuning runs.", ""]
    other = [d.replace("/", "-") for d in targets if d != DEFAULT_TARGET]
    name = "_".join(["transfer_policy_loss", *other])  # HoverDownfall's keeps its name
    fig = plot_transfer(finetuned + scratch, figures / f"{name}.png")
    return [*lines, f"![{fig.stem}](figures/{fig.name})", "", *_transfer_table(folder, finetuned)]


def _steps(runs: list[Path]) -> set[int]:
    return {int(read_json(r / "config.json", "the run's config")["steps"]) for r in runs}


def _scratch_length(finetuned: list[Path], scratch: list[Path]) -> str:
    """How long the from-scratch arm trained, against the fine-tuning (and the pre-training)."""
    fine, base = _steps(finetuned), _steps(scratch)
    if not base or base == fine:
        return (
            "for as many updates as the fine-tuning (the pre-trained arm has had its "
            "pre-training's updates besides)"
        )
    pre_runs = [r.parent.parent.parent / "pretrain" / r.parent.name / r.name for r in finetuned]
    pre = _steps([r for r in pre_runs if (r / "config.json").is_file()])
    length = "/".join(f"{n:,}" for n in sorted(base))
    if len(pre) == 1 and len(fine) == 1 and base == {next(iter(pre)) + next(iter(fine))}:
        return f"for {length} updates, as many as the pre-trained arm's pre-training and fine-tuning together"
    return f"for {length} updates (the fine-tuning: {'/'.join(f'{n:,}' for n in sorted(fine))})"


#: The target of ``droneoffline transfer`` when none is given (HoverDownfall's expert data).
DEFAULT_TARGET = "hover_downfall-expert-v0"
#: The study the page reports: these algorithms, these seeds (``droneoffline transfer``'s defaults
#: but for the seeds).
TRANSFER_ALGOS = ("cql", "adv-cql")
TRANSFER_SEEDS = (0, 1, 2)


def final_evaluation(run: Path, scenario: str | None = None) -> dict[str, Any] | None:
    """The largest saved evaluation of a run's final model (``evaluations.json``) on its own
    task, or (``scenario``) in that named scenario; None if there is none."""
    try:
        saved = read_json(run / "evaluations.json", "the run's evaluations")
    except DroneOfflineError:
        return None
    if not isinstance(saved, list):
        return None
    mine = [e for e in saved if isinstance(e, dict) and e.get("scenario") == scenario]
    return max(mine, key=lambda e: e.get("episodes", 0), default=None)


def _scenario_of(runs: list[Path]) -> str | None:
    """The scenario the fine-tuning data were flown in (their runs' config.json), if any."""
    found = {read_json(r / "config.json", "the run's config").get("scenario") for r in runs}
    return next(iter(found)) if len(found) == 1 else None


def _transfer_table(folder: Path, finetuned: list[Path]) -> list[str]:
    """Per algorithm: the pre-trained model's score on its own data, then the fine-tuned one's
    after the first evaluation and at the end (saved final evaluations), over the kept seeds;
    and the seeds the study still needs, with the command that runs them."""

    def cell(values: list[float]) -> str:
        return f"{np.mean(values):.1f} +- {np.std(values):.1f}" if values else "-"

    def rate(evaluations: list[dict[str, Any]], key: str) -> str:
        return f"{100 * np.mean([e[key] for e in evaluations]):.0f}%" if evaluations else "-"

    from droneoffline.experiments.transfer import metric_series  # noqa: PLC0415  (loaded with the section)

    def first_score(run: Path) -> float | None:
        _, scores = metric_series(run, "normalized_score")
        return float(scores[0]) if len(scores) else None

    def score_at(run: Path, step: int) -> float | None:
        steps, scores = metric_series(run, "normalized_score")
        hit = np.flatnonzero(steps == step)
        return float(scores[hit[0]]) if len(hit) else None

    target = next(iter(_datasets_of(finetuned)), DEFAULT_TARGET)
    by_algo: dict[str, list[Path]] = {}
    for run in finetuned:
        by_algo.setdefault(read_json(run / "config.json", "the run's config")["algo"], []).append(run)
    scratch: dict[tuple[str, int], Path] = {}
    for run in transfer_runs(folder, "scratch"):
        cfg = read_json(run / "config.json", "the run's config")
        scratch[(cfg["algo"], int(cfg["seed"]))] = run
    shift = _scenario_of(finetuned)
    fine_steps = _steps(finetuned)
    longer = _steps(list(scratch.values())) - fine_steps
    # a from-scratch arm longer than the fine-tuning: also read at the fine-tuning's updates
    at = next(iter(fine_steps)) if len(fine_steps) == 1 and longer else None
    lines = [
        "Normalised scores, mean +- std over seeds: the pre-trained model on its own data"
        + (f" and flown zero-shot in the target's scenario, `{shift}`" if shift else "")
        + ", the fine-tuned one on the new task and the one trained there from scratch, each from "
        "its saved final evaluation; the first periodic evaluations show where the two on the new "
        "task start"
        + (
            f", and the from-scratch arm's periodic evaluation at {at:,} updates compares the two "
            "arms at as many updates on the new task's data (its episodes are the periodic "
            "evaluation's, fewer than the final one's)"
            if at
            else ""
        )
        + ".",
        "",
        "| algorithm | seeds | pre-trained, on its data | "
        + ("pre-trained, zero-shot | " if shift else "")
        + "fine-tuning, first evaluation | fine-tuned | success | crash | from scratch, first "
        "evaluation | "
        + (f"from scratch, at {at:,} updates | " if at else "")
        + "from scratch, at the end |",
        "|---|---|---|" + ("---|" if shift else "") + ("---|" if at else "") + "---|---|---|---|---|---|",
    ]
    missing: dict[str, list[int]] = {}
    missing_scratch: dict[str, list[int]] = {}
    for algo in [*TRANSFER_ALGOS, *sorted(set(by_algo) - set(TRANSFER_ALGOS))]:
        runs = sorted(by_algo.get(algo, []))
        seeds = [int(read_json(r / "config.json", "the run's config")["seed"]) for r in runs]
        missing_here = [s for s in TRANSFER_SEEDS if s not in seeds]
        if missing_here and algo in TRANSFER_ALGOS:
            missing[algo] = missing_here
        if not runs:
            continue
        pre_runs = [folder / "pretrain" / algo / f"seed-{s}" for s in seeds]
        pre = [final_evaluation(r) for r in pre_runs]
        zero = [e["normalized_score"] for e in (final_evaluation(r, shift) for r in pre_runs) if e]
        fine = [final_evaluation(r) for r in runs]
        first = [v for v in (first_score(r) for r in runs) if v is not None]
        got = [e for e in fine if e]
        base = [scratch[(algo, s)] for s in seeds if (algo, s) in scratch]
        if len(base) < len(seeds) and algo in TRANSFER_ALGOS:
            missing_scratch[algo] = [s for s in seeds if (algo, s) not in scratch]
        base_first = [v for v in (first_score(r) for r in base) if v is not None]
        base_end = [e["normalized_score"] for e in (final_evaluation(r) for r in base) if e]
        base_at = [v for v in (score_at(r, at) for r in base) if v is not None] if at else []
        lines.append(
            f"| {algo} | {', '.join(map(str, seeds))} "
            f"| {cell([e['normalized_score'] for e in pre if e])} | "
            + (f"{cell(zero)} | " if shift else "")
            + f"{cell(first)} "
            f"| {cell([e['normalized_score'] for e in got])} "
            f"| {rate(got, 'success_rate')} | {rate(got, 'crash_rate')} "
            f"| {cell(base_first)} | " + (f"{cell(base_at)} | " if at else "") + f"{cell(base_end)} |"
        )
    lines.append("")
    lines += _paired_lines(by_algo, scratch)
    scratch_steps = f"--scratch-steps {min(longer)} " if len(longer) == 1 else ""
    study = _study_options(folder, finetuned)
    if missing_scratch:
        lines += _to_run(
            "From scratch still to run",
            missing_scratch,
            folder,
            "--arms scratch ",
            options=study + scratch_steps,
            target=target,
        )
    if missing:
        lines += _to_run(
            "Still to run",
            missing,
            folder,
            options=study + scratch_steps,
            note=" (finished runs in the folder are reused)",
            target=target,
        )
    return lines


def _study_options(folder: Path, finetuned: list[Path]) -> str:
    """The options that make the study's committed runs again where they differ from
    ``droneoffline transfer``'s defaults (its source data, updates and evaluations): a command
    without them would be refused on the runs the folder holds."""
    from droneoffline.experiments.transfer import DEFAULTS  # noqa: PLC0415  (loaded with the section)

    first = read_json(finetuned[0] / "config.json", "the run's config")
    pre = folder / "pretrain" / first["algo"] / f"seed-{first['seed']}" / "config.json"
    source = read_json(pre, "the pre-trained run's config") if pre.is_file() else {}
    have = {
        "source": source.get("dataset", DEFAULTS["source"]),
        "pretrain-steps": source.get("steps", DEFAULTS["pretrain-steps"]),
        "steps": first["steps"],
        "eval-every": first["eval_every"],
        "eval-episodes": first["eval_episodes"],
    }
    return "".join(f"--{name} {value} " for name, value in have.items() if value != DEFAULTS[name])


def _paired_lines(by_algo: dict[str, list[Path]], scratch: dict[tuple[str, int], Path]) -> list[str]:
    """Differences paired by seed, from the saved final evaluations: each algorithm fine-tuned
    minus from scratch, and ADV-CQL minus CQL fine-tuned (where both have the seed)."""

    def finals(runs: list[Path]) -> dict[int, float]:
        got = {}
        for run in runs:
            evaluation = final_evaluation(run)
            if evaluation:
                got[int(read_json(run / "config.json", "the run's config")["seed"])] = evaluation[
                    "normalized_score"
                ]
        return got

    def row(name: str, a: dict[int, float], b: dict[int, float]) -> str | None:
        seeds = sorted(set(a) & set(b))
        if not seeds:
            return None
        diffs = [a[s] - b[s] for s in seeds]
        each = ", ".join(f"{d:+.1f}" for d in diffs)
        above = sum(d > 0 for d in diffs)
        shown = ", ".join(map(str, seeds))
        return f"| {name} | {shown} | {np.mean(diffs):+.1f} | {each} | {above}/{len(seeds)} |"

    tuned = {algo: finals(runs) for algo, runs in sorted(by_algo.items())}
    rows = []
    for algo, scores in tuned.items():
        base = finals([run for (a, _), run in sorted(scratch.items()) if a == algo])
        rows.append(row(f"{algo}: fine-tuned - from scratch", scores, base))
    if "cql" in tuned and "adv-cql" in tuned:
        rows.append(row("fine-tuned: adv-cql - cql", tuned["adv-cql"], tuned["cql"]))
    shown = [r for r in rows if r]
    if not shown:
        return []
    return [
        "Paired by seed (final evaluations): the difference on each seed, its mean, and the seeds "
        "on which the first scored higher (a tie is not).",
        "",
        "| difference | seeds | mean | each seed | higher |",
        "|---|---|---:|---|---:|",
        *shown,
        "",
    ]


def _to_run(
    title: str,
    missing: dict[str, list[int]],
    folder: Path,
    arms: str = "",
    *,
    options: str = "",
    note: str = "",
    target: str = DEFAULT_TARGET,
) -> list[str]:
    """The page's lines that name the seeds a side of the study still needs, and the commands
    (training into ``runs/<the folder's name>``)."""
    todo = ", ".join(f"{algo} seeds {', '.join(map(str, s))}" for algo, s in missing.items())
    needed = ",".join(map(str, sorted({s for v in missing.values() for s in v})))
    aim = "" if target == DEFAULT_TARGET else f"--target {target} "
    out = f"runs/{folder.name}"
    return [
        f"{title}: {todo}{note}:",
        "",
        "```",
        f"droneoffline transfer {arms}{aim}{options}--algos {','.join(missing)} --seeds {needed} --out {out}",
        f"droneoffline keep {out} --into {folder}",
        "```",
        "",
    ]
