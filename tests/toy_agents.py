"""Toy controllers for the plug-in agent tests (``tests.toy_agents:Name``)."""

from __future__ import annotations

import os
import time

import numpy as np

from needle_gym.envs.observation import OBS_INDEX


class HalfSpeed:
    """Half the full-scale action until the encoder reads 5 mm, then stop."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action = 0.5 if obs[OBS_INDEX["depth_mm"]] < 5.0 else 0.0
        return np.array([action], np.float32), None


class ModeAware:
    """Built with the control mode it is run in."""

    def __init__(self, control_mode: str) -> None:
        self.control_mode = control_mode

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.array([0.1], np.float32), None


def creep(obs):
    """A plain function policy: a tenth of full scale."""
    return [0.1]


NOT_AN_AGENT = 42


class DiesInWorker:
    """Kills its process on the first action (a segfault or the OOM killer, as a worker sees it)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        os._exit(3)


class RaisesOnDeepTip:
    """Pushes at full speed, and raises once the encoder passes 5 mm (a buggy controller)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if observation[OBS_INDEX["depth_mm"]] > 5.0:
            raise RuntimeError("controller bug")
        return np.array([1.0], np.float32), None


class HangsOnDeepTip:
    """Pushes at full speed, and hangs once the encoder passes 5 mm (a plug-in stuck in I/O)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        if observation[OBS_INDEX["depth_mm"]] > 5.0:
            time.sleep(3600)
        return np.ones(1, np.float32), None
