"""The typed result every planner returns."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import wraps

import numpy as np

from planner.problem import Endpoints, Problem, prepare


@dataclass(frozen=True)
class Route:
    """A cruise route.

    Attributes:
        order: vertex indices in visiting order, each once. For a closed tour the
            return to ``order[0]`` is implied, not repeated.
        length: total length in the problem's unit (metres for scenarios), including
            the return edge of a closed tour.
        algorithm: name of the algorithm that produced it.
        time_s: wall-clock compute time, seconds.
        endpoints: the endpoint mode the route satisfies.
    """

    order: tuple[int, ...]
    length: float
    algorithm: str
    time_s: float
    endpoints: Endpoints = Endpoints.FREE

    @property
    def closed(self) -> bool:
        return self.endpoints is Endpoints.CLOSED

    @property
    def n_edges(self) -> int:
        return len(self.order) if self.closed else len(self.order) - 1

    def named(self, names: Sequence[str]) -> list[str]:
        """The visiting order as target names."""
        return [names[i] for i in self.order]


def make_route(problem: Problem, order, algorithm: str, endpoints: Endpoints, start: int | None) -> Route:
    """Build a :class:`Route` (``time_s`` 0), orienting it: a fixed start first, free paths from the lower end.

    A free path and its reverse are the same route; it is reported starting from the
    end with the smaller vertex index, so results are canonical.
    """
    o = [int(v) for v in np.asarray(order, dtype=np.intp)]
    if endpoints is Endpoints.FREE:
        if o[-1] < o[0]:
            o.reverse()
    elif endpoints is Endpoints.FIXED_START:
        if o[0] != start:
            if o[-1] != start:
                raise AssertionError(f"{algorithm}: fixed-start route does not end at {start}")
            o.reverse()
    else:
        k = o.index(start)
        o = o[k:] + o[:k]
        # Of the two directions round a tour, report the one whose second vertex is lower.
        if len(o) > 2 and o[-1] < o[1]:
            o = [o[0]] + o[:0:-1]
    length = problem.path_length(o, closed=endpoints is Endpoints.CLOSED)
    return Route(tuple(o), length, algorithm, 0.0, endpoints)


def planner_algorithm(name: str) -> Callable[[Callable[..., Sequence[int]]], Callable[..., Route]]:
    """Decorator giving an algorithm ``fn(problem, endpoints, start, **options) -> order`` the
    public signature every planner shares.

    The public function takes ``problem`` (``(n, d)`` points, a :class:`DistanceMatrix` or a
    :class:`Problem`), ``endpoints`` (free path, fixed start or closed tour; default free)
    and ``start`` (the start vertex for fixed start and closed; default 0), normalises them
    through :func:`planner.problem.prepare` (raising :class:`PlannerError` on bad input),
    calls ``fn`` with the normalised three, and returns the order as a :class:`Route`
    oriented by :func:`make_route`, its ``time_s`` the wall time of the whole call.
    """

    def decorate(fn: Callable[..., Sequence[int]]) -> Callable[..., Route]:
        @wraps(fn)
        def plan(problem, endpoints: Endpoints | str = Endpoints.FREE, start: int | None = None, **options) -> Route:
            t0 = time.perf_counter()
            p, mode, s = prepare(problem, endpoints, start)
            route = make_route(p, fn(p, mode, s, **options), name, mode, s)
            return replace(route, time_s=time.perf_counter() - t0)

        return plan

    return decorate
