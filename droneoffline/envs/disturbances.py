"""Disturbance models: one small class a kind of dynamics shift, each with its parameters.

Wind, payloads (centred and offset), motor wear and lag, sensor noise and delay. Each kind
declares its parameters (:class:`Param`, checked with one-line errors) and overrides the hooks
it needs: ``body`` (the mass properties it changes), ``reset`` (its own random generator at the
start of an episode), ``sense`` (what the observation shows). :mod:`droneoffline.envs.scenarios`
composes them into named scenarios and applies them to the physics; the tasks know nothing of
either.

Frames and units: world frame z up; body frame as in :mod:`droneoffline.envs.physics`; SI
units; one physics step is ``1 / PHYSICS_HZ`` s, one control step ``PHYSICS_STEPS_PER_CONTROL``
physics steps.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from droneoffline.envs import physics
from droneoffline.envs.observation import OBS_SCALE
from droneoffline.errors import DroneOfflineError

DT = 1.0 / physics.PHYSICS_HZ
#: The sensed part of an observation: position, quaternion, roll/pitch/yaw, linear and angular
#: velocity (the first 16 values). The last action and the time left are not sensed: the
#: controller knows them; the target minus position is computed from the sensed position.
SENSED = 16

Vec3 = tuple[float, float, float]


class ScenarioError(DroneOfflineError):
    """A scenario name, kind or parameter that the envs do not take."""


@dataclass(frozen=True)
class Param:
    """One parameter of a disturbance kind: meaning, default and the values it may take."""

    help: str
    default: float | int | Vec3
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    integer: bool = False

    @property
    def vector(self) -> bool:
        return isinstance(self.default, tuple)

    def valid(self) -> str:
        """The valid values in words: ``in (0, 2.25]``, ``an integer in 0-3``."""
        if self.integer:
            bounds = f">= {self.low:g}" if self.high == math.inf else f"in {self.low:g}-{self.high:g}"
            return f"an integer {bounds}"
        left = "(" if self.low_open else "["
        span = f"{left}{self.low:g}, {self.high:g}]" if self.high < math.inf else None
        text = f"in {span}" if span else f"{'>' if self.low_open else '>='} {self.low:g}"
        return f"3 numbers each {text}" if self.vector else text

    def check(self, kind: str, name: str, value: Any) -> Any:
        """``value`` in its JSON-free form (a float, an int, a 3-tuple), or a one-line error."""
        if self.vector:
            if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
                raise ScenarioError(f"{kind} {name} must be {self.valid()}, not {value!r}")
            return tuple(float(self._scalar(kind, name, v)) for v in value)
        return self._scalar(kind, name, value)

    def _scalar(self, kind: str, name: str, value: Any) -> float | int:
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if self.integer and not (number and float(value).is_integer()):
            raise ScenarioError(f"{kind} {name} must be {self.valid()}, not {value!r}")
        if not number or not math.isfinite(value):
            raise ScenarioError(f"{kind} {name} must be {self.valid()}, not {value!r}")
        low_ok = value > self.low if self.low_open else value >= self.low
        if not (low_ok and value <= self.high):
            raise ScenarioError(f"{kind} {name} must be {self.valid()}, not {value!r}")
        return int(value) if self.integer else float(value)


@dataclass(frozen=True)
class Body:
    """Mass (kg), principal inertia about the centre of mass (kg m^2), and the centre of mass
    in the body frame (m, from the rotor-plane centre) of the drone with what it carries."""

    mass: float = physics.MASS
    inertia: Vec3 = (physics.IXX, physics.IYY, physics.IZZ)
    com: Vec3 = (0.0, 0.0, 0.0)


class Disturbance:
    """One kind of shift; subclasses declare ``params`` and override the hooks they need."""

    kind: ClassVar[str]
    summary: ClassVar[str]
    params: ClassVar[dict[str, Param]]
    #: Whether it changes the physics (else the nominal physics runs, bit for bit).
    changes_dynamics: ClassVar[bool] = True

    def __init__(self, values: Mapping[str, Any]) -> None:
        if not isinstance(values, Mapping):
            raise ScenarioError(f"{self.kind} takes a mapping of {', '.join(self.params)}, not {values!r}")
        unknown = sorted(set(values) - set(self.params))
        if unknown:
            raise ScenarioError(
                f"{self.kind} takes {', '.join(self.params)}; not {', '.join(map(repr, unknown))}"
            )
        self.values = {
            name: p.check(self.kind, name, values.get(name, p.default)) for name, p in self.params.items()
        }

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.values.items()}

    def check_task(self, task: str, episode_steps: int) -> None:
        """Refuse a task this disturbance cannot be applied to; all can by default."""

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode; ``rng`` is this disturbance's own generator."""

    def body(self, body: Body) -> Body:
        """The drone's mass properties with this disturbance, from those without it."""
        return body


