"""The compiled twin of :class:`sim.estimator.NavigationEstimator`'s aligned update path,
held to it by tests (``tests/test_compiled_estimator.py``).

The readable classes are the model: :class:`sim.attitude_filter.MahonyFilter` and
:class:`sim.attitude_filter.GpsTiltAiding` for the attitude,
:class:`sim.position_filter.PositionFilter` (history and delayed-fix replay included)
for position and velocity. This module runs the same operations, in the same order, in
numba's nopython mode, so that a fused flight loop written in numba can call them at
the IMU rate without the interpreter:

* :func:`est_set_mag`: hold the latest magnetometer sample (``NavigationEstimator._mag``);
* :func:`est_propagate`: one IMU sample (``NavigationEstimator._propagate``);
* :func:`est_baro`: one barometric altitude (``PositionFilter.update_baro``);
* :func:`est_gps`: one GPS fix, already converted to the antenna's ENU position by the
  caller (pyproj stays in Python): the lever arm removed as ``_gps_body_origin`` does,
  the fix placed at its time of validity (rewind and replay), then the tilt aiding;
* :func:`est_publish`: the estimate into a float64[14] array (``_publish``), laid out
  as ``EST_*``.

All state lives in :class:`EstimatorKernel`, a named tuple of numpy arrays passed as one
argument to the entry points above; :class:`CompiledEstimator` builds it from an aligned
reference estimator (alignment stays in Python) and offers the reference's
``update(readings)`` for tests.

Numerical equivalence. The reference is plain float64 arithmetic, elementwise or on
Python floats, with no BLAS or LAPACK (the Kalman filter's prediction is a few row and
column updates, its measurements are fused one scalar at a time: see
:mod:`sim.position_filter`). Each formula is written here with the reference's operands
and operation order, without fastmath (no contraction into fused multiply-adds, no
reassociation), so both round identically: the estimates agree bit for bit. The square
roots are IEEE's (correctly rounded on both sides); ``sin`` and ``cos`` are the C
library's on both sides; where the reference uses ``math.hypot`` (CPython's own correctly
rounded algorithm, not the C library's), :func:`controllers.compiled.hypot2`, the
controller's port, is used. Divisions follow IEEE (``error_model="numpy"``), as the
reference's numpy arrays do. The one known departure: the transition cache's key
``round(dt, 9)`` is numba's ``rint(dt * 1e9) / 1e9``, which differs from CPython's
correctly rounded decimal rounding only for a ``dt`` within an ulp of a half-nanosecond
boundary (then a transition built for a ``dt`` a nanosecond away is used or not: a
change of order 1e-9 relative in F and Q).

Structure. numba reference-counts the arrays a compiled function receives (an atomic
increment at its entry and a decrement at its exit, for each member of a tuple): the
helpers below never receive the kernel, only the few arrays they use, unpacked by the
entry points, and scalars; the ring-buffer arithmetic is written inline; and the helpers
are inlined into the entry points at numba's IR level (``inline="always"``). An IMU
sample is thus a single compiled call, :func:`est_propagate`, which allocates nothing
and calls nothing but the controller's :func:`controllers.compiled.hypot2` (on floats).

Capacities. The reference keeps its history and impulses in growable containers; here
they are ring buffers sized from the configuration's horizons times ``max_rate_hz`` (the
physics rate: at most one IMU sample, one barometer sample and one GPS fix per physics
step), with a margin. A buffer that would overflow raises :class:`BufferOverflowError`
(never a silent drop).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numpy.typing import NDArray

import core.pymath as pymath
from core.pymath import hypot2
from sim.attitude_filter import GpsTiltAiding
from core.jit import njit_cached
from sim.estimator import NavigationEstimator
from sim.position_filter import N_GPS, N_STATES
from sim.sensors import SensorReadings
from sim.state import VehicleState

# The state's and the GPS' sizes, as literals: a global of another module would be
# frozen into the cached machine code without invalidating it when that module changes.
NX = 8
NZ_GPS = 6
assert (NX, NZ_GPS) == (N_STATES, N_GPS), "sim.position_filter's layout changed: update this module"

# -- the published estimate ------------------------------------------------------------

EST_T = 0  # time of the last IMU sample, s
EST_POS = 1  # position of the body origin, ENU, m (3)
EST_VEL = 4  # its velocity, ENU, m/s (3)
EST_QUAT = 7  # attitude world <- body, w x y z (4)
EST_OMEGA = 11  # body rates, gyro minus bias, rad/s (3)
EST_SIZE = 14

# -- the kernel's scalar arrays ---------------------------------------------------------

# ``params``: constants, float64[N_PARAMS].
P_GRAVITY = 0  # magnitude of gravity, m/s^2 (MahonyFilter.gravity_m_s2)
P_KP_ACCEL = 1  # AttitudeFilterConfig.kp_accel_rad_s, rad/s
P_KI_ACCEL = 2  # ki_accel_rad_s2, rad/s^2
P_KP_ACCEL_AIDED = 3  # kp_accel_aided_rad_s, rad/s
P_GPS_TILT_GAIN = 4  # gps_tilt_gain (dimensionless)
P_TILT_WINDOW = 5  # gps_tilt_window_s, s
P_KI_GPS = 6  # ki_gps_rad_s2, rad/s^2
P_KP_MAG = 7  # kp_mag_rad_s, rad/s
P_KI_MAG = 8  # ki_mag_rad_s2, rad/s^2
P_ACCEL_GATE = 9  # accel_gate_g (dimensionless)
P_BIAS_LIMIT = 10  # gyro_bias_limit_rad_s, rad/s
P_MAG_REF_H0 = 11  # horizontal unit reference field, east (MahonyFilter._mag_ref_h0)
P_MAG_REF_H1 = 12  # and north (_mag_ref_h1)
P_HISTORY = 13  # PositionFilterConfig.history_s, s
P_ACCEL_PSD = 14  # accel_psd_m2_s3, (m/s^2)^2/Hz
P_ACCEL_BIAS_RW = 15  # accel_bias_rw_m_s2_rts, m/s^2/sqrt(s)
P_BARO_BIAS_RW = 16  # baro_bias_rw_m_rts, m/sqrt(s)
P_SIN_MAX_TILT = 17  # sin(GpsTiltAiding.MAX_ERROR_RAD)
P_R_BARO = 18  # barometer noise variance, m^2 (PositionFilter._r_baro)
P_TILT_LATENCY = 19  # AttitudeFilterConfig.gps_tilt_latency_s, s
N_PARAMS = 20

# ``scalars``: mutable float state, float64[N_SCALARS].
S_IMU_T = 0  # time of the last IMU sample, s (NavigationEstimator._last_imu_s)
S_ACCEL_WEIGHT = 1  # MahonyFilter.last_accel_weight
S_WINDOW_T = 2  # GpsTiltAiding._window_start[0], s (valid when C_HAS_WINDOW)
S_RATE_UNTIL = 3  # GpsTiltAiding._rate_until_s, s (-inf: never)
S_KF_T = 4  # PositionFilter.time_s, s
S_LAST_DT = 5  # PositionFilter._last_dt, s (NaN: none)
N_SCALARS = 6

# ``counts``: integers, int64[N_COUNTS].
C_HAS_MAG = 0  # a magnetometer sample is held (NavigationEstimator._mag is not None)
C_HAS_WINDOW = 1  # GpsTiltAiding._window_start is not None
C_HIST_HEAD = 2  # ring index of the history's oldest entry
C_HIST_LEN = 3  # number of history entries
C_IMP_HEAD = 4  # ring index of the oldest impulse
C_IMP_LEN = 5  # number of impulses
C_FQ_LEN = 6  # entries of the transition cache
C_DROPPED = 7  # PositionFilter.dropped_fixes
C_REPLAYED = 8  # delayed fixes inserted into the history and replayed (diagnostic)
C_TILT_ACCEPTED = 9  # tilt windows that set a correction rate (diagnostic)
C_TILT_REJECTED = 10  # tilt windows beyond MAX_ERROR_RAD (diagnostic)
C_FQ_CUR = 11  # slot of PositionFilter._last_fq in fq_tr and fq_Q (-1: none yet)
N_COUNTS = 12

# History entry kinds (PositionFilter._Entry.kind).
KIND_INIT = 0
KIND_PREDICT = 1  # payload: dt (s), accel_world (m/s^2, 3)
KIND_BARO = 2  # payload: altitude (m)
KIND_GPS = 3  # payload: z = position (m, 3), velocity (m/s, 3)
_KINDS = {"init": KIND_INIT, "predict": KIND_PREDICT, "baro": KIND_BARO, "gps": KIND_GPS}
PAYLOAD_SIZE = 6

# What GpsTiltAiding.correction_rate_world_rad_s returns.
TILT_NONE = 0  # None: no recent window, the filter runs unaided
TILT_ZERO = 1  # zeros: aided gain, no correction
TILT_RATE = 2  # the window's correction rate

# PositionFilter._transition's cache holds at most this many transitions; the kernel's
# arrays have one slot more, for a transition built once the cache is full.
FQ_CACHE_SIZE = 64
FQ_UNCACHED = FQ_CACHE_SIZE
# Slots of a transition (sim.position_filter.Transition) in fq_tr.
TR_POS_VEL, TR_POS_ACC, TR_VEL_ACC = 0, 1, 2

# History entries per physics step at most: a prediction, a barometer update, a fix.
ENTRIES_PER_STEP = 3
# Margin on the steps a horizon spans (clock rounding, uneven sensor periods).
CAPACITY_MARGIN = 1.25


class BufferOverflowError(RuntimeError):
    """A compiled estimator's ring buffer is full (its ``max_rate_hz`` was too low)."""


