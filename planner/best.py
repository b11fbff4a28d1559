"""The default planner: the exact optimum where it is cheap, refined improved Prim beyond.

Up to ``BEST_EXACT_MAX_N`` targets Held-Karp costs milliseconds, so a heuristic there
would only give away length. Above it, the improved-Prim route is refined by
Lin-Kernighan and Or-opt local search with perturbation kicks (:func:`planner.local_search.refine`).
"""

from __future__ import annotations

import time

from planner.exact import exact
from planner.improved_prim import trace_improved_prim
from planner.local_search import check_time_limit, default_time_limit, refine
from planner.problem import Endpoints, Problem
from planner.route import planner_algorithm

# Held-Karp at n = 16 takes some tens of milliseconds; at 18 it is already 5x more.
BEST_EXACT_MAX_N = 16


@planner_algorithm("best")
def best(problem: Problem, endpoints: Endpoints, start: int | None, *, kicks: int | None = None, seed: int = 0,
         time_limit_s: float | None = None, stats: dict | None = None):
    """The best route this package can find in reasonable time.

    Called as every planner (:func:`planner.route.planner_algorithm`):
    ``best(problem, endpoints="free", start=None, *, kicks=None, seed=0, time_limit_s=None) -> Route``.

    Args:
        kicks: perturbations of the local search (``None``: until they stop paying).
        seed: seed of the perturbations; the same seed gives the same route.
        time_limit_s: wall-clock cap, s, of the construction and the local search
            together (``None``: :func:`planner.local_search.default_time_limit` ``(n)``
            unless ``kicks`` is given, then none); a search that reaches it depends on
            the machine's speed.
        stats: if given, filled with the work done (:func:`planner.local_search.refine`'s
            ``stats``, and ``construction_s``: improved Prim's wall time, s).

    Returns:
        The exact optimum for ``n <= BEST_EXACT_MAX_N``, else the refined
        improved-Prim route.
    """
    check_time_limit(time_limit_s)
    if problem.n <= BEST_EXACT_MAX_N:
        return exact(problem, endpoints, start).order
    t0 = time.perf_counter()
    initial = trace_improved_prim(problem, endpoints, start).order
    elapsed = time.perf_counter() - t0
    if stats is not None:
        stats["construction_s"] = elapsed
    if time_limit_s is None and kicks is None:
        time_limit_s = default_time_limit(problem.n)
    if time_limit_s is not None:  # the cap covers the construction too
        time_limit_s = max(0.0, time_limit_s - elapsed)
    return refine(problem, initial, endpoints, start, kicks=kicks, seed=seed, time_limit_s=time_limit_s,
                  stats=stats)
