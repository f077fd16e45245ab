"""The layout of the state observation: names, units and finite bounds (no heavy imports).

See the table in :mod:`needle_gym.envs.needle_insert`. Agents index observations by these names.
"""

from __future__ import annotations

import numpy as np

MAX_FRAMES_SINCE = 100

OBS_NAMES = (
    "tip_x_mm", "tip_y_mm", "tip_vx_mm_s", "tip_vy_mm_s", "target_x_mm", "target_y_mm",
    "depth_mm", "speed_mm_s", "detected", "frames_since_detection", "angle_deg", "retracting",
)  # fmt: skip
OBS_INDEX = {name: i for i, name in enumerate(OBS_NAMES)}
OBS_LOW = np.array([-200, -200, -500, -500, -200, -200, -200, -1000, 0, 0, 0, 0], np.float32)
OBS_HIGH = np.array(
    [200, 200, 500, 500, 200, 200, 200, 1000, 1, MAX_FRAMES_SINCE, 180, 1], np.float32
)
