"""The default planner: the exact optimum where it is cheap, refined improved Prim beyond.

Up to ``BEST_EXACT_MAX_N`` targets Held-Karp costs milliseconds, so a heuristic there
would only give away length. Above it, the improved-Prim route is refined by 2-opt and
Or-opt local search with perturbation kicks (:func:`planner.local_search.refine`).
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from planner.exact import exact
from planner.improved_prim import trace_improved_prim
from planner.local_search import refine
from planner.problem import DistanceMatrix, Endpoints, Problem, prepare
from planner.route import Route, make_route, timed

ALGORITHM = "best"

# Held-Karp at n = 16 takes some tens of milliseconds; at 18 it is already 5x more.
BEST_EXACT_MAX_N = 16


@timed
def best(
    problem: ArrayLike | DistanceMatrix | Problem,
    endpoints: Endpoints | str = Endpoints.FREE,
    start: int | None = None,
    *,
    kicks: int | None = None,
    seed: int = 0,
) -> Route:
    """The best route this package can find in reasonable time.

    Args:
        problem: ``(n, d)`` points or a :class:`DistanceMatrix`.
        endpoints: free path, fixed start, or closed tour.
        start: the start vertex for ``FIXED_START`` and ``CLOSED`` (default 0).
        kicks: perturbations of the local search (``None``: its size-dependent default).
        seed: seed of the perturbations; the same seed gives the same route.

    Returns:
        The exact optimum for ``n <= BEST_EXACT_MAX_N``, else the refined
        improved-Prim route.
    """
    p, endpoints, s = prepare(problem, endpoints, start)
    if p.n <= BEST_EXACT_MAX_N:
        order = exact(p, endpoints, s).order
    else:
        initial = trace_improved_prim(p, endpoints, s).order
        order = refine(p, initial, endpoints, s, kicks=kicks, seed=seed)
    return make_route(p, order, ALGORITHM, endpoints, s)
