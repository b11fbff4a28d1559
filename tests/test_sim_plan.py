"""Flight plans (sim/navigation/plan.py): planned from the take-off point, or as the scenario says."""

from pathlib import Path

import numpy as np
import pytest

from planner import ALGORITHMS, Endpoints
from planner.problem import PlannerError
from sim.navigation.plan import plan_flight
from sim.scenario import load_sim_scenario

REPO = Path(__file__).resolve().parents[1]
TARGETS = """
targets:
  - {name: a, x: 100, y: 0}
  - {name: b, x: 100, y: 100}
  - {name: c, x: 0, y: 100}
  - {name: d, x: 300, y: 0}
"""


def plan_of(tmp_path: Path, text: str, algorithm: str | None = None):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return plan_flight(load_sim_scenario(path), algorithm)


def test_the_default_plans_from_home_with_a_fixed_start(tmp_path):
    p = plan_of(tmp_path, "home: {x: 0, y: 0}\n" + TARGETS)
    points = np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0], [300, 0, 0]], dtype=float)
    route = ALGORITHMS["improved_prim"](points, Endpoints.FIXED_START, 0)
    assert p.from_home and p.endpoints is Endpoints.FIXED_START and p.route.order[0] == 0
    assert p.names == tuple("abcd"[i - 1] for i in route.order[1:])
    # Waypoints over the targets at the cruise altitude; the cruise path starts over home.
    assert np.allclose(p.waypoints_enu_m[:, 2], 30.0)
    assert np.allclose(p.waypoints_enu_m[:, :2], p.targets_enu_m[:, :2])
    assert np.allclose(p.cruise_path_enu_m[0], [0, 0, 30])
    assert p.planned_length_m == pytest.approx(route.length)  # level legs: the planner's length
    # The whole path: up from home on the ground to 30 m, down under the last waypoint.
    assert np.allclose(p.full_path_enu_m[[0, 1, -2, -1]],
                       [[0, 0, 0], [0, 0, 30], [*p.targets_enu_m[-1, :2], 30], [*p.targets_enu_m[-1, :2], 0]])


def test_return_home_plans_a_closed_tour_through_home(tmp_path):
    p = plan_of(tmp_path, "home: {x: 0, y: 0}\nmission: {return_home: true}\n" + TARGETS)
    assert p.endpoints is Endpoints.CLOSED and p.return_home
    assert np.allclose(p.cruise_path_enu_m[[0, -1]], [[0, 0, 30], [0, 0, 30]])
    assert p.planned_length_m == pytest.approx(p.route.length)  # the tour, closing edge included
    assert np.allclose(p.full_path_enu_m[-1], [0, 0, 0])  # landing at home


def test_explicit_free_endpoints_are_flown_from_the_end_nearer_home(tmp_path):
    p = plan_of(tmp_path, "home: {x: 310, y: 0}\nplanner: {endpoints: free}\n" + TARGETS)
    assert not p.from_home and p.endpoints is Endpoints.FREE
    assert p.names[0] == "d"  # d is 10 m from home; the planner reports the path from its lower index
    assert len(p.names) == 4


def test_explicit_closed_endpoints_return_to_the_start_target(tmp_path):
    p = plan_of(tmp_path, "planner: {endpoints: closed, start: b}\n" + TARGETS)
    assert p.names[0] == "b" and p.names[-1] == "b" and len(p.names) == 5


def test_the_algorithm_can_be_overridden(tmp_path):
    p = plan_of(tmp_path, TARGETS, "exact")
    assert p.algorithm == "exact" and p.route.algorithm == "exact"


def test_a_planner_refusal_is_a_planner_error(tmp_path):
    many = "targets:\n" + "".join(f"  - {{name: t{i}, x: {i * 7 % 23}, y: {i * 11 % 29}}}\n" for i in range(30))
    with pytest.raises(PlannerError):
        plan_of(tmp_path, many, "exact")


def test_kaifeng_is_planned_from_its_take_off_point_at_target_a():
    p = plan_flight(load_sim_scenario(REPO / "scenarios" / "kaifeng.yaml"))
    assert p.from_home and p.names[0] == "A" and sorted(p.names) == list("ABCDEFGHIJK")
    assert p.cruise_altitude_m == 30.0
