"""Flight scenarios (sim/scenario.py): defaults, mapping onto the typed configs, one-line errors."""

from pathlib import Path

import numpy as np
import pytest

from controllers.gains import load_gains
from planner.cli import main as planner_main
from planner.scenario import SIM_SECTIONS, ScenarioError, load_scenario
from sim.navigation.mission import Status
from sim.scenario import (
    LOCAL_SCENARIO_ANCHOR,
    MissionConfig,
    PhysicsConfig,
    load_sim_scenario,
)
from sim.plant.faults import ImuBiasStep
from sim.plant.sensors import MAX_GPS_JUMPS, MAX_IMU_BIAS_STEPS, Gps, GpsConfig, Imu, ImuConfig, SensorConfig
from sim.plant.vehicle import load_model
from sim.plant.wind import mil_f_8785c_low_altitude

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
TARGETS = """
targets:
  - {name: a, x: 10, y: 0}
  - {name: b, x: 10, y: 20}
"""


def write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(tmp_path: Path, text: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_sim_scenario(write(tmp_path, text))
    return info.value


def test_a_file_with_only_targets_flies_with_the_documented_defaults(tmp_path):
    sim = load_sim_scenario(write(tmp_path, TARGETS))
    assert sim.mission == MissionConfig()
    assert sim.mission.cruise_altitude_m == 30.0 and sim.mission.speed_m_s == 5.0
    assert sim.mission.acceptance_radius_m == 5.0 and not sim.mission.return_home
    assert sim.physics.rate_hz == pytest.approx(500.0)  # models/quad.xml: 2 ms
    assert sim.sensors == SensorConfig()
    assert sim.gains == load_gains()
    assert sim.wind.still and sim.seed == 0 and not sim.endpoints_given
    assert sim.recording.path is None and sim.recording.rate_hz == 50.0
    # A local scenario is anchored at the Kaifeng home point for the GPS simulation.
    assert (sim.enu.lon0_deg, sim.enu.lat0_deg, sim.enu.h0_m) == LOCAL_SCENARIO_ANCHOR


def test_the_world_frame_has_its_origin_at_home(tmp_path):
    sim = load_sim_scenario(write(tmp_path, "home: {x: 10, y: 0}\n" + TARGETS))
    assert np.allclose(sim.targets_world_m, [[0, 0, 0], [0, 20, 0]])


def test_the_default_physics_rate_is_the_models_timestep():
    # MuJoCo's own reading of models/quad.xml (2 ms), which the loader does not import.
    assert PhysicsConfig().timestep_s == load_model().opt.timestep == 0.002


def test_both_clis_accept_every_shipped_scenario_and_the_library_reads_the_planner_part(tmp_path, capsys):
    for path in sorted(SCENARIOS.glob("*.yaml")):
        assert planner_main([str(path), "-a", "improved_prim"]) == 0, path
        load_sim_scenario(path)
    capsys.readouterr()
    # planner.scenario.load_scenario (the library, without sim) leaves the flight sections unread.
    text = TARGETS + "".join(f"{key}: {{}}\n" for key in SIM_SECTIONS if key != "seed") + "seed: 3\n"
    s = load_scenario(write(tmp_path, text))
    assert s.targets.names == ("a", "b")


def test_the_imu_bias_steps_and_gps_jumps_stop_at_what_the_sensors_hold(tmp_path):
    step = "  - {type: imu_bias_step, start_s: 1, gyro_rad_s: [0.001, 0, 0]}\n"
    sim = load_sim_scenario(write(tmp_path, TARGETS + "faults:\n" + step * MAX_IMU_BIAS_STEPS))
    assert sim.faults.imu_bias_steps == (ImuBiasStep(1.0, gyro_rad_s=(0.001, 0.0, 0.0)),) * MAX_IMU_BIAS_STEPS
    Imu(sim.sensors.imu, np.random.default_rng(0), sim.faults.imu_bias_steps)  # takes all 16
    err = error_of(tmp_path, TARGETS + "faults:\n" + step * (MAX_IMU_BIAS_STEPS + 1))
    assert err.field == f"faults[{MAX_IMU_BIAS_STEPS}]" and f"at most {MAX_IMU_BIAS_STEPS}" in err.problem
    jump = "  - {type: gps_jump, start_s: 1, end_s: 2, offset_m: [3, 0, 0]}\n"
    sim = load_sim_scenario(write(tmp_path, TARGETS + "faults:\n" + jump * MAX_GPS_JUMPS))
    Gps(sim.sensors.gps, sim.enu, np.random.default_rng(0), sim.faults.gps_jumps)  # takes all 16
    err = error_of(tmp_path, TARGETS + "faults:\n" + jump * (MAX_GPS_JUMPS + 1))
    assert err.field == f"faults[{MAX_GPS_JUMPS}]" and f"at most {MAX_GPS_JUMPS} gps_jump" in err.problem


def test_sections_map_onto_the_typed_configurations(tmp_path):
    sim = load_sim_scenario(write(tmp_path, TARGETS + """
seed: 42
mission: {cruise_altitude_m: 12, speed_m_s: 9, dwell_s: 0, return_home: true, heading_deg: 90, time_limit_s: 100}
physics: {rate_hz: 1000}
sensors:
  imu: {rate_hz: 500, accel_noise_density_ug_rthz: 200}
  gps: {rate_hz: 10, latency_s: 0.2, outage: {start_s: 30, end_s: 45}}
controller:
  gains: {position: {xy: {kp: 1.2}}}
  rates: {rate_hz: 500, attitude_hz: 250}
wind:
  speed_m_s: 6
  from_deg: 0
  gusts: [{start_s: 5, duration_s: 2, speed_m_s: 3, from_deg: 90, up_m_s: 1}]
recording: {path: out.rrd, rate_hz: 25}
"""))
    assert sim.seed == 42
    assert (sim.mission.cruise_altitude_m, sim.mission.speed_m_s, sim.mission.dwell_s) == (12, 9, 0)
    assert sim.mission.return_home and sim.mission.heading_deg == 90 and sim.mission.time_limit_s == 100
    assert sim.physics.rate_hz == 1000 and sim.physics.timestep_s == pytest.approx(1e-3)
    assert sim.sensors.imu == ImuConfig(rate_hz=500, accel_noise_density_ug_rthz=200)
    assert sim.sensors.gps == GpsConfig(rate_hz=10, latency_s=0.2, outage_start_s=30, outage_end_s=45)
    assert sim.gains.position.xy.kp == 1.2 and sim.gains.position.z.kp == load_gains().position.z.kp
    assert sim.gains.rates.rate_hz == 500 and sim.gains.rates.attitude_hz == 250
    # Meteorological convention: a wind from the north (0 deg) blows towards the south.
    assert np.allclose(sim.wind.mean_enu_m_s, [0, -6, 0], atol=1e-12)
    (gust,) = sim.wind.gusts
    assert np.allclose(gust.peak_enu_m_s, [-3, 0, 1], atol=1e-12)  # from the east, blowing west
    assert sim.recording.path == "out.rrd" and sim.recording.rate_hz == 25


def test_ideal_sensors_then_overrides(tmp_path):
    sim = load_sim_scenario(write(tmp_path, TARGETS + "sensors: {ideal: true, gps: {pos_white_std_h_m: 0.5}}\n"))
    assert sim.sensors.imu == ImuConfig.ideal()
    assert sim.sensors.gps.pos_white_std_h_m == 0.5 and sim.sensors.gps.pos_gm_std_h_m == 0.0


def test_turbulence_defaults_are_mil_f_8785c_at_the_cruise_altitude(tmp_path):
    sim = load_sim_scenario(write(tmp_path, TARGETS + "mission: {cruise_altitude_m: 30}\n"
                                  "wind: {speed_m_s: 8, turbulence: {sigma_v_m_s: 0.5}}\n"))
    t = sim.wind.turbulence
    sigma_h, _, length_h, length_v = mil_f_8785c_low_altitude(30.0, 8.0)
    assert (t.sigma_h_m_s, t.sigma_v_m_s, t.length_h_m, t.length_v_m) == (sigma_h, 0.5, length_h, length_v)
    # The turbulence is swept at the airspeed, floored at its largest intensity (sim.plant.wind).
    assert sim.wind.airspeed_floor_m_s == max(sigma_h, 0.5)


def test_a_gains_file_is_read_relative_to_the_scenario(tmp_path):
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "soft.yaml").write_text("velocity: {xy: {kp: 3.0}}\n")
    sim = load_sim_scenario(write(tmp_path, TARGETS + "controller: {gains_file: g/soft.yaml, gains: {velocity: {z: {kp: 4.0}}}}\n"))
    assert sim.gains.velocity.xy.kp == 3.0 and sim.gains.velocity.z.kp == 4.0


