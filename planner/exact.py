"""The exact optimum by dynamic programming over subsets (Held and Karp, 1962).

``cost[S, k]`` is the length of the shortest path that visits exactly the vertex set
``S`` and ends at ``k``. Paths grow one vertex at a time,
``cost[S, k] = min_j cost[S - {k}, j] + d[j, k]``, evaluated for all sets of one size at
once with numpy. Time O(2^n n^2), memory O(2^n n): 8 MB of float64 costs at n = 16. With a fixed start only the
sets that contain it are evaluated, half the work.

Endpoint modes: a free path starts from every singleton ``{v}``; a fixed start only from
``{start}``; a closed tour is a fixed-start path plus the return edge, minimised over the
last vertex.
"""

from __future__ import annotations

import numpy as np

from planner.problem import Endpoints, PlannerError, Problem
from planner.route import planner_algorithm

# The largest n solved: 2^20 subsets x 20 ends is 168 MB of costs and some seconds.
# Above it the request is refused rather than left to run for minutes or exhaust memory.
EXACT_MAX_N = 20


@planner_algorithm("exact")
def exact(problem: Problem, endpoints: Endpoints, start: int | None) -> list[int]:
    """The shortest route, by Held-Karp dynamic programming, for ``n <= EXACT_MAX_N``.

    Called as every planner (:func:`planner.route.planner_algorithm`):
    ``exact(problem, endpoints="free", start=None) -> Route``.

    Raises:
        PlannerError: ``n > EXACT_MAX_N``.
    """
    if problem.n > EXACT_MAX_N:
        raise PlannerError(
            f"exact search is limited to {EXACT_MAX_N} targets (O(2^n n^2)); got {problem.n}: "
            "use 'best' or 'improved_prim'"
        )
    return _held_karp(problem.matrix(), endpoints, start)


def _held_karp(d: np.ndarray, endpoints: Endpoints, start: int | None) -> list[int]:
    n = d.shape[0]
    full = (1 << n) - 1
    bits = 1 << np.arange(n, dtype=np.int64)
    cost = np.full((1 << n, n), np.inf)
    if start is None:
        cost[bits, np.arange(n)] = 0.0
    else:
        cost[bits[start], start] = 0.0

    masks = np.arange(1 << n, dtype=np.int64)
    if start is not None:
        masks = masks[(masks & bits[start]) != 0]  # paths from a fixed start contain it
    size = np.bitwise_count(masks)
    flat = cost.reshape(-1)
    d_to = np.ascontiguousarray(d.T)  # d_to[k] = distances into k
    for m in range(2, n + 1):
        layer = masks[size == m]
        for k in range(n):
            if k == start:
                continue  # a path never returns to its start
            sets = layer[(layer & bits[k]) != 0]
            # Ends j outside S - {k} hold inf, so the min runs over S - {k} alone.
            via = np.take(cost, sets ^ bits[k], axis=0)
            via += d_to[k]
            flat[sets * n + k] = via.min(axis=1)

    last_cost = cost[full].copy()
    if endpoints is Endpoints.CLOSED:
        last_cost += d[:, start]
    k = int(np.argmin(last_cost))
    # Walk back without stored parents: the predecessor is the j that attains the min.
    order = [k]
    mask = full
    while mask != bits[k]:
        prev = mask ^ int(bits[k])
        k = int(np.argmin(cost[prev] + d[:, k]))
        mask = prev
        order.append(k)
    order.reverse()
    return order
