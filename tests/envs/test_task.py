"""The task judged on scripted trajectories whose phases, rewards and ends are known by hand."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.envs.task import FAILURE_CAUSES, REWARD_TERMS, Task

ENTRY = np.array([0.0, 0.0])
AXIS = np.array([1.0, 0.0])  # along +x: depth is x, overshoot is x - target_x
TARGET = np.array([10.0, 0.0])


def make_task(**env) -> Task:
    # round numbers: dt 0.1 s, dwell 0.3 s (3 steps), tolerance 1 mm, overshoot limit 2 mm
    cfg = load_config(dt_s=0.1, env={"dwell_s": 0.3, "tolerance_mm": 1.0,
                                     "overshoot_limit_mm": 2.0, "time_limit_s": 1.0, **env},
                      tissue={"damage_force_n": 4.0})  # fmt: skip
    return Task(cfg, ENTRY, AXIS, roi_length_mm=20.0, target_mm=TARGET)


def step(task: Task, depth: float, *, force: float = 0.0, action: float = 0.5, t: float = 0.1,
         speed: float = 0.0):
    task.update(tip_mm=ENTRY + depth * AXIS, target_mm=TARGET, depth_mm=depth,
                speed_mm_s=speed, applied_force_n=force, action=action, time_s=t)  # fmt: skip
    return task.reward()


def test_reward_terms_of_a_scripted_step_computed_by_hand():
    task = make_task()
    # from the entry (10 mm short) to 4 mm deep, 3 N, action 0.5 after 0
    reward, terms = step(task, 4.0, force=3.0, action=0.5)
    assert list(terms) == list(REWARD_TERMS)
    assert terms["progress"] == pytest.approx(1.0 * (10.0 - 6.0))
    assert terms["overshoot"] == 0.0  # 6 mm short of the target
    assert terms["force"] == pytest.approx(-0.2 * (3.0 - 0.5 * 4.0))  # beyond the comfort band
    assert terms["jerk"] == pytest.approx(-0.05 * 0.5**2)
    assert terms["time"] == pytest.approx(-0.1 * 0.1)
    assert terms["success"] == terms["failure"] == 0.0
    assert reward == pytest.approx(4.0 - 0.2 - 0.0125 - 0.01)
    # next: 1.5 mm past the target (no failure yet: the limit is 2 mm), same action, no force;
    # 0.5 mm beyond the 1 mm tolerance zone
    _, terms = step(task, 11.5, action=0.5, t=0.2)
    assert terms["progress"] == pytest.approx(6.0 - 1.5)
    assert terms["overshoot"] == pytest.approx(-0.5 * 0.5)
    assert terms["force"] == 0.0 and terms["jerk"] == 0.0
    assert task.failure is None


def test_overshoot_is_charged_once_per_mm_of_new_depth_past_the_zone():
    task = make_task(time_limit_s=10.0)
    overshoot = [step(task, d, t=0.1 * (i + 1))[1]["overshoot"]
                 for i, d in enumerate([10.8, 11.6, 11.6, 11.6, 11.2, 11.9, 11.4])]  # fmt: skip
    # in the zone: free; 0.6 mm beyond it; resting there: free; back and deeper: only the
    # 0.3 mm past the deepest so far
    assert overshoot == pytest.approx([0.0, -0.3, 0.0, 0.0, 0.0, -0.15, 0.0])
    assert sum(overshoot) == pytest.approx(-0.5 * (1.9 - 1.0))


def episode_return(depths: list[float]) -> tuple[float, bool]:
    """The return of a scripted insertion that walks ``depths`` (mm) and rests at the last."""
    task = make_task(time_limit_s=60.0)
    total, t = 0.0, 0.0
    for depth in depths + [depths[-1]] * 40:
        prev = task.overshoot_mm + 10.0  # the tip's depth before this step
        t += 0.1
        total += step(task, depth, speed=abs(depth - prev) / 0.1, t=t)[0]
        if task.terminated:
            break
    return total, task.success


def test_the_return_prefers_success_to_stopping_short_or_resting_past():
    approach = list(np.linspace(0.5, 9.0, 18))
    short, short_ok = episode_return(approach[:-2])  # stops 2.5 mm short and rests there
    reached, reached_ok = episode_return(approach + [9.8])  # rests 0.2 mm short: success
    past, past_ok = episode_return(approach + [10.9])  # rests 0.9 mm past: success too
    deep, deep_ok = episode_return(approach + [11.8])  # rests 1.8 mm past: outside the zone
    # a slow settle past the target, in the zone but moving for 3 s, then at rest: success
    settle, settle_ok = episode_return(approach + [10.5, 10.9] * 15)
    assert (short_ok, reached_ok, past_ok, deep_ok, settle_ok) == (False, True, True, False, True)
    assert min(reached, past, settle) > short > deep


def test_success_after_exactly_the_dwell_within_tolerance():
    task = make_task()
    step(task, 9.5)  # in the zone: 1 of 3
    step(task, 9.6)  # 2 of 3
    step(task, 7.0)  # left the zone: the count starts again
    assert task.dwell_steps == 0 and not task.success
    for i in range(3):
        reward, terms = step(task, 9.8, action=0.5)
        assert task.success == (i == 2)
    assert terms["success"] == 10.0 and task.terminated and not task.truncated
    assert task.info() == {"at_rest": True, "phase": "insert", "is_success": True,
                           "failure": None}


def test_a_tip_moving_through_the_zone_never_succeeds():
    task = make_task()  # rest below 0.5 mm/s (the default)
    for depth in np.arange(9.1, 10.9, 0.1):  # 18 steps in the zone at 1 mm/s
        step(task, depth, speed=1.0)
        assert not task.success and task.dwell_steps == 0 and not task.at_rest
    # it stops in the zone: the dwell counts from there
    for i in range(3):
        step(task, 10.5, speed=-0.4 if i == 0 else 0.0)
    assert task.success and task.at_rest


@pytest.mark.parametrize(
    ("depth", "force", "cause"),
    [(8.0, 4.5, "force_limit"), (12.5, 0.0, "overshoot"), (20.5, 0.0, "left_roi")],
)
def test_each_failure_and_its_penalty(depth, force, cause):
    task = make_task(overshoot_limit_mm=50.0) if cause == "left_roi" else make_task()
    _, terms = step(task, depth, force=force)
    assert task.failure == cause and cause in FAILURE_CAUSES
    assert task.terminated and not task.success
    assert terms["failure"] == -10.0 and terms["success"] == 0.0


def test_insert_retract_goes_back_to_the_entry():
    task = make_task(task="insert_retract")
    for _ in range(3):
        step(task, 10.0)
    assert task.phase == "retract" and task.retracting and not task.success
    # the goal is now the entry: progress is measured toward it
    _, terms = step(task, 6.0)
    assert terms["progress"] == pytest.approx(10.0 - 6.0)
    step(task, 0.5)  # within the tolerance of the entry
    assert task.success and task.info()["phase"] == "retract"


def test_truncated_at_the_time_limit_unless_terminated():
    task = make_task()
    step(task, 3.0, t=0.9)
    assert not task.truncated
    step(task, 3.0, t=1.0)
    assert task.truncated and not task.terminated
