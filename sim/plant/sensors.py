"""Simulated sensors: IMU, magnetometer, GPS receiver and barometer, with realistic errors.

Each sensor turns the true values of one physics step (:class:`sim.plant.state.Measurands`)
into a sample at its own rate, or ``None`` between samples. :class:`SensorSuite` runs all
four from one seeded ``numpy.random.Generator`` (each sensor gets a child generator
spawned from it, so switching one sensor off or to ideal does not change another's noise).
No MuJoCo here: the models are plain numpy and numba and can be tested on their own.

The per-sample models (IMU, magnetometer, barometer, the GPS receiver with its
sampling schedule and delivery queue) are written once, as numba-compiled functions over
named records (``IMU_DTYPE`` etc.); the classes hold the records and call those
functions, and the compiled flight loop (:mod:`sim.compiled.loop`) calls the same
functions on the same records.

Error models (per axis, independent):

* IMU (accelerometer, gyro): ``y = x + b + n``; white noise ``n`` with per-sample standard
  deviation ``density * sqrt(rate)`` (the density is one-sided, units/sqrt(Hz)); bias
  ``b`` = turn-on bias drawn once ~ N(0, sigma_on^2), then a random walk
  ``b += sigma_rw * sqrt(dt) * N(0, 1)`` per sample.
* Magnetometer: ``y = x + n`` (hard and soft iron assumed calibrated).
* GPS: position error = first-order Gauss-Markov process (exact discretisation,
  stationary from the start) + white noise; velocity white noise; fixes are timestamped
  at their time of validity and delivered ``latency_s`` later; none during an outage.
  The errors are drawn in the local ENU frame, and the fix is that frame's position
  (what the flight loop fuses). :class:`Gps` gives Python callers the fix as a receiver
  reports it: longitude, latitude, ellipsoidal height through
  :class:`planner.geodesy.LocalENU` (CGCS2000, pyproj), velocity in ENU. The loop skips
  that conversion and the estimator's conversion back: together the identity to well
  under a micrometre (tests/test_sensors.py), and two pyproj calls, about 50 us a fix.
* Barometer: altitude of the body origin above the home point + drift (random walk) +
  white noise.

Defaults come from named datasheets, written in the datasheet's units and converted
explicitly; numbers no datasheet gives (bias random walks, the GPS error's correlation
time) are marked as assumptions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Self

import numpy as np
from numpy.typing import NDArray

from core.jit import njit_cached
from planner.geodesy import LocalENU
from sim.plant.faults import FaultConfig, GpsJump, ImuBiasStep
from sim.plant.state import Measurands

# Unit conversions, exact by definition.
DEG_TO_RAD = math.pi / 180.0
STANDARD_GRAVITY_M_S2 = 9.80665  # 1 g (CGPM 1901), for the datasheets' mg and ug
GAUSS_TO_TESLA = 1e-4
MBAR_TO_PA = 100.0
# ISA sea-level density (ICAO Doc 7488): dp/dh = -rho g converts the barometer's pressure
# noise to height (Kaifeng is at ~75 m, where rho differs by < 1 %).
ISA_RHO0_KG_M3 = 1.225
# The GPS receiver's normal draws are taken from its generator this many fixes' worth at
# a time (Gps.draw_noise; a count of fixes, chosen: any block gives the same draws).
GPS_NOISE_BLOCK_FIXES = 64
# CEP (50 % circle) of a circular 2-D Gaussian is sqrt(2 ln 2) sigma = 1.1774 sigma.
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))

# The flight controller's rate loop runs at the IMU rate; 250 Hz is its floor (issue 3).
MIN_IMU_RATE_HZ = 250.0

# u-blox NEO-M8N data sheet (UBX-15031086): horizontal position accuracy 2.5 m CEP (GPS,
# autonomous), velocity accuracy 0.05 m/s, navigation update rate up to 10 Hz.
NEO_M8N_CEP_M = 2.5
NEO_M8N_VEL_ACCURACY_M_S = 0.05
_GPS_SIGMA_H_M = NEO_M8N_CEP_M / CEP_PER_SIGMA  # 2.12 m per horizontal axis
# Assumed: vertical error 1.6x horizontal (a typical VDOP/HDOP ratio for open sky).
_GPS_V_OVER_H = 1.6
_GPS_SIGMA_V_M = _GPS_V_OVER_H * _GPS_SIGMA_H_M  # 3.39 m
# Assumed: a third of the error is fix-to-fix jitter (white), the rest slowly varying
# (atmosphere, multipath: Gauss-Markov).
_GPS_WHITE_FRACTION = 1.0 / 3.0
_GPS_GM_FRACTION = math.sqrt(1.0 - _GPS_WHITE_FRACTION**2)


# -- configuration -------------------------------------------------------------------


@dataclass(frozen=True)
class _Config:
    """A sensor's configuration. Every field typed ``float`` must be a finite number >= 0,
    and > 0 where named in ``_POSITIVE``; the ideal sensor has all of them zero but the
    timing (``_TIMING``: rate, latency, correlation time), which is not noise."""

    _POSITIVE = _TIMING = ("rate_hz",)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.type != "float":  # the GPS outage's optional times: GpsConfig checks them
                continue
            value, positive = getattr(self, f.name), f.name in self._POSITIVE
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and (value > 0.0 if positive else value >= 0.0)):
                bound = ">" if positive else ">="
                raise ValueError(f"{type(self).__name__}.{f.name} must be a finite number {bound} 0, got {value!r}")

    @classmethod
    def ideal(cls, **timing: float) -> Self:
        """No noise, bias or drift; the timing as given, else the defaults."""
        return cls(**{f.name: 0.0 for f in fields(cls) if f.type == "float" and f.name not in cls._TIMING}, **timing)


@dataclass(frozen=True)
class ImuConfig(_Config):
    """Accelerometer and gyro of an ICM-20602 class MEMS IMU.

    Datasheet figures: TDK InvenSense ICM-20602 data sheet DS-000176 rev 1.0, tables 1
    (gyroscope) and 2 (accelerometer), in the datasheet's units.

    Attributes:
        rate_hz: output data rate, Hz (>= 250; at most the physics rate).
        gyro_noise_density_mdps_rthz: rate noise spectral density, mdps/sqrt(Hz)
            (datasheet: 4).
        gyro_turn_on_bias_dps: 1-sigma turn-on bias per axis, deg/s (datasheet initial
            ZRO tolerance +-1 dps, taken as 1 sigma; the estimator's stationary alignment
            removes it, as an autopilot's boot-time gyro calibration does).
        gyro_bias_random_walk_rad_s_rts: bias random walk, rad/s/sqrt(s) (assumed, not
            in the datasheet: 1e-4, i.e. 0.06 deg/s of drift in 100 s, which the
            attitude filter's integral term tracks).
        accel_noise_density_ug_rthz: noise power spectral density, ug/sqrt(Hz) (datasheet: 100).
        accel_turn_on_bias_mg: 1-sigma turn-on bias per axis, mg (assumed 5 mg: the
            residual after the autopilot's accelerometer calibration and temperature
            drift; the datasheet's uncalibrated initial tolerance is +-25 mg).
        accel_bias_random_walk_m_s2_rts: bias random walk, m/s^2/sqrt(s) (assumed, not in
            the datasheet: 2e-3, i.e. 2 mg of drift in 100 s).
    """

    rate_hz: float = 250.0
    gyro_noise_density_mdps_rthz: float = 4.0
    gyro_turn_on_bias_dps: float = 1.0
    gyro_bias_random_walk_rad_s_rts: float = 1e-4
    accel_noise_density_ug_rthz: float = 100.0
    accel_turn_on_bias_mg: float = 5.0
    accel_bias_random_walk_m_s2_rts: float = 2e-3

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rate_hz < MIN_IMU_RATE_HZ:
            raise ValueError(f"ImuConfig.rate_hz must be at least {MIN_IMU_RATE_HZ:g} Hz (the rate loop runs at "
                             f"the IMU rate), got {self.rate_hz!r}")


@dataclass(frozen=True)
class MagConfig(_Config):
    """Three-axis magnetometer of the HMC5883L class (on the GPS mast of such airframes).

    Attributes:
        rate_hz: output rate, Hz (datasheet: up to 75 Hz in continuous mode).
        noise_mgauss: white noise, 1 sigma, milligauss (Honeywell HMC5883L data sheet:
            noise floor 2 mG, standard deviation of 100 reads).
    """

    rate_hz: float = 50.0
    noise_mgauss: float = 2.0


@dataclass(frozen=True)
class GpsConfig(_Config):
    """A u-blox M8 class GNSS receiver.

    The default horizontal error, 2.12 m per axis (2.5 m CEP, NEO-M8N data sheet), is
    split into a slowly varying Gauss-Markov part (2.0 m) and white jitter (0.71 m, a
    third); vertical is 1.6x horizontal (3.2 m and 1.13 m).

    Attributes:
        rate_hz: fix rate, Hz (5: within the 5-10 Hz of an M8 class receiver, and the
            rate of Gazebo classic's GPS plugin).
        latency_s: delay from a fix's time of validity to its delivery, s (0.11, PX4's
            default EKF2_GPS_DELAY; Gazebo classic uses 0.12).
        pos_gm_std_h_m, pos_gm_std_v_m: stationary standard deviation of the
            Gauss-Markov position error, horizontal (per axis) and vertical, m.
        pos_gm_tau_s: its correlation time, s (assumed 60 s: atmospheric and multipath
            errors vary over tens of seconds to minutes).
        pos_white_std_h_m, pos_white_std_v_m: white position noise per fix, m.
        vel_std_h_m_s, vel_std_v_m_s: white velocity noise per axis, m/s (data sheet
            0.05 m/s; vertical assumed 1.6x).
        outage_start_s, outage_end_s: no fix whose time of validity lies in
            [start, end); both None for no outage.
    """

    rate_hz: float = 5.0
    latency_s: float = 0.11
    pos_gm_std_h_m: float = _GPS_GM_FRACTION * _GPS_SIGMA_H_M
    pos_gm_std_v_m: float = _GPS_GM_FRACTION * _GPS_SIGMA_V_M
    pos_gm_tau_s: float = 60.0
    pos_white_std_h_m: float = _GPS_WHITE_FRACTION * _GPS_SIGMA_H_M
    pos_white_std_v_m: float = _GPS_WHITE_FRACTION * _GPS_SIGMA_V_M
    vel_std_h_m_s: float = NEO_M8N_VEL_ACCURACY_M_S
    vel_std_v_m_s: float = _GPS_V_OVER_H * NEO_M8N_VEL_ACCURACY_M_S
    outage_start_s: float | None = None
    outage_end_s: float | None = None

    _POSITIVE = ("rate_hz", "pos_gm_tau_s")
    _TIMING = ("rate_hz", "latency_s", "pos_gm_tau_s")

    def __post_init__(self) -> None:
        super().__post_init__()
        if (self.outage_start_s is None) != (self.outage_end_s is None):
            raise ValueError("GpsConfig: give both outage_start_s and outage_end_s, or neither")
        if self.outage_start_s is not None and not self.outage_end_s >= self.outage_start_s:
            raise ValueError(f"GpsConfig: outage_end_s ({self.outage_end_s}) must not precede "
                             f"outage_start_s ({self.outage_start_s})")

    @property
    def pos_std_h_m(self) -> float:
        """Total horizontal position error per axis (Gauss-Markov and white), 1 sigma, m."""
        return math.hypot(self.pos_gm_std_h_m, self.pos_white_std_h_m)

    @property
    def pos_std_v_m(self) -> float:
        """Total vertical position error, 1 sigma, m."""
        return math.hypot(self.pos_gm_std_v_m, self.pos_white_std_v_m)

    def in_outage(self, time_s: float) -> bool:
        """Whether a fix valid at ``time_s`` falls in the configured outage."""
        return self.outage_start_s is not None and self.outage_start_s <= time_s < self.outage_end_s


@dataclass(frozen=True)
class BaroConfig(_Config):
    """A barometric altimeter of the MS5611 class.

    Attributes:
        rate_hz: output rate, Hz.
        noise_rms_mbar: pressure noise, 1 sigma, mbar (TE MS5611-01BA03 data sheet:
            resolution RMS 0.012 mbar at OSR 4096), about 0.10 m of height.
        drift_rw_m_rts: altitude drift as a random walk, m/sqrt(s) (assumed: 0.2 m in
            100 s, from temperature and weather; propeller wash is not modelled).
    """

    rate_hz: float = 50.0
    noise_rms_mbar: float = 0.012
    drift_rw_m_rts: float = 0.02

    @property
    def noise_std_m(self) -> float:
        """Altitude white-noise standard deviation, m (dh = dp / (rho0 g0))."""
        return self.noise_rms_mbar * MBAR_TO_PA / (ISA_RHO0_KG_M3 * STANDARD_GRAVITY_M_S2)


@dataclass(frozen=True)
class SensorConfig:
    """All sensors' configuration (the scenario's ``sensors`` section maps onto this)."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    baro: BaroConfig = field(default_factory=BaroConfig)

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Every sensor noise- and bias-free, at the default rates and GPS latency."""
        return cls(ImuConfig.ideal(), MagConfig.ideal(), GpsConfig.ideal(), BaroConfig.ideal())

    def with_gps_outage(self, start_s: float, end_s: float) -> SensorConfig:
        """A copy with a GPS outage from ``start_s`` to ``end_s``."""
        return replace(self, gps=replace(self.gps, outage_start_s=start_s, outage_end_s=end_s))


# -- samples -------------------------------------------------------------------------


@dataclass(frozen=True)
class ImuSample:
    """One IMU output at ``time_s`` (s), body axes: the specific force (+g up at rest), m/s^2,
    (3,), and the angular rate, rad/s, (3,)."""

    time_s: float
    accel_body_m_s2: NDArray
    gyro_body_rad_s: NDArray


@dataclass(frozen=True)
class MagSample:
    """One magnetometer output: the field in body axes, T, (3,)."""

    time_s: float
    mag_body_tesla: NDArray


@dataclass(frozen=True)
class GpsFix:
    """One GPS fix of the antenna, as a receiver reports it: CGCS2000 longitude and latitude
    (degrees), ellipsoidal height (m), velocity in ENU (m/s, (3,))."""

    time_s: float  # time of validity (the receiver's timestamp), s
    arrival_s: float  # time it is delivered to the autopilot, s (time_s + latency)
    lon_deg: float
    lat_deg: float
    h_m: float
    vel_enu_m_s: NDArray


@dataclass(frozen=True)
class BaroSample:
    """One barometric altitude: height above the home point, m."""

    time_s: float
    alt_m: float


@dataclass(frozen=True)
class SensorReadings:
    """What arrived during one physics step; ``None`` where a sensor had nothing new."""

    time_s: float
    imu: ImuSample | None = None
    mag: MagSample | None = None
    gps: GpsFix | None = None
    baro: BaroSample | None = None


# -- the one implementation: named records and the compiled functions over them -----
#
# Each sensor's state is one record: a 1-element array of one of the dtypes below, its
# elements np.record, so that ``rec[0].field`` works in plain Python too (not a
# recarray: its Python-level attribute lookup makes a call from Python into compiled
# code 4x dearer, 2 us instead of 0.5). The classes below and the compiled flight loop
# call the same functions on it; each also runs uncompiled (``.py_func``,
# NUMBA_DISABLE_JIT=1) to the same bits. The noise is drawn from the sensor's Generator
# in Python, in blocks (a Generator passed to compiled code costs ~8 us per call): the
# same stream, in the same order, as one draw per sample. Compiled callers check
# has_noise() (the GPS receiver's: gps_has_noise()) before a sample is due and let the
# Python side call draw_noise().

SAMPLE_SLACK_S = 1e-9  # float slack so that 0.004 s steps land on 0.004 s sample times

# Sampling at a fixed rate on the physics clock, starting at the first call.
SCHEDULE_DTYPE = np.dtype([
    ("period_s", "f8"),  # 1 / rate, s
    ("t0_s", "f8"),  # time of the first sample, s (NaN before it)
    ("count", "i8"),  # samples taken; the next is due at t0 + count * period
    ("last_s", "f8"),  # time of the last sample, s (NaN before it)
], align=True)

# Normal draws per sample, in this order. IMU: accelerometer noise (3), gyro noise (3),
# gyro bias walk (3), accelerometer bias walk (3); magnetometer: noise (3); barometer:
# drift walk, noise.
IMU_DRAWS, MAG_DRAWS, BARO_DRAWS = 12, 3, 2
# Samples drawn ahead per block (about 4 s at the default rates).
IMU_BLOCK, MAG_BLOCK, BARO_BLOCK = 1024, 256, 256
# Injected IMU bias steps (sim.plant.faults) an IMU holds at most.
MAX_IMU_BIAS_STEPS = 16

BIAS_STEP_DTYPE = np.dtype([
    ("start_s", "f8"),
    ("accel_m_s2", "f8", (3,)),  # body axes
    ("gyro_rad_s", "f8", (3,)),
], align=True)

IMU_DTYPE = np.dtype([
    ("schedule", SCHEDULE_DTYPE),
    # parameters
    ("gyro_noise_std_rad_s", "f8"),  # per sample
    ("accel_noise_std_m_s2", "f8"),
    ("gyro_bias_rw_rad_s_rts", "f8"),  # rad/s/sqrt(s)
    ("accel_bias_rw_m_s2_rts", "f8"),  # m/s^2/sqrt(s)
    ("bias_steps", BIAS_STEP_DTYPE, (MAX_IMU_BIAS_STEPS,)),  # sorted by start
    ("n_bias_steps", "i8"),
    # state
    ("gyro_bias_rad_s", "f8", (3,)),  # the true biases now
    ("accel_bias_m_s2", "f8", (3,)),
    ("next_bias_step", "i8"),  # the first bias step not yet applied
    ("noise_next", "i8"),  # row of the noise block the next sample uses
    ("noise", "f8", (IMU_BLOCK, IMU_DRAWS)),
], align=True)

MAG_DTYPE = np.dtype([
    ("schedule", SCHEDULE_DTYPE),
    ("noise_std_tesla", "f8"),
    ("noise_next", "i8"),
    ("noise", "f8", (MAG_BLOCK, MAG_DRAWS)),
], align=True)

BARO_DTYPE = np.dtype([
    ("schedule", SCHEDULE_DTYPE),
    ("drift_rw_m_rts", "f8"),
    ("noise_std_m", "f8"),
    ("drift_m", "f8"),  # state: the drift now
    ("noise_next", "i8"),
    ("noise", "f8", (BARO_BLOCK, BARO_DRAWS)),
], align=True)

# An injected GPS jump (sim.plant.faults.GpsJump), as the receiver's record holds it.
JUMP_DTYPE = np.dtype([
    ("start_s", "f8"),  # the fixes valid in [start_s, end_s) are offset
    ("end_s", "f8"),
    ("offset_enu_m", "f8", (3,)),
], align=True)
MAX_GPS_JUMPS = 16  # jumps a receiver holds at most

# A GPS fix taken and waiting for its delivery.
FIX_DTYPE = np.dtype([
    ("arrival_s", "f8"),  # delivery time, s
    ("valid_s", "f8"),  # time of validity, s
    ("antenna_enu_m", "f8", (3,)),  # the fix, ENU, m
    ("vel_enu_m_s", "f8", (3,)),
    ("truth_enu_m", "f8", (3,)),  # the antenna's true position at the time of validity (for the recording), m
], align=True)
GPS_QUEUE_CAPACITY = 64  # fixes in flight at once (one at the default rate and latency)
# Normal draws per fix, in this order: the Gauss-Markov step (3, not at the first fix), the
# white position noise (3), the velocity noise (3); a stream of GPS_NOISE_BLOCK_FIXES
# fixes' worth, topped up before it runs short (Gps.draw_noise).
GPS_DRAWS = 9
GPS_NOISE_LEN = GPS_DRAWS * GPS_NOISE_BLOCK_FIXES
# gps_take's answers when it queues no fix.
GPS_NOT_DUE, GPS_IN_OUTAGE = -2, -1
_QUEUE_FULL = f"Gps: more than {GPS_QUEUE_CAPACITY} fixes in flight"

# The receiver: its error model's parameters and state, its schedule and its queue of
# fixes (a ring: row = count % capacity).
GPS_DTYPE = np.dtype([
    ("schedule", SCHEDULE_DTYPE),
    # parameters, per axis E, N, U
    ("gm_std_m", "f8", (3,)),  # the Gauss-Markov position error's stationary standard deviation
    ("gm_tau_s", "f8"),  # and its correlation time
    ("white_std_m", "f8", (3,)),  # white position noise per fix
    ("vel_std_m_s", "f8", (3,)),  # white velocity noise per fix
    ("latency_s", "f8"),
    ("outage_start_s", "f8"),  # no fix valid in [start, end) (NaN: no outage)
    ("outage_end_s", "f8"),
    ("jumps", JUMP_DTYPE, (MAX_GPS_JUMPS,)),
    ("n_jumps", "i8"),
    # state
    ("gm_m", "f8", (3,)),  # the Gauss-Markov error now, m
    ("last_error_enu_m", "f8", (3,)),  # the position error of the last fix taken (in the outage too), m
    ("noise_next", "i8"),  # the next draw of the stream
    ("noise", "f8", (GPS_NOISE_LEN,)),
    ("fixes", FIX_DTYPE, (GPS_QUEUE_CAPACITY,)),
    ("tail", "i8"),  # fixes queued
    ("head", "i8"),  # fixes delivered (gps_next)
    ("handed_on", "i8"),  # fixes handed on after their delivery (<= head): to Python callers (Gps.deliver) or
    # to the flight's recording (gps_deliver)
], align=True)


@njit_cached()
def schedule_is_due(sensor, time_s):
    """Whether a sample is due at ``time_s`` (changes nothing).

    Args:
        sensor: any sensor's record array (a ``schedule`` field).
        time_s: the physics time, s.
    """
    s = sensor[0].schedule
    return math.isnan(s.t0_s) or time_s + SAMPLE_SLACK_S >= s.t0_s + s.count * s.period_s


@njit_cached()
def schedule_next_due_s(sensor):
    """The time from which the next sample is due (:func:`schedule_is_due` within its
    slack), s; -inf before the first sample."""
    s = sensor[0].schedule
    if math.isnan(s.t0_s):
        return -math.inf
    return s.t0_s + s.count * s.period_s - SAMPLE_SLACK_S


@njit_cached()
def schedule_take(sensor, time_s):
    """Take a sample at ``time_s`` if one is due: dt since the previous sample, s (0 for
    the first), or -1 if none is due."""
    s = sensor[0].schedule
    if math.isnan(s.t0_s):
        s.t0_s = time_s
    t0, period = s.t0_s, s.period_s
    # From the count, not a running sum: no drift over long runs.
    if time_s + SAMPLE_SLACK_S < t0 + s.count * period:
        return -1.0
    dt = 0.0 if math.isnan(s.last_s) else time_s - s.last_s
    s.last_s = time_s
    # Catch up on the grid when the physics step does not divide the period.
    s.count = max(s.count + 1, int(math.floor((time_s + SAMPLE_SLACK_S - t0) / period)) + 1)
    return dt


@njit_cached()
def has_noise(sensor):
    """Whether a sensor's noise block holds another sample's draws."""
    r = sensor[0]
    return r.noise_next < r.noise.shape[0]


@njit_cached()
def _noise_row(r):
    row = r.noise_next
    if row >= r.noise.shape[0]:
        raise RuntimeError("the sensor's noise block is used up (draw_noise)")
    r.noise_next = row + 1
    return r.noise[row]


@njit_cached()
def imu_sample(imu, time_s, specific_force, omega, accel_out, gyro_out):
    """One IMU sample if due: ``y = x + b + n``, the biases walked and stepped first.

    Args:
        imu: the IMU's record array (``IMU_DTYPE``).
        time_s: the physics time, s.
        specific_force, omega: the true specific force (m/s^2) and angular rate (rad/s),
            body axes, (3,).
        accel_out, gyro_out: the sample, written if one is due, (3,).

    Returns:
        Whether a sample was taken.
    """
    dt = schedule_take(imu, time_s)
    if dt < 0.0:
        return False
    r = imu[0]
    w = _noise_row(r)
    gb, ab = r.gyro_bias_rad_s, r.accel_bias_m_s2
    if dt > 0.0:
        sq = math.sqrt(dt)
        kg = r.gyro_bias_rw_rad_s_rts * sq
        ka = r.accel_bias_rw_m_s2_rts * sq
        for j in range(3):
            gb[j] += kg * w[6 + j]
            ab[j] += ka * w[9 + j]
    # The bias steps due now, summed, then added to the biases.
    i = r.next_bias_step
    if i < r.n_bias_steps and r.bias_steps[i].start_s <= time_s:
        da = np.zeros(3)
        dg = np.zeros(3)
        while i < r.n_bias_steps and r.bias_steps[i].start_s <= time_s:
            step = r.bias_steps[i]
            for j in range(3):
                da[j] += step.accel_m_s2[j]
                dg[j] += step.gyro_rad_s[j]
            i += 1
        r.next_bias_step = i
        for j in range(3):
            ab[j] += da[j]
            gb[j] += dg[j]
    sa, sg = r.accel_noise_std_m_s2, r.gyro_noise_std_rad_s
    for j in range(3):
        accel_out[j] = (specific_force[j] + ab[j]) + sa * w[j]
        gyro_out[j] = (omega[j] + gb[j]) + sg * w[3 + j]
    return True


@njit_cached()
def mag_sample(mag, time_s, mag_true, out):
    """One magnetometer sample if due, ``y = x + n``: True and the sample (T, body axes,
    (3,)) written to ``out``, else False."""
    if schedule_take(mag, time_s) < 0.0:
        return False
    r = mag[0]
    w = _noise_row(r)
    std = r.noise_std_tesla
    for i in range(3):
        out[i] = mag_true[i] + std * w[i]
    return True


@njit_cached()
def baro_sample(baro, time_s, height_m):
    """One barometer sample if due: the height above home plus drift (walked first) and
    white noise, m; NaN if none is due."""
    dt = schedule_take(baro, time_s)
    if dt < 0.0:
        return math.nan
    r = baro[0]
    w = _noise_row(r)
    r.drift_m += r.drift_rw_m_rts * math.sqrt(dt) * w[0]
    return height_m + r.drift_m + r.noise_std_m * w[1]


@njit_cached()
def gps_pending_due(gps, time_s):
    """Whether a queued fix is to be delivered at ``time_s`` (changes nothing)."""
    r = gps[0]
    return r.head < r.tail and r.fixes[r.head % GPS_QUEUE_CAPACITY].arrival_s <= time_s + SAMPLE_SLACK_S


@njit_cached()
def gps_next(gps, time_s):
    """Deliver the next queued fix if it arrives by ``time_s``: its row in ``fixes``, or -1.
    At most one per call (per physics step), in order of arrival."""
    if not gps_pending_due(gps, time_s):
        return -1
    r = gps[0]
    row = r.head % GPS_QUEUE_CAPACITY
    r.head += 1
    return row


@njit_cached()
def gps_has_noise(gps):
    """Whether the receiver's stream holds another fix's draws."""
    r = gps[0]
    return r.noise_next + GPS_DRAWS <= r.noise.shape[0]


@njit_cached()
def gps_take(gps, time_s, px, py, pz, vx, vy, vz):
    """Take a fix if one is due and queue it for its delivery ``latency_s`` later.

    The error processes run through an outage: the receiver keeps tracking what it can,
    and its error on reacquisition is not reset. The slow part is a first-order
    Gauss-Markov process, exactly discretised, ``x_(k+1) = phi x_k + sigma sqrt(1 - phi^2)
    w_k``, ``phi = exp(-dt / tau)``; then the white position noise, the jumps active at the
    fix's time (multipath: the fix and its error step) and the velocity noise. The fix is
    in the local ENU frame the errors are drawn in (:class:`Gps` gives Python callers its
    longitude, latitude and height).

    Args:
        gps: the receiver's record array (``GPS_DTYPE``), its stream holding a fix's draws
            (:func:`gps_has_noise`).
        time_s: the physics time, s.
        px, py, pz, vx, vy, vz: the antenna's true position (m) and velocity (m/s), ENU.

    Returns:
        The row of the fix queued; ``GPS_NOT_DUE``, or ``GPS_IN_OUTAGE`` (a fix was due,
        its time of validity in the outage: none queued).
    """
    dt = schedule_take(gps, time_s)
    if dt < 0.0:
        return GPS_NOT_DUE
    r = gps[0]
    i = r.noise_next
    if i + GPS_DRAWS > r.noise.shape[0]:
        raise RuntimeError("the GPS receiver's noise stream is used up (Gps.draw_noise)")
    w, gm, gs, ws, vs, err = r.noise, r.gm_m, r.gm_std_m, r.white_std_m, r.vel_std_m_s, r.last_error_enu_m
    if dt > 0.0:
        phi = math.exp(-dt / r.gm_tau_s)
        sq = math.sqrt(1.0 - phi * phi)
        for j in range(3):
            gm[j] = phi * gm[j] + gs[j] * sq * w[i + j]
        i += 3
    for j in range(3):
        err[j] = gm[j] + ws[j] * w[i + j]
    vel_w = i + 3
    r.noise_next = i + 6
    ox, oy, oz, jumped = 0.0, 0.0, 0.0, False
    for k in range(r.n_jumps):
        jump = r.jumps[k]
        if jump.start_s <= time_s < jump.end_s:
            off = jump.offset_enu_m
            ox, oy, oz, jumped = ox + off[0], oy + off[1], oz + off[2], True
    if jumped:
        err[0], err[1], err[2] = err[0] + ox, err[1] + oy, err[2] + oz
    if r.outage_start_s <= time_s < r.outage_end_s:
        return GPS_IN_OUTAGE
    if r.tail - r.handed_on == GPS_QUEUE_CAPACITY:
        raise RuntimeError(_QUEUE_FULL)
    row = r.tail % GPS_QUEUE_CAPACITY
    f = r.fixes[row]
    f.arrival_s, f.valid_s = time_s + r.latency_s, time_s
    p, v = (px, py, pz), (vx, vy, vz)
    for j in range(3):
        f.antenna_enu_m[j] = p[j] + err[j]
        f.vel_enu_m_s[j] = v[j] + vs[j] * w[vel_w + j]
        f.truth_enu_m[j] = p[j]
    r.tail += 1
    return row


@njit_cached()
def gps_hand_on(gps, time_s):
    """The row of the next fix for a Python caller (:meth:`Gps.deliver`), or -1: first one
    that :func:`gps_next` delivered (from compiled code) since, else the next arriving now."""
    r = gps[0]
    if r.handed_on == r.head and gps_next(gps, time_s) < 0:
        return -1
    r.handed_on += 1
    return (r.handed_on - 1) % GPS_QUEUE_CAPACITY


@njit_cached()
def gps_deliver(gps, time_s):
    """:func:`gps_next` for a compiled caller that hands the fix on itself (the flight loop
    fuses and records it): its row, or -1."""
    row = gps_next(gps, time_s)
    if row >= 0:
        gps[0].handed_on = gps[0].head
    return row


# -- the classes: the readable API over the records ----------------------------------


class _Scheduled:
    """A sensor's record (:attr:`rec`, a 1-element array of ``dtype`` as np.record), sampled
    at ``config.rate_hz`` on the physics clock from the first call."""

    def __init__(self, dtype: np.dtype, config: _Config, rng: np.random.Generator) -> None:
        self.config = config
        self.rec = np.zeros(1, np.dtype((np.record, dtype)))
        self.rng = rng
        s = self.rec[0].schedule
        s.period_s = 1.0 / config.rate_hz
        s.t0_s = s.last_s = math.nan

    def is_due(self, time_s: float) -> bool:
        """Whether a sample is due at ``time_s`` (changes nothing)."""
        return bool(schedule_is_due(self.rec, time_s))

    def next_due_s(self) -> float:
        """The time from which the next sample is due (``is_due`` within its slack), s;
        -inf before the first sample."""
        return float(schedule_next_due_s(self.rec))


class _Noisy(_Scheduled):
    """A sensor whose record holds a block of normal draws (``noise``, ``noise_next``) and
    the parameters ``params`` (record fields, set in their order)."""

    def __init__(self, dtype: np.dtype, config: _Config, rng: np.random.Generator, **params: float | NDArray) -> None:
        super().__init__(dtype, config, rng)
        r = self.rec[0]
        for name, value in params.items():
            setattr(r, name, value)
        # Views of the two fields (called at every sample in a Python loop: a record's
        # attributes cost ~1 us each).
        self._noise, self._noise_next = self.rec["noise"][0], self.rec["noise_next"]
        self._noise_next[0] = self._noise.shape[0]  # empty: drawn before the first sample

    def draw_noise(self) -> None:
        """Draw the next block of noise from the generator, if the block is used up."""
        if self._noise_next[0] == self._noise.shape[0]:
            self._noise[:] = self.rng.standard_normal(self._noise.shape)
            self._noise_next[0] = 0


class Imu(_Noisy):
    """Accelerometer and gyro with white noise, turn-on bias and bias random walk; the true
    biases now are the record's ``gyro_bias_rad_s`` and ``accel_bias_m_s2``.

    Args:
        config: the error model and rate.
        rng: generator for the draws (the turn-on biases are drawn here, gyro first).
        bias_steps: injected bias steps (:mod:`sim.plant.faults`), at most ``MAX_IMU_BIAS_STEPS``.
    """

    def __init__(self, config: ImuConfig, rng: np.random.Generator, bias_steps: Sequence[ImuBiasStep] = ()) -> None:
        if len(bias_steps) > MAX_IMU_BIAS_STEPS:
            raise ValueError(f"at most {MAX_IMU_BIAS_STEPS} IMU bias steps, got {len(bias_steps)}")
        c, sqrt_rate = config, math.sqrt(config.rate_hz)
        # The datasheet's units to SI; the white noise per sample is density * sqrt(rate).
        super().__init__(
            IMU_DTYPE, c, rng,
            gyro_bias_rad_s=c.gyro_turn_on_bias_dps * DEG_TO_RAD * rng.standard_normal(3),
            accel_bias_m_s2=c.accel_turn_on_bias_mg * 1e-3 * STANDARD_GRAVITY_M_S2 * rng.standard_normal(3),
            gyro_noise_std_rad_s=c.gyro_noise_density_mdps_rthz * 1e-3 * DEG_TO_RAD * sqrt_rate,
            accel_noise_std_m_s2=c.accel_noise_density_ug_rthz * 1e-6 * STANDARD_GRAVITY_M_S2 * sqrt_rate,
            gyro_bias_rw_rad_s_rts=c.gyro_bias_random_walk_rad_s_rts,
            accel_bias_rw_m_s2_rts=c.accel_bias_random_walk_m_s2_rts, n_bias_steps=len(bias_steps))
        for i, step in enumerate(sorted(bias_steps, key=lambda s: s.start_s)):
            self.rec[0].bias_steps[i] = (step.start_s, step.accel_m_s2, step.gyro_rad_s)

    def sample(self, m: Measurands) -> ImuSample | None:
        """An IMU sample if one is due at ``m.time_s``, else None."""
        self.draw_noise()
        accel, gyro = np.empty(3), np.empty(3)
        if not imu_sample(self.rec, m.time_s, m.specific_force_body_m_s2, m.omega_body_rad_s, accel, gyro):
            return None
        return ImuSample(m.time_s, accel, gyro)


class Magnetometer(_Noisy):
    """Three-axis magnetometer with white noise."""

    def __init__(self, config: MagConfig, rng: np.random.Generator) -> None:
        super().__init__(MAG_DTYPE, config, rng, noise_std_tesla=config.noise_mgauss * 1e-3 * GAUSS_TO_TESLA)

    def sample(self, m: Measurands) -> MagSample | None:
        """A magnetometer sample if one is due, else None."""
        self.draw_noise()
        out = np.empty(3)
        return MagSample(m.time_s, out) if mag_sample(self.rec, m.time_s, m.mag_body_tesla, out) else None


class Barometer(_Noisy):
    """Barometric altimeter: height above home + random-walk drift (the record's
    ``drift_m``, zero at power-on: an autopilot references the barometer to its boot
    altitude) + white noise."""

    def __init__(self, config: BaroConfig, rng: np.random.Generator) -> None:
        super().__init__(BARO_DTYPE, config, rng, drift_rw_m_rts=config.drift_rw_m_rts, noise_std_m=config.noise_std_m)

    def sample(self, m: Measurands) -> BaroSample | None:
        """A barometer sample if one is due, else None."""
        self.draw_noise()
        alt = baro_sample(self.rec, m.time_s, m.height_enu_m)
        return None if math.isnan(alt) else BaroSample(m.time_s, alt)


class Gps(_Scheduled):
    """GNSS receiver: Gauss-Markov + white position error, velocity noise, latency, outage.

    The error model is :func:`gps_take`, on the record (``GPS_DTYPE``) that the compiled
    flight loop steps too. The fixes taken (:meth:`take`) wait in the record's queue for
    their delivery: by :meth:`deliver` here, or by :func:`gps_next` in compiled code (then
    :meth:`deliver` returns them afterwards; the flight loop's :func:`gps_deliver` hands
    them on itself, to its recording). Python callers get them as a receiver reports
    them, in longitude, latitude and height (:class:`GpsFix`, through ``enu``).

    Args:
        config: error model and timing.
        enu: the local frame of the world (origin at the home point), for the output in
            longitude, latitude and height.
        rng: generator for the draws.
        jumps: injected jumps (:class:`sim.plant.faults.GpsJump`, at most ``MAX_GPS_JUMPS``);
            empty: none.
    """

    def __init__(self, config: GpsConfig, enu: LocalENU, rng: np.random.Generator,
                 jumps: Sequence[GpsJump] = ()) -> None:
        if len(jumps) > MAX_GPS_JUMPS:
            raise ValueError(f"at most {MAX_GPS_JUMPS} GPS jumps, got {len(jumps)}")
        super().__init__(GPS_DTYPE, config, rng)
        c, r = config, self.rec[0]
        self.enu = enu
        r.gm_std_m = c.pos_gm_std_h_m, c.pos_gm_std_h_m, c.pos_gm_std_v_m
        r.white_std_m = c.pos_white_std_h_m, c.pos_white_std_h_m, c.pos_white_std_v_m
        r.vel_std_m_s = c.vel_std_h_m_s, c.vel_std_h_m_s, c.vel_std_v_m_s
        r.gm_tau_s, r.latency_s = c.pos_gm_tau_s, c.latency_s
        no_outage = c.outage_start_s is None
        r.outage_start_s = math.nan if no_outage else c.outage_start_s
        r.outage_end_s = math.nan if no_outage else c.outage_end_s
        for k, jump in enumerate(jumps):
            r.jumps[k] = (jump.start_s, jump.end_s, jump.offset_enu_m)
        r.n_jumps = len(jumps)
        # The Gauss-Markov error, stationary from the start, m.
        r.gm_m = r.gm_std_m * rng.standard_normal(3)
        # Views of the stream (a record's attributes cost ~1 us each): empty, drawn before the first fix.
        self._noise, self._noise_next = self.rec["noise"][0], self.rec["noise_next"]
        self._noise_next[0] = GPS_NOISE_LEN
        self._queue = self.rec["fixes"][0]

    def draw_noise(self) -> None:
        """Top the stream up if it holds less than a fix's draws: what is left moves to the
        front, the generator's next draws follow (the same stream as one draw after another)."""
        i = int(self._noise_next[0])
        left = GPS_NOISE_LEN - i
        if left < GPS_DRAWS:
            noise = self._noise
            noise[:left] = noise[i:]
            noise[left:] = self.rng.standard_normal(GPS_NOISE_LEN - left)
            self._noise_next[0] = 0

    @property
    def last_error_enu_m(self) -> NDArray:
        """The position error of the last fix taken (in the outage too), ENU, m, (3,)."""
        return self.rec[0].last_error_enu_m.copy()

    def _fix(self, row: int) -> GpsFix:
        f = self._queue[row]
        lon, lat, h = self.enu.to_geodetic(f["antenna_enu_m"]).tolist()
        return GpsFix(float(f["valid_s"]), float(f["arrival_s"]), lon, lat, h, f["vel_enu_m_s"].copy())

    def take(self, m: Measurands) -> GpsFix | None:
        """Take a fix if one is due and queue it for its delivery ``latency_s`` later: the fix,
        or None (none due, or its time of validity in the outage)."""
        row = self._take(m)
        return self._fix(row) if row >= 0 else None

    def _take(self, m: Measurands) -> int:
        """:func:`gps_take` on the measurands: the row queued, or < 0."""
        self.draw_noise()
        p, v = m.gps_pos_enu_m, m.gps_vel_enu_m_s
        return gps_take(self.rec, float(m.time_s), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]),
                        float(v[2]))

    def deliver(self, time_s: float) -> GpsFix | None:
        """The next fix delivered by ``time_s``, if any: first one that :func:`gps_next`
        delivered from compiled code since the last call (not those :func:`gps_deliver`
        handed on), else the next arriving now."""
        row = gps_hand_on(self.rec, time_s)
        return self._fix(row) if row >= 0 else None

    def sample(self, m: Measurands) -> GpsFix | None:
        """The fix delivered at ``m.time_s`` (taken ``latency_s`` earlier), else None."""
        self._take(m)
        return self.deliver(m.time_s)


