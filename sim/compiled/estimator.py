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
argument; :class:`CompiledEstimator` builds it from an aligned reference estimator
(alignment stays in Python) and offers the reference's ``update(readings)`` for tests.

Numerical equivalence. Each formula is written with the reference's operation order on
float64, without fastmath (no contraction into fused multiply-adds, no reassociation).
Where the reference calls BLAS or LAPACK (numpy's ``dot``, ``@``, ``linalg.solve``,
``linalg.norm``), this module calls numba's ``np.dot`` (and dgesv, :func:`_solve`) on
arrays of the same shapes and memory layouts, which go to the same routines (dgemm,
dgemv, ddot, dgesv, with the same transposition flags) of the OpenBLAS that scipy
bundles (numpy bundles its own build: on the machine this was written on, 0.3.31 and
0.3.30, which give the same bits; a future pair may differ by ulps, which the tests'
tolerances allow). Where the reference uses ``math.hypot`` (CPython's own correctly
rounded algorithm, not the C library's), :func:`controllers.compiled.hypot2`, the
controller's port, is used. Divisions follow IEEE (``error_model="numpy"``), as the
reference's numpy arrays do. The one known departure: the transition cache's key
``round(dt, 9)`` is numba's ``rint(dt * 1e9) / 1e9``, which differs from CPython's
correctly rounded decimal rounding only for a ``dt`` within an ulp of a half-nanosecond
boundary (then a transition built for a ``dt`` a nanosecond away is used or not: a
change of order 1e-9 relative in F and Q).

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
from numba import njit, types
from numba.np.linalg import F_INT_nptype, _LAPACK
from numpy.typing import NDArray

import controllers.compiled as compiled_controller
from controllers.compiled import hypot2
from sim.attitude_filter import GpsTiltAiding
from sim.compiled.jit import njit_cached
from sim.estimator import NavigationEstimator
from sim.position_filter import N_STATES
from sim.sensors import SensorReadings
from sim.state import VehicleState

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
N_PARAMS = 18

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
N_COUNTS = 11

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

# PositionFilter._transition's cache holds at most this many transitions.
FQ_CACHE_SIZE = 64

# Ring buffer sizing: GpsTiltAiding.add_imu keeps two windows plus this, s.
IMPULSE_EXTRA_S = 0.5
# History entries per physics step at most: a prediction, a barometer update, a fix.
ENTRIES_PER_STEP = 3
# Margin on the steps a horizon spans (clock rounding, uneven sensor periods).
CAPACITY_MARGIN = 1.25

# numba's binding of LAPACK's dgesv (scipy's), the one behind its np.linalg.solve.
_dgesv = _LAPACK().numba_xgesv(types.float64)
_KIND_DOUBLE = ord("d")  # numba's LAPACK kind code for float64


class BufferOverflowError(RuntimeError):
    """A compiled estimator's ring buffer is full (its ``max_rate_hz`` was too low)."""


class EstimatorKernel(NamedTuple):
    """All parameters and state of a compiled estimator: one argument for the njit functions.

    Scalars are in ``params`` (``P_*``), ``scalars`` (``S_*``) and ``counts`` (``C_*``);
    vectors and matrices in their own arrays, with the reference's shapes (numba's BLAS
    calls need contiguous arrays). Ring buffers are indexed ``(head + i) % capacity``.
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
    zeros3: NDArray  # the zero correction rate (never written), (3,)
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
    fq_F: NDArray  # (64, 8, 8)
    fq_Q: NDArray  # (64, 8, 8)
    last_F: NDArray  # the transition of _last_dt, (8, 8)
    last_Q: NDArray  # (8, 8)
    H_gps: NDArray  # (6, 8)
    R_gps: NDArray  # (6, 6)
    H_baro: NDArray  # (1, 8)
    R_baro: NDArray  # (1, 1)
    eye: NDArray  # identity, (8, 8)
    rot: NDArray  # scratch: rotation matrix, (3, 3)
    vec3: NDArray  # scratch: 3-vectors, (4, 3)
    mat8: NDArray  # scratch: 8x8 products, (2, 8, 8)


def history_capacity(history_s: float, max_rate_hz: float) -> int:
    """Entries the position filter's history can hold: the horizon's physics steps (with
    margin) times the entries per step, plus the rewind point and a delayed insertion."""
    steps = math.ceil(history_s * max_rate_hz * CAPACITY_MARGIN) + 2
    return ENTRIES_PER_STEP * steps + 2


def impulse_capacity(window_s: float, max_rate_hz: float) -> int:
    """Impulses the tilt aiding can hold: ``2 window + 0.5 s`` of IMU samples at most
    ``max_rate_hz``, with margin."""
    return math.ceil((2.0 * window_s + IMPULSE_EXTRA_S) * max_rate_hz * CAPACITY_MARGIN) + 2


# -- small numerical helpers --------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _copy(dst, src):
    """``dst[:] = src`` for 1-d arrays of the same length (a loop: slice assignment
    costs numba seconds of compilation for its shape checks)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@njit(cache=True, error_model="numpy")
def _copy2(dst, src):
    """``dst[:, :] = src`` for 2-d arrays of the same shape."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@njit(cache=True, error_model="numpy")
def _rotmat(q, R):
    """``sim.rotations.quat_to_rotmat(q)`` into ``R`` (3, 3), element by element."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


# -- attitude: GpsTiltAiding ---------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _tilt_rate_mode(k, time_s):
    """``GpsTiltAiding.correction_rate_world_rad_s(time_s)`` as ``TILT_*`` (the rate
    itself is ``k.tilt_rate`` for TILT_RATE, ``k.zeros3`` for TILT_ZERO)."""
    until = k.scalars[S_RATE_UNTIL]
    if time_s > until + k.params[P_TILT_WINDOW]:
        return TILT_NONE
    if time_s > until:
        return TILT_ZERO
    return TILT_RATE


@njit(cache=True, error_model="numpy")
def _tilt_add_imu(k, time_s, f_world, dt_s):
    """``GpsTiltAiding.add_imu``: record ``f_world dt`` (ENU, m/s), forget the old ones."""
    c = k.counts
    cap = k.imp_t.shape[0]
    n = c[C_IMP_LEN]
    if n == cap:
        raise BufferOverflowError("compiled estimator: the tilt aiding's impulse buffer is full "
                                  "(max_rate_hz too low for the IMU rate)")
    j = (c[C_IMP_HEAD] + n) % cap
    k.imp_t[j] = time_s
    for i in range(3):
        k.imp_v[j, i] = f_world[i] * dt_s
    n += 1
    horizon = time_s - 2.0 * k.params[P_TILT_WINDOW] - 0.5
    head = c[C_IMP_HEAD]
    while n > 0 and k.imp_t[head] < horizon:
        head = (head + 1) % cap
        n -= 1
    c[C_IMP_HEAD] = head
    c[C_IMP_LEN] = n


@njit(cache=True, error_model="numpy")
def _tilt_add_fix(k, time_s, vel, now_s):
    """``GpsTiltAiding.add_fix``: a GPS velocity (body origin, ENU, m/s, (3,)) valid at
    ``time_s``, delivered at ``now_s``."""
    p, sc, c = k.params, k.scalars, k.counts
    window = p[P_TILT_WINDOW]
    t0 = sc[S_WINDOW_T]
    if c[C_HAS_WINDOW] == 0 or time_s - t0 > 2.0 * window or time_s <= t0:
        # First fix, or after an outage: start a new window.
        sc[S_WINDOW_T] = time_s
        _copy(k.window_vel, vel)
        c[C_HAS_WINDOW] = 1
        return
    if time_s - t0 + 1e-9 < window:
        return
    # S: the specific force integrated over (t0, time_s], in the order it was recorded.
    S = np.zeros(3)
    cap = k.imp_t.shape[0]
    head = c[C_IMP_HEAD]
    for i in range(c[C_IMP_LEN]):
        j = (head + i) % cap
        t = k.imp_t[j]
        if t0 < t <= time_s + 1e-9:
            S[0] += k.imp_v[j, 0]
            S[1] += k.imp_v[j, 1]
            S[2] += k.imp_v[j, 2]
    T = np.empty(3)
    dtw = time_s - t0
    for i in range(3):
        T[i] = vel[i] - k.window_vel[i] + k.g_up[i] * dtw
    sc[S_WINDOW_T] = time_s
    _copy(k.window_vel, vel)
    # np.linalg.norm of a float vector is sqrt(dot(x, x)).
    den = math.sqrt(np.dot(S, S)) * math.sqrt(np.dot(T, T))
    if not den > 0.0:
        return  # no IMU sample in the window (or no velocity change): nothing to compare
    axis = np.empty(3)
    axis[0] = (S[1] * T[2] - S[2] * T[1]) / den
    axis[1] = (S[2] * T[0] - S[0] * T[2]) / den
    axis[2] = 0.0  # tilt only: yaw is the magnetometer's (written after the cross product)
    if not math.sqrt(np.dot(axis, axis)) <= p[P_SIN_MAX_TILT]:  # NaN rejected too
        c[C_TILT_REJECTED] += 1
        return
    _copy(k.tilt_error, axis)
    gain = p[P_GPS_TILT_GAIN]
    for i in range(3):
        k.tilt_rate[i] = gain * axis[i] / window
    sc[S_RATE_UNTIL] = now_s + window
    c[C_TILT_ACCEPTED] += 1


# -- attitude: MahonyFilter.update -------------------------------------------------------


@njit_cached(compiled_controller, error_model="numpy")  # compiles in controllers.compiled.hypot2
def _mahony_update(k, gyro, accel, dt_s, tilt_mode):
    """``MahonyFilter.update`` with the held magnetometer sample and the tilt aiding's
    rate (``tilt_mode``, TILT_*): writes ``k.quat``, ``k.bias`` and the accel weight."""
    p = k.params
    q = k.quat
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    R = k.rot
    _rotmat(q, R)
    # R[2, :] = R^T e_z: the estimated world vertical in body axes.
    ux = 2.0 * (qx * qz - qw * qy)
    uy = 2.0 * (qy * qz + qw * qx)
    uz = 1.0 - 2.0 * (qx * qx + qy * qy)
    tx = ty = tz = 0.0  # tilt error (accelerometer), body axes
    yx = yy = yz = 0.0  # yaw error (magnetometer), body axes
    gx = gy = gz = 0.0  # tilt error (GPS), body axes
    kp_accel = p[P_KP_ACCEL] if tilt_mode == TILT_NONE else p[P_KP_ACCEL_AIDED]
    ki_accel = p[P_KI_ACCEL] * kp_accel / p[P_KP_ACCEL] if p[P_KP_ACCEL] > 0.0 else 0.0

    f_norm = math.sqrt(np.dot(accel, accel))
    w = 0.0
    if f_norm > 0.0:  # sim.attitude_filter.accel_weight: max(0, 1 - | |f| - g | / (gate g))
        g = p[P_GRAVITY]
        v = 1.0 - abs(f_norm - g) / (p[P_ACCEL_GATE] * g)
        w = v if v > 0.0 else 0.0
    k.scalars[S_ACCEL_WEIGHT] = w
    if w > 0.0:
        ax, ay, az = accel[0] / f_norm, accel[1] / f_norm, accel[2] / f_norm
        tx, ty, tz = w * (ay * uz - az * uy), w * (az * ux - ax * uz), w * (ax * uy - ay * ux)

    if k.counts[C_HAS_MAG] != 0:
        m = k.vec3[1]
        np.dot(R, k.mag, m)
        h = hypot2(m[0], m[1])
        if h > 0.0:
            # Horizontal field direction: estimated vs reference, error about the world
            # vertical only, then into body axes.
            ez_err = (m[0] * p[P_MAG_REF_H1] - m[1] * p[P_MAG_REF_H0]) / h
            yx, yy, yz = ez_err * ux, ez_err * uy, ez_err * uz

    if tilt_mode != TILT_NONE:
        gb = k.vec3[2]
        np.dot(R.T, k.tilt_rate if tilt_mode == TILT_RATE else k.zeros3, gb)
        gx, gy, gz = gb[0], gb[1], gb[2]

    ki_mag, ki_gps, lim = p[P_KI_MAG], p[P_KI_GPS], p[P_BIAS_LIMIT]
    b = k.bias
    bx = b[0] + -(ki_accel * tx + ki_mag * yx + ki_gps * gx) * dt_s
    by = b[1] + -(ki_accel * ty + ki_mag * yy + ki_gps * gy) * dt_s
    bz = b[2] + -(ki_accel * tz + ki_mag * yz + ki_gps * gz) * dt_s
    # min(max(b, -lim), lim), with Python's choice of operand on ties.
    bx = -lim if -lim > bx else bx
    bx = lim if lim < bx else bx
    by = -lim if -lim > by else by
    by = lim if lim < by else by
    bz = -lim if -lim > bz else bz
    bz = lim if lim < bz else bz
    b[0], b[1], b[2] = bx, by, bz
    kp_mag = p[P_KP_MAG]
    rv = k.vec3[3]
    rv[0] = (gyro[0] - bx + kp_accel * tx + kp_mag * yx + gx) * dt_s
    rv[1] = (gyro[1] - by + kp_accel * ty + kp_mag * yy + gy) * dt_s
    rv[2] = (gyro[2] - bz + kp_accel * tz + kp_mag * yz + gz) * dt_s
    vx, vy, vz = rv[0], rv[1], rv[2]
    # q (x) quat_from_rotvec(omega dt), written out.
    angle = math.sqrt(np.dot(rv, rv))
    if angle < 1e-12:
        dw, dx, dy, dz = 1.0 - angle * angle / 8.0, 0.5 * vx, 0.5 * vy, 0.5 * vz
    else:
        sa = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), sa * vx, sa * vy, sa * vz
    q[0] = qw * dw - qx * dx - qy * dy - qz * dz
    q[1] = qw * dx + qx * dw + qy * dz - qz * dy
    q[2] = qw * dy - qx * dz + qy * dw + qz * dx
    q[3] = qw * dz + qx * dy - qy * dx + qz * dw
    n = math.sqrt(np.dot(q, q))
    for i in range(4):
        q[i] = q[i] / n


