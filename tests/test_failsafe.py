"""The position-loss failsafe (issue 16 part 4): PX4's commander and its Descend mode.

The machine (sim/navigation/mission.py) is driven by the scripted vehicle of
tests/test_sim_mission.py, with the estimator's figures (``pos_eph_m``, ``pos_unaided_s``)
written into the mission record as the flight writes them before each tick. The
expected times and limits are PX4's documented behaviour: the position is lost when
eph exceeds 2.5 x ``COM_POS_FS_EPH`` (5 m) or after ``EKF2_NOAID_TOUT`` (5 s) without
horizontal aiding, either held for ``COM_POS_FS_DELAY`` (1 s); the descent is at
``MPC_LAND_SPEED`` (0.7 m/s). Whole flights (Kaifeng, seed 1, ~3 s of wall time each
compiled) check the goal: a 40 s GPS outage in the cruise ends in a controlled landing,
and a 3 s one is ridden through.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.navigation.mission import EventKind, Mission, Phase, Status
from sim.navigation.trajectory import REF_POS, REF_VEL
from sim.run import main
from sim.scenario import FailsafeConfig, load_sim_scenario
from test_sim_mission import (ALIGNED_S, CONFIG, DT, HOVER_N, LANDED_M, ON_GROUND_N, estimate, guidance,
                              two_target_plan, update)
from test_sim_recorder import read_rrd

REPO = Path(__file__).resolve().parents[1]
KAIFENG = REPO / "scenarios" / "kaifeng.yaml"

# PX4's defaults (commander_params.yaml, ekf2 module.yaml; COM_POS_FS_DELAY of PX4 <= 1.15).
PX4_COM_POS_FS_EPH_M, PX4_EKF2_NOAID_TOUT_S, PX4_COM_POS_FS_DELAY_S = 5.0, 5.0, 1.0
PX4_EPH_HYSTERESIS = 2.5  # EstimatorChecks::checkPosVelValidity: invalid beyond 2.5 x COM_POS_FS_EPH
LAND_SPEED_M_S = CONFIG.land_speed_m_s  # MPC_LAND_SPEED, 0.7 m/s


def test_the_failsafe_keys_default_to_px4s():
    fs = FailsafeConfig()
    assert (fs.pos_fs_eph_m, fs.noaid_timeout_s, fs.delay_s) == (
        PX4_COM_POS_FS_EPH_M, PX4_EKF2_NOAID_TOUT_S, PX4_COM_POS_FS_DELAY_S)
    assert load_sim_scenario(KAIFENG).failsafe == fs


def _fly(m: Mission, trust, until_s: float = 300.0, offset=lambda t, phase: np.zeros(3)):
    """The scripted vehicle on the setpoint (the truth plus ``offset``; the estimate on the
    setpoint), the estimator's figures ``trust(t, phase) -> (eph_m, unaided_s)`` written
    before each tick, as the flight does. Returns the ticks' (t, phase, guidance)."""
    r = m.record[0]
    pos = np.array([0.0, 0.0, LANDED_M])
    out = []
    t = 0.0
    while not m.finished and t < until_s:
        g = guidance(m)
        sp = g[REF_POS].copy() if g is not None else pos
        sp[2] = max(sp[2], LANDED_M)
        truth = sp + offset(t, m.phase)
        on_ground = g is not None and g[REF_POS, 2] <= LANDED_M
        vz = 0.0 if on_ground or g is None else g[REF_VEL, 2]
        thrust = ON_GROUND_N if on_ground and g[REF_VEL, 2] < 0.0 else HOVER_N
        r.pos_eph_m, r.pos_unaided_s = trust(t, m.phase)
        update(m, t, truth, vz, 1.0, on_ground, t >= ALIGNED_S, estimate(sp, (0.0, 0.0, vz)), thrust)
        out.append((t, m.phase, guidance(m)))
        t = round(t + DT, 10)
    return out


def _first_leg_from(m: Mission, ticks) -> float:
    return next(t for t, phase, _ in ticks if phase is Phase.LEG)


