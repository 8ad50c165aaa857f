"""The learned-policy kinds of the suite, made from one seeded SAC run per task (``droneoffline teach``).

As D4RL makes its kinds from a learning policy: ``<task>-medium-v2`` is a checkpoint of the
run whose stochastic policy scores about a third of the expert, rolled out stochastically;
``<task>-medium-replay-v0`` every transition of the run's replay buffer up to that
checkpoint; ``<task>-full-replay-v0`` the whole buffer; ``<task>-medium-expert-v2`` the
medium episodes followed by the expert-v0 ones.

What the repository keeps of a run (``export``) is small: the policy weights of the chosen
checkpoint and of the final policy (shipped teachers ``sac:<task>-medium`` and
``sac:<task>``), and the buffer as a replay file (``datasets/replay/<task>-sac.npz``; see
``droneoffline.data.replay``), from which a build is exact without re-running SAC, which
takes hours.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from droneoffline import envs, teachers
from droneoffline.data.collect import rollout
from droneoffline.data.ids import DatasetId, parse_dataset_id
from droneoffline.data.reference import normalized_score, reference_scores
from droneoffline.data.replay import ship_buffer
from droneoffline.envs.rollout import run_episodes, summarise
from droneoffline.errors import DroneOfflineError
from droneoffline.files import write_text, write_with
from droneoffline.teachers import make_teacher

#: A medium checkpoint scores in this range of normalised points over its stochastic episodes;
MEDIUM_RANGE = (30.0, 50.0)
#: where no checkpoint does, the one nearest this is taken (the card says so).
MEDIUM_TARGET = 40.0
#: Stochastic episodes per checkpoint, on the evaluation seeds of every run.
CHECK_EPISODES = 20
CHECK_SEED = 5_000_000
#: medium-v2 holds at least this many transitions.
MEDIUM_TRANSITIONS = 100_000
#: First episode seed of medium-v2 (expert-v0 starts at 200,000, medium-v0/v1 at 100,000).
MEDIUM_V2_SEED = 300_000


def _policy_files(run_dir: Path) -> list[tuple[int, Path]]:
    files = sorted((run_dir / "policies").glob("step-*.pt"))
    return [(int(p.stem.split("-")[1]), p) for p in files]


def checkpoint_scores(
    run_dir: Path,
    episodes: int = CHECK_EPISODES,
    on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Each kept policy of a teach run, flown stochastically on ``episodes`` evaluation seeds.

    The results are cached in ``RUN/checkpoints.json`` (a checkpoint already scored with as
    many episodes is not flown again).
    """
    config = json.loads((run_dir / "config.json").read_text())
    task = config["task"]
    refs = reference_scores(task)
    cache_path = run_dir / "checkpoints.json"
    cache = {}
    if cache_path.exists():
        cache = {(r["step"], r["episodes"]): r for r in json.loads(cache_path.read_text())}
    rows = []
    for step, path in _policy_files(run_dir):
        row = cache.get((step, episodes))
        if row is None:
            # a fresh env for each checkpoint: its score must not depend on the ones flown before
            # (on HoverDownfall-v0 an env's earlier episodes change its later ones)
            env = envs.make(task, disable_env_checker=True)
            try:
                results = run_episodes(
                    env, _stochastic(f"sac:{path}", step), range(CHECK_SEED, CHECK_SEED + episodes)
                )
            finally:
                env.close()
            s = summarise(results)
            row = {
                "step": step,
                "episodes": episodes,
                "normalized_score": float(normalized_score(s.mean_return, refs)),
                "success_rate": s.success_rate,
                "crash_rate": s.crash_rate,
                "mean_length": s.mean_length,
            }
            cache[(step, episodes)] = row
            write_text(cache_path, json.dumps(sorted(cache.values(), key=lambda r: r["step"]), indent=1))
        rows.append(row)
        if on_checkpoint:
            on_checkpoint(row)
    return rows