# -- position: PositionFilter ------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _transition(k, dt):
    """``PositionFilter._transition(dt)`` into ``k.last_F``, ``k.last_Q``, with the
    reference's cache: the first ``dt`` that rounds to a key builds the key's F and Q."""
    sc, c = k.scalars, k.counts
    if dt == sc[S_LAST_DT]:
        return  # the IMU period, nearly always
    key = round(dt, 9)
    for i in range(c[C_FQ_LEN]):
        if k.fq_key[i] == key:
            sc[S_LAST_DT] = dt
            _copy2(k.last_F, k.fq_F[i])
            _copy2(k.last_Q, k.fq_Q[i])
            return
    p = k.params
    F = k.last_F
    _copy2(F, k.eye)
    for i in range(3):
        F[i, 3 + i] = dt * 1.0
    F[2, 6] = -0.5 * dt * dt
    F[5, 6] = -dt
    q = p[P_ACCEL_PSD]
    Q = k.last_Q
    for i in range(N_STATES):
        for j in range(N_STATES):
            Q[i, j] = 0.0
    for i in range(3):
        Q[i, i] = q * dt ** 3.0 / 3.0  # dt**3: C pow, as CPython's float power
        Q[i, 3 + i] = Q[3 + i, i] = q * dt ** 2.0 / 2.0
        Q[3 + i, 3 + i] = q * dt
    Q[6, 6] = p[P_ACCEL_BIAS_RW] ** 2.0 * dt
    Q[7, 7] = p[P_BARO_BIAS_RW] ** 2.0 * dt
    n = c[C_FQ_LEN]
    if n < FQ_CACHE_SIZE:
        k.fq_key[n] = key
        _copy2(k.fq_F[n], F)
        _copy2(k.fq_Q[n], Q)
        c[C_FQ_LEN] = n + 1
    sc[S_LAST_DT] = dt


