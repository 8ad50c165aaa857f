"""The dynamics-shift scenarios against the physics they state, and the nominal env unchanged."""

from __future__ import annotations

import hashlib
import json
import math
import pickle

import gymnasium as gym
import numpy as np
import pybullet as p
import pytest

from droneoffline import envs
from droneoffline.envs import disturbances, physics, scenarios
from droneoffline.envs.scenarios import SCENARIOS, ScenarioError
from droneoffline.errors import DroneOfflineError
from droneoffline.teachers import make_teacher

DT = 1.0 / physics.PHYSICS_HZ
SUBSTEPS = physics.PHYSICS_STEPS_PER_CONTROL
#: sum over the four rotors of their angular speed at hover (rad/s): 4 * 2 pi * 14468.6 / 60
OMEGA_SUM_AT_HOVER = 4 * 2 * math.pi * physics.HOVER_RPM / 60


def _episode_hash(task: str, seed: int = 11, **kwargs: object) -> str:
    """sha256 of one seeded pid:std=0.1 episode's observations and rewards."""
    env = envs.make(task, **kwargs)
    teacher = make_teacher("pid:std=0.1")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    digest = hashlib.sha256(obs.tobytes())
    done = False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(teacher.act(obs, rng=rng))
        digest.update(obs.tobytes())
        digest.update(np.float64(reward).tobytes())
        done = terminated or truncated
    env.close()
    return digest.hexdigest()


# Recorded from the code before scenarios existed (the same function, same seeds).
NOMINAL_HASHES = [
    ("takeoff", 11, {}, "bb18de8d01bfd522fd9a7ed184659ed0ea0df47dc07237ac1a6948e63f142bea"),
    ("hover", 11, {}, "4246552060a611fcadd2edf533b7e9a73888a97c71364ba49642b03ce1471b8f"),
    ("zigzag", 11, {}, "33e2d131b761e10937d0b772bdd9a9a0a7083b1ba4af53b5bebaa5411a54e55c"),
    ("flythrugate", 11, {}, "7b2f9acef5373d8f0177893acde179c2fbdf5b03b863b57f3df9c4b83f14d5e4"),
    ("hover_downfall", 0, {}, "df8e13d6e3384c6981f9cab69530f8decd669b2f5abccb36bb5557fd3b8fc8a6"),
    ("hover", 11, {"drag": True}, "cb0a265fa4af31af04b526de93a1ea17f9a4bdc0193001eee49bd39cc631096e"),
    (
        "takeoff",
        11,
        {"drag": True, "ground_effect": True},
        "29e913b08fc6c41fc55578dc772383aff581ffaee237f431137dff2b968c25e3",
    ),
]


@pytest.mark.parametrize(("task", "seed", "kwargs", "digest"), NOMINAL_HASHES)
def test_without_a_scenario_every_episode_is_bit_for_bit_the_one_before_scenarios(
    task: str, seed: int, kwargs: dict[str, object], digest: str
) -> None:
    assert _episode_hash(task, seed, scenario=None, **kwargs) == digest
    assert _episode_hash(task, seed, **kwargs) == digest


def test_the_registered_spec_has_no_scenario_and_make_records_one_minari_can_rebuild() -> None:
    for env_id in envs.ENV_IDS.values():
        assert "scenario" not in gym.spec(env_id).kwargs
    for given in ("wind-gusts", ["payload", "motor-lag"], {"motor_lag": {"tau": 0.02}}):
        env = gym.make("droneoffline/Hover-v0", scenario=given)
        assert env.spec is not None and env.spec.kwargs["scenario"] == given
        json.dumps(env.spec.kwargs)
        rebuilt = gym.make(gym.envs.registration.EnvSpec.from_json(env.spec.to_json()))
        assert rebuilt.unwrapped.scenario.to_json() == env.unwrapped.scenario.to_json()
        a, b = env.reset(seed=4)[0], rebuilt.reset(seed=4)[0]
        for _ in range(20):
            a = env.step(np.full(4, 0.2, dtype=np.float32))[0]
            b = rebuilt.step(np.full(4, 0.2, dtype=np.float32))[0]
        np.testing.assert_array_equal(a, b)


