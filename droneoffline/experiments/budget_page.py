"""The budget study's table: each long run's curve read by the plateau rule, written into a note.

The runs are those committed under ``benchmarks/budget`` (100,000 updates, an evaluation of 10
episodes every 5,000, one seed outside the table's); :mod:`droneoffline.experiments.budget`
is the rule. The table goes between the markers of a note (``docs/notes/budget.md``), as the
results page's cells go into the other notes, so the note's prose sits beside figures that
``make results-page`` makes again from the runs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from droneoffline.algos.registry import run_preset
from droneoffline.experiments.budget import (
    NEAR_BEST,
    StudyBudget,
    plateau_step,
    settled_at,
    study_budget,
    verdict,
)
from droneoffline.experiments.figures import plot_learning_curves
from droneoffline.experiments.plots import ResultsError, Run, find_runs, split_finished, use_saved_evaluations
from droneoffline.experiments.robustness import robustness_section
from droneoffline.files import replace_between

BEGIN = "<!-- budget table: made by `make results-page` from benchmarks/budget; do not edit -->"
END = "<!-- end of budget table -->"
#: the cpu preset's budget, where the table's runs stop (the gate task's is twice it)
CPU_STEPS = 10_000
#: the folder under the budget runs of CQL's fixed conservative weight, beside the table's setting
FIXED = "fixed-weight"


def _score_at(run: Run, step: int) -> float | None:
    hit = np.flatnonzero(run.steps == step)
    return float(run.scores[hit[0]]) if hit.size else None


def _label(run: Run) -> str:
    """The algorithm, and for the conservative weight's comparison (under fixed-weight/) so."""
    return f"{run.algo} (fixed weight)" if _fixed(run) else run.algo


def _fixed(run: Run) -> bool:
    """Whether a run is kept as ``<budget runs>/fixed-weight/<dataset>/<algo>/seed-N``."""
    return len(run.path.parts) >= 4 and run.path.parts[-4] == FIXED


