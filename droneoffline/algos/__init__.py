"""Algorithms on d3rlpy 2.8.1: BC, CQL, EXP-CQL (CQL on expert data) and ADV-CQL, with presets."""

import contextlib
import io

# d3rlpy imports the old gym, which prints a deprecation banner to stderr on import; it
# would be the first line of every training command's output. droneoffline uses Gymnasium.
with contextlib.redirect_stderr(io.StringIO()):
    import gym  # noqa: F401

from droneoffline.algos.adv_cql import ADVCQL, ADVCQLConfig
from droneoffline.algos.presets import ALGOS, PRESETS, Preset, UnknownAlgoError, algo_config, get_preset

__all__ = [
    "ADVCQL",
    "ALGOS",
    "PRESETS",
    "ADVCQLConfig",
    "Preset",
    "UnknownAlgoError",
    "algo_config",
    "get_preset",
]
