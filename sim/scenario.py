"""Flight scenarios: the planner's scenario file plus the sections that say how to fly it.

The targets, ``home`` and ``planner`` are read by :func:`planner.scenario.scenario_from_doc`;
this module validates the flight sections into typed, frozen objects. Every key has a
default: a file with only ``targets`` flies, and so does a mission file
(:func:`planner.scenario.read_scenario_doc`). All keys, with their defaults::

    seed: 0                       # one seed for all sensor noise and the turbulence
    mission: {cruise_altitude_m: 30, speed_m_s: 5, ...}   # how to fly: MissionConfig's
                                  # fields, each with its meaning, unit, default, source
    controller:
      gains_file: null            # a gains YAML over controllers/gains.yaml (relative to this file)
      gains: {}                   # inline gains, same shape as controllers/gains.yaml, merged last
      rates: {}                   # loop rates, shorthand for gains.rates:
                                  # {rate_hz: 250, attitude_hz: 250, position_hz: 50}
    physics:
      rate_hz: 500                # models/quad.xml's timestep, 2 ms
    sensors:                      # every field of sim.plant.sensors' configs, in its units
      ideal: false                # start from noise-free sensors (then apply the keys below)
      imu: {rate_hz: 250, gyro_noise_density_mdps_rthz: 4, ...}   # sim.plant.sensors.ImuConfig
      mag: {rate_hz: 50, noise_mgauss: 2}                          # sim.plant.sensors.MagConfig
      gps: {rate_hz: 5, latency_s: 0.11, ...,                      # sim.plant.sensors.GpsConfig
            outage: null}         # e.g. {start_s: 60, end_s: 75}: no fixes valid in [60, 75) s
      baro: {rate_hz: 50, noise_rms_mbar: 0.012, drift_rw_m_rts: 0.02}
    wind:
      speed_m_s: 0                # mean wind, horizontal, m/s
      from_deg: 270               # where it blows from, deg clockwise from north
      turbulence: null            # a mapping switches it on: {sigma_h_m_s, sigma_v_m_s,
                                  # length_h_m, length_v_m}; missing keys: MIL-F-8785C
                                  # low-altitude values at the cruise altitude, W20 = speed_m_s
      gusts: []                   # 1-cos gusts: [{start_s, duration_s, speed_m_s (peak),
                                  #   from_deg (default: the mean wind's), up_m_s: 0}]
    recording:
      path: null                  # null: <scenario name>.rrd in the current directory
      rate_hz: 50                 # samples per second of simulated time
    estimator:                    # the position filter's gates and reset, the output predictor (EstimatorKeys)
      gps_pos_gate_sd: 5          # PX4 EKF2_GPS_P_GATE, innovation standard deviations
      gps_vel_gate_sd: 10         # PX4 EKF2_GPS_V_GATE (PX4: 5; see the README)
      baro_gate_sd: 5             # PX4 EKF2_BARO_GATE
      reset_timeout_s: 10         # reset to GPS after rejected fixes, s (PX4 reset_timeout_max, 7 s)
      tau_pos_s: 0.25             # PX4 EKF2_TAU_POS: the published position follows the filter's, s
      tau_vel_s: 0.25             # PX4 EKF2_TAU_VEL: the published velocity follows the filter's, s
    failsafe:                     # the position-loss failsafe (FailsafeConfig; PX4's defaults)
      pos_fs_eph_m: 5             # PX4 COM_POS_FS_EPH: lost at eph > 2.5 x this, m (-1: off)
      noaid_timeout_s: 5          # PX4 EKF2_NOAID_TOUT: lost after this long without horizontal aiding, s
      delay_s: 1                  # PX4 COM_POS_FS_DELAY: either condition held this long trips it, s
      hold_s: 5                   # altitude held before the descent at mission.land_speed_m_s, s (COM_FAIL_ACT_T)
    camera:                       # the reconnaissance camera (CameraConfig, sim.plant.camera)
      enabled: true               # a photo of each target at the start of its dwell
      width: 640                  # the rendered image, px
      height: 480
      fov_deg: null               # horizontal field of view; null: the lens of models/quad.xml (82.1 deg)
      gimbal_pitch_deg: -90       # -90 straight down, 0 level (DJI's range -90 to +30)
      rate_hz: 0                  # continuous video, frames per second (0: none)
      jpeg_quality: 85            # 1-95
    faults: []                    # injected faults (sim.plant.faults), each one of:
      # {type: gps_jump, start_s, end_s, offset_m: [e, n, u]}       fixes valid in [start, end) offset, m
      # {type: imu_bias_step, start_s, accel_m_s2: [0, 0, 0], gyro_rad_s: [0, 0, 0]}   body axes
      # {type: motor_loss, start_s, rotor (0..3), thrust_fraction: 0.7}   from start_s on

Defaults of the mission are PX4's multicopter defaults where PX4 has one (parameter
names in :class:`MissionConfig`). The sim's default plan is improved Prim from the
take-off point: home is added as vertex 0 and the route planned with a fixed start there
(with ``return_home``: a closed tour through home). A ``planner.endpoints`` given in the
file is used as the planner uses it, over the targets alone; the vehicle then flies from
home to the route's first target.

Errors raise :class:`planner.scenario.ScenarioError` (one line naming the file and the
field); every command line prints it and exits with code 2. This module imports neither
mujoco nor rerun: ``python -m planner`` validates files with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.gains import (DEFAULT_GAINS_PATH, CascadeGains, GainsError, gains_from_layers, load_gains,
                               read_gains_file)
from planner.geodesy import LocalENU
from planner.missionfiles import CRUISE_ALTITUDE_RANGE_M, DEFAULT_CRUISE_ALTITUDE_M
from planner.scenario import (Scenario, ScenarioError, describe, fail, file_name, mapping, naming, number,
                              read_scenario_doc, real, require, scenario_from_doc)
from sim.plant.faults import FAULT_TYPES, FaultConfig, GpsJump, ImuBiasStep, MotorLoss
from sim.plant.sensors import (MAX_GPS_JUMPS, MAX_IMU_BIAS_STEPS, MIN_IMU_RATE_HZ, BaroConfig, GpsConfig, ImuConfig,
                               MagConfig, SensorConfig)
from sim.plant.wind import Gust, Turbulence, WindConfig, horizontal_wind_enu, mil_f_8785c_low_altitude

# Local (x/y) scenarios have no geodetic anchor, but the GPS receiver reports longitude
# and latitude: they are placed at the Kaifeng home point (the paper's target A), whose
# Earth magnetic field models/quad.xml carries. lon deg, lat deg, h m.
LOCAL_SCENARIO_ANCHOR = (114.3194, 34.8249, 0.0)

# Physics rates accepted, Hz: from the IMU's floor to 10 kHz.
PHYSICS_RATE_RANGE_HZ = (MIN_IMU_RATE_HZ, 10_000.0)
# How far a rate may be from an integer ratio of another and still count as one.
_RATIO_TOLERANCE = 1e-6
MAX_FAULTS = 1000

# A check of one key: (value, field) -> the value to use; raises planner.scenario.fail. In
# a table of checks, None means the section's code reads the key itself.
Check = Callable[[Any, str], Any]


def num(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> Check:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    return lambda value, field_: number(value, field_, lo, hi, lo_open=lo_open)


POSITIVE, NON_NEGATIVE, ANGLE_DEG = num(0.0, lo_open=True), num(0.0), num(-360.0, 360.0)


def optional(check: Check) -> Check:
    """``check``, or None (the default) for a null."""
    return lambda value, field_: None if value is None else check(value, field_)


def boolean(value: Any, field_: str) -> bool:
    if not isinstance(value, bool):
        raise fail(field_, f"expected true or false, got {describe(value)}")
    return value


def integer(value: Any, field_: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(field_, f"expected an integer, got {describe(value)}")
    if not lo <= value <= hi:
        raise fail(field_, f"expected an integer in [{lo}, {hi}], got {value}")
    return value


def vector(hi: float) -> Check:
    """A list of 3 numbers in ``[-hi, hi]``, as a tuple."""
    def check(value: Any, field_: str) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            raise fail(field_, f"expected a list of 3 numbers, got {describe(value)}")
        return tuple(number(x, f"{field_}[{i}]", -hi, hi) for i, x in enumerate(value))
    return check


def section(value: Any, where: str, checks: Mapping[str, Check | None], required: tuple[str, ...] = ()) -> dict:
    """A mapping of the keys of ``checks`` (null: empty; ``required`` ones given), each checked.

    Checked in the order of ``checks``, not the file's: of several bad keys, the first
    there is reported. Keys whose check gives None (a null that means the default) are
    left out, as are keys not given.
    """
    d = mapping(value, where, tuple(checks))
    require(d, required, where)
    checked = {key: check(d[key], f"{where}.{key}") if check else d[key] for key, check in checks.items() if key in d}
    return {key: v for key, v in checked.items() if v is not None}


def _key(default: Any, check: Check) -> Any:
    """A dataclass field that is a scenario key: its default and its check."""
    return field(default=default, metadata={"check": check})


def checks_of(cls: type) -> dict[str, Check]:
    """The checks of a dataclass's fields made with :func:`_key`, in field order."""
    return {f.name: f.metadata["check"] for f in fields(cls)}


