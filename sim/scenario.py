"""Flight scenarios: the planner's scenario file plus the sections that say how to fly it.

The targets, ``home`` and ``planner`` are read by :func:`planner.scenario.load_scenario`
(so ``python -m planner`` accepts the same files); this module validates the flight
sections into typed, frozen objects. Every key has a default: a file with only
``targets`` flies. All keys, with their defaults::

    seed: 0                       # one seed for all sensor noise and the turbulence
    mission:
      cruise_altitude_m: 30       # height of every leg above the home point, m
      speed_m_s: 5                # speed limit of the legs, m/s
      accel_m_s2: 3               # acceleration limit of every leg (take-off and landing too), m/s^2
      climb_rate_m_s: 3           # take-off climb speed, m/s
      descent_rate_m_s: 1.5       # descent speed down to land_height_m, m/s
      land_speed_m_s: 0.7         # final descent speed to touchdown, m/s
      land_height_m: 3            # height above ground where the final descent begins, m
      dwell_s: 2                  # hold over each target once it is reached, s
      acceptance_radius_m: 5      # "reached": TRUE position within this of the waypoint, m
      reach_timeout_s: 20         # give a target up this long after the setpoint got there, s
      return_home: false          # after the last target fly home and land there
      heading_deg: null           # null: face along each leg; a number: fixed heading,
                                  # deg counter-clockwise from east (ENU yaw)
      max_deviation_m: 50         # true position this far from the setpoint: diverged, m
      time_limit_s: null          # null: 1.5 x the estimated mission time + 60 s
      preflight_settle_s: 2       # arm this long after the estimator's alignment, s
      land_z_vel_max_m_s: 0.25    # land detector (PX4 LNDMC_Z_VEL_MAX): estimated |v_up| below, m/s
      land_xy_vel_max_m_s: 1.5    # (LNDMC_XY_VEL_MAX) estimated horizontal speed below, m/s
      land_rot_max_deg_s: 20      # (LNDMC_ROT_MAX) estimated roll/pitch rate below, deg/s
      land_trigger_time_s: 1      # (LNDMC_TRIG_TIME) its three stages, a third each, s
    controller:
      gains_file: null            # a gains YAML over controllers/gains.yaml (relative to this file)
      gains: {}                   # inline gains, same shape as controllers/gains.yaml, merged last
      rates: {}                   # loop rates, shorthand for gains.rates:
                                  # {rate_hz: 250, attitude_hz: 250, position_hz: 50}
    physics:
      rate_hz: 500                # default: the model's timestep (models/quad.xml: 2 ms)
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
field); ``python -m sim.run`` prints it and exits with code 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.gains import (
    DEFAULT_GAINS_PATH,
    CascadeGains,
    GainsError,
    gains_from_layers,
    load_gains,
    read_gains_file,
)
from planner.geodesy import LocalENU
from planner.scenario import FieldChecks, Scenario, ScenarioError, describe, load_scenario, read_yaml
from sim.plant.faults import FAULT_TYPES, FaultConfig, GpsJump, ImuBiasStep, MotorLoss
from sim.plant.sensors import BaroConfig, GpsConfig, ImuConfig, MagConfig, SensorConfig
from sim.plant.vehicle import load_model
from sim.plant.wind import Gust, Turbulence, WindConfig, horizontal_wind_enu, mil_f_8785c_low_altitude

# Local (x/y) scenarios have no geodetic anchor, but the GPS receiver reports longitude
# and latitude: they are placed at the Kaifeng home point (the paper's target A), whose
# Earth magnetic field models/quad.xml carries. lon deg, lat deg, h m.
LOCAL_SCENARIO_ANCHOR = (114.3194, 34.8249, 0.0)

# Physics rates accepted, Hz: from the 250 Hz floor of the IMU (issue 3) to 10 kHz.
PHYSICS_RATE_RANGE_HZ = (250.0, 10_000.0)
# How far a rate may be from an integer ratio of another and still count as one.
_RATIO_TOLERANCE = 1e-6


@dataclass(frozen=True)
class MissionConfig:
    """How to fly the cruise (the scenario's ``mission`` section).

    Attributes:
        cruise_altitude_m: height of the legs above the home point (ENU up), m. Assumed
            30 m: above campus trees and four-storey buildings, far below the 120 m
            ceiling of light UAVs. The simulated ground is a plane at the home point's
            height: target heights are drawn, not flown around.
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
        acceptance_radius_m: a target counts as reached when the TRUE position comes
            within this distance of its waypoint, m. 5 m: the 95 % horizontal error radius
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

    cruise_altitude_m: float = 30.0
    speed_m_s: float = 5.0
    accel_m_s2: float = 3.0
    climb_rate_m_s: float = 3.0
    descent_rate_m_s: float = 1.5
    land_speed_m_s: float = 0.7
    land_height_m: float = 3.0
    dwell_s: float = 2.0
    acceptance_radius_m: float = 5.0
    reach_timeout_s: float = 20.0
    return_home: bool = False
    heading_deg: float | None = None
    max_deviation_m: float = 50.0
    time_limit_s: float | None = None
    preflight_settle_s: float = 2.0
    land_z_vel_max_m_s: float = 0.25
    land_xy_vel_max_m_s: float = 1.5
    land_rot_max_deg_s: float = 20.0
    land_trigger_time_s: float = 1.0


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics stepping (the ``physics`` section).

    Attributes:
        rate_hz: physics rate, Hz (timestep 1 / rate_hz); the loader's default is the
            model's own timestep (``models/quad.xml``: 2 ms, 500 Hz).
    """

    rate_hz: float = 500.0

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

    path: str | None = None
    rate_hz: float = 50.0


@dataclass(frozen=True)
class SimScenario:
    """A validated flight scenario.

    Attributes:
        scenario: the planner's part (targets in ENU, home, planner configuration).
        mission: how to fly.
        gains: the controller's gains (defaults, gains file, inline gains, rates merged).
        physics: physics stepping.
        sensors: the sensors' configuration (GPS outage included).
        wind: the wind.
        recording: the recording.
        seed: the seed of all randomness.
        endpoints_given: whether the file set ``planner.endpoints`` (else the sim plans
            from the take-off point).
        faults: injected faults (:mod:`sim.plant.faults`); empty by default.
    """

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
    scenario = load_scenario(path)  # targets, home, planner; rejects unknown top-level keys
    doc = read_yaml(path)
    v = _Fields(path)
    mission = v.mission(doc.get("mission", {}))
    physics = v.physics(doc.get("physics", {}), 1.0 / load_model().opt.timestep)
    sensors = v.sensors(doc.get("sensors", {}))
    gains = v.controller(doc.get("controller", {}))
    wind = v.wind(doc.get("wind", {}), mission)
    recording = v.recording(doc.get("recording", {}))
    seed = v.integer(doc.get("seed", 0), "seed", 0, 2**63 - 1)
    planner_doc = doc.get("planner", {})
    endpoints_given = isinstance(planner_doc, dict) and "endpoints" in planner_doc
    v.rates(physics, sensors, gains, recording)
    faults = v.faults(doc.get("faults", []))
    return SimScenario(scenario, mission, gains, physics, sensors, wind, recording, seed, endpoints_given, faults)


# -- validation ----------------------------------------------------------------------


def _dataclass_keys(cls: type, exclude: tuple[str, ...] = ()) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.name not in exclude)


class _Fields(FieldChecks):
    """The flight sections' field checks, on top of the planner's."""

    def mapping(self, value: Any, field_: str, allowed: tuple[str, ...]) -> Mapping:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.fail(field_, f"expected a mapping, got {describe(value)}")
        self.known_keys(value, allowed, field_)
        return value

    def positive(self, value: Any, field_: str, hi: float = math.inf) -> float:
        return self.number(value, field_, 0.0, hi, lo_open=True)

    def optional(self, value: Any, field_: str, check) -> float | None:
        return None if value is None else check(value, field_)

    def integer(self, value: Any, field_: str, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field_, f"expected an integer, got {describe(value)}")
        if not lo <= value <= hi:
            raise self.fail(field_, f"expected an integer in [{lo}, {hi}], got {value}")
        return value

    def boolean(self, value: Any, field_: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(field_, f"expected true or false, got {describe(value)}")
        return value

    # -- sections ----------------------------------------------------------------------

    def mission(self, value: Any) -> MissionConfig:
        d = self.mapping(value, "mission", _dataclass_keys(MissionConfig))
        # Checked in this fixed order, not the file's: of several bad keys, the first here is reported.
        checks = dict.fromkeys(("speed_m_s", "accel_m_s2", "climb_rate_m_s", "descent_rate_m_s", "land_speed_m_s",
                                "acceptance_radius_m", "reach_timeout_s", "max_deviation_m", "land_z_vel_max_m_s",
                                "land_xy_vel_max_m_s", "land_rot_max_deg_s", "land_trigger_time_s"), self.positive)
        checks.update(cruise_altitude_m=lambda v, f: self.number(v, f, 1.0, 10_000.0),
                      land_height_m=lambda v, f: self.number(v, f, 0.0),
                      dwell_s=lambda v, f: self.number(v, f, 0.0),
                      preflight_settle_s=lambda v, f: self.number(v, f, 0.0),
                      return_home=self.boolean,
                      heading_deg=lambda v, f: self.optional(v, f, self.number),
                      time_limit_s=lambda v, f: self.optional(v, f, self.positive))
        m = MissionConfig(**{key: check(d[key], f"mission.{key}") for key, check in checks.items() if key in d})
        if m.land_height_m >= m.cruise_altitude_m:
            raise self.fail("mission.land_height_m", f"must be below cruise_altitude_m ({m.cruise_altitude_m:g} m)")
        if m.land_z_vel_max_m_s >= m.land_speed_m_s:
            raise self.fail("mission.land_z_vel_max_m_s", f"must be below land_speed_m_s ({m.land_speed_m_s:g} m/s)")
        return m

    def physics(self, value: Any, model_rate_hz: float) -> PhysicsConfig:
        d = self.mapping(value, "physics", _dataclass_keys(PhysicsConfig))
        rate = model_rate_hz
        if d.get("rate_hz") is not None:
            rate = self.number(d["rate_hz"], "physics.rate_hz", *PHYSICS_RATE_RANGE_HZ)
        return PhysicsConfig(rate)

    def recording(self, value: Any) -> RecordingConfig:
        d = self.mapping(value, "recording", _dataclass_keys(RecordingConfig))
        kw: dict[str, Any] = {}
        if d.get("path") is not None:
            p = d["path"]
            if not isinstance(p, str) or not p.strip():
                raise self.fail("recording.path", f"expected a file name, got {describe(p)}")
            kw["path"] = p
        if "rate_hz" in d:
            kw["rate_hz"] = self.number(d["rate_hz"], "recording.rate_hz", 1.0, 10_000.0)
        return RecordingConfig(**kw)

    def sensors(self, value: Any) -> SensorConfig:
        d = self.mapping(value, "sensors", ("ideal", "imu", "mag", "gps", "baro"))
        base = SensorConfig()
        if "ideal" in d and self.boolean(d["ideal"], "sensors.ideal"):
            base = SensorConfig.ideal()
        parts = {}
        for name, cls in (("imu", ImuConfig), ("mag", MagConfig), ("gps", GpsConfig), ("baro", BaroConfig)):
            current = getattr(base, name)
            exclude = ("outage_start_s", "outage_end_s") if cls is GpsConfig else ()
            keys = _dataclass_keys(cls, exclude) + (("outage",) if cls is GpsConfig else ())
            section = self.mapping(d.get(name, {}), f"sensors.{name}", keys)
            kw: dict[str, Any] = {}
            for key, raw in section.items():
                field_ = f"sensors.{name}.{key}"
                if key == "outage":
                    kw.update(self.outage(raw))
                elif key.startswith("rate_hz") or key == "pos_gm_tau_s":
                    kw[key] = self.positive(raw, field_)
                else:
                    kw[key] = self.number(raw, field_, 0.0)
            if name == "imu" and "rate_hz" in kw and kw["rate_hz"] < 250.0:
                raise self.fail("sensors.imu.rate_hz",
                                f"expected at least 250 Hz (the rate loop runs at the IMU rate), got {kw['rate_hz']:g}")
            try:
                parts[name] = replace(current, **kw)
            except ValueError as err:  # a check of sim.plant.sensors beyond the ones above
                raise self.fail(f"sensors.{name}", str(err)) from None
        return SensorConfig(**parts)

    def outage(self, value: Any) -> dict[str, float]:
        d = self.mapping(value, "sensors.gps.outage", ("start_s", "end_s"))
        self.require(d, ("start_s", "end_s"), "sensors.gps.outage")
        start = self.number(d["start_s"], "sensors.gps.outage.start_s", 0.0)
        end = self.number(d["end_s"], "sensors.gps.outage.end_s", 0.0)
        if end <= start:
            raise self.fail("sensors.gps.outage.end_s", f"must be after start_s ({start:g} s), got {end:g}")
        return {"outage_start_s": start, "outage_end_s": end}

    def controller(self, value: Any) -> CascadeGains:
        d = self.mapping(value, "controller", ("gains_file", "gains", "rates"))
        layers: list[tuple[str, Mapping]] = []
        sources: dict[str, str] = {}
        try:
            layers.append((str(DEFAULT_GAINS_PATH), read_gains_file(DEFAULT_GAINS_PATH)))
            if d.get("gains_file") is not None:
                name = d["gains_file"]
                if not isinstance(name, str) or not name.strip():
                    raise self.fail("controller.gains_file", f"expected a file name, got {describe(name)}")
                gains_path = Path(name) if Path(name).is_absolute() else self.path.parent / name
                gains_doc = read_gains_file(gains_path)  # core.yamlfile's errors, as GainsError
                _check_gain_leaves(gains_doc, "", lambda key, problem: ScenarioError(gains_path, key, problem))
                layers.append((str(gains_path), gains_doc))
            for key, prefix in (("gains", "controller.gains"), ("rates", "controller.rates")):
                if d.get(key) is None:
                    continue
                layer = d[key]
                if not isinstance(layer, dict):
                    raise self.fail(prefix, f"expected a mapping, got {describe(layer)}")
                _check_gain_leaves(layer, prefix, self.fail)
                source = f"{self.path}: {prefix}"
                sources[source] = prefix
                layers.append((source, {"rates": layer} if key == "rates" else layer))
            return gains_from_layers(layers)
        except GainsError as err:
            if err.source in sources:
                key = err.key.removeprefix("rates.") if sources[err.source] == "controller.rates" else err.key
                raise self.fail(f"{sources[err.source]}.{key}" if key else sources[err.source], err.problem) from None
            # A gains file's own error: name that file and its key.
            raise ScenarioError(err.source, err.key, err.problem) from None

    def wind(self, value: Any, mission: MissionConfig) -> WindConfig:
        d = self.mapping(value, "wind", ("speed_m_s", "from_deg", "turbulence", "gusts"))
        speed = self.number(d.get("speed_m_s", 0.0), "wind.speed_m_s", 0.0, 100.0)
        from_deg = self.number(d.get("from_deg", 270.0), "wind.from_deg", -360.0, 360.0)
        turbulence = None
        if d.get("turbulence") is not None:
            keys = _dataclass_keys(Turbulence)
            t = self.mapping(d["turbulence"], "wind.turbulence", keys)
            sigma_h, sigma_v, length_h, length_v = mil_f_8785c_low_altitude(mission.cruise_altitude_m, speed)
            defaults = {"sigma_h_m_s": sigma_h, "sigma_v_m_s": sigma_v, "length_h_m": length_h, "length_v_m": length_v}
            kw = {}
            for key in keys:
                field_ = f"wind.turbulence.{key}"
                if key not in t:
                    kw[key] = defaults[key]
                elif key.startswith("sigma"):
                    kw[key] = self.number(t[key], field_, 0.0, 50.0)
                else:
                    kw[key] = self.positive(t[key], field_)
            turbulence = Turbulence(**kw)
        gusts = []
        raw_gusts = [] if d.get("gusts") is None else d["gusts"]
        if not isinstance(raw_gusts, list):
            raise self.fail("wind.gusts", f"expected a list of gusts, got {describe(raw_gusts)}")
        for i, g in enumerate(raw_gusts):
            f = f"wind.gusts[{i}]"
            g = self.mapping(g, f, ("start_s", "duration_s", "speed_m_s", "from_deg", "up_m_s"))
            self.require(g, ("start_s", "duration_s", "speed_m_s"), f)
            peak = horizontal_wind_enu(
                self.number(g["speed_m_s"], f"{f}.speed_m_s", 0.0, 100.0),
                self.number(g.get("from_deg", from_deg), f"{f}.from_deg", -360.0, 360.0),
            )
            peak[2] = self.number(g.get("up_m_s", 0.0), f"{f}.up_m_s", -50.0, 50.0)
            gusts.append(Gust(self.number(g["start_s"], f"{f}.start_s", 0.0),
                              self.positive(g["duration_s"], f"{f}.duration_s"), peak))
        return WindConfig(horizontal_wind_enu(speed, from_deg), turbulence, tuple(gusts), mission.speed_m_s)

    def vector(self, value: Any, field_: str, hi: float) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            raise self.fail(field_, f"expected a list of 3 numbers, got {describe(value)}")
        return tuple(self.number(x, f"{field_}[{i}]", -hi, hi) for i, x in enumerate(value))

    def faults(self, value: Any) -> FaultConfig:
        if value is None:
            return FaultConfig()
        if not isinstance(value, list):
            raise self.fail("faults", f"expected a list of faults, got {describe(value)}")
        if len(value) > 1000:
            raise self.fail("faults", f"expected at most 1000 faults, got {len(value)}")
        jumps, steps, losses = [], [], []
        keys = {"gps_jump": ("type", "start_s", "end_s", "offset_m"),
                "imu_bias_step": ("type", "start_s", "accel_m_s2", "gyro_rad_s"),
                "motor_loss": ("type", "start_s", "rotor", "thrust_fraction")}
        for i, raw in enumerate(value):
            f = f"faults[{i}]"
            if not isinstance(raw, dict):
                raise self.fail(f, f"expected a mapping, got {describe(raw)}")
            kind = raw.get("type")
            if kind not in FAULT_TYPES:
                shown = repr(kind) if isinstance(kind, str) else describe(kind)
                raise self.fail(f"{f}.type", f"expected one of: {', '.join(FAULT_TYPES)}; got {shown}")
            d = self.mapping(raw, f, keys[kind])
            self.require(d, ("start_s",), f)
            start = self.number(d["start_s"], f"{f}.start_s", 0.0)
            if kind == "gps_jump":
                self.require(d, ("end_s", "offset_m"), f)
                end = self.number(d["end_s"], f"{f}.end_s", 0.0)
                if end <= start:
                    raise self.fail(f"{f}.end_s", f"must be after start_s ({start:g} s), got {end:g}")
                jumps.append(GpsJump(start, end, self.vector(d["offset_m"], f"{f}.offset_m", 10_000.0)))
            elif kind == "imu_bias_step":
                if "accel_m_s2" not in d and "gyro_rad_s" not in d:
                    raise self.fail(f, "give accel_m_s2 or gyro_rad_s (or both)")
                accel = self.vector(d.get("accel_m_s2", [0, 0, 0]), f"{f}.accel_m_s2", 100.0)
                gyro = self.vector(d.get("gyro_rad_s", [0, 0, 0]), f"{f}.gyro_rad_s", 10.0)
                steps.append(ImuBiasStep(start, accel, gyro))
            else:
                self.require(d, ("rotor",), f)
                rotor = self.integer(d["rotor"], f"{f}.rotor", 0, 3)
                fraction = self.number(d.get("thrust_fraction", 0.7), f"{f}.thrust_fraction", 0.0, 1.0)
                losses.append(MotorLoss(start, rotor, fraction))
        return FaultConfig(tuple(jumps), tuple(steps), tuple(losses))

    def rates(self, physics: PhysicsConfig, sensors: SensorConfig, gains: CascadeGains,
              recording: RecordingConfig) -> None:
        """Checks across sections: the loops and sensors against the physics rate."""
        imu = sensors.imu.rate_hz
        if gains.rates.rate_hz > imu * (1.0 + _RATIO_TOLERANCE):
            raise self.fail("controller.rates.rate_hz",
                            f"must not exceed the IMU rate ({imu:g} Hz): the rate loop runs on each IMU sample")
        for name in ("imu", "mag", "gps", "baro"):
            rate = getattr(sensors, name).rate_hz
            if rate > physics.rate_hz * (1.0 + _RATIO_TOLERANCE):
                raise self.fail(f"sensors.{name}.rate_hz", f"must not exceed the physics rate ({physics.rate_hz:g} Hz)")
        ratio = physics.rate_hz / imu
        if abs(ratio - round(ratio)) > _RATIO_TOLERANCE * ratio:
            raise self.fail("physics.rate_hz", f"must be an integer multiple of the IMU rate ({imu:g} Hz)")
        if recording.rate_hz > physics.rate_hz:
            raise self.fail("recording.rate_hz", f"must not exceed the physics rate ({physics.rate_hz:g} Hz)")


def _check_gain_leaves(doc: Mapping, prefix: str, fail) -> None:
    """Refuse gain values that are neither mappings, numbers nor null, before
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
            elif value is None:
                continue
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                raise fail(dotted, f"expected a number, got {describe(value)}")
            else:
                try:
                    float(value)
                except OverflowError:
                    raise fail(dotted, "expected a finite number, got an integer too large for a float") from None

    walk(doc, prefix)
