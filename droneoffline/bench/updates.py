"""The training benchmarks: updates per second of each algorithm, timed in turns, and the
batch sampler against d3rlpy's."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline.algos import load_d3rlpy, registry
from droneoffline.algos.networks import BATCH_SIZE, HIDDEN_UNITS
from droneoffline.allocator import keep_freed_memory
from droneoffline.batches import TransitionSampler
from droneoffline.data import collect_episodes
from droneoffline.data.convert import BUFFER_ARRAYS, arrays_to_replay_buffer, episodes_to_arrays
from droneoffline.data.suite.replay import UNREADABLE_NPZ
from droneoffline.errors import DroneOfflineError
from droneoffline.files import write_with
from droneoffline.teachers import PIDTeacher
from droneoffline.train import build_for, check_device


def bench_buffer_arrays(episodes: int = 20) -> dict[str, np.ndarray]:
    """The data ``bench train`` samples its batches from: hover episodes of the PID teacher."""
    return episodes_to_arrays(collect_episodes("hover", "pid:std=0.1", episodes, seed=0, workers=1))


def save_bench_buffer(path: Path) -> int:
    """Write :func:`bench_buffer_arrays` to ``path`` (``.npz``), for a machine without PyBullet
    to time updates on (``bench train --buffer``); returns the transitions written."""
    arrays = bench_buffer_arrays()

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez_compressed(f, **arrays)  # type: ignore[arg-type]

    write_with(path, write)
    return len(arrays["actions"])


def load_bench_buffer(path: Path | None) -> Any:
    """The replay buffer the training benchmarks sample from: the arrays saved at ``path`` by
    :func:`save_bench_buffer` (checked, one line if unreadable), or collected here when None."""
    if path is None:
        return arrays_to_replay_buffer(bench_buffer_arrays())
    try:
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
    except UNREADABLE_NPZ as err:
        # numpy's own message about pickles suggests allow_pickle=True, which is not for here
        why = "it holds pickled objects" if "allow_pickle" in str(err) else str(err)
        raise DroneOfflineError(
            f"bench buffer {path} is unreadable: {why}; make it with `bench train --save-buffer`"
        ) from None
    missing = set(BUFFER_ARRAYS) - set(arrays)
    if missing:
        raise DroneOfflineError(
            f"bench buffer {path} lacks {', '.join(sorted(missing))}: make it with --save-buffer"
        )
    return arrays_to_replay_buffer(arrays)


def _round_robin_updates_per_s(
    algos: dict[str, Any], buffer: Any, counts: dict[str, int], rounds: int = 4, sync: Any = None
) -> dict[str, float]:
    """Updates per second of each algorithm, timed in turns so that drifts of a noisy machine
    (frequency, other load) fall on all of them alike and their ratios stay fair."""
    batches = {
        name: [buffer.sample_transition_batch(a.config.batch_size) for _ in range(counts[name])]
        for name, a in algos.items()
    }
    for name, algo in algos.items():
        for _ in range(2):  # the first update allocates (and a compiled path compiles)
            algo.update(batches[name][0])
    elapsed = dict.fromkeys(algos, 0.0)
    done = dict.fromkeys(algos, 0)
    for r in range(rounds):
        for name, algo in algos.items():
            share = batches[name][r::rounds]
            if sync:
                sync()  # a GPU's queued work is not this algorithm's
            start = time.perf_counter()
            for batch in share:
                algo.update(batch)
            if sync:
                sync()
            elapsed[name] += time.perf_counter() - start
            done[name] += len(share)
    return {name: done[name] / elapsed[name] for name in algos}


#: what ``bench train`` times, in order ("stock-cql": d3rlpy's own CQL, for the ratio)
TRAIN_ALGOS = ("bc", "cql", "adv-cql", "td3+bc", "iql", "sac")
#: the CQL family, timed on both update paths: ``NAME@d3rlpy`` is d3rlpy's own update
FUSED_ALGOS = ("cql", "adv-cql")
#: the advice d3rlpy's update path runs (the first implementation's, the state reading at a
#: fixed weight): ADV-CQL's two paths are compared at it, ``adv-cql@fused-state`` beside
#: ``adv-cql@d3rlpy``, since its default advice runs on the fused update alone
FIRST_ADVICE = {"advice": "state", "advice_weight": 0.1, "advice_temperature": False}


def comparable(algo: str, path: str) -> str:
    """The name :func:`timed_algo` builds for ``algo`` (cql or adv-cql) on update ``path``
    (``d3rlpy`` or ``fused``) where the two paths must compute the same thing: ADV-CQL at the
    advice d3rlpy's path runs (:data:`FIRST_ADVICE`) on both."""
    if algo == "adv-cql":
        return f"{algo}@{path}" if path == "d3rlpy" else f"{algo}@fused-state"
    return algo if path == "fused" else f"{algo}@{path}"