class EstimatorKernel(NamedTuple):
    """All parameters and state of a compiled estimator: one argument for the entry points.

    Scalars are in ``params`` (``P_*``), ``scalars`` (``S_*``) and ``counts`` (``C_*``);
    vectors and matrices in their own arrays, with the reference's shapes. Ring buffers
    are indexed ``(head + i) % capacity``.
    """

    params: NDArray  # float64[N_PARAMS]
    scalars: NDArray  # float64[N_SCALARS]
    counts: NDArray  # int64[N_COUNTS]
    quat: NDArray  # attitude w x y z (MahonyFilter.quat_wxyz), (4,)
    bias: NDArray  # gyro bias, rad/s (MahonyFilter.gyro_bias_rad_s), (3,)
    omega: NDArray  # gyro minus bias at the last sample, rad/s, (3,)
    mag: NDArray  # the held magnetometer sample, T, (3,)
    lever: NDArray  # GPS antenna in body axes, m, (3,)
    g_vec: NDArray  # gravity vector, ENU, m/s^2, (3,) = (0, 0, -g)
    g_up: NDArray  # GpsTiltAiding._g_up, m/s^2, (3,) = (0, 0, g)
    window_vel: NDArray  # velocity at the tilt window's start, m/s, (3,)
    tilt_rate: NDArray  # GpsTiltAiding._rate_world, rad/s, (3,)
    tilt_error: NDArray  # GpsTiltAiding.last_error_world_rad, (3,)
    x: NDArray  # Kalman state, (8,)
    P: NDArray  # its covariance, (8, 8)
    hist_t: NDArray  # history: entry times, s, (H,)
    hist_kind: NDArray  # KIND_*, int64 (H,)
    hist_payload: NDArray  # (H, PAYLOAD_SIZE)
    hist_x: NDArray  # posterior state after the entry, (H, 8)
    hist_P: NDArray  # and covariance, (H, 8, 8)
    imp_t: NDArray  # specific-force impulses: sample times, s, (I,)
    imp_v: NDArray  # R_est f dt, ENU, m/s, (I, 3)
    fq_key: NDArray  # transition cache: round(dt, 9), s, (64,)
    fq_tr: NDArray  # the transitions' F elements (TR_*), (65, 3)
    fq_Q: NDArray  # and process noise, (65, 8, 8)
    r_gps: NDArray  # GPS noise variances, position (m^2) and velocity ((m/s)^2), (6,)
    work: NDArray  # scratch of the scalar updates: P h and the gain, (2, 8)


def history_capacity(history_s: float, max_rate_hz: float) -> int:
    """Entries the position filter's history can hold: the horizon's physics steps (with
    margin) times the entries per step, plus the rewind point and a delayed insertion."""
    steps = math.ceil(history_s * max_rate_hz * CAPACITY_MARGIN) + 2
    return ENTRIES_PER_STEP * steps + 2


def impulse_capacity(window_s: float, latency_s: float, max_rate_hz: float) -> int:
    """Impulses the tilt aiding can hold: ``2 window + latency`` (what
    ``GpsTiltAiding.add_imu`` keeps) of IMU samples at most ``max_rate_hz``, with margin."""
    return math.ceil((2.0 * window_s + latency_s) * max_rate_hz * CAPACITY_MARGIN) + 2


# -- small numerical helpers (floats in, floats out) -------------------------------------
#
# All helpers are inlined into their callers (inline="always"; see the module's docstring).


