"""ADV-CQL's registry entry: its settings, presets and what a run adds to its config.

The algorithm itself (a d3rlpy ``CQL`` with advice and aggregation) is
:mod:`droneoffline.algos.torch.adv_cql`; this declaration imports no torch.
"""

from __future__ import annotations

from typing import Any

from droneoffline.algos.aggregation import (
    AGGREGATION_SETTINGS,
    DEFAULT_TEACHER,
    aggregation_of,
    aggregation_preset,
)
from droneoffline.algos.cql import ACTOR_CRITIC, CQL_SETTINGS, cql_preset
from droneoffline.algos.networks import HIDDEN_UNITS
from droneoffline.algos.registry import PRESETS, Algorithm, Setting, register
from droneoffline.teachers import make_teacher

#: The readings of the paper's eq. 7 (droneoffline.algos.torch.adv_cql_impl says which is which).
ADVICE_VARIANTS = ("state", "marginal")


def parse_advice_weight(value: Any) -> float | str:
    """A number, or ``temperature`` (the weight follows the actor's learned temperature)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    text = str(value).strip()
    if text == "temperature":
        return text
    try:
        return float(text)
    except ValueError:
        raise ValueError("give a number or temperature") from None


def advice_weight_fields(value: Any) -> dict[str, Any]:
    """The config fields of an advice weight: the number, or the temperature's flag."""
    if value == "temperature":
        return {"advice_weight": 1.0, "advice_temperature": True}
    return {"advice_weight": float(value), "advice_temperature": False}


ADVICE = Setting(
    "advice",
    str,
    "ADV-CQL: the reading of eq. 7: state, q(a_s|a_t,s) - log pi (zero information), or "
    "marginal, q(a_s|a_t) - log p(a_s) (eq. 7 as written).",
    field="advice",
    choices=ADVICE_VARIANTS,
    absent="state",
)
ADVICE_WEIGHT = Setting(
    "advice_weight",
    str,
    "ADV-CQL: weight of the intrinsic reward, a number or temperature (the actor's learned "
    "entropy temperature, appendix B.2).",
    field="advice_weight",
    parse=parse_advice_weight,
    fields=advice_weight_fields,
)
#: What the advice is measured from (droneoffline.algos.torch.adv_cql_impl.ADVICE_BASELINES).
ADVICE_BASELINES = ("none", "batch-mean")
ADVICE_BASELINE = Setting(
    "advice_baseline",
    str,
    "ADV-CQL: none, or batch-mean: the intrinsic reward minus its batch mean, so that it carries "
    "no per-step constant (a bonus or cost of staying airborne), only how the states differ.",
    field="advice_baseline",
    choices=ADVICE_BASELINES,
    absent="none",
)
#: The marginal reading's models of p(a_s) (droneoffline.algos.torch.adv_cql_impl.ADVICE_DENSITIES).
ADVICE_DENSITIES = ("gaussian", "mixture")
ADVICE_DENSITY = Setting(
    "advice_density",
    str,
    "ADV-CQL, marginal reading: the model of the student's marginal density p(a_s): gaussian "
    "(the batch's) or mixture (the mean of the squashed policies at the batch's other states).",
    field="advice_density",
    choices=ADVICE_DENSITIES,
    absent="gaussian",
)
CONSERVATIVE_TEACHER = Setting(
    "conservative_teacher",
    float,
    "ADV-CQL: the teacher's share of the conservative term's data actions (0: the data's "
    "alone, as CQL; 1: the teacher's samples at the batch's states, eq. 6 with the teacher "
    "as pi_b).",
    field="conservative_teacher",
    min=0.0,
    max=1.0,
    absent=0.0,
)


def _preset(name: str) -> dict[str, Any]:
    """CQL's preset, the advice the ablation picked (the marginal reading at the learned
    temperature, the data's actions in the conservative term: ``docs/notes/advice-ablation.md``),
    the posterior's layers (the preset's), and the aggregation: the paper's 10 episodes every
    10,000 updates (paper, and long, whose runs are of the paper's length); cpu 5 every 2,000
    (its runs are 10,000 updates)."""
    return dict(
        cql_preset(name),
        advice="marginal",
        advice_weight="temperature",
        advice_baseline="none",
        advice_density="gaussian",
        conservative_teacher=0.0,
        posterior_hidden_units=list(HIDDEN_UNITS[name]),
        **aggregation_preset(name, 2000 if name == "cpu" else 10_000),
    )


def _configure(run: Any) -> dict[str, Any]:
    """What an ADV-CQL run adds to its config: its seed (the advice's and the episodes'), its
    task, and the noise of its aggregation."""
    return dict(aggregation_of(run), advice_seed=run.seed)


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
        presets={p: _preset(p) for p in PRESETS},
        encoders=ACTOR_CRITIC,
        settings=(
            *CQL_SETTINGS,
            ADVICE,
            ADVICE_WEIGHT,
            ADVICE_BASELINE,
            ADVICE_DENSITY,
            CONSERVATIVE_TEACHER,
            *AGGREGATION_SETTINGS,
        ),
        configure=_configure,
        prepare=_prepare,
    )
)