@dataclass(frozen=True)
class MissionConfig:
    """How to fly the cruise (the scenario's ``mission`` section; each key's check beside its default).

    Attributes:
        cruise_altitude_m: height of the legs above the home point (ENU up), m. Assumed
            30 m: above campus trees and four-storey buildings, far below the 120 m
            ceiling of light UAVs. The simulated ground is a plane at the home point's
            height: target heights are drawn, not flown around. Its default and range
            (1 m to 10 km) are planner.missionfiles' (whose readers place a target
            without an altitude at the cruise altitude).
        speed_m_s: speed limit along a leg, m/s (PX4 ``MPC_XY_CRUISE`` 5 m/s).
        accel_m_s2: acceleration limit of the trapezoidal legs, m/s^2 (PX4
            ``MPC_ACC_HOR`` 3 m/s^2); also used for the vertical legs.
        climb_rate_m_s: take-off speed, m/s (PX4 ``MPC_Z_V_AUTO_UP`` 3 m/s).
        descent_rate_m_s: descent speed to ``land_height_m``, m/s (PX4 ``MPC_Z_V_AUTO_DN``
            1.5 m/s).
        land_speed_m_s: final descent speed until touchdown, m/s (PX4 ``MPC_LAND_SPEED``
            0.7 m/s).
        land_height_m: height above ground at which the final descent begins, m.
        dwell_s: hold over each target after it is reached (the reconnaissance), s.
        acceptance_radius_m: a target counts as reached (the mission goes on) when the
            ESTIMATED position comes within this distance of its waypoint, and as truly
            reached (the summary's count) when the TRUE closest approach does, m. 5 m: the 95 % horizontal error radius
            of the default receiver (2.08 x 2.5 m CEP), which the vehicle flying on its
            estimate inherits.
        reach_timeout_s: a target not reached this long after the setpoint arrived there
            is given up (a "missed" event; the mission then ends incomplete), s.
        return_home: after the last target fly back over home and land there; else land
            at the last target.
        heading_deg: None to face along each leg, else a fixed heading, deg
            counter-clockwise from east.
        max_deviation_m: a true position this far from the setpoint ends the flight as
            diverged, m.
        time_limit_s: simulated-time limit, s; None for 1.5 x the estimated mission time
            + 60 s.
        preflight_settle_s: the vehicle arms and takes off this long after the estimator's
            alignment, s: the position filter starts at one GPS fix and moves by up to
            1.5 m at each of the next few (with the take-off leg anchored at the estimate,
            that tilted the vehicle by up to 36 deg below 2 m over seeds 1-20; 2 s: 8 deg).
            PX4 waits longer before it flies on GPS: its GPS checks must pass for
            ``EKF2_REQ_GPS_H`` (10 s) before EKF2 fuses GPS, and it spools up for
            ``COM_SPOOLUP_TIME`` (1 s) after arming.
        land_z_vel_max_m_s, land_xy_vel_max_m_s, land_rot_max_deg_s, land_trigger_time_s:
            the land detector's (``sim.navigation.mission.land_detector``) limits on the
            estimated vertical speed (m/s, below ``land_speed_m_s``), horizontal speed
            (m/s) and roll/pitch rate (deg/s), and the time its three stages take, s: PX4's
            ``LNDMC_Z_VEL_MAX`` 0.25 m/s, ``LNDMC_XY_VEL_MAX`` 1.5 m/s, ``LNDMC_ROT_MAX``
            20 deg/s and ``LNDMC_TRIG_TIME`` 1 s.
    """

    cruise_altitude_m: float = _key(DEFAULT_CRUISE_ALTITUDE_M, num(*CRUISE_ALTITUDE_RANGE_M))
    speed_m_s: float = _key(5.0, POSITIVE)
    accel_m_s2: float = _key(3.0, POSITIVE)
    climb_rate_m_s: float = _key(3.0, POSITIVE)
    descent_rate_m_s: float = _key(1.5, POSITIVE)
    land_speed_m_s: float = _key(0.7, POSITIVE)
    land_height_m: float = _key(3.0, NON_NEGATIVE)
    dwell_s: float = _key(2.0, NON_NEGATIVE)
    acceptance_radius_m: float = _key(5.0, POSITIVE)
    reach_timeout_s: float = _key(20.0, POSITIVE)
    return_home: bool = _key(False, boolean)
    heading_deg: float | None = _key(None, optional(num()))
    max_deviation_m: float = _key(50.0, POSITIVE)
    time_limit_s: float | None = _key(None, optional(POSITIVE))
    preflight_settle_s: float = _key(2.0, NON_NEGATIVE)
    land_z_vel_max_m_s: float = _key(0.25, POSITIVE)
    land_xy_vel_max_m_s: float = _key(1.5, POSITIVE)
    land_rot_max_deg_s: float = _key(20.0, POSITIVE)
    land_trigger_time_s: float = _key(1.0, POSITIVE)


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics stepping (the ``physics`` section).

    Attributes:
        rate_hz: physics rate, Hz (timestep 1 / rate_hz); the default is the timestep of
            ``models/quad.xml``, 2 ms (tests/test_sim_scenario.py keeps the two equal).
    """

    rate_hz: float = _key(500.0, optional(num(*PHYSICS_RATE_RANGE_HZ)))

    @property
    def timestep_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class RecordingConfig:
    """The rerun recording (the ``recording`` section).

    Attributes:
        path: the ``.rrd`` file, relative to the current directory; None for
            ``<scenario name>.rrd`` there.
        rate_hz: samples of the flight per second of simulated time, Hz.
    """

    path: str | None = _key(None, optional(file_name))
    rate_hz: float = _key(50.0, num(1.0, 10_000.0))


@dataclass(frozen=True)
class EstimatorKeys:
    """The position filter's innovation gates and its reset to GPS, and the output
    predictor's time constants (the ``estimator`` section;
    :class:`sim.estimation.position_filter.PositionFilterConfig` and
    :class:`sim.estimation.output_predictor.OutputPredictorConfig` have their meaning).

    Attributes:
        gps_pos_gate_sd: GPS position gate, standard deviations of the innovation (PX4
            ``EKF2_GPS_P_GATE``, default 5).
        gps_vel_gate_sd: GPS velocity gate (PX4 ``EKF2_GPS_V_GATE``, whose default is 5;
            10 here: this filter does not carry the attitude's uncertainty into the
            velocity as EKF2's does, so after a GPS outage, with the attitude
            dead-reckoned, its velocity variance is too small for a 5-sigma gate).
        baro_gate_sd: barometer gate (PX4 ``EKF2_BARO_GATE``, default 5).
        reset_timeout_s: reset to GPS when neither horizontal position nor velocity has
            passed its gate for this long, or the horizontal position alone for twice
            this long, s (PX4's EKF2 library constant ``reset_timeout_max``, 7 s; 10 s
            here, so that a 15 s multipath jump is ridden out on the GPS velocity).
        tau_pos_s, tau_vel_s: the output predictor's time constants, s: the published
            position and velocity follow the filter's with these (PX4 ``EKF2_TAU_POS``,
            ``EKF2_TAU_VEL``, 0.25 s each; EKF2 clips them to [its update period, 10 s]:
            here 0.01-10 s; :mod:`sim.estimation.output_predictor`).
    """

    gps_pos_gate_sd: float = _key(5.0, num(1.0, 100.0))
    gps_vel_gate_sd: float = _key(10.0, num(1.0, 100.0))
    baro_gate_sd: float = _key(5.0, num(1.0, 100.0))
    reset_timeout_s: float = _key(10.0, num(0.5, 3600.0))
    tau_pos_s: float = _key(0.25, num(0.01, 10.0))
    tau_vel_s: float = _key(0.25, num(0.01, 10.0))


def _eph_threshold(value: Any, field_: str) -> float:
    """PX4's ``COM_POS_FS_EPH``: a number in (0, 400] m, or -1 (off)."""
    eph = number(value, field_, -1.0, 400.0)
    if eph != -1.0 and eph <= 0.0:
        raise fail(field_, f"expected -1 (off) or a number in (0, 400], got {eph:g}")
    return eph