@njit(cache=True, error_model="numpy")
def _kf_predict(k, dt, accel):
    """``PositionFilter._predict(dt, accel_world)`` (accel = R f + g_vec, m/s^2)."""
    if dt == 0.0:
        return
    x = k.x
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    ax, ay, az = accel[0], accel[1], accel[2]
    az -= x[6]
    x[0] = px + (vx * dt + 0.5 * ax * dt * dt)
    x[1] = py + (vy * dt + 0.5 * ay * dt * dt)
    x[2] = pz + (vz * dt + 0.5 * az * dt * dt)
    x[3] = vx + ax * dt
    x[4] = vy + ay * dt
    x[5] = vz + az * dt
    _transition(k, dt)
    FP = k.mat8[0]
    FPFt = k.mat8[1]
    np.dot(k.last_F, k.P, FP)
    np.dot(FP, k.last_F.T, FPFt)
    P = k.P
    for i in range(N_STATES):
        for j in range(N_STATES):
            P[i, j] = FPFt[i, j] + k.last_Q[i, j]


@njit(cache=True, error_model="numpy")
def _solve(A, B):
    """``np.linalg.solve(A, B)`` for ``A`` (n, n) and ``B`` (n, m): LAPACK's dgesv on
    Fortran-ordered copies, the call numpy's and numba's ``solve`` make; the solution
    (n, m) returned C-ordered, as numpy returns it.

    numba's own ``np.linalg.solve`` makes the same call but compiles about ten seconds
    longer (its slice copies format shape errors; its finiteness checks raise where
    numpy would return NaN): this calls numba's binding of dgesv directly.

    Raises:
        numpy.linalg.LinAlgError: ``A`` is singular.
    """
    n, m = B.shape
    a = np.empty((n, n)).T  # Fortran order
    b = np.empty((m, n)).T
    for j in range(n):
        for i in range(n):
            a[i, j] = A[i, j]
    for j in range(m):
        for i in range(n):
            b[i, j] = B[i, j]
    ipiv = np.empty(n, dtype=F_INT_nptype)
    info = _dgesv(_KIND_DOUBLE, n, m, a.ctypes, n, ipiv.ctypes, b.ctypes, n)
    if info < 0:
        raise ValueError("dgesv: illegal argument")
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            out[i, j] = b[i, j]
    return out


