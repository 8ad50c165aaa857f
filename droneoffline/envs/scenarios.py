"""Dynamics-shift scenarios: named compositions of disturbances, applied to the physics.

The disturbance kinds (wind, payloads, motor wear and lag, sensor delay and noise) live in
:mod:`droneoffline.envs.disturbances`; here they are composed by configuration (as
safe-control-gym's disturbances are) and applied at each physics and control step; the tasks
know nothing of them. An env takes ``scenario=`` a registered name (``"wind-gusts"``), a list
of names, or a mapping of kinds to parameters (``{"wind": {"gust_std": 0.5}, "motor_lag":
{"tau": 0.03}}``); without one it is the nominal env, bit for bit. A scenario draws its
randomness (gusts, sensor noise) from generators of its own, seeded from the env's reset seed,
so the env's own random stream (its start states, its ducks) is the nominal one and a scenario
episode starts where the nominal episode of the same seed starts.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

from droneoffline.envs import physics
from droneoffline.envs.disturbances import (
    KINDS,
    SENSED,
    Body,
    MotorLag,
    MotorWear,
    ScenarioError,
    SensorDelay,
    SensorNoise,
    Vec3,
    Wind,
)

__all__ = ["KINDS", "SCENARIOS", "SENSED", "Scenario", "ScenarioError", "ScenarioSpec"]

#: Key of the scenarios' random streams, apart from the env's own (``np_random``).
STREAM = 0x5CE7A810
REFERENCES_FILE = "scenario_references.json"

#: The named scenarios, each at the middle of its kind's measured range (the range from
#: nominal to where the PID teacher's success falls below 90% of its nominal one on some
#: task; ``droneoffline envs scenarios`` shows them, from ``scenario_references.json``).
SCENARIOS: dict[str, dict[str, dict[str, Any]]] = {
    "wind-constant": {"wind": {"velocity": [0.625, 0.0, 0.0]}},
    "wind-gusts": {"wind": {"gust_std": 0.25, "gust_tau": 0.5}},
    "payload": {"payload": {"scale": 1.0125}},
    "offset-payload": {"offset_payload": {"mass_fraction": 0.01, "offset": [0.0075, 0.0, 0.0]}},
    "motor-wear": {"motor_wear": {"motor": 0, "factor": 0.995}},
    "motor-lag": {"motor_lag": {"tau": 0.03}},
    "sensor-delay": {"sensor_delay": {"steps": 1}},
    "sensor-noise": {"sensor_noise": {"std": 0.01}},
}

ScenarioSpec = str | Sequence[str] | Mapping[str, Mapping[str, Any]]


def _kind_values(spec: ScenarioSpec) -> tuple[str, dict[str, Any]]:
    """The label and the kind -> parameters mapping of a spec, or a one-line error."""
    valid = f"valid: {', '.join(SCENARIOS)}, names joined by '+', or a mapping of kinds ({', '.join(KINDS)})"
    if isinstance(spec, str):
        names = spec.split("+") if "+" in spec else [spec]
    elif isinstance(spec, Mapping):
        unknown = [k for k in spec if k not in KINDS]
        if unknown:
            raise ScenarioError(f"unknown scenario kind {unknown[0]!r}; valid: {', '.join(KINDS)}")
        return "custom", dict(spec)
    elif isinstance(spec, Sequence) and spec and all(isinstance(n, str) for n in spec):
        names = list(spec)
    else:
        raise ScenarioError(f"a scenario is a name, a list of names or a mapping, not {spec!r}; {valid}")
    merged: dict[str, Any] = {}
    owner: dict[str, str] = {}
    for name in names:
        if name not in SCENARIOS:
            raise ScenarioError(f"unknown scenario {name!r}; {valid}")
        for kind, values in SCENARIOS[name].items():
            if kind in merged:
                raise ScenarioError(
                    f"scenarios {owner[kind]!r} and {name!r} both set {kind}: "
                    "give one mapping of its parameters"
                )
            merged[kind], owner[kind] = values, name
    return "+".join(names), merged


class Scenario:
    """Disturbances composed: what the env asks of them at each physics and control step."""

    def __init__(self, spec: ScenarioSpec) -> None:
        self.label, values = _kind_values(spec)
        self.parts = [KINDS[kind](values[kind]) for kind in KINDS if kind in values]
        self._rngs: list[np.random.Generator | None] = [None] * len(self.parts)
        by_kind = {type(d).kind: d for d in self.parts}
        self.wind = by_kind.get("wind")
        self.lag = by_kind.get("motor_lag")
        wear = by_kind.get("motor_wear")
        self.gains = wear.gains if isinstance(wear, MotorWear) else (1.0, 1.0, 1.0, 1.0)
        self.sensors = [d for d in self.parts if isinstance(d, SensorNoise | SensorDelay)]
        self.changes_dynamics = any(d.changes_dynamics for d in self.parts)
        body = Body()
        for part in self.parts:
            body = part.body(body)
        self.body = body
        self._air: Vec3 = (0.0, 0.0, 0.0)
        self._rpm: list[float] = [physics.HOVER_RPM] * 4

    def to_json(self) -> dict[str, dict[str, Any]]:
        """Every kind's parameters, defaults filled in: what ``Scenario`` takes back."""
        return {type(d).kind: d.to_json() for d in self.parts}

    def check_task(self, task: str, episode_steps: int) -> None:
        for part in self.parts:
            part.check_task(task, episode_steps)

    def reset(self, seed: int | None) -> None:
        """Start an episode: each disturbance's generator seeded from ``seed`` (its own stream:
        composing kinds changes none of theirs), or, without a seed, continued."""
        for i, part in enumerate(self.parts):
            rng = self._rngs[i]
            if seed is not None or rng is None:
                index = list(KINDS).index(type(part).kind)
                rng = np.random.default_rng([seed, STREAM, index] if seed is not None else None)
                self._rngs[i] = rng
            part.reset(rng)
        self._air = (0.0, 0.0, 0.0)
        if isinstance(self.wind, Wind):
            c, g = self.wind.constant, self.wind.gust
            self._air = (c[0] + float(g[0]), c[1] + float(g[1]), c[2] + float(g[2]))
        self._rpm = [physics.HOVER_RPM] * 4

    def wrench(
        self,
        command: list[float],
        position: Sequence[float],
        rot: Sequence[float],
        velocity: Sequence[float],
        *,
        ground_effect: bool,
        drag: bool,
    ) -> tuple[Vec3, Vec3]:
        """Body-frame force and torque of the rotors over the next physics step (call it once
        a physics step: it moves the gusts and the motor speeds on), from the commanded rpm,
        the position, rotation matrix (PyBullet's, row-major) and world-frame velocity."""
        rpm = self.lag.advance(command) if isinstance(self.lag, MotorLag) else command
        self._rpm = rpm
        gains = self.gains
        squares = [r * r for r in rpm]
        thrusts = [physics.KF * g * s for g, s in zip(gains, squares, strict=True)]
        if ground_effect:
            heights = [position[2] + rot[6] * x + rot[7] * y for x, y in physics.MOTOR_XY]
            extra = physics.ground_effect_thrust(rpm, heights)
            thrusts = [f + g * e for f, g, e in zip(thrusts, gains, extra, strict=True)]
        yaw = [physics.KM * g * s for g, s in zip(gains, squares, strict=True)]
        w = physics.motor_wrench(thrusts, yaw)
        force: Vec3 = (0.0, 0.0, w.thrust)
        if drag or self.wind is not None:
            air = self.wind.advance() if isinstance(self.wind, Wind) else (0.0, 0.0, 0.0)
            self._air = air
            relative = (velocity[0] - air[0], velocity[1] - air[1], velocity[2] - air[2])
            d = physics.drag_force(rpm, physics.world_to_body(rot, relative))
            force = (d[0], d[1], w.thrust + d[2])
        torque: Vec3 = (w.torque_x, w.torque_y, w.torque_z)
        if self.body.com != (0.0, 0.0, 0.0):
            m = physics.moment_about_com(self.body.com, force)
            torque = (torque[0] + m[0], torque[1] + m[1], torque[2] + m[2])
        return force, torque

    def sense(self, reading: list[float]) -> list[float]:
        """The sensed values the observation shows, from the true ones (``SENSED`` floats)."""
        out = np.asarray(reading, dtype=np.float64)
        for sensor in self.sensors:
            out = sensor.sense(out)
        return out.tolist()

    @property
    def air_velocity(self) -> Vec3:
        """The air velocity of the last physics step (world frame, m/s)."""
        return self._air

    @property
    def motor_rpm(self) -> list[float]:
        """The motor speeds of the last physics step (rpm)."""
        return list(self._rpm)