def test_a_scenario_chooses_the_papers_beta_form_of_integral_separation(tmp_path):
    sim = load_sim_scenario(write(tmp_path, TARGETS + "controller: {gains: {velocity: {z: {separation: beta}}}}\n"))
    assert sim.gains.velocity.z.separation == "beta" and sim.gains.velocity.xy.separation == "conditional"


def test_the_planner_endpoints_are_noted_when_given(tmp_path):
    assert load_sim_scenario(write(tmp_path, TARGETS + "planner: {endpoints: free}\n")).endpoints_given
    assert not load_sim_scenario(write(tmp_path, TARGETS + "planner: {algorithm: best}\n")).endpoints_given


@pytest.mark.parametrize(
    "text, field, problem",
    [
        ("mission: {speed_m_s: 0}", "mission.speed_m_s", "> 0"),
        ("mission: {speed_m_s: .nan}", "mission.speed_m_s", "finite"),
        ("mission: {speed_m_s: fast}", "mission.speed_m_s", "a number"),
        ("mission: {speedd: 3}", "mission.speedd", "unknown key"),
        ("mission: {return_home: 1}", "mission.return_home", "true or false"),
        ("mission: {cruise_altitude_m: 2, land_height_m: 3}", "mission.land_height_m", "below cruise_altitude_m"),
        ("mission: {land_speed_m_s: 0.2}", "mission.land_z_vel_max_m_s", "below land_speed_m_s"),
        ("mission: {land_trigger_time_s: 0}", "mission.land_trigger_time_s", "> 0"),
        ("mission: {preflight_settle_s: -1}", "mission.preflight_settle_s", ">= 0"),
        ("mission: [1, 2]", "mission", "a mapping"),
        ("physics: {rate_hz: 100}", "physics.rate_hz", "[250, 10000]"),
        ("physics: {rate_hz: 600}", "physics.rate_hz", "integer multiple of the IMU rate"),
        ("sensors: {imu: {rate_hz: 200}}", "sensors.imu.rate_hz", "at least 250"),
        ("sensors: {imu: {rate_hz: 1000}}", "sensors.imu.rate_hz", "physics rate"),
        ("sensors: {gps: {latency_s: -1}}", "sensors.gps.latency_s", ">= 0"),
        ("sensors: {gps: {outage: {start_s: 50, end_s: 40}}}", "sensors.gps.outage.end_s", "after start_s"),
        ("sensors: {gps: {outage: {start_s: 50}}}", "sensors.gps.outage.end_s", "missing"),
        ("sensors: {lidar: {}}", "sensors.lidar", "unknown key"),
        ("controller: {gains: {velocity: {xy: {kpp: 1}}}}", "controller.gains.velocity.xy.kpp", "unknown key"),
        ("controller: {gains: {rate: {yaw: {kp: x}}}}", "controller.gains.rate.yaw.kp", "a number"),
        ("controller: {gains: {rate: {yaw: {separation: paper}}}}", "controller.gains.rate.yaw.separation",
         "conditional, beta"),
        ("controller: {gains: {rate: {yaw: {separation: [beta]}}}}", "controller.gains.rate.yaw.separation",
         "a number"),
        ("controller: {rates: {rate_hz: 100}}", "controller.rates.rate_hz", ">= 250"),
        ("controller: {rates: {rate_hz: 500}}", "controller.rates.rate_hz", "IMU rate"),
        ("wind: {speed_m_s: -1}", "wind.speed_m_s", "[0, 100]"),
        ("wind: {gusts: [{start_s: 1, speed_m_s: 2}]}", "wind.gusts[0].duration_s", "missing"),
        ("wind: {turbulence: {length_h_m: 0}}", "wind.turbulence.length_h_m", "> 0"),
        ("recording: {rate_hz: 0}", "recording.rate_hz", "[1, 10000]"),
        ("seed: -1", "seed", "integer in"),
        ("seed: 1.5", "seed", "an integer"),
        ("faults: [{type: motor_loss, start_s: 1, rotor: 4}]", "faults[0].rotor", "integer in [0, 3]"),
        ("faults: [{type: gps_jump, start_s: 5, end_s: 5, offset_m: [1, 0, 0]}]", "faults[0].end_s", "after start_s"),
        ("faults: [{type: imu_bias_step, start_s: 1}]", "faults[0]", "accel_m_s2 or gyro_rad_s"),
    ],
)
def test_bad_values_name_the_file_and_the_field_in_one_line_for_both_clis(tmp_path, capsys, text, field, problem):
    err = error_of(tmp_path, TARGETS + text + "\n")
    assert err.field == field
    assert problem in err.problem
    assert str(err).startswith(f"{tmp_path / 's.yaml'}: {field}: ")
    assert "\n" not in str(err)
    # python -m planner refuses it with the same line (issue 15: both accept the same files).
    assert planner_main([str(tmp_path / "s.yaml")]) == 2
    assert capsys.readouterr().err == f"python -m planner: error: {err}\n"


def test_a_bad_gains_file_names_that_file(tmp_path):
    (tmp_path / "bad.yaml").write_text("position: {xy: {kp: [1]}}\n")
    err = error_of(tmp_path, TARGETS + "controller: {gains_file: bad.yaml}\n")
    assert err.path == str(tmp_path / "bad.yaml") and err.field == "position.xy.kp"
    err = error_of(tmp_path, TARGETS + "controller: {gains_file: missing.yaml}\n")
    assert err.path == str(tmp_path / "missing.yaml") and "not found" in err.problem


def test_an_unknown_top_level_key_is_still_refused(tmp_path):
    err = error_of(tmp_path, TARGETS + "flight: {}\n")
    assert err.field == "flight" and "mission" in err.problem  # the allowed keys are listed


def test_status_values_are_the_summary_strings():
    assert [str(s) for s in Status] == ["running", "completed", "incomplete", "crashed", "diverged",
                                        "timeout", "interrupted", "failsafe_landed"]