@njit(cache=True, error_model="numpy")
def _kf_update(k, z, H, R):
    """``PositionFilter._update``: Kalman gain by a linear solve, Joseph-form covariance.

    The products keep the reference's shapes and memory layouts (``K``, the transpose of
    a C-ordered solution, is Fortran-ordered as in numpy), so that each goes to the same
    BLAS routine, with the same transposition flags, as numpy's.
    """
    P = k.P
    x = k.x
    PHt = np.dot(P, H.T)
    S = np.dot(H, PHt) + R
    K = _solve(S, PHt.T).T
    x_new = x + np.dot(K, z - np.dot(H, x))
    I_KH = k.eye - np.dot(K, H)
    P_new = np.dot(np.dot(I_KH, P), I_KH.T) + np.dot(np.dot(K, R), K.T)
    _copy(x, x_new)
    _copy2(P, P_new)


@njit(cache=True, error_model="numpy")
def _kf_do(k, kind, payload):
    """``PositionFilter._do``: apply one history step to ``k.x``, ``k.P``."""
    if kind == KIND_PREDICT:
        _kf_predict(k, payload[0], payload[1:4])
    elif kind == KIND_BARO:
        z = np.empty(1)
        z[0] = payload[0]
        _kf_update(k, z, k.H_baro, k.R_baro)
    elif kind == KIND_GPS:
        _kf_update(k, payload.copy(), k.H_gps, k.R_gps)
    else:  # "init" is only ever a rewind point
        raise AssertionError("compiled estimator: an 'init' history entry cannot be replayed")