class Wind(Disturbance):
    """Air moving at a constant velocity plus gusts; it acts through the rotor drag model.

    The air velocity (world frame) is ``velocity + g(t)``; each axis of the gust ``g`` is a
    first-order Gauss-Markov (Ornstein-Uhlenbeck) process, ``dg = -g / tau dt + gust_std *
    sqrt(2 / tau) dW``, stationary with standard deviation ``gust_std`` and correlation time
    ``tau`` (a band-limited random process: its spectrum falls off above 1 / (2 pi tau) Hz).
    It is discretised exactly at every physics step, ``g <- a g + gust_std sqrt(1 - a^2) xi``
    with ``a = exp(-dt / tau)`` and ``xi`` standard normal, and drawn from its stationary law
    at reset. The force is :func:`physics.drag_force` of the rotor speeds on the velocity
    relative to the air, ``R^T (v - v_air)``: wind implies the drag model, whether or not the
    env was made with ``drag=True`` (without drag the air could not push the drone).
    """

    kind = "wind"
    summary = "constant wind plus Gauss-Markov gusts, through the rotor drag"
    params: ClassVar[dict[str, Param]] = {
        "velocity": Param("constant air velocity, world frame (m/s)", (0.0, 0.0, 0.0), -20.0, 20.0),
        "gust_std": Param("standard deviation of the gusts on each axis (m/s)", 0.0, 0.0, 20.0),
        "gust_tau": Param("correlation time of the gusts (s)", 0.5, 0.0, 100.0, low_open=True),
    }

    def __init__(self, values: Mapping[str, Any]) -> None:
        super().__init__(values)
        self.constant: Vec3 = self.values["velocity"]
        self.std = float(self.values["gust_std"])
        self.decay = math.exp(-DT / float(self.values["gust_tau"]))
        self.drive = self.std * math.sqrt(1.0 - self.decay * self.decay)
        self.gust = np.zeros(3)
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.gust = self.std * rng.standard_normal(3) if self.std > 0 else np.zeros(3)

    def advance(self) -> Vec3:
        """Move the gusts on by one physics step; the air velocity then (world frame, m/s)."""
        if self.std > 0:
            self.gust = self.decay * self.gust + self.drive * self._rng.standard_normal(3)
        c, g = self.constant, self.gust
        return (c[0] + float(g[0]), c[1] + float(g[1]), c[2] + float(g[2]))


class Payload(Disturbance):
    """A payload spread over the airframe: mass and inertia both scaled by ``scale``.

    Hover rpm scales with ``sqrt(scale)``; with the default action authority (+-5% rpm, so
    +-10% thrust) the drone cannot hold altitude above a scale of about 1.10 (minus what it
    needs to steer) or below about 0.90. The PID teacher, which has no integral term, holds
    a heavier drone below its target by a distance that grows with the extra weight, so its
    success ends much sooner (the measured range). safe-control-gym randomises the CF2X's
    mass over 0.022-0.032 kg (scale 0.81-1.19) and its inertia by about +-7%.
    """

    kind = "payload"
    summary = "mass and inertia scaled"
    params: ClassVar[dict[str, Param]] = {
        "scale": Param(
            "factor on mass and inertia (bounded by the thrust-to-weight ratio; the action authority "
            "holds altitude only to about 1.10)",
            1.0,
            0.0,
            physics.THRUST_TO_WEIGHT,
            low_open=True,
        ),
    }

    def body(self, body: Body) -> Body:
        s = float(self.values["scale"])
        ix, iy, iz = body.inertia
        return replace(body, mass=body.mass * s, inertia=(ix * s, iy * s, iz * s))