def _hidden_units(config: Any, preset: str) -> list[int]:
    """The layers an algorithm's config trains (TD3+BC and IQL keep 2 x 256 on the paper preset)."""
    for attr in ("critic_encoder_factory", "encoder_factory", "actor_encoder_factory"):
        units = getattr(getattr(config, attr, None), "hidden_units", None)
        if units is not None:
            return list(units)
    return list(HIDDEN_UNITS[preset])


def timed_algo(algo_name: str, preset: str, data: Any, device: str) -> Any:
    """One algorithm ``bench train`` times, built on ``data``: ``stock-cql`` is d3rlpy's CQLConfig
    with the preset's networks and batch; ``NAME@d3rlpy`` runs d3rlpy's update path, and
    ``NAME@fused-state`` the fused one, ADV-CQL both at :data:`FIRST_ADVICE` (d3rlpy's path
    runs no other advice)."""
    d3rlpy = load_d3rlpy()
    from d3rlpy.models.encoders import VectorEncoderFactory  # noqa: PLC0415  (torch: slow to import)

    d3rlpy.seed(0)
    if algo_name == "stock-cql":
        encoder = VectorEncoderFactory(hidden_units=list(HIDDEN_UNITS[preset]))
        algo = d3rlpy.algos.CQLConfig(
            batch_size=BATCH_SIZE[preset], actor_encoder_factory=encoder, critic_encoder_factory=encoder
        ).create(device=device)
    else:
        base, _, path = algo_name.partition("@")
        overrides: dict[str, Any] = (
            dict(FIRST_ADVICE) if path in ("d3rlpy", "fused-state") and base == "adv-cql" else {}
        )
        if path:
            overrides["update"] = "fused" if path == "fused-state" else path
        algo = registry.get(base).make_config(preset, {}, overrides).create(device=device)
    build_for(algo, data)
    if algo_name.startswith("adv-cql"):
        algo.attach_teacher(PIDTeacher())
    return algo