@njit(cache=True, error_model="numpy")
def _hist_slot(k, i):
    """Ring index of the history's ``i``-th entry (0: the oldest)."""
    return (k.counts[C_HIST_HEAD] + i) % k.hist_t.shape[0]


@njit(cache=True, error_model="numpy")
def _hist_store(k, j, time_s, kind, payload):
    """Write one entry (time, kind, payload and the current posterior) into slot ``j``."""
    k.hist_t[j] = time_s
    k.hist_kind[j] = kind
    _copy(k.hist_payload[j], payload)
    _copy(k.hist_x[j], k.x)
    _copy2(k.hist_P[j], k.P)


@njit(cache=True, error_model="numpy")
def _kf_record(k, time_s, kind, payload):
    """``PositionFilter._record``: append, then keep one entry at or before the horizon."""
    c = k.counts
    cap = k.hist_t.shape[0]
    n = c[C_HIST_LEN]
    if n == cap:
        raise BufferOverflowError("compiled estimator: the position filter's history is full "
                                  "(max_rate_hz too low for the sensor rates)")
    _hist_store(k, _hist_slot(k, n), time_s, kind, payload)
    n += 1
    horizon = time_s - k.params[P_HISTORY]
    drop = 0
    while drop + 1 < n and k.hist_t[_hist_slot(k, drop + 1)] <= horizon:
        drop += 1
    c[C_HIST_HEAD] = (c[C_HIST_HEAD] + drop) % cap
    c[C_HIST_LEN] = n - drop