def make_scenario(spec: ScenarioSpec | None) -> Scenario | None:
    """The scenario a spec names (None: none, the nominal env), or a :class:`ScenarioError`."""
    return None if spec is None else Scenario(spec)


def scenario_from_text(text: str) -> str | dict[str, Any]:
    """The command line's form of a scenario: a name, names joined by '+', or a JSON object
    of kinds to parameters (``'{"motor_lag": {"tau": 0.05}}'``); checked here."""
    text = text.strip()
    spec: str | dict[str, Any] = text
    if text.startswith("{"):
        try:
            spec = json.loads(text)
        except json.JSONDecodeError as err:
            raise ScenarioError(f"scenario {text!r} is not a JSON object: {err}") from None
    Scenario(spec)
    return spec


def scenario_reference(task: str, scenario: str) -> tuple[float, float]:
    """The random policy's and the PID expert's mean returns on ``task`` (a task name) flown in
    the named ``scenario``, as ``envs scenarios --measure`` measured them; a scenario without
    them: a one-line :class:`ScenarioError`."""
    measured = references().get("references", {})
    scores = measured.get(scenario, {}).get("tasks", {}).get(task)
    if scores is None:
        raise ScenarioError(
            f"scenario {scenario!r} has no measured reference scores on {task} "
            f"(measured: {', '.join(measured) or 'none'}); a score in a scenario needs a named one"
        )
    return float(scores["ref_min_score"]), float(scores["ref_max_score"])


@cache
def references() -> dict[str, Any]:
    """The measured ranges and reference scores shipped beside this module ({} if absent)."""
    path = resources.files("droneoffline.envs") / REFERENCES_FILE
    if not path.is_file():
        return {}
    return json.loads(path.read_text())
