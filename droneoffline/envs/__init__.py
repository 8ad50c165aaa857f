"""The five quadcopter tasks, registered with Gymnasium under the ``droneoffline`` namespace."""

from __future__ import annotations

import difflib
from typing import Any

from droneoffline.envs._quiet_bullet import import_pybullet_quietly

import_pybullet_quietly()

import gymnasium as gym  # noqa: E402
from gymnasium.envs.registration import WrapperSpec  # noqa: E402

from droneoffline.errors import DroneOfflineError  # noqa: E402

#: CLI name -> (Gymnasium id, entry point, max_episode_steps)
_TASKS: dict[str, tuple[str, str, int]] = {
    "takeoff": ("droneoffline/Takeoff-v0", "droneoffline.envs.takeoff:TakeoffEnv", 240),
    "hover": ("droneoffline/Hover-v0", "droneoffline.envs.hover:HoverEnv", 240),
    "zigzag": ("droneoffline/ZigZag-v0", "droneoffline.envs.zigzag:ZigZagEnv", 384),
    "flythrugate": ("droneoffline/FlyThruGate-v0", "droneoffline.envs.flythrugate:FlyThruGateEnv", 288),
    "hover_downfall": (
        "droneoffline/HoverDownfall-v0",
        "droneoffline.envs.hover_downfall:HoverDownfallEnv",
        240,
    ),
}

TASKS: tuple[str, ...] = tuple(_TASKS)
ENV_IDS: dict[str, str] = {name: env_id for name, (env_id, _, _) in _TASKS.items()}

_TERMINATION_WRAPPER = WrapperSpec(
    name="TerminationOverTruncation",
    entry_point="droneoffline.envs.wrappers:TerminationOverTruncation",
    kwargs={},
)


class UnknownTaskError(DroneOfflineError):
    """A task name or env id that is not one of droneoffline's."""


def _register_all() -> None:
    for env_id, entry_point, steps in _TASKS.values():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=entry_point,
                max_episode_steps=steps,
                additional_wrappers=(_TERMINATION_WRAPPER,),
            )


def env_id(task: str) -> str:
    """The Gymnasium id of a task given by CLI name (``hover``) or env id."""
    if task in _TASKS:
        return _TASKS[task][0]
    if task in ENV_IDS.values():
        return task
    close = difflib.get_close_matches(task, TASKS, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise UnknownTaskError(f"unknown task {task!r}{hint}; valid: {', '.join(TASKS)}")


def task_name(task_or_id: str) -> str:
    """The CLI name of a task given by CLI name or env id."""
    eid = env_id(task_or_id)
    return next(name for name, (i, _, _) in _TASKS.items() if i == eid)


def replays_alone(task: str) -> bool:
    """Whether an episode of ``task`` is the same whatever episodes its env flew before (its
    class's ``replays_alone``): HoverDownfall-v0's is not (see its class)."""
    module, name = _TASKS[task_name(task)][1].split(":")
    return bool(getattr(__import__(module, fromlist=[name]), name).replays_alone)


def make(task: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make`` for a task given by CLI name or env id."""
    return gym.make(env_id(task), **kwargs)


_register_all()

__all__ = ["ENV_IDS", "TASKS", "UnknownTaskError", "env_id", "make", "task_name"]