@njit(cache=True, error_model="numpy")
def _kf_update_gps(k, time_s, z):
    """``PositionFilter.update_gps``: a fix ``z`` (body origin position, m, and velocity,
    m/s, ENU, (6,)) valid at ``time_s``, maybe in the past: rewind, insert, replay; a
    fix older than the history is dropped and counted."""
    c = k.counts
    n = c[C_HIST_LEN]
    if time_s >= k.hist_t[_hist_slot(k, n - 1)]:
        _kf_update(k, z, k.H_gps, k.R_gps)
        _kf_record(k, time_s, np.int64(KIND_GPS), z)
        return
    i = n - 1
    while i >= 0 and k.hist_t[_hist_slot(k, i)] > time_s:
        i -= 1
    if i < 0:
        c[C_DROPPED] += 1
        return
    cap = k.hist_t.shape[0]
    if n == cap:
        raise BufferOverflowError("compiled estimator: the position filter's history is full "
                                  "(max_rate_hz too low for the sensor rates)")
    # Rewind to the posterior at the fix's time, insert the fix, replay to now.
    j = _hist_slot(k, i)
    _copy(k.x, k.hist_x[j])
    _copy2(k.P, k.hist_P[j])
    _kf_update(k, z, k.H_gps, k.R_gps)
    # Make room at i + 1: move the later entries one slot on (their posteriors are
    # rewritten by the replay).
    for m in range(n - 1, i, -1):
        src = _hist_slot(k, m)
        dst = _hist_slot(k, m + 1)
        k.hist_t[dst] = k.hist_t[src]
        k.hist_kind[dst] = k.hist_kind[src]
        _copy(k.hist_payload[dst], k.hist_payload[src])
    _hist_store(k, _hist_slot(k, i + 1), time_s, np.int64(KIND_GPS), z)
    c[C_HIST_LEN] = n + 1
    for m in range(i + 2, n + 1):
        s = _hist_slot(k, m)
        _kf_do(k, k.hist_kind[s], k.hist_payload[s])
        _copy(k.hist_x[s], k.x)
        _copy2(k.hist_P[s], k.P)
    c[C_REPLAYED] += 1


