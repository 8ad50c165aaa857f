"""ADV-CQL's registry entry: its settings, presets and what a run adds to its config.

The algorithm itself (a d3rlpy ``CQL`` with advice and aggregation) is
:mod:`droneoffline.algos.torch.adv_cql`; this declaration imports no torch.
"""

from __future__ import annotations

from typing import Any

from droneoffline.algos.cql import ACTOR_CRITIC, CQL_SETTINGS, cql_preset
from droneoffline.algos.networks import HIDDEN_UNITS
from droneoffline.algos.registry import Algorithm, Setting, register
from droneoffline.data import resolve
from droneoffline.data.storage import metadata, recorded_noise
from droneoffline.teachers import make_teacher

#: ADV-CQL's live teacher when none is given: the privileged PID expert, on every dataset,
#: whatever policy made the data (a random, noisy or learning one).
DEFAULT_TEACHER = "pid:std=0.1"


TEACHER = Setting(
    "teacher",
    str,
    f"ADV-CQL's live teacher (default: {DEFAULT_TEACHER}, the PID expert, whatever made the data).",
    field="teacher",
    default="",
)
ADVICE_WEIGHT = Setting(
    "advice_weight", float, "ADV-CQL: weight of the intrinsic reward.", field="advice_weight"
)
AGGREGATE_EVERY = Setting(
    "aggregate_every", int, "ADV-CQL: updates between aggregations (0: none).", field="aggregate_every", min=0
)
AGGREGATE_EPISODES = Setting(
    "aggregate_episodes", int, "ADV-CQL: teacher episodes per aggregation.", field="aggregate_episodes", min=0
)
#: Where the aggregated episodes come from: the teacher's own sampling (the paper's), or the
#: teacher with the dataset's recorded action noise (as ``datasets aggregate`` does).
AGGREGATE_FROM = Setting(
    "aggregate_from",
    str,
    "ADV-CQL's aggregated episodes: teacher (its own sampling) or dataset (with the dataset's noise).",
    default="teacher",
    choices=("teacher", "dataset"),
)


def _preset(name: str) -> dict[str, Any]:
    """CQL's preset, the posterior's layers (the preset's), and the aggregation: the paper's 10
    episodes every 10,000 updates; cpu 5 every 2,000 (its runs are 10,000 updates)."""
    paper = name == "paper"
    return dict(
        cql_preset(name),
        advice_weight=0.1,
        posterior_hidden_units=list(HIDDEN_UNITS[name]),
        aggregate_every=10_000 if paper else 2000,
        aggregate_episodes=10 if paper else 5,
    )


def _configure(run: Any) -> dict[str, Any]:
    """What an ADV-CQL run adds to its config: its seed, task, and the noise of its aggregation."""
    noise: float | None = None
    mode = "clip"
    if run.settings.get("aggregate_from") == "dataset":
        noise, mode = recorded_noise(metadata(resolve(run.dataset)))
    return dict(advice_seed=run.seed, task=run.task, aggregate_noise=noise, aggregate_noise_mode=mode)


def _prepare(settings: dict[str, Any], dataset: str) -> dict[str, Any]:
    """ADV-CQL's teacher: the one given, else the PID expert; it must load."""
    teacher = settings.get("teacher") or DEFAULT_TEACHER
    make_teacher(teacher)
    return {**settings, "teacher": teacher}


ADV_CQL = register(
    Algorithm(
        name="adv-cql",
        summary="CQL with advice from a live teacher, and its aggregated episodes (the paper's method)",
        config="droneoffline.algos.torch.adv_cql:ADVCQLConfig",
        presets={p: _preset(p) for p in ("cpu", "paper")},
        encoders=ACTOR_CRITIC,
        settings=(*CQL_SETTINGS, TEACHER, ADVICE_WEIGHT, AGGREGATE_EVERY, AGGREGATE_EPISODES, AGGREGATE_FROM),
        configure=_configure,
        prepare=_prepare,
    )
)