def test_no_aiding_for_longer_than_the_timeout_held_for_the_delay_lands_in_place():
    loss_s = 8.0  # in the first leg (it starts at about 6.5 s)
    back_s = loss_s + 12.0  # the GPS returns during the descent: the landing goes on

    def trust(t, phase):
        unaided = t - loss_s if loss_s <= t < back_s else 0.1
        return 2.0, unaided

    m = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N))
    ticks = _fly(m, trust)
    r = m.record[0]
    assert m.status is Status.FAILSAFE_LANDED and m.phase is Phase.LANDED
    # Tripped EKF2_NOAID_TOUT + COM_POS_FS_DELAY after the last aiding, within a tick.
    trip = m.failsafe
    assert trip.trigger == "no_aiding" and trip.px4 == "EKF2_NOAID_TOUT" and trip.phase is Phase.LEG
    assert trip.time_s == pytest.approx(loss_s + PX4_EKF2_NOAID_TOUT_S + PX4_COM_POS_FS_DELAY_S, abs=DT + 1e-9)
    assert trip.value == pytest.approx(trip.time_s - loss_s, abs=1e-9) and trip.limit == PX4_EKF2_NOAID_TOUT_S
    kinds = [e.kind for e in m.events]
    fs_event = m.events[kinds.index(EventKind.FAILSAFE)]
    assert fs_event.time_s == trip.time_s and fs_event.level == "warn" and "EKF2_NOAID_TOUT" in fs_event.message
    # The mission abandoned: nothing sequenced after the trip, though the aiding returned.
    after = [e.kind for e in m.events if e.time_s > trip.time_s]
    assert EventKind.REACHED not in after and EventKind.DWELL_DONE not in after and EventKind.LANDING not in after
    assert after[-3:] == [EventKind.GROUND_CONTACT, EventKind.LANDED, EventKind.END]
    assert "position-loss failsafe" in m.message and "EKF2_NOAID_TOUT" in m.message
    # The reference: the altitude of the trip held for hold_s, then down at MPC_LAND_SPEED;
    # horizontally the estimate itself with no velocity.
    held = FailsafeConfig().hold_s
    contact_s = r.ground_contact_s  # from then on the land detector's "no corrections"
    fs = [(t, g) for t, phase, g in ticks if phase is Phase.FAILSAFE and g is not None and t < contact_s]
    z0 = fs[0][1][REF_POS, 2]
    assert z0 == CONFIG.cruise_altitude_m  # the estimate's height at the trip (the scripted one sits on the leg)
    for t, g in fs:
        sink_s = max(0.0, t - trip.time_s - held)
        assert g[REF_POS, 2] == pytest.approx(z0 - LAND_SPEED_M_S * sink_s, abs=1e-9)
        assert g[REF_VEL, 2] == (-LAND_SPEED_M_S if sink_s > 0.0 else 0.0)
        assert np.all(g[REF_VEL, :2] == 0.0)
    assert any(t > back_s for t, _ in fs)


def test_a_condition_shorter_than_the_delay_or_inside_its_limit_does_not_trip():
    def trust(t, phase):
        # 0.9 s beyond the no-aiding limit (the delay is 1 s), and eph just inside 2.5 x 5 m throughout.
        unaided = 5.5 if 8.0 <= t < 8.9 else 0.1
        return PX4_EPH_HYSTERESIS * PX4_COM_POS_FS_EPH_M - 0.01, unaided

    m = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N))
    _fly(m, trust)
    assert m.status is Status.COMPLETED and m.failsafe is None
    assert EventKind.FAILSAFE not in [e.kind for e in m.events]


def test_eph_beyond_two_and_a_half_times_com_pos_fs_eph_trips_it_and_minus_one_switches_it_off():
    limit = PX4_EPH_HYSTERESIS * PX4_COM_POS_FS_EPH_M

    def trust(t, phase):
        return (limit + 0.01 if t >= 8.0 else 2.0), 0.1

    m = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N))
    _fly(m, trust)
    trip = m.failsafe
    assert m.status is Status.FAILSAFE_LANDED and trip.trigger == "eph" and trip.px4 == "COM_POS_FS_EPH"
    assert trip.limit == pytest.approx(limit) and trip.value == pytest.approx(limit + 0.01)
    assert trip.time_s == pytest.approx(8.0 + PX4_COM_POS_FS_DELAY_S, abs=DT + 1e-9)
    off = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N),
                  failsafe=FailsafeConfig(pos_fs_eph_m=-1.0))
    _fly(off, lambda t, phase: (1e6, 0.1))
    assert off.status is Status.COMPLETED and off.failsafe is None


def test_in_the_failsafe_only_the_height_is_held_to_the_setpoint():
    """The horizontal setpoint is the estimate: a true position 80 m from it (more than
    max_deviation_m, 50 m) is the estimate's drift, not a divergence; 60 m of height is."""
    def trust(t, phase):
        return 2.0, (10.0 if t >= 8.0 else 0.1)

    drift = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N))
    _fly(drift, trust, offset=lambda t, phase: np.array([80.0, 0.0, 0.0]) if phase is Phase.FAILSAFE else np.zeros(3))
    assert drift.status is Status.FAILSAFE_LANDED
    up = Mission(two_target_plan(), CONFIG, LANDED_M, thrust_range_n=(ON_GROUND_N, HOVER_N))
    _fly(up, trust, offset=lambda t, phase: np.array([0.0, 0.0, 60.0]) if phase is Phase.FAILSAFE else np.zeros(3))
    assert up.status is Status.DIVERGED and "from the setpoint" in up.message


