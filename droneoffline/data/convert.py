"""Minari datasets to d3rlpy replay buffers, with observations aligned to their actions."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from droneoffline import heavy
from droneoffline.errors import DroneOfflineError


class DatasetContentError(DroneOfflineError):
    """A dataset whose arrays are inconsistent or not finite."""


def to_arrays(dataset: Any) -> dict[str, np.ndarray]:
    """Concatenated transitions of every episode of a Minari dataset; see :func:`episodes_to_arrays`."""
    return episodes_to_arrays(dataset.iterate_episodes())


def episodes_to_arrays(episodes: Iterable[Any]) -> dict[str, np.ndarray]:
    """Concatenated transitions of episodes: observations, actions, rewards, terminals, timeouts.

    Each episode has ``observations`` (T+1), ``actions``, ``rewards`` and ``terminations``
    (T): Minari's episodes and the collector's alike.

    Minari stores T+1 observations for T actions; the last observation of each episode is
    dropped so that observation t is the one action t was taken in (d3rlpy 2.8.1's own
    ``get_minari`` keeps it, which shifts every later episode by one). A terminated last
    step is terminal; any other last step is a timeout, so d3rlpy never bootstraps across
    two episodes.
    """
    obs, acts, rews, terms, touts = [], [], [], [], []
    for index, ep in enumerate(episodes):
        n = len(ep.actions)
        name = getattr(ep, "id", index)
        o = np.asarray(ep.observations)
        if o.shape[0] != n + 1:
            raise DatasetContentError(
                f"episode {name} has {o.shape[0]} observations for {n} actions (expected {n + 1})"
            )
        if not np.isfinite(o).all():
            bad = int(np.argwhere(~np.isfinite(o))[0, 0])
            raise DatasetContentError(f"episode {name} has a non-finite observation at step {bad}")
        terminal = np.zeros(n, dtype=np.float32)
        timeout = np.zeros(n, dtype=np.float32)
        if bool(np.asarray(ep.terminations)[-1]):
            terminal[-1] = 1.0
        else:
            timeout[-1] = 1.0
        obs.append(o[:n])
        acts.append(np.asarray(ep.actions))
        rews.append(np.asarray(ep.rewards, dtype=np.float32))
        terms.append(terminal)
        touts.append(timeout)
    if not obs:
        raise DatasetContentError("the dataset has no episodes")
    return {
        "observations": np.concatenate(obs).astype(np.float32),
        "actions": np.concatenate(acts).astype(np.float32),
        "rewards": np.concatenate(rews)[:, None],
        "terminals": np.concatenate(terms),
        "timeouts": np.concatenate(touts),
    }


def to_replay_buffer(dataset: Any, observation_slice: slice | None = None) -> Any:
    """A d3rlpy ``ReplayBuffer`` (an ``MDPDataset``) holding every transition of a Minari dataset.

    ``observation_slice`` keeps part of each observation, e.g. ``slice(0, 20)`` for a
    student that sees only the 20 state values.
    """
    return arrays_to_replay_buffer(to_arrays(dataset), observation_slice)


#: the arrays :func:`arrays_to_replay_buffer` reads
BUFFER_ARRAYS = ("observations", "actions", "rewards", "terminals", "timeouts")


def arrays_to_replay_buffer(arrays: dict[str, np.ndarray], observation_slice: slice | None = None) -> Any:
    """A d3rlpy ``ReplayBuffer`` from :func:`episodes_to_arrays`'s arrays."""
    d3rlpy = heavy.d3rlpy()
    observations = arrays["observations"]
    if observation_slice is not None:
        observations = np.ascontiguousarray(observations[:, observation_slice])
    return d3rlpy.dataset.MDPDataset(
        observations=observations,
        actions=arrays["actions"],
        rewards=arrays["rewards"],
        terminals=arrays["terminals"],
        timeouts=arrays["timeouts"],
        action_space=d3rlpy.ActionSpace.CONTINUOUS,
    )


def qlearning_dataset(dataset_id: str, observation_slice: slice | None = None) -> dict[str, np.ndarray]:
    """D4RL's ``qlearning_dataset`` dict for a local dataset, for code written for D4RL (CORL, JAX).

    ``observations``, ``actions``, ``next_observations`` (float32, one row a transition),
    ``rewards`` (float32, shape ``(N,)``), ``terminals`` and ``timeouts`` (bool). Row ``t``
    of an episode holds observation ``t``, the action taken in it and observation ``t + 1``:
    each episode's T+1 observations to its T actions, as in :func:`to_replay_buffer`. The
    last step of an episode is terminal if the episode terminated (a crash), else a timeout.

    >>> data = qlearning_dataset("hover-medium-replay-v0")  # doctest: +SKIP
    >>> data["observations"].shape, data["rewards"].shape  # doctest: +SKIP
    ((53000, 24), (53000,))
    """
    from droneoffline.data.storage import load  # noqa: PLC0415  (storage needs minari: slow to import)

    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "next", "act", "rew", "term", "tout")}
    for ep in load(dataset_id).iterate_episodes():
        n = len(ep.actions)
        o = np.asarray(ep.observations, dtype=np.float32)
        if o.shape[0] != n + 1:
            raise DatasetContentError(f"episode {ep.id} has {o.shape[0]} observations for {n} actions")
        if observation_slice is not None:
            o = o[:, observation_slice]
        ended = np.zeros(n, dtype=bool)
        ended[-1] = True
        crashed = bool(np.asarray(ep.terminations)[-1])
        parts["obs"].append(o[:n])
        parts["next"].append(o[1:])
        parts["act"].append(np.asarray(ep.actions, dtype=np.float32))
        parts["rew"].append(np.asarray(ep.rewards, dtype=np.float32).reshape(n))
        parts["term"].append(ended & crashed)
        parts["tout"].append(ended & (not crashed))
    if not parts["obs"]:
        raise DatasetContentError(f"{dataset_id} has no episodes")
    joined = {k: np.concatenate(v) for k, v in parts.items()}
    return {
        "observations": np.ascontiguousarray(joined["obs"]),
        "actions": joined["act"],
        "next_observations": np.ascontiguousarray(joined["next"]),
        "rewards": joined["rew"],
        "terminals": joined["term"],
        "timeouts": joined["tout"],
    }
