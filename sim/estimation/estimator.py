"""State estimation: what the vehicle believes about itself, from its sensors alone.

:class:`NavigationEstimator` joins the Mahony attitude filter
(:mod:`sim.estimation.attitude_filter`) and the position Kalman filter (:mod:`sim.estimation.position_filter`):

1. Stationary alignment (the first ``align_time_s`` of IMU samples, on the ground before
   take-off): the mean gyro is the gyro bias, the mean specific force and field give the
   initial attitude (TRIAD), the latest GPS fix and barometer the initial position.
   This is what an autopilot does at boot. The vehicle must be still meanwhile; the
   output is the initial guess, with ``aligned`` False.
2. Then, per IMU sample: attitude update, then a position prediction with the specific
   force rotated into ENU; barometer and GPS fixes as they arrive. A GPS fix is
   taken in ENU: :meth:`NavigationEstimator.update` converts a :class:`sim.plant.sensors.GpsFix`'s
   longitude/latitude/height through the same :class:`planner.geodesy.LocalENU` the
   planner uses (pyproj), the compiled flight loop hands over the receiver's own ENU
   fix (:func:`sim.plant.sensors.gps_take`). The antenna's lever arm is removed, and the
   fix placed at its time of validity (latency handled by replay in the position filter).
3. What is published to the controller is not the position filter's state, which steps
   at each delayed fix's replay, but the output predictor's (PX4 EKF2's): the IMU
   propagated at the current time, pulled towards the filter's state with time constants
   ``EKF2_TAU_POS`` and ``EKF2_TAU_VEL`` (:mod:`sim.estimation.output_predictor`). What
   the filter says about itself (eph, the gates, its covariance) is of its own state.

One implementation. Both phases are functions that numba compiles (``est_*``), over the
estimator's state :class:`EstimatorState`: one record of :data:`ESTIMATOR_DTYPE` (the
two filters' records, the alignment's accumulators, the inputs held) and the filters'
two ring buffers. :class:`NavigationEstimator` holds it and calls them; the compiled
flight loop (:mod:`sim.compiled.loop`) calls the same functions on the same state from
its own compiled code, from any instant (alignment included):

* :func:`est_set_mag`: hold the latest magnetometer sample;
* :func:`est_propagate`: one IMU sample (an alignment step until aligned);
* :func:`est_baro`: one barometric altitude;
* :func:`est_gps`: one GPS fix, the antenna's ENU position given;
* :func:`est_publish`: the estimate into the controller's ``est`` record
  (:data:`controllers.cascade.ESTIMATE_DTYPE`).

What only the navigator needs, not the controller, is read off the estimator's record:
:func:`est_pos_std_h_m` (the horizontal position's standard deviation, for a
position-loss failsafe), :func:`est_unaided_s` (the time without horizontal aiding, its
other test) and the position filter's counters (``nav.kf``: gate rejections,
resets to GPS).

They run uncompiled too (``NUMBA_DISABLE_JIT=1`` or ``.py_func``), to the same bits: plain
float64 arithmetic, elementwise, no BLAS or LAPACK (see the filters' modules).

:meth:`NavigationEstimator.update` returns a :class:`sim.plant.state.VehicleState`, the
type the controller consumes (flying on truth, the loop publishes the true state in the
same layout instead).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

import controllers.cascade as cascade_module
import sim.estimation as estimation
import sim.estimation.attitude_filter as attitude_filter
import sim.estimation.output_predictor as output_predictor
import sim.estimation.position_filter as position_filter
from controllers.cascade import new_estimate
from core import pymath, rotations
from core.jit import njit_cached
from core.rotations import cross3, rotate, rotation_rows
from planner.geodesy import LocalENU
from sim.estimation import RecordHolder
from sim.estimation.attitude_filter import (MAHONY_DTYPE, TILT_DTYPE, AttitudeFilterConfig, GpsTiltAiding, MahonyFilter,
                                            mahony_initialise, mahony_update, tilt_add_fix, tilt_add_imu, tilt_rate,
                                            triad_quat)
from sim.estimation.output_predictor import (OUTPUT_PREDICTOR_DTYPE, OutputPredictor, OutputPredictorConfig, op_align,
                                             op_step, op_take_reset)
from sim.estimation.position_filter import (POSITION_FILTER_DTYPE, PositionFilter, PositionFilterConfig, kf_initialise,
                                            kf_pos_std_h_m, kf_predict, kf_update_baro, kf_update_gps)
from sim.plant.sensors import SensorReadings
from sim.plant.state import VehicleState

if TYPE_CHECKING:  # sim.plant.vehicle imports MuJoCo; the estimator itself must not need it
    from sim.plant.vehicle import VehicleParams

# The source files the est_* functions compile in: a compiled function that calls them
# keys its disk cache on these too (core.jit.njit_cached(*KERNEL_SOURCES)). The published
# estimate's record (ESTIMATE_DTYPE) is the controller's input, defined there.
KERNEL_SOURCES = (estimation, attitude_filter, output_predictor, position_filter, pymath, rotations, cascade_module,
                  sys.modules[__name__])
_kernel = njit_cached(*KERNEL_SOURCES[:-1], error_model="numpy")  # (this file's own functions: always a source)


@dataclass(frozen=True)
class EstimatorConfig:
    """Configuration of :class:`NavigationEstimator`.

    Attributes:
        attitude: Mahony filter gains.
        position: position filter noise model.
        output: the output predictor's time constants (what the controller is given:
            :mod:`sim.estimation.output_predictor`).
        align_time_s: duration of the stationary alignment, s (1 s: 250 gyro samples
            average the ICM-20602's white noise to 0.004 deg/s).
        initial_pos_enu_m: position assumed until a GPS fix arrives, ENU, m (the home
            point on the ground, where the vehicle is switched on).
    """

    attitude: AttitudeFilterConfig = field(default_factory=AttitudeFilterConfig)
    position: PositionFilterConfig = field(default_factory=PositionFilterConfig)
    output: OutputPredictorConfig = field(default_factory=OutputPredictorConfig)
    align_time_s: float = 1.0
    initial_pos_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.align_time_s) and self.align_time_s > 0.0):
            raise ValueError(f"EstimatorConfig.align_time_s must be > 0, got {self.align_time_s!r}")
        if len(self.initial_pos_enu_m) != 3:
            raise ValueError(f"EstimatorConfig.initial_pos_enu_m must have 3 values, got {self.initial_pos_enu_m!r}")


ESTIMATOR_DTYPE = np.dtype([
    ("att", MAHONY_DTYPE),
    ("tilt", TILT_DTYPE),
    ("kf", POSITION_FILTER_DTYPE),  # the filter's own state: what eph, the gates and its 3 sigma are of
    ("out", OUTPUT_PREDICTOR_DTYPE),  # the output predictor: the position and velocity published
    # Constants.
    ("lever_body_m", "f8", (3,)),  # GPS antenna in body axes, m
    ("g_vec_enu_m_s2", "f8", (3,)),  # gravity, (0, 0, -g)
    ("align_time_s", "f8"),
    ("initial_pos_enu_m", "f8", (3,)),  # published until aligned
    # Inputs held.
    ("has_mag", "b1"),
    ("mag_body_tesla", "f8", (3,)),  # the latest magnetometer sample
    ("has_fix", "b1"),
    ("fix_antenna_enu_m", "f8", (3,)),  # the latest GPS fix's antenna position (for the alignment)
    ("has_baro", "b1"),
    ("baro_alt_m", "f8"),  # the latest barometric altitude (for the alignment)
    ("imu_time_s", "f8"),  # time of the last IMU sample, s (0 before any)
    ("omega_body_rad_s", "f8", (3,)),  # gyro minus bias at the last sample, rad/s
    # The stationary alignment.
    ("aligned", "b1"),
    ("align_t0_s", "f8"),  # its first IMU sample's time, s (NaN: none yet)
    ("align_n", "i8"),  # IMU samples summed
    ("align_mag_n", "i8"),  # of which with a magnetometer sample held
    ("align_gyro_sum", "f8", (3,)),  # rad/s
    ("align_accel_sum", "f8", (3,)),  # m/s^2
    ("align_mag_sum", "f8", (3,)),  # T
], align=True)


class EstimatorState(NamedTuple):
    """All constants and state of a navigation estimator: the one argument of the
    ``est_*`` functions (the rings apart: sized at construction, see :mod:`sim.estimation`)."""

    nav: np.recarray  # 1 record of ESTIMATOR_DTYPE
    history: np.recarray  # the position filter's history ring (sim.estimation.position_filter.ENTRY_DTYPE)
    impulses: np.recarray  # the tilt aiding's impulses ring (sim.estimation.attitude_filter.IMPULSE_DTYPE)


# -- the steps ---------------------------------------------------------------------------


@_kernel
def _lever(r):
    """The antenna's lever arm and its velocity, ENU (m, m/s), with the current attitude
    and body rates: ``R l`` and ``R (omega x l)``."""
    q, om, lv = r.att.quat_wxyz, r.omega_body_rad_s, r.lever_body_m
    R = rotation_rows(q[0], q[1], q[2], q[3])
    lx, ly, lz = rotate(R, lv[0], lv[1], lv[2])
    vx, vy, vz = rotate(R, *cross3(om[0], om[1], om[2], lv[0], lv[1], lv[2]))
    return lx, ly, lz, vx, vy, vz


@_kernel
def _align(r, history, time_s, gyro, accel):
    """One IMU sample of the stationary alignment: the sums; the mean gyro as the bias
    and the body rate's estimate; once a field is held, the attitude by TRIAD of the
    summed specific force and field; after ``align_time_s`` the position filter started
    at the latest fix (body origin) with the barometer's height, and ``aligned`` set."""
    if math.isnan(r.align_t0_s):
        r.align_t0_s = time_s
    g, a, mag, s = r.align_gyro_sum, r.align_accel_sum, r.mag_body_tesla, r.align_mag_sum
    for i in range(3):
        g[i] += gyro[i]
        a[i] += accel[i]
        if r.has_mag:
            s[i] += mag[i]
    r.align_n += 1
    if r.has_mag:
        r.align_mag_n += 1
    r.imu_time_s = time_s
    n = r.align_n
    bx, by, bz = g[0] / n, g[1] / n, g[2] / n
    om = r.omega_body_rad_s
    om[0], om[1], om[2] = gyro[0] - bx, gyro[1] - by, gyro[2] - bz
    if r.align_mag_n == 0:
        return
    ref = r.att.config.mag_ref_enu_tesla
    qw, qx, qy, qz = triad_quat(a[0], a[1], a[2], s[0], s[1], s[2], ref[0], ref[1], ref[2])
    mahony_initialise(r.att, qw, qx, qy, qz, bx, by, bz)
    if time_s - r.align_t0_s + 1e-9 < r.align_time_s:
        return
    p = r.initial_pos_enu_m
    px, py, pz = p[0], p[1], p[2]
    if r.has_fix:
        # The fix moved from the antenna to the body origin, with the attitude just found.
        ant = r.fix_antenna_enu_m
        lx, ly, lz, _, _, _ = _lever(r)
        px, py, pz = ant[0] - lx, ant[1] - ly, ant[2] - lz
    if r.has_baro:
        pz = r.baro_alt_m
    kf_initialise(r.kf, history, time_s, px, py, pz, 0.0, 0.0, 0.0)
    op_align(r.out, r.kf.x)
    r.aligned = True


@_kernel
def est_set_mag(k, mag_body_tesla):
    """Hold the latest magnetometer sample (body axes, T, (3,)) for the attitude filter."""
    r = k.nav[0]
    m = r.mag_body_tesla
    m[0], m[1], m[2] = mag_body_tesla[0], mag_body_tesla[1], mag_body_tesla[2]
    r.has_mag = True


@_kernel
def est_propagate(k, time_s, gyro_body_rad_s, accel_body_m_s2):
    """One IMU sample: an alignment step until aligned; then the attitude update (with
    the GPS tilt correction due now), the specific force rotated into ENU with the new
    attitude, its impulse for the tilt aiding, the position prediction, and the output
    predictor's step with the same acceleration, towards the filter's new state.

    Args:
        k: the estimator's state (:class:`EstimatorState`).
        time_s: sample time, s.
        gyro_body_rad_s: measured angular rate, rad/s, (3,).
        accel_body_m_s2: measured specific force, m/s^2, (3,).
    """
    r = k.nav[0]
    if not r.aligned:
        _align(r, k.history, time_s, gyro_body_rad_s, accel_body_m_s2)
        return
    wx, wy, wz = gyro_body_rad_s[0], gyro_body_rad_s[1], gyro_body_rad_s[2]
    ax, ay, az = accel_body_m_s2[0], accel_body_m_s2[1], accel_body_m_s2[2]
    dt = time_s - r.imu_time_s
    r.imu_time_s = time_s
    aided, rx, ry, rz = tilt_rate(r.tilt, time_s)
    mag, att = r.mag_body_tesla, r.att
    mahony_update(att, wx, wy, wz, ax, ay, az, r.has_mag, mag[0], mag[1], mag[2], aided, rx, ry, rz, dt)
    b, om, q = att.gyro_bias_rad_s, r.omega_body_rad_s, att.quat_wxyz
    om[0], om[1], om[2] = wx - b[0], wy - b[1], wz - b[2]
    fx, fy, fz = rotate(rotation_rows(q[0], q[1], q[2], q[3]), ax, ay, az)
    tilt_add_imu(r.tilt, k.impulses, time_s, fx, fy, fz, dt)
    g = r.g_vec_enu_m_s2
    ax, ay, az = fx + g[0], fy + g[1], fz + g[2]
    kf = r.kf
    kf_predict(kf, k.history, time_s, ax, ay, az)
    op_step(r.out, dt, ax, ay, az - kf.x[6], kf.x)  # x[6]: b_acc_up, as the prediction removes it


@_kernel
def est_baro(k, time_s, alt_m):
    """One barometric altitude above the home point, m, taken at ``time_s`` (s): held for
    the alignment, fused once aligned."""
    r = k.nav[0]
    r.has_baro = True
    r.baro_alt_m = alt_m
    if r.aligned:
        kf_update_baro(r.kf, k.history, time_s, alt_m)


@_kernel
def est_gps(k, time_valid_s, antenna_enu_m, vel_enu_m_s, now_s):
    """One GPS fix: held for the alignment; once aligned, the lever arm removed (the
    current attitude stands for the one at the fix's time: over the 0.1 s of latency the
    lever arm's direction changes by well under a centimetre), the fix fused at its time
    of validity (rewind, insert, replay; a fix older than the history is dropped and
    counted), a reset to GPS it caused taken by the output predictor, then the tilt aiding.

    Args:
        k: the estimator's state.
        time_valid_s: the fix's time of validity, s (in the past: it is replayed).
        antenna_enu_m: the antenna's position, ENU, m, (3,) (the receiver's fix, or
            ``LocalENU.to_enu`` of its longitude, latitude and height).
        vel_enu_m_s: the antenna's velocity, ENU, m/s, (3,).
        now_s: the time it is delivered, s (``SensorReadings.time_s``).
    """
    r = k.nav[0]
    ant = r.fix_antenna_enu_m
    ant[0], ant[1], ant[2] = antenna_enu_m[0], antenna_enu_m[1], antenna_enu_m[2]
    r.has_fix = True
    if not r.aligned:
        return
    lx, ly, lz, lvx, lvy, lvz = _lever(r)
    vx, vy, vz = vel_enu_m_s[0] - lvx, vel_enu_m_s[1] - lvy, vel_enu_m_s[2] - lvz
    kf = r.kf
    kf_update_gps(kf, k.history, time_valid_s, ant[0] - lx, ant[1] - ly, ant[2] - lz, vx, vy, vz)
    op_take_reset(r.out, kf.gps_resets, kf.x)
    tilt_add_fix(r.tilt, k.impulses, time_valid_s, vx, vy, vz, now_s)


@_kernel
def est_publish(k, est_out):
    """The estimate into ``est_out``, the controller's 1-element ``est`` record: time of
    the last IMU sample, position and velocity (the output predictor's, not the Kalman
    state, which steps at the fixes: :mod:`sim.estimation.output_predictor`; until aligned
    the initial position and no velocity), attitude, body rates (gyro minus bias)."""
    r = k.nav[0]
    e = est_out[0]
    o, om, q, p0 = r.out, r.omega_body_rad_s, r.att.quat_wxyz, r.initial_pos_enu_m
    e.time_s = r.imu_time_s
    aligned = r.aligned
    for i in range(3):
        e.pos_enu_m[i] = o.pos_enu_m[i] if aligned else p0[i]
        e.vel_enu_m_s[i] = o.vel_enu_m_s[i] if aligned else 0.0
        e.omega_body_rad_s[i] = om[i]
    for i in range(4):
        e.quat_wxyz[i] = q[i]


@_kernel
def est_pos_std_h_m(r):
    """The horizontal position's standard deviation the estimator claims, m: PX4's ``eph``
    (:func:`sim.estimation.position_filter.kf_pos_std_h_m`, ``sqrt(P_ee + P_nn)``), from
    the estimator's record ``r`` (``EstimatorState.nav[0]``); infinite until aligned (no
    position is known yet). Compiled code (the mission's failsafe) calls it as it is."""
    return kf_pos_std_h_m(r.kf) if r.aligned else math.inf


@_kernel
def est_unaided_s(r, time_s):
    """The time since the horizontal estimate was last aided, s: since the latest validity
    time of a GPS fix whose horizontal position or velocity passed the gates (or of the
    filter's start or last reset to GPS), PX4 EKF2's dead-reckoning time (``EKF2_NOAID_TOUT``
    limits it); infinite until aligned. From the estimator's record ``r``, as
    :func:`est_pos_std_h_m`."""
    if not r.aligned:
        return math.inf
    kf = r.kf
    return time_s - max(kf.last_pos_h_fused_s, kf.last_vel_fused_s)


def state_of(est: NDArray) -> VehicleState:
    """A published ``est`` record as a :class:`sim.plant.state.VehicleState`."""
    e = est[0]
    return VehicleState.trusted(float(e["time_s"]), e["pos_enu_m"].copy(), e["vel_enu_m_s"].copy(),
                                e["quat_wxyz"].copy(), e["omega_body_rad_s"].copy())


# -- the readable API --------------------------------------------------------------------


class NavigationEstimator(RecordHolder):
    """Attitude (Mahony) and position/velocity (Kalman) estimation from IMU, magnetometer,
    barometer and GPS.

    Holds :attr:`kernel` (:class:`EstimatorState`), which the compiled flight loop steps
    itself: its :attr:`record` (:data:`ESTIMATOR_DTYPE`, the filters' records in it; its
    fields read as attributes: ``aligned``, ``att``, ``kf``, ...) and the rings.

    Args:
        config: filter configuration.
        enu: the world's local frame, for converting GPS fixes to ENU.
        gravity_m_s2: magnitude of gravity, m/s^2.
        mag_ref_enu_tesla: the Earth's field at the site in ENU, T, (3,) (a real autopilot
            takes the declination and inclination from a world magnetic model).
        gps_antenna_body_m: GPS antenna position in the body frame, m, (3,).
        max_rate_hz: the highest rate at which readings arrive, Hz (the physics rate: at
            most one IMU sample, one barometer sample and one fix per physics step;
            500 Hz is the project's default): sizes the filters' ring buffers, which
            raise :class:`sim.estimation.BufferOverflowError` rather than overflow.
    """

    dtype = ESTIMATOR_DTYPE

    def __init__(self, config: EstimatorConfig, enu: LocalENU, gravity_m_s2: float, mag_ref_enu_tesla: ArrayLike,
                 gps_antenna_body_m: ArrayLike = (0.0, 0.0, 0.0), max_rate_hz: float = 500.0) -> None:
        super().__init__()
        self.config = config
        self.enu = enu
        nav, r = self.record, self._r
        # The filters' records, built by their classes, copied into this one; their rings kept.
        nav.att[:] = MahonyFilter(config.attitude, gravity_m_s2, mag_ref_enu_tesla).record
        tilt_aiding = GpsTiltAiding(config.attitude, gravity_m_s2, max_rate_hz)
        nav.tilt[:] = tilt_aiding.record
        position = PositionFilter(config.position, max_rate_hz)
        nav.kf[:] = position.record
        nav.out[:] = OutputPredictor(config.output).record
        self.kernel = EstimatorState(nav, position.history, tilt_aiding.impulses)
        r.lever_body_m[:] = np.asarray(gps_antenna_body_m, dtype=float)
        r.g_vec_enu_m_s2[:] = 0.0, 0.0, -float(gravity_m_s2)
        r.align_time_s = config.align_time_s
        r.initial_pos_enu_m[:] = np.asarray(config.initial_pos_enu_m, dtype=float)
        r.align_t0_s = math.nan
        self._est = new_estimate()
        # Writable contiguous inputs: one compiled signature whatever the readings hold.
        self._in_a = np.zeros(3)
        self._in_b = np.zeros(3)

    @classmethod
    def for_vehicle(cls, params: VehicleParams, enu: LocalENU,
                    config: EstimatorConfig | None = None) -> NavigationEstimator:
        """An estimator for a :class:`sim.plant.vehicle.VehicleParams` (gravity, field, antenna;
        its ring buffers sized for the physics rate)."""
        return cls(config if config is not None else EstimatorConfig(), enu, params.gravity_m_s2,
                   params.mag_field_enu_tesla, params.gps_pos_body_m, max_rate_hz=1.0 / params.timestep_s)

    @property
    def pos_std_h_m(self) -> float:
        """The horizontal position's standard deviation, m (:func:`est_pos_std_h_m`)."""
        return float(est_pos_std_h_m(self._r))

    def update(self, readings: SensorReadings) -> VehicleState:
        """Fuse one physics step's readings: the magnetometer (held for the attitude
        filter), then the IMU, the barometer and the GPS fix; return the estimate now
        (:func:`est_publish`)."""
        k, a, b = self.kernel, self._in_a, self._in_b
        if readings.mag is not None:
            a[:] = readings.mag.mag_body_tesla
            est_set_mag(k, a)
        if readings.imu is not None:
            imu = readings.imu
            a[:] = imu.gyro_body_rad_s
            b[:] = imu.accel_body_m_s2
            est_propagate(k, float(imu.time_s), a, b)
        if readings.baro is not None:
            est_baro(k, float(readings.baro.time_s), float(readings.baro.alt_m))
        if readings.gps is not None:
            fix = readings.gps
            a[:] = self.enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m)
            b[:] = fix.vel_enu_m_s
            est_gps(k, float(fix.time_s), a, b, float(readings.time_s))
        est_publish(k, self._est)
        return state_of(self._est)
