"""NeedleInsert-v0's registration: spec.max_episode_steps is the step at which the env truncates.

The episodes use ``sensing="oracle"`` (the truth plus noise, no frames): the episode length
does not depend on how the tip is sensed, and oracle steps are cheap.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import needle_gym
from needle_gym.config import load_config
from needle_gym.envs.scenarios import Scenario, get_scenario, scenario_names

ORACLE = {"sensing": "oracle"}
ZERO = np.zeros(1, np.float32)


def steps_of(time_limit_s: float, dt_s: float) -> int:
    return round(time_limit_s / dt_s)


def episode_flags(env: gym.Env, seed: int, action: np.ndarray, max_steps: int = 10_000):
    """(terminated, truncated) of every step of one episode under a constant action."""
    env.reset(seed=seed)
    flags = []
    for _ in range(max_steps):
        _, _, terminated, truncated, _ = env.step(action)
        flags.append((terminated, truncated))
        if terminated or truncated:
            return flags
    raise AssertionError(f"no end within {max_steps} steps")


def test_the_default_spec_has_the_default_configs_episode_length():
    cfg = load_config()
    expected = steps_of(cfg.env.time_limit_s, cfg.dt_s)
    env = gym.make(needle_gym.ENV_ID)
    assert env.spec is not None and env.spec.max_episode_steps == expected
    assert env.unwrapped.spec.max_episode_steps == expected
    assert env.unwrapped.max_episode_steps == expected
    assert expected == 400  # 20 s of 50 ms steps: default.yaml's values


@pytest.mark.parametrize(
    ("kwargs", "expected"),
    [
        ({"env": {"time_limit_s": 0.6}}, 12),
        ({"dt_s": 0.1}, 200),  # the default 20 s limit in 100 ms steps
        ({"env": {"time_limit_s": 0.62}}, 12),  # 12.4 steps: the limit rounds to a step
        ({"env": {"time_limit_s": 0.5}, "dt_s": 0.02}, 25),
    ],
)
def test_an_override_gives_its_spec_and_a_zero_action_episode_ends_at_that_step(kwargs, expected):
    env_section = {**ORACLE, **kwargs.get("env", {})}
    env = gym.make(needle_gym.ENV_ID, **{**kwargs, "env": env_section})
    cfg = env.unwrapped.base_config
    assert expected == steps_of(cfg.env.time_limit_s, cfg.dt_s)
    assert env.spec.max_episode_steps == expected
    flags = episode_flags(env, seed=0, action=ZERO)  # the needle rests: nothing ends it early
    assert len(flags) == expected
    assert flags[-1] == (False, True)
    assert all(f == (False, False) for f in flags[:-1])


def test_a_time_limit_wrapper_from_the_spec_agrees_with_the_env_step_by_step():
    kwargs = {"env": {**ORACLE, "time_limit_s": 0.7}, "dt_s": 0.05}
    env = gym.make(needle_gym.ENV_ID, **kwargs)
    limited = gym.make(env.spec)  # a spec with max_episode_steps: gym.make adds a TimeLimit
    assert isinstance(limited, gym.wrappers.TimeLimit)
    assert limited.spec.max_episode_steps == env.spec.max_episode_steps == 14
    for action in (ZERO, np.full(1, 0.5, np.float32)):
        assert episode_flags(limited, 1, action) == episode_flags(env, 1, action)


def test_an_episode_that_terminates_on_its_last_step_is_not_truncated():
    probe = gym.make(needle_gym.ENV_ID, env=ORACLE)
    action = np.full(1, 0.3, np.float32)  # fast enough to overshoot the target: a failure
    flags = episode_flags(probe, seed=3, action=action)
    n = len(flags)
    assert flags[-1] == (True, False) and n < probe.spec.max_episode_steps
    dt_s = probe.unwrapped.base_config.dt_s
    env = gym.make(needle_gym.ENV_ID, env={**ORACLE, "time_limit_s": n * dt_s})
    assert env.spec.max_episode_steps == n
    assert episode_flags(env, seed=3, action=action) == flags  # terminated, not truncated


@pytest.mark.parametrize("name", scenario_names())
def test_every_shipped_scenario_spec_matches_its_config(name):
    env = gym.make(needle_gym.ENV_ID, scenario=name, env=ORACLE)
    cfg = load_config(**get_scenario(name).overrides)
    assert env.spec.max_episode_steps == steps_of(cfg.env.time_limit_s, cfg.dt_s)


def test_a_scenario_with_its_own_time_limit_and_dt_sets_the_spec(tmp_path):
    short = Scenario("short", 1, "a short episode", {"env": {"time_limit_s": 0.9}, "dt_s": 0.1})
    env = gym.make(needle_gym.ENV_ID, scenario=short, env=ORACLE)
    assert env.spec.max_episode_steps == 9
    assert len(episode_flags(env, 0, ZERO)) == 9
    # keyword overrides go over the scenario's, the spec follows them
    env = gym.make(needle_gym.ENV_ID, scenario=short, env={**ORACLE, "time_limit_s": 0.5})
    assert env.spec.max_episode_steps == 5
    assert len(episode_flags(env, 0, ZERO)) == 5
    path = tmp_path / "short.yaml"
    path.write_text("name: short\noverrides:\n  env: {time_limit_s: 0.3}\n")
    env = gym.make(needle_gym.ENV_ID, scenario=str(path), env=ORACLE)
    assert env.spec.max_episode_steps == 6  # 0.3 s of the default 50 ms steps
    assert len(episode_flags(env, 0, ZERO)) == 6


def test_an_explicit_max_episode_steps_of_gym_make_still_wins():
    env = gym.make(needle_gym.ENV_ID, max_episode_steps=3, env=ORACLE)
    assert env.spec.max_episode_steps == 3
    assert episode_flags(env, 0, ZERO)[-1] == (False, True)
    assert len(episode_flags(env, 0, ZERO)) == 3


@pytest.mark.parametrize(
    "kwargs", [{}, {"env": {"time_limit_s": 0.5, "sensing": "oracle"}, "dt_s": 0.1}],
    ids=["default", "override"],
)
def test_the_env_checkers_pass_on_the_made_env(kwargs):
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(needle_gym.ENV_ID, **kwargs).unwrapped
    assert env.spec.max_episode_steps == env.max_episode_steps
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
