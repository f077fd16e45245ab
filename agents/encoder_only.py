"""The PD law without the image's needle: what ignoring the needle in the image costs.

It uses the robot's encoder depth and the target as the image shows it, never the needle's
position in the image: it believes the tip lies where its plan and its encoder put it,
``planned entry + depth * planned axis``, both mapped into the image through the robot's
calibration. With a perfect calibration and a straight needle that is exact; with the real
calibration error (about 1-2 mm) it stops that far off. Benchmark name ``encoder_only``.
"""

from __future__ import annotations

import numpy as np

from needle_gym.geometry import axis_direction
from needle_gym_agents.pd import IDX, PDAgent


class EncoderOnlyAgent(PDAgent):
    """:class:`PDAgent`'s gains and law on the encoder's idea of the tip."""

    def command(self, obs: np.ndarray) -> np.ndarray:
        axis = axis_direction(obs[:, IDX["planned_angle_deg"]])
        entry = obs[:, [IDX["planned_entry_x_mm"], IDX["planned_entry_y_mm"]]]
        depth = obs[:, IDX["depth_mm"]]
        target = obs[:, [IDX["target_x_mm"], IDX["target_y_mm"]]]
        # along the planned axis, the tip is at the encoder's depth: the target's depth is it
        target_depth = np.einsum("ij,ij->i", target - entry, axis)
        retracting = obs[:, IDX["retracting"]] > 0.5
        error = np.where(retracting, -depth, target_depth - depth)
        return self.gains.kp * error - self.gains.kd * obs[:, IDX["speed_mm_s"]]
