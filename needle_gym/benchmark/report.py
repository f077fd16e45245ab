"""A benchmark: scenarios x agents x episodes, its results and its run folder.

    result = run_benchmark(["default", "moving_target"], ["pd"], episodes=100, backend="processes")
    write_report(result, new_run_dir())  # report.md, results.json, records.csv, plots

``results.json`` holds ``scenarios.<name>.<agent>`` (the figures of
:func:`~needle_gym.benchmark.summary.summarize_records`), ``comparisons.<name>.<agent>_vs_<ref>``
when several agents ran, ``backend``, ``records_digest`` and what ran (versions, seeds); with
``best_classical`` among the agents, ``verdict`` (:mod:`needle_gym.benchmark.verdict`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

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
from needle_gym.benchmark.statistics import (
    hierarchical_bootstrap_ci,
    interquartile_mean,
    mean_paired_improvement,
)
from needle_gym.benchmark.summary import (
    FIGURES,
    compare_agents,
    normalised_score,
    summarize_records,
)
from needle_gym.benchmark.verdict import headline_lines, verdict_of
from needle_gym.envs.scenarios import Scenario, get_scenario
from needle_gym.io import atomic_write, write_csv, write_json
from needle_gym.registry import (
    Resolved,
    agent_category,
    agent_control_modes,
    agent_members,
    resolve_agent,
)
from needle_gym.seeds import split_seed

# the agent the others are compared with: the best tuned classical controller when it ran
REFERENCE_AGENTS = ("best_classical", "pd")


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
    # per scenario, the names each agent's records carry: [agent], or its training seeds
    members: dict[str, dict[str, list[str]]] = field(default_factory=dict)

    def records_of(self, scenario: Scenario) -> list[EpisodeRecord]:
        return [r for r in self.records if r.scenario == scenario.label]

    def groups_of(self, scenario: Scenario, agent: str) -> dict[str, list[EpisodeRecord]]:
        """``agent``'s records in ``scenario`` by the name they carry: one group, or one per
        training seed (``ppo:seed0``, ...)."""
        names = self.members.get(scenario.name, {}).get(agent, [agent])
        records = self.records_of(scenario)
        return {n: [r for r in records if r.agent == n] for n in names}

    def owned_records(self, scenario: Scenario) -> list[EpisodeRecord]:
        """The scenario's records, each named for the agent that ran it (``ppo`` for
        ``ppo:seed3``): what pooled figures and plots group by."""
        owner = {n: a for a, names in self.members.get(scenario.name, {}).items() for n in names}
        return [replace(r, agent=owner.get(r.agent, r.agent)) for r in self.records_of(scenario)]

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
            "members": self.members,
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
    not_run, pairs, resolved, players = plan_agents(chosen, agents)
    left_out = {(n["scenario"], n["agent"]) for n in not_run}
    members: dict[str, dict[str, list[str]]] = {s.name: {} for s in chosen}
    jobs = []
    for s, a in pairs:
        r, ps = resolved[s.name, a], players[s.name, a]
        names = [a] if ps == [r.name] else ps  # a record is named for the seed it played
        members[s.name][a] = names
        overrides = merge_overrides(env_overrides, r.env_overrides)
        jobs += [job for p, n in zip(ps, names, strict=True)
                 for job in make_jobs(p, s, counts[s.name], seed, agent_name=n,
                                      env_overrides=overrides, split=split)]  # fmt: skip
    run = run_journaled(jobs, backend, journal, workers=workers, ray_address=ray_address,
                        progress=progress, episode_timeout_s=episode_timeout_s)  # fmt: skip
    result = BenchmarkResult(chosen, list(agents), counts, seed, backend, run.records, run.traces,
                             run.wall_s, workers, not_run=not_run, resumed=run.resumed,
                             split=split, members=members)  # fmt: skip
    result.table = {s.name: {a: {"category": agent_category(a),
                                 "plays": resolved[s.name, a].label or a,
                                 **agent_figures(result, s, a)}
                             for a in agents if (s.name, a) not in left_out}
                    for s in chosen}  # fmt: skip
    result.comparisons = comparisons_of(result)
    return result


def _scores(records: Sequence[EpisodeRecord]) -> np.ndarray:
    return np.array([normalised_score(r) for r in records if not r.error])


def agent_figures(result: BenchmarkResult, scenario: Scenario, agent: str) -> dict[str, Any]:
    """The figures of ``agent`` in ``scenario`` over all its records (every training seed's),
    the IQM's interval bootstrapped over seeds then episodes, and each seed's own figures."""
    groups = result.groups_of(scenario, agent)
    out = summarize_records([r for g in groups.values() for r in g], seed=result.seed)
    scores = [sc for sc in (_scores(g) for g in groups.values()) if sc.size]
    if scores:
        out["score_iqm_ci95"] = list(hierarchical_bootstrap_ci(scores, seed=result.seed)[1:])
    if list(groups) != [agent]:
        out["training_seeds"] = len(groups)
        out["seeds"] = {name.partition(":")[2] or name: {
            "success_rate": float(np.mean([r.success for r in g if not r.error]))
            if any(not r.error for r in g) else None,
            "score_iqm": float(interquartile_mean(_scores(g))) if _scores(g).size else None,
            "episodes": sum(not r.error for r in g)} for name, g in groups.items()}  # fmt: skip
    return out


def plan_agents(scenarios: Sequence[Scenario], agents: Sequence[str]) -> tuple[
        list[dict[str, str]], list[tuple[Scenario, str]], dict[tuple[str, str], Resolved],
        dict[tuple[str, str], list[str]]]:  # fmt: skip
    """Who plays where, with every player built once here, before any episode.

    Returns ``(not_run, pairs, resolved, players)``: the pairs left out (other control mode),
    the (scenario, agent) pairs that run, what each name stands for in each scenario (the tuned
    pick of ``best_classical``, with its sensing) and the agents that play it (every training
    seed of a learned algorithm, ``ppo:seed3``, each its own records; else the one).

    Raises:
        ValueError: an agent that acts in none of the scenarios, cannot be resolved in one (no
            tuned gains) or cannot be built, with the reason.
    """
    not_run = not_applicable(scenarios, agents)
    left_out = {(n["scenario"], n["agent"]) for n in not_run}
    pairs = [(s, a) for s in scenarios for a in agents if (s.name, a) not in left_out]
    resolved = {(s.name, a): resolve_agent(a, s.name) for s, a in pairs}
    players = {(s.name, a): agent_members(resolved[s.name, a].name, s.control_mode)
               for s, a in pairs}  # fmt: skip
    check_agents_build([(s, p) for s, a in pairs for p in players[s.name, a]])
    return not_run, pairs, resolved, players


def merge_overrides(run: Mapping[str, Any] | None, agent: Mapping[str, Any]) -> dict[str, Any]:
    """The run's ``gym.make`` overrides with an agent's own over them, section by section (the
    upper bound's oracle sensing wins over a run's ``--sensing``)."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in (run or {}).items()}
    for key, value in agent.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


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


def reference_agent(agents: Sequence[str]) -> str:
    """The first of :data:`REFERENCE_AGENTS` that ran, else the first agent."""
    return next((a for a in REFERENCE_AGENTS if a in agents), agents[0])


def comparisons_of(result: BenchmarkResult) -> dict[str, dict[str, Any]]:
    """Every other agent against the reference: ``best_classical`` if it ran, else PD, else
    the first agent."""
    ref = reference_agent(result.agents)
    by_scenario = {s.name: result.owned_records(s) for s in result.scenarios}
    out: dict[str, dict[str, Any]] = {s.name: {} for s in result.scenarios}
    out["overall"] = {}
    for agent in result.agents:
        if agent == ref:
            continue
        c = compare_agents(by_scenario, agent, ref, seed=result.seed)
        for name, figures in c["per_scenario"].items():
            sc = next(s for s in result.scenarios if s.name == name)
            paired = paired_comparison(result, sc, agent, ref)
            out[name][f"{agent}_vs_{ref}"] = {**figures, **paired}
        out["overall"][f"{agent}_vs_{ref}"] = c["overall"]
    return {k: v for k, v in out.items() if v}


def paired_comparison(result: BenchmarkResult, scenario: Scenario, agent: str,
                      reference: str) -> dict[str, Any]:  # fmt: skip
    """The probability of improvement of ``agent`` over ``reference`` in one scenario, paired
    by episode seed (both played the same episodes), bootstrapped over ``agent``'s training
    seeds then episodes; ``{}`` when no episode pairs up (then the unpaired figure stands)."""
    ref = {r.seed: normalised_score(r) for g in result.groups_of(scenario, reference).values()
           for r in g if not r.error}  # fmt: skip
    pairs = []
    for records in result.groups_of(scenario, agent).values():
        rows = [(normalised_score(r), ref[r.seed]) for r in records
                if not r.error and r.seed in ref]  # fmt: skip
        if rows:
            pairs.append(np.array(rows))
    if not pairs:
        return {}
    point, low, high = hierarchical_bootstrap_ci(pairs, mean_paired_improvement, seed=result.seed)
    return {"probability_of_improvement": point, "probability_of_improvement_ci95": [low, high],
            "paired_episodes": int(sum(len(p) for p in pairs)),
            "training_seeds": len(pairs)}  # fmt: skip


# ----------------------------------------------------------------------------- the folder


def write_report(result: BenchmarkResult, out: Path, plots: bool = True
                 ) -> dict[str, Any] | None:  # fmt: skip
    """Write report.md, results.json, records.csv and the plots into ``out``; returns the
    verdict on learning (:mod:`needle_gym.benchmark.verdict`), None without ``best_classical``."""
    out = Path(out)
    data = result.to_json()
    verdict = verdict_of(data)
    write_json(out / "results.json", {**data, **({"verdict": verdict} if verdict else {})})
    write_csv(out / "records.csv", [asdict(r) for r in result.records])
    if plots:
        _plots(result, out)
    atomic_write(out / "report.md", report_markdown(result, verdict))
    return verdict


def _plots(result: BenchmarkResult, out: Path) -> None:

    bp.plot_success(result.table, out / "success.png")
    records = {s.name: result.owned_records(s) for s in result.scenarios}
    bp.plot_final_errors(records, out / "final_error.png")
    first = {}
    for s in result.scenarios:
        names = set(result.groups_of(s, result.agents[0]))
        for r, t in zip(result.records, result.traces, strict=True):
            if r.scenario == s.label and r.agent in names and t.time_s:
                first[s.name] = t
                break
    if first:
        bp.plot_tip_error(first, out / "tip_error_vs_time.png")
    bp.plot_performance_profile([r for rs in records.values() for r in rs],
                                out / "performance_profile.png")  # fmt: skip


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
            plays = f.get("plays", agent)
            label = agent if plays == agent else f"{agent}: {plays}"
            if f.get("training_seeds"):
                n = f["training_seeds"]
                label += f" ({n} seed{'' if n == 1 else 's'})"
            rows.append([name, label,
                         f.get("category", ""),
                         f"{_number(f['success_rate'])} {_interval(f['success_ci95'])}",
                         f"{_number(f['final_error_mm_median'])} "
                         f"{_interval(f['final_error_mm_ci95'])}",
                         _number(f["time_to_target_s_median"], ".1f"),
                         _number(f["peak_force_n_median"]), _number(f["detection_rate_mean"]),
                         f"{f['episodes']}{errors}"])  # fmt: skip
    return rows


RESULT_HEADERS = ("scenario", "agent", "category", "success [95% CI]",
                  "final error mm, median [95% CI]", "time to target s", "peak force N",
                  "detection rate", "episodes")  # fmt: skip


def report_markdown(result: BenchmarkResult, verdict: Mapping[str, Any] | None = None) -> str:
    """The run folder's report.md, the verdict on learning first where there is one."""
    lines = [f"# Benchmark: {', '.join(result.agents)} in {len(result.scenarios)} scenarios", ""]
    if verdict:
        lines += ["## Verdict", "", *headline_lines(verdict), "", "## Every agent", ""]
    lines += [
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
