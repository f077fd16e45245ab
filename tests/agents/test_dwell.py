"""The dwell baseline: where it drives before and after it has seen a breath, its dead band, the
retraction, bad input, and what it buys on a moving target in closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.benchmark.backends import run_jobs
from needle_gym.benchmark.jobs import make_jobs
from needle_gym.envs.observation import OBS_INDEX as IDX
from needle_gym.envs.observation import OBS_NAMES
from needle_gym.registry import make_agent
from needle_gym_agents.dwell import DEADBAND_MM, HOLD_BACK_MM, DwellAgent
from needle_gym_agents.features import BREATH_S, STEP_S


def _obs(**values: float) -> np.ndarray:
    obs = np.zeros(len(OBS_NAMES))
    for name, value in values.items():
        obs[IDX[name]] = value
    return obs


def _breathe(agent: DwellAgent, steps: int) -> float:
    """Feed a target breathing along +x between 8 mm (2 mm beside the axis) and 11 mm (0.3 mm
    beside it), the tip at x=0; returns the last goal error."""
    for i in range(steps):
        phase = np.sin(np.pi * i * STEP_S / 4.0) ** 2
        error = agent.goal_error(_obs(target_x_mm=8 + 3 * phase, target_y_mm=2 - 1.7 * phase))
    return error


def test_it_holds_back_until_it_has_seen_a_breath_then_goes_to_the_end_beside_the_axis():
    agent = DwellAgent.from_config()
    early = _breathe(agent, 20)  # 1 s: the target is still near its shallow end
    assert early == pytest.approx(8.0 - HOLD_BACK_MM, abs=0.2)
    agent.reset()
    # a whole breath: the deep end (0.3 mm beside the axis) beats the shallow one (2 mm)
    assert _breathe(agent, int(2 * BREATH_S / STEP_S)) == pytest.approx(11.0, abs=0.15)
    agent.reset()
    assert agent.goal_error(_obs(target_x_mm=6.0)) == pytest.approx(6.0 - HOLD_BACK_MM)


def test_it_stops_inside_its_dead_band_and_retracts_to_the_entry():
    agent = DwellAgent.from_config()
    for _ in range(int(BREATH_S / STEP_S)):  # a breath of a still target 10 mm ahead
        agent.predict(_obs(target_x_mm=10.0))
    action, _ = agent.predict(_obs(target_x_mm=10.0, tip_x_mm=9.9))
    assert 0.1 < DEADBAND_MM and action[0] == 0.0
    action, _ = agent.predict(_obs(target_x_mm=10.0, tip_x_mm=9.5))
    assert action[0] == pytest.approx(0.5 * agent.gains.kp / agent.gains.limit)
    agent.reset()
    action, _ = agent.predict(_obs(retracting=1.0, depth_mm=2.0, target_x_mm=30.0))
    assert action[0] == pytest.approx(-2.0 * agent.gains.kp / agent.gains.limit)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="commands velocity"):
        DwellAgent.from_config("force")
    with pytest.raises(ValueError, match="one at a time"):
        DwellAgent.from_config().predict(np.zeros((2, len(OBS_NAMES))))
    assert isinstance(make_agent("dwell", "velocity"), DwellAgent)


def test_on_a_breathing_target_it_succeeds_where_pd_chases():
    # the surrogate's moving-target episodes (the image loop's figures are in the README)
    surrogate = {"env": {"sensing": "surrogate"}}
    rates = {}
    for name in ("pd", "dwell"):
        jobs = make_jobs(name, "moving_target", 12, env_overrides=surrogate)
        records = [r for r, _ in run_jobs(jobs, "serial", progress=False)]
        assert not any(r.error for r in records)
        rates[name] = np.mean([r.success for r in records])
    assert rates["dwell"] >= rates["pd"] + 0.25, rates
