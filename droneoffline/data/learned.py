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
from droneoffline.data.replay import buffer_arrays, write_replay
from droneoffline.envs.rollout import run_episodes, summarise
from droneoffline.errors import DroneOfflineError, read_json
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
    task = read_json(run_dir / "config.json", "the run's config")["task"]
    refs = reference_scores(task)
    cache_path = run_dir / "checkpoints.json"
    cache = {}
    if cache_path.exists():
        cache = {(r["step"], r["episodes"]): r for r in read_json(cache_path, "the checkpoint scores")}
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


def _claimed(shipped_dir: Path, name: str) -> dict[str, str]:
    """The dataset aliases that the other shipped runs' records claim, each with its run's name.

    A record that names no datasets (the first runs' records) claims :data:`FIRST_IDS` of its
    task, which is what those runs took.
    """
    claimed: dict[str, str] = {}
    for path in sorted(shipped_dir.glob("*.json")):
        if path.stem == name:
            continue
        record = read_json(path, "the shipped record")
        aliases = record.get("datasets") or {
            role: DatasetId(record["task"], kind, version).alias
            for role, (kind, version) in FIRST_IDS.items()
        }
        claimed |= dict.fromkeys(aliases.values(), path.stem)
    return claimed


def dataset_ids(
    recipes_dir: Path,
    task: str,
    name: str,
    record: dict[str, Any] | None,
    claimed: dict[str, str] | None = None,
) -> dict[str, DatasetId]:
    """The ids of a run's datasets, by role (:data:`FIRST_IDS`' keys).

    Those its shipped record names; else, for a run named after its task, :data:`FIRST_IDS`;
    a role still without one takes the next free version of its kind, past the recipes in
    ``recipes_dir`` and the ids the other runs' records claim (``claimed``; the two
    medium-replay roles take two in a row). An id that another run claims is refused.
    """
    claimed = claimed or {}
    if record and "datasets" in record:
        ids = {role: parse_dataset_id(alias) for role, alias in record["datasets"].items()}
    elif name == task:
        ids = {role: DatasetId(task, kind, version) for role, (kind, version) in FIRST_IDS.items()}
    else:
        ids = {}
    taken: dict[str, int] = {}
    for alias in [p.stem for p in recipes_dir.glob(f"{task}-*.toml")] + list(claimed):
        try:
            did = parse_dataset_id(alias)
        except DroneOfflineError:
            continue
        if did.task == task:
            taken[did.kind] = max(taken.get(did.kind, -1), did.version)
    for did in ids.values():
        taken[did.kind] = max(taken.get(did.kind, -1), did.version)
    for role, (kind, _) in FIRST_IDS.items():
        if role not in ids:
            taken[kind] = taken.get(kind, -1) + 1
            ids[role] = DatasetId(task, kind, taken[kind])
    theirs = [f"{did.alias} (sac:{claimed[did.alias]})" for did in ids.values() if did.alias in claimed]
    if theirs:
        raise DroneOfflineError(
            f"{', '.join(theirs)} already belong to another shipped run; give this run its own --name"
        )
    return ids


def _provenance(run_dir: Path, name: str | None, settings: dict[str, Any] | None) -> dict[str, Any]:
    """What a shipped record says of the run it came from, read from the finished run's files."""
    if not (run_dir / "finished.json").exists():
        raise DroneOfflineError(f"{run_dir} is not a finished teach run (no finished.json)")
    config = read_json(run_dir / "config.json", "the run's config")
    finished = read_json(run_dir / "finished.json", "the run's end record")
    missing = [k for k in ("task", "seed", "preset") if k not in config] + (
        [] if {"step", "early_stop"} <= set(finished) else ["finished.json's step"]
    )
    if missing:
        raise DroneOfflineError(f"{run_dir} is not a teach run this version reads (no {', '.join(missing)})")
    task = config["task"]
    check_name(name or task, task)
    return {
        "task": task,
        "name": name or task,
        "seed": config["seed"],
        "preset": config["preset"],
        "steps": finished["step"],
        "early_stop": finished["early_stop"],
        # the SAC settings the run was made with (temperature, updates per step), as given
        "settings": dict(settings or {}),
    }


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
    already shipped from another run, or ids another run's record claims, are refused (nothing
    is written); the same run again rewrites its own files and recipes. Everything is checked
    and measured before the first file is written, and the record, which says what the run
    shipped, is written last. ``shipped_dir``: default the package's shipped teachers.
    ``settings``: the run's SAC settings, recorded.

    Returns what was chosen: the medium checkpoint, its score, the final policy's score, the ids.
    """
    provenance = _provenance(run_dir, name, settings)
    task, name = provenance["task"], provenance["name"]
    shipped_dir = shipped_dir or teachers.SHIPPED_DIR  # looked up when called (tests move it)
    record_path = shipped_dir / f"{name}.json"
    record = read_json(record_path, "the shipped record") if record_path.exists() else None
    if record is not None and any(record.get(k) != provenance[k] for k in _SAME_RUN):
        theirs = ", ".join(f"{k} {record.get(k)}" for k in _SAME_RUN)
        raise DroneOfflineError(
            f"sac:{name} is already shipped from another run ({theirs}); give this run its own --name"
        )
    claimed = _claimed(shipped_dir, name) if shipped_dir.is_dir() else {}
    ids = dataset_ids(recipes_dir, task, name, record, claimed)
    buffer = buffer_arrays(run_dir / "checkpoint" / "buffer.npz")
    rows = checkpoint_scores(run_dir, on_checkpoint=on_checkpoint)
    medium, in_range = pick_medium(rows)
    final = rows[-1]
    held = pick_held_medium(rows)
    if held is None:
        ids.pop("held", None)
    medium_src = run_dir / "policies" / f"step-{medium['step']:07d}.pt"
    final_src = run_dir / "policies" / f"step-{final['step']:07d}.pt"
    episodes = episodes_for(task, f"sac:{medium_src}", medium_transitions)
    # measured and checked: from here on only writes, the record last
    shipped_dir.mkdir(parents=True, exist_ok=True)
    write_with(shipped_dir / f"{name}-medium.pt", lambda tmp: shutil.copyfile(medium_src, tmp))
    write_with(shipped_dir / f"{name}.pt", lambda tmp: shutil.copyfile(final_src, tmp))
    replay = recipes_dir / replay_file(name)
    replay.parent.mkdir(parents=True, exist_ok=True)
    write_replay(buffer, replay)
    _write_recipes(
        recipes_dir,
        task,
        name,
        ids,
        medium,
        in_range=in_range,
        episodes=episodes,
        steps=provenance["steps"],
        held=held,
        settings=provenance["settings"],
    )
    provenance |= {
        "medium": {**medium, "in_range": in_range},
        "final": final,
        # where the run held the medium level (the held medium-replay cut), None if it never did
        "held_medium": held,
        "datasets": {role: did.alias for role, did in ids.items()},
    }
    write_text(record_path, json.dumps(provenance, indent=1))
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


def replay_file(name: str) -> str:
    """Where a shipped run's buffer lies, relative to the recipes folder."""
    return f"replay/{name}-sac.npz"