# -- the estimator's steps (the API a fused loop calls) ----------------------------------


@njit(cache=True, error_model="numpy")
def est_set_mag(k, mag_body_tesla):
    """Hold the latest magnetometer sample (body axes, T, (3,)) for the attitude filter."""
    _copy(k.mag, mag_body_tesla)
    k.counts[C_HAS_MAG] = 1


@njit_cached(compiled_controller, error_model="numpy")  # through _mahony_update
def est_propagate(k, time_s, gyro_body_rad_s, accel_body_m_s2):
    """One IMU sample (``NavigationEstimator._propagate``): the attitude update, then the
    position prediction with the specific force rotated into ENU.

    Args:
        k: the kernel (:attr:`CompiledEstimator.kernel`).
        time_s: sample time, s.
        gyro_body_rad_s: measured angular rate, rad/s, (3,).
        accel_body_m_s2: measured specific force, m/s^2, (3,).
    """
    sc = k.scalars
    # Contiguous copies of the inputs (any layout may be passed).
    gyro = np.empty(3)
    accel = np.empty(3)
    _copy(gyro, gyro_body_rad_s)
    _copy(accel, accel_body_m_s2)
    dt = time_s - sc[S_IMU_T]
    sc[S_IMU_T] = time_s
    mode = _tilt_rate_mode(k, time_s)
    _mahony_update(k, gyro, accel, dt, mode)
    for i in range(3):
        k.omega[i] = gyro[i] - k.bias[i]
    R = k.rot
    _rotmat(k.quat, R)
    f_world = k.vec3[0]
    np.dot(R, accel, f_world)  # R f (np.dot: the same BLAS product as the reference's)
    _tilt_add_imu(k, time_s, f_world, dt)
    # PositionFilter.predict(time_s, f_world + g_vec)
    kf_dt = time_s - sc[S_KF_T]
    if kf_dt < 0.0:
        raise ValueError("PositionFilter.predict: time goes back")
    payload = np.zeros(PAYLOAD_SIZE)
    payload[0] = kf_dt
    for i in range(3):
        payload[1 + i] = f_world[i] + k.g_vec[i]
    _kf_predict(k, kf_dt, payload[1:4])
    sc[S_KF_T] = time_s
    _kf_record(k, time_s, np.int64(KIND_PREDICT), payload)


@njit(cache=True, error_model="numpy")
def est_baro(k, time_s, alt_m):
    """One barometric altitude above the home point, m, taken at ``time_s``
    (``PositionFilter.update_baro``)."""
    payload = np.zeros(PAYLOAD_SIZE)
    payload[0] = alt_m
    _kf_do(k, np.int64(KIND_BARO), payload)
    _kf_record(k, time_s, np.int64(KIND_BARO), payload)


@njit(cache=True, error_model="numpy")
def est_gps(k, time_valid_s, antenna_enu_m, vel_enu_m_s, now_s):
    """One GPS fix (the aligned GPS branch of ``NavigationEstimator.update``).

    Args:
        k: the kernel.
        time_valid_s: the fix's time of validity, s (in the past: it is replayed).
        antenna_enu_m: the antenna's position, ENU, m, (3,) (``LocalENU.to_enu`` of the
            fix's longitude, latitude and height, done by the caller).
        vel_enu_m_s: the antenna's velocity, ENU, m/s, (3,).
        now_s: the time it is delivered, s (``SensorReadings.time_s``).
    """
    # _gps_body_origin: the current attitude stands for the one at the fix's time.
    R = k.rot
    _rotmat(k.quat, R)
    lever_world = k.vec3[0]
    np.dot(R, k.lever, lever_world)
    om, lv = k.omega, k.lever
    cr = np.empty(3)  # cross3(omega, lever)
    cr[0] = om[1] * lv[2] - om[2] * lv[1]
    cr[1] = om[2] * lv[0] - om[0] * lv[2]
    cr[2] = om[0] * lv[1] - om[1] * lv[0]
    rot_vel = k.vec3[1]
    np.dot(R, cr, rot_vel)
    z = np.empty(6)
    vel = np.empty(3)
    for i in range(3):
        z[i] = antenna_enu_m[i] - lever_world[i]
        vel[i] = vel_enu_m_s[i] - rot_vel[i]
        z[3 + i] = vel[i]
    _kf_update_gps(k, time_valid_s, z)
    _tilt_add_fix(k, time_valid_s, vel, now_s)