def _placed(scenario: object = None, yaw: float = 0.0, **kwargs: object) -> gym.Env:
    """A Hover env with the drone level (or yawed), at rest at (0, 0, 1)."""
    env = gym.make("droneoffline/Hover-v0", scenario=scenario, **kwargs)
    env.reset(seed=0)
    u = env.unwrapped
    quat = p.getQuaternionFromEuler([0, 0, yaw])
    p.resetBasePositionAndOrientation(u.drone_id, [0, 0, 1], quat, physicsClientId=u.client_id)
    p.resetBaseVelocity(u.drone_id, [0, 0, 0], [0, 0, 0], physicsClientId=u.client_id)
    return env


def _velocities(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    u = env.unwrapped
    vel, angvel = p.getBaseVelocity(u.drone_id, physicsClientId=u.client_id)
    return np.array(vel), np.array(angvel)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.0])
def test_a_constant_wind_pushes_a_still_drone_with_the_force_of_the_drag_model(yaw: float) -> None:
    wind = np.array([1.0, -0.5, 0.3])
    env = _placed({"wind": {"velocity": wind.tolist()}}, yaw=yaw)
    env.step(np.zeros(4, dtype=np.float32))  # hover rpm: thrust equals weight
    # Drag on the velocity relative to the air, by hand: F = k * sum(omega) * (w - v), k = 9.1785e-7
    # (x, y) and 10.311e-7 (z) N s^2 / m; from rest: F = (5.563e-3, -2.781e-3, 1.875e-3) N.
    k = np.array([9.1785e-7, 9.1785e-7, 10.311e-7]) * OMEGA_SUM_AT_HOVER
    assert k[0] * 1.0 == pytest.approx(5.5627e-3, rel=1e-4)
    # Bullet integrates v <- v + dt F(v) / m (the force read at the start of each physics step)
    v = np.zeros(3)
    for _ in range(SUBSTEPS):
        v = v + DT * k * (wind - v) / physics.MASS
    vel, angvel = _velocities(env)
    np.testing.assert_allclose(vel, v, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(angvel, 0.0, atol=1e-9)


def test_wind_without_the_drag_flag_still_acts_through_drag_and_adds_to_it() -> None:
    still = _placed({"wind": {"velocity": [1.0, 0.0, 0.0]}})
    dragged = _placed({"wind": {"velocity": [1.0, 0.0, 0.0]}}, drag=True)
    for env in (still, dragged):
        env.step(np.zeros(4, dtype=np.float32))
    np.testing.assert_array_equal(_velocities(still)[0], _velocities(dragged)[0])
    assert _velocities(still)[0][0] > 1e-3


@pytest.mark.parametrize("scale", [0.98, 1.02])
def test_a_mass_scaled_by_s_needs_hover_rpm_scaled_by_sqrt_s(scale: float) -> None:
    # the teacher's steady-state command holds the heavier drone: its rms rpm is where thrust
    # equals the new weight, HOVER_RPM * sqrt(s)
    env = gym.make("droneoffline/Hover-v0", scenario={"payload": {"scale": scale}})
    teacher = make_teacher("pid:std=0")
    obs, _ = env.reset(seed=3)
    commands = []
    for _ in range(env.spec.max_episode_steps):
        action = teacher.act(obs, deterministic=True)
        commands.append(action)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    last_second = np.array(commands[-physics.CONTROL_HZ :], dtype=np.float64)
    rpm = physics.HOVER_RPM * (1 + 0.05 * last_second)
    rms = math.sqrt(float(np.mean(rpm**2)))
    assert rms == pytest.approx(physics.HOVER_RPM * math.sqrt(scale), rel=5e-4)  # sqrt(s) is 1% away
    assert abs(_velocities(env)[0][2]) < 0.01  # settled (below the target, the teacher has no integral)


@pytest.mark.parametrize("scale", [0.97, 1.05])
def test_thrust_equals_the_scaled_weight_at_sqrt_s_times_hover_rpm(scale: float) -> None:
    held = _placed({"payload": {"scale": scale}})
    nominal_rpm = _placed({"payload": {"scale": scale}})
    action = np.full(4, (math.sqrt(scale) - 1) / 0.05, dtype=np.float32)
    t = 1.0
    for _ in range(int(t * physics.CONTROL_HZ)):
        held.step(action)
        nominal_rpm.step(np.zeros(4, dtype=np.float32))
    assert abs(_velocities(held)[0][2]) < 2e-5  # float32 actions: sqrt(s) to 1e-7
    # at the nominal hover rpm it falls (or rises) with a = g (1 / s - 1)
    assert _velocities(nominal_rpm)[0][2] == pytest.approx(physics.GRAVITY * (1 / scale - 1) * t, rel=1e-3)


def test_an_offset_payload_adds_its_weight_and_the_moment_of_the_shifted_centre_of_mass() -> None:
    fraction, offset = 0.04, 0.01  # 1.08 g at 1 cm in front of the centre
    env = _placed({"offset_payload": {"mass_fraction": fraction, "offset": [offset, 0.0, 0.0]}})
    env.step(np.zeros(4, dtype=np.float32))
    m, mp = physics.MASS, fraction * physics.MASS
    total = m + mp
    c = mp * offset / total  # the centre of mass moves 0.38 mm forward
    iyy = physics.IYY + m * c**2 + mp * (offset - c) ** 2
    thrust = 4 * physics.KF * physics.HOVER_RPM**2  # the old weight
    # the thrust acts c behind the centre of mass: the nose goes down (positive pitch rate)
    vel, angvel = _velocities(env)
    assert angvel[1] == pytest.approx(c * thrust / iyy * SUBSTEPS * DT, rel=1e-3)
    assert vel[2] == pytest.approx((thrust / total - physics.GRAVITY) * SUBSTEPS * DT, rel=1e-3)
    assert abs(angvel[0]) < 1e-9 and abs(angvel[2]) < 1e-9


def test_an_offset_payload_to_the_left_drops_the_left_side() -> None:
    fraction, offset = 0.04, 0.01  # 1.08 g at 1 cm to the left (+y)
    env = _placed({"offset_payload": {"mass_fraction": fraction, "offset": [0.0, offset, 0.0]}})
    env.step(np.zeros(4, dtype=np.float32))
    m, mp = physics.MASS, fraction * physics.MASS
    c = mp * offset / (m + mp)
    ixx = physics.IXX + m * c**2 + mp * (offset - c) ** 2
    thrust = 4 * physics.KF * physics.HOVER_RPM**2
    # the thrust acts c to the right of the centre of mass: a negative roll rate, left side down
    _, angvel = _velocities(env)
    assert angvel[0] == pytest.approx(-c * thrust / ixx * SUBSTEPS * DT, rel=1e-3)
    assert abs(angvel[1]) < 1e-9 and abs(angvel[2]) < 1e-9


def test_a_worn_motor_pushes_and_twists_less() -> None:
    factor = 0.9
    env = _placed({"motor_wear": {"motor": 0, "factor": factor}})
    env.step(np.zeros(4, dtype=np.float32))
    loss = (1 - factor) * physics.KF * physics.HOVER_RPM**2  # motor 0's missing thrust
    yaw_loss = (1 - factor) * physics.KM * physics.HOVER_RPM**2
    t = SUBSTEPS * DT
    _, angvel = _velocities(env)
    # motor 0 sits at (+d, +d) and yaws +z: losing thrust there rolls left side down and
    # pitches nose down (a positive pitch rate); losing its drag torque yaws the drone by -z
    assert angvel[0] == pytest.approx(-physics.PROP_OFFSET * loss / physics.IXX * t, rel=1e-2)
    assert angvel[1] == pytest.approx(physics.PROP_OFFSET * loss / physics.IYY * t, rel=1e-2)
    assert angvel[2] == pytest.approx(-yaw_loss / physics.IZZ * t, rel=1e-2)


def test_a_payload_scales_the_inertia_the_same_torque_turns() -> None:
    # a worn motor's known torque on a drone whose mass and inertia are scaled by s: the angular
    # rates after one control step are the nominal inertia's over s
    factor, s = 0.9, 1.02
    env = _placed({"payload": {"scale": s}, "motor_wear": {"motor": 0, "factor": factor}})
    env.step(np.zeros(4, dtype=np.float32))
    loss = (1 - factor) * physics.KF * physics.HOVER_RPM**2
    yaw_loss = (1 - factor) * physics.KM * physics.HOVER_RPM**2
    t = SUBSTEPS * DT
    _, angvel = _velocities(env)
    assert angvel[0] == pytest.approx(-physics.PROP_OFFSET * loss / (s * physics.IXX) * t, rel=2e-3)
    assert angvel[1] == pytest.approx(physics.PROP_OFFSET * loss / (s * physics.IYY) * t, rel=2e-3)
    assert angvel[2] == pytest.approx(-yaw_loss / (s * physics.IZZ) * t, rel=2e-3)


def test_motor_lag_step_response_reaches_63_percent_at_its_time_constant() -> None:
    tau = 10 * DT  # two control steps
    env = _placed({"motor_lag": {"tau": tau}})
    scenario = env.unwrapped.scenario
    step = 0.05 * physics.HOVER_RPM  # action 1: 5% above hover
    env.step(np.ones(4, dtype=np.float32))
    assert (scenario.motor_rpm[0] - physics.HOVER_RPM) / step == pytest.approx(1 - math.exp(-0.5), abs=1e-9)
    env.step(np.ones(4, dtype=np.float32))
    rise = (np.array(scenario.motor_rpm) - physics.HOVER_RPM) / step
    np.testing.assert_allclose(rise, 1 - math.exp(-1), atol=1e-9)  # 63.2% at t = tau
    # and the climb follows the lagged thrust: v = sum dt (4 kf rpm(t)^2 / m - g)
    rpm = [physics.HOVER_RPM + step * (1 - math.exp(-n * DT / tau)) for n in range(1, 2 * SUBSTEPS + 1)]
    v = sum(DT * (4 * physics.KF * r * r / physics.MASS - physics.GRAVITY) for r in rpm)
    assert _velocities(env)[0][2] == pytest.approx(v, rel=1e-6)
    unlagged = (
        2
        * SUBSTEPS
        * DT
        * (4 * physics.KF * (physics.HOVER_RPM + step) ** 2 / physics.MASS - physics.GRAVITY)
    )
    assert v < 0.7 * unlagged


def _flight(scenario: object, seed: int = 5, steps: int = 80) -> tuple[np.ndarray, np.ndarray]:
    env = gym.make("droneoffline/Hover-v0", scenario=scenario)
    actions = np.random.default_rng(123).uniform(-0.3, 0.3, (steps, 4)).astype(np.float32)
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for a in actions:
        obs, reward, terminated, _, _ = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        assert not terminated
    return np.array(observations), np.array(rewards)


@pytest.mark.parametrize("k", [1, 3])
def test_a_delay_of_k_steps_shifts_the_sensed_observations_by_exactly_k(k: int) -> None:
    nominal, nominal_rewards = _flight(None)
    delayed, rewards = _flight({"sensor_delay": {"steps": k}})
    earlier = np.concatenate([np.repeat(nominal[:1], k, axis=0), nominal[:-k]])
    sensed = np.r_[0:16, 20:23]  # kinematics, and target minus position (Hover's target is fixed)
    np.testing.assert_array_equal(delayed[:, sensed], earlier[:, sensed])
    np.testing.assert_array_equal(delayed[:, 16:20], nominal[:, 16:20])  # own last action: not delayed
    np.testing.assert_array_equal(delayed[:, 23], nominal[:, 23])  # the clock: not delayed
    np.testing.assert_array_equal(rewards, nominal_rewards)  # the physics is the nominal one


def test_sensor_noise_has_the_stated_std_and_leaves_the_flight_alone() -> None:
    std = 0.01
    nominal, nominal_rewards = _flight(None)
    noisy, rewards = _flight({"sensor_noise": {"std": std}})
    np.testing.assert_array_equal(rewards, nominal_rewards)
    # every sensed value, in units of its observation scale (none near the clipping bounds)
    error = (noisy - nominal)[:, :16]
    assert error.std() == pytest.approx(std, rel=0.1)
    assert np.abs(error.mean(axis=0)).max() < 4 * std / math.sqrt(len(error))
    np.testing.assert_array_equal(noisy[:, 16:20], nominal[:, 16:20])


def _gusts(env: gym.Env, seed: int, steps: int = 60) -> np.ndarray:
    env.reset(seed=seed)
    air = []
    for _ in range(steps):
        env.step(np.zeros(4, dtype=np.float32))
        air.append(env.unwrapped.scenario.air_velocity)
    return np.array(air)


def test_the_same_seed_gives_the_same_gusts_and_another_seed_others() -> None:
    env = gym.make("droneoffline/Hover-v0", scenario="wind-gusts")
    first, other, again = _gusts(env, 1), _gusts(env, 2), _gusts(env, 1)
    fresh = _gusts(gym.make("droneoffline/Hover-v0", scenario="wind-gusts"), 1)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)
    assert np.abs(first - other).max() > 0.1
    # the scenario's draws leave the env's own stream alone: the start is the nominal one
    nominal = gym.make("droneoffline/Hover-v0")
    np.testing.assert_array_equal(env.reset(seed=9)[0], nominal.reset(seed=9)[0])
    # composed with another kind, the gusts stay the same
    both = _gusts(gym.make("droneoffline/Hover-v0", scenario=["wind-gusts", "sensor-noise"]), 1)
    np.testing.assert_array_equal(first, both)