def _recipe(comment: str, fields: dict[str, Any], description: str) -> str:
    """A recipe's text: its comment lines, its fields as TOML, its description last."""
    lines = [f"# {line}" for line in comment.split("\n")]
    lines += [f"{key} = {json.dumps(value)}" for key, value in fields.items()]
    lines.append(f"description = {json.dumps(description)}")
    return "\n".join(lines) + "\n"


def _replay_fields(task: str, name: str, steps: int | None = None) -> dict[str, Any]:
    fields: dict[str, Any] = {"task": task, "kind": "medium-replay" if steps else "full-replay"}
    fields["replay"] = replay_file(name)
    return fields | ({"steps": steps} if steps else {})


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
    return _recipe(
        f"{alias}: every transition of the SAC run's replay buffer up to step\n"
        f"{step}, where the level of the medium kind was held: the checkpoints of steps {first}-{step}\n"
        f"all scored {lo:g}-{hi:g} normalised ({CHECK_EPISODES} stochastic episodes each), "
        f"{MEDIUM_STREAK} in a row, {crashes}.",
        _replay_fields(task, name, step),
        f"The replay buffer of {_run_words(task, name, settings or {})} up to step {step}, where its "
        f"checkpoints had scored a third of the expert {times} times in a row: what a learning agent "
        "saw until it held that level.",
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
    score, step = f"{medium['normalized_score']:.1f}", medium["step"]
    run = _run_words(task, name, settings)
    m, mr, fr, me = (ids[r].alias for r in ("medium", "medium-replay", "full-replay", "medium-expert"))
    recipes = {
        m: _recipe(
            f"{m}: the SAC run's checkpoint at step {step} ({how}: {score}),\n"
            "rolled out with its own stochastic policy, tanh(mu + sigma * eps).",
            {"task": task, "kind": "medium", "teacher": f"sac:{name}-medium", "episodes": episodes}
            | {"seed": MEDIUM_V2_SEED},
            f"A SAC policy part-way through learning {task} (step {step} of {run}, normalised score "
            f"{score}), flown with its own stochastic policy ({episodes} episodes).",
        ),
        mr: _recipe(
            f"{mr}: every transition of the SAC run's replay buffer up to step\n"
            f"{step}, the medium checkpoint: random exploration, then the learning policy.",
            _replay_fields(task, name, step),
            f"The replay buffer of {run} up to its medium checkpoint (step {step}): what a learning "
            "agent saw on its way to a third of the expert.",
        ),
        fr: _recipe(
            f"{fr}: the SAC run's whole replay buffer ({steps} steps).",
            _replay_fields(task, name),
            f"The whole replay buffer of {run} ({steps} steps), from random exploration to the final policy.",
        ),
        me: _recipe(
            f"{me}: {m} followed by {task}-expert-v0, as D4RL's medium-expert.",
            {"task": task, "kind": "medium-expert", "combine": [m, f"{task}-expert-v0"]},
            f"The episodes of {m} followed by those of {task}-expert-v0.",
        ),
    }
    if held is not None:
        recipes[ids["held"].alias] = held_medium_recipe(task, held, ids["held"].alias, name, settings)
    for alias, text in recipes.items():
        write_text(recipes_dir / f"{alias}.toml", text)
