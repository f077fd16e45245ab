"""The environment: ``NeedleInsert-v0`` and what it is made of.

- :mod:`.needle_insert`: :class:`NeedleInsertEnv`, the Gymnasium API over an episode.
- :mod:`.episode`: one episode's simulation and sensing (physics, frame, localizer, tracker).
- :mod:`.task`: phases, success, failure, reward terms, termination and truncation.
- :mod:`.observation`: the state observation's names, units, bounds and assembly.
- :mod:`.overlay`: the paper's Fig. 3 view of a frame.
- :mod:`.vector`: vector envs whose workers wait hot between steps.
- :mod:`.scenarios`: the benchmark's named, versioned scenarios (``scenario=`` of ``gym.make``).
"""

from __future__ import annotations

from needle_gym.envs.episode import EpisodeParams
from needle_gym.envs.needle_insert import NeedleInsertEnv
from needle_gym.envs.scenarios import Scenario, get_scenario, scenario_names
from needle_gym.envs.vector import make_vec

__all__ = ["EpisodeParams", "NeedleInsertEnv", "Scenario", "get_scenario", "make_vec",
           "scenario_names"]
