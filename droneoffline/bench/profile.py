"""``bench profile``: torch.profiler over the CQL family's two update paths."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from droneoffline.algos import load_d3rlpy
from droneoffline.allocator import keep_freed_memory
from droneoffline.bench.updates import FUSED_ALGOS, comparable, load_bench_buffer, timed_algo
from droneoffline.errors import DroneOfflineError
from droneoffline.heavy import quiet_fd

#: the update paths ``bench profile`` compares: d3rlpy's own (before) and the fused one (after)
PROFILE_PATHS = ("d3rlpy", "fused")


def bench_profile(
    algo: str = "cql", preset: str = "cpu", updates: int = 200, top: int = 10, buffer: Path | None = None
) -> list[dict[str, Any]]:
    """torch.profiler over ``updates`` updates of ``algo`` (cql or adv-cql) on each update path
    of :data:`PROFILE_PATHS`, one torch thread: per path, the time an update took under the
    profiler and the ``top`` operators by self CPU time (each with its time and calls an update
    and its share of the profiled time). The profiler adds its own cost to every operator, so
    compare shares and counts, and take rates from ``bench train``. ADV-CQL is profiled at the
    advice d3rlpy's update runs on both paths (:func:`~droneoffline.bench.updates.comparable`)."""
    load_d3rlpy()
    import torch  # noqa: PLC0415  (torch: slow to import)
    from torch.profiler import ProfilerActivity, profile  # noqa: PLC0415  (the same)

    if algo not in FUSED_ALGOS:
        raise DroneOfflineError(f"bench profile profiles {', '.join(FUSED_ALGOS)}; not {algo}")
    keep_freed_memory()  # as training does
    torch.set_num_threads(1)
    data = load_bench_buffer(buffer)
    rows = []
    for path in PROFILE_PATHS:
        made = timed_algo(comparable(algo, path), preset, data, "cpu:0")
        batches = [data.sample_transition_batch(made.config.batch_size) for _ in range(updates)]
        for _ in range(2):  # the first update allocates
            made.update(batches[0])
        with quiet_fd(2), profile(activities=[ProfilerActivity.CPU]) as prof:  # kineto's start/stop lines
            start = time.perf_counter()
            for batch in batches:
                made.update(batch)
            seconds = time.perf_counter() - start
        ops = sorted(prof.key_averages(), key=lambda e: -e.self_cpu_time_total)
        total = sum(e.self_cpu_time_total for e in ops)
        rows.append(
            {
                "bench": "profile",
                "algo": algo,
                "update": path,
                "preset": preset,
                "updates": updates,
                "ms_per_update": round(1000 * seconds / updates, 2),
                "operators": len(ops),
                "calls_per_update": round(sum(e.count for e in ops) / updates, 1),
                "top": [
                    {
                        "op": e.key,
                        "self_ms_per_update": round(e.self_cpu_time_total / 1000 / updates, 3),
                        "calls_per_update": round(e.count / updates, 1),
                        "share": round(e.self_cpu_time_total / total, 3),
                    }
                    for e in ops[:top]
                ],
            }
        )
    return rows