def test_gusts_are_the_gauss_markov_process_they_claim_to_be() -> None:
    std, tau = 0.5, 0.25
    wind = disturbances.Wind({"gust_std": std, "gust_tau": tau})
    wind.reset(np.random.default_rng(0))
    g = np.array([wind.advance()[0] for _ in range(400_000)])
    assert g.std() == pytest.approx(std, rel=0.03)
    assert np.corrcoef(g[:-1], g[1:])[0, 1] == pytest.approx(math.exp(-DT / tau), abs=1e-3)
    lag = round(tau / DT)  # correlation e^-1 one correlation time apart
    assert np.corrcoef(g[:-lag], g[lag:])[0, 1] == pytest.approx(math.exp(-1), abs=0.03)


def test_each_gust_axis_starts_stationary_with_its_std_and_apart_from_the_others() -> None:
    std, tau = 0.4, 0.5
    starts = []
    for seed in range(4000):
        wind = disturbances.Wind({"gust_std": std, "gust_tau": tau})
        wind.reset(np.random.default_rng(seed))
        starts.append(wind.advance())
    g = np.array(starts)  # [episodes, 3]: the first step of each, a step from the start
    np.testing.assert_allclose(g.std(axis=0), std, rtol=0.05)
    np.testing.assert_allclose(g.mean(axis=0), 0.0, atol=4 * std / math.sqrt(len(g)))
    corr = np.corrcoef(g.T)
    assert np.abs(corr[np.triu_indices(3, 1)]).max() < 0.06  # three processes, not one


