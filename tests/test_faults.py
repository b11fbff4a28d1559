"""Injected faults (issue 7): GPS jump, IMU bias step, motor loss, gust; unflyable missions.

Each fault scenario (scenarios/fault_*.yaml: a ~38 s local mission, ~1.3 s of wall time)
is flown through ``python -m sim.run``'s ``main``; the faults' effects are checked on the
sensors and the flight loop directly.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import sim.flight as flight
from planner.geodesy import LocalENU
from sim.plant.faults import FaultConfig, GpsJump, ImuBiasStep, MotorLoss
from sim.flight import FlightOptions, fly
from sim.navigation.plan import plan_flight
from sim.run import main
from sim.scenario import load_sim_scenario
from sim.plant.sensors import SensorConfig, SensorSuite
from sim.plant.vehicle import Vehicle

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
FAULT_SCENARIOS = ("fault_gps_jump", "fault_imu_bias", "fault_motor_loss", "fault_gust")
SHORT = """
mission: {cruise_altitude_m: 5, dwell_s: 0.5}
targets:
  - {name: a, x: 20, y: 0}
  - {name: b, x: 20, y: 20}
"""


def _run(tmp_path: Path, scenario: str | Path, tag: str = "run") -> tuple[int, dict]:
    code = main([str(scenario), "--out", str(tmp_path / f"{tag}.rrd"), "--summary", str(tmp_path / f"{tag}.json")])
    return code, json.loads((tmp_path / f"{tag}.json").read_text())


def _write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_a_fault_flight_ends_with_a_status_and_a_reason_and_keeps_the_recording(tmp_path, name):
    code, s = _run(tmp_path, SCENARIOS / f"{name}.yaml")
    assert code in (0, 1)
    assert s["status"] in ("completed", "incomplete", "crashed", "diverged", "timeout")
    assert (code == 0) == (s["status"] == "completed")
    assert s["message"]
    assert s["events"][-1]["kind"] == "end" and s["status"] in s["events"][-1]["message"]
    if name != "fault_gust":  # the gust is the wind's: no fault event
        assert any(e["kind"] == "fault" for e in s["events"])
    store = RrdReader(str(tmp_path / "run.rrd")).store()  # readable: complete
    assert sum(1 for _ in store.stream()) > 0


def test_the_fault_scenarios_validate_into_fault_configs():
    assert load_sim_scenario(SCENARIOS / "fault_gps_jump.yaml").faults.gps_jumps == (GpsJump(12.0, 22.0, (8.0, 6.0, 0.0)),)
    assert load_sim_scenario(SCENARIOS / "fault_imu_bias.yaml").faults.imu_bias_steps == (
        ImuBiasStep(12.0, (0.5, 0.0, 0.0), (0.0, 0.0, 0.02)),)
    assert load_sim_scenario(SCENARIOS / "fault_motor_loss.yaml").faults.motor_losses == (MotorLoss(12.0, 0, 0.7),)
    assert not load_sim_scenario(SCENARIOS / "short_hop.yaml").faults.any


def _measurands(t: float):
    return replace(Vehicle().measurands(), time_s=t)


PHYSICS_DT_S = Vehicle().params.timestep_s  # the model's


def test_a_gps_jump_offsets_the_fixes_in_its_window_only():
    faults = FaultConfig(gps_jumps=(GpsJump(1.0, 2.0, (8.0, -6.0, 1.0)),))
    suite = SensorSuite(SensorConfig.ideal(), LocalENU(114.3194, 34.8249, 0.0), np.random.default_rng(0),
                        PHYSICS_DT_S, faults)
    for t, expected in ((0.6, (0, 0, 0)), (1.0, (8, -6, 1)), (1.8, (8, -6, 1)), (2.0, (0, 0, 0))):
        assert suite.gps.take(_measurands(t)) is not None
        np.testing.assert_allclose(suite.gps.last_error_enu_m, expected, atol=1e-9)


def test_the_gps_jump_shows_in_the_navigation_error(tmp_path):
    _, jumped = _run(tmp_path, SCENARIOS / "fault_gps_jump.yaml", "jump")
    text = (SCENARIOS / "fault_gps_jump.yaml").read_text()
    _, clean = _run(tmp_path, _write(tmp_path, text.replace("offset_m: [8, 6, 0]", "offset_m: [0, 0, 0]")), "clean")
    # The position filter's gate (issue 16) rejects the jumped fixes (10 m, 5 to 9 sigma of
    # the innovation) until the innovation variance, grown over 9 s of dead reckoning on
    # the GPS velocity, lets the offset in near the jump's end; the filter then rejects the
    # true fixes for a few seconds as it re-converges. Measured (seed 1): 45 of the 50
    # jumped fixes and 25 after them rejected (none without the jump); navigation error
    # 5.16 m at worst against 3.65 m, 3.10 m RMS against 2.28 m (1.36x; the filter that
    # followed the fixes reached 5.93 m and 1.78x). Bounds: 40 of the 50 fixes, and, as
    # before, 80 % of the measured increase of the worst error and 90 % of the RMS ratio.
    assert jumped["gate_rejections"]["gps_pos_h"] >= 40 and clean["gate_rejections"]["gps_pos_h"] == 0
    assert jumped["nav_error_max_h_m"] > clean["nav_error_max_h_m"] + 1.2
    assert jumped["nav_error_rms_h_m"] > 1.22 * clean["nav_error_rms_h_m"]


def test_an_imu_bias_step_adds_to_the_samples_from_its_start():
    faults = FaultConfig(imu_bias_steps=(ImuBiasStep(0.5, (0.5, 0.0, -0.2), (0.0, 0.0, 0.02)),))
    suite = SensorSuite(SensorConfig.ideal(), LocalENU(114.3194, 34.8249, 0.0), np.random.default_rng(0),
                        PHYSICS_DT_S, faults)
    m0 = _measurands(0.0)
    before = suite.imu.sample(m0)
    assert before is not None
    np.testing.assert_allclose(before.accel_body_m_s2, m0.specific_force_body_m_s2, atol=1e-12)
    after = suite.imu.sample(_measurands(0.5))
    f_after = after.accel_body_m_s2
    np.testing.assert_allclose(f_after - m0.specific_force_body_m_s2, (0.5, 0.0, -0.2), atol=1e-12)
    gyro = after.gyro_body_rad_s
    np.testing.assert_allclose(gyro - m0.omega_body_rad_s, (0.0, 0.0, 0.02), atol=1e-12)
    later = suite.imu.sample(_measurands(0.5 + 1.0 / suite.config.imu.rate_hz))  # a step, not an impulse: it stays
    f_later = later.accel_body_m_s2
    np.testing.assert_allclose(f_later - m0.specific_force_body_m_s2, (0.5, 0.0, -0.2), atol=1e-12)


def _flown_until(sim, time_limit_s: float):
    """The flight's objects after flying ``sim`` until its time limit cuts it short."""
    f = flight._Flight(sim, plan_flight(sim), FlightOptions(time_limit_s=time_limit_s), None, None)
    f.run()
    assert f.mission.status.value == "timeout"  # the limit cut it short, as asked
    return f