def bench_train(
    presets: tuple[str, ...] = ("cpu", "paper"),
    scale: float = 1.0,
    *,
    algos: tuple[str, ...] = TRAIN_ALGOS,
    device: str = "cpu:0",
    buffer: Path | None = None,
    allocator: bool = True,
    compiled: bool = False,
) -> list[dict[str, Any]]:
    """Updates per second of ``algos`` on each preset's networks (one thread), on ``device``.

    CQL and ADV-CQL are timed on both update paths in the same rounds: the fused one their
    presets run, and d3rlpy's own (``cql@d3rlpy``), for the ratio (ADV-CQL's at the advice
    d3rlpy's path runs, :func:`comparable`, beside its default on the fused one); with ``compiled`` also the
    fused one with the critics' pass compiled (``cql@fused-compiled``, compiled during the two
    warm-up updates, before the timing). ``allocator``: set glibc's
    thresholds as training does (:mod:`droneoffline.allocator`); False times glibc's defaults.

    ADV-CQL's update includes the live PID teacher query and the posterior step. Stock
    d3rlpy CQL is ``CQLConfig()`` with only the networks and the batch size of the preset
    (its own defaults otherwise: 10 sampled actions, learned temperature), timed where CQL is.
    Batches are sampled before timing, so the figures are the updates alone, and the
    algorithms are timed in turns (four rounds) so that their ratios come from the same
    conditions; on a GPU each turn waits for the device before and after. ``buffer``: the
    data's arrays saved by :func:`save_bench_buffer` (default: collected here, with PyBullet).
    """
    load_d3rlpy()  # first: it imports d3rlpy without the old gym's banner
    import torch  # noqa: PLC0415  (torch: slow to import)

    if allocator:
        keep_freed_memory()  # as training does

    unknown = [a for a in algos if a not in TRAIN_ALGOS]
    if unknown or not algos:
        raise DroneOfflineError(
            f"bench train times {', '.join(TRAIN_ALGOS)}; not {', '.join(unknown) or 'none'}"
        )
    device = check_device(device)
    on_gpu = device.startswith("cuda")
    where = {"device": device} | ({"gpu": torch.cuda.get_device_name(device)} if on_gpu else {})
    sync = torch.cuda.synchronize if on_gpu else None

    torch.set_num_threads(1)
    data = load_bench_buffer(buffer)
    rows: list[dict[str, Any]] = []
    counts = {
        "cpu": {"bc": 300, "cql": 40, "adv-cql": 40, "td3+bc": 100, "iql": 100, "sac": 60, "stock-cql": 40},
        "paper": {"bc": 30, "cql": 4, "adv-cql": 4, "td3+bc": 8, "iql": 8, "sac": 6, "stock-cql": 4},
    }
    paths = ("d3rlpy", "fused-compiled") if compiled else ("d3rlpy",)
    for preset_counts in counts.values():
        preset_counts.update(
            {f"{a}@{p}": preset_counts[a] for a in FUSED_ALGOS for p in (*paths, "fused-state")}
        )
    timed = (*algos, *(f"{a}@{p}" for p in paths for a in FUSED_ALGOS if a in algos))
    timed = (*timed, comparable("adv-cql", "fused")) if "adv-cql" in algos else timed
    timed = (*timed, "stock-cql") if "cql" in algos else timed
    for name in presets:
        made = {algo_name: timed_algo(algo_name, name, data, device) for algo_name in timed}
        n = {k: max(4, int(v * scale)) for k, v in counts[name].items() if k in made}
        speeds = _round_robin_updates_per_s(made, data, n, sync=sync)
        for algo_name in (a for a in timed if a != "stock-cql"):
            base, _, path = algo_name.partition("@")
            state = base == "adv-cql" and path in ("d3rlpy", "fused-state")
            rows.append(
                {
                    "bench": "train",
                    "algo": base,
                    **(
                        {"update": "fused" if path == "fused-state" else path or "fused"}
                        if base in FUSED_ALGOS
                        else {}
                    ),
                    **({"advice": "state, 0.1" if state else "default"} if base == "adv-cql" else {}),
                    "preset": name,
                    **where,
                    "batch_size": made[algo_name].config.batch_size,
                    "hidden_units": _hidden_units(made[algo_name].config, name),
                    "updates": n[algo_name],
                    "updates_per_s": round(speeds[algo_name], 2),
                }
            )
        ratios: dict[str, Any] = {}
        if "cql" in speeds and "adv-cql" in speeds:
            ratios["adv_cql_over_cql"] = round(speeds["cql"] / speeds["adv-cql"], 3)
        if "cql" in speeds:
            ratios["cql_over_stock_d3rlpy"] = round(speeds["stock-cql"] / speeds["cql"], 3)
            ratios["stock_d3rlpy_cql_updates_per_s"] = round(speeds["stock-cql"], 2)
        for a in FUSED_ALGOS:
            if a in speeds:
                key = a.replace("-", "_")
                ratios[f"{key}_fused_over_d3rlpy"] = round(
                    speeds[comparable(a, "fused")] / speeds[comparable(a, "d3rlpy")], 3
                )
                if f"{a}@fused-compiled" in speeds:
                    ratios[f"{key}_compiled_over_fused"] = round(speeds[f"{a}@fused-compiled"] / speeds[a], 3)
        if ratios:
            rows.append({"bench": "train", "preset": name, **where, "allocator": allocator, **ratios})
    return rows


def bench_sample(batch_size: int = 256, batches: int = 200, buffer: Path | None = None) -> dict[str, Any]:
    """Batches per second of d3rlpy's ``sample_transition_batch`` and of the vectorised sampler
    training uses (:mod:`droneoffline.batches`), timed in turns on the same buffer."""
    data = load_bench_buffer(buffer)
    sampler = TransitionSampler(data)
    sampler.sample(batch_size)  # builds its arrays
    elapsed = {"d3rlpy": 0.0, "vectorised": 0.0}
    for _ in range(4):
        for name, draw in (("d3rlpy", data.sample_transition_batch), ("vectorised", sampler.sample)):
            start = time.perf_counter()
            for _ in range(batches // 4):
                draw(batch_size)
            elapsed[name] += time.perf_counter() - start
    per_s = {k: (batches // 4) * 4 / v for k, v in elapsed.items()}
    return {
        "bench": "sample",
        "batch_size": batch_size,
        "d3rlpy_batches_per_s": round(per_s["d3rlpy"], 1),
        "vectorised_batches_per_s": round(per_s["vectorised"], 1),
        "ratio": round(per_s["vectorised"] / per_s["d3rlpy"], 2),
    }
