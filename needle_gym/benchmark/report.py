"""A benchmark: scenarios x agents x episodes, its results and its run folder.

    result = run_benchmark(["default", "moving_target"], ["pd"], episodes=100, backend="processes")
    write_report(result, new_run_dir())  # report.md, results.json, records.csv, plots

``results.json`` holds ``scenarios.<name>.<agent>`` (the figures of
:func:`~needle_gym.benchmark.summary.summarize_records`), ``comparisons.<name>.<agent>_vs_<ref>``
when several agents ran, ``backend``, ``records_digest`` and what ran (versions, seeds).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from needle_gym.benchmark import plots as bp
from needle_gym.benchmark.backends import EPISODE_TIMEOUT_S
from needle_gym.benchmark.jobs import (
    EpisodeRecord,
    EpisodeTrace,
    check_agents_build,
    make_jobs,
    records_digest,
)
from needle_gym.benchmark.journal import run_journaled
from needle_gym.benchmark.summary import FIGURES, compare_agents, summarize_records
from needle_gym.envs.scenarios import Scenario, get_scenario
from needle_gym.io import atomic_write, write_csv, write_json
from needle_gym.registry import agent_control_modes
from needle_gym.seeds import split_seed

REFERENCE_AGENT = "pd"


@dataclass
class BenchmarkResult:
    """What a benchmark ran and what it measured."""

    scenarios: list[Scenario]
    agents: list[str]
    episodes: dict[str, int]
    seed: int
    backend: str
    records: list[EpisodeRecord]
    traces: list[EpisodeTrace]
    wall_s: float
    workers: int | None = None
    table: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    comparisons: dict[str, dict[str, Any]] = field(default_factory=dict)
    not_run: list[dict[str, str]] = field(default_factory=list)  # agent x scenario left out
    resumed: int = 0  # episodes taken from the journal of an earlier, stopped run
    split: str = "tune"  # the seed stream: test only when the run was named a test

    def records_of(self, scenario: Scenario) -> list[EpisodeRecord]:
        return [r for r in self.records if r.scenario == scenario.label]

    def to_json(self) -> dict[str, Any]:
        """The results.json object (and the command's ``--json`` line)."""
        return {
            "scenarios": self.table,
            "comparisons": self.comparisons,
            "backend": self.backend,
            "workers": self.workers,
            "records_digest": records_digest(self.records),
            "agents": self.agents,
            "scenario_versions": {s.name: s.version for s in self.scenarios},
            "episodes": self.episodes,
            "seed": self.seed,
            "split": self.split,
            "errors": [{"scenario": r.scenario, "agent": r.agent, "seed": r.seed,
                        "error": r.error} for r in self.records if r.error],  # fmt: skip
            "not_run": self.not_run,
            "wall_s": self.wall_s,
            "episodes_resumed": self.resumed,
        }


def run_benchmark(
    scenarios: Sequence[str | Scenario],
    agents: Sequence[str],
    episodes: int | None = None,
    seed: int = 0,
    backend: str = "processes",
    *,
    workers: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    env_overrides: Mapping[str, Any] | None = None,
    journal: str | Path | None = None,
    split: str = "tune",
    episode_timeout_s: float | None = EPISODE_TIMEOUT_S,
) -> BenchmarkResult:
    """Run every agent in every scenario (all episodes in one pool) and summarize.

    Args:
        scenarios: Names, YAML paths or :class:`Scenario` objects.
        agents: Agent names (see :func:`~needle_gym.registry.make_agent`).
        episodes: Episodes per scenario and agent (None: each scenario's default).
        seed: The block of seeds within the split (episode ``i`` has the same reset seed in
            every scenario: :func:`~needle_gym.seeds.split_seed`).
        backend: ``serial``, ``processes`` or ``ray``.
        workers: Processes or Ray CPUs (None: one per core).
        ray_address: Join this Ray cluster.
        progress: A progress bar over all episodes.
        env_overrides: Keyword overrides of ``gym.make`` over every scenario's (e.g.
            ``{"env": {"tip_sensing": "oracle"}}``).
        journal: A :class:`~needle_gym.benchmark.journal.EpisodeJournal` file: every finished
            episode is appended, and those it holds are not run again (a stopped benchmark
            resumes with the records of one run straight through; the episodes taken from it
            have no time series for the plots).
        episode_timeout_s: Wall-clock seconds after which a stuck episode is recorded as timed
            out and its worker replaced (``processes``, ``ray``; None: no limit).
        split: The seed stream: ``tune`` for screens and development, ``test`` for the
            reported benchmark only (recorded in the results), ``train``.
    """
    if not agents:
        raise ValueError("agents: give at least one")
    chosen = [get_scenario(s) for s in scenarios]
    counts = {s.name: s.episodes if episodes is None else episodes for s in chosen}
    not_run = not_applicable(chosen, agents)
    left_out = {(n["scenario"], n["agent"]) for n in not_run}
    pairs = [(s, a) for s in chosen for a in agents if (s.name, a) not in left_out]
    check_agents_build(pairs)
    jobs = [job for s, a in pairs
            for job in make_jobs(a, s, counts[s.name], seed, env_overrides=env_overrides,
                                 split=split)]  # fmt: skip
    run = run_journaled(jobs, backend, journal, workers=workers, ray_address=ray_address,
                        progress=progress, episode_timeout_s=episode_timeout_s)  # fmt: skip
    result = BenchmarkResult(chosen, list(agents), counts, seed, backend, run.records, run.traces,
                             run.wall_s, workers, not_run=not_run, resumed=run.resumed,
                             split=split)  # fmt: skip
    result.table = {s.name: {a: summarize_records([r for r in result.records_of(s)
                                                   if r.agent == a], seed=seed)
                             for a in agents if (s.name, a) not in left_out}
                    for s in chosen}  # fmt: skip
    result.comparisons = comparisons_of(result)
    return result


def not_applicable(scenarios: Sequence[Scenario], agents: Sequence[str]) -> list[dict[str, str]]:
    """The agent x scenario pairs left out: the agent does not act in the scenario's control
    mode (the dwell rule, a policy shipped for one mode only). An agent that acts in none of
    the chosen scenarios is an error, not a silent empty run."""

    out = []
    for agent in agents:
        modes = agent_control_modes(agent) if isinstance(agent, str) else None
        if modes is None:
            continue
        skipped = [s for s in scenarios if s.control_mode not in modes]
        if len(skipped) == len(scenarios):
            raise ValueError(f"agent {agent!r} acts in {' and '.join(modes) or 'no'} control: "
                             "none of the chosen scenarios is")  # fmt: skip
        out += [{"scenario": s.name, "agent": agent,
                 "reason": f"{agent} acts in {' and '.join(modes)} control, the scenario is "
                           f"in {s.control_mode}"} for s in skipped]  # fmt: skip
    return out


def comparisons_of(result: BenchmarkResult) -> dict[str, dict[str, Any]]:
    """Every other agent against PD (or the first agent when PD did not run)."""
    ref = REFERENCE_AGENT if REFERENCE_AGENT in result.agents else result.agents[0]
    by_scenario = {s.name: result.records_of(s) for s in result.scenarios}
    out: dict[str, dict[str, Any]] = {s.name: {} for s in result.scenarios}
    out["overall"] = {}
    for agent in result.agents:
        if agent == ref:
            continue
        c = compare_agents(by_scenario, agent, ref, seed=result.seed)
        for name, figures in c["per_scenario"].items():
            out[name][f"{agent}_vs_{ref}"] = figures
        out["overall"][f"{agent}_vs_{ref}"] = c["overall"]
    return {k: v for k, v in out.items() if v}


# ----------------------------------------------------------------------------- the folder


def write_report(result: BenchmarkResult, out: Path, plots: bool = True) -> Path:
    """Write report.md, results.json, records.csv and the plots into ``out``; returns it."""
    out = Path(out)
    write_json(out / "results.json", result.to_json())
    write_csv(out / "records.csv", [asdict(r) for r in result.records])
    if plots:
        _plots(result, out)
    atomic_write(out / "report.md", report_markdown(result))
    return out


def _plots(result: BenchmarkResult, out: Path) -> None:

    bp.plot_success(result.table, out / "success.png")
    records = {s.name: result.records_of(s) for s in result.scenarios}
    bp.plot_final_errors(records, out / "final_error.png")
    first = {}
    for s in result.scenarios:
        for r, t in zip(result.records, result.traces, strict=True):
            if r.scenario == s.label and r.agent == result.agents[0] and t.time_s:
                first[s.name] = t
                break
    if first:
        bp.plot_tip_error(first, out / "tip_error_vs_time.png")
    bp.plot_performance_profile(result.records, out / "performance_profile.png")


def _interval(v: Any) -> str:
    return "" if not v else f"[{v[0]:.2f}, {v[1]:.2f}]"


def _number(v: Any, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def results_rows(table: dict[str, dict[str, dict[str, Any]]]) -> list[list[str]]:
    """One row per scenario and agent: success [CI], final error median [CI], time, force."""
    rows = []
    for name, per_agent in table.items():
        for agent, f in per_agent.items():
            errors = f" ({f['errors']} errors)" if f["errors"] else ""
            rows.append([name, agent,
                         f"{_number(f['success_rate'])} {_interval(f['success_ci95'])}",
                         f"{_number(f['final_error_mm_median'])} "
                         f"{_interval(f['final_error_mm_ci95'])}",
                         _number(f["time_to_target_s_median"], ".1f"),
                         _number(f["peak_force_n_median"]), _number(f["detection_rate_mean"]),
                         f"{f['episodes']}{errors}"])  # fmt: skip
    return rows


RESULT_HEADERS = ("scenario", "agent", "success [95% CI]", "final error mm, median [95% CI]",
                  "time to target s", "peak force N", "detection rate", "episodes")  # fmt: skip


def report_markdown(result: BenchmarkResult) -> str:
    """The run folder's report.md."""
    lines = [f"# Benchmark: {', '.join(result.agents)} in {len(result.scenarios)} scenarios", "",
             f"Backend `{result.backend}`, the `{result.split}` split's block {result.seed} "
             f"(reset seeds from {split_seed(result.split, result.seed, 0):,}), wall time "
             f"{result.wall_s:.0f} s, records digest `{records_digest(result.records)[:16]}`.", "",
             "| " + " | ".join(RESULT_HEADERS) + " |",
             "|" + "---|" * len(RESULT_HEADERS)]  # fmt: skip
    lines += ["| " + " | ".join(row) + " |" for row in results_rows(result.table)]
    lines += ["", "## Scenarios", ""]
    lines += [f"- **{s.name}** (v{s.version}): {s.summary}" for s in result.scenarios]
    if result.comparisons:
        lines += ["", "## Comparisons (normalised score; PoI = probability of improvement)", "",
                  "| scenario | comparison | PoI [95% CI] | score IQM | reference IQM | "
                  "Mann-Whitney p (final error) |", "|---|---|---|---|---|---|"]  # fmt: skip
        for name, per in result.comparisons.items():
            for label, c in per.items():
                if name == "overall":
                    lines.append(f"| all | {label} | {c['mean_probability_of_improvement']:.2f} "
                                 f"{_interval(c['mean_probability_of_improvement_ci95'])} | "
                                 f"IQM difference {c['iqm_difference']:.2f} "
                                 f"{_interval(c['iqm_difference_ci95'])} | | |")  # fmt: skip
                    continue
                lines.append(f"| {name} | {label} | {c['probability_of_improvement']:.2f} "
                             f"{_interval(c['probability_of_improvement_ci95'])} | "
                             f"{c['score_iqm']:.2f} | {c['reference_score_iqm']:.2f} | "
                             f"{_number(c['mann_whitney_p_value'], '.3g')} |")  # fmt: skip
    if result.not_run:
        lines += ["", "## Not run", ""]
        lines += [f"- {n['scenario']} {n['agent']}: {n['reason']}" for n in result.not_run]
    errors = [r for r in result.records if r.error]
    if errors:
        lines += ["", "## Episodes that failed to run", ""]
        lines += [f"- {r.scenario} {r.agent} seed {r.seed}: {r.error}" for r in errors]
    lines += ["", "Figures: success.png, final_error.png, tip_error_vs_time.png, "
              "performance_profile.png; per-episode records: records.csv; all figures: "
              f"results.json ({', '.join(FIGURES)})."]  # fmt: skip
    return "\n".join(lines) + "\n"
