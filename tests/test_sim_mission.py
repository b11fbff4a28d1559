"""The mission state machine (sim/navigation/mission.py), driven by a scripted vehicle: no physics.

The scripted vehicle sits exactly on the setpoint (plus an optional offset), on the
ground when the setpoint is below it, so each test controls what the mission sees. The
machine is ``mission_update``, the navigator tick's step on the true state.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from planner import Endpoints
from planner.route import Route
from sim.navigation.mission import (
    LAND_CONFIRM_S,
    EventKind,
    Mission,
    Phase,
    Status,
    distance_to_segment,
    mission_update,
)
from sim.navigation.plan import FlightPlan
from sim.navigation.trajectory import REF_POS, REF_VEL
from sim.scenario import MissionConfig

LANDED_M = 0.19  # body origin above the ground when landed (models/quad.xml: 0.19 m)
DT = 0.02  # the navigator's period, s


def two_target_plan(return_home: bool = False) -> FlightPlan:
    targets = np.array([[40.0, 0.0, 0.0], [40.0, 30.0, 0.0]])
    waypoints = targets + [0.0, 0.0, 10.0]
    return FlightPlan(
        names=("a", "b"), targets_enu_m=targets, waypoints_enu_m=waypoints, home_enu_m=np.zeros(3),
        return_home=return_home, route=Route((0, 1, 2), 70.0, "improved_prim", 0.0, Endpoints.FIXED_START),
        algorithm="improved_prim", endpoints=Endpoints.FIXED_START, from_home=True, cruise_altitude_m=10.0,
    )


CONFIG = MissionConfig(cruise_altitude_m=10.0, speed_m_s=5.0, dwell_s=1.0, acceptance_radius_m=1.0,
                       reach_timeout_s=3.0)


def update(mission: Mission, t: float, pos, vel_up: float, tilt_cos: float, contact: bool, aligned: bool) -> bool:
    """One tick of the machine on the given true state, its events drained. Returns whether it guides."""
    guided = mission_update(mission.record, mission.targets, mission.segments, mission.queue, float(t),
                            *map(float, pos), float(vel_up), float(tilt_cos), bool(contact), bool(aligned))
    mission.drain()
    return guided


def guidance(mission: Mission):
    """The latest reference (rows REF_*, a copy), or None while disarmed."""
    m = mission.record[0]
    return m.guidance.copy() if m.has_guidance else None


def run(mission: Mission, offset=lambda t, phase: np.zeros(3), *, until_s: float = 200.0,
        vel_up=None, nan_at=None, contact_at=None):
    """Fly the scripted vehicle until the mission ends. Returns the true positions (n, 3)."""
    pos = np.array([0.0, 0.0, LANDED_M])
    trail = []
    t = 0.0
    while not mission.finished and t < until_s:
        g = guidance(mission)
        sp = g[REF_POS] if g is not None else pos
        target = sp + offset(t, mission.phase)
        contact = target[2] <= LANDED_M or (contact_at is not None and t >= contact_at)
        pos = np.array([target[0], target[1], max(target[2], LANDED_M)])
        if nan_at is not None and t >= nan_at:
            pos = np.full(3, np.nan)
        vz = g[REF_VEL, 2] if g is not None else 0.0
        if vel_up is not None:
            vz = vel_up
        update(mission, t, pos, vz, 1.0, contact, aligned=t >= 1.0)
        trail.append(pos)
        t = round(t + DT, 10)
    return np.array(trail)


def kinds(mission: Mission) -> list[str]:
    return [str(e.kind) for e in mission.events]


def test_a_perfect_flight_takes_off_visits_dwells_and_lands():
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    run(m)
    assert m.status is Status.COMPLETED and m.phase is Phase.LANDED
    assert kinds(m) == ["armed", "liftoff", "cruise_altitude", "reached", "dwell_done", "reached", "dwell_done",
                        "landing", "touchdown", "landed", "end"]
    assert [v.name for v in m.visits] == ["a", "b"]
    assert all(v.miss_m < 1e-9 for v in m.visits)
    # The dwell begins when the setpoint has arrived, after the vehicle came within the
    # 1 m radius (0.8 s earlier, decelerating at 3 m/s^2); the landing is confirmed
    # LAND_CONFIRM_S after touchdown.
    times = {(str(e.kind), e.target): e.time_s for e in m.events}
    reached_a = [e.time_s for e in m.events if e.kind is EventKind.REACHED][0]
    assert times[("dwell_done", "a")] - reached_a == pytest.approx(CONFIG.dwell_s + math.sqrt(2 / 3), abs=DT + 1e-9)
    r = m.record[0]
    assert r.landed_s - r.touchdown_s == pytest.approx(LAND_CONFIRM_S, abs=DT + 1e-9)
    assert r.armed_s == pytest.approx(1.0) and m.mission_time_s == pytest.approx(r.landed_s - 1.0)
    # The estimate of the mission time is what a perfect follower takes.
    assert m.estimated_duration_s == pytest.approx(r.landed_s, abs=0.2)
    # Planned path: the climb from the landed height, 40 m + 30 m of legs, the descent to
    # the landed height, all behind the setpoint now.
    assert m.planned_total_m == pytest.approx(2 * (10.0 - LANDED_M) + 70.0)
    assert m.planned_so_far_m() == pytest.approx(m.planned_total_m)


def test_return_home_flies_back_over_home_and_lands_there():
    m = Mission(two_target_plan(return_home=True), CONFIG, LANDED_M)
    trail = run(m)
    assert m.status is Status.COMPLETED
    assert "home" in kinds(m)
    assert np.allclose(trail[-1][:2], [0.0, 0.0], atol=1e-9)


def test_a_target_out_of_reach_is_missed_after_the_timeout_and_the_mission_ends_incomplete():
    # 3 m east of the setpoint over target b only: outside the 1 m acceptance radius.
    def offset(t, phase):
        return np.array([3.0, 0.0, 0.0]) if (phase is Phase.LEG and m.record[0].k == 1) else np.zeros(3)

    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    run(m, offset)
    assert m.status is Status.INCOMPLETE and m.missed == ["b"]
    missed = [e for e in m.events if e.kind is EventKind.MISSED][0]
    assert missed.level == "warn" and "3.00 m away" in missed.message
    assert [v.name for v in m.visits] == ["a"]


def test_ground_contact_while_airborne_is_a_crash():
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    run(m, contact_at=8.0)
    assert m.status is Status.CRASHED and "ground contact" in m.message
    assert m.events[-1].kind is EventKind.END and m.events[-1].level == "error"


def test_a_hard_touchdown_is_a_crash():
    # The scripted vehicle drops to the ground as soon as the descent begins, sinking at
    # 3 m/s: contact at more than MAX_TOUCHDOWN_SPEED_M_S.
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    t = 0.0
    while not m.finished and t < 200.0:
        g = guidance(m)
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        descending = m.phase is Phase.DESCENT
        if descending:
            pos[2] = LANDED_M
        pos[2] = max(pos[2], LANDED_M)
        contact = pos[2] <= LANDED_M and m.phase is not Phase.TAKEOFF
        update(m, t, pos, -3.0 if descending else 0.0, 1.0, contact, t >= 1.0)
        t = round(t + DT, 10)
    assert m.status is Status.CRASHED and "hard touchdown at 3.00 m/s" in m.message


def test_timeout_divergence_non_finite_state_and_lost_attitude_end_the_mission():
    m = Mission(two_target_plan(), CONFIG, LANDED_M, time_limit_s=5.0)
    run(m)
    assert m.status is Status.TIMEOUT and "5.0 s" in m.message

    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    run(m, lambda t, phase: np.array([0.0, 60.0, 0.0]) if t > 10.0 else np.zeros(3))
    assert m.status is Status.DIVERGED and "from the setpoint" in m.message

    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    run(m, nan_at=6.0)
    assert m.status is Status.DIVERGED and "not finite" in m.message

    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    for k in range(200):
        t = k * DT
        g = guidance(m)
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        update(m, t, pos, 0.0, math.cos(math.radians(85.0)) if t > 3.0 else 1.0, False, t >= 1.0)
    assert m.status is Status.DIVERGED and "attitude lost" in m.message


def test_the_default_time_limit_is_one_and_a_half_times_the_estimate_plus_a_minute():
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    assert m.time_limit_s == pytest.approx(1.5 * m.estimated_duration_s + 60.0)
    m = Mission(two_target_plan(), replace(CONFIG, time_limit_s=33.0), LANDED_M)
    assert m.time_limit_s == 33.0


def test_the_motors_stay_off_until_the_estimator_is_aligned():
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    for k in range(100):
        assert not update(m, k * DT, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, aligned=False)
    assert not m.armed and m.phase is Phase.PREFLIGHT
    assert update(m, 2.0, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, aligned=True)
    assert m.armed and m.phase is Phase.TAKEOFF


def test_heading_follows_the_leg_or_stays_fixed():
    m = Mission(two_target_plan(), CONFIG, LANDED_M)
    yaws = []
    t = 0.0
    while not m.finished and t < 200:
        g = guidance(m)
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        if update(m, t, pos, 0.0, 1.0, pos[2] <= LANDED_M, t >= 1.0):
            yaws.append((str(m.phase), m.record[0].k, m.record[0].yaw_rad))
        t = round(t + DT, 10)
    legs = {k: y for phase, k, y in yaws if phase == "leg"}
    assert legs[0] == pytest.approx(0.0) and legs[1] == pytest.approx(math.pi / 2)  # east, then north
    m = Mission(two_target_plan(), replace(CONFIG, heading_deg=45.0), LANDED_M)
    assert update(m, 1.0, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, True)
    assert m.record[0].yaw_rad == pytest.approx(math.pi / 4)


@pytest.mark.parametrize(
    "p, expected",
    [([5.0, 3.0, 0.0], 3.0), ([-4.0, 3.0, 0.0], 5.0), ([13.0, 0.0, 4.0], 5.0), ([5.0, 0.0, 0.0], 0.0)],
)
def test_distance_to_a_segment(p, expected):
    a, b = np.zeros(3), np.array([10.0, 0.0, 0.0])
    assert distance_to_segment(*p, a, b) == pytest.approx(expected)
    assert distance_to_segment(*p, a, a) == pytest.approx(np.linalg.norm(p))
