"""Agents by name: the registry resolves "module:attr" strings where an agent is built."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from needle_gym import registry
from needle_gym.registry import (
    AgentFactory,
    AgentSpec,
    agent_control_modes,
    make_agent,
    register_agent,
    registered_agents,
)
from needle_gym_agents.dwell import DwellAgent
from needle_gym_agents.pd import PDAgent


class Recorder:
    """A factory that remembers what it was asked for."""

    calls: list[tuple[str, str]] = []

    def predict(self, obs, deterministic=True):
        return np.zeros(1, np.float32), None


def build_recorder(name: str, control_mode: str) -> Recorder:
    Recorder.calls.append((name, control_mode))
    return Recorder()


VELOCITY_ONLY = AgentFactory(build_recorder, ("velocity",))


@pytest.fixture
def clean_registry(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    Recorder.calls = []


def test_the_project_s_agents_come_from_the_entry_points():
    names = registered_agents()
    for name in ("pd", "encoder_only", "dwell", "constant", "sb3", "ppo", "sac", "dagger"):
        assert names[name].startswith("needle_gym_agents.catalog:"), name
    assert type(make_agent("pd", "force")) is PDAgent
    assert type(make_agent("dwell", "velocity")) is DwellAgent


def test_a_registered_name_is_built_with_its_full_name_and_the_mode(clean_registry):
    register_agent("recorder", f"{__name__}:VELOCITY_ONLY")
    assert isinstance(make_agent("recorder", "velocity"), Recorder)
    assert isinstance(make_agent("recorder:fast", "velocity"), Recorder)  # a prefix's argument
    assert Recorder.calls == [("recorder", "velocity"), ("recorder:fast", "velocity")]
    assert agent_control_modes("recorder") == ("velocity",)
    assert agent_control_modes("dwell") == ("velocity",)
    assert agent_control_modes("constant:0.3") == ("velocity", "force")


def test_registering_checks_the_name_and_the_entry_point(clean_registry):
    with pytest.raises(ValueError, match="without ':'"):
        register_agent("a:b", "m:f")
    with pytest.raises(ValueError, match="is no 'module:attr'"):
        register_agent("mine", "just_a_module")
    register_agent("broken", "no_such_module_anywhere:make")
    with pytest.raises(ValueError, match="its entry point 'no_such_module_anywhere:make' could "
                                         "not be loaded"):  # fmt: skip
        make_agent("broken", "velocity")
    with pytest.raises(ValueError, match="control_mode='torque'"):
        make_agent("pd", "torque")


def test_a_spec_pickles_and_builds_the_same_agent():
    spec = pickle.loads(pickle.dumps(AgentSpec("constant:0.25")))
    agent = spec.build("velocity")
    action, _ = agent.predict(np.zeros(16, np.float32))
    assert spec == AgentSpec("constant:0.25") and action.tolist() == [0.25]
