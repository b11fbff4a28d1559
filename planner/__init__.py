"""Cruise planning for UAV reconnaissance: improved Prim, baselines and the exact optimum.

A library: it imports neither mujoco nor rerun. Every algorithm takes ``(n, d)`` points
or a :class:`DistanceMatrix` and returns a :class:`Route`::

    from planner import improved_prim, best, Endpoints
    route = improved_prim(points_enu_m)                  # the paper, free endpoints
    route = best(points_enu_m, Endpoints.FIXED_START, 0)  # from the take-off point
"""

from planner.best import best
from planner.exact import EXACT_MAX_N, exact
from planner.improved_prim import ImprovedPrimTrace, improved_prim, trace_improved_prim
from planner.prim import prim
from planner.problem import DistanceMatrix, Endpoints, PlannerError, Problem, as_problem
from planner.route import Route

ALGORITHMS = {
    "improved_prim": improved_prim,
    "prim": prim,
    "exact": exact,
    "best": best,
}

__all__ = [
    "ALGORITHMS",
    "EXACT_MAX_N",
    "DistanceMatrix",
    "Endpoints",
    "ImprovedPrimTrace",
    "PlannerError",
    "Problem",
    "Route",
    "as_problem",
    "best",
    "exact",
    "improved_prim",
    "prim",
    "trace_improved_prim",
]
