"""The mission state machine (sim/navigation/mission.py), driven by a scripted vehicle: no physics.

The scripted vehicle sits exactly on the setpoint (plus an optional offset of the truth
and one of the estimate), on the ground when the setpoint is below it, so each test
controls what the mission sees: the true state (scoring, crashes) and the estimate with
the thrust command (sequencing, the land detector). The machine is ``mission_update``,
the navigator tick's step.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from controllers.cascade import new_estimate, new_setpoint
from planner import Endpoints
from planner.route import Route
from sim.navigation.mission import (
    GROUND_CONTACT_THRUST_FRACTION,
    MAYBE_LANDED_THRUST_FRACTION,
    MAYBE_LANDED_WIDENING,
    EventKind,
    Mission,
    Phase,
    Status,
    distance_to_segment,
    land_detector,
    mission_update,
    navigator_tick,
)
from sim.navigation.plan import FlightPlan
from sim.navigation.trajectory import REF_POS, REF_VEL
from sim.scenario import MissionConfig

LANDED_M = 0.19  # body origin above the ground when landed (models/quad.xml: 0.19 m)
DT = 0.02  # the navigator's period, s
# The thrust range of the land detector: a 1.5 kg vehicle's weight and the cascade's
# lowest collective (g - 5 m/s^2 of the vertical velocity loop's output limit), N.
HOVER_N = 1.5 * 9.81
LOW_N = 1.5 * (9.81 - 5.0)
# What the scripted vehicle's controller commands: hover in the air; on the ground, with
# the setpoint sinking through it, the lowest collective.
ON_GROUND_N = LOW_N
ALIGNED_S = 1.0  # the scripted estimator aligns at 1 s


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
SETTLE_S = CONFIG.preflight_settle_s
ARM_S = ALIGNED_S + SETTLE_S


def mission(plan: FlightPlan | None = None, config: MissionConfig = CONFIG, **kw) -> Mission:
    return Mission(plan or two_target_plan(), config, LANDED_M, thrust_range_n=(LOW_N, HOVER_N), **kw)


def estimate(pos, vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)) -> np.recarray:
    """An ``est`` record (controllers.cascade) of the given position, velocity and body rate."""
    est = new_estimate()
    e = est[0]
    e.pos_enu_m, e.vel_enu_m_s, e.omega_body_rad_s = pos, vel, omega
    return est


def update(m: Mission, t: float, pos, vel_up: float, tilt_cos: float, contact: bool, aligned: bool, est=None,
           thrust_n: float = HOVER_N) -> bool:
    """One tick of the machine on the given true state and estimate (the truth's by default),
    its events drained. Returns whether it guides."""
    est = estimate(pos, (0.0, 0.0, vel_up)) if est is None else est
    guided = mission_update(m.record, m.targets, m.segments, m.queue, float(t), *map(float, pos), float(vel_up),
                            float(tilt_cos), est, float(thrust_n), bool(contact), bool(aligned))
    m.drain()
    return guided


def guidance(m: Mission):
    """The latest reference (rows REF_*, a copy), or None while disarmed."""
    r = m.record[0]
    return r.guidance.copy() if r.has_guidance else None


def ticks(m: Mission, until_s: float = 200.0):
    """The navigator's tick times of a scripted flight, DT apart from 0 until the mission
    ends (or ``until_s``), each with the latest guidance (:func:`guidance`)."""
    t = 0.0
    while not m.finished and t < until_s:
        yield t, guidance(m)
        t = round(t + DT, 10)


def run(m: Mission, offset=lambda t, phase: np.zeros(3), *, until_s: float = 200.0, vel_up=None, nan_at=None,
        contact_at=None, est_offset=lambda t, phase: np.zeros(3)):
    """Fly the scripted vehicle until the mission ends: the estimate sits on the setpoint
    plus ``est_offset``, the truth on the setpoint plus ``offset`` (both clamped at the
    ground). Returns the true positions (n, 3)."""
    pos = np.array([0.0, 0.0, LANDED_M])
    trail = []
    for t, g in ticks(m, until_s=until_s):
        sp = g[REF_POS] if g is not None else pos
        target = sp + offset(t, m.phase)
        on_ground = target[2] <= LANDED_M
        contact = on_ground or (contact_at is not None and t >= contact_at)
        pos = np.array([target[0], target[1], max(target[2], LANDED_M)])
        est_pos = sp + est_offset(t, m.phase)
        est_pos[2] = max(est_pos[2], LANDED_M)
        if nan_at is not None and t >= nan_at:
            pos = np.full(3, np.nan)
        vz = 0.0 if on_ground or g is None else g[REF_VEL, 2]
        if vel_up is not None:
            vz = vel_up
        thrust = ON_GROUND_N if on_ground and g is not None and g[REF_VEL, 2] < 0.0 else HOVER_N
        update(m, t, pos, vz, 1.0, contact, t >= ALIGNED_S, estimate(est_pos, (0.0, 0.0, vz)), thrust)
        trail.append(pos)
    return np.array(trail)


def kinds(m: Mission) -> list[str]:
    return [str(e.kind) for e in m.events]


def test_a_perfect_flight_takes_off_visits_dwells_and_lands():
    m = mission()
    run(m)
    assert m.status is Status.COMPLETED and m.phase is Phase.LANDED
    assert kinds(m) == ["armed", "liftoff", "cruise_altitude", "reached", "dwell_done", "reached", "dwell_done",
                        "landing", "touchdown", "ground_contact", "landed", "end"]
    assert [v.name for v in m.visits] == ["a", "b"]
    assert all(v.miss_m < 1e-9 for v in m.visits)
    assert m.true_misses == [("a", pytest.approx(0.0, abs=1e-9)), ("b", pytest.approx(0.0, abs=1e-9))]
    assert m.targets_within == 2
    # The dwell begins when the setpoint has arrived, after the vehicle came within the
    # 1 m radius (0.8 s earlier, decelerating at 3 m/s^2).
    times = {(str(e.kind), e.target): e.time_s for e in m.events}
    reached_a = [e.time_s for e in m.events if e.kind is EventKind.REACHED][0]
    assert times[("dwell_done", "a")] - reached_a == pytest.approx(CONFIG.dwell_s + math.sqrt(2 / 3), abs=DT + 1e-9)
    # The land detector: its three stages a third of the trigger time each, from the
    # tick the scripted vehicle sits on the ground with the lowest thrust (the touchdown).
    r = m.record[0]
    third = CONFIG.land_trigger_time_s / 3.0
    assert r.ground_contact_s - r.touchdown_s == pytest.approx(third, abs=DT + 1e-9)
    assert r.landed_s - r.touchdown_s == pytest.approx(3 * third, abs=DT + 1e-9)
    # Armed after the alignment and the settling; the mission time runs from arming.
    assert r.armed_s == pytest.approx(ARM_S) and m.mission_time_s == pytest.approx(r.landed_s - ARM_S)
    # The estimate of the mission time is what a perfect follower takes.
    assert m.estimated_duration_s == pytest.approx(r.landed_s, abs=0.2)
    # Planned path: the climb from the landed height, 40 m + 30 m of legs, the descent to
    # the landed height, all behind the setpoint now.
    assert m.planned_total_m == pytest.approx(2 * (10.0 - LANDED_M) + 70.0)
    assert m.planned_so_far_m() == pytest.approx(m.planned_total_m)


def test_return_home_flies_back_over_home_and_lands_there():
    m = mission(two_target_plan(return_home=True))
    trail = run(m)
    assert m.status is Status.COMPLETED
    assert "home" in kinds(m)
    assert np.allclose(trail[-1][:2], [0.0, 0.0], atol=1e-9)


def test_a_target_out_of_reach_is_missed_after_the_timeout_and_the_mission_ends_incomplete():
    # Truth and estimate 3 m east of the setpoint over target b only: outside the 1 m radius.
    def offset(t, phase):
        return np.array([3.0, 0.0, 0.0]) if (phase is Phase.LEG and m.record[0].k == 1) else np.zeros(3)

    m = mission()
    run(m, offset, est_offset=offset)
    assert m.status is Status.INCOMPLETE and m.missed == ["b"]
    missed = [e for e in m.events if e.kind is EventKind.MISSED][0]
    assert missed.level == "warn" and "the estimate 3.00 m away" in missed.message
    assert [v.name for v in m.visits] == ["a"]
    assert dict(m.true_misses)["b"] == pytest.approx(3.0)


def test_the_take_off_starts_where_the_vehicle_believes_it_is_and_climbs_straight_up():
    # The estimate 3 m east and 4 m north of the true home at arming (a GPS error).
    err = np.array([3.0, 4.0, 0.05])
    m = mission()
    t = 0.0
    while m.phase is not Phase.TAKEOFF:
        update(m, t, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, t >= ALIGNED_S,
               estimate(np.array([0.0, 0.0, LANDED_M]) + err))
        t = round(t + DT, 10)
    # The first reference is the estimate itself: no step for the controller to jump at.
    g = guidance(m)
    assert g[REF_POS] == pytest.approx([3.0, 4.0, LANDED_M + 0.05], abs=1e-12)
    assert g[REF_VEL] == pytest.approx(np.zeros(3), abs=1e-12)
    leg = m.record[0].leg
    assert leg.end_enu_m == pytest.approx([3.0, 4.0, 10.0], abs=1e-12)  # straight up, to the cruise altitude


def test_targets_are_reached_on_the_estimate_and_scored_on_the_truth():
    # The vehicle flies on an estimate 2 m north of the truth over target a: the estimate
    # sits on the setpoint (reached, dwelt over), the truth 2 m off (outside the 1 m radius).
    def offset(t, phase):
        return np.array([0.0, -2.0, 0.0]) if m.record[0].k == 0 and phase in (Phase.LEG, Phase.DWELL) else np.zeros(3)

    m = mission()
    run(m, offset)
    assert m.status is Status.COMPLETED and [v.name for v in m.visits] == ["a", "b"]
    misses = dict(m.true_misses)
    assert misses["a"] == pytest.approx(2.0) and misses["b"] == pytest.approx(0.0, abs=1e-9)
    assert m.targets_within == 1
    dwell_a = [e for e in m.events if e.kind is EventKind.DWELL_DONE][0]
    assert "true closest approach 2.00 m" in dwell_a.message

    # The other way round: the truth on b, the estimate 3 m off: the vehicle never knows it
    # got there and gives b up, but on the truth b was within the radius.
    def est_offset(t, phase):
        return np.array([3.0, 0.0, 0.0]) if m.record[0].k == 1 and phase is Phase.LEG else np.zeros(3)

    m = mission()
    run(m, lambda t, phase: -est_offset(t, phase) * 0.0, est_offset=est_offset)
    assert m.status is Status.INCOMPLETE and m.missed == ["b"]
    assert dict(m.true_misses)["b"] == pytest.approx(0.0, abs=1e-9) and m.targets_within == 2


def test_ground_contact_while_airborne_is_a_crash():
    m = mission()
    run(m, contact_at=8.0)
    assert m.status is Status.CRASHED and "ground contact" in m.message
    assert m.events[-1].kind is EventKind.END and m.events[-1].level == "error"


def test_a_hard_touchdown_is_a_crash():
    # The scripted vehicle drops to the ground as soon as the descent begins, sinking at
    # 3 m/s: true contact at more than MAX_TOUCHDOWN_SPEED_M_S.
    m = mission()
    for t, g in ticks(m):
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        descending = m.phase is Phase.DESCENT
        if descending:
            pos[2] = LANDED_M
        pos[2] = max(pos[2], LANDED_M)
        contact = pos[2] <= LANDED_M and m.phase is not Phase.TAKEOFF
        update(m, t, pos, -3.0 if descending else 0.0, 1.0, contact, t >= ALIGNED_S)
    assert m.status is Status.CRASHED and "hard touchdown at 3.00 m/s" in m.message


def test_the_ground_met_in_the_descent_starts_the_final_descent():
    # The estimate 4 m high in the landing: the vehicle meets the ground while the
    # setpoint is still descending at 1.5 m/s (at 4.19 m, above the 3 m where the
    # descent leg ends); the land detector finds it (estimated speed 0, lowest thrust) and
    # the final descent begins there.
    high = 4.0
    m = mission()
    phases = []
    for t, g in ticks(m):
        pos = g[REF_POS].copy() if g is not None else np.array([0.0, 0.0, LANDED_M])
        est_up = high if m.phase in (Phase.DESCENT, Phase.FINAL) else 0.0
        pos[2] -= est_up
        on_ground = pos[2] <= LANDED_M
        pos[2] = max(pos[2], LANDED_M)
        vz = 0.0 if on_ground or g is None else g[REF_VEL, 2]
        thrust = ON_GROUND_N if on_ground and g is not None and g[REF_VEL, 2] < 0.0 else HOVER_N
        update(m, t, pos, vz, 1.0, on_ground and m.phase not in (Phase.TAKEOFF, Phase.PREFLIGHT), t >= ALIGNED_S,
               estimate(pos + [0.0, 0.0, est_up], (0.0, 0.0, vz)), thrust)
        phases.append((t, m.phase))
    assert m.status is Status.COMPLETED
    landing = [e.time_s for e in m.events if e.kind is EventKind.LANDING][0]
    # The descent leg from 10 m: 0.5 s accelerating to 1.5 m/s at 3 m/s^2 (0.375 m), then
    # 1.5 m/s; the ground is met when the setpoint has come down 10 - (0.19 + 4) m, and
    # the land detector's ground contact a third of its trigger time later; within three
    # ticks (the scripted vehicle follows the last tick's setpoint; the ground and the
    # third of a second each fall on the tick grid).
    met = 0.5 + (10.0 - (LANDED_M + high) - 0.375) / 1.5
    assert m.record[0].ground_contact_s - landing == pytest.approx(met + CONFIG.land_trigger_time_s / 3, abs=3 * DT)
    final_from = next(t for t, phase in phases if phase is Phase.FINAL)
    assert final_from == pytest.approx(m.record[0].ground_contact_s)
    leg_s = 2 * 0.5 + (10.0 - 3.0 - 2 * 0.375) / 1.5  # the whole descent leg
    assert final_from - landing < leg_s


def test_a_disarm_in_the_air_is_a_crash():
    # The land detector fooled: an estimate that stands still at the lowest thrust 5 m up.
    m = mission()
    for t, g in ticks(m):
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        landing = m.phase in (Phase.DESCENT, Phase.FINAL)
        if landing:
            pos = np.array([40.0, 30.0, 5.0])
        update(m, t, np.maximum(pos, [-1e9, -1e9, LANDED_M]), 0.0, 1.0, pos[2] <= LANDED_M, t >= ALIGNED_S,
               None, ON_GROUND_N if landing else HOVER_N)
    assert m.status is Status.CRASHED and "disarmed in the air, 4.81 m above the ground" in m.message


def _detector_ticks(conditions):
    """Run the land detector alone over (est, thrust) per tick; returns (ground contact,
    maybe landed, landed) per tick."""
    m = mission()
    r = m.record[0]
    out = []
    for k, (est, thrust) in enumerate(conditions):
        landed = land_detector(r, k * DT, est, thrust)
        out.append((bool(r.ground_contact), bool(r.maybe_landed), bool(landed)))
    return out


def test_the_land_detector_stages_follow_px4():
    third_ticks = round(CONFIG.land_trigger_time_s / 3.0 / DT)  # 1/3 s at 50 Hz
    still, low = estimate(np.zeros(3)), LOW_N
    # Still at the lowest thrust: ground contact, maybe landed and landed a third apart.
    stages = _detector_ticks([(still, low)] * (3 * third_ticks + 2))
    first = [next(k for k, s in enumerate(stages) if s[i]) for i in range(3)]
    assert first == [third_ticks, 2 * third_ticks, 3 * third_ticks]
    # Each limit blocks it (just outside: nothing; just inside: ground contact).
    contact_thrust = LOW_N + GROUND_CONTACT_THRUST_FRACTION * (HOVER_N - LOW_N)
    maybe_thrust = LOW_N + MAYBE_LANDED_THRUST_FRACTION * (HOVER_N - LOW_N)
    vz, vxy = CONFIG.land_z_vel_max_m_s, CONFIG.land_xy_vel_max_m_s
    n = 3 * third_ticks + 2
    for est, thrust, expected in [
        (still, contact_thrust * 1.001, (False, False, False)),
        (still, contact_thrust * 0.999, (True, False, False)),  # contact, but not the tighter thrust of maybe landed
        (still, maybe_thrust * 0.999, (True, True, True)),
        (estimate(np.zeros(3), (0.0, 0.0, -vz * 1.01)), low, (False, False, False)),
        (estimate(np.zeros(3), (vxy * 1.01, 0.0, 0.0)), low, (False, False, False)),
        (estimate(np.zeros(3), omega=(math.radians(CONFIG.land_rot_max_deg_s) * 1.01, 0.0, 0.0)), low,
         (True, False, False)),
    ]:
        assert _detector_ticks([(est, thrust)] * n)[-1] == expected
    # Maybe landed widens the speed limit by MAYBE_LANDED_WIDENING; a condition that fails
    # drops the stages at once.
    faster = estimate(np.zeros(3), (0.0, 0.0, vz * (MAYBE_LANDED_WIDENING - 0.1)))
    stages = _detector_ticks([(still, low)] * (2 * third_ticks + 1) + [(faster, low)] * 3 + [(still, 1.1 * HOVER_N)])
    assert stages[2 * third_ticks + 1] == (True, True, False) and stages[-2][:2] == (True, True)
    assert stages[-1] == (False, False, False)


def test_timeout_divergence_non_finite_state_and_lost_attitude_end_the_mission():
    m = mission(time_limit_s=5.0)
    run(m)
    assert m.status is Status.TIMEOUT and "5.0 s" in m.message

    m = mission()
    run(m, lambda t, phase: np.array([0.0, 60.0, 0.0]) if t > 10.0 else np.zeros(3))
    assert m.status is Status.DIVERGED and "from the setpoint" in m.message

    m = mission()
    run(m, nan_at=6.0)
    assert m.status is Status.DIVERGED and "not finite" in m.message

    m = mission()
    for k in range(400):
        t = k * DT
        g = guidance(m)
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        update(m, t, pos, 0.0, math.cos(math.radians(85.0)) if t > ARM_S + 2.0 else 1.0, False, t >= ALIGNED_S)
    assert m.status is Status.DIVERGED and "attitude lost" in m.message


def test_the_default_time_limit_is_one_and_a_half_times_the_estimate_plus_a_minute():
    m = mission()
    assert m.time_limit_s == pytest.approx(1.5 * m.estimated_duration_s + 60.0)
    m = mission(config=replace(CONFIG, time_limit_s=33.0))
    assert m.time_limit_s == 33.0


def test_the_motors_stay_off_until_the_estimator_is_aligned_and_settled():
    m = mission()
    ground = np.array([0.0, 0.0, LANDED_M])
    for k in range(100):
        assert not update(m, k * DT, ground, 0.0, 1.0, True, aligned=False)
    assert not m.armed and m.phase is Phase.PREFLIGHT
    assert not update(m, 2.0, ground, 0.0, 1.0, True, aligned=True)  # aligned now: the settling begins
    assert not update(m, 2.0 + SETTLE_S - DT, ground, 0.0, 1.0, True, aligned=True)
    assert update(m, 2.0 + SETTLE_S, ground, 0.0, 1.0, True, aligned=True)
    assert m.armed and m.phase is Phase.TAKEOFF


def test_heading_follows_the_leg_or_stays_fixed():
    m = mission()
    yaws = []
    for t, g in ticks(m):
        pos = g[REF_POS] if g is not None else np.array([0.0, 0.0, LANDED_M])
        on_ground = pos[2] <= LANDED_M
        if update(m, t, pos, 0.0, 1.0, on_ground, t >= ALIGNED_S, None, LOW_N if on_ground else HOVER_N):
            yaws.append((str(m.phase), m.record[0].k, m.record[0].yaw_rad))
    legs = {k: y for phase, k, y in yaws if phase == "leg"}
    assert legs[0] == pytest.approx(0.0) and legs[1] == pytest.approx(math.pi / 2)  # east, then north
    m = mission(config=replace(CONFIG, heading_deg=45.0))
    update(m, 0.0, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, True)
    assert update(m, SETTLE_S, np.array([0.0, 0.0, LANDED_M]), 0.0, 1.0, True, True)
    assert m.record[0].yaw_rad == pytest.approx(math.pi / 4)


def _quat_tilted(angle_rad: float) -> np.ndarray:
    """w x y z of a rotation by ``angle_rad`` about the world x axis: a tilt of that angle."""
    return np.array([math.cos(angle_rad / 2), math.sin(angle_rad / 2), 0.0, 0.0])


def test_the_metrics_keep_the_largest_true_tilt_and_the_cruise_altitude_deficit():
    # navigator_tick on a scripted truth: 0.7 m below the setpoint and tilted 20 deg for one
    # tick in the first leg; 3 m below it in the middle of the take-off (not the cruise: not
    # counted).
    m = mission()
    r = m.record[0]
    sp = new_setpoint()
    sagged = False
    for t, g in ticks(m):
        pos = g[REF_POS].copy() if g is not None else np.array([0.0, 0.0, LANDED_M])
        believed = np.array([pos[0], pos[1], max(pos[2], LANDED_M)])  # the estimate: on the setpoint
        quat = np.array([1.0, 0.0, 0.0, 0.0])
        if m.phase is Phase.TAKEOFF and 5.0 < pos[2] < 8.0:
            pos[2] -= 3.0
        if m.phase is Phase.LEG and r.k == 0 and not sagged and t > r.t0_s + 2.0:
            pos[2] -= 0.7
            quat = _quat_tilted(math.radians(20.0))
            sagged = True
        on_ground = pos[2] <= LANDED_M
        pos[2] = max(pos[2], LANDED_M)
        qpos = np.concatenate([pos, quat])
        vz = 0.0 if on_ground or g is None else g[REF_VEL, 2]
        qvel = np.array([0.0, 0.0, vz, 0.0, 0.0, 0.0])
        thrust = np.full(4, (LOW_N if on_ground and g is not None and vz <= 0.0 else HOVER_N) / 4)
        navigator_tick(m.record, m.targets, m.segments, m.queue, t, qpos, qvel, estimate(believed, (0.0, 0.0, vz)),
                       thrust, thrust, on_ground and m.phase not in (Phase.PREFLIGHT, Phase.TAKEOFF),
                       t >= ALIGNED_S, sp)
        m.drain()
    assert sagged and m.status is Status.COMPLETED
    assert m.max_tilt_deg == pytest.approx(20.0, abs=1e-9)
    assert m.max_altitude_deficit_m == pytest.approx(0.7, abs=1e-9)


@pytest.mark.parametrize(
    "p, expected",
    [([5.0, 3.0, 0.0], 3.0), ([-4.0, 3.0, 0.0], 5.0), ([13.0, 0.0, 4.0], 5.0), ([5.0, 0.0, 0.0], 0.0)],
)
def test_distance_to_a_segment(p, expected):
    a, b = np.zeros(3), np.array([10.0, 0.0, 0.0])
    assert distance_to_segment(*p, a, b) == pytest.approx(expected)
    assert distance_to_segment(*p, a, a) == pytest.approx(np.linalg.norm(p))
