"""Every registered agent, built-in and shipped, acts the same on one observation as on that
observation inside a batch (to float32 rounding; PD's own bit-for-bit match is in test_pd.py);
an agent with a history refuses a batch instead of mixing streams."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.registry import agent_control_modes, agent_members, make_agent, registered_agents
from needle_gym_agents.shipped import models_dir

ARGUMENTS = {"constant": "constant:0.3",
             "sb3": f"sb3:{sorted(models_dir().glob('ppo_velocity_seed*.zip'))[0]}",
             "tuned": "tuned:mixture_velocity:pid"}


def cases() -> list[tuple[str, str]]:
    """(name, control mode) of every registered agent in every mode it can be built for."""
    out = []
    for name in registered_agents():
        name = ARGUMENTS.get(name, name)
        for mode in agent_control_modes(name) or ():
            # a name that stands for training seeds: each of them
            out += [(member, mode) for member in agent_members(name, mode)]
    return out


def observations(control_mode: str, n: int = 12) -> np.ndarray:
    """States a whole episode goes through, far from the target and near it: PD driving the
    needle, truth plus noise (no frame is made)."""
    env = gym.make("NeedleInsert-v0", control_mode=control_mode, env={"sensing": "oracle"})
    pd = make_agent("pd", control_mode)
    obs, _ = env.reset(seed=3)
    out, done = [obs], False
    while not done:
        obs, _, terminated, truncated, _ = env.step(pd.predict(obs)[0])
        out.append(obs)
        done = terminated or truncated
    return np.array(out)[np.linspace(0, len(out) - 1, n).astype(int)]


CASES = cases()


def test_every_project_agent_is_covered():
    names = {name.partition(":")[0] for name, _ in CASES}
    # a learned algorithm is an agent once a policy of it is shipped: all four are
    shipped = {kind for kind in ("ppo", "sac", "recurrent_ppo", "dagger")
               if any(models_dir().glob(f"{kind}_velocity*.zip"))}  # fmt: skip
    assert shipped == {"ppo", "sac", "recurrent_ppo", "dagger"}
    assert {"pd", "pid", "encoder_only", "dwell", "constant", "sb3", "tuned", "best_classical",
            "upper_bound", "mode_classical", "explore", *shipped} <= names
    assert ("pid", "force") in CASES and ("dwell", "force") not in CASES


@pytest.mark.parametrize(("name", "control_mode"), CASES)
def test_one_observation_acts_as_its_row_of_a_batch(name, control_mode):
    obs = observations(control_mode)
    agent = make_agent(name, control_mode)
    if getattr(agent, "stateful", False):
        with pytest.raises(ValueError, match="one"):
            agent.predict(obs, deterministic=True)
        return
    batch, _ = agent.predict(obs, deterministic=True)
    assert np.shape(batch) == (len(obs), 1)
    for row, want in zip(obs, batch, strict=True):
        got, _ = agent.predict(row, deterministic=True)
        # to float32 rounding: a network's product over a batch may round its last bit apart
        assert np.shape(got) == (1,) and np.allclose(got, want, rtol=0, atol=1e-6), (name, row)
    assert len(np.unique(batch)) > 1 or name.startswith("constant")  # it looks at the state