@dataclass(frozen=True)
class FailsafeConfig:
    """The position-loss failsafe (the ``failsafe`` section; ``sim.navigation.mission`` flies it):
    when the position estimate can no longer be trusted the mission is abandoned, the
    altitude held, and the vehicle lands where it is (PX4's Descend). Decided on the
    ESTIMATOR's own figures, never on the truth. PX4's names and defaults:

    Attributes:
        pos_fs_eph_m: PX4 ``COM_POS_FS_EPH`` (5 m): the position, once valid, is lost when
            the estimator's horizontal standard deviation (``eph``, sqrt(P_ee + P_nn))
            exceeds 2.5 times this (PX4's hysteresis factor, commander
            ``EstimatorChecks::checkPosVelValidity``), m; -1 switches the test off (as PX4).
        noaid_timeout_s: PX4 ``EKF2_NOAID_TOUT`` (5 s; PX4 allows 0.5-10 s): the position is
            lost after this long without any horizontal aiding (no GPS position or
            velocity fused: an outage, or every fix rejected by the gates), s.
        delay_s: PX4 ``COM_POS_FS_DELAY`` (1 s, PX4 v1.15 and earlier; from 1.16 the
            commander acts at once): either condition must hold this long, s.
        hold_s: the altitude is held this long before the descent (the braking to a stop
            on the estimated velocity happens meanwhile), s; PX4 holds for
            ``COM_FAIL_ACT_T`` (5 s) before a failsafe action. The descent is at
            ``mission.land_speed_m_s`` (PX4 ``MPC_LAND_SPEED``, as its Descend mode).
    """

    pos_fs_eph_m: float = _key(5.0, _eph_threshold)
    noaid_timeout_s: float = _key(5.0, num(0.5, 3600.0))
    delay_s: float = _key(1.0, num(0.0, 60.0))
    hold_s: float = _key(5.0, num(0.0, 60.0))


