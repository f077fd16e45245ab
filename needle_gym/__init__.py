"""needle_gym: ultrasound-guided robotic needle insertion as a Gymnasium environment.

Importing the package registers ``NeedleInsert-v0`` (safe to import twice)::

    import gymnasium as gym
    import needle_gym  # noqa: F401

    env = gym.make("NeedleInsert-v0", medium="agar")
    env.spec.max_episode_steps  # 400: round(env.time_limit_s / dt_s) of the env's own config

The id is registered without ``max_episode_steps``: a registered number would be one for every
``gym.make``, whatever the overrides; each env fills in its own instead (see
:class:`~needle_gym.envs.NeedleInsertEnv`).

Each stage module (``tissue``, ``needle``, ``ultrasound``, ``localizer``, ``tracking``,
``pipeline``) is plain NumPy/OpenCV/SciPy and usable without the environment.
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"
ENV_ID = "NeedleInsert-v0"

# The entry point is a string, so the stages load only when an environment is made.
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="needle_gym.envs:NeedleInsertEnv")