@njit(cache=True, error_model="numpy")
def est_publish(k, est_out):
    """The estimate (``NavigationEstimator._publish``) into ``est_out``, float64[EST_SIZE]:
    time of the last IMU sample, position and velocity (the Kalman state), attitude,
    body rates (gyro minus bias)."""
    est_out[EST_T] = k.scalars[S_IMU_T]
    for i in range(3):
        est_out[EST_POS + i] = k.x[i]
        est_out[EST_VEL + i] = k.x[3 + i]
        est_out[EST_OMEGA + i] = k.omega[i]
    for i in range(4):
        est_out[EST_QUAT + i] = k.quat[i]


@njit(cache=True, error_model="numpy")
def est_tilt_rate(k, time_s, rate_out):
    """``GpsTiltAiding.correction_rate_world_rad_s(time_s)``: returns ``TILT_*`` and, unless
    TILT_NONE, writes the rate (world axes, rad/s) into ``rate_out`` (3,)."""
    mode = _tilt_rate_mode(k, time_s)
    if mode == TILT_RATE:
        _copy(rate_out, k.tilt_rate)
    elif mode == TILT_ZERO:
        _copy(rate_out, k.zeros3)
    return mode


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
        n_imp = impulse_capacity(tilt.config.gps_tilt_window_s, max_rate_hz)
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
        hist_x = np.zeros((n_hist, N_STATES))
        hist_P = np.zeros((n_hist, N_STATES, N_STATES))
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

        # The transition cache, as built (F and Q copied, not rebuilt).
        fq_key = np.zeros(FQ_CACHE_SIZE)
        fq_F = np.zeros((FQ_CACHE_SIZE, N_STATES, N_STATES))
        fq_Q = np.zeros((FQ_CACHE_SIZE, N_STATES, N_STATES))
        for i, (key, (F, Q)) in enumerate(pos._fq_cache.items()):
            fq_key[i], fq_F[i], fq_Q[i] = key, F, Q
        counts[C_FQ_LEN] = len(pos._fq_cache)
        last_F = np.zeros((N_STATES, N_STATES))
        last_Q = np.zeros((N_STATES, N_STATES))
        if pos._last_fq is not None:
            last_F[:], last_Q[:] = pos._last_fq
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
            zeros3=np.zeros(3),
            x=_vec(pos.x, N_STATES),
            P=np.array(pos.P, dtype=np.float64),
            hist_t=hist_t,
            hist_kind=hist_kind,
            hist_payload=hist_payload,
            hist_x=hist_x,
            hist_P=hist_P,
            imp_t=imp_t,
            imp_v=imp_v,
            fq_key=fq_key,
            fq_F=fq_F,
            fq_Q=fq_Q,
            last_F=last_F,
            last_Q=last_Q,
            H_gps=np.array(pos._H_gps, dtype=np.float64),
            R_gps=np.array(pos._R_gps, dtype=np.float64),
            H_baro=np.array(pos._H_baro, dtype=np.float64),
            R_baro=np.array(pos._R_baro, dtype=np.float64),
            eye=np.eye(N_STATES),
            rot=np.zeros((3, 3)),
            vec3=np.zeros((4, 3)),
            mat8=np.zeros((2, N_STATES, N_STATES)),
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