class SensorSuite:
    """All four sensors of the vehicle, stepped together on the physics clock.

    Args:
        config: the sensors' configuration.
        enu: the world's local frame (origin at the home point on the ground).
        rng: the one seeded generator all noise comes from.
        timestep_s: physics timestep, s; every sensor rate must be at most 1 / timestep_s.
        faults: injected GPS jumps and IMU bias steps (:mod:`sim.plant.faults`), or None.
    """

    def __init__(self, config: SensorConfig, enu: LocalENU, rng: np.random.Generator, timestep_s: float,
                 faults: FaultConfig | None = None) -> None:
        for name in ("imu", "mag", "gps", "baro"):
            if (rate := getattr(config, name).rate_hz) * timestep_s > 1.0 + 1e-9:
                raise ValueError(f"sensor rate {name}.rate_hz = {rate} exceeds the physics rate "
                                 f"{1.0 / timestep_s:g} Hz")
        self.config = config
        faults = faults or FaultConfig()
        rng_imu, rng_mag, rng_gps, rng_baro = rng.spawn(4)
        self.imu = Imu(config.imu, rng_imu, faults.imu_bias_steps)
        self.mag = Magnetometer(config.mag, rng_mag)
        self.gps = Gps(config.gps, enu, rng_gps, faults.gps_jumps)
        self.baro = Barometer(config.baro, rng_baro)

    @property
    def records(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The sensors' records, for compiled code: IMU, magnetometer, barometer, GPS."""
        return self.imu.rec, self.mag.rec, self.baro.rec, self.gps.rec

    def draw_noise(self) -> None:
        """Draw the next block of noise of each sensor whose block is used up."""
        for sensor in (self.imu, self.mag, self.baro, self.gps):
            sensor.draw_noise()

    def update(self, m: Measurands) -> SensorReadings:
        """Sample every sensor that is due at ``m.time_s``."""
        return SensorReadings(m.time_s, self.imu.sample(m), self.mag.sample(m), self.gps.sample(m), self.baro.sample(m))
