"""The simulated CF2X against the physics its constants predict."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

from droneoffline.envs import physics


def _placed(env_id: str = "droneoffline/Hover-v0", **kwargs: object) -> gym.Env:
    """A Hover env with the drone placed level and at rest at (0, 0, 1)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    u = env.unwrapped
    p.resetBasePositionAndOrientation(u.drone_id, [0, 0, 1], [0, 0, 0, 1], physicsClientId=u.client_id)
    p.resetBaseVelocity(u.drone_id, [0, 0, 0], [0, 0, 0], physicsClientId=u.client_id)
    return env


def _state(env: gym.Env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u = env.unwrapped
    pos, _ = p.getBasePositionAndOrientation(u.drone_id, physicsClientId=u.client_id)
    vel, angvel = p.getBaseVelocity(u.drone_id, physicsClientId=u.client_id)
    return np.array(pos), np.array(vel), np.array(angvel)


def test_hover_rpm_matches_the_constants() -> None:
    assert physics.HOVER_RPM == pytest.approx(14468, abs=1)
    assert physics.MAX_RPM == pytest.approx(21703, abs=1)
    assert 4 * physics.KF * physics.HOVER_RPM**2 == pytest.approx(physics.MASS * physics.GRAVITY)


def test_hover_rpm_holds_altitude_within_a_centimetre_for_two_seconds() -> None:
    env = _placed()
    zs = []
    for _ in range(2 * physics.CONTROL_HZ):
        env.step(np.zeros(4, dtype=np.float32))
        zs.append(_state(env)[0][2])
    assert max(abs(z - 1.0) for z in zs) < 0.01


def test_five_percent_more_rpm_climbs_with_the_predicted_acceleration() -> None:
    env = _placed()
    t = 1.0
    for _ in range(int(t * physics.CONTROL_HZ)):
        env.step(np.ones(4, dtype=np.float32))  # rpm = 1.05 * HOVER_RPM
    z = _state(env)[0][2]
    thrust = 4 * physics.KF * (1.05 * physics.HOVER_RPM) ** 2
    predicted = thrust / physics.MASS - physics.GRAVITY
    measured = 2 * (z - 1.0) / t**2
    assert measured == pytest.approx(predicted, rel=0.10)
    assert predicted == pytest.approx(0.1025 * physics.GRAVITY, rel=1e-6)


@pytest.mark.parametrize(("pair", "sign"), [((0, 2), 1.0), ((1, 3), -1.0)])
def test_opposite_motor_pairs_yaw_with_the_torque_km_predicts(pair: tuple[int, int], sign: float) -> None:
    env = _placed()
    action = np.zeros(4, dtype=np.float32)
    action[list(pair)] = 1.0
    steps = 5
    for _ in range(steps):
        env.step(action)
    _, _, angvel = _state(env)
    torque = sign * 2 * physics.KM * ((1.05 * physics.HOVER_RPM) ** 2 - physics.HOVER_RPM**2)
    predicted = torque / physics.IZZ * steps / physics.CONTROL_HZ
    assert np.sign(angvel[2]) == sign
    assert angvel[2] == pytest.approx(predicted, rel=0.05)
    assert abs(angvel[0]) < 1e-6 and abs(angvel[1]) < 1e-6  # a pure yaw


def test_left_motors_faster_rolls_right_side_down() -> None:
    env = _placed()
    env.step(np.array([1, 1, 0, 0], dtype=np.float32))  # motors 0 and 1 are at +y
    _, _, angvel = _state(env)
    torque = physics.PROP_OFFSET * 2 * physics.KF * ((1.05 * physics.HOVER_RPM) ** 2 - physics.HOVER_RPM**2)
    assert angvel[0] == pytest.approx(torque / physics.IXX / physics.CONTROL_HZ, rel=0.05)


def test_a_duck_that_hits_the_drone_moves_it() -> None:
    def flight(drop: bool) -> np.ndarray:
        env = _placed("droneoffline/HoverDownfall-v0", drop_interval=None)
        if drop:
            env.unwrapped.drop_duck([0.02, 0.0, 1.25])
        positions = []
        for _ in range(24):
            env.step(np.zeros(4, dtype=np.float32))
            positions.append(_state(env)[0])
        return np.array(positions)

    calm, hit = flight(False), flight(True)
    assert np.abs(calm - [0, 0, 1]).max() < 0.005
    assert np.linalg.norm(hit - calm, axis=1).max() > 0.02


def test_ground_effect_adds_thrust_near_the_ground_only() -> None:
    def climb(z0: float, ground_effect: bool) -> float:
        env = gym.make("droneoffline/Hover-v0", ground_effect=ground_effect)
        env.reset(seed=0)
        u = env.unwrapped
        p.resetBasePositionAndOrientation(u.drone_id, [0, 0, z0], [0, 0, 0, 1], physicsClientId=u.client_id)
        p.resetBaseVelocity(u.drone_id, [0, 0, 0], [0, 0, 0], physicsClientId=u.client_id)
        for _ in range(5):
            env.step(np.zeros(4, dtype=np.float32))
        return _state(env)[0][2] - z0

    h, t = 0.05, 5 / physics.CONTROL_HZ
    extra = physics.GROUND_EFFECT_COEFF * (physics.PROP_RADIUS / (4 * h)) ** 2  # fraction of hover thrust
    predicted = 0.5 * extra * physics.GRAVITY * t**2
    # the drone climbs out of the effect as it goes, so it gains a little less than at h
    assert climb(h, True) - climb(h, False) == pytest.approx(predicted, rel=0.2)
    assert climb(1.0, True) - climb(1.0, False) < 0.01 * predicted


def test_drag_opposes_the_velocity() -> None:
    def speed_after(drag: bool) -> float:
        env = _placed(drag=drag)
        u = env.unwrapped
        p.resetBaseVelocity(u.drone_id, [1.0, 0, 0], [0, 0, 0], physicsClientId=u.client_id)
        for _ in range(10):
            env.step(np.zeros(4, dtype=np.float32))
        return float(_state(env)[1][0])

    assert speed_after(True) < speed_after(False) - 1e-3
