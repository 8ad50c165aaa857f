"""What the tasks observe, and how each value is scaled: no PyBullet here, so that a teacher
or an agent can read observations where PyBullet is not installed (a GPU machine timing updates).
"""

from __future__ import annotations

import math

import numpy as np

#: Divisors that bring each kinematic quantity into [-1, 1] before clipping.
#: Position by the arena half-size (x, y) and ceiling (z); quaternion unscaled; roll, pitch
#: and yaw by pi; linear velocity by 3 m/s; angular velocity (world frame) by 10 rad/s; last
#: action unscaled; target minus position by 2 m; time left is already a fraction.
OBS_SCALE = np.array(
    [
        2.0,
        2.0,
        2.5,
        1.0,
        1.0,
        1.0,
        1.0,
        math.pi,
        math.pi,
        math.pi,
        3.0,
        3.0,
        3.0,
        10.0,
        10.0,
        10.0,
        1.0,
        1.0,
        1.0,
        1.0,
        2.0,
        2.0,
        2.0,
        1.0,
    ],
    dtype=np.float64,
)
OBS_INV_SCALE = 1.0 / OBS_SCALE
STATE20_DIM = 20
KIN_DIM = 24
OBS_MODES = ("kin", "state20")