@njit(cache=True, error_model="numpy", inline="always")
def _rotation_rows(qw, qx, qy, qz):
    """``sim.attitude_filter.rotation_rows``: R(q), world <- body, row by row (9 floats)."""
    return (
        1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _rotate(R, x, y, z):
    """``sim.attitude_filter.rotate``: ``R v``, each row's products summed left to right."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z


@njit(cache=True, error_model="numpy", inline="always")
def _rotate_back(R, x, y, z):
    """``sim.attitude_filter.rotate_back``: ``R' v``."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z


@njit(cache=True, error_model="numpy", inline="always")
def _norm3(x, y, z):
    """``sim.attitude_filter.norm3``: ``sqrt((x x + y y) + z z)``."""
    return math.sqrt(x * x + y * y + z * z)


# -- attitude: GpsTiltAiding ---------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _tilt_add_imu(imp_t, imp_v, counts, window_s, latency_s, time_s, fx, fy, fz, dt_s):
    """``GpsTiltAiding.add_imu``: record ``f_world dt`` (ENU, m/s), forget the old ones.

    Args:
        imp_t, imp_v: the impulses' ring buffer (kernel's ``imp_t``, ``imp_v``).
        counts: the kernel's ``counts`` (C_IMP_HEAD, C_IMP_LEN).
        window_s: the tilt window, s.
        latency_s: the GPS latency allowed for (gps_tilt_latency_s), s.
        time_s: the sample's time, s.
        fx, fy, fz: the specific force in the estimated world frame, m/s^2.
        dt_s: the IMU period, s.
    """
    cap = imp_t.shape[0]
    n = counts[C_IMP_LEN]
    if n == cap:
        raise BufferOverflowError("compiled estimator: the tilt aiding's impulse buffer is full "
                                  "(max_rate_hz too low for the IMU rate)")
    head = counts[C_IMP_HEAD]
    j = (head + n) % cap
    imp_t[j] = time_s
    imp_v[j, 0] = fx * dt_s
    imp_v[j, 1] = fy * dt_s
    imp_v[j, 2] = fz * dt_s
    n += 1
    horizon = time_s - 2.0 * window_s - latency_s
    while n > 0 and imp_t[head] < horizon:
        head = (head + 1) % cap
        n -= 1
    counts[C_IMP_HEAD] = head
    counts[C_IMP_LEN] = n


@njit(cache=True, error_model="numpy")
def _tilt_add_fix(params, scalars, counts, imp_t, imp_v, window_vel, g_up, tilt_rate, tilt_error,
                  time_s, vx, vy, vz, now_s):
    """``GpsTiltAiding.add_fix``: a GPS velocity (body origin, ENU, m/s) valid at
    ``time_s``, delivered at ``now_s``. The arrays are the kernel's of the same names."""
    window = params[P_TILT_WINDOW]
    t0 = scalars[S_WINDOW_T]
    if counts[C_HAS_WINDOW] == 0 or time_s - t0 > 2.0 * window or time_s <= t0:
        # First fix, or after an outage: start a new window.
        scalars[S_WINDOW_T] = time_s
        window_vel[0], window_vel[1], window_vel[2] = vx, vy, vz
        counts[C_HAS_WINDOW] = 1
        return
    if time_s - t0 + 1e-9 < window:
        return
    # S: the specific force integrated over (t0, time_s], in the order it was recorded.
    s0 = s1 = s2 = 0.0
    cap = imp_t.shape[0]
    head = counts[C_IMP_HEAD]
    for i in range(counts[C_IMP_LEN]):
        j = (head + i) % cap
        t = imp_t[j]
        if t0 < t <= time_s + 1e-9:
            s0 += imp_v[j, 0]
            s1 += imp_v[j, 1]
            s2 += imp_v[j, 2]
    dtw = time_s - t0
    # T: the velocity change minus gravity's over the window.
    T0 = vx - window_vel[0] + g_up[0] * dtw
    T1 = vy - window_vel[1] + g_up[1] * dtw
    T2 = vz - window_vel[2] + g_up[2] * dtw
    den = _norm3(s0, s1, s2) * _norm3(T0, T1, T2)
    if not den > 0.0:
        # No IMU sample in the window (or no velocity change): nothing to compare.
        scalars[S_WINDOW_T] = time_s
        window_vel[0], window_vel[1], window_vel[2] = vx, vy, vz
        return
    a0 = (s1 * T2 - s2 * T1) / den
    a1 = (s2 * T0 - s0 * T2) / den
    # The third component of S x T is replaced by 0: tilt only, yaw is the magnetometer's.
    if not _norm3(a0, a1, 0.0) <= params[P_SIN_MAX_TILT]:  # NaN rejected too
        counts[C_TILT_REJECTED] += 1
        return  # the window keeps its start (the reference's reason)
    scalars[S_WINDOW_T] = time_s
    window_vel[0], window_vel[1], window_vel[2] = vx, vy, vz
    tilt_error[0], tilt_error[1], tilt_error[2] = a0, a1, 0.0
    # Spread over the window's own length (the fixes' times apart), as the reference does.
    gain = params[P_GPS_TILT_GAIN]
    tilt_rate[0] = gain * a0 / dtw
    tilt_rate[1] = gain * a1 / dtw
    tilt_rate[2] = gain * 0.0 / dtw
    scalars[S_RATE_UNTIL] = now_s + dtw
    counts[C_TILT_ACCEPTED] += 1


# -- attitude: MahonyFilter.update -------------------------------------------------------


@njit_cached(pymath, error_model="numpy", inline="always")  # compiles in core.pymath.hypot2
def _mahony_update(params, quat, bias, wx, wy, wz, ax, ay, az, has_mag, mx, my, mz, aided, rx, ry, rz, dt_s):
    """``MahonyFilter.update``: writes ``quat`` (w x y z) and ``bias`` (rad/s), returns the
    accelerometer's weight (``last_accel_weight``).

    Args:
        params: the kernel's ``params``.
        quat, bias: the kernel's attitude and gyro bias (updated).
        wx, wy, wz: measured angular rate, rad/s.
        ax, ay, az: measured specific force, m/s^2.
        has_mag: whether a magnetometer sample is held; mx, my, mz: it, T.
        aided: whether the GPS tilt aiding runs (its rate is not None); rx, ry, rz: the
            rate, world axes, rad/s (zeros for TILT_ZERO).
        dt_s: time since the previous sample, s.
    """
    p = params
    qw, qx, qy, qz = quat[0], quat[1], quat[2], quat[3]
    R = _rotation_rows(qw, qx, qy, qz)
    # R[2, :] = R^T e_z: the estimated world vertical in body axes.
    ux, uy, uz = R[6], R[7], R[8]
    tx = ty = tz = 0.0  # tilt error (accelerometer), body axes
    yx = yy = yz = 0.0  # yaw error (magnetometer), body axes
    gx = gy = gz = 0.0  # tilt error (GPS), body axes
    kp_accel = p[P_KP_ACCEL_AIDED] if aided else p[P_KP_ACCEL]
    ki_accel = p[P_KI_ACCEL] * kp_accel / p[P_KP_ACCEL] if p[P_KP_ACCEL] > 0.0 else 0.0

    f_norm = _norm3(ax, ay, az)
    w = 0.0
    if f_norm > 0.0:  # sim.attitude_filter.accel_weight: max(0, 1 - | |f| - g | / (gate g))
        g = p[P_GRAVITY]
        v = 1.0 - abs(f_norm - g) / (p[P_ACCEL_GATE] * g)
        w = v if v > 0.0 else 0.0
    if w > 0.0:
        ax, ay, az = ax / f_norm, ay / f_norm, az / f_norm
        tx, ty, tz = w * (ay * uz - az * uy), w * (az * ux - ax * uz), w * (ax * uy - ay * ux)

    if has_mag:
        m0, m1, _ = _rotate(R, mx, my, mz)
        h = hypot2(m0, m1)
        if h > 0.0:
            # Horizontal field direction: estimated vs reference, error about the world
            # vertical only, then into body axes.
            ez_err = (m0 * p[P_MAG_REF_H1] - m1 * p[P_MAG_REF_H0]) / h
            yx, yy, yz = ez_err * ux, ez_err * uy, ez_err * uz

    if aided:
        gx, gy, gz = _rotate_back(R, rx, ry, rz)

    ki_mag, ki_gps, lim = p[P_KI_MAG], p[P_KI_GPS], p[P_BIAS_LIMIT]
    bx = bias[0] + -(ki_accel * tx + ki_mag * yx + ki_gps * gx) * dt_s
    by = bias[1] + -(ki_accel * ty + ki_mag * yy + ki_gps * gy) * dt_s
    bz = bias[2] + -(ki_accel * tz + ki_mag * yz + ki_gps * gz) * dt_s
    # min(max(b, -lim), lim), with Python's choice of operand on ties.
    bx = -lim if -lim > bx else bx
    bx = lim if lim < bx else bx
    by = -lim if -lim > by else by
    by = lim if lim < by else by
    bz = -lim if -lim > bz else bz
    bz = lim if lim < bz else bz
    bias[0], bias[1], bias[2] = bx, by, bz
    kp_mag = p[P_KP_MAG]
    vx = (wx - bx + kp_accel * tx + kp_mag * yx + gx) * dt_s
    vy = (wy - by + kp_accel * ty + kp_mag * yy + gy) * dt_s
    vz = (wz - bz + kp_accel * tz + kp_mag * yz + gz) * dt_s
    # q (x) quat_from_rotvec(omega dt), written out.
    angle = _norm3(vx, vy, vz)
    if angle < 1e-12:
        dw, dx, dy, dz = 1.0 - angle * angle / 8.0, 0.5 * vx, 0.5 * vy, 0.5 * vz
    else:
        sa = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), sa * vx, sa * vy, sa * vz
    nw = qw * dw - qx * dx - qy * dy - qz * dz
    nx = qw * dx + qx * dw + qy * dz - qz * dy
    ny = qw * dy - qx * dz + qy * dw + qz * dx
    nz = qw * dz + qx * dy - qy * dx + qz * dw
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    quat[0], quat[1], quat[2], quat[3] = nw / n, nx / n, ny / n, nz / n
    return w


