"""The order a flight visits the targets in: the planner's route, seen from the take-off point.

One implementation for the flight (``sim.navigation.plan``) and the mission files that
``python -m planner --export`` writes, so that the exported mission is the one
``python -m sim.run`` flies. World frame: ENU, origin at home on the ground.

* Default: from the take-off point. Home is added as vertex 0 and the route planned
  with a fixed start there (``Endpoints.FIXED_START``, start 0); with ``return_home``, a
  closed tour through home (``Endpoints.CLOSED``, start 0).
* A scenario that sets ``planner.endpoints`` is planned as the planner plans it, over
  the targets alone: ``free`` (flown from the end nearer home), ``fixed_start`` (from
  ``planner.start``) or ``closed`` (the tour flown from ``planner.start`` back to it,
  the start repeated at the end).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner import ALGORITHMS
from planner.problem import Endpoints, PlannerError
from planner.route import Route
from planner.scenario import PlannerConfig


@dataclass(frozen=True)
class FlightOrder:
    """Attributes:
        order: target indices in visiting order (a closed tour's start repeated at the end).
        route: the planner's result (indices into the planned vertices).
        endpoints: the endpoint mode planned with.
        from_home: whether home was vertex 0 of the planned problem.
        algorithm: the algorithm's name.
    """

    order: list[int]
    route: Route
    endpoints: Endpoints
    from_home: bool
    algorithm: str


def flight_order(targets_world_m: NDArray, planner: PlannerConfig, endpoints_given: bool, return_home: bool,
                 algorithm: str | None = None, seed: int = 0) -> FlightOrder:
    """Plan the visiting order of ``targets_world_m`` ((n, 3), ENU m, origin at home).

    Raises:
        PlannerError: an unknown algorithm, or one that refuses (``exact`` above its size limit).
    """
    name = algorithm or planner.algorithm
    if name not in ALGORITHMS:
        raise PlannerError(f"unknown planner algorithm {name!r}")
    kwargs = {"seed": seed} if name == "best" else {}

    def plan(points, endpoints, start):
        return ALGORITHMS[name](points, endpoints, start, **kwargs)

    if endpoints_given:
        endpoints, start = planner.endpoints, planner.start
        route = plan(targets_world_m, endpoints, start)
        order = list(route.order)
        if endpoints is Endpoints.FREE:
            # Either end may begin an open path: take the one nearer home.
            if np.linalg.norm(targets_world_m[order[-1], :2]) < np.linalg.norm(targets_world_m[order[0], :2]):
                order.reverse()
        elif endpoints is Endpoints.CLOSED:
            order.append(order[0])
        return FlightOrder(order, route, endpoints, False, name)
    endpoints = Endpoints.CLOSED if return_home else Endpoints.FIXED_START
    route = plan(np.vstack([np.zeros(3), targets_world_m]), endpoints, 0)
    return FlightOrder([i - 1 for i in route.order[1:]], route, endpoints, True, name)
