"""Hot-waiting AsyncVectorEnv workers: same results as gymnasium's own, bounded waiting."""

from __future__ import annotations

import multiprocessing as mp
import threading
import time

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401  (registers the env)
from needle_gym.envs.vector import HotWaitPipe, make_vec


def rollout(venv: gym.vector.VectorEnv, steps: int) -> tuple[list, list]:
    obs, _ = venv.reset(seed=3)
    seen, rewards = [obs], []
    for k in range(steps):  # forward and back: the states differ from step to step
        obs, reward, *_ = venv.step(np.full((2, 1), 0.8 if k % 3 else -0.2, np.float32))
        seen.append(obs)
        rewards.append(reward)
    venv.close()
    return seen, rewards


def test_hot_wait_workers_give_the_plain_workers_results():
    plain = gym.make_vec("NeedleInsert-v0", 2, vectorization_mode="async", medium="water")
    hot = make_vec(2, hot_wait_s=0.002, medium="water")
    (obs_p, rew_p), (obs_h, rew_h) = rollout(plain, 12), rollout(hot, 12)
    np.testing.assert_array_equal(np.array(obs_p), np.array(obs_h))
    np.testing.assert_array_equal(np.array(rew_p), np.array(rew_h))
    assert not mp.active_children()


def test_recv_takes_what_arrives_during_and_after_the_hot_wait():
    ours, theirs = mp.Pipe()
    pipe = HotWaitPipe(ours, wait_s=0.005)
    theirs.send("early")
    assert pipe.recv() == "early"  # already there: no waiting
    # arrives long after the hot wait ended: recv falls back to blocking and still gets it
    late = threading.Timer(0.05, theirs.send, args=("late",))
    t0 = time.perf_counter()
    late.start()
    assert pipe.recv() == "late"
    assert time.perf_counter() - t0 >= 0.04
    pipe.send("reply")  # everything else is the pipe's own
    assert theirs.recv() == "reply"
    late.join()
    pipe.close()
    theirs.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"num_envs": 0}, "num_envs"), ({"num_envs": 1.5}, "num_envs"),
     ({"hot_wait_s": -1.0}, "hot_wait_s"), ({"hot_wait_s": float("nan")}, "hot_wait_s")],
)
def test_bad_vector_arguments_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_vec(**kwargs)