class OffsetPayload(Disturbance):
    """A point mass ``mass_fraction * 0.027`` kg fixed at ``offset`` (body frame, from the
    rotor-plane centre): it adds its weight and moves the centre of mass off the thrust axis.

    How it is modelled: the simulated body takes the total mass ``M = m + m_p`` and the
    inertia of drone and payload about their common centre of mass ``c = m_p offset / M``
    (parallel-axis terms; the diagonal only, which is exact for an offset along one body
    axis), and PyBullet's body point is taken to be that centre of mass, where gravity then
    acts with no moment. The rotors sit at ``-c`` from it, so every rotor force (thrust and
    drag, summed as F) gets the extra moment ``-c x F`` about the centre of mass
    (:func:`physics.moment_about_com`): the Newton-Euler equations about the centre of mass
    of the loaded drone. The observed position is that of the centre of mass (``c`` is a few
    millimetres) and the collision shape moves with it.
    """

    kind = "offset_payload"
    summary = "a point mass off the centre: weight plus a moment"
    params: ClassVar[dict[str, Param]] = {
        "mass_fraction": Param("payload mass over the drone's 0.027 kg", 0.0, 0.0, 1.25),
        "offset": Param(
            "payload position, body frame, from the rotor-plane centre (m)", (0.0, 0.0, 0.0), -0.1, 0.1
        ),
    }

    def __init__(self, values: Mapping[str, Any]) -> None:
        super().__init__(values)
        if sum(1 for x in self.values["offset"] if x != 0.0) > 1:
            # off one axis the inertia about the shifted centre has products the model drops
            raise ScenarioError(
                f"offset_payload offset must lie along one body axis (the model keeps the inertia's "
                f"diagonal only), not {tuple(self.values['offset'])!r}"
            )

    def body(self, body: Body) -> Body:
        m, mp = body.mass, float(self.values["mass_fraction"]) * physics.MASS
        if mp == 0.0:
            return body
        r = np.array(self.values["offset"])
        c0 = np.array(body.com)
        total = m + mp
        c = (m * c0 + mp * r) / total

        def point(mass: float, at: np.ndarray) -> np.ndarray:
            # inertia of a point mass about the axes through c: m (|d|^2 - d_i^2)
            d = at - c
            return mass * (float(d @ d) - d * d)

        inertia = np.array(body.inertia) + point(m, c0) + point(mp, r)
        return Body(total, (float(inertia[0]), float(inertia[1]), float(inertia[2])), (c[0], c[1], c[2]))


class MotorWear(Disturbance):
    """One motor's thrust and drag-torque coefficients (kf, km) scaled down by ``factor``:
    its speed follows the command as before, it pushes and twists less."""

    kind = "motor_wear"
    summary = "one motor's kf and km scaled down"
    params: ClassVar[dict[str, Param]] = {
        "motor": Param(
            "which motor (0 front-left, 1 rear-left, 2 rear-right, 3 front-right)", 0, 0, 3, integer=True
        ),
        "factor": Param("factor on that motor's kf and km", 1.0, 0.0, 1.0, low_open=True),
    }

    @property
    def gains(self) -> tuple[float, float, float, float]:
        gains = [1.0, 1.0, 1.0, 1.0]
        gains[int(self.values["motor"])] = float(self.values["factor"])
        return (gains[0], gains[1], gains[2], gains[3])


