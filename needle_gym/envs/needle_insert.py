"""NeedleInsert-v0: closed-loop, ultrasound-guided robotic needle insertion.

One step (dt = 50 ms by default)::

    action in [-1, 1] -> velocity (mm/s) or force (N) on the robot's insertion axis
      -> needle-tissue forces, tissue FEM (the target moves with the tissue)
      -> B-mode frame of the deformed tissue and the needle (speckle fixed to the tissue)
      -> the paper's Gabor localizer -> Kalman tracker -> observation (after the latency)

The agent observes the localizer's output smoothed by the Kalman filter, never the ground truth;
the truth goes to the reward and to ``info``.

The state observation (``obs_mode="state"``, float32, every entry clipped to its bounds) is
defined in :mod:`needle_gym.envs.observation`; its table is in :class:`NeedleInsertEnv`'s
docstring, generated from that module.

Actions: ``Box(-1, 1, (1,))`` scaled by ``needle.max_speed_mm_s`` (velocity mode) or
``needle.max_force_n`` (force mode). A NaN or infinite action raises ``ValueError``: a policy that
emits NaN has failed, and silently clipping it would hide that.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import threadpoolctl
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from needle_gym.config import SimConfig, load_config, medium_preset, merge
from needle_gym.envs import info as info_fields
from needle_gym.envs import observation
from needle_gym.envs.episode import Episode, draw_params
from needle_gym.envs.overlay import HumanWindow, draw_overlay
from needle_gym.envs.scenarios import Scenario, get_scenario
from needle_gym.envs.task import Task
from needle_gym.localization.plugins import make_localizer, route_sensing, split_localizer


def limit_stage_threads(n: int) -> None:
    """Cap OpenCV's and the BLAS libraries' thread pools (process-wide).

    The stages' filters and products are small: parallelism belongs to vector envs (one process
    each). Idle BLAS threads spin between calls, and two vector workers each spinning a pool
    slow each other down (``needle-gym benchmark --speed`` measures it).
    """
    cv2.setNumThreads(n)
    threadpoolctl.threadpool_limits(n, user_api="blas")


class NeedleInsertEnv(gym.Env):
    """Gymnasium environment of ultrasound-guided robotic needle insertion.

    Args:
        render_mode: ``None``, ``"rgb_array"`` (the paper's Fig. 3 overlay) or ``"human"``.
        medium: one of the paper's five media; ``None`` keeps the config's.
        control_mode, obs_mode, task: shortcuts for the ``env`` config section.
        config: a YAML path or a ready :class:`SimConfig`.
        scenario: a benchmark scenario by name (``"moving_target"``; see
            :mod:`needle_gym.envs.scenarios`), a path to a scenario YAML, or a
            :class:`~needle_gym.envs.scenarios.Scenario`; its overrides go under the others.
        localizer: which localizer finds the needle: a name (``"gabor"``, the default,
            ``"fast"``, ``"faithful"``, ``"hough"``, ``"oracle"``, ``"surrogate"``), a
            ``"module:Class"`` string, a class or an instance with ``localize(frame, pixel_mm,
            prior)`` (see :mod:`needle_gym.localization.plugins`), or a dict of ``localizer``
            config overrides (``{"mode": "faithful"}``) as for any section.
        **sections: per-stage overrides, e.g. ``tissue={"youngs_modulus_kpa": 40}``.

    Episode length: :attr:`max_episode_steps` is ``round(env.time_limit_s / dt_s)`` of this
    env's config (:attr:`SimConfig.max_episode_steps <needle_gym.config.SimConfig>`, after the
    scenario and the overrides); the env truncates itself at that step. ``gym.make`` gives the
    same number to ``env.spec.max_episode_steps``, so it follows ``env={"time_limit_s": ...}``
    and ``dt_s=...``. ``NeedleInsert-v0`` is registered without a ``max_episode_steps`` on
    purpose: ``gym.make`` would wrap every env in a ``TimeLimit`` of that one number, whatever
    the overrides, and a ``TimeLimit`` also flags ``truncated`` on a last step that terminated.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}
    _spec: EnvSpec | None = None

    def __init__(
        self,
        render_mode: str | None = None,
        medium: str | None = None,
        control_mode: str | None = None,
        obs_mode: str | None = None,
        task: str | None = None,
        config: str | SimConfig | None = None,
        scenario: str | Scenario | None = None,
        **sections: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: expected None or one of "
                f"{self.metadata['render_modes']}"
            )
        self.scenario = None if scenario is None else get_scenario(scenario)
        sections, plugin = split_localizer(sections)
        if self.scenario is not None:
            sections = merge(self.scenario.overrides, sections)
        if "medium" in sections:  # a scenario's (or a user's) medium: the keyword's default
            chosen = sections.pop("medium")
            medium = chosen if medium is None else medium
        shortcuts = {"control_mode": control_mode, "obs_mode": obs_mode, "task": task}
        env_over = {k: v for k, v in shortcuts.items() if v is not None}
        sections["env"] = {**sections.get("env", {}), **env_over}
        self._config_source, self._sections = config, sections
        self._configs: dict[str | None, SimConfig] = {}
        base = self._config_for(medium)
        self.base_config = base
        if base.env.sensing != "image" and base.env.obs_mode != "state":
            raise ValueError(f"obs_mode={base.env.obs_mode!r} shows the frame, which "
                             f"sensing={base.env.sensing!r} does not make: use obs_mode='state'")
        # a plug-in is built once per env (a model loads once) and serves every episode
        name = base.localizer.name
        spec = plugin if plugin is not None else name if ":" in name else None
        self._plugin = None if spec is None else make_localizer(spec, base.localizer)
        if plugin is not None and base.env.sensing != "image":
            raise ValueError(f"a plug-in localizer localizes frames, which "
                             f"sensing={base.env.sensing!r} does not make")  # fmt: skip
        if base.env.stage_threads > 0:
            limit_stage_threads(base.env.stage_threads)
        self.render_mode = render_mode
        self.max_episode_steps = base.max_episode_steps
        self.metadata = {**self.metadata, "render_fps": 1.0 / base.dt_s}
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        geometry = base.geometry
        frame_shape = (geometry.image_height_px, geometry.image_width_px)
        image_shape = observation.image_shape(frame_shape, base.env.image_obs_size_px)
        self.observation_space = observation.space(base.env.obs_mode, image_shape)
        self.episode: Episode | None = None
        self.task: Task | None = None
        self._ended = False  # terminated or truncated: step() needs a reset() first
        self._human = None

    @property
    def spec(self) -> EnvSpec | None:  # type: ignore[override]
        """How ``gym.make`` made this env (None when built directly), with its episode length.

        ``gym.make`` sets a spec without ``max_episode_steps``; this env fills in its own
        :attr:`max_episode_steps`, the step at which it truncates itself.
        """
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        if spec is not None and spec.max_episode_steps is None:
            spec = dataclasses.replace(spec, max_episode_steps=self.max_episode_steps)
        self._spec = spec

    def _config_for(self, medium: str | None) -> SimConfig:
        """The user's config for one medium: the preset, then their file and overrides.

        Cached per medium: configs are frozen, and reading YAML at every reset costs more than
        an episode's first step.
        """
        if medium not in self._configs:
            self._configs[medium] = self._build_config(medium)
        return self._configs[medium]

    def _build_config(self, medium: str | None) -> SimConfig:
        if isinstance(self._config_source, SimConfig):
            cfg = self._config_source
            preset = medium_preset(medium) if medium and medium != cfg.medium else {}
            return route_sensing(cfg.replace(**merge(preset, self._sections)))
        return route_sensing(load_config(medium=medium, path=self._config_source,
                                         **self._sections))  # fmt: skip

    # ----------------------------------------------------------------------------- API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Start an episode: draw its parameters, build the stages, localize the first frame.

        ``options`` may fix any randomized parameter for this episode (see
        :class:`needle_gym.envs.episode.EpisodeParams`), e.g. ``{"medium": "agar",
        "insertion_angle_deg": 30}``.
        """
        super().reset(seed=seed)
        root = np.random.SeedSequence(int(self.np_random.integers(2**63)))
        params_rng, stage_seq = np.random.default_rng(root.spawn(1)[0]), root.spawn(1)[0]
        params, cfg = draw_params(self._config_for, self.base_config, params_rng, options)
        if cfg.max_episode_steps != self.max_episode_steps:
            raise ValueError(
                f"medium={params.medium!r}: its config's episode of {cfg.max_episode_steps} steps "
                f"differs from the env's {self.max_episode_steps} (spec.max_episode_steps): a "
                "medium preset must keep dt_s and env.time_limit_s"
            )
        self.episode = ep = Episode(cfg, params, stage_seq, localizer=self._plugin)
        self.task = Task(cfg, ep.entry_mm, ep.axis, ep.roi.length_mm, ep.true_target_mm)
        ep.observe_frame()
        self._ended = False
        # the episode's drawn parameters: in the reset info only (constant over the episode)
        return self._observe(), {**self._info(), "params": dataclasses.asdict(params)}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self.episode is None or self.task is None:
            raise RuntimeError("call reset() before step()")
        if self._ended:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset()")
        a = self._check_action(action)
        ep = self.episode
        ep.apply_action(a)
        self.task.update(
            tip_mm=ep.true_tip_mm,
            target_mm=ep.true_target_mm,
            depth_mm=ep.depth_mm,
            speed_mm_s=ep.speed_mm_s,
            applied_force_n=ep.applied_force_n,
            action=a,
            time_s=ep.time_s,
        )
        ep.observe_frame()
        reward, terms = self._reward()
        terminated = self._terminated()
        truncated = self.task.truncated
        self._ended = terminated or truncated
        info = self._info()
        info["reward_terms"] = terms
        if self.render_mode == "human":
            self.render()
        return self._observe(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The B-mode frame with the paper's Fig. 3 overlay (RGB uint8), as ``render_mode`` says.

        ``"rgb_array"``: returns the frame; ``"human"``: shows it in a window, returns None;
        ``None`` (the default): returns None, as Gymnasium specifies.
        """
        if self.render_mode is None:
            return None
        if self.episode is None:
            raise RuntimeError("call reset() before render()")

        rgb = draw_overlay(self.episode.overlay_data(), show_mesh=self.episode.cfg.env.render_mesh)
        if self.render_mode == "human":

            self._human = self._human or HumanWindow("NeedleInsert-v0")
            self._human.show(rgb)
            return None
        return rgb

    def close(self) -> None:
        if self._human is not None:
            self._human.close()
            self._human = None

    # ----------------------------------------------------------------------------- hooks

    def _check_action(self, action: Any) -> float:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != 1:
            raise ValueError(f"action must hold 1 value, got shape {np.shape(action)}")
        if not np.isfinite(a[0]):
            raise ValueError(f"action must be finite, got {a[0]!r}")
        # float(np.clip(a[0], -1.0, 1.0)) on a Python float, without an array call per step;
        # tests/test_env.py::test_nan_action_is_a_clear_error_and_huge_is_clipped checks the clip
        return min(max(float(a[0]), -1.0), 1.0)

    def _observe(self) -> Any:
        ep, task = self.episode, self.task
        assert ep is not None and task is not None
        reading, frame = ep.delayed_reading()
        now = {**ep.robot_reading(), "retracting": float(task.retracting)}
        return observation.observe(ep.cfg.env.obs_mode, reading, frame, now)

    def _reward(self) -> tuple[float, dict[str, float]]:
        assert self.task is not None
        return self.task.reward()

    def _terminated(self) -> bool:
        assert self.task is not None
        return self.task.terminated

    def _info(self) -> dict[str, Any]:
        assert self.episode is not None and self.task is not None
        return {**self.episode.info(), **self.task.info()}


def _env_card(doc: str | None) -> str:
    """The class docstring with the observation's and the info's tables (from their modules)."""

    def indented(table: str) -> str:
        return "\n".join("    " + line for line in table.splitlines())

    return (
        f"{(doc or '').rstrip()}\n\n    State observation (``obs_mode=\"state\"``):\n\n"
        f"{indented(observation.table())}\n\n    Info (the truth; never observed):\n\n"
        f"{indented(info_fields.table())}\n"
    )


NeedleInsertEnv.__doc__ = _env_card(NeedleInsertEnv.__doc__)
