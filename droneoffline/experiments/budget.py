"""How long each learner needs: the plateau rule, applied by code to a run's evaluation curve.

The rule, fixed before any run of the budget study was read (issue "the reference table at
convergence"), on the evaluations of one run (every 5,000 updates, 10 episodes each):

1. **Flat.** The Theil-Sen slope of the last third of the evaluations (at least
   :data:`MIN_POINTS` of them), ``scipy.stats.theilslopes`` at 95%, has an interval that
   holds 0.
2. **Near its best.** The mean of the last three evaluations is within :data:`NEAR_BEST`
   normalised points of the mean of the best three (anywhere on the curve).

A curve meeting both has **plateaued**. One whose slope interval lies above 0 is **rising**
(resume it: the study takes such runs on to 200,000 updates). One that is flat or falling
but far below its best has **peaked and fallen**: the table then reports the final score
all the same (the protocol scores the final model, never the best evaluation), and the note
says where it peaked. Otherwise (interval below 0, near its best) it is **falling**.

Where a run plateaus: the first evaluation at which the rule, applied to the curve up to
there, says plateaued, and says so at every later evaluation too. The budget of a preset is
the latest such step among the learners, rounded up to :data:`ROUND_TO`.

Added when the first runs that peaked and fell were read (the rule above said nothing of
them): a run that peaked and fell, or is falling near its best, has **settled** at its best
evaluation (training on does not raise it), a run that plateaued at its plateau; a rising
run has not settled. The long preset's budget is the latest settling step among all the
study's runs, rounded up (:func:`study_budget`), and none while a run is still rising.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: fewest evaluations the slope is taken over
MIN_POINTS = 4
#: how far (normalised points) the last three may lie below the best three
NEAR_BEST = 3.0
#: the slope's confidence
CONFIDENCE = 0.95
#: budgets are rounded up to a multiple of this many updates
ROUND_TO = 10_000

PLATEAU, RISING, PEAKED, FALLING, TOO_SHORT = "plateaued", "rising", "peaked and fell", "falling", "too short"


@dataclass(frozen=True)
class Verdict:
    """The rule's reading of one curve (up to its last evaluation)."""

    verdict: str
    slope: float  # normalised points per 10,000 updates
    slope_low: float
    slope_high: float
    last_three: float
    best_three: float
    best_step: int
    points: int

    @property
    def plateaued(self) -> bool:
        return self.verdict == PLATEAU


def verdict(steps: np.ndarray, scores: np.ndarray, near_best: float = NEAR_BEST) -> Verdict:
    """The plateau rule on evaluations ``scores`` at updates ``steps`` (ascending); ``near_best``
    other than :data:`NEAR_BEST` only to show how much a verdict leans on it."""
    steps = np.asarray(steps, dtype=float)
    scores = np.asarray(scores, dtype=float)
    n = len(scores)
    tail = max(MIN_POINTS, math.ceil(n / 3))
    best = np.sort(scores)[-3:] if n else np.array([np.nan])
    best_step = int(steps[int(np.argmax(scores))]) if n else 0
    last_three = float(np.mean(scores[-3:])) if n else math.nan
    best_three = float(np.mean(best))
    if n < tail or n < 3:
        return Verdict(TOO_SHORT, math.nan, math.nan, math.nan, last_three, best_three, best_step, n)
    x, y = steps[-tail:] / 10_000, scores[-tail:]
    slope, _, low, high = stats.theilslopes(y, x, alpha=CONFIDENCE)
    near = last_three >= best_three - near_best
    if low > 0:
        kind = RISING
    elif not near:
        kind = PEAKED
    elif low <= 0 <= high:
        kind = PLATEAU
    else:
        kind = FALLING
    return Verdict(kind, float(slope), float(low), float(high), last_three, best_three, best_step, n)


def plateau_step(steps: np.ndarray, scores: np.ndarray, near_best: float = NEAR_BEST) -> int | None:
    """The first evaluation from which the rule says plateaued at every later one, or None."""
    steps = np.asarray(steps)
    first: int | None = None
    for i in range(1, len(steps) + 1):
        if verdict(steps[:i], np.asarray(scores)[:i], near_best).plateaued:
            if first is None:
                first = int(steps[i - 1])
        else:
            first = None
    return first


def settled_at(steps: np.ndarray, scores: np.ndarray, near_best: float = NEAR_BEST) -> int | None:
    """Where a run settled: its plateau; the step of its best evaluation where it peaked and
    fell or is falling near its best; None while it rises (or is too short to say)."""
    at = plateau_step(steps, scores, near_best)
    if at is not None:
        return at
    read = verdict(steps, scores, near_best)
    return read.best_step if read.verdict in (PEAKED, FALLING) else None


@dataclass(frozen=True)
class StudyBudget:
    """The study's reading: each algorithm's budget (None while one of its runs rises) and the
    preset's, the latest of them (None while any is missing)."""

    per_algo: dict[str, int | None]
    runs: dict[str, int]

    @property
    def budget(self) -> int | None:
        return budget(list(self.per_algo.values()))


def study_budget(
    curves: list[tuple[str, np.ndarray, np.ndarray]], near_best: float = NEAR_BEST
) -> StudyBudget:
    """:func:`settled_at` of every ``(algo, steps, scores)`` curve, gathered per algorithm."""
    settled: dict[str, list[int | None]] = {}
    for algo, steps, scores in curves:
        settled.setdefault(algo, []).append(settled_at(steps, scores, near_best))
    return StudyBudget(
        per_algo={algo: budget(found) for algo, found in sorted(settled.items())},
        runs={algo: len(found) for algo, found in sorted(settled.items())},
    )


def budget(plateaus: list[int | None]) -> int | None:
    """The latest plateau among learners, rounded up to :data:`ROUND_TO`; None if one never plateaus."""
    if not plateaus or any(p is None for p in plateaus):
        return None
    latest = max(p for p in plateaus if p is not None)
    return int(math.ceil(latest / ROUND_TO) * ROUND_TO)
