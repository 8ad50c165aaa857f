"""One parametrised suite that every registered droneoffline env passes."""

from __future__ import annotations

import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env

from droneoffline import envs

ALL_IDS = list(envs.ENV_IDS.values())
INFO_KEYS = {"distance", "success", "crashed", "target"}


def _rollout(env: gym.Env, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    observations, rewards = [obs], []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(rng.uniform(-0.3, 0.3, 4).astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_passes_gymnasium_env_checker(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_seeded_rollouts_are_identical_even_after_other_episodes(env_id: str) -> None:
    env = gym.make(env_id)
    first = _rollout(env, seed=7, steps=100)
    _rollout(env, seed=8, steps=60)  # a different history in between
    second = _rollout(env, seed=7, steps=100)
    fresh = _rollout(gym.make(env_id), seed=7, steps=100)
    assert len(first[0]) > 20
    for a, b, c in zip(first, second, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    other = _rollout(env, seed=9, steps=100)
    if env_id != "droneoffline/Takeoff-v0":  # takeoff's start varies by 2 cm only in x, y
        assert not np.array_equal(first[0][0], other[0][0])


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_pickled_env_behaves_like_the_original(env_id: str) -> None:
    env = gym.make(env_id)
    clone = pickle.loads(pickle.dumps(env))
    a, b = _rollout(env, 3, 30), _rollout(clone, 3, 30)
    np.testing.assert_array_equal(a[0], b[0])
    assert clone.unwrapped.client_id != env.unwrapped.client_id


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_close_disconnects_its_own_client(env_id: str) -> None:
    env, other = gym.make(env_id), gym.make(env_id)
    cid = env.unwrapped.client_id
    env.reset(seed=0)
    env.close()
    env.close()  # closing twice is harmless
    assert p.getConnectionInfo(physicsClientId=cid)["isConnected"] == 0
    assert p.getConnectionInfo(physicsClientId=other.unwrapped.client_id)["isConnected"] == 1
    other.close()


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_observation_info_and_reward_contract(env_id: str) -> None:
    env = gym.make(env_id)
    obs, info = env.reset(seed=1)
    assert obs.shape == (24,) and obs.dtype == np.float32
    assert set(info) == INFO_KEYS
    assert obs[-1] == pytest.approx(1.0)  # all of the episode's time is left
    steps = env.spec.max_episode_steps
    n = 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
        n += 1
        assert set(info) == INFO_KEYS
        assert env.observation_space.contains(obs)
        assert 0.0 < reward <= 1.0
        assert reward == pytest.approx(np.exp(-2 * info["distance"]))
        assert not (terminated and truncated)
        assert info["crashed"] == terminated
        if info["crashed"]:
            assert not info["success"]
    assert n <= steps
    if truncated:
        assert n == steps and obs[-1] == pytest.approx(0.0)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_state20_is_the_first_twenty_values_of_kin(env_id: str) -> None:
    kin, s20 = gym.make(env_id), gym.make(env_id, obs_mode="state20")
    a, b = _rollout(kin, 5, 40), _rollout(s20, 5, 40)
    assert b[0].shape[1] == 20
    np.testing.assert_array_equal(a[0][:, :20], b[0])


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_rgb_array_render(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert image.std() > 5  # a scene, not a blank frame


def test_a_crash_on_the_last_step_is_terminal_not_truncated() -> None:
    env = gym.make("droneoffline/Hover-v0")
    env.reset(seed=0)
    for _ in range(env.spec.max_episode_steps - 1):
        env.step(np.zeros(4, dtype=np.float32))
        # keep the drone from crashing until the last step
        u = env.unwrapped
        p.resetBasePositionAndOrientation(u.drone_id, [0, 0, 1], [0, 0, 0, 1], physicsClientId=u.client_id)
        p.resetBaseVelocity(u.drone_id, [0, 0, 0], [0, 0, 0], physicsClientId=u.client_id)
    u = env.unwrapped
    p.resetBasePositionAndOrientation(
        u.drone_id, [0, 0, 1], p.getQuaternionFromEuler([1.5, 0, 0]), physicsClientId=u.client_id
    )
    _, _, terminated, truncated, info = env.step(np.zeros(4, dtype=np.float32))
    assert terminated and info["crashed"] and not truncated


def test_gate_contact_is_a_crash() -> None:
    env = gym.make("droneoffline/FlyThruGate-v0")
    env.reset(seed=0)
    u = env.unwrapped
    # fly the drone at the left post, 15 cm short of it
    p.resetBasePositionAndOrientation(
        u.drone_id, [0.3, -0.85, 0.3], [0, 0, 0, 1], physicsClientId=u.client_id
    )
    p.resetBaseVelocity(u.drone_id, [0, -1.0, 0], [0, 0, 0], physicsClientId=u.client_id)
    _, _, terminated, _, _ = env.step(np.zeros(4, dtype=np.float32))
    assert not terminated  # not touching yet
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.zeros(4, dtype=np.float32))
        if terminated:
            break
    assert terminated and info["crashed"]


def test_takeoff_may_touch_the_ground_before_lift_off_but_not_after() -> None:
    env = gym.make("droneoffline/Takeoff-v0")
    env.reset(seed=0)
    _, _, terminated, _, _ = env.step(-np.ones(4, dtype=np.float32))  # pressed onto the ground
    assert not terminated
    u = env.unwrapped
    p.resetBasePositionAndOrientation(u.drone_id, [0, 0, 0.3], [0, 0, 0, 1], physicsClientId=u.client_id)
    terminated = False
    for _ in range(60):
        _, _, terminated, _, info = env.step(-np.ones(4, dtype=np.float32))
        if terminated:
            break
    assert terminated and info["crashed"]


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 4)), np.array([0.0, np.nan, 0.0, 0.0])])
def test_bad_actions_are_rejected_with_a_clear_message(bad: np.ndarray) -> None:
    env = gym.make("droneoffline/Hover-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must"):
        env.unwrapped.step(bad)


