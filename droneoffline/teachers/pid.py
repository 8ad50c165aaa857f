"""A privileged cascaded PID teacher that reads position, attitude and target from the observation."""

from __future__ import annotations

import math

import numpy as np

from droneoffline.envs import physics
from droneoffline.envs.observation import KIN_DIM, OBS_SCALE
from droneoffline.teachers.base import GaussianTeacher, as_batch

# Observation slices of the "kin" layout (see droneoffline.envs.observation).
_RPY = slice(7, 10)
_VEL = slice(10, 13)
_ANGVEL = slice(13, 16)
_DELTA = slice(20, 23)


class PIDTeacher(GaussianTeacher):
    """Position -> velocity -> acceleration -> attitude -> torque, mixed to four motors.

    Stateless (no integral term): the action of hovering in place is exactly zero, so there
    is no steady-state bias to integrate away, and a batch of unrelated observations can be
    evaluated in one vectorised call, as ADV-CQL needs. Angular velocity is the world-frame
    one of the observation, which equals the body rates to first order at the small tilts
    the controller keeps.
    """

    def __init__(self, std: float = 0.1, action_scale: float = 0.05) -> None:
        if not (math.isfinite(std) and std >= 0.0):
            raise ValueError(f"std must be a finite number >= 0, got {std}")
        if not 0.0 < action_scale <= 1.0:
            raise ValueError(f"action_scale must be in (0, 1], got {action_scale}")
        self.std = float(std)
        self.action_scale = float(action_scale)
        self.spec = f"pid:std={self.std:g}" + (
            f",action_scale={self.action_scale:g}" if self.action_scale != 0.05 else ""
        )
        # gains
        self.kp_pos = np.array([1.4, 1.4, 1.6])
        self.max_vel = np.array([0.9, 0.9, 0.9])
        self.kp_vel = np.array([2.2, 2.2, 2.5])
        self.max_acc = np.array([2.5, 2.5, 0.9])
        self.max_tilt = 0.35
        self.kp_att = np.array([140.0, 140.0, 12.0])
        self.kd_att = np.array([16.0, 16.0, 4.0])
        self._inertia = np.array([physics.IXX, physics.IYY, physics.IZZ])

    def distribution(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, _ = as_batch(obs, KIN_DIM)
        rpy = x[:, _RPY] * OBS_SCALE[_RPY]
        vel = x[:, _VEL] * OBS_SCALE[_VEL]
        angvel = x[:, _ANGVEL] * OBS_SCALE[_ANGVEL]
        delta = x[:, _DELTA] * OBS_SCALE[_DELTA]

        v_des = np.clip(self.kp_pos * delta, -self.max_vel, self.max_vel)
        acc = np.clip(self.kp_vel * (v_des - vel), -self.max_acc, self.max_acc)

        g = physics.GRAVITY
        yaw = rpy[:, 2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        up = g + acc[:, 2]
        pitch_des = np.clip(np.arctan2(acc[:, 0] * cy + acc[:, 1] * sy, up), -self.max_tilt, self.max_tilt)
        roll_des = np.clip(np.arctan2(acc[:, 0] * sy - acc[:, 1] * cy, up), -self.max_tilt, self.max_tilt)
        tilt = np.cos(rpy[:, 0]) * np.cos(rpy[:, 1])
        thrust = physics.MASS * up / np.maximum(tilt, 0.5)

        att_err = np.stack(
            [roll_des - rpy[:, 0], pitch_des - rpy[:, 1], np.arctan2(np.sin(-yaw), np.cos(-yaw))], axis=1
        )
        torque = self._inertia * (self.kp_att * att_err - self.kd_att * angvel)

        d = physics.PROP_OFFSET
        k = physics.KM / physics.KF
        t4, x4, y4, z4 = thrust / 4, torque[:, 0] / (4 * d), torque[:, 1] / (4 * d), torque[:, 2] / (4 * k)
        forces = np.stack(
            [t4 + x4 - y4 + z4, t4 + x4 + y4 - z4, t4 - x4 + y4 + z4, t4 - x4 - y4 - z4], axis=1
        )
        rpm = np.sqrt(np.maximum(forces, 0.0) / physics.KF)
        mean = np.clip((rpm / physics.HOVER_RPM - 1.0) / self.action_scale, -1.0, 1.0)
        return mean, np.full_like(mean, self.std)