def test_an_offset_payload_off_one_axis_is_refused() -> None:
    with pytest.raises(disturbances.ScenarioError, match="must lie along one body axis"):
        disturbances.OffsetPayload({"mass_fraction": 0.5, "offset": (0.01, 0.01, 0.0)})
    disturbances.OffsetPayload({"mass_fraction": 0.5, "offset": (0.0, -0.01, 0.0)})  # one axis: taken


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_named_scenario_changes_the_teachers_flight(name: str) -> None:
    def positions(scenario: object) -> np.ndarray:
        env = gym.make("droneoffline/Hover-v0", scenario=scenario)
        teacher = make_teacher("pid")
        obs, _ = env.reset(seed=2)
        out = []
        for _ in range(60):
            obs = env.step(teacher.act(obs, deterministic=True))[0]
            out.append(env.unwrapped.position)
        return np.array(out)

    nominal, shifted = positions(None), positions(name)
    assert np.abs(nominal - shifted).max() > 1e-4
    np.testing.assert_array_equal(shifted, positions(name))  # and flies it the same again


@pytest.mark.parametrize("env_id", list(envs.ENV_IDS.values()))
def test_every_task_in_every_kind_at_once_passes_the_gymnasium_env_checker(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env  # noqa: PLC0415  (only here)

    env = gym.make(env_id, scenario=list(SCENARIOS)[1:])  # all but wind-constant: one wind each
    check_env(env.unwrapped)
    env.close()


def test_a_pickled_env_keeps_its_scenario() -> None:
    env = gym.make("droneoffline/HoverDownfall-v0", scenario="wind-gusts", drop_interval=None)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.unwrapped.scenario.to_json() == env.unwrapped.scenario.to_json()
    np.testing.assert_array_equal(_gusts(env, 3, 10), _gusts(clone, 3, 10))


@pytest.mark.parametrize(
    ("scenario", "message"),
    [
        ("windy", r"unknown scenario 'windy'; valid: wind-constant, wind-gusts, payload"),
        ("payload+windy", r"unknown scenario 'windy'"),
        ({"gust": {}}, r"unknown scenario kind 'gust'; valid: wind, payload, offset_payload"),
        ({"payload": {"scale": -1.0}}, r"payload scale must be in \(0, 2.25\], not -1"),
        ({"payload": {"scale": "heavy"}}, r"payload scale must be"),
        ({"motor_wear": {"motor": 4, "factor": 0.9}}, r"motor_wear motor must be an integer in 0-3, not 4"),
        ({"motor_wear": {"factor": 1.2}}, r"motor_wear factor must be in \(0, 1\]"),
        ({"motor_lag": {"tau": -0.01}}, r"motor_lag tau must be in \[0, 1\]"),
        ({"sensor_delay": {"steps": 240}}, r"below Hover's episode length of 240 steps, not 240"),
        ({"sensor_delay": {"steps": 1.5}}, r"sensor_delay steps must be an integer >= 0"),
        ({"sensor_noise": {"std": math.nan}}, r"sensor_noise std must be in \[0, 1\]"),
        ({"wind": {"speed": 1.0}}, r"wind takes velocity, gust_std, gust_tau; not 'speed'"),
        ({"wind": {"velocity": [1.0, 0.0]}}, r"wind velocity must be 3 numbers each in \[-20, 20\]"),
        (["wind-gusts", "wind-constant"], r"both set wind"),
        (3, r"a scenario is a name, a list of names or a mapping"),
    ],
)
def test_bad_scenarios_are_refused_in_one_line_naming_what_is_valid(scenario: object, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as caught:
        gym.make("droneoffline/Hover-v0", scenario=scenario)
    assert isinstance(caught.value, DroneOfflineError) and "\n" not in str(caught.value)


def test_a_delay_a_short_task_cannot_take_is_refused_where_a_long_one_takes_it() -> None:
    gym.make("droneoffline/ZigZag-v0", scenario={"sensor_delay": {"steps": 300}}).close()
    with pytest.raises(ScenarioError, match="FlyThruGate's episode length of 288"):
        gym.make("droneoffline/FlyThruGate-v0", scenario={"sensor_delay": {"steps": 300}})


def test_the_command_line_form_of_a_scenario() -> None:
    assert scenarios.scenario_from_text("wind-gusts") == "wind-gusts"
    assert scenarios.scenario_from_text('{"motor_lag": {"tau": 0.05}}') == {"motor_lag": {"tau": 0.05}}
    with pytest.raises(ScenarioError, match="not a JSON object"):
        scenarios.scenario_from_text("{motor_lag")


def test_named_scenarios_sit_inside_their_measured_ranges() -> None:
    from droneoffline.teachers.scenario_check import LADDERS  # noqa: PLC0415  (the teachers' stage, only here)

    measured = scenarios.references()
    assert set(measured["references"]) == set(SCENARIOS)
    for name in SCENARIOS:
        ladder, span = LADDERS[name], measured["ranges"][name]
        low, high = sorted((ladder.nominal, span["end"]))
        assert low < ladder.severity() < high or ladder.severity() == span["middle"], name
        # within half a ladder step of the middle
        steps = np.diff((ladder.nominal, *ladder.values))
        assert abs(ladder.severity() - span["middle"]) <= np.abs(steps).max() / 2, name
        assert measured["references"][name]["scenario"] == scenarios.Scenario(name).to_json()