# -- the camera section (issue 14) -------------------------------------------------------

# Rendered image sizes accepted, px (a side of 16 px is a thumbnail; 4096 is the largest
# offscreen buffer every OpenGL 3 implementation must offer, GL_MAX_RENDERBUFFER_SIZE).
CAMERA_SIZE_RANGE_PX = (16, 4096)


def _camera_size(value: Any, field_: str) -> int:
    return integer(value, field_, *CAMERA_SIZE_RANGE_PX)


@dataclass(frozen=True)
class CameraConfig:
    """The reconnaissance camera (the ``camera`` section; :mod:`sim.plant.camera`).

    Attributes:
        enabled: photograph each target at the start of its dwell, into the recording
            (``python -m sim.run``; ``python -m sim.batch`` only with ``--camera``).
        width, height: the rendered image, px (square pixels).
        fov_deg: horizontal field of view, deg; None for the lens of ``models/quad.xml``
            (a 1/2.3 in sensor behind a 3.543 mm lens: 82.1 deg).
        gimbal_pitch_deg: the gimbal's pitch, held: -90 straight down, 0 level, positive
            up, deg; the range of the DJI Phantom 3's gimbal, -90 to +30 deg (DJI's
            specification, "pitch: -90 to +30 deg").
        rate_hz: continuous video, frames per second of simulated time (0: none); at most
            ``recording.rate_hz`` (the frames are posed from the recording's samples).
        jpeg_quality: the photos' JPEG quality, 1-95 (Pillow's scale: above 95 its
            documentation advises against, files grow for no visible gain).
    """

    enabled: bool = _key(True, boolean)
    width: int = _key(640, _camera_size)
    height: int = _key(480, _camera_size)
    fov_deg: float | None = _key(None, optional(num(1.0, 170.0)))
    gimbal_pitch_deg: float = _key(-90.0, num(-90.0, 30.0))
    rate_hz: float = _key(0.0, NON_NEGATIVE)
    jpeg_quality: int = _key(85, lambda value, field_: integer(value, field_, 1, 95))


