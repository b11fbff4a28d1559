"""Simulated sensors: IMU, magnetometer, GPS receiver and barometer, with realistic errors.

Each sensor turns the true values of one physics step (:class:`sim.state.Measurands`)
into a sample at its own rate, or ``None`` between samples. :class:`SensorSuite` runs all
four from one seeded ``numpy.random.Generator`` (each sensor gets a child generator
spawned from it, so switching one sensor off or to ideal does not change another's noise).
No MuJoCo here: the models are plain numpy and can be tested on their own.

Error models (per axis, independent):

* IMU (accelerometer, gyro): ``y = x + b + n``; white noise ``n`` with per-sample standard
  deviation ``density * sqrt(rate)`` (the density is one-sided, units/sqrt(Hz)); bias
  ``b`` = turn-on bias drawn once ~ N(0, sigma_on^2), then a random walk
  ``b += sigma_rw * sqrt(dt) * N(0, 1)`` per sample.
* Magnetometer: ``y = x + n`` (hard and soft iron assumed calibrated).
* GPS: position error = first-order Gauss-Markov process (exact discretisation,
  stationary from the start) + white noise; velocity white noise; fixes are timestamped
  at their time of validity and delivered ``latency_s`` later; none during an outage.
  Output: longitude, latitude, ellipsoidal height through :class:`planner.geodesy.LocalENU`
  (CGCS2000), velocity in ENU.
* Barometer: altitude of the body origin above the home point + drift (random walk) +
  white noise.

Defaults come from named datasheets, written in the datasheet's units and converted
explicitly; numbers no datasheet gives (bias random walks, the GPS error's correlation
time) are marked as assumptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from planner.geodesy import LocalENU
from sim.faults import FaultConfig, bias_steps_due, gps_offset_enu_m
from sim.state import Measurands

# Unit conversions, exact by definition.
DEG_TO_RAD = math.pi / 180.0
STANDARD_GRAVITY_M_S2 = 9.80665  # 1 g (CGPM 1901), for the datasheets' mg and ug
GAUSS_TO_TESLA = 1e-4
MBAR_TO_PA = 100.0
# ISA sea-level density (ICAO Doc 7488): dp/dh = -rho g converts the barometer's pressure
# noise to height (Kaifeng is at ~75 m, where rho differs by < 1 %).
ISA_RHO0_KG_M3 = 1.225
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


def _check_nonnegative(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number >= 0, got {value!r}")


def _check_positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number > 0, got {value!r}")


# -- configuration -------------------------------------------------------------------


@dataclass(frozen=True)
class ImuConfig:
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
        _check_positive(self, "rate_hz")
        if self.rate_hz < MIN_IMU_RATE_HZ:
            raise ValueError(
                f"ImuConfig.rate_hz must be at least {MIN_IMU_RATE_HZ:g} Hz (the rate loop runs at "
                f"the IMU rate), got {self.rate_hz!r}"
            )
        _check_nonnegative(
            self,
            "gyro_noise_density_mdps_rthz", "gyro_turn_on_bias_dps", "gyro_bias_random_walk_rad_s_rts",
            "accel_noise_density_ug_rthz", "accel_turn_on_bias_mg", "accel_bias_random_walk_m_s2_rts",
        )

    @property
    def gyro_noise_density_rad_s_rthz(self) -> float:
        """Gyro white-noise density, (rad/s)/sqrt(Hz)."""
        return self.gyro_noise_density_mdps_rthz * 1e-3 * DEG_TO_RAD

    @property
    def gyro_turn_on_bias_rad_s(self) -> float:
        """Gyro turn-on bias, 1 sigma, rad/s."""
        return self.gyro_turn_on_bias_dps * DEG_TO_RAD

    @property
    def accel_noise_density_m_s2_rthz(self) -> float:
        """Accelerometer white-noise density, (m/s^2)/sqrt(Hz)."""
        return self.accel_noise_density_ug_rthz * 1e-6 * STANDARD_GRAVITY_M_S2

    @property
    def accel_turn_on_bias_m_s2(self) -> float:
        """Accelerometer turn-on bias, 1 sigma, m/s^2."""
        return self.accel_turn_on_bias_mg * 1e-3 * STANDARD_GRAVITY_M_S2

    @property
    def gyro_noise_std_rad_s(self) -> float:
        """Per-sample gyro white-noise standard deviation, density * sqrt(rate), rad/s."""
        return self.gyro_noise_density_rad_s_rthz * math.sqrt(self.rate_hz)

    @property
    def accel_noise_std_m_s2(self) -> float:
        """Per-sample accelerometer white-noise standard deviation, m/s^2."""
        return self.accel_noise_density_m_s2_rthz * math.sqrt(self.rate_hz)

    @classmethod
    def ideal(cls, rate_hz: float = 250.0) -> ImuConfig:
        """No noise and no bias, at the given rate."""
        return cls(rate_hz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MagConfig:
    """Three-axis magnetometer of the HMC5883L class (on the GPS mast of such airframes).

    Attributes:
        rate_hz: output rate, Hz (datasheet: up to 75 Hz in continuous mode).
        noise_mgauss: white noise, 1 sigma, milligauss (Honeywell HMC5883L data sheet:
            noise floor 2 mG, standard deviation of 100 reads).
    """

    rate_hz: float = 50.0
    noise_mgauss: float = 2.0

    def __post_init__(self) -> None:
        _check_positive(self, "rate_hz")
        _check_nonnegative(self, "noise_mgauss")

    @property
    def noise_std_tesla(self) -> float:
        """White-noise standard deviation, T."""
        return self.noise_mgauss * 1e-3 * GAUSS_TO_TESLA

    @classmethod
    def ideal(cls, rate_hz: float = 50.0) -> MagConfig:
        """No noise."""
        return cls(rate_hz, 0.0)


@dataclass(frozen=True)
class GpsConfig:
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

    def __post_init__(self) -> None:
        _check_positive(self, "rate_hz", "pos_gm_tau_s")
        _check_nonnegative(
            self, "latency_s", "pos_gm_std_h_m", "pos_gm_std_v_m", "pos_white_std_h_m",
            "pos_white_std_v_m", "vel_std_h_m_s", "vel_std_v_m_s",
        )
        if (self.outage_start_s is None) != (self.outage_end_s is None):
            raise ValueError("GpsConfig: give both outage_start_s and outage_end_s, or neither")
        if self.outage_start_s is not None and not self.outage_end_s >= self.outage_start_s:
            raise ValueError(
                f"GpsConfig: outage_end_s ({self.outage_end_s}) must not precede "
                f"outage_start_s ({self.outage_start_s})"
            )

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

    @classmethod
    def ideal(cls, rate_hz: float = 5.0, latency_s: float = 0.11) -> GpsConfig:
        """No position or velocity error; rate and latency kept (they are not noise)."""
        return cls(rate_hz, latency_s, 0.0, 0.0, 60.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class BaroConfig:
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

    def __post_init__(self) -> None:
        _check_positive(self, "rate_hz")
        _check_nonnegative(self, "noise_rms_mbar", "drift_rw_m_rts")

    @property
    def noise_std_m(self) -> float:
        """Altitude white-noise standard deviation, m (dh = dp / (rho0 g0))."""
        return self.noise_rms_mbar * MBAR_TO_PA / (ISA_RHO0_KG_M3 * STANDARD_GRAVITY_M_S2)

    @classmethod
    def ideal(cls, rate_hz: float = 50.0) -> BaroConfig:
        """No noise and no drift."""
        return cls(rate_hz, 0.0, 0.0)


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
    """One IMU output: specific force (+g up at rest) and angular rate, body axes.

    Attributes:
        time_s: sample time, s.
        accel_body_m_s2: measured specific force, m/s^2, (3,).
        gyro_body_rad_s: measured angular rate, rad/s, (3,).
    """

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
    """One GPS fix of the antenna, as a receiver reports it.

    Attributes:
        time_s: time of validity (the receiver's timestamp), s.
        arrival_s: time it is delivered to the autopilot, s (time_s + latency).
        lon_deg, lat_deg: CGCS2000 longitude and latitude, degrees.
        h_m: ellipsoidal height, m.
        vel_enu_m_s: velocity in ENU, m/s, (3,).
    """

    time_s: float
    arrival_s: float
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


# -- noise processes -----------------------------------------------------------------


class GaussMarkov:
    """First-order Gauss-Markov process, exactly discretised, stationary from the start.

    ``x_{k+1} = phi x_k + sigma sqrt(1 - phi^2) w_k``, ``phi = exp(-dt / tau)``.

    Args:
        std: stationary standard deviation per component, shape (n,).
        tau_s: correlation time, s.
        rng: generator for the draws.
    """

    def __init__(self, std: NDArray, tau_s: float, rng: np.random.Generator) -> None:
        self.std = np.asarray(std, dtype=float)
        self.tau_s = float(tau_s)
        self._rng = rng
        self.value = self.std * rng.standard_normal(self.std.shape)

    def step(self, dt_s: float) -> NDArray:
        """Advance by ``dt_s`` seconds and return the new value."""
        phi = math.exp(-dt_s / self.tau_s)
        self.value = phi * self.value + self.std * math.sqrt(1.0 - phi * phi) * self._rng.standard_normal(
            self.std.shape
        )
        return self.value


class _Scheduled:
    """Sampling at a fixed rate on the physics clock, starting at the first call."""

    _EPS_S = 1e-9  # float slack so that 0.004 s steps land on 0.004 s sample times

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self._t0_s: float | None = None
        self._count = 0  # samples taken; the next is due at t0 + count * period
        self._last_s: float | None = None

    def is_due(self, time_s: float) -> bool:
        """Whether :meth:`_due` would take a sample at ``time_s`` (changes nothing)."""
        return self._t0_s is None or time_s + self._EPS_S >= self._t0_s + self._count * self.period_s

    def next_due_s(self) -> float:
        """The time from which the next sample is due (``is_due`` within its slack), s;
        -inf before the first sample."""
        if self._t0_s is None:
            return -math.inf
        return self._t0_s + self._count * self.period_s - self._EPS_S

    def _due(self, time_s: float) -> float | None:
        """Return dt since the previous sample (0 for the first) if a sample is due."""
        if self._t0_s is None:
            self._t0_s = time_s
        # From the count, not a running sum: no drift over long runs.
        if time_s + self._EPS_S < self._t0_s + self._count * self.period_s:
            return None
        dt = 0.0 if self._last_s is None else time_s - self._last_s
        self._last_s = time_s
        # Catch up on the grid when the physics step does not divide the period.
        self._count = max(self._count + 1, math.floor((time_s + self._EPS_S - self._t0_s) / self.period_s) + 1)
        return dt


class Imu(_Scheduled):
    """Accelerometer and gyro with white noise, turn-on bias and bias random walk."""

    def __init__(self, config: ImuConfig, rng: np.random.Generator) -> None:
        super().__init__(config.rate_hz)
        self.config = config
        self._rng = rng
        self.gyro_bias_rad_s = config.gyro_turn_on_bias_rad_s * rng.standard_normal(3)
        self.accel_bias_m_s2 = config.accel_turn_on_bias_m_s2 * rng.standard_normal(3)
        self._gyro_std = config.gyro_noise_std_rad_s
        self._accel_std = config.accel_noise_std_m_s2
        # Injected bias steps (sim.faults), sorted by start; empty: none.
        self.bias_steps: list = []

    def sample(self, m: Measurands) -> ImuSample | None:
        """An IMU sample if one is due at ``m.time_s``, else None."""
        dt = self._due(m.time_s)
        if dt is None:
            return None
        c, rng = self.config, self._rng
        # The same draws and operations as on arrays, on Python floats: at 250 Hz numpy's
        # per-call cost on 3-vectors would be most of this method's time.
        a0, a1, a2, g0, g1, g2, wg0, wg1, wg2, wa0, wa1, wa2 = rng.standard_normal(12).tolist()
        if dt > 0.0:
            sq = math.sqrt(dt)
            kg = c.gyro_bias_random_walk_rad_s_rts * sq
            ka = c.accel_bias_random_walk_m_s2_rts * sq
            x, y, z = self.gyro_bias_rad_s.tolist()
            self.gyro_bias_rad_s = np.array([x + kg * wg0, y + kg * wg1, z + kg * wg2])
            x, y, z = self.accel_bias_m_s2.tolist()
            self.accel_bias_m_s2 = np.array([x + ka * wa0, y + ka * wa1, z + ka * wa2])
        if self.bias_steps:
            step = bias_steps_due(self.bias_steps, m.time_s)
            if step is not None:
                self.accel_bias_m_s2 = self.accel_bias_m_s2 + step[0]
                self.gyro_bias_rad_s = self.gyro_bias_rad_s + step[1]
        sa, sg = self._accel_std, self._gyro_std
        f = (m.specific_force_body_m_s2 + self.accel_bias_m_s2).tolist()
        om = (m.omega_body_rad_s + self.gyro_bias_rad_s).tolist()
        return ImuSample(
            m.time_s,
            np.array([f[0] + sa * a0, f[1] + sa * a1, f[2] + sa * a2]),
            np.array([om[0] + sg * g0, om[1] + sg * g1, om[2] + sg * g2]),
        )


class Magnetometer(_Scheduled):
    """Three-axis magnetometer with white noise."""

    def __init__(self, config: MagConfig, rng: np.random.Generator) -> None:
        super().__init__(config.rate_hz)
        self.config = config
        self._rng = rng

    def sample(self, m: Measurands) -> MagSample | None:
        """A magnetometer sample if one is due, else None."""
        if self._due(m.time_s) is None:
            return None
        return MagSample(m.time_s, m.mag_body_tesla + self.config.noise_std_tesla * self._rng.standard_normal(3))


class Gps(_Scheduled):
    """GNSS receiver: Gauss-Markov + white position error, velocity noise, latency, outage.

    Args:
        config: error model and timing.
        enu: the local frame of the world (origin at the home point), for the output in
            longitude, latitude and height.
        rng: generator for the draws.
    """

    def __init__(self, config: GpsConfig, enu: LocalENU, rng: np.random.Generator) -> None:
        super().__init__(config.rate_hz)
        self.config = config
        self.enu = enu
        self._rng = rng
        c = config
        gm_std = np.array([c.pos_gm_std_h_m, c.pos_gm_std_h_m, c.pos_gm_std_v_m])
        self._gm = GaussMarkov(gm_std, c.pos_gm_tau_s, rng)
        self._white_std = np.array([c.pos_white_std_h_m, c.pos_white_std_h_m, c.pos_white_std_v_m])
        self._vel_std = np.array([c.vel_std_h_m_s, c.vel_std_h_m_s, c.vel_std_v_m_s])
        self._pending: list[tuple[GpsFix, NDArray]] = []
        self.last_error_enu_m = np.zeros(3)
        # Injected jumps (sim.faults.GpsJump); empty: none.
        self.jumps: tuple = ()

    def measure(self, m: Measurands) -> tuple[GpsFix, NDArray] | None:
        """Take a fix now if one is due (before latency and outage), with its ENU error.

        Returns:
            ``(fix, pos_error_enu_m)`` or None; the error is what the test of the
            noise statistics and the estimator's evaluation look at.
        """
        dt = self._due(m.time_s)
        if dt is None:
            return None
        # The error processes run through an outage: the receiver keeps tracking what it
        # can, and its error on reacquisition is not reset.
        slow = self._gm.step(dt) if dt > 0.0 else self._gm.value
        err = slow + self._white_std * self._rng.standard_normal(3)
        vel = m.gps_vel_enu_m_s + self._vel_std * self._rng.standard_normal(3)
        if self.jumps:
            offset = gps_offset_enu_m(self.jumps, m.time_s)
            if offset is not None:
                err = err + offset  # multipath: the fix (and its error) steps
        lon, lat, h = self.enu.to_geodetic(m.gps_pos_enu_m + err)
        fix = GpsFix(
            time_s=m.time_s,
            arrival_s=m.time_s + self.config.latency_s,
            lon_deg=float(lon),
            lat_deg=float(lat),
            h_m=float(h),
            vel_enu_m_s=vel,
        )
        self.last_error_enu_m = err
        return fix, err

    def pending_due(self, time_s: float) -> bool:
        """Whether a fix taken earlier is to be delivered at ``time_s``."""
        return bool(self._pending) and self._pending[0][0].arrival_s <= time_s + self._EPS_S

    @property
    def pending(self) -> tuple[GpsFix, ...]:
        """The fixes taken and not yet delivered, in order of arrival."""
        return tuple(fix for fix, _ in self._pending)

    def take(self, m: Measurands) -> GpsFix | None:
        """Take a fix if one is due and queue it for delivery, unless it falls in the
        outage: the fix queued, else None (the first half of :meth:`sample`)."""
        taken = self.measure(m)
        if taken is not None and not self.config.in_outage(taken[0].time_s):
            self._pending.append(taken)
            return taken[0]
        return None

    def deliver(self, time_s: float) -> GpsFix | None:
        """The queued fix to be delivered at ``time_s``, if any (the second half of :meth:`sample`)."""
        if self._pending and self._pending[0][0].arrival_s <= time_s + self._EPS_S:
            return self._pending.pop(0)[0]
        return None

    def sample(self, m: Measurands) -> GpsFix | None:
        """The fix delivered at ``m.time_s`` (taken ``latency_s`` earlier), else None."""
        self.take(m)
        return self.deliver(m.time_s)


class Barometer(_Scheduled):
    """Barometric altimeter: height above home + random-walk drift + white noise."""

    def __init__(self, config: BaroConfig, rng: np.random.Generator) -> None:
        super().__init__(config.rate_hz)
        self.config = config
        self._rng = rng
        # Zero at power-on: an autopilot references the barometer to its boot altitude.
        self.drift_m = 0.0

    def sample(self, m: Measurands) -> BaroSample | None:
        """A barometer sample if one is due, else None."""
        dt = self._due(m.time_s)
        if dt is None:
            return None
        w = self._rng.standard_normal(2)
        self.drift_m += self.config.drift_rw_m_rts * math.sqrt(dt) * w[0]
        return BaroSample(m.time_s, m.height_enu_m + self.drift_m + self.config.noise_std_m * w[1])


class SensorSuite:
    """All four sensors of the vehicle, stepped together on the physics clock.

    Args:
        config: the sensors' configuration.
        enu: the world's local frame (origin at the home point on the ground).
        rng: the one seeded generator all noise comes from.
        timestep_s: physics timestep, s; every sensor rate must be at most 1 / timestep_s.
        faults: injected GPS jumps and IMU bias steps (:mod:`sim.faults`), or None.
    """

    def __init__(
        self, config: SensorConfig, enu: LocalENU, rng: np.random.Generator, timestep_s: float,
        faults: FaultConfig | None = None,
    ) -> None:
        for name in ("imu", "mag", "gps", "baro"):
            rate = getattr(config, name).rate_hz
            if rate * timestep_s > 1.0 + 1e-9:
                raise ValueError(
                    f"sensor rate {name}.rate_hz = {rate} exceeds the physics rate {1.0 / timestep_s:g} Hz"
                )
        self.config = config
        rng_imu, rng_mag, rng_gps, rng_baro = rng.spawn(4)
        self.imu = Imu(config.imu, rng_imu)
        self.mag = Magnetometer(config.mag, rng_mag)
        self.gps = Gps(config.gps, enu, rng_gps)
        self.baro = Barometer(config.baro, rng_baro)
        if faults is not None:
            self.gps.jumps = tuple(faults.gps_jumps)
            self.imu.bias_steps = sorted(faults.imu_bias_steps, key=lambda s: s.start_s)

    def any_due(self, time_s: float) -> bool:
        """Whether any sensor samples, or a GPS fix is delivered, at ``time_s``.

        When not, :meth:`update` would return empty readings and change no state: the
        flight loop then skips it, and the measurands (half the physics steps at the
        default rates)."""
        return (self.imu.is_due(time_s) or self.mag.is_due(time_s) or self.gps.is_due(time_s)
                or self.baro.is_due(time_s) or self.gps.pending_due(time_s))

    def update(self, m: Measurands) -> SensorReadings:
        """Sample every sensor that is due at ``m.time_s``."""
        return SensorReadings(
            time_s=m.time_s,
            imu=self.imu.sample(m),
            mag=self.mag.sample(m),
            gps=self.gps.sample(m),
            baro=self.baro.sample(m),
        )
