"""Sweeps over tasks x algorithms x seeds, each run a Ray task: a local instance or a cluster.

Run directories are ``OUT/<task>/<algo>/seed-<seed>``, so a sweep that is started again
skips the runs that finished and resumes the ones that were interrupted.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from droneoffline.errors import DroneOfflineError


class SweepError(DroneOfflineError):
    """A sweep that cannot start: Ray missing or unreachable, or a bad task, algo or seed list."""


@dataclass(frozen=True)
class PlannedRun:
    task: str
    algo: str
    seed: int
    dataset: str
    run_dir: Path


def parse_seeds(text: str) -> list[int]:
    """``0-15``, ``0,3,7`` or a mix (``0-3,8``)."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                lo, hi = part.split("-", 1)
                seeds.extend(range(int(lo), int(hi) + 1))
            elif part.strip():
                seeds.append(int(part))
    except ValueError:
        raise SweepError(f"malformed seeds {text!r}; expected e.g. 0-15 or 0,1,2") from None
    if not seeds:
        raise SweepError(f"no seeds in {text!r}")
    return sorted(set(seeds))


def plan(
    tasks: list[str], algos: list[str], seeds: list[int], dataset_kind: str, out: Path, *, version: int = 0
) -> list[PlannedRun]:
    """Every (task, algo, seed); EXP-CQL trains on the task's ``expert-v0``, the others on
    ``<dataset_kind>-v<version>``."""
    from droneoffline import envs  # noqa: PLC0415
    from droneoffline.algos.presets import check_algo  # noqa: PLC0415

    runs = []
    for task in tasks:
        name = envs.task_name(task)
        for algo in algos:
            check_algo(algo)
            dataset = f"{name}-expert-v0" if algo == "exp-cql" else f"{name}-{dataset_kind}-v{version}"
            for seed in seeds:
                runs.append(PlannedRun(name, algo, seed, dataset, out / name / algo / f"seed-{seed}"))
    return runs


def run_steps(run: PlannedRun, steps: int | None, preset: str) -> int:
    """The updates of one run: ``steps``, or the preset's for its task (more for the gate)."""
    from droneoffline.algos.presets import get_preset  # noqa: PLC0415

    return steps if steps is not None else get_preset(preset).steps_for(run.task)


def finished(run_dir: Path, steps: int) -> bool:
    """Whether the run in ``run_dir`` has a checkpoint at ``steps`` updates or later."""
    state = run_dir / "state.json"
    return state.exists() and int(json.loads(state.read_text())["step"]) >= steps


#: The run settings a sweep passes to each run and checks against the runs already in its folder.
CHECKED_FIELDS = (
    "algo",
    "dataset",
    "seed",
    "preset",
    "steps",
    "teacher",
    "advice_weight",
    "initial_temperature",
    "temp_learning_rate",
    "action_samples",
    "aggregate_every",
    "aggregate_episodes",
    "aggregate_from",
    "eval_every",
    "eval_episodes",
)


def resolve_configs(runs: list[PlannedRun], options: dict[str, Any], steps: int | None) -> list[Any]:
    """Each run's full :class:`~droneoffline.train.RunConfig`, resolved before any run starts.

    This is where a bad option (an unknown aggregation source, a dataset without reference
    scores, a teacher that does not load) stops the sweep, rather than inside a Ray task.
    """
    from droneoffline.runs import RunConfig  # noqa: PLC0415

    cache: dict[tuple[str, str], Any] = {}
    configs = []
    for run in runs:
        key = (run.algo, run.dataset)
        if key not in cache:
            cache[key] = RunConfig.resolve(run.algo, run.dataset, steps=steps, **options)
        configs.append(replace(cache[key], seed=run.seed))
    return configs


def check_existing(runs: list[PlannedRun], options: dict[str, Any], steps: int | None) -> None:
    """Refuse a sweep whose out folder holds a run of the same name made with other settings.

    Resuming such a run would train it to its own settings and mix it into the results. A
    setting an older config.json lacks counts as that setting's default.
    """
    from droneoffline.runs import RunConfig  # noqa: PLC0415

    for run, cfg in zip(runs, resolve_configs(runs, options, steps), strict=True):
        path = run.run_dir / "config.json"
        if not path.exists():
            continue
        try:
            saved = RunConfig(**json.loads(path.read_text()))  # missing fields: their defaults
        except (OSError, ValueError, TypeError):
            raise SweepError(
                f"{path} is not a run config: remove {run.run_dir} or use another --out"
            ) from None
        diff = [
            f"{k}={getattr(saved, k)!r} (this sweep: {getattr(cfg, k)!r})"
            for k in CHECKED_FIELDS
            if getattr(saved, k) != getattr(cfg, k)
        ]
        if diff:
            raise SweepError(f"{run.run_dir} was made with {', '.join(diff)}: remove it or use another --out")


def _train_one(run: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The body of one Ray task: train (or resume) one run and evaluate it."""
    from droneoffline.runs import RunConfig, load_config  # noqa: PLC0415
    from droneoffline.train import train  # noqa: PLC0415

    run_dir = Path(run["run_dir"])
    resume = (run_dir / "state.json").exists()
    if resume:
        cfg = load_config(run_dir)
    else:
        cfg = RunConfig.resolve(run["algo"], run["dataset"], seed=run["seed"], **options)
    result = train(cfg, run_dir, resume=resume)
    return {
        "run_dir": str(run_dir),
        "task": cfg.task,
        "algo": cfg.algo,
        "seed": cfg.seed,
        "normalized_score": result.get("normalized_score"),
        "resumed": resume,
    }


def run_sweep(
    runs: list[PlannedRun],
    options: dict[str, Any],
    steps: int | None,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict]:
    """Run the unfinished runs as Ray tasks (one CPU each) and return their results as they finish.

    ``steps`` is every run's number of updates; None takes the preset's for each task.
    """
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise SweepError(
            "sweeps run on Ray, which is not installed: pip install 'droneoffline[ray]'"
        ) from None
    check_existing(runs, options, steps)
    preset = str(options.get("preset") or "cpu")
    todo = [r for r in runs if not finished(r.run_dir, run_steps(r, steps, preset))]
    if not todo:
        return []
    env_vars = {k: os.environ[k] for k in ("MINARI_DATASETS_PATH",) if k in os.environ}
    env_vars.update({"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    try:
        if address:
            ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
        else:
            ray.init(
                num_cpus=num_cpus,
                include_dashboard=False,
                runtime_env={"env_vars": env_vars},
                log_to_driver=False,
            )
    except (ConnectionError, RuntimeError, ValueError) as err:
        raise SweepError(f"cannot start Ray{' at ' + address if address else ''}: {err}") from None
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_train_one)
        pending = {
            task.remote({**asdict(r), "run_dir": str(r.run_dir)}, {**options, "steps": steps}): r
            for r in todo
        }
        results = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                pending.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as err:
                    raise SweepError(f"a run failed: {err.cause}") from None
                results.append(result)
                if on_result:
                    on_result(result)
        return results
    finally:
        ray.shutdown()