def budget_lines(runs: list[Run], final_episodes: int) -> list[str]:
    """The table of the finished budget runs (a row a run) and each algorithm's budget."""
    if not runs:
        return ["No budget run has finished yet."]
    lines = [
        f"Each run: the plateau rule on its whole curve, where it plateaued (the first "
        f"evaluation from which the rule holds at every later one), its score at the cpu "
        f"preset's {CPU_STEPS:,} updates (gate: {2 * CPU_STEPS:,}), its best evaluation, "
        f"its final model's score on {final_episodes} episodes (the protocol's score), and the "
        "run's wall time (metrics.csv's last `seconds`: the updates and the periodic evaluations, "
        "on one core; the machine each run ran on is in its versions.json). Evaluations: "
        "10 episodes each.",
        "",
        "| dataset | algo | seed | updates | verdict | plateau at | settled at | at cpu budget | best (at) "
        "| final | wall time |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in sorted(runs, key=lambda r: (r.dataset, r.algo, _label(r), r.seed)):
        read = verdict(r.steps, r.scores)
        at = plateau_step(r.steps, r.scores)
        settled = settled_at(r.steps, r.scores)
        cpu = _score_at(r, 2 * CPU_STEPS if r.task == "flythrugate" else CPU_STEPS)
        best = int(np.argmax(r.scores))
        lines.append(
            f"| {r.dataset} | {_label(r)} | {r.seed} | {r.done:,} | {read.verdict} | "
            + (f"{at:,}" if at is not None else "never")
            + f" | {'rising' if settled is None else f'{settled:,}'}"
            + f" | {'' if cpu is None else f'{cpu:.1f}'} | {r.scores[best]:.1f} ({int(r.steps[best]):,})"
            + f" | {r.final_score:.1f} | {r.seconds / 60:.0f} min |"
        )
    study = study_of(runs)
    lines += [
        "",
        "Budget of each algorithm (the latest step at which one of its runs settled, rounded up "
        "to 10,000 updates; none while a run is still rising):",
        "",
        "| algo | runs | budget |",
        "|---|---:|---:|",
    ]
    for algo, b in study.per_algo.items():
        lines.append(f"| {algo} | {study.runs[algo]} | {'none yet' if b is None else f'{b:,}'} |")
    missing = [a for a in STUDY_ALGOS if a not in study.per_algo]
    long = run_preset("long")
    lines += [
        "",
        f"The study's budget so far: **{'none yet' if study.budget is None else f'{study.budget:,}'}** "
        f"updates, from {', '.join(study.per_algo)}"
        + (f"; {', '.join(missing)} still to run" if missing else "")
        + f". The long preset trains {long.steps:,} updates ({long.gate_steps:,} on the gate task), "
        f"evaluating {long.eval_episodes} episodes every {long.eval_every:,}.",
        "",
        *sensitivity_lines(runs),
    ]
    return lines


#: the closeness tolerances (normalised points) the verdicts are read again with, beside the rule's
OTHER_NEAR_BEST = (2.0, 4.0)


def sensitivity_lines(runs: list[Run]) -> list[str]:
    """How much the verdicts lean on the rule's closeness tolerance, and which runs settled at
    their last evaluation (where the study cannot say they would not settle later)."""
    own = [r for r in runs if not _fixed(r)]
    if not own:
        return []
    read = [verdict(r.steps, r.scores) for r in own]  # under the rule's own tolerance
    gaps = [v.last_three - v.best_three for v in read]
    parts = []
    for near in OTHER_NEAR_BEST:
        flipped = [
            f"{r.dataset} {r.algo}"
            for r, v in zip(own, read, strict=True)
            if verdict(r.steps, r.scores, near).verdict != v.verdict
        ]
        b = study_budget([(r.algo, r.steps, r.scores) for r in own], near).budget
        parts.append(
            f"at {near:g} points {len(flipped)} of the {len(own)} verdicts read otherwise"
            + (f" ({', '.join(flipped)})" if flipped else "")
            + f" and the study's budget is {'none yet' if b is None else f'{b:,}'}"
        )
    last = [f"{r.dataset} {r.algo}" for r in own if settled_at(r.steps, r.scores) == int(r.steps[-1])]
    return [
        "How much the reading leans on the rule's choices, shown, not applied: the last three "
        "evaluations' mean minus the best three's is "
        f"{min(gaps):+.1f} to {max(gaps):+.1f} points over the runs, against the rule's "
        f"{NEAR_BEST:g}; with another tolerance, "
        + "; ".join(parts)
        + ". "
        + (
            f"{len(last)} run{'s' if len(last) != 1 else ''} settled at "
            f"{'their' if len(last) != 1 else 'its'} last evaluation ({', '.join(last)}): the study "
            f"cannot say {'they' if len(last) != 1 else 'it'} would not settle later, so a budget set by "
            "such a run is where the runs stop, not where the learner stops climbing."
            if last
            else "No run settled at its last evaluation."
        )
    ]


#: The learners the study reads, in the order of the note.
STUDY_ALGOS = ("bc", "bc-10", "td3+bc", "iql", "cql", "adv-cql")


def study_of(runs: list[Run]) -> StudyBudget:
    """The study's budget from the runs of its own setting (those under fixed-weight/ are the
    conservative weight's comparison, not the table's learners)."""
    return study_budget([(r.algo, r.steps, r.scores) for r in runs if not _fixed(r)])


def shown_lines(figures: list[str]) -> list[str]:
    return [line for figure in figures for line in (figure, "")]


def write_budget_note(note: Path, runs_dir: Path, figures: Path, final_episodes: int = 20) -> bool:
    """Make the table between the note's markers again from the runs under ``runs_dir``, and
    the budget runs' learning curves into ``figures``; whether the note changed. A note without
    the markers is left alone."""
    if not note.is_file() or BEGIN not in note.read_text():
        return False
    if END not in note.read_text():
        raise ResultsError(f"{note}: its budget table has no {END}")
    if not runs_dir.is_dir():
        raise ResultsError(f"no folder {runs_dir} (the budget runs, e.g. benchmarks/budget)")
    runs, _ = split_finished(find_runs(runs_dir))
    use_saved_evaluations(runs, final_episodes)
    drawn = plot_learning_curves(runs, figures) if runs else []
    shown = [f"![{p.stem}]({p.parent.name}/{p.name})" for p in drawn]
    shifted = robustness_section(runs, final_episodes, heading="### Robustness", plain_only=False, docs="../")
    body = "\n".join([*budget_lines(runs, final_episodes), "", *shown_lines(shown), *shifted]).rstrip()
    return replace_between(note, BEGIN, END, body)