def test_a_motor_loss_drives_the_rotor_at_70_percent_of_the_controllers_command():
    """What drives the rotors (MuJoCo's controls) against the controller's last command
    (its mixer's thrusts), before and after motor 0 loses 30 % at 6 s."""
    sim = load_sim_scenario(SCENARIOS / "fault_motor_loss.yaml")
    sim = replace(sim, faults=FaultConfig(motor_losses=(MotorLoss(6.0, 0, 0.7),)))
    for cut_s, scale in ((5.9, 1.0), (9.0, 0.7)):
        f = _flown_until(sim, cut_s)
        command = np.array(f.controller.mixer.result().thrust_n)
        driven = f.data.ctrl[f.vehicle.addresses.actuators]
        assert driven[0] == pytest.approx(scale * command[0], rel=1e-12)
        np.testing.assert_array_equal(driven[1:], command[1:])
        assert command[0] > 1.0  # flying, not idling
    assert any(e.kind == "fault" and "motor 0 loses 30 %" in e.message for e in f.mission.events)


def test_targets_300_km_apart_are_refused_up_front_with_one_line(tmp_path, capsys):
    far = _write(tmp_path, "targets:\n  - {name: A, lon: 114.0, lat: 34.8}\n  - {name: B, lon: 117.3, lat: 34.8}\n")
    code = main([str(far), "--out", str(tmp_path / "far.rrd")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "cannot be flown" in err and "estimated mission time" in err
    assert "Traceback" not in err
    assert not (tmp_path / "far.rrd").exists()
    sim = load_sim_scenario(far)
    with pytest.raises(flight.MissionRefused, match="cannot be flown"):
        fly(sim, plan_flight(sim))


def test_a_time_limit_shorter_than_the_estimate_ends_early_with_the_reason(tmp_path, capsys):
    code, s = _run(tmp_path, _write(tmp_path, SHORT.replace("dwell_s: 0.5", "dwell_s: 0.5, time_limit_s: 3")))
    assert code == 1
    assert s["status"] == "timeout" and "shorter than the estimated mission time" in s["message"]
    assert s["sim_time_s"] < 3.5
    assert s["events"][0]["level"] == "warn" and "will time out" in s["events"][0]["message"]
    RrdReader(str(tmp_path / "run.rrd")).store()
    assert "mission failed: timeout" in capsys.readouterr().err


@pytest.mark.parametrize("faults, where", [
    ("faults: {type: gps_jump}", "faults"),
    ("faults: [{type: gps_jam, start_s: 1}]", "faults[0].type"),
    ("faults: [{type: gps_jump, start_s: 5, end_s: 4, offset_m: [1, 2, 3]}]", "faults[0].end_s"),
    ("faults: [{type: gps_jump, start_s: 5, end_s: 6, offset_m: [1, 2]}]", "faults[0].offset_m"),
    ("faults: [{type: imu_bias_step, start_s: 5}]", "faults[0]"),
    ("faults: [{type: imu_bias_step, start_s: 5, gyro_rad_s: [0, .nan, 0]}]", "faults[0].gyro_rad_s[1]"),
    ("faults: [{type: motor_loss, start_s: 5, rotor: 4}]", "faults[0].rotor"),
    ("faults: [{type: motor_loss, start_s: 5, rotor: 1, thrust_fraction: 1.5}]", "faults[0].thrust_fraction"),
    ("faults: [{type: motor_loss, start_s: 5, rotor: 1, extra: 1}]", "faults[0].extra"),
])
def test_a_bad_faults_section_exits_2_with_one_line_naming_the_field(tmp_path, capsys, faults, where):
    code = main([str(_write(tmp_path, SHORT + faults + "\n")), "--out", str(tmp_path / "x.rrd")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and where in err and "Traceback" not in err
