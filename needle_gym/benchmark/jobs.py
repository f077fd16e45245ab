"""One benchmark episode: the job that names it, the record it leaves, and the records' digest.

A :class:`Job` is picklable (a scenario, an agent's name or :class:`~needle_gym.registry.AgentSpec`,
a seed), so that it travels to any backend's worker; :func:`run_job` builds the env and the agent
there (once per worker) and plays the episode. An episode that raises is recorded with its seed
and the error, never raised. :func:`records_digest` lets anyone check that two runs (two
backends, two versions of the code) gave the same records.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.benchmark.episodes import play
from needle_gym.envs.scenarios import Scenario, get_scenario
from needle_gym.registry import AgentSpec, make_agent
from needle_gym.seeds import split_seed


@dataclass
class EpisodeRecord:
    """What one evaluation episode leaves (the CSV's columns, in order).

    Attributes:
        scenario: ``name@vN`` of the scenario.
        agent: The agent's name.
        index: The episode's number in the benchmark.
        seed: Its reset seed.
        medium: The medium drawn for it.
        success: Whether it ended in success.
        failure: The failure cause (``overshoot``, ``damage``, ...), ``timeout`` when time ran
            out, ``error`` when the episode raised; empty on success.
        final_error_mm: True tip to true target at the end (with ``task="insert_retract"``:
            when the retraction began, the targeting error; the end is back at the entry).
        time_to_target_s: First time within the tolerance (NaN if never).
        peak_force_n: Largest magnitude of the needle's applied force.
        tracking_rmse_mm: RMS of the Kalman tip error over the in-plane steps.
        path_length_mm: Distance the true tip travelled.
        jerk_rms_mm_s3: RMS jerk of the encoder depth (third difference over dt^3).
        detection_rate: Fraction of steps on which the localizer found the needle.
        gate_rejections: Steps on which the Kalman gate rejected the tip measurement.
        steps: Steps taken.
        error: The exception, when the episode raised (or its worker died).
    """

    scenario: str
    agent: str
    index: int
    seed: int
    medium: str = ""
    success: bool = False
    failure: str = ""
    final_error_mm: float = math.nan
    time_to_target_s: float = math.nan
    peak_force_n: float = math.nan
    tracking_rmse_mm: float = math.nan
    path_length_mm: float = math.nan
    jerk_rms_mm_s3: float = math.nan
    detection_rate: float = math.nan
    gate_rejections: int = 0
    steps: int = 0
    error: str = ""

    def digest_row(self) -> dict[str, Any]:
        """The record with floats rounded to 1e-9: the same on every backend and platform."""
        row = dataclasses.asdict(self)
        return {k: (round(v, 9) if isinstance(v, float) and math.isfinite(v) else
                    None if isinstance(v, float) else v) for k, v in row.items()}  # fmt: skip


RECORD_FIELDS = tuple(f.name for f in dataclasses.fields(EpisodeRecord))


@dataclass
class EpisodeTrace:
    """One episode's time series, for the plots (not part of the record or its digest)."""

    time_s: list[float] = field(default_factory=list)
    tip_estimate_error_mm: list[float] = field(default_factory=list)
    target_distance_mm: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class Job:
    """One episode to run: who, where, which seed (picklable: it travels to workers)."""

    scenario: Scenario
    agent: AgentSpec | Any  # a spec, built in the worker; or an agent object (it must pickle
    # off the serial backend)
    agent_name: str
    index: int
    seed: int
    env_overrides: Mapping[str, Any] = field(default_factory=dict)


_AGENTS: dict[tuple[str, str], Any] = {}  # per worker: an agent is loaded once, not per episode


def _agent_for(job: Job) -> Any:
    if not isinstance(job.agent, AgentSpec):
        return job.agent
    key = (job.agent.name, job.scenario.control_mode)
    if key not in _AGENTS:
        _AGENTS[key] = job.agent.build(job.scenario.control_mode)
        _one_torch_thread()
    return _AGENTS[key]


def _one_torch_thread() -> None:
    """A learned policy is a small MLP, one observation at a time: torch's thread pool only
    contends with the other workers' envs (each worker is one core's share)."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


_ENVS: dict[str, gym.Env] = {}  # per worker: one env per scenario (reset() starts afresh)
# envs kept per worker (about 20 MB each): a sweep over hundreds of configs closes the oldest
ENV_CACHE_SIZE = 8


def _env_for(job: Job) -> gym.Env:
    key = json.dumps([job.scenario.label, job.scenario.overrides, job.env_overrides],
                     sort_keys=True, default=str)  # fmt: skip
    if key not in _ENVS:
        while len(_ENVS) >= ENV_CACHE_SIZE:
            _ENVS.pop(next(iter(_ENVS))).close()
        _ENVS[key] = gym.make("NeedleInsert-v0", scenario=job.scenario, **dict(job.env_overrides))
    return _ENVS[key]


def run_job(job: Job) -> tuple[EpisodeRecord, EpisodeTrace]:
    """Run one episode; an exception becomes the record's ``error`` (never raised)."""
    record = EpisodeRecord(job.scenario.label, job.agent_name, job.index, job.seed)
    trace = EpisodeTrace()
    try:
        _play(_env_for(job), _agent_for(job), job.seed, record, trace)
    except Exception as exc:  # noqa: BLE001  (reported with its seed; the benchmark goes on)
        record.success, record.failure = False, "error"
        record.error = f"{type(exc).__name__}: {exc}"
    return record, trace


def _play(env: gym.Env, agent: Any, seed: int, record: EpisodeRecord, trace: EpisodeTrace) -> None:

    steps = play(env, agent, seed)
    info = next(steps)
    record.medium = info["params"]["medium"]
    tolerance, dt = env.unwrapped.base_config.env.tolerance_mm, env.unwrapped.base_config.dt_s
    tips, depths, forces, inplane_err, detected = [info["true_tip_mm"]], [0.0], [], [], []
    gated = 0
    for info in steps:
        trace.time_s.append(float(info["time_s"]))
        trace.tip_estimate_error_mm.append(float(info["tip_estimate_error_mm"]))
        trace.target_distance_mm.append(float(info["target_distance_mm"]))
        tips.append(info["true_tip_mm"])
        depths.append(float(info["depth_mm"]))
        forces.append(abs(float(info["forces_n"].get("applied_n", 0.0))))
        detected.append(bool(info["detected"]))
        gated += bool(info["tip_gated"])
        if info["phase"] != "retract":  # insert_retract: the targeting error is before it
            record.final_error_mm = float(info["target_distance_mm"])
        if not info["misaligned"]:
            inplane_err.append(float(info["tip_estimate_error_mm"]))
    record.success = bool(info["is_success"])
    record.failure = "" if record.success else (info["failure"] or "timeout")
    pairs = zip(trace.time_s, trace.target_distance_mm, strict=True)
    hits = [t for t, e in pairs if e <= tolerance]
    record.time_to_target_s = hits[0] if hits else math.nan
    record.peak_force_n = max(forces)
    record.tracking_rmse_mm = float(np.sqrt(np.mean(np.square(inplane_err)))) if inplane_err \
        else math.nan  # fmt: skip
    record.path_length_mm = float(np.sum(np.linalg.norm(np.diff(np.asarray(tips), axis=0), axis=1)))
    jerk = np.diff(np.asarray(depths), n=3) / dt**3
    record.jerk_rms_mm_s3 = float(np.sqrt(np.mean(jerk**2))) if jerk.size else 0.0
    record.detection_rate = float(np.mean(detected))
    record.gate_rejections = gated
    record.steps = len(trace.time_s)


def make_jobs(
    agent: Any,
    scenario: str | Scenario,
    episodes: int,
    seed: int = 0,
    *,
    agent_name: str | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    split: str = "tune",
) -> list[Job]:
    """The jobs of ``episodes`` seeded episodes of one agent in one scenario: episode ``i``
    resets with :func:`~needle_gym.seeds.split_seed` ``(split, seed, i)``."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: expected at least 1")
    sc = get_scenario(scenario)
    spec = AgentSpec(agent) if isinstance(agent, str) else agent
    name = agent_name or (spec.name if isinstance(spec, AgentSpec) else type(agent).__name__)
    return [Job(sc, spec, name, i, split_seed(split, seed, i), dict(env_overrides or {}))
            for i in range(episodes)]  # fmt: skip


def records_digest(records: Sequence[EpisodeRecord]) -> str:
    """SHA-256 of the records (sorted by scenario, agent, index; floats to 1e-9)."""
    rows = sorted((r.digest_row() for r in records),
                  key=lambda r: (r["scenario"], r["agent"], r["index"]))  # fmt: skip
    return hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()


def check_agents_build(pairs: Sequence[tuple[Scenario, Any]]) -> None:
    """Build each named agent once per control mode it will act in, here, before any episode:
    an agent that cannot be built (a typo, a corrupt zip, a missing plug-in) stops the run with
    its reason instead of turning every episode into an error record.

    Raises:
        ValueError: the first agent that cannot be built, and why.
    """
    for key in dict.fromkeys((a, s.control_mode) for s, a in pairs if isinstance(a, str)):
        if key in _AGENTS:
            continue
        try:
            _AGENTS[key] = make_agent(*key)  # the serial backend plays with this one
            _one_torch_thread()  # as a worker's agent: the same numbers on every backend
        except Exception as exc:  # noqa: BLE001  (any failure to build is the user's to see)
            raise ValueError(f"agent {key[0]!r} cannot be built for {key[1]} control: "
                             f"{type(exc).__name__}: {exc}") from None  # fmt: skip