def _stochastic(spec: str, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    teacher = make_teacher(spec)
    rng = np.random.default_rng([seed, 0x5EED])

    def act(obs: np.ndarray) -> np.ndarray:
        return teacher.act(obs, deterministic=False, rng=rng)

    return act


def pick_medium(rows: list[dict[str, Any]]) -> tuple[dict[str, Any], bool]:
    """The first checkpoint in :data:`MEDIUM_RANGE`, else the one nearest :data:`MEDIUM_TARGET`;
    and whether it is in the range."""
    if not rows:
        raise DroneOfflineError("the run kept no policies to choose from")
    lo, hi = MEDIUM_RANGE
    for row in rows:
        if lo <= row["normalized_score"] <= hi:
            return row, True
    return min(rows, key=lambda r: abs(r["normalized_score"] - MEDIUM_TARGET)), False


#: checkpoints in a row in MEDIUM_RANGE that mean the run holds the medium level (the cut of
#: ``medium-replay-v1``, the first redesign the medium-replay check tried: docs' notes)
MEDIUM_STREAK = 3


def pick_held_medium(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The checkpoint at which the run had held the medium level, crash-free where it could.

    The last of the first :data:`MEDIUM_STREAK` checkpoints in a row that score in
    :data:`MEDIUM_RANGE` with no crash in their 20 episodes; where no such streak exists (the
    policy still crashes at that level), the first such streak whatever the crashes; None where
    there is neither. ``held_from`` is the streak's first checkpoint.
    """
    lo, hi = MEDIUM_RANGE
    for crash_free in (True, False):
        streak: list[dict[str, Any]] = []
        for row in rows:
            held = lo <= row["normalized_score"] <= hi and (not crash_free or row.get("crash_rate") == 0)
            streak = [*streak, row] if held else []
            if len(streak) == MEDIUM_STREAK:
                return {**row, "held_from": streak[0]["step"], "crash_free": crash_free}
    return None


#: The ids a task's first shipped run takes (its record names them from then on): by role,
#: the kind and version. A run shipped under another name takes the next free version of each.
FIRST_IDS: dict[str, tuple[str, int]] = {
    "medium": ("medium", 2),
    "medium-replay": ("medium-replay", 0),
    "held": ("medium-replay", 1),
    "full-replay": ("full-replay", 0),
    "medium-expert": ("medium-expert", 2),
}
#: What must agree for a shipped record to be this run's own (re-exporting a run rewrites it).
_SAME_RUN = ("task", "seed", "preset", "steps", "settings")
_NAME = re.compile(r"[a-z_]+(-[a-z0-9]+)*")


def check_name(name: str, task: str) -> None:
    """A shipped run's name: the task itself, or the task, a hyphen and a label (``hover-lt``)."""
    if not _NAME.fullmatch(name) or not (name == task or name.startswith(f"{task}-")):
        raise DroneOfflineError(
            f"--name {name!r}: a run's name is its task ({task}) or the task and a label, "
            f"such as {task}-learned (lower case, digits, hyphens)"
        )
    if name.endswith("-medium"):
        raise DroneOfflineError(f"--name {name!r}: names ending in -medium are the medium checkpoints'")


def dataset_ids(
    recipes_dir: Path, task: str, name: str, record: dict[str, Any] | None
) -> dict[str, DatasetId]:
    """The ids of a run's datasets, by role (:data:`FIRST_IDS`' keys).

    Those its shipped record names; else, for a run named after its task, :data:`FIRST_IDS`;
    else the next free version of each kind among the recipes in ``recipes_dir`` (the two
    medium-replay roles take two in a row).
    """
    if record and "datasets" in record:
        return {role: parse_dataset_id(alias) for role, alias in record["datasets"].items()}
    if name == task:
        return {role: DatasetId(task, kind, version) for role, (kind, version) in FIRST_IDS.items()}
    taken: dict[str, int] = {}
    for path in recipes_dir.glob(f"{task}-*.toml"):
        try:
            did = parse_dataset_id(path.stem)
        except DroneOfflineError:
            continue
        if did.task == task:
            taken[did.kind] = max(taken.get(did.kind, -1), did.version)
    ids = {}
    for role, (kind, _) in FIRST_IDS.items():
        version = taken.get(kind, -1) + 1
        taken[kind] = version
        ids[role] = DatasetId(task, kind, version)
    return ids


def export(
    run_dir: Path,
    recipes_dir: Path,
    shipped_dir: Path | None = None,
    *,
    name: str | None = None,
    on_checkpoint: Callable[[dict[str, Any]], None] | None = None,
    medium_transitions: int = MEDIUM_TRANSITIONS,
    settings: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Ship what a finished teach run's datasets need and write their recipes.

    ``name`` (default: the task) names what is shipped: the teachers ``sac:NAME`` and
    ``sac:NAME-medium``, the record ``NAME.json``, the buffer ``replay/NAME-sac.npz``. A name
    already shipped from another run is refused (nothing is written); the same run again
    rewrites its own files and recipes. ``shipped_dir``: default the package's shipped teachers.
    ``settings``: the run's SAC settings, recorded.

    Returns what was chosen: the medium checkpoint, its score, the final policy's score, the ids.
    """
    if not (run_dir / "finished.json").exists():
        raise DroneOfflineError(f"{run_dir} is not a finished teach run (no finished.json)")
    config = json.loads((run_dir / "config.json").read_text())
    task = config["task"]
    name = name or task
    check_name(name, task)
    shipped_dir = shipped_dir or teachers.SHIPPED_DIR  # looked up when called (tests move it)
    finished = json.loads((run_dir / "finished.json").read_text())
    provenance: dict[str, Any] = {
        "task": task,
        "name": name,
        "seed": config["seed"],
        "preset": config["preset"],
        "steps": finished["step"],
        "early_stop": finished["early_stop"],
        # the SAC settings the run was made with (temperature, updates per step), as given
        "settings": dict(settings or {}),
    }
    record_path = shipped_dir / f"{name}.json"
    record = json.loads(record_path.read_text()) if record_path.exists() else None
    if record is not None and any(record.get(k) != provenance[k] for k in _SAME_RUN):
        theirs = ", ".join(f"{k} {record.get(k)}" for k in _SAME_RUN)
        raise DroneOfflineError(
            f"sac:{name} is already shipped from another run ({theirs}); give this run its own --name"
        )
    ids = dataset_ids(recipes_dir, task, name, record)
    rows = checkpoint_scores(run_dir, on_checkpoint=on_checkpoint)
    medium, in_range = pick_medium(rows)
    final = rows[-1]
    held = pick_held_medium(rows)
    if held is None:
        ids.pop("held", None)
    shipped_dir.mkdir(parents=True, exist_ok=True)
    medium_src = run_dir / "policies" / f"step-{medium['step']:07d}.pt"
    write_with(shipped_dir / f"{name}-medium.pt", lambda tmp: shutil.copyfile(medium_src, tmp))
    final_src = run_dir / "policies" / f"step-{final['step']:07d}.pt"
    write_with(shipped_dir / f"{name}.pt", lambda tmp: shutil.copyfile(final_src, tmp))
    provenance |= {
        "medium": {**medium, "in_range": in_range},
        "final": final,
        # where the run held the medium level (the held medium-replay cut), None if it never did
        "held_medium": held,
        "datasets": {role: did.alias for role, did in ids.items()},
    }
    write_text(record_path, json.dumps(provenance, indent=1))
    replay = recipes_dir / "replay" / f"{name}-sac.npz"
    replay.parent.mkdir(parents=True, exist_ok=True)
    ship_buffer(run_dir / "checkpoint" / "buffer.npz", replay)
    episodes = episodes_for(task, f"sac:{shipped_dir / f'{name}-medium.pt'}", medium_transitions)
    _write_recipes(
        recipes_dir,
        task,
        name,
        ids,
        medium,
        in_range=in_range,
        episodes=episodes,
        steps=finished["step"],
        held=held,
        settings=provenance["settings"],
    )
    return {**provenance, "medium_v2_episodes": episodes}


def episodes_for(task: str, spec: str, transitions: int, seed: int = MEDIUM_V2_SEED) -> int:
    """How many episodes of ``spec``'s own stochastic policy, from ``seed`` on, first hold
    ``transitions`` transitions. Flown alone, each in a fresh env: on a task whose episodes
    replay alone that is how ``datasets build`` flies them; on one whose do not (HoverDownfall-v0)
    the count is an estimate, and the dataset holds about as many transitions."""
    teacher = make_teacher(spec)
    total = count = 0
    while total < transitions:
        env = envs.make(task, disable_env_checker=True)
        try:
            total += len(rollout(env, teacher, seed + count, None))
        finally:
            env.close()
        count += 1
    return count


_COUNTS = {2: "two", 3: "three", 4: "four", 5: "five"}


def _run_words(task: str, name: str, settings: dict[str, Any]) -> str:
    """How a recipe names its run: "one seeded SAC run on hover" (and its settings if given)."""
    if not settings:
        return f"one seeded SAC run on {task}"
    given = ", ".join(
        f"{k.replace('_', ' ')} {v:g}" if isinstance(v, float) else f"{k.replace('_', ' ')} {v}"
        for k, v in sorted(settings.items())
    )
    return f"one seeded SAC run on {task} (sac:{name}; {given})"


def held_medium_recipe(
    task: str,
    held: dict[str, Any],
    alias: str | None = None,
    name: str | None = None,
    settings: dict[str, Any] | None = None,
) -> str:
    """The recipe of the buffer up to where the run held the medium level (``medium-replay-v1``
    for a task's first run)."""
    alias = alias or f"{task}-medium-replay-v1"
    name = name or task
    step, first = held["step"], held["held_from"]
    lo, hi = MEDIUM_RANGE
    crashes = "none of their episodes crashing" if held["crash_free"] else "no such streak without crashes"
    times = _COUNTS.get(MEDIUM_STREAK, str(MEDIUM_STREAK))
    return (
        f"# {alias}: every transition of the SAC run's replay buffer up to step\n"
        f"# {step}, where the level of the medium kind was held: the checkpoints of steps {first}-{step}\n"
        f"# all scored {lo:g}-{hi:g} normalised ({CHECK_EPISODES} stochastic episodes each), "
        f"{MEDIUM_STREAK} in a row, {crashes}.\n"
        f'task = "{task}"\nkind = "medium-replay"\nreplay = "replay/{name}-sac.npz"\n'
        f"steps = {step}\n"
        f'description = "The replay buffer of {_run_words(task, name, settings or {})} up to step {step}, '
        f"where its checkpoints had scored a third of the expert {times} times in a row: what a learning "
        'agent saw until it held that level."\n'
    )


def _write_recipes(
    recipes_dir: Path,
    task: str,
    name: str,
    ids: dict[str, DatasetId],
    medium: dict[str, Any],
    *,
    in_range: bool,
    episodes: int,
    steps: int,
    held: dict[str, Any] | None,
    settings: dict[str, Any],
) -> None:
    lo, hi = MEDIUM_RANGE
    how = (
        f"the first checkpoint whose {CHECK_EPISODES} stochastic episodes score {lo:g}-{hi:g} normalised"
        if in_range
        else f"no checkpoint scores {lo:g}-{hi:g} normalised; the one nearest {MEDIUM_TARGET:g}"
    )
    score = f"{medium['normalized_score']:.1f}"
    run = _run_words(task, name, settings)
    replay = f"replay/{name}-sac.npz"
    m, mr, fr, me = (ids[r].alias for r in ("medium", "medium-replay", "full-replay", "medium-expert"))
    recipes = {
        m: (
            f"# {m}: the SAC run's checkpoint at step {medium['step']} ({how}: {score}),\n"
            "# rolled out with its own stochastic policy, tanh(mu + sigma * eps).\n"
            f'task = "{task}"\nkind = "medium"\nteacher = "sac:{name}-medium"\nepisodes = {episodes}\n'
            f"seed = {MEDIUM_V2_SEED}\n"
            f'description = "A SAC policy part-way through learning {task} (step {medium["step"]} of '
            f"{run}, normalised score {score}), flown with its own stochastic policy "
            f'({episodes} episodes)."\n'
        ),
        mr: (
            f"# {mr}: every transition of the SAC run's replay buffer up to step\n"
            f"# {medium['step']}, the medium checkpoint: random exploration, then the learning policy.\n"
            f'task = "{task}"\nkind = "medium-replay"\nreplay = "{replay}"\n'
            f"steps = {medium['step']}\n"
            f'description = "The replay buffer of {run} up to its medium checkpoint '
            f'(step {medium["step"]}): what a learning agent saw on its way to a third of the expert."\n'
        ),
        fr: (
            f"# {fr}: the SAC run's whole replay buffer ({steps} steps).\n"
            f'task = "{task}"\nkind = "full-replay"\nreplay = "{replay}"\n'
            f'description = "The whole replay buffer of {run} ({steps} steps), '
            'from random exploration to the final policy."\n'
        ),
        me: (
            f"# {me}: {m} followed by {task}-expert-v0, as D4RL's medium-expert.\n"
            f'task = "{task}"\nkind = "medium-expert"\ncombine = ["{m}", "{task}-expert-v0"]\n'
            f'description = "The episodes of {m} followed by those of {task}-expert-v0."\n'
        ),
    }
    if held is not None:
        recipes[ids["held"].alias] = held_medium_recipe(task, held, ids["held"].alias, name, settings)
    for alias, text in recipes.items():
        write_text(recipes_dir / f"{alias}.toml", text)