def test_unknown_task_names_the_valid_ones() -> None:
    with pytest.raises(envs.UnknownTaskError, match=r"did you mean 'hover'.*valid: takeoff, hover"):
        envs.env_id("hovr")
    assert envs.task_name("droneoffline/ZigZag-v0") == "zigzag"


def test_registration_is_json_serialisable_for_minari() -> None:
    for env_id in ALL_IDS:
        spec = gym.spec(env_id)
        restored = gym.envs.registration.EnvSpec.from_json(spec.to_json())
        assert isinstance(spec.entry_point, str)
        env = gym.make(restored)
        env.reset(seed=0)
        env.close()


@pytest.mark.parametrize("task", envs.TASKS)
def test_an_episode_replays_alone_exactly_where_the_task_says_it_does(task: str) -> None:
    from droneoffline.data.suite.collect import rollout  # noqa: PLC0415  (the data stage, only here)
    from droneoffline.teachers import make_teacher  # noqa: PLC0415

    teacher = make_teacher("pid:std=0.1")
    seeds = (200_000, 200_001, 200_002)  # hover_downfall's third episode here differs (measured)
    shared = envs.make(task)
    in_turn = [rollout(shared, teacher, s, 0.1) for s in seeds]
    alone = [rollout(envs.make(task), teacher, s, 0.1) for s in seeds]
    same = all(
        a.observations.shape == b.observations.shape and np.array_equal(a.observations, b.observations)
        for a, b in zip(in_turn, alone, strict=True)
    )
    assert same == envs.replays_alone(task)
    if not same:  # where the design note says the third episode leaves the one flown alone
        a, b = in_turn[2].observations, alone[2].observations
        n = min(len(a), len(b))
        differs = np.any(a[:n] != b[:n], axis=1)
        assert differs.any(), "the third episode should leave the one flown alone within their common steps"
        step = int(np.argmax(differs))
        note = Path(__file__).resolve().parents[2] / "docs" / "notes" / "design.md"
        assert f"the one flown alone at step {step};" in " ".join(note.read_text().split())
