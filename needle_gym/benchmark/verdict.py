"""The benchmark's verdict on learning: does a learned agent beat the tuned classical ladder?

A learned agent **beats** ``best_classical`` in a scenario when its probability of improvement
(paired by episode seed, bootstrapped over its training seeds then episodes) has a 95 %
interval wholly above 0.5 and its success rate is no lower; it **loses** when that interval
lies wholly below 0.5, or when the interval holds 0.5 but its success rate is lower by more
than the episodes can hide (the two success intervals do not meet); otherwise there is **no
finding**. Only reinforcement learning (category ``rl``) counts toward the goal; imitation and
the oracle-sensing upper bound are reported beside it, never counted as learning.

The goal is judged on the best RL algorithm among those that ran over at least
:data:`MIN_SEEDS` training seeds (fewer seeds are judged and shown, not eligible): the most
headroom wins, ties broken by the mean probability of improvement over the headroom scenarios
(the nearer attempt), so that the algorithm named is the best attempt, never the first name.

:func:`learning_verdict` reads a benchmark's results.json object; the docs page and the
README's headline are rendered from what it returns, so that no figure is typed in by hand.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from needle_gym.benchmark.headroom import load_headroom

REFERENCE = "best_classical"
GOAL_SCENARIOS = 2  # headroom scenarios the best RL algorithm must win for the goal
COUNTED = ("rl",)  # categories that count as learning
MIN_SEEDS = 5  # training seeds an RL algorithm needs to be judged for the goal
BESIDE = ("imitation", "oracle")  # reported, never counted


def outcome(agent: Mapping[str, Any], reference: Mapping[str, Any],
            comparison: Mapping[str, Any]) -> str:  # fmt: skip
    """``beats``, ``loses`` or ``no finding`` (see the module's doc)."""
    low, high = comparison["probability_of_improvement_ci95"]
    if low > 0.5 and agent["success_rate"] >= reference["success_rate"]:
        return "beats"
    if high < 0.5 or agent["success_ci95"][1] < reference["success_ci95"][0]:
        return "loses"
    return "no finding"


def learning_verdict(result: Mapping[str, Any], headroom: Sequence[str]) -> dict[str, Any]:
    """Per scenario, every agent against ``best_classical``; and whether the goal is met: the
    best RL algorithm beats it on at least :data:`GOAL_SCENARIOS` headroom scenarios.

    Args:
        result: a benchmark's results.json object, with ``best_classical`` among its agents.
        headroom: the scenarios with headroom (``configs/benchmark/headroom.yaml``).

    Raises:
        ValueError: the run has no ``best_classical`` to judge against.
    """
    if REFERENCE not in result.get("agents", ()):
        raise ValueError(f"the verdict judges against {REFERENCE}; this run's agents are "
                         f"{', '.join(result.get('agents', ())) or 'none'}")  # fmt: skip
    scenarios: dict[str, Any] = {}
    for name, per_agent in result["scenarios"].items():
        ref = per_agent[REFERENCE]
        rows = {}
        for agent, figures in per_agent.items():
            c = result.get("comparisons", {}).get(name, {}).get(f"{agent}_vs_{REFERENCE}")
            if agent == REFERENCE or c is None or "probability_of_improvement_ci95" not in c:
                continue
            rows[agent] = {"category": figures["category"],
                           "training_seeds": figures.get("training_seeds"),
                           "success_rate": figures["success_rate"],
                           "probability_of_improvement": c["probability_of_improvement"],
                           "probability_of_improvement_ci95": c[
                               "probability_of_improvement_ci95"],
                           "outcome": outcome(figures, ref, c)}  # fmt: skip
        scenarios[name] = {"headroom": name in headroom, "best_classical": ref.get("plays"),
                           "best_classical_success": ref["success_rate"], "agents": rows}
    algorithms = sorted({a for s in scenarios.values() for a, r in s["agents"].items()
                         if r["category"] in COUNTED})  # fmt: skip
    wins = {a: [n for n, s in scenarios.items() if s["headroom"]
                and s["agents"].get(a, {}).get("outcome") == "beats"] for a in algorithms}
    judged = [n for n, s in scenarios.items() if s["headroom"]]

    def seeds(a: str) -> int:
        return max(int(s["agents"][a].get("training_seeds") or 1)
                   for s in scenarios.values() if a in s["agents"])

    def mean_poi(a: str) -> float:
        p = [scenarios[n]["agents"][a]["probability_of_improvement"] for n in judged
             if a in scenarios[n]["agents"]]
        return sum(p) / len(p) if p else 0.0

    eligible = [a for a in algorithms if seeds(a) >= MIN_SEEDS]
    best = max(eligible, key=lambda a: (len(wins[a]), mean_poi(a)), default=None)
    return {"reference": REFERENCE, "split": result.get("split"), "episodes":
            result.get("episodes"), "scenarios": scenarios, "headroom": judged,
            "wins": wins, "best_algorithm": best, "min_seeds": MIN_SEEDS,
            "not_eligible": {a: seeds(a) for a in algorithms if a not in eligible},
            "goal": {"scenarios": GOAL_SCENARIOS,
                     "met": best is not None and len(wins[best]) >= GOAL_SCENARIOS}}


def verdict_of(result: Mapping[str, Any]) -> dict[str, Any] | None:
    """:func:`learning_verdict` of a run with ``best_classical`` in it, its headroom scenarios
    from ``configs/benchmark/headroom.yaml`` (none before it is measured); None without it."""
    if REFERENCE not in result.get("agents", ()):
        return None
    headroom = load_headroom()
    return learning_verdict(result, headroom["headroom"] if headroom else [])


def headline_lines(verdict: Mapping[str, Any]) -> list[str]:
    """The verdict in a few sentences and one table (markdown): the README's headline."""
    judged, best = verdict["headroom"], verdict["best_algorithm"]
    n_best = len(verdict["wins"].get(best, [])) if best else 0
    if best is None:
        lines = [f"No RL algorithm ran over at least {verdict.get('min_seeds', MIN_SEEDS)} "
                 "training seeds: the run judges no learning."]
    elif verdict["goal"]["met"]:
        lines = [f"**Learning helps here**: `{best}` beats the tuned classical ladder "
                 f"(`{REFERENCE}`) on {n_best} of {len(judged)} headroom scenarios "
                 f"({', '.join(verdict['wins'][best])})."]  # fmt: skip
    else:
        where = f" ({', '.join(verdict['wins'][best])})" if n_best else ""
        lines = [f"**Learning does not beat the tuned classical ladder** (`{REFERENCE}`), "
                 f"the goal being {verdict['goal']['scenarios']} headroom scenarios won: the "
                 f"best RL algorithm, `{best}`, beats it on {n_best} of {len(judged)}{where}"
                 + _attempt(verdict, best) + "."]  # fmt: skip
    if best is not None and verdict.get("not_eligible"):
        shown = ", ".join(f"`{a}` ({n} seeds)" for a, n in verdict["not_eligible"].items())
        lines[0] += (f" Judged over at least {verdict['min_seeds']} training seeds; {shown} "
                     "shown, not counted.")
    if verdict.get("split") != "test":
        lines += ["", f"*On the `{verdict.get('split')}` split: a development run, not a result "
                  "to quote (the reported benchmark runs on `test`).*"]  # fmt: skip
    lines += ["", "| scenario | best classical (success) | " + " | ".join(
        _agents(verdict)) + " |", "|---|---|" + "---|" * len(_agents(verdict))]
    for name, s in verdict["scenarios"].items():
        cells = []
        for agent in _agents(verdict):
            r = s["agents"].get(agent)
            cells.append("-" if r is None else
                         f"{r['outcome']}: {r['success_rate']:.2f}, PoI "
                         f"{r['probability_of_improvement_ci95'][0]:.2f}-"
                         f"{r['probability_of_improvement_ci95'][1]:.2f}")  # fmt: skip
        label = f"`{name}`" + (" (headroom)" if s["headroom"] else "")
        lines.append(f"| {label} | {s['best_classical']} ({s['best_classical_success']:.2f}) | "
                     + " | ".join(cells) + " |")
    lines += ["", "Each cell: the outcome against the best classical controller, the success "
              "rate and the 95 % interval of the probability of improvement (paired by episode, "
              "over training seeds then episodes). Imitation and the oracle-sensing upper bound "
              "are shown beside, never counted as learning."]  # fmt: skip
    return lines


def _attempt(verdict: Mapping[str, Any], agent: str) -> str:
    """``: on `hard` 0.74 against 0.83 (PoI 0.40-0.59), ...``: the attempt's figures on each
    headroom scenario, success against the reference's."""
    parts = []
    for name in verdict["headroom"]:
        s = verdict["scenarios"][name]
        r = s["agents"].get(agent)
        if r is not None:
            lo, hi = r["probability_of_improvement_ci95"]
            parts.append(f"on `{name}` it succeeds in {r['success_rate']:.2f} of the episodes "
                         f"against {s['best_classical_success']:.2f} (PoI {lo:.2f}-{hi:.2f})")
    return ": " + "; ".join(parts) if parts else ""


def _agents(verdict: Mapping[str, Any]) -> list[str]:
    """Every judged agent, RL first, then imitation, the upper bound and the rest."""
    seen: dict[str, str] = {}
    for s in verdict["scenarios"].values():
        for a, r in s["agents"].items():
            seen.setdefault(a, r["category"])
    rank = {c: i for i, c in enumerate((*COUNTED, *BESIDE))}
    return sorted(seen, key=lambda a: (rank.get(seen[a], len(rank)), list(seen).index(a)))
