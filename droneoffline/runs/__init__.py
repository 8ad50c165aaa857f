"""A run folder: its config (``config.json``), checkpoints with every random state, its metrics.

A run lives in ``runs/<task>/<algo>/<seed>-<time>/`` (or under ``--out``):
``config.json`` (the resolved run config), ``model.d3`` (the last checkpoint's model, loadable
with ``d3rlpy.load_learnable``), ``state.json`` (the step it was taken at), ``metrics.csv``
and ``checkpoint/`` (what an exact resume needs: the random states and running sums).

Its config is :mod:`droneoffline.runs.config`, the files it holds :mod:`droneoffline.runs.folder`;
every name of both is importable from here.
"""

from __future__ import annotations

from droneoffline.runs.config import (
    COMMON_FIELDS,
    RunConfig,
    dataset_scenario,
    default_run_dir,
    load_config,
    load_model,
    load_run,
)
from droneoffline.runs.folder import (
    DATA_FILE,
    METRICS_FIELDS,
    PACKAGES,
    MetricsLog,
    TrainingError,
    capture_random_state,
    check_same_data,
    checkpoint_dir,
    data_record,
    load_pickle,
    recorded_data,
    restore_random_state,
    run_versions,
    save_pickle,
    saved_step,
    versions,
    write_checkpoint,
    write_config,
)

__all__ = [
    "COMMON_FIELDS",
    "DATA_FILE",
    "METRICS_FIELDS",
    "PACKAGES",
    "MetricsLog",
    "RunConfig",
    "TrainingError",
    "capture_random_state",
    "check_same_data",
    "checkpoint_dir",
    "data_record",
    "dataset_scenario",
    "default_run_dir",
    "load_config",
    "load_model",
    "load_pickle",
    "load_run",
    "recorded_data",
    "restore_random_state",
    "run_versions",
    "save_pickle",
    "saved_step",
    "versions",
    "write_checkpoint",
    "write_config",
]
