"""The benchmark's runner: seeded episodes of an agent in a scenario, one record each.

    records = evaluate("pd", "moving_target", episodes=100, seed=0, backend="processes")
    summarize_records(records)["success_rate"]

Episode ``i`` of a benchmark seeded with ``seed`` resets with
:func:`needle_gym.seeds.split_seed` ``(split, seed, i)``, the same in every scenario and for every
agent (paired comparisons): ``tune`` seeds unless ``split="test"`` is named.

The episodes run on a backend (:mod:`needle_gym.benchmark.backends`): ``serial``,
``processes`` (one worker per core) or ``ray``. Every backend gives the same records for the
same seeds; :func:`records_digest` lets anyone check. An episode that raises is recorded with
its seed and the error, and the rest completes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from needle_gym.benchmark.backends import EPISODE_TIMEOUT_S, run_jobs
from needle_gym.benchmark.jobs import EpisodeRecord, EpisodeTrace, make_jobs
from needle_gym.envs.scenarios import Scenario, get_scenario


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
    split: str = "tune",
    episode_timeout_s: float | None = EPISODE_TIMEOUT_S,
) -> list[EpisodeRecord] | tuple[list[EpisodeRecord], list[EpisodeTrace]]:
    """Run seeded evaluation episodes of ``agent`` in ``scenario``; one record per episode.

    Args:
        agent: A name for :func:`~needle_gym.benchmark.episodes.make_agent` (``"pd"``,
            ``"sb3:policy.zip"``, ...), built in each worker for the scenario's control mode;
            or an agent object with ``predict`` (it must pickle for ``processes`` and ``ray``).
        scenario: A scenario name, a YAML path or a :class:`Scenario`.
        episodes: How many (None: the scenario's default).
        seed: The block of seeds within the split (see :func:`~needle_gym.seeds.split_seed`).
        backend: ``serial``, ``processes`` or ``ray`` (see :mod:`.backends`).
        workers: Processes or Ray CPUs (None: one per core).
        ray_address: Join this Ray cluster instead of starting a local one.
        progress: A progress bar on stderr.
        env_overrides: Extra keyword overrides of ``gym.make`` (over the scenario's).
        with_traces: Also return each episode's time series.
        split: ``tune`` (screens and development), ``test`` (the reported benchmark only) or
            ``train``.
        episode_timeout_s: Wall-clock seconds after which a stuck episode is recorded as timed
            out and its worker replaced (``processes``, ``ray``; None: no limit).

    Returns:
        The records in episode order (and the traces, with ``with_traces``).
    """

    sc = get_scenario(scenario)
    jobs = make_jobs(agent, sc, sc.episodes if episodes is None else episodes, seed,
                     env_overrides=env_overrides, split=split)  # fmt: skip
    results = run_jobs(jobs, backend, workers=workers, ray_address=ray_address, progress=progress,
                       episode_timeout_s=episode_timeout_s)  # fmt: skip
    records = [r for r, _ in results]
    return (records, [t for _, t in results]) if with_traces else records