# -- position: PositionFilter ------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _transition(params, scalars, counts, fq_key, fq_tr, fq_Q, dt):
    """``PositionFilter._transition(dt)`` for a ``dt`` other than the last one (the
    callers test ``dt != scalars[S_LAST_DT]`` first, the reference's shortcut): sets
    ``counts[C_FQ_CUR]`` to the slot of the transition, found in the cache by
    ``round(dt, 9)`` or built there (in slot FQ_UNCACHED once the cache is full)."""
    scalars[S_LAST_DT] = dt
    key = round(dt, 9)
    n = counts[C_FQ_LEN]
    for i in range(n):
        if fq_key[i] == key:
            counts[C_FQ_CUR] = i
            return
    slot = n if n < FQ_CACHE_SIZE else FQ_UNCACHED
    fq_tr[slot, TR_POS_VEL] = dt
    fq_tr[slot, TR_POS_ACC] = -0.5 * dt * dt
    fq_tr[slot, TR_VEL_ACC] = -dt
    q = params[P_ACCEL_PSD]
    Q = fq_Q[slot]
    for i in range(NX):
        for j in range(NX):
            Q[i, j] = 0.0
    for i in range(3):
        Q[i, i] = q * dt ** 3.0 / 3.0  # dt**3: C pow, as CPython's float power
        Q[i, 3 + i] = Q[3 + i, i] = q * dt ** 2.0 / 2.0
        Q[3 + i, 3 + i] = q * dt
    Q[6, 6] = params[P_ACCEL_BIAS_RW] ** 2.0 * dt
    Q[7, 7] = params[P_BARO_BIAS_RW] ** 2.0 * dt
    if n < FQ_CACHE_SIZE:
        fq_key[n] = key
        counts[C_FQ_LEN] = n + 1
    counts[C_FQ_CUR] = slot


@njit(cache=True, error_model="numpy", inline="always")
def _kf_predict(x, P, fq_tr, fq_Q, slot, dt, ax, ay, az):
    """``PositionFilter._predict(dt, accel_world)`` for ``dt != 0`` with the transition in
    ``slot`` (accel = R f + g_vec, m/s^2): the state, then
    ``sim.position_filter.predict_covariance`` in place, a loop for each slice operation."""
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    az -= x[6]
    x[0] = px + (vx * dt + 0.5 * ax * dt * dt)
    x[1] = py + (vy * dt + 0.5 * ay * dt * dt)
    x[2] = pz + (vz * dt + 0.5 * az * dt * dt)
    x[3] = vx + ax * dt
    x[4] = vy + ay * dt
    x[5] = vz + az * dt
    f_pv, f_pa, f_va = fq_tr[slot, TR_POS_VEL], fq_tr[slot, TR_POS_ACC], fq_tr[slot, TR_VEL_ACC]
    # F P: P[0:3] += f_pv P[3:6]; P[2] += f_pa P[6]; P[5] += f_va P[6].
    for i in range(3):
        for j in range(NX):
            P[i, j] = P[i, j] + f_pv * P[3 + i, j]
    for j in range(NX):
        P[2, j] = P[2, j] + f_pa * P[6, j]
    for j in range(NX):
        P[5, j] = P[5, j] + f_va * P[6, j]
    # (F P) F': the same on the columns.
    for i in range(NX):
        for j in range(3):
            P[i, j] = P[i, j] + f_pv * P[i, 3 + j]
        P[i, 2] = P[i, 2] + f_pa * P[i, 6]
        P[i, 5] = P[i, 5] + f_va * P[i, 6]
    # + Q, then the upper triangle onto the lower one.
    for i in range(NX):
        for j in range(NX):
            P[i, j] = P[i, j] + fq_Q[slot, i, j]
    for i in range(1, NX):
        for j in range(i):
            P[i, j] = P[j, i]