@pytest.mark.parametrize("body, where", [
    ("failsafe: {pos_fs_eph_m: 0}", "failsafe.pos_fs_eph_m"),
    ("failsafe: {pos_fs_eph_m: 500}", "failsafe.pos_fs_eph_m"),
    ("failsafe: {noaid_timeout_s: 0.1}", "failsafe.noaid_timeout_s"),
    ("failsafe: {delay_s: -1}", "failsafe.delay_s"),
    ("failsafe: {hold_s: .nan}", "failsafe.hold_s"),
    ("failsafe: {land_now: true}", "failsafe.land_now"),
    ("failsafe: 5", "failsafe"),
])
def test_a_bad_failsafe_section_exits_2_with_one_line_naming_the_field(tmp_path, capsys, body, where):
    path = tmp_path / "bad.yaml"
    path.write_text("targets:\n  - {name: a, x: 20, y: 0}\n  - {name: b, x: 20, y: 20}\n" + body + "\n")
    code = main([str(path), "--out", str(tmp_path / "x.rrd")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and where in err and "bad.yaml" in err and "Traceback" not in err
    assert not (tmp_path / "x.rrd").exists()


def _kaifeng_with_outage(tmp_path: Path, start_s: float, end_s: float) -> tuple[dict, Path]:
    text = KAIFENG.read_text()
    assert "\nsensors:" not in text  # the outage is the only sensor key added
    path = tmp_path / "outage.yaml"
    path.write_text(text + f"sensors: {{gps: {{outage: {{start_s: {start_s}, end_s: {end_s}}}}}}}\n")
    rrd, js = tmp_path / "outage.rrd", tmp_path / "outage.json"
    main([str(path), "--out", str(rrd), "--summary", str(js)])
    return json.loads(js.read_text()), rrd


def test_a_40_s_gps_outage_in_the_cruise_ends_in_a_controlled_landing_in_place(tmp_path):
    start, end = 60.0, 100.0
    s, rrd = _kaifeng_with_outage(tmp_path, start, end)
    assert s["status"] == "failsafe_landed"  # landed in place: never diverged, crashed or timed out
    fs = s["failsafe"]
    # The last fix fused before the outage is valid within one GPS period (0.2 s) before it:
    # no aiding for EKF2_NOAID_TOUT, then COM_POS_FS_DELAY, then the next navigator tick.
    assert fs["trigger"] == "no_aiding" and fs["phase"] in ("leg", "dwell")
    trip = start + PX4_EKF2_NOAID_TOUT_S + PX4_COM_POS_FS_DELAY_S
    assert trip - 0.2 - 1e-6 <= fs["t_s"] <= trip + 0.02 + 1e-6
    events = s["events"]
    fs_events = [e for e in events if e["kind"] == "failsafe"]
    assert len(fs_events) == 1 and fs_events[0]["t_s"] == fs["t_s"] and "EKF2_NOAID_TOUT" in fs_events[0]["message"]
    # The GPS returned during the descent and the landing went on: nothing sequenced after the trip.
    back = next(e["t_s"] for e in events if e["message"] == "GPS outage ends")
    landed = next(e["t_s"] for e in events if e["kind"] == "landed")
    assert fs["t_s"] < back < landed
    assert not any(e["kind"] in ("reached", "dwell_done", "landing") for e in events if e["t_s"] > fs["t_s"])
    assert [e["kind"] for e in events][-2:] == ["landed", "end"]
    # Controlled: the touchdown near the descent's speed (MPC_LAND_SPEED, 0.7 m/s; measured 0.05 m/s here
    # and 0.72 m/s in the 15 s outage of kaifeng_gps_outage; bound 1.5 x, the crash limit is 2 m/s), the
    # tilt within the limit + 3 deg (issue 16's goal; 36.4 deg measured, in the braking from 10 m/s).
    assert s["touchdown_speed_m_s"] is not None and 0.0 <= s["touchdown_speed_m_s"] <= 1.5 * LAND_SPEED_M_S
    assert s["max_tilt_deg"] <= 35.0 + 3.0
    # The recording: the event, and the vehicle on the ground at the end (the body origin at its landed height).
    data = read_rrd(rrd)
    texts = [text for row in data["/events"].column("TextLog:text") for text in row]
    assert any(t.startswith("failsafe: position-loss failsafe") for t in texts)
    up = np.array(data["/plots/position/up"].column("Scalars:scalars"))[:, 0]  # the truth's column
    assert up[-1] == pytest.approx(LANDED_M, abs=0.02)


def test_a_3_s_gps_outage_in_the_cruise_is_ridden_through(tmp_path):
    s, _ = _kaifeng_with_outage(tmp_path, 60.0, 63.0)
    assert s["status"] == "completed" and s["targets_reached"] == 11
    assert s["failsafe"] is None and not any(e["kind"] == "failsafe" for e in s["events"])
