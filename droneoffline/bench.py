"""Benchmarks behind ``droneoffline bench``: each returns the figures it timed, as a dict."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline import envs
from droneoffline.algos import load_d3rlpy, registry
from droneoffline.algos.networks import BATCH_SIZE, HIDDEN_UNITS
from droneoffline.allocator import keep_freed_memory
from droneoffline.batches import TransitionSampler
from droneoffline.data import collect_episodes, parse_dataset_id, write_dataset
from droneoffline.data.convert import BUFFER_ARRAYS, arrays_to_replay_buffer, episodes_to_arrays
from droneoffline.data.storage import minari_root
from droneoffline.data.suite.collect import default_workers
from droneoffline.data.suite.replay import UNREADABLE_NPZ
from droneoffline.envs import physics
from droneoffline.envs.scenarios import ScenarioSpec
from droneoffline.errors import DroneOfflineError
from droneoffline.experiments.sweep import SweepOptions, plan, run_sweep
from droneoffline.files import write_with
from droneoffline.heavy import quiet_fd
from droneoffline.runs import RunConfig
from droneoffline.teachers import PIDTeacher
from droneoffline.train import build_for, check_device, train


def bench_env(
    task: str = "hover", steps: int = 20_000, seed: int = 0, scenario: ScenarioSpec | None = None
) -> dict[str, Any]:
    """Control and physics steps per second of one env (``gymnasium.make``, wrappers included).

    The actions are those the PID teacher chose in the same seeded episodes, recorded
    first and replayed, so the timed loop is the env alone on realistic flights, resets
    included. ``scenario``: time the env in a dynamics-shift scenario (and say which).
    """
    env = envs.make(
        task, disable_env_checker=True, **({"scenario": scenario} if scenario is not None else {})
    )
    teacher = PIDTeacher()
    episodes: list[tuple[int, list[np.ndarray]]] = []
    recorded = 0
    episode_seed = seed
    while recorded < steps:
        obs, _ = env.reset(seed=episode_seed)
        actions: list[np.ndarray] = []
        done = False
        while not done and recorded < steps:
            action = teacher.act(obs, deterministic=True)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            recorded += 1
        episodes.append((episode_seed, actions))
        episode_seed += 1

    start = time.perf_counter()
    for episode_seed, actions in episodes:
        env.reset(seed=episode_seed)
        for action in actions:
            env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    control = steps / elapsed
    bare = _bare_pybullet_loop(steps)
    return {
        "bench": "env",
        "task": envs.task_name(task),
        **({"scenario": scenario} if scenario is not None else {}),
        "steps": steps,
        "seconds": round(elapsed, 4),
        "control_steps_per_s": round(control, 1),
        "physics_steps_per_s": round(control * physics.PHYSICS_STEPS_PER_CONTROL, 1),
        "bare_pybullet_control_steps_per_s": round(bare, 1),
        "env_over_bare": round(control / bare, 3),
    }


def _bare_pybullet_loop(steps: int) -> float:
    """Control steps per second of a loop making only the env's PyBullet calls, for comparison."""
    import pybullet as p  # noqa: PLC0415  (only the env benchmarks need PyBullet; a GPU machine may lack it)
    import pybullet_data  # noqa: PLC0415  (the same)

    from droneoffline.envs.base import urdf_path  # noqa: PLC0415  (the same: the env module imports PyBullet)

    c = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -physics.GRAVITY, physicsClientId=c)
        p.setTimeStep(1.0 / physics.PHYSICS_HZ, physicsClientId=c)
        p.loadURDF(pybullet_data.getDataPath() + "/plane.urdf", physicsClientId=c)
        drone = p.loadURDF(urdf_path(), [0, 0, 1], flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        force, torque, origin, frame = (
            (0.0, 0.0, physics.MASS * physics.GRAVITY),
            (0.0, 0.0, 0.0),
            (0, 0, 0),
            p.LINK_FRAME,
        )
        start = time.perf_counter()
        for _ in range(steps):
            for _ in range(physics.PHYSICS_STEPS_PER_CONTROL):
                p.applyExternalForce(drone, -1, force, origin, frame, c)
                p.applyExternalTorque(drone, -1, torque, frame, c)
                p.stepSimulation(c)
            p.getBasePositionAndOrientation(drone, c)
            p.getBaseVelocity(drone, c)
            p.getContactPoints(drone, -1, -1, -1, c)
        return steps / (time.perf_counter() - start)
    finally:
        p.disconnect(physicsClientId=c)


def bench_collect(task: str = "hover", episodes: int = 200, workers: int | None = None) -> dict[str, Any]:
    """Transitions per second from the PID teacher into a Minari dataset (collection and write).

    Written under a temporary datasets root that is removed afterwards; reference scores
    are not computed (they are per task, not per dataset).
    """

    workers = workers or default_workers()
    name = envs.task_name(task)
    with tempfile.TemporaryDirectory() as tmp, minari_root(Path(tmp)):
        start = time.perf_counter()
        eps = collect_episodes(name, "pid:std=0.1", episodes, seed=0, workers=workers)
        collected = time.perf_counter()
        write_dataset(
            parse_dataset_id(f"{name}-bench-v0"),
            eps,
            teacher_spec="pid:std=0.1",
            description="bench",
            ref_min_score=0.0,
            ref_max_score=1.0,
        )
        done = time.perf_counter()
    transitions = sum(len(e) for e in eps)
    return {
        "bench": "collect",
        "task": name,
        "workers": workers,
        "episodes": episodes,
        "transitions": transitions,
        "seconds": round(done - start, 3),
        "transitions_per_s": round(transitions / (done - start), 1),
        "collect_transitions_per_s": round(transitions / (collected - start), 1),
        "write_transitions_per_s": round(transitions / (done - collected), 1),
    }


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


def _bench_buffer(path: Path | None) -> Any:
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


def _hidden_units(config: Any, preset: str) -> list[int]:
    """The layers an algorithm's config trains (TD3+BC and IQL keep 2 x 256 on the paper preset)."""
    for attr in ("critic_encoder_factory", "encoder_factory", "actor_encoder_factory"):
        units = getattr(getattr(config, attr, None), "hidden_units", None)
        if units is not None:
            return list(units)
    return list(HIDDEN_UNITS[preset])


def _timed_algo(algo_name: str, preset: str, data: Any, device: str) -> Any:
    """One algorithm ``bench train`` times, built on ``data``: ``stock-cql`` is d3rlpy's CQLConfig
    with the preset's networks and batch; ``NAME@d3rlpy`` runs d3rlpy's update path."""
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
        overrides = {"update": path} if path else {}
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
    presets run, and d3rlpy's own (``cql@d3rlpy``), for the ratio; with ``compiled`` also the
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
    data = _bench_buffer(buffer)
    rows: list[dict[str, Any]] = []
    counts = {
        "cpu": {"bc": 300, "cql": 40, "adv-cql": 40, "td3+bc": 100, "iql": 100, "sac": 60, "stock-cql": 40},
        "paper": {"bc": 30, "cql": 4, "adv-cql": 4, "td3+bc": 8, "iql": 8, "sac": 6, "stock-cql": 4},
    }
    paths = ("d3rlpy", "fused-compiled") if compiled else ("d3rlpy",)
    for preset_counts in counts.values():
        preset_counts.update({f"{a}@{p}": preset_counts[a] for a in FUSED_ALGOS for p in paths})
    timed = (*algos, *(f"{a}@{p}" for p in paths for a in FUSED_ALGOS if a in algos))
    timed = (*timed, "stock-cql") if "cql" in algos else timed
    for name in presets:
        made = {algo_name: _timed_algo(algo_name, name, data, device) for algo_name in timed}
        n = {k: max(4, int(v * scale)) for k, v in counts[name].items() if k in made}
        speeds = _round_robin_updates_per_s(made, data, n, sync=sync)
        for algo_name in (a for a in timed if a != "stock-cql"):
            base, _, path = algo_name.partition("@")
            rows.append(
                {
                    "bench": "train",
                    "algo": base,
                    **({"update": path or "fused"} if base in FUSED_ALGOS else {}),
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
                ratios[f"{key}_fused_over_d3rlpy"] = round(speeds[a] / speeds[f"{a}@d3rlpy"], 3)
                if f"{a}@fused-compiled" in speeds:
                    ratios[f"{key}_compiled_over_fused"] = round(speeds[f"{a}@fused-compiled"] / speeds[a], 3)
        if ratios:
            rows.append({"bench": "train", "preset": name, **where, "allocator": allocator, **ratios})
    return rows


#: the update paths ``bench profile`` compares: d3rlpy's own (before) and the fused one (after)
PROFILE_PATHS = ("d3rlpy", "fused")


def bench_profile(
    algo: str = "cql", preset: str = "cpu", updates: int = 200, top: int = 10, buffer: Path | None = None
) -> list[dict[str, Any]]:
    """torch.profiler over ``updates`` updates of ``algo`` (cql or adv-cql) on each update path
    of :data:`PROFILE_PATHS`, one torch thread: per path, the time an update took under the
    profiler and the ``top`` operators by self CPU time (each with its time and calls an update
    and its share of the profiled time). The profiler adds its own cost to every operator, so
    compare shares and counts, and take rates from ``bench train``."""
    load_d3rlpy()
    import torch  # noqa: PLC0415  (torch: slow to import)
    from torch.profiler import ProfilerActivity, profile  # noqa: PLC0415  (the same)

    if algo not in FUSED_ALGOS:
        raise DroneOfflineError(f"bench profile profiles {', '.join(FUSED_ALGOS)}; not {algo}")
    keep_freed_memory()  # as training does
    torch.set_num_threads(1)
    data = _bench_buffer(buffer)
    rows = []
    for path in PROFILE_PATHS:
        made = _timed_algo(algo if path == "fused" else f"{algo}@{path}", preset, data, "cpu:0")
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


def bench_sample(batch_size: int = 256, batches: int = 200, buffer: Path | None = None) -> dict[str, Any]:
    """Batches per second of d3rlpy's ``sample_transition_batch`` and of the vectorised sampler
    training uses (:mod:`droneoffline.batches`), timed in turns on the same buffer."""
    data = _bench_buffer(buffer)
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


def bench_sweep(runs: int = 4, steps: int = 800, workers: int = 2) -> dict[str, Any]:
    """Wall time of ``runs`` CQL runs as a sweep on a local Ray instance against one after another.

    The sweep's time includes starting Ray and its workers. Both use the same small
    hover dataset, written first under a temporary datasets root.
    """

    with tempfile.TemporaryDirectory() as tmp, minari_root(Path(tmp) / "datasets"):
        did = parse_dataset_id("hover-medium-v0")
        write_dataset(
            did,
            collect_episodes("hover", "pid", 20, noise=1.0, workers=1),
            teacher_spec="pid",
            description="bench",
            ref_min_score=8.0,
            ref_max_score=194.0,
        )
        options = SweepOptions(steps=steps, eval_every=steps, eval_episodes=2, final_episodes=0)
        start = time.perf_counter()
        for seed in range(runs):
            cfg = RunConfig.resolve(
                "cql", did.alias, seed=seed, steps=steps, eval_every=steps, eval_episodes=2
            )
            train(cfg, Path(tmp) / "sequential" / str(seed))
        sequential = time.perf_counter() - start
        planned = plan(["hover"], ["cql"], list(range(runs)), "medium", Path(tmp) / "sweep")
        start = time.perf_counter()
        run_sweep(planned, options, num_cpus=workers)
        swept = time.perf_counter() - start
    return {
        "bench": "sweep",
        "runs": runs,
        "steps": steps,
        "workers": workers,
        "sequential_s": round(sequential, 2),
        "sweep_s": round(swept, 2),
        "sweep_over_sequential": round(swept / sequential, 3),
    }