@njit(cache=True, error_model="numpy", inline="always")
def _fuse_scalar(x, P, work, s, innovation):
    """``sim.position_filter.fuse_scalar`` in place: ``work[0]`` holds ``c = P h`` (set by
    the caller), ``work[1]`` receives the gain ``K = c / s``; then ``x += K innovation``
    and ``P[a, b] = (P[a, b] - (K[a] c[b] + K[b] c[a])) + (K[a] K[b]) s``."""
    c = work[0]
    K = work[1]
    for a in range(NX):
        K[a] = c[a] / s
    for a in range(NX):
        x[a] = x[a] + K[a] * innovation
    for a in range(NX):
        for b in range(NX):
            P[a, b] = (P[a, b] - (K[a] * c[b] + K[b] * c[a])) + K[a] * K[b] * s


@njit(cache=True, error_model="numpy", inline="always")
def _kf_baro(x, P, work, r, alt_m):
    """``PositionFilter._update_baro``: ``z = p_up + b_baro``, noise variance ``r`` (m^2)."""
    c = work[0]
    for a in range(NX):
        c[a] = P[a, 2] + P[a, 7]
    _fuse_scalar(x, P, work, c[2] + c[7] + r, alt_m - (x[2] + x[7]))


@njit(cache=True, error_model="numpy", inline="always")
def _kf_gps(x, P, work, r_gps, z):
    """``PositionFilter._update_gps``: a fix ``z`` (position, m, velocity, m/s, ENU, (6,))
    fused component by component, noise variances ``r_gps`` (6,)."""
    c = work[0]
    for i in range(NZ_GPS):
        for a in range(NX):
            c[a] = P[a, i]
        _fuse_scalar(x, P, work, P[i, i] + r_gps[i], z[i] - x[i])


@njit(cache=True, error_model="numpy", inline="always")
def _kf_record(hist_t, hist_kind, hist_payload, hist_x, hist_P, counts, x, P, horizon, time_s, kind,
               p0, p1, p2, p3, p4, p5):
    """``PositionFilter._record``: append an entry (``time_s``, ``kind``, payload ``p0..p5``,
    the posterior ``x``, ``P``), then keep one entry at or before ``horizon`` (s)."""
    cap = hist_t.shape[0]
    n = counts[C_HIST_LEN]
    if n == cap:
        raise BufferOverflowError("compiled estimator: the position filter's history is full "
                                  "(max_rate_hz too low for the sensor rates)")
    head = counts[C_HIST_HEAD]
    j = (head + n) % cap
    hist_t[j] = time_s
    hist_kind[j] = kind
    pl = hist_payload[j]
    pl[0], pl[1], pl[2], pl[3], pl[4], pl[5] = p0, p1, p2, p3, p4, p5
    for a in range(NX):
        hist_x[j, a] = x[a]
        for b in range(NX):
            hist_P[j, a, b] = P[a, b]
    n += 1
    drop = 0
    while drop + 1 < n and hist_t[(head + drop + 1) % cap] <= horizon:
        drop += 1
    counts[C_HIST_HEAD] = (head + drop) % cap
    counts[C_HIST_LEN] = n - drop


# -- the estimator's steps (the API a fused loop calls) ----------------------------------


@njit(cache=True, error_model="numpy")
def est_set_mag(k, mag_body_tesla):
    """Hold the latest magnetometer sample (body axes, T, (3,)) for the attitude filter."""
    m = k.mag
    m[0], m[1], m[2] = mag_body_tesla[0], mag_body_tesla[1], mag_body_tesla[2]
    k.counts[C_HAS_MAG] = 1