@dataclass(frozen=True)
class SimScenario:
    """A validated flight scenario: the planner's part (``scenario``: targets in ENU, home,
    planner configuration) and one typed section each; ``gains`` merges the defaults, the
    gains file, the inline gains and the rates; ``seed`` seeds all randomness;
    ``endpoints_given``: whether the file set ``planner.endpoints`` (else the sim plans
    from the take-off point)."""

    scenario: Scenario
    mission: MissionConfig = field(default_factory=MissionConfig)
    gains: CascadeGains = field(default_factory=load_gains)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    wind: WindConfig = field(default_factory=WindConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    seed: int = 0
    endpoints_given: bool = False
    faults: FaultConfig = field(default_factory=FaultConfig)
    estimator: EstimatorKeys = field(default_factory=EstimatorKeys)
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def path(self) -> Path:
        return self.scenario.path

    @property
    def enu(self) -> LocalENU:
        """The world's geodetic anchor: the home point (local scenarios: see LOCAL_SCENARIO_ANCHOR)."""
        return self.scenario.frame if self.scenario.frame is not None else LocalENU(*LOCAL_SCENARIO_ANCHOR)

    @property
    def targets_world_m(self) -> np.ndarray:
        """Targets in the sim's world frame (ENU, origin at home), m, (n, 3)."""
        return self.scenario.targets.enu_m - self.scenario.home_enu_m

    def with_seed(self, seed: int) -> SimScenario:
        """A copy with another seed."""
        return replace(self, seed=int(seed))


def load_sim_scenario(path: str | Path) -> SimScenario:
    """Load a scenario file for flight.

    Raises:
        ScenarioError: any problem, naming the file and the field.
    """
    path = Path(path)
    doc = read_scenario_doc(path)  # a mission file: its targets, every flight key at its default
    scenario = scenario_from_doc(path, doc)  # targets, home, planner; rejects unknown top-level keys
    with naming(path):
        mission = MissionConfig(**section(doc.get("mission"), "mission", checks_of(MissionConfig)))
        if mission.land_height_m >= mission.cruise_altitude_m:
            raise fail("mission.land_height_m", f"must be below cruise_altitude_m ({mission.cruise_altitude_m:g} m)")
        if mission.land_z_vel_max_m_s >= mission.land_speed_m_s:
            raise fail("mission.land_z_vel_max_m_s", f"must be below land_speed_m_s ({mission.land_speed_m_s:g} m/s)")
        physics = PhysicsConfig(**section(doc.get("physics"), "physics", checks_of(PhysicsConfig)))
        sensors = _sensors(doc.get("sensors"))
        gains = _controller(doc.get("controller"), path)
        wind = _wind(doc.get("wind"), mission)
        recording = RecordingConfig(**section(doc.get("recording"), "recording", checks_of(RecordingConfig)))
        seed = integer(doc.get("seed", 0), "seed", 0, 2**63 - 1)
        _check_rates(physics, sensors, gains, recording)
        faults = _faults(doc.get("faults"))
        estimator = EstimatorKeys(**section(doc.get("estimator"), "estimator", checks_of(EstimatorKeys)))
        failsafe = FailsafeConfig(**section(doc.get("failsafe"), "failsafe", checks_of(FailsafeConfig)))
        camera = _camera(doc.get("camera"), recording)
    endpoints_given = "endpoints" in mapping(doc.get("planner"), "planner")
    return SimScenario(scenario, mission, gains, physics, sensors, wind, recording, seed, endpoints_given, faults,
                       estimator, failsafe, camera)


def _camera(value: Any, recording: RecordingConfig) -> CameraConfig:
    camera = CameraConfig(**section(value, "camera", checks_of(CameraConfig)))
    if camera.rate_hz > recording.rate_hz:
        raise fail("camera.rate_hz", f"must not exceed recording.rate_hz ({recording.rate_hz:g} Hz): the video's "
                   f"frames are posed from the recording's samples")
    return camera


# -- the sections -----------------------------------------------------------------------

_SENSORS = {"imu": ImuConfig, "mag": MagConfig, "gps": GpsConfig, "baro": BaroConfig}


def _imu_rate(value: Any, field_: str) -> float:
    rate = POSITIVE(value, field_)
    if rate < MIN_IMU_RATE_HZ:
        raise fail(field_, f"expected at least {MIN_IMU_RATE_HZ:g} Hz (the rate loop runs at the IMU rate), "
                   f"got {rate:g}")
    return rate


def _after_start(d: dict, where: str) -> None:
    if d["end_s"] <= d["start_s"]:
        raise fail(f"{where}.end_s", f"must be after start_s ({d['start_s']:g} s), got {d['end_s']:g}")


def _outage(value: Any, field_: str) -> dict[str, float]:
    d = section(value, field_, {"start_s": NON_NEGATIVE, "end_s": NON_NEGATIVE}, ("start_s", "end_s"))
    _after_start(d, field_)
    return {"outage_start_s": d["start_s"], "outage_end_s": d["end_s"]}


def _sensor_checks(cls: type) -> dict[str, Check]:
    """Every field of a sensor's config: its rate and a correlation time > 0, the rest >= 0."""
    checks = {f.name: POSITIVE if f.name in ("rate_hz", "pos_gm_tau_s") else NON_NEGATIVE
              for f in fields(cls) if not f.name.startswith("outage_")}
    if cls is ImuConfig:
        checks["rate_hz"] = _imu_rate
    if cls is GpsConfig:
        checks["outage"] = _outage  # for outage_start_s and outage_end_s
    return checks


def _sensors(value: Any) -> SensorConfig:
    d = mapping(value, "sensors", ("ideal", *_SENSORS))
    base = SensorConfig.ideal() if "ideal" in d and boolean(d["ideal"], "sensors.ideal") else SensorConfig()
    parts = {}
    for name, cls in _SENSORS.items():
        kw = section(d.get(name), f"sensors.{name}", _sensor_checks(cls))
        kw.update(kw.pop("outage", {}))
        try:
            parts[name] = replace(getattr(base, name), **kw)
        except ValueError as err:  # a check of sim.plant.sensors beyond the ones above
            raise fail(f"sensors.{name}", str(err)) from None
    return SensorConfig(**parts)


def _controller(value: Any, path: Path) -> CascadeGains:
    """The gains: controllers/gains.yaml, the gains file, the inline gains, the rates (later wins)."""
    d = mapping(value, "controller", ("gains_file", "gains", "rates"))
    inline = f"{path}: "  # the source names of the inline layers: this file, then the field
    try:
        layers: list[tuple[str, Mapping]] = [(str(DEFAULT_GAINS_PATH), read_gains_file(DEFAULT_GAINS_PATH))]
        if d.get("gains_file") is not None:
            # Relative to the scenario's directory (an absolute name stays as it is).
            gains_path = path.parent / file_name(d["gains_file"], "controller.gains_file")
            gains_doc = read_gains_file(gains_path)  # core.yamlfile's errors, as GainsError
            with naming(gains_path):
                _check_gain_leaves(gains_doc, "")
            layers.append((str(gains_path), gains_doc))
        for key in ("gains", "rates"):
            if d.get(key) is not None:
                where = f"controller.{key}"
                _check_gain_leaves(mapping(d[key], where), where)
                layers.append((inline + where, {"rates": d[key]} if key == "rates" else d[key]))
        return gains_from_layers(layers)
    except GainsError as err:
        if err.source.startswith(inline + "controller."):
            where = err.source.removeprefix(inline)
            key = err.key.removeprefix("rates.") if where == "controller.rates" else err.key
            raise fail(f"{where}.{key}" if key else where, err.problem) from None
        # A gains file's own error: name that file and its key.
        raise ScenarioError(err.source, err.key, err.problem) from None


def _check_gain_leaves(doc: Mapping, where: str) -> None:
    """Refuse gain values that are neither mappings, numbers, short words nor null, before
    controllers.gains quotes them: a YAML alias bomb (a billion-item list) in a gain would
    be spelt out in full, an integer of hundreds of digits overflows a float. Each object
    is visited once, so shared (aliased) mappings cost nothing."""
    seen: set[int] = set()

    def walk(node: Mapping, where: str) -> None:
        if id(node) in seen:
            return
        seen.add(id(node))
        for key, value in node.items():
            dotted = f"{where}.{key}" if where else str(key)
            if isinstance(value, dict):
                walk(value, dotted)
            elif isinstance(value, str) and len(value) <= 64:
                pass  # a word (a PID block's separation form): controllers.gains checks it
            elif value is not None:
                real(value, dotted)

    walk(doc, where)


_TURBULENCE = {"sigma_h_m_s": num(0.0, 50.0), "sigma_v_m_s": num(0.0, 50.0), "length_h_m": POSITIVE,
               "length_v_m": POSITIVE}
_GUST = {"start_s": NON_NEGATIVE, "duration_s": POSITIVE, "speed_m_s": num(0.0, 100.0), "from_deg": ANGLE_DEG,
         "up_m_s": num(-50.0, 50.0)}


def _wind(value: Any, mission: MissionConfig) -> WindConfig:
    d = section(value, "wind", {"speed_m_s": num(0.0, 100.0), "from_deg": ANGLE_DEG, "turbulence": None, "gusts": None})
    speed, from_deg = d.get("speed_m_s", 0.0), d.get("from_deg", 270.0)
    turbulence = None
    if "turbulence" in d:
        # Keys not given: MIL-F-8785C's low-altitude values at the cruise altitude (in _TURBULENCE's order).
        defaults = dict(zip(_TURBULENCE, mil_f_8785c_low_altitude(mission.cruise_altitude_m, speed)))
        turbulence = Turbulence(**defaults | section(d["turbulence"], "wind.turbulence", _TURBULENCE))
    gusts = []
    for i, g in enumerate(_list(d.get("gusts", []), "wind.gusts", "gusts")):
        g = section(g, f"wind.gusts[{i}]", _GUST, ("start_s", "duration_s", "speed_m_s"))
        peak = horizontal_wind_enu(g["speed_m_s"], g.get("from_deg", from_deg))
        peak[2] = g.get("up_m_s", 0.0)
        gusts.append(Gust(g["start_s"], g["duration_s"], peak))
    return WindConfig(horizontal_wind_enu(speed, from_deg), turbulence, tuple(gusts))


def _list(value: Any, field_: str, what: str, most: int = math.inf) -> list:
    if not isinstance(value, list):
        raise fail(field_, f"expected a list of {what}, got {describe(value)}")
    if len(value) > most:
        raise fail(field_, f"expected at most {most} {what}, got {len(value)}")
    return value


# Each fault type: its class, the checks of its keys (named as the class's fields, but
# gps_jump's offset_m), the keys it requires.
_FAULTS = {
    "gps_jump": (GpsJump, {"start_s": NON_NEGATIVE, "end_s": NON_NEGATIVE, "offset_m": vector(10_000.0)},
                 ("start_s", "end_s", "offset_m")),
    "imu_bias_step": (ImuBiasStep, {"start_s": NON_NEGATIVE, "accel_m_s2": vector(100.0),
                                    "gyro_rad_s": vector(10.0)}, ("start_s",)),
    "motor_loss": (MotorLoss, {"start_s": NON_NEGATIVE, "rotor": lambda v, f: integer(v, f, 0, 3),
                               "thrust_fraction": num(0.0, 1.0)}, ("start_s", "rotor")),
}


def _faults(value: Any) -> FaultConfig:
    found: dict[str, list] = {kind: [] for kind in FAULT_TYPES}
    for i, raw in enumerate(_list([] if value is None else value, "faults", "faults", MAX_FAULTS)):
        where = f"faults[{i}]"
        kind = mapping(raw, where).get("type")
        if kind not in FAULT_TYPES:
            shown = repr(kind) if isinstance(kind, str) else describe(kind)
            raise fail(f"{where}.type", f"expected one of: {', '.join(FAULT_TYPES)}; got {shown}")
        cls, checks, required = _FAULTS[kind]
        d = section(raw, where, {"type": None, **checks}, required)
        del d["type"]
        held = {"gps_jump": ("MAX_GPS_JUMPS", MAX_GPS_JUMPS, "GPS receiver"),
                "imu_bias_step": ("MAX_IMU_BIAS_STEPS", MAX_IMU_BIAS_STEPS, "IMU")}.get(kind)
        if held is not None and len(found[kind]) == held[1]:
            name, most, sensor = held
            raise fail(where, f"expected at most {most} {kind} faults "
                       f"(sim.plant.sensors.{name}: the {sensor}'s record holds that many)")
        if kind == "gps_jump":
            _after_start(d, where)
            d["offset_enu_m"] = d.pop("offset_m")
        elif kind == "imu_bias_step" and not {"accel_m_s2", "gyro_rad_s"} & d.keys():
            raise fail(where, "give accel_m_s2 or gyro_rad_s (or both)")
        found[kind].append(cls(**d))
    return FaultConfig(tuple(found["gps_jump"]), tuple(found["imu_bias_step"]), tuple(found["motor_loss"]))


def _check_rates(physics: PhysicsConfig, sensors: SensorConfig, gains: CascadeGains,
                 recording: RecordingConfig) -> None:
    """Checks across sections: the loops and sensors against the physics rate."""
    imu = sensors.imu.rate_hz
    if gains.rates.rate_hz > imu * (1.0 + _RATIO_TOLERANCE):
        raise fail("controller.rates.rate_hz",
                   f"must not exceed the IMU rate ({imu:g} Hz): the rate loop runs on each IMU sample")
    for name in _SENSORS:
        if getattr(sensors, name).rate_hz > physics.rate_hz * (1.0 + _RATIO_TOLERANCE):
            raise fail(f"sensors.{name}.rate_hz", f"must not exceed the physics rate ({physics.rate_hz:g} Hz)")
    ratio = physics.rate_hz / imu
    if abs(ratio - round(ratio)) > _RATIO_TOLERANCE * ratio:
        raise fail("physics.rate_hz", f"must be an integer multiple of the IMU rate ({imu:g} Hz)")
    if recording.rate_hz > physics.rate_hz:
        raise fail("recording.rate_hz", f"must not exceed the physics rate ({physics.rate_hz:g} Hz)")
