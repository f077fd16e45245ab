"""Tune two positive noise parameters (Kalman Q and R) with a bounded optimizer in log space.

    result = minimize_log(lambda q, r: rmse(q, r), bounds_log10=((-1, 3), (-2, 1)))
    result.q, result.r, result.inside

:func:`minimize_log` runs scipy's bounded Nelder-Mead on ``(log10 q, log10 r)``. An optimum on
(or within ``edge_decades`` of) a bound is not an optimum of the problem, only of the range: the
range is then widened on that side by ``widen_decades`` and the search restarted from there, up
to ``max_widenings`` times; :attr:`TuneResult.inside` says whether the final optimum is inside.
:func:`surface` evaluates the objective on a grid around the optimum, for the plot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

Bounds = tuple[tuple[float, float], tuple[float, float]]
Objective = Callable[[float, float], float]


@dataclass(frozen=True)
class TuneResult:
    """The optimum of :func:`minimize_log`.

    Attributes:
        q: The first parameter at the optimum (Q's).
        r: The second parameter at the optimum (R's).
        value: The objective there.
        bounds_log10: The final searched range, ``((q_lo, q_hi), (r_lo, r_hi))`` in log10.
        inside: Whether the optimum lies inside the range (not within ``edge_decades`` of it).
        widenings: How many times the range was widened.
        evaluations: Objective evaluations in all.
    """

    q: float
    r: float
    value: float
    bounds_log10: Bounds
    inside: bool
    widenings: int
    evaluations: int


def _edges(x: np.ndarray, bounds: Bounds, tol: float) -> list[tuple[int, int]]:
    """(parameter, side) pairs where ``x`` sits on a bound: side 0 low, 1 high."""
    hits = []
    for i, (lo, hi) in enumerate(bounds):
        if x[i] <= lo + tol:
            hits.append((i, 0))
        if x[i] >= hi - tol:
            hits.append((i, 1))
    return hits


def _widen(bounds: Bounds, hits: list[tuple[int, int]], decades: float) -> Bounds:
    b = [list(pair) for pair in bounds]
    for i, side in hits:
        b[i][side] += decades if side else -decades
    return (tuple(b[0]), tuple(b[1]))  # type: ignore[return-value]


def _search(f: Callable[[np.ndarray], float], x0: np.ndarray, bounds: Bounds,
            step: float, maxfev: int):  # fmt: skip
    simplex = np.array([x0, x0 + [step, 0.0], x0 + [0.0, step]])
    simplex = np.clip(simplex, [b[0] for b in bounds], [b[1] for b in bounds])
    return minimize(f, x0, method="Nelder-Mead", bounds=bounds,
                    options={"initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-6,
                             "maxfev": maxfev})  # fmt: skip


def minimize_log(
    objective: Objective,
    bounds_log10: Bounds,
    x0_log10: tuple[float, float] | None = None,
    *,
    step_decades: float = 0.5,
    edge_decades: float = 0.05,
    widen_decades: float = 2.0,
    max_widenings: int = 3,
    maxfev: int = 150,
) -> TuneResult:
    """Minimize ``objective(q, r)`` over positive ``q``, ``r`` searched in log10.

    Args:
        objective: The function to minimize (e.g. a Kalman RMS error over training runs).
        bounds_log10: The initial range, ``((q_lo, q_hi), (r_lo, r_hi))`` in log10 units.
        x0_log10: The start (default: the range's centre).
        step_decades: Size of the initial simplex.
        edge_decades: An optimum this close to a bound counts as on it.
        widen_decades: How far a touched bound moves out.
        max_widenings: How often the range may be widened.
        maxfev: Objective evaluations per search.

    Returns:
        The optimum, the final range and whether the optimum is inside it.

    Raises:
        ValueError: If a range is empty.
    """
    if any(not lo < hi for lo, hi in bounds_log10):
        raise ValueError(f"bounds_log10={bounds_log10!r}: each range needs low < high")
    calls = [0]

    def f(x: np.ndarray) -> float:
        calls[0] += 1
        return float(objective(10.0 ** x[0], 10.0 ** x[1]))

    bounds = bounds_log10
    x = np.array(x0_log10 if x0_log10 is not None else [np.mean(b) for b in bounds], float)
    for widenings in range(max_widenings + 1):
        res = _search(f, x, bounds, step_decades, maxfev)
        x, hits = res.x, _edges(res.x, bounds, edge_decades)
        if not hits or widenings == max_widenings:
            break
        bounds = _widen(bounds, hits, widen_decades)
    return TuneResult(q=float(10.0 ** x[0]), r=float(10.0 ** x[1]), value=float(res.fun),
                      bounds_log10=bounds, inside=not hits, widenings=widenings,
                      evaluations=calls[0])  # fmt: skip


def surface(
    objective: Objective, center: tuple[float, float], half_decades: float = 1.0, n: int = 9
) -> dict[str, list]:
    """``objective`` on an ``n`` x ``n`` log grid of ``half_decades`` either side of ``center``.

    Returns:
        ``{"q": [...], "r": [...], "value": [[...]]}``, ``value[i][j]`` at ``q[i]``, ``r[j]``.
    """
    qs = np.logspace(-half_decades, half_decades, n) * center[0]
    rs = np.logspace(-half_decades, half_decades, n) * center[1]
    value = [[float(objective(q, r)) for r in rs] for q in qs]
    return {"q": qs.tolist(), "r": rs.tolist(), "value": value}
