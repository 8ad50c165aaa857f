"""The env, collection and sweep benchmarks: steps, transitions and wall time, each on
this machine."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline import envs
from droneoffline.data import collect_episodes, parse_dataset_id, write_dataset
from droneoffline.data.storage import minari_root
from droneoffline.data.suite.collect import default_workers
from droneoffline.envs import physics
from droneoffline.envs.scenarios import ScenarioSpec
from droneoffline.experiments.sweep import SweepOptions, plan, run_sweep
from droneoffline.runs import RunConfig
from droneoffline.teachers import PIDTeacher
from droneoffline.train import train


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
