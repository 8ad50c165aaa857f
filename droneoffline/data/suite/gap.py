"""The action gap of a dataset: how much one step's action is worth, measured by replaying.

A value-based learner can only improve on its data where the critic can tell a better
action from a worse one. How far apart their true values lie is a property of the task
and the data, not of the learner, and it can be measured exactly here, because an episode
of a dataset replays bit for bit from its seed: replay episode e to step k, take a
candidate action a, then go on with the dataset's own behaviour (the teacher plus the
dataset's action noise) to the episode's end; the discounted return from k estimates
Q_behaviour(s_k, a). The same noise draws follow every candidate (common random numbers),
so their differences are not swamped by the noise that follows.

Candidates: the teacher's mean action, the dataset's own action at step k, and a uniform
random action. Also reported: the spread of the return over the noise draws, which is the
noise a single TD target carries, against which a critic must resolve the gaps.

A dataset that records no noise std (collected with the teacher's own) is followed with
the teacher's mean action, not its own draws. Uniform random data have no teacher of their
own: their candidate "teacher" is the task's PID expert (the reference teacher of every
normalised score), and after the branch they go on with uniform random actions, their own
behaviour.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from droneoffline import envs
from droneoffline.data.episodes import Episode, behaviour_action
from droneoffline.data.ids import DatasetId
from droneoffline.data.suite.reference import EXPERT_TEACHER
from droneoffline.errors import DroneOfflineError
from droneoffline.teachers import Teacher, make_teacher

#: The discount of every learner here (d3rlpy's default).
GAMMA = 0.99
CANDIDATES = ("teacher", "data", "uniform")


class ReplayError(DroneOfflineError):
    """A dataset's episodes do not replay in this environment."""


@dataclass(frozen=True)
class GapReport:
    dataset: str
    states: int
    draws: int
    q: dict[str, float]  # mean discounted return from s_k after each candidate action
    gap_teacher_data: tuple[float, float]  # mean and standard error over states
    gap_teacher_uniform: tuple[float, float]
    return_noise: float  # std of the return over noise draws, mean over states

    def as_dict(self) -> dict[str, object]:
        return {
            "dataset": self.dataset,
            "states": self.states,
            "draws": self.draws,
            **{f"q_{name}": value for name, value in self.q.items()},
            "gap_teacher_data": self.gap_teacher_data[0],
            "gap_teacher_data_se": self.gap_teacher_data[1],
            "gap_teacher_uniform": self.gap_teacher_uniform[0],
            "gap_teacher_uniform_se": self.gap_teacher_uniform[1],
            "return_noise": self.return_noise,
        }


def _branch(
    env: gym.Env,
    episode: Episode,
    k: int,
    action: np.ndarray,
    *,
    teacher: Teacher,
    noise: float | None,
    mode: str,
    rng: np.random.Generator,
) -> float:
    obs, _ = env.reset(seed=episode.seed)
    for a in episode.actions[:k]:
        obs, *_ = env.step(a)
    if not np.array_equal(obs, episode.observations[k]):
        raise ReplayError(
            f"episode with seed {episode.seed} does not replay here (step {k} differs): the dataset was "
            "made with other physics or package versions"
        )
    ret, discount = 0.0, 1.0
    while True:
        obs, reward, terminated, truncated, _ = env.step(action)
        ret += discount * float(reward)
        discount *= GAMMA
        if terminated or truncated:
            return ret
        action = behaviour_action(teacher, obs, noise, rng, mode)


def action_gap(
    did: DatasetId,
    states: int = 100,
    draws: int = 8,
    seed: int = 0,
    on_state: Callable[[], None] | None = None,
) -> GapReport:
    """Measure the action gap on ``states`` dataset states, ``draws`` noise draws each."""
    from droneoffline.data.storage import (  # noqa: PLC0415  (a cycle: the suite's cards use the gap)
        metadata,
        recorded_noise,
        recorded_teacher,
        scenario_spec,
    )
    from droneoffline.data.suite import episodes_of  # noqa: PLC0415  (a cycle: the suite's cards use the gap)

    if not envs.replays_alone(did.task):
        raise DroneOfflineError(
            f"{did.alias}: an episode of {did.task} depends on the episodes flown before it in the same env, "
            "so one cannot be replayed alone to branch from it"
        )
    meta = metadata(did)
    spec = recorded_teacher(meta)
    if not spec:
        raise DroneOfflineError(f"{did.alias} records no teacher to follow (teacher 'none')")
    episodes = [e for e in episodes_of(did) if e.seed >= 0]
    if not episodes:
        raise ReplayError(f"{did.alias} records no episode seeds, so its episodes cannot be replayed")
    held = sum(len(e) for e in episodes)
    if states > held:
        raise DroneOfflineError(f"--states {states}: {did.alias} holds {held:,} states to branch from")
    recorded, mode = recorded_noise(meta)
    teacher = make_teacher(spec)
    if spec == "random":  # uniform draws after the branch; the PID expert's action is the candidate
        noise, candidate = None, make_teacher(EXPERT_TEACHER)
    else:  # none recorded: the teacher's mean (see the module's note)
        noise, candidate = recorded or 0.0, teacher
    rng = np.random.default_rng(seed)
    # the branches fly where the episodes were flown: in the dataset's scenario, if it has one
    shift = scenario_spec(meta)
    env = envs.make(did.task, disable_env_checker=True, **({"scenario": shift} if shift is not None else {}))
    values: dict[str, list[np.ndarray]] = {name: [] for name in CANDIDATES}
    try:
        for _ in range(states):
            episode = episodes[int(rng.integers(len(episodes)))]
            k = int(rng.integers(len(episode)))
            mean, _ = candidate.distribution(episode.observations[k][None])
            actions = {
                "teacher": np.clip(mean[0], -1, 1).astype(np.float32),
                "data": episode.actions[k],
                "uniform": rng.uniform(-1, 1, size=4).astype(np.float32),
            }
            draw_seeds = rng.integers(2**32, size=draws)
            for name, action in actions.items():
                values[name].append(
                    np.array(
                        [
                            _branch(
                                env,
                                episode,
                                k,
                                action,
                                teacher=teacher,
                                noise=noise,
                                mode=mode,
                                rng=np.random.default_rng(s),
                            )
                            for s in draw_seeds
                        ]
                    )
                )
            if on_state:
                on_state()
    finally:
        env.close()
    per_state = {name: np.array([v.mean() for v in vs]) for name, vs in values.items()}

    def mean_se(x: np.ndarray) -> tuple[float, float]:
        return float(x.mean()), float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")

    return GapReport(
        dataset=did.alias,
        states=states,
        draws=draws,
        q={name: float(v.mean()) for name, v in per_state.items()},
        gap_teacher_data=mean_se(per_state["teacher"] - per_state["data"]),
        gap_teacher_uniform=mean_se(per_state["teacher"] - per_state["uniform"]),
        return_noise=float(np.mean([v.std() for v in values["data"]])),
    )
