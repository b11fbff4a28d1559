"""From a scenario to a flight plan: the visiting order and the waypoints to fly.

World frame: ENU with its origin at the home point on the ground (for geodetic
scenarios the planner's frame; for local ones the file's x/y minus home's).

Planning (the order of the targets, :func:`planner.flight_order.flight_order`, which the
exported mission files share):

* Default: from the take-off point. Home is added as vertex 0 and the route planned
  with a fixed start there (``Endpoints.FIXED_START``, start 0); with ``return_home``, a
  closed tour through home (``Endpoints.CLOSED``, start 0), which is the shortest way
  back by construction.
* A scenario that sets ``planner.endpoints`` is planned as the planner plans it, over
  the targets alone: ``free`` (the paper's open path; flown from the end nearer home),
  ``fixed_start`` (from ``planner.start``) or ``closed`` (the tour flown from
  ``planner.start`` back to it). The vehicle flies from home to the first target.

Waypoints: each target's east/north at ``cruise_altitude_m`` above home. The cruise
path runs from the top of the climb over home through the waypoints (and back over home
with ``return_home``); its length is the planned length the flight is compared with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.flight_order import flight_order
from planner.problem import Endpoints
from planner.route import Route
from sim.scenario import SimScenario


@dataclass(frozen=True)
class FlightPlan:
    """The cruise to fly.

    Attributes:
        names: target names in visiting order (a closed tour's start repeated at the end
            when the tour closes on a target).
        targets_enu_m: the targets' positions in the world frame, visiting order, m, (n, 3).
        waypoints_enu_m: the points flown over, one per entry of ``names``, m, (n, 3).
        home_enu_m: the take-off point on the ground (the world origin), m, (3,).
        return_home: whether the vehicle flies home and lands there.
        route: the planner's result (indices into the planned vertices).
        algorithm: planner algorithm name.
        endpoints: the endpoint mode planned with.
        from_home: whether home was a vertex of the planned problem.
        cruise_altitude_m: height of the waypoints above home, m.
    """

    names: tuple[str, ...]
    targets_enu_m: NDArray
    waypoints_enu_m: NDArray
    home_enu_m: NDArray
    return_home: bool
    route: Route
    algorithm: str
    endpoints: Endpoints
    from_home: bool
    cruise_altitude_m: float

    @property
    def top_of_climb_enu_m(self) -> NDArray:
        """The end of the take-off, over home, m, (3,)."""
        return self.home_enu_m + np.array([0.0, 0.0, self.cruise_altitude_m])

    @property
    def cruise_path_enu_m(self) -> NDArray:
        """The path at cruise altitude: top of climb, waypoints, (top over home), m, (k, 3)."""
        top = self.top_of_climb_enu_m
        return np.array([top, *self.waypoints_enu_m, *([top] if self.return_home else [])])

    @property
    def full_path_enu_m(self) -> NDArray:
        """The whole planned path: home on the ground, the cruise path, the landing point on the
        ground under its end, m, (k + 2, 3)."""
        cruise = self.cruise_path_enu_m
        return np.vstack([self.home_enu_m, cruise, [cruise[-1, 0], cruise[-1, 1], self.home_enu_m[2]]])

    @property
    def planned_length_m(self) -> float:
        """Length of the cruise path, m (take-off climb and landing descent excluded)."""
        return float(np.sum(np.linalg.norm(np.diff(self.cruise_path_enu_m, axis=0), axis=1)))


def plan_flight(sim: SimScenario, algorithm: str | None = None) -> FlightPlan:
    """Plan the order of the targets and build the waypoints.

    Args:
        sim: the scenario.
        algorithm: a planner algorithm name overriding the scenario's.

    Returns:
        The flight plan.

    Raises:
        PlannerError: the planner refused (e.g. ``exact`` above its size limit).
    """
    targets = sim.targets_world_m
    names = sim.scenario.targets.names
    home = np.zeros(3)
    return_home = sim.mission.return_home
    fo = flight_order(targets, sim.scenario.planner, sim.endpoints_given, return_home, algorithm)
    order = fo.order
    pts = targets[order]
    waypoints = pts.copy()
    waypoints[:, 2] = home[2] + sim.mission.cruise_altitude_m
    return FlightPlan(
        names=tuple(names[i] for i in order),
        targets_enu_m=pts,
        waypoints_enu_m=waypoints,
        home_enu_m=home,
        return_home=return_home,
        route=fo.route,
        algorithm=fo.algorithm,
        endpoints=fo.endpoints,
        from_home=fo.from_home,
        cruise_altitude_m=sim.mission.cruise_altitude_m,
    )
