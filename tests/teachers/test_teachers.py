"""The PID and random teachers and their spec strings."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

from droneoffline import envs
from droneoffline.envs.rollout import run_episodes, summarise
from droneoffline.teachers import PIDTeacher, RandomTeacher, TeacherSpecError, make_teacher


@pytest.mark.parametrize("task", envs.TASKS)
def test_pid_solves_every_task(task: str) -> None:
    teacher = make_teacher("pid")
    env = envs.make(task)
    results = run_episodes(env, lambda o: teacher.act(o, deterministic=True), range(4))
    summary = summarise(results)
    # 4 episodes here; `droneoffline teacher check --episodes 20` gives the rate in the issue
    assert summary.success_rate >= (0.75 if task == "hover_downfall" else 1.0), results


def test_pid_commands_exactly_hover_when_at_rest_on_target() -> None:
    obs = np.zeros(24, dtype=np.float32)
    obs[3:7] = [0, 0, 0, 1]
    mean, std = PIDTeacher(std=0.2).distribution(obs[None])
    np.testing.assert_allclose(mean, 0.0, atol=1e-9)
    np.testing.assert_allclose(std, 0.2)


def test_pid_pushes_towards_the_target() -> None:
    obs = np.zeros((2, 24))
    obs[:, 6] = 1.0
    obs[0, 22] = 0.5  # target above
    obs[1, 22] = -0.5  # target below
    mean, _ = PIDTeacher().distribution(obs)
    assert (mean[0] > 0).all() and (mean[1] < 0).all()


def test_pid_batch_equals_one_at_a_time() -> None:
    env = envs.make("zigzag")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    batch = [obs]
    for _ in range(50):
        obs, *_ = env.step(rng.uniform(-0.5, 0.5, 4).astype(np.float32))
        batch.append(obs)
    x = np.array(batch)
    teacher = PIDTeacher()
    together, _ = teacher.distribution(x)
    alone = np.concatenate([teacher.distribution(row[None])[0] for row in x])
    np.testing.assert_allclose(together, alone, rtol=0, atol=1e-12)
    assert teacher.act(x[0], deterministic=True).shape == (4,)


def test_pid_handles_a_large_batch_fast() -> None:
    x = np.random.default_rng(0).uniform(-1, 1, (1024, 24))
    teacher = PIDTeacher()
    start = time.perf_counter()
    mean, std = teacher.distribution(x)
    assert mean.shape == std.shape == (1024, 4)
    assert np.isfinite(mean).all() and (np.abs(mean) <= 1).all()
    assert time.perf_counter() - start < 0.5  # generous: a vectorised call, not a Python loop


def test_stochastic_pid_is_seeded_and_clipped() -> None:
    teacher = make_teacher("pid:std=0.5")
    obs = np.zeros((256, 24))
    obs[:, 6] = 1.0
    a = teacher.act(obs, rng=np.random.default_rng(1))
    b = teacher.act(obs, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert (np.abs(a) <= 1).all() and a.std() > 0.3


def test_pid_rejects_observations_without_the_task_values() -> None:
    with pytest.raises(ValueError, match=r"shape \[B, 24\]"):
        PIDTeacher().distribution(np.zeros((3, 20)))


def test_random_teacher_is_uniform_in_the_box() -> None:
    teacher = make_teacher("random")
    assert isinstance(teacher, RandomTeacher)
    a = teacher.act(np.zeros((5000, 24)), rng=np.random.default_rng(0))
    assert a.shape == (5000, 4) and (np.abs(a) <= 1).all()
    assert a.mean() == pytest.approx(0.0, abs=0.03) and a.std() == pytest.approx(1 / np.sqrt(3), abs=0.02)


def test_spec_strings_round_trip() -> None:
    teacher = make_teacher("pid:std=0.3")
    assert isinstance(teacher, PIDTeacher) and teacher.std == 0.3
    assert make_teacher(teacher.spec).std == 0.3
    assert make_teacher("pid").spec == "pid:std=0.1"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("pdi", "unknown teacher 'pdi'.*valid: pid, random"),
        ("pid:std=abc", "std must be a number, got 'abc'"),
        ("pid:std", "expected key=value"),
        ("pid:gain=2", "unknown argument 'gain'; valid: std, action_scale"),
        ("pid:std=0.1,std=0.2", "'std' is given twice"),
        ("pid:std=-1", "std must be a finite number >= 0"),
        ("pid:std=inf", "std must be a finite number >= 0, got inf"),
        ("random:std=1", "random takes no arguments"),
    ],
)
def test_bad_specs_name_the_problem(spec: str, message: str) -> None:
    with pytest.raises(TeacherSpecError, match=message):
        make_teacher(spec)


def test_random_teacher_mostly_fails_where_pid_succeeds() -> None:
    env = gym.make("droneoffline/Hover-v0")
    teacher = make_teacher("random")
    rng = np.random.default_rng(0)
    summary = summarise(run_episodes(env, lambda o: teacher.act(o, rng=rng), range(3)))
    assert summary.success_rate == 0.0
