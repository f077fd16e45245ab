"""The benchmark's runner: seeded episodes of an agent in a scenario, one record each.

    records = evaluate("pd", "moving_target", episodes=100, seed=0, backend="processes")
    summarize_records(records)["success_rate"]

Episode ``i`` of a benchmark seeded with ``seed`` resets with :func:`evaluation_seed` ``(seed,
i)``, the same in every scenario and for every agent (paired comparisons), and from a range
disjoint from training seeds: training uses seeds below :data:`EVAL_SEED_BASE` (``needle-gym
train`` refuses others), evaluation seeds are ``EVAL_SEED_BASE + seed * SEEDS_PER_BENCHMARK + i``.

The episodes run on a backend (:mod:`needle_gym.evaluation.backends`): ``serial``,
``processes`` (one worker per core) or ``ray``. Every backend gives the same records for the
same seeds; :func:`records_digest` lets anyone check. An episode that raises is recorded with
its seed and the error, and the rest completes.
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
from needle_gym.envs.scenarios import Scenario, get_scenario

EVAL_SEED_BASE = 1_000_000_000  # training seeds lie below; evaluation seeds from here
SEEDS_PER_BENCHMARK = 100_000  # episodes a benchmark seed can hold (and benchmark seeds < 10^4)
MAX_BENCHMARK_SEED = 9_999


def evaluation_seed(seed: int, index: int) -> int:
    """The reset seed of episode ``index`` of a benchmark seeded with ``seed``.

    Raises:
        ValueError: a benchmark seed outside [0, 9999] or an index outside [0, 99999].
    """
    if not 0 <= seed <= MAX_BENCHMARK_SEED:
        raise ValueError(f"seed={seed}: benchmark seeds are 0..{MAX_BENCHMARK_SEED}")
    if not 0 <= index < SEEDS_PER_BENCHMARK:
        raise ValueError(f"episode index {index}: expected 0..{SEEDS_PER_BENCHMARK - 1}")
    return EVAL_SEED_BASE + seed * SEEDS_PER_BENCHMARK + index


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
    agent: Any  # a name for make_agent, or an agent object (must pickle off the serial backend)
    agent_name: str
    index: int
    seed: int
    env_overrides: Mapping[str, Any] = field(default_factory=dict)


_AGENTS: dict[tuple[str, str], Any] = {}  # per worker: an agent is loaded once, not per episode


def _agent_for(job: Job) -> Any:
    if not isinstance(job.agent, str):
        return job.agent
    from needle_gym.evaluation.episodes import make_agent

    key = (job.agent, job.scenario.control_mode)
    if key not in _AGENTS:
        _AGENTS[key] = make_agent(*key)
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
    from needle_gym.evaluation.episodes import play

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
) -> list[Job]:
    """The jobs of ``episodes`` seeded episodes of one agent in one scenario."""
    if episodes < 1:
        raise ValueError(f"episodes={episodes}: expected at least 1")
    sc = get_scenario(scenario)
    name = agent_name or (agent if isinstance(agent, str) else type(agent).__name__)
    return [Job(sc, agent, name, i, evaluation_seed(seed, i), dict(env_overrides or {}))
            for i in range(episodes)]  # fmt: skip


def evaluate(
    agent: Any,
    scenario: str | Scenario,
    episodes: int | None = None,
    seed: int = 0,
    backend: str = "processes",
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    env_overrides: Mapping[str, Any] | None = None,
    with_traces: bool = False,
) -> list[EpisodeRecord] | tuple[list[EpisodeRecord], list[EpisodeTrace]]:
    """Run seeded evaluation episodes of ``agent`` in ``scenario``; one record per episode.

    Args:
        agent: A name for :func:`~needle_gym.evaluation.episodes.make_agent` (``"pd"``,
            ``"sb3:policy.zip"``, ...), built in each worker for the scenario's control mode;
            or an agent object with ``predict`` (it must pickle for ``processes`` and ``ray``).
        scenario: A scenario name, a YAML path or a :class:`Scenario`.
        episodes: How many (None: the scenario's default).
        seed: The benchmark's seed (see :func:`evaluation_seed`).
        backend: ``serial``, ``processes`` or ``ray`` (see :mod:`.backends`).
        workers: Processes or Ray CPUs (None: one per core).
        ray_address: Join this Ray cluster instead of starting a local one.
        progress: A progress bar on stderr.
        env_overrides: Extra keyword overrides of ``gym.make`` (over the scenario's).
        with_traces: Also return each episode's time series.

    Returns:
        The records in episode order (and the traces, with ``with_traces``).
    """
    from needle_gym.evaluation.backends import run_jobs

    sc = get_scenario(scenario)
    jobs = make_jobs(agent, sc, sc.episodes if episodes is None else episodes, seed,
                     env_overrides=env_overrides)  # fmt: skip
    results = run_jobs(jobs, backend, workers=workers, ray_address=ray_address, progress=progress)
    records = [r for r, _ in results]
    return (records, [t for _, t in results]) if with_traces else records


def records_digest(records: Sequence[EpisodeRecord]) -> str:
    """SHA-256 of the records (sorted by scenario, agent, index; floats to 1e-9)."""
    rows = sorted((r.digest_row() for r in records),
                  key=lambda r: (r["scenario"], r["agent"], r["index"]))  # fmt: skip
    return hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()
