"""The aggregation's settings: teacher episodes added to the data while training (Algorithm 1).

ADV-CQL aggregates by default; BC and CQL take the same settings, off by default, so that
BC with aggregation (the paper's BC) and CQL with aggregation (ADV-CQL at advice weight 0)
can be rows of their own. The algorithms are in :mod:`droneoffline.algos.torch.aggregation`;
this declaration imports no torch.
"""

from __future__ import annotations

from typing import Any

from droneoffline.algos.registry import Setting
from droneoffline.data import resolve
from droneoffline.data.storage import metadata, recorded_noise
from droneoffline.teachers import make_teacher

#: The live teacher when none is given: the privileged PID expert, on every dataset,
#: whatever policy made the data (a random, noisy or learning one).
DEFAULT_TEACHER = "pid:std=0.1"

TEACHER = Setting(
    "teacher",
    str,
    f"The teacher: ADV-CQL's advice and every algorithm's aggregated episodes (default: {DEFAULT_TEACHER}, "
    "the PID expert, whatever made the data).",
    field="teacher",
    default="",
)
AGGREGATE_EVERY = Setting(
    "aggregate_every",
    int,
    "Updates between aggregations of teacher episodes (0: none).",
    field="aggregate_every",
    min=0,
)
AGGREGATE_EPISODES = Setting(
    "aggregate_episodes", int, "Teacher episodes per aggregation.", field="aggregate_episodes", min=0
)
#: Where the aggregated episodes come from: the teacher's own sampling (the paper's), or the
#: teacher with the dataset's recorded action noise (as ``datasets aggregate`` does).
AGGREGATE_FROM = Setting(
    "aggregate_from",
    str,
    "The aggregated episodes: teacher (its own sampling) or dataset (with the dataset's noise).",
    default="teacher",
    choices=("teacher", "dataset"),
)
AGGREGATION_SETTINGS = (TEACHER, AGGREGATE_EVERY, AGGREGATE_EPISODES, AGGREGATE_FROM)


def aggregation_preset(name: str, every: int) -> dict[str, Any]:
    """Every ``every`` updates (0: never) the preset's episodes: the paper's 10 (paper, long), cpu 5."""
    return {"aggregate_every": every, "aggregate_episodes": 5 if name == "cpu" else 10}


def aggregation_of(run: Any) -> dict[str, Any]:
    """What a run adds to an aggregating config: its task and the noise of its episodes."""
    noise: float | None = None
    mode = "clip"
    if run.settings.get("aggregate_from") == "dataset":
        noise, mode = recorded_noise(metadata(resolve(run.dataset)))
    return dict(
        task=run.task,
        aggregate_noise=noise,
        aggregate_noise_mode=mode,
        aggregate_scenario=getattr(run, "scenario", None) or "",
    )


def configure_aggregation(run: Any) -> dict[str, Any]:
    """BC's and CQL's: the aggregated episodes are seeded by the run's seed."""
    return dict(aggregation_of(run), aggregate_seed=run.seed)


def teacher_when_aggregating(settings: dict[str, Any], dataset: str) -> dict[str, Any]:
    """BC's and CQL's teacher: none while they do not aggregate (so their configs stay those of
    plain runs), else the one given or the PID expert. A teacher given must load either way:
    a misspelt spec is refused, not dropped unseen."""
    if settings.get("teacher"):
        make_teacher(settings["teacher"])
    if not settings.get("aggregate_every") or not settings.get("aggregate_episodes"):
        # not aggregating: the aggregation's other settings change nothing, so they take their
        # defaults and the run's config is a plain run's (sweeps pass --teacher to every algorithm)
        off = {"aggregate_every": 0, "teacher": TEACHER.default, "aggregate_from": AGGREGATE_FROM.default}
        return {**settings, **{k: v for k, v in off.items() if k in settings}}
    return {**settings, "teacher": settings.get("teacher") or DEFAULT_TEACHER}