@njit_cached(pymath, error_model="numpy")  # through _mahony_update
def est_propagate(k, time_s, gyro_body_rad_s, accel_body_m_s2):
    """One IMU sample (``NavigationEstimator._propagate``): the attitude update, then the
    position prediction with the specific force rotated into ENU.

    Args:
        k: the kernel (:attr:`CompiledEstimator.kernel`).
        time_s: sample time, s.
        gyro_body_rad_s: measured angular rate, rad/s, (3,).
        accel_body_m_s2: measured specific force, m/s^2, (3,).
    """
    p, sc, c = k.params, k.scalars, k.counts
    wx, wy, wz = gyro_body_rad_s[0], gyro_body_rad_s[1], gyro_body_rad_s[2]
    ax, ay, az = accel_body_m_s2[0], accel_body_m_s2[1], accel_body_m_s2[2]
    dt = time_s - sc[S_IMU_T]
    sc[S_IMU_T] = time_s
    # GpsTiltAiding.correction_rate_world_rad_s(time_s): None (unaided), zeros or the rate.
    until = sc[S_RATE_UNTIL]
    aided = not time_s > until + p[P_TILT_WINDOW]
    rx = ry = rz = 0.0
    if aided and not time_s > until:
        rate = k.tilt_rate
        rx, ry, rz = rate[0], rate[1], rate[2]
    mag, quat, bias = k.mag, k.quat, k.bias
    sc[S_ACCEL_WEIGHT] = _mahony_update(p, quat, bias, wx, wy, wz, ax, ay, az, c[C_HAS_MAG] != 0,
                                        mag[0], mag[1], mag[2], aided, rx, ry, rz, dt)
    om = k.omega
    om[0], om[1], om[2] = wx - bias[0], wy - bias[1], wz - bias[2]
    # R f, with the attitude just updated.
    fx, fy, fz = _rotate(_rotation_rows(quat[0], quat[1], quat[2], quat[3]), ax, ay, az)
    _tilt_add_imu(k.imp_t, k.imp_v, c, p[P_TILT_WINDOW], p[P_TILT_LATENCY], time_s, fx, fy, fz, dt)
    # PositionFilter.predict(time_s, f_world + g_vec)
    kf_dt = time_s - sc[S_KF_T]
    if kf_dt < 0.0:
        raise ValueError("PositionFilter.predict: time goes back")
    g = k.g_vec
    fx, fy, fz = fx + g[0], fy + g[1], fz + g[2]
    x, P = k.x, k.P
    if kf_dt != 0.0:
        if kf_dt != sc[S_LAST_DT]:
            _transition(p, sc, c, k.fq_key, k.fq_tr, k.fq_Q, kf_dt)
        _kf_predict(x, P, k.fq_tr, k.fq_Q, c[C_FQ_CUR], kf_dt, fx, fy, fz)
    sc[S_KF_T] = time_s
    _kf_record(k.hist_t, k.hist_kind, k.hist_payload, k.hist_x, k.hist_P, c, x, P, time_s - p[P_HISTORY],
               time_s, np.int64(KIND_PREDICT), kf_dt, fx, fy, fz, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def est_baro(k, time_s, alt_m):
    """One barometric altitude above the home point, m, taken at ``time_s``
    (``PositionFilter.update_baro``)."""
    x, P = k.x, k.P
    _kf_baro(x, P, k.work, k.params[P_R_BARO], alt_m)
    _kf_record(k.hist_t, k.hist_kind, k.hist_payload, k.hist_x, k.hist_P, k.counts, x, P,
               time_s - k.params[P_HISTORY], time_s, np.int64(KIND_BARO), alt_m, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True, error_model="numpy")
def est_gps(k, time_valid_s, antenna_enu_m, vel_enu_m_s, now_s):
    """One GPS fix (the aligned GPS branch of ``NavigationEstimator.update``): the lever
    arm removed (``_gps_body_origin``), the fix fused at its time of validity
    (``PositionFilter.update_gps``: rewind, insert, replay; a fix older than the history is
    dropped and counted), then the tilt aiding (``GpsTiltAiding.add_fix``).

    Args:
        k: the kernel.
        time_valid_s: the fix's time of validity, s (in the past: it is replayed).
        antenna_enu_m: the antenna's position, ENU, m, (3,) (``LocalENU.to_enu`` of the
            fix's longitude, latitude and height, done by the caller).
        vel_enu_m_s: the antenna's velocity, ENU, m/s, (3,).
        now_s: the time it is delivered, s (``SensorReadings.time_s``).
    """
    p, sc, c = k.params, k.scalars, k.counts
    # _gps_body_origin: the current attitude stands for the one at the fix's time.
    q, om, lv = k.quat, k.omega, k.lever
    R = _rotation_rows(q[0], q[1], q[2], q[3])
    lx, ly, lz = _rotate(R, lv[0], lv[1], lv[2])
    wx, wy, wz = om[0], om[1], om[2]
    rvx, rvy, rvz = _rotate(R, wy * lv[2] - wz * lv[1], wz * lv[0] - wx * lv[2], wx * lv[1] - wy * lv[0])
    vx, vy, vz = vel_enu_m_s[0] - rvx, vel_enu_m_s[1] - rvy, vel_enu_m_s[2] - rvz
    z = np.empty(NZ_GPS)
    z[0], z[1], z[2] = antenna_enu_m[0] - lx, antenna_enu_m[1] - ly, antenna_enu_m[2] - lz
    z[3], z[4], z[5] = vx, vy, vz

    x, P, work, r_gps = k.x, k.P, k.work, k.r_gps
    hist_t, hist_kind, hist_payload, hist_x, hist_P = k.hist_t, k.hist_kind, k.hist_payload, k.hist_x, k.hist_P
    cap = hist_t.shape[0]
    head = c[C_HIST_HEAD]
    n = c[C_HIST_LEN]
    t = time_valid_s
    if t >= hist_t[(head + n - 1) % cap]:
        _kf_gps(x, P, work, r_gps, z)
        _kf_record(hist_t, hist_kind, hist_payload, hist_x, hist_P, c, x, P, t - p[P_HISTORY], t, np.int64(KIND_GPS),
                   z[0], z[1], z[2], z[3], z[4], z[5])
    else:
        i = n - 1
        while i >= 0 and hist_t[(head + i) % cap] > t:
            i -= 1
        if i < 0:
            c[C_DROPPED] += 1
        else:
            if n == cap:
                raise BufferOverflowError("compiled estimator: the position filter's history is full "
                                          "(max_rate_hz too low for the sensor rates)")
            # Rewind to the posterior at the fix's time, insert the fix, replay to now.
            j = (head + i) % cap
            for a in range(NX):
                x[a] = hist_x[j, a]
                for b in range(NX):
                    P[a, b] = hist_P[j, a, b]
            _kf_gps(x, P, work, r_gps, z)
            # Make room at i + 1: move the later entries one slot on (their posteriors
            # are rewritten by the replay).
            for m in range(n - 1, i, -1):
                src = (head + m) % cap
                dst = (head + m + 1) % cap
                hist_t[dst] = hist_t[src]
                hist_kind[dst] = hist_kind[src]
                for a in range(PAYLOAD_SIZE):
                    hist_payload[dst, a] = hist_payload[src, a]
            j = (head + i + 1) % cap
            hist_t[j] = t
            hist_kind[j] = np.int64(KIND_GPS)
            for a in range(NZ_GPS):
                hist_payload[j, a] = z[a]
            c[C_HIST_LEN] = n + 1
            for m in range(i + 1, n + 1):
                s = (head + m) % cap
                if m > i + 1:  # PositionFilter._do of the later entries
                    kind = hist_kind[s]
                    if kind == KIND_PREDICT:
                        dt = hist_payload[s, 0]
                        if dt != 0.0:
                            if dt != sc[S_LAST_DT]:
                                _transition(p, sc, c, k.fq_key, k.fq_tr, k.fq_Q, dt)
                            _kf_predict(x, P, k.fq_tr, k.fq_Q, c[C_FQ_CUR], dt, hist_payload[s, 1],
                                        hist_payload[s, 2], hist_payload[s, 3])
                    elif kind == KIND_BARO:
                        _kf_baro(x, P, work, p[P_R_BARO], hist_payload[s, 0])
                    elif kind == KIND_GPS:
                        _kf_gps(x, P, work, r_gps, hist_payload[s])
                    else:  # "init" is only ever a rewind point
                        raise AssertionError("compiled estimator: an 'init' history entry cannot be replayed")
                for a in range(NX):
                    hist_x[s, a] = x[a]
                    for b in range(NX):
                        hist_P[s, a, b] = P[a, b]
            c[C_REPLAYED] += 1
    _tilt_add_fix(p, sc, c, k.imp_t, k.imp_v, k.window_vel, k.g_up, k.tilt_rate, k.tilt_error,
                  time_valid_s, vx, vy, vz, now_s)


@njit(cache=True, error_model="numpy")
def est_publish(k, est_out):
    """The estimate (``NavigationEstimator._publish``) into ``est_out``, float64[EST_SIZE]:
    time of the last IMU sample, position and velocity (the Kalman state), attitude,
    body rates (gyro minus bias)."""
    x, om, q = k.x, k.omega, k.quat
    est_out[EST_T] = k.scalars[S_IMU_T]
    for i in range(3):
        est_out[EST_POS + i] = x[i]
        est_out[EST_VEL + i] = x[3 + i]
        est_out[EST_OMEGA + i] = om[i]
    for i in range(4):
        est_out[EST_QUAT + i] = q[i]


@njit(cache=True, error_model="numpy")
def est_tilt_rate(k, time_s, rate_out):
    """``GpsTiltAiding.correction_rate_world_rad_s(time_s)``: returns ``TILT_*`` and, unless
    TILT_NONE, writes the rate (world axes, rad/s) into ``rate_out`` (3,)."""
    until = k.scalars[S_RATE_UNTIL]
    if time_s > until + k.params[P_TILT_WINDOW]:
        return TILT_NONE
    if time_s > until:
        for i in range(3):
            rate_out[i] = 0.0
        return TILT_ZERO
    for i in range(3):
        rate_out[i] = k.tilt_rate[i]
    return TILT_RATE


# -- the Python side ---------------------------------------------------------------------


def _vec(a, n: int) -> NDArray:
    out = np.array(a, dtype=np.float64)
    if out.shape != (n,):
        raise ValueError(f"expected shape ({n},), got {out.shape}")
    return out


def state_of(est: NDArray) -> VehicleState:
    """The estimate in a published array (``EST_*`` layout) as a :class:`sim.state.VehicleState`."""
    return VehicleState.trusted(float(est[EST_T]), est[EST_POS:EST_POS + 3].copy(), est[EST_VEL:EST_VEL + 3].copy(),
                                est[EST_QUAT:EST_QUAT + 4].copy(), est[EST_OMEGA:EST_OMEGA + 3].copy())


class CompiledEstimator:
    """A compiled copy of an aligned :class:`sim.estimator.NavigationEstimator`.

    Build it with :meth:`from_navigation`; pass :attr:`kernel` to the ``est_*`` njit
    functions from compiled code, or call :meth:`update` with the reference's readings.
    """

    def __init__(self, kernel: EstimatorKernel, enu, max_rate_hz: float) -> None:
        self.kernel = kernel
        self.enu = enu
        self.max_rate_hz = float(max_rate_hz)
        self._est = np.zeros(EST_SIZE)
        est_publish(kernel, self._est)
        self._state = self._state_from_est()
        # Writable contiguous inputs: one compiled signature whatever the readings hold.
        self._in_a = np.zeros(3)
        self._in_b = np.zeros(3)

    @classmethod
    def from_navigation(cls, nav: NavigationEstimator, max_rate_hz: float) -> CompiledEstimator:
        """Copy the complete state of an aligned estimator.

        Args:
            nav: the reference, aligned (its alignment, a stationary start, stays in Python).
            max_rate_hz: the physics rate, Hz: at most one IMU sample, one barometer sample
                and one GPS fix per physics step; sizes the ring buffers.

        Raises:
            ValueError: ``nav`` is not aligned, or ``max_rate_hz`` is not positive.
            BufferOverflowError: its history or impulses already exceed the capacities.
        """
        if not nav.aligned:
            raise ValueError("CompiledEstimator.from_navigation: the estimator is not aligned yet "
                             "(alignment runs in Python)")
        if not (math.isfinite(max_rate_hz) and max_rate_hz > 0.0):
            raise ValueError(f"CompiledEstimator.from_navigation: max_rate_hz must be > 0, got {max_rate_hz!r}")
        # The private attributes of the reference are read here on purpose: this is a
        # copy of its complete state, held equal to it by the tests.
        att, tilt, pos = nav.attitude, nav.tilt_aiding, nav.position
        ac, pc = att.config, pos.config

        params = np.zeros(N_PARAMS)
        params[P_GRAVITY] = att.gravity_m_s2
        params[P_KP_ACCEL] = ac.kp_accel_rad_s
        params[P_KI_ACCEL] = ac.ki_accel_rad_s2
        params[P_KP_ACCEL_AIDED] = ac.kp_accel_aided_rad_s
        params[P_GPS_TILT_GAIN] = tilt.config.gps_tilt_gain
        params[P_TILT_WINDOW] = tilt.config.gps_tilt_window_s
        params[P_KI_GPS] = ac.ki_gps_rad_s2
        params[P_KP_MAG] = ac.kp_mag_rad_s
        params[P_KI_MAG] = ac.ki_mag_rad_s2
        params[P_ACCEL_GATE] = ac.accel_gate_g
        params[P_BIAS_LIMIT] = ac.gyro_bias_limit_rad_s
        params[P_MAG_REF_H0] = att._mag_ref_h0
        params[P_MAG_REF_H1] = att._mag_ref_h1
        params[P_HISTORY] = pc.history_s
        params[P_ACCEL_PSD] = pc.accel_psd_m2_s3
        params[P_ACCEL_BIAS_RW] = pc.accel_bias_rw_m_s2_rts
        params[P_BARO_BIAS_RW] = pc.baro_bias_rw_m_rts
        params[P_SIN_MAX_TILT] = math.sin(GpsTiltAiding.MAX_ERROR_RAD)
        params[P_R_BARO] = pos._r_baro
        params[P_TILT_LATENCY] = tilt.config.gps_tilt_latency_s

        scalars = np.zeros(N_SCALARS)
        counts = np.zeros(N_COUNTS, dtype=np.int64)
        scalars[S_IMU_T] = nav._last_imu_s
        scalars[S_ACCEL_WEIGHT] = att.last_accel_weight
        mag = np.zeros(3)
        if nav._mag is not None:
            mag[:] = nav._mag
            counts[C_HAS_MAG] = 1
        window_vel = np.zeros(3)
        if tilt._window_start is not None:
            scalars[S_WINDOW_T] = tilt._window_start[0]
            window_vel[:] = tilt._window_start[1]
            counts[C_HAS_WINDOW] = 1
        scalars[S_RATE_UNTIL] = tilt._rate_until_s
        scalars[S_KF_T] = pos.time_s
        scalars[S_LAST_DT] = pos._last_dt

        # Tilt aiding's impulses, oldest first from slot 0.
        n_imp = impulse_capacity(tilt.config.gps_tilt_window_s, tilt.config.gps_tilt_latency_s, max_rate_hz)
        if len(tilt._impulses) > n_imp:
            raise BufferOverflowError(f"the reference holds {len(tilt._impulses)} impulses, more than the "
                                      f"capacity {n_imp} for max_rate_hz={max_rate_hz}")
        imp_t = np.zeros(n_imp)
        imp_v = np.zeros((n_imp, 3))
        for i, (t, impulse) in enumerate(tilt._impulses):
            imp_t[i] = t
            imp_v[i] = impulse
        counts[C_IMP_LEN] = len(tilt._impulses)

        # The position filter's history, oldest first from slot 0.
        n_hist = history_capacity(pc.history_s, max_rate_hz)
        if len(pos._history) > n_hist:
            raise BufferOverflowError(f"the reference's history holds {len(pos._history)} entries, more than "
                                      f"the capacity {n_hist} for max_rate_hz={max_rate_hz}")
        hist_t = np.zeros(n_hist)
        hist_kind = np.zeros(n_hist, dtype=np.int64)
        hist_payload = np.zeros((n_hist, PAYLOAD_SIZE))
        hist_x = np.zeros((n_hist, NX))
        hist_P = np.zeros((n_hist, NX, NX))
        for i, e in enumerate(pos._history):
            hist_t[i] = e.time_s
            kind = _KINDS[e.kind]
            hist_kind[i] = kind
            if kind == KIND_PREDICT:
                hist_payload[i, 0] = e.payload[0]
                hist_payload[i, 1:4] = e.payload[1]
            elif kind == KIND_BARO:
                hist_payload[i, 0] = e.payload[0]
            elif kind == KIND_GPS:
                hist_payload[i, :] = e.payload[0]
            hist_x[i] = e.x
            hist_P[i] = e.P
        counts[C_HIST_LEN] = len(pos._history)

        # The transition cache, as built (copied, not rebuilt), and the current transition:
        # a cached one, or one built once the cache was full (in the spare slot).
        fq_key = np.zeros(FQ_CACHE_SIZE)
        fq_tr = np.zeros((FQ_CACHE_SIZE + 1, 3))
        fq_Q = np.zeros((FQ_CACHE_SIZE + 1, NX, NX))
        counts[C_FQ_CUR] = -1
        for i, (key, tr) in enumerate(pos._fq_cache.items()):
            fq_key[i] = key
            fq_tr[i] = tr.pos_vel, tr.pos_acc, tr.vel_acc
            fq_Q[i] = tr.Q
            if tr is pos._last_fq:
                counts[C_FQ_CUR] = i
        counts[C_FQ_LEN] = len(pos._fq_cache)
        if pos._last_fq is not None and counts[C_FQ_CUR] < 0:
            tr = pos._last_fq
            fq_tr[FQ_UNCACHED] = tr.pos_vel, tr.pos_acc, tr.vel_acc
            fq_Q[FQ_UNCACHED] = tr.Q
            counts[C_FQ_CUR] = FQ_UNCACHED
        counts[C_DROPPED] = pos.dropped_fixes

        kernel = EstimatorKernel(
            params=params,
            scalars=scalars,
            counts=counts,
            quat=_vec(att.quat_wxyz, 4),
            bias=_vec(att.gyro_bias_rad_s, 3),
            omega=_vec(nav._omega_body_rad_s, 3),
            mag=mag,
            lever=_vec(nav._lever_body_m, 3),
            g_vec=_vec(nav._g_vec, 3),
            g_up=_vec(tilt._g_up, 3),
            window_vel=window_vel,
            tilt_rate=_vec(tilt._rate_world, 3),
            tilt_error=_vec(tilt.last_error_world_rad, 3),
            x=_vec(pos.x, NX),
            P=np.array(pos.P, dtype=np.float64),
            hist_t=hist_t,
            hist_kind=hist_kind,
            hist_payload=hist_payload,
            hist_x=hist_x,
            hist_P=hist_P,
            imp_t=imp_t,
            imp_v=imp_v,
            fq_key=fq_key,
            fq_tr=fq_tr,
            fq_Q=fq_Q,
            r_gps=_vec(pos._r_gps, NZ_GPS),
            work=np.zeros((2, NX)),
        )
        return cls(kernel, nav.enu, max_rate_hz)

    # -- the reference's interface ---------------------------------------------------------

    def update(self, readings: SensorReadings) -> None:
        """Fuse one physics step's readings in ``NavigationEstimator.update``'s aligned
        order: the magnetometer (held), the IMU, the barometer, the GPS fix; publish when
        the reference does (any of the last three)."""
        k = self.kernel
        if readings.mag is not None:
            self._in_a[:] = readings.mag.mag_body_tesla
            est_set_mag(k, self._in_a)
        if readings.imu is not None:
            imu = readings.imu
            self._in_a[:] = imu.gyro_body_rad_s
            self._in_b[:] = imu.accel_body_m_s2
            est_propagate(k, float(imu.time_s), self._in_a, self._in_b)
        if readings.baro is not None:
            est_baro(k, float(readings.baro.time_s), float(readings.baro.alt_m))
        if readings.gps is not None:
            fix = readings.gps
            self._in_a[:] = self.enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m)
            self._in_b[:] = fix.vel_enu_m_s
            est_gps(k, float(fix.time_s), self._in_a, self._in_b, float(readings.time_s))
        if readings.imu is not None or readings.gps is not None or readings.baro is not None:
            est_publish(k, self._est)
            self._state = self._state_from_est()

    def _state_from_est(self) -> VehicleState:
        return state_of(self._est)

    @property
    def aligned(self) -> bool:
        """Always True: the compiled estimator starts from an aligned one."""
        return True

    @property
    def state(self) -> VehicleState:
        """The latest published estimate."""
        return self._state

    @property
    def gyro_bias_rad_s(self) -> NDArray:
        """Current gyro bias estimate, rad/s, (3,)."""
        return self.kernel.bias.copy()

    @property
    def dropped_fixes(self) -> int:
        """GPS fixes older than the history, dropped (``PositionFilter.dropped_fixes``)."""
        return int(self.kernel.counts[C_DROPPED])

    @property
    def replayed_fixes(self) -> int:
        """Delayed GPS fixes inserted into the history and replayed."""
        return int(self.kernel.counts[C_REPLAYED])

    @property
    def pos_std_m(self) -> NDArray:
        """1-sigma position uncertainty per ENU axis, m, (3,)."""
        return np.sqrt(np.diag(self.kernel.P)[0:3])

    @property
    def last_accel_weight(self) -> float:
        """The accelerometer's tilt weight at the last IMU sample (``MahonyFilter``)."""
        return float(self.kernel.scalars[S_ACCEL_WEIGHT])

    def tilt_rate_world_rad_s(self, time_s: float) -> NDArray | None:
        """``GpsTiltAiding.correction_rate_world_rad_s(time_s)``: None, zeros or the rate."""
        out = np.zeros(3)
        return None if est_tilt_rate(self.kernel, float(time_s), out) == TILT_NONE else out

    @property
    def history_len(self) -> int:
        """Entries in the position filter's history now."""
        return int(self.kernel.counts[C_HIST_LEN])

    @property
    def impulses_len(self) -> int:
        """Specific-force impulses held by the tilt aiding now."""
        return int(self.kernel.counts[C_IMP_LEN])
