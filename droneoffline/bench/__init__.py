"""Benchmarks behind ``droneoffline bench``: each returns the figures it timed, as a dict (or a
list of them)."""

from droneoffline.bench.profile import PROFILE_PATHS, bench_profile
from droneoffline.bench.stages import bench_collect, bench_env, bench_sweep
from droneoffline.bench.updates import (
    FUSED_ALGOS,
    TRAIN_ALGOS,
    bench_buffer_arrays,
    bench_sample,
    bench_train,
    save_bench_buffer,
)

__all__ = [
    "FUSED_ALGOS",
    "PROFILE_PATHS",
    "TRAIN_ALGOS",
    "bench_buffer_arrays",
    "bench_collect",
    "bench_env",
    "bench_profile",
    "bench_sample",
    "bench_sweep",
    "bench_train",
    "save_bench_buffer",
]