class MotorLag(Disturbance):
    """Each motor's speed follows its command through a first-order lag of time constant
    ``tau``: ``d rpm / dt = (rpm_cmd - rpm) / tau``, discretised exactly at every physics step,
    ``rpm <- rpm_cmd + (rpm - rpm_cmd) exp(-dt / tau)`` (the command holds over the step). At
    reset the motors spin at the hover speed (the speed of action 0, the last action at reset).

    Source: Eschmann, Albani and Loianno, "Data-Driven System Identification of Quadrotors
    Subject to Motor Delays" (IROS 2024, arXiv:2404.07837), model the motor speed of
    quadrotors, small ones included, as exactly this first-order lag and identify its time
    constant from flight data; small brushed motors such as the Crazyflie's are commonly
    given constants of a few tens of milliseconds. We did not take a figure from that paper:
    the range given for this kind (``droneoffline envs scenarios``) is the one measured here,
    where the PID teacher still flies every task.
    """

    kind = "motor_lag"
    summary = "first-order lag from commanded to actual motor speed"
    params: ClassVar[dict[str, Param]] = {
        "tau": Param("time constant of the motor speed (s); 0: no lag", 0.0, 0.0, 1.0),
    }

    def __init__(self, values: Mapping[str, Any]) -> None:
        super().__init__(values)
        tau = float(self.values["tau"])
        self.decay = math.exp(-DT / tau) if tau > 0 else 0.0
        self.rpm = [physics.HOVER_RPM] * 4

    def reset(self, rng: np.random.Generator) -> None:
        self.rpm = [physics.HOVER_RPM] * 4

    def advance(self, command: list[float]) -> list[float]:
        """Move the motor speeds on by one physics step towards ``command``; the new speeds."""
        a = self.decay
        self.rpm = [c + (r - c) * a for r, c in zip(self.rpm, command, strict=True)]
        return self.rpm


class SensorNoise(Disturbance):
    """Gaussian white noise on the sensed values, std ``std`` times each value's observation
    scale (``OBS_SCALE``): 0.01 is 2 cm of position, 0.03 rad of attitude, 0.03 m/s of
    velocity and 0.1 rad/s of angular velocity. The reward, success and crashes follow the
    true state; the observation is clipped to [-1, 1] as always."""

    kind = "sensor_noise"
    summary = "Gaussian noise on the sensed observation"
    changes_dynamics = False
    params: ClassVar[dict[str, Param]] = {
        "std": Param("noise std in units of each value's observation scale", 0.0, 0.0, 1.0),
    }

    def __init__(self, values: Mapping[str, Any]) -> None:
        super().__init__(values)
        self.scale = float(self.values["std"]) * OBS_SCALE[:SENSED]
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng

    def sense(self, reading: np.ndarray) -> np.ndarray:
        return reading + self.scale * self._rng.standard_normal(SENSED)


class SensorDelay(Disturbance):
    """The sensed values reach the observation ``steps`` control steps late (a buffer, filled
    with the first reading at reset); the target minus position is computed from the delayed
    position and the current target."""

    kind = "sensor_delay"
    summary = "the sensed observation delayed by whole control steps"
    changes_dynamics = False
    params: ClassVar[dict[str, Param]] = {
        "steps": Param("delay in control steps (1/48 s each)", 0, 0, math.inf, integer=True),
    }

    def __init__(self, values: Mapping[str, Any]) -> None:
        super().__init__(values)
        self.steps = int(self.values["steps"])
        self._buffer: deque[np.ndarray] = deque(maxlen=self.steps + 1)

    def check_task(self, task: str, episode_steps: int) -> None:
        if self.steps >= episode_steps:
            raise ScenarioError(
                f"sensor_delay steps must be below {task}'s episode length of {episode_steps} steps, "
                f"not {self.steps}"
            )

    def reset(self, rng: np.random.Generator) -> None:
        self._buffer.clear()

    def sense(self, reading: np.ndarray) -> np.ndarray:
        if not self._buffer:
            self._buffer.extend([reading] * (self.steps + 1))
        else:
            self._buffer.append(reading)
        return self._buffer[0]


#: Every kind, in the order they compose (a payload's body before an offset one's, noise on a
#: reading before its delay); a kind's place also keys its random stream.
KINDS: dict[str, type[Disturbance]] = {
    cls.kind: cls for cls in (Wind, Payload, OffsetPayload, MotorWear, MotorLag, SensorNoise, SensorDelay)
}
