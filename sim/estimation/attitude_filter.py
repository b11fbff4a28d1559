"""Attitude from gyro, accelerometer and magnetometer: Mahony's explicit complementary filter.

The gyro is integrated on the quaternion; the accelerometer (the direction of gravity
when the vehicle is not accelerating) corrects roll and pitch, the magnetometer corrects
yaw only, and an integral term learns the gyro bias (Mahony, Hamel and Pflimlin,
"Nonlinear complementary filters on the special orthogonal group", IEEE TAC 53(5), 2008).

A multirotor's accelerometer measures thrust plus drag, which points along gravity only
while the vehicle does not accelerate. The tilt correction is therefore weighted by how
close ``|f|`` is to ``g``: full weight at ``|f| = g``, falling linearly to zero at
``| |f| - g | = accel_gate_g * g``. Accelerating horizontally at ``a`` needs
``|f| = sqrt(g^2 + a^2)``: the gate sees that as well as climbs and descents.

The gate cannot tell a gentle, sustained acceleration from a tilt error (1 m/s^2 moves
``|f|`` by only 0.5 %), so while GPS velocity is available the tilt is also corrected
from it (:class:`GpsTiltAiding`): over a window of about a second, the specific force
integrated in the estimated world frame must equal the GPS velocity change minus gravity
times the window; the rotation between the two is the tilt error, free of the vehicle's
acceleration. This is the GPS acceleration compensation of the DCM filters
(W. Premerlani and P. Bizard, "Direction Cosine Matrix IMU: Theory", 2009; ArduPilot's
DCM). While it runs, the accelerometer's own tilt gain drops to ``kp_accel_aided_rad_s``;
in a GPS outage the filter falls back to the gated accelerometer alone.

The magnetometer correction is projected on the world vertical, so a disturbed or
inclined field cannot tilt the estimate.

One implementation. The per-sample steps (:func:`mahony_update`, :func:`tilt_add_imu`,
:func:`tilt_add_fix`, :func:`tilt_rate`) are functions that numba compiles, over named
records (:data:`MAHONY_DTYPE`, :data:`TILT_DTYPE` and the impulses' ring of
:data:`IMPULSE_DTYPE`), which the classes (:class:`MahonyFilter`, :class:`GpsTiltAiding`)
build; the estimator calls them, in Python or from the compiled flight loop. The vector
algebra is written out on floats (:mod:`core.rotations`: ``rotation_rows``, ``rotate``,
``rotate_back``, ``norm3``): no BLAS call, whose summation order and fused multiply-adds
are the library's choice, and no ``math.hypot`` (:func:`core.pymath.hypot2` is CPython's),
so that the functions give the same bits compiled and uncompiled (``NUMBA_DISABLE_JIT=1``
or ``.py_func``). Divisions follow IEEE (``error_model="numpy"``). Pure numpy and numba:
no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import sim.estimation as estimation
from core import pymath, rotations
from core.jit import njit_cached
from core.pymath import fma, hypot2
from core.rotations import (cross3, norm3, quat_exp, quat_mul, quat_normalised, rotate, rotate_back, rotation_rows,
                            shepperd, w_nonnegative)
from sim.estimation import (BufferOverflowError, RecordHolder, check_config, ring_append, ring_capacity, ring_pop,
                            ring_slot, vec3)

# The kernels compile in core.pymath, core.rotations and the rings' functions
# (sim/estimation/__init__.py): their disk cache depends on those.
_kernel = njit_cached(pymath, rotations, estimation, error_model="numpy")


@dataclass(frozen=True)
class AttitudeFilterConfig:
    """Gains of the Mahony filter.

    Attributes:
        kp_accel_rad_s: tilt correction gain, rad/s per unit error (sin of the angle):
            the inverse of the time constant with which the tilt converges to the
            accelerometer's (0.3 rad/s: about 3 s, long next to a manoeuvre's accelerations,
            short next to the gyro bias drift).
        ki_accel_rad_s2: integral (gyro bias) gain of the tilt error, rad/s^2.
        kp_accel_aided_rad_s: the accelerometer's tilt gain while GPS tilt aiding runs,
            rad/s (small: the GPS correction is the one that is right in manoeuvres).
        gps_tilt_gain: fraction of the measured GPS tilt error corrected over the next
            window (dimensionless; 0.2: a 5 s time constant, which averages the
            window's noise down to 0.1 deg and is well damped with one window of delay).
        gps_tilt_window_s: length of the GPS velocity window, s (1 s: a velocity noise
            of 0.05 m/s per fix maps to 0.4 deg of tilt per window).
        gps_tilt_latency_s: the longest GPS latency the windows allow for, s: the IMU
            impulses are kept for two windows plus this (a window ends at a fix valid
            that long ago). At least the receiver's latency (sim.flight.estimator_config
            sets it so).
        ki_gps_rad_s2: integral (gyro bias) gain of the GPS tilt error, rad/s^2.
        kp_mag_rad_s: yaw correction gain, rad/s per unit error.
        ki_mag_rad_s2: integral gain of the yaw error (the bias about the vertical), rad/s^2.
        accel_gate_g: the tilt correction's weight reaches zero when | |f| - g | exceeds
            this fraction of g (dimensionless).
        gyro_bias_limit_rad_s: bound of the learnt gyro bias per axis, rad/s (10 deg/s,
            ten times the ICM-20602 turn-on tolerance).
    """

    kp_accel_rad_s: float = 0.3
    ki_accel_rad_s2: float = 0.01
    kp_accel_aided_rad_s: float = 0.02
    gps_tilt_gain: float = 0.2
    gps_tilt_window_s: float = 1.0
    gps_tilt_latency_s: float = 0.5
    ki_gps_rad_s2: float = 0.005
    kp_mag_rad_s: float = 0.3
    ki_mag_rad_s2: float = 0.005
    accel_gate_g: float = 0.1
    gyro_bias_limit_rad_s: float = math.radians(10.0)

    def __post_init__(self) -> None:
        check_config(self, _POSITIVE)


# AttitudeFilterConfig's fields that must be > 0 (the others: >= 0).
_POSITIVE = ("accel_gate_g", "gyro_bias_limit_rad_s", "gps_tilt_window_s", "gps_tilt_latency_s")
# Those the Mahony filter's record holds, and the tilt aiding's, under the same names.
_MAHONY_GAINS = ("kp_accel_rad_s", "ki_accel_rad_s2", "kp_accel_aided_rad_s", "ki_gps_rad_s2", "kp_mag_rad_s",
                 "ki_mag_rad_s2", "accel_gate_g", "gyro_bias_limit_rad_s")
_TILT_GAINS = ("gps_tilt_gain", "gps_tilt_window_s", "gps_tilt_latency_s")

# -- the records -------------------------------------------------------------------------

MAHONY_CONFIG_DTYPE = np.dtype([(name, "f8") for name in _MAHONY_GAINS] + [
    ("gravity_m_s2", "f8"),
    ("mag_ref_enu_tesla", "f8", (3,)),  # the Earth's field at the site, ENU, T
    ("mag_ref_h_enu", "f8", (2,)),  # its horizontal direction, east and north (unit)
], align=True)

MAHONY_DTYPE = np.dtype([
    ("config", MAHONY_CONFIG_DTYPE),
    ("quat_wxyz", "f8", (4,)),  # attitude, world (ENU) <- body (FLU)
    ("gyro_bias_rad_s", "f8", (3,)),
    ("last_accel_weight", "f8"),  # the accelerometer's tilt weight at the last sample
], align=True)

# One IMU sample's specific-force impulse R_est f dt, ENU, m/s.
IMPULSE_DTYPE = np.dtype([("time_s", "f8"), ("dv_enu_m_s", "f8", (3,))], align=True)

TILT_CONFIG_DTYPE = np.dtype([(name, "f8") for name in _TILT_GAINS] + [
    ("g_up_m_s2", "f8", (3,)),  # (0, 0, g)
    ("sin_max_error", "f8"),  # sin(GpsTiltAiding.MAX_ERROR_RAD)
], align=True)

TILT_DTYPE = np.dtype([
    ("config", TILT_CONFIG_DTYPE),
    ("has_window", "b1"),  # a window is open (there was a fix)
    ("window_start_s", "f8"),  # its start: a fix's time of validity, s
    ("window_vel_enu_m_s", "f8", (3,)),  # and that fix's velocity, m/s
    ("rate_world_rad_s", "f8", (3,)),  # the correction rate, world axes
    ("rate_until_s", "f8"),  # applied until then, s (-inf: never)
    ("last_error_world_rad", "f8", (3,)),  # the last accepted window's tilt error
    ("accepted", "i8"),  # windows that set a correction rate (diagnostic)
    ("rejected", "i8"),  # windows beyond MAX_ERROR_RAD (diagnostic)
    # The impulses' ring (its entries in their own array): oldest at head, count entries.
    ("capacity", "i8"),
    ("head", "i8"),
    ("count", "i8"),
], align=True)


# -- the alignment's attitude (TRIAD) ---------------------------------------------------

# The alignment's attitude (TRIAD) was computed with numpy: np.linalg.norm (BLAS ddot)
# and a 3x3 matrix product (dgemm), whose OpenBLAS kernels sum the products with fused
# multiply-adds. Written out here with fma, in those kernels' order, the attitude keeps
# its bits (and is now the same on every machine).


@_kernel
def _unit3(x, y, z):
    """``v / |v|``, the norm as ``np.linalg.norm``'s (fma: x x, then + y y, then + z z)."""
    n = math.sqrt(fma(z, z, fma(y, y, x * x)))
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("triad_quat: cannot normalise a zero or non-finite vector")
    return x / n, y / n, z / n


@_kernel
def _unit4(w, x, y, z):
    """``q / |q|``, the norm as ``np.linalg.norm``'s."""
    n = math.sqrt(fma(z, z, fma(y, y, fma(x, x, w * w))))
    return w / n, x / n, y / n, z / n


@_kernel
def _dot3_fma(a0, a1, a2, b0, b1, b2):
    """One element of a 3x3 matrix product as dgemm's kernel sums it."""
    return fma(a2, b2, fma(a1, b1, a0 * b0))


@_kernel
def triad_quat(ax, ay, az, mx, my, mz, rx, ry, rz):
    """Attitude (w x y z, world <- body) from one gravity and one magnetic observation.

    TRIAD with gravity as the primary vector: roll and pitch come from the accelerometer
    alone, yaw from the horizontal part of the field. The matrix ``W B'`` (the world
    triad's columns against the body triad's) is turned into a quaternion by Shepperd's
    method (:func:`core.rotations.shepperd`), normalised as ``np.linalg.norm`` would,
    ``w >= 0``.

    Args:
        ax, ay, az: specific force at rest (points up), body axes, any units.
        mx, my, mz: measured magnetic field, body axes.
        rx, ry, rz: the Earth's field in ENU at the site, same units as ``m``.

    Returns:
        Unit quaternion, four floats.
    """
    b1x, b1y, b1z = _unit3(ax, ay, az)
    b2x, b2y, b2z = _unit3(*cross3(b1x, b1y, b1z, mx, my, mz))
    b3x, b3y, b3z = cross3(b1x, b1y, b1z, b2x, b2y, b2z)
    w2x, w2y, w2z = _unit3(*cross3(0.0, 0.0, 1.0, rx, ry, rz))
    w3x, w3y, w3z = cross3(0.0, 0.0, 1.0, w2x, w2y, w2z)
    # M = W B': M[i, j] = sum_k W[i, k] B[j, k], the columns of W being (e_z, w2, w3)
    # and those of B (b1, b2, b3).
    W0, W1, W2 = (0.0, w2x, w3x), (0.0, w2y, w3y), (1.0, w2z, w3z)
    B0, B1, B2 = (b1x, b2x, b3x), (b1y, b2y, b3y), (b1z, b2z, b3z)
    m00, m01, m02 = _dot3_fma(*W0, *B0), _dot3_fma(*W0, *B1), _dot3_fma(*W0, *B2)
    m10, m11, m12 = _dot3_fma(*W1, *B0), _dot3_fma(*W1, *B1), _dot3_fma(*W1, *B2)
    m20, m21, m22 = _dot3_fma(*W2, *B0), _dot3_fma(*W2, *B1), _dot3_fma(*W2, *B2)
    qw, qx, qy, qz = _unit4(*shepperd(m00, m01, m02, m10, m11, m12, m20, m21, m22))
    return w_nonnegative(qw, qx, qy, qz)


# -- Mahony ------------------------------------------------------------------------------


@_kernel
def mahony_initialise(att, qw, qx, qy, qz, bx, by, bz):
    """Set the attitude (normalised, as ``np.linalg.norm`` does it) and the gyro bias
    (rad/s), for instance after a stationary alignment."""
    q = att.quat_wxyz
    q[0], q[1], q[2], q[3] = _unit4(qw, qx, qy, qz)
    b = att.gyro_bias_rad_s
    b[0], b[1], b[2] = bx, by, bz


@_kernel
def mahony_update(att, wx, wy, wz, ax, ay, az, has_mag, mx, my, mz, aided, rx, ry, rz, dt_s):
    """Advance the attitude by one IMU sample: writes ``att.quat_wxyz``,
    ``att.gyro_bias_rad_s`` and ``att.last_accel_weight``.

    Args:
        att: the filter's record (:data:`MAHONY_DTYPE`).
        wx, wy, wz: measured angular rate, rad/s.
        ax, ay, az: measured specific force, m/s^2.
        has_mag: whether a magnetometer sample is held; mx, my, mz: it, T.
        aided: whether the GPS tilt aiding runs (:func:`tilt_rate`); rx, ry, rz: its
            correction as a rate in world axes, rad/s (zeros between windows). When not
            aided, the accelerometer gain is the unaided one.
        dt_s: time since the previous sample, s.
    """
    c = att.config
    q = att.quat_wxyz
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    R = rotation_rows(qw, qx, qy, qz)
    # R[2, :] = R^T e_z: the estimated world vertical in body axes.
    ux, uy, uz = R[6], R[7], R[8]
    tx = ty = tz = 0.0  # tilt error (accelerometer), body axes
    yx = yy = yz = 0.0  # yaw error (magnetometer), body axes
    gx = gy = gz = 0.0  # tilt error (GPS), body axes
    kp_accel = c.kp_accel_aided_rad_s if aided else c.kp_accel_rad_s
    ki_accel = c.ki_accel_rad_s2 * kp_accel / c.kp_accel_rad_s if c.kp_accel_rad_s > 0.0 else 0.0

    f_norm = norm3(ax, ay, az)
    w = 0.0
    if f_norm > 0.0:  # the gate: max(0, 1 - | |f| - g | / (gate g))
        g = c.gravity_m_s2
        w = pymath.py_max(0.0, 1.0 - abs(f_norm - g) / (c.accel_gate_g * g))
    att.last_accel_weight = w
    if w > 0.0:
        ax, ay, az = ax / f_norm, ay / f_norm, az / f_norm
        # w (a x v_hat) rotates the estimate so that its vertical moves towards the measured one.
        cx, cy, cz = cross3(ax, ay, az, ux, uy, uz)
        tx, ty, tz = w * cx, w * cy, w * cz

    if has_mag:
        m0, m1, _ = rotate(R, mx, my, mz)
        h = hypot2(m0, m1)
        if h > 0.0:
            # Horizontal field direction: estimated vs reference, error about the world
            # vertical only, then into body axes.
            ez_err = (m0 * c.mag_ref_h_enu[1] - m1 * c.mag_ref_h_enu[0]) / h
            yx, yy, yz = ez_err * ux, ez_err * uy, ez_err * uz

    if aided:
        gx, gy, gz = rotate_back(R, rx, ry, rz)

    ki_mag, ki_gps, lim = c.ki_mag_rad_s2, c.ki_gps_rad_s2, c.gyro_bias_limit_rad_s
    b = att.gyro_bias_rad_s
    bx = pymath.py_min(pymath.py_max(b[0] + -(ki_accel * tx + ki_mag * yx + ki_gps * gx) * dt_s, -lim), lim)
    by = pymath.py_min(pymath.py_max(b[1] + -(ki_accel * ty + ki_mag * yy + ki_gps * gy) * dt_s, -lim), lim)
    bz = pymath.py_min(pymath.py_max(b[2] + -(ki_accel * tz + ki_mag * yz + ki_gps * gz) * dt_s, -lim), lim)
    b[0], b[1], b[2] = bx, by, bz
    kp_mag = c.kp_mag_rad_s
    vx = (wx - bx + kp_accel * tx + kp_mag * yx + gx) * dt_s
    vy = (wy - by + kp_accel * ty + kp_mag * yy + gy) * dt_s
    vz = (wz - bz + kp_accel * tz + kp_mag * yz + gz) * dt_s
    # q (x) exp(omega dt): the rate in body axes.
    dw, dx, dy, dz = quat_exp(vx, vy, vz)
    q[0], q[1], q[2], q[3] = quat_normalised(*quat_mul(qw, qx, qy, qz, dw, dx, dy, dz))


# -- GPS tilt aiding ---------------------------------------------------------------------


@_kernel
def tilt_add_imu(tilt, impulses, time_s, fx, fy, fz, dt_s):
    """Record one IMU sample's specific-force impulse ``R_est f dt`` (ENU, m/s), and
    forget those older than two windows plus the GPS latency.

    Args:
        tilt: the aiding's record (:data:`TILT_DTYPE`); impulses: its ring.
        time_s: the sample's time, s.
        fx, fy, fz: the specific force in the estimated world frame, m/s^2.
        dt_s: the IMU period, s.
    """
    slot = ring_append(tilt)
    if slot < 0:
        raise BufferOverflowError("the tilt aiding's impulse buffer is full (max_rate_hz too low for the IMU rate)")
    imp = impulses[slot]
    imp.time_s = time_s
    dv = imp.dv_enu_m_s
    dv[0], dv[1], dv[2] = fx * dt_s, fy * dt_s, fz * dt_s
    horizon = time_s - 2.0 * tilt.config.gps_tilt_window_s - tilt.config.gps_tilt_latency_s
    while tilt.count > 0 and impulses[tilt.head].time_s < horizon:
        ring_pop(tilt)


@_kernel
def _start_window(tilt, time_s, vx, vy, vz):
    tilt.has_window = True
    tilt.window_start_s = time_s
    v = tilt.window_vel_enu_m_s
    v[0], v[1], v[2] = vx, vy, vz


@_kernel
def tilt_add_fix(tilt, impulses, time_s, vx, vy, vz, now_s):
    """Use a GPS velocity (body origin, ENU, m/s) valid at ``time_s``, delivered at
    ``now_s`` (s): close the window that it ends, if about ``gps_tilt_window_s`` long.

    Over the window ``(t0, time_s]``, ``S = sum R_est f dt`` must equal
    ``T = v - v0 + g_up (time_s - t0)``; the horizontal part of ``S x T / (|S| |T|)`` is
    the tilt error, corrected at ``gain error / window`` for the next window. A window
    whose error is beyond ``MAX_ERROR_RAD`` (or NaN) is rejected and keeps its start:
    most likely this fix's velocity glitched, and the next fix closes a longer window
    without it (beyond two windows a new one starts), rather than starting from it.
    """
    c = tilt.config
    window = c.gps_tilt_window_s
    t0 = tilt.window_start_s
    if not tilt.has_window or time_s - t0 > 2.0 * window or time_s <= t0:
        # First fix, or after an outage: start a new window.
        _start_window(tilt, time_s, vx, vy, vz)
        return
    if time_s - t0 + 1e-9 < window:
        return
    # S: the specific force integrated over (t0, time_s], in the order it was recorded.
    s0 = s1 = s2 = 0.0
    for i in range(tilt.count):
        imp = impulses[ring_slot(tilt, i)]
        t = imp.time_s
        if t0 < t <= time_s + 1e-9:
            dv = imp.dv_enu_m_s
            s0 += dv[0]
            s1 += dv[1]
            s2 += dv[2]
    dtw = time_s - t0
    # T: the velocity change minus gravity's over the window.
    v0, g_up = tilt.window_vel_enu_m_s, c.g_up_m_s2
    T0 = vx - v0[0] + g_up[0] * dtw
    T1 = vy - v0[1] + g_up[1] * dtw
    T2 = vz - v0[2] + g_up[2] * dtw
    den = norm3(s0, s1, s2) * norm3(T0, T1, T2)
    if not den > 0.0:
        # No IMU sample in the window (or no velocity change): nothing to compare.
        _start_window(tilt, time_s, vx, vy, vz)
        return
    c0, c1, _ = cross3(s0, s1, s2, T0, T1, T2)
    a0 = c0 / den
    a1 = c1 / den
    # The third component of S x T is replaced by 0: tilt only, yaw is the magnetometer's.
    if not norm3(a0, a1, 0.0) <= c.sin_max_error:  # NaN rejected too
        tilt.rejected += 1
        return
    _start_window(tilt, time_s, vx, vy, vz)
    e = tilt.last_error_world_rad
    e[0], e[1], e[2] = a0, a1, 0.0
    # Spread over the window's own length (the fixes' times apart).
    gain, r = c.gps_tilt_gain, tilt.rate_world_rad_s
    r[0], r[1], r[2] = gain * a0 / dtw, gain * a1 / dtw, gain * 0.0 / dtw
    tilt.rate_until_s = now_s + dtw
    tilt.accepted += 1


@_kernel
def tilt_rate(tilt, time_s):
    """The tilt correction to apply at ``time_s`` (s): ``(aided, rx, ry, rz)``, the rate in
    world axes, rad/s. Not aided when no window closed within the last window's length
    after the correction's end (no GPS: the filter runs unaided); zeros between the end
    of a correction and then."""
    until = tilt.rate_until_s
    if time_s > until + tilt.config.gps_tilt_window_s:
        return False, 0.0, 0.0, 0.0
    if time_s > until:
        return True, 0.0, 0.0, 0.0
    r = tilt.rate_world_rad_s
    return True, r[0], r[1], r[2]


# -- the readable API --------------------------------------------------------------------


class MahonyFilter(RecordHolder):
    """Mahony attitude filter: mutable state (quaternion, gyro bias), constant gains, in
    :attr:`record` (:data:`MAHONY_DTYPE`; its fields read as attributes: ``quat_wxyz``,
    ``gyro_bias_rad_s``, ``last_accel_weight``).

    Args:
        config: gains.
        gravity_m_s2: magnitude of gravity, m/s^2.
        mag_ref_enu_tesla: the Earth's magnetic field at the site in ENU, T, (3,).
    """

    dtype = MAHONY_DTYPE

    def __init__(self, config: AttitudeFilterConfig, gravity_m_s2: float, mag_ref_enu_tesla: ArrayLike) -> None:
        ref = np.asarray(mag_ref_enu_tesla, dtype=float)
        h = math.hypot(ref[0], ref[1])
        if h == 0.0:
            raise ValueError("the reference magnetic field has no horizontal component: yaw is unobservable")
        super().__init__()
        r = self._r
        for name in _MAHONY_GAINS:
            setattr(r.config, name, getattr(config, name))
        r.config.gravity_m_s2 = float(gravity_m_s2)
        r.config.mag_ref_enu_tesla[:] = ref
        r.config.mag_ref_h_enu[:] = ref[0] / h, ref[1] / h
        r.quat_wxyz[0] = 1.0

    def initialise(self, quat_wxyz: ArrayLike, gyro_bias_rad_s: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Set the attitude (w x y z) and the gyro bias (rad/s), for instance after a stationary alignment."""
        mahony_initialise(self._r, *np.asarray(quat_wxyz, dtype=float).tolist(), *vec3(gyro_bias_rad_s))

    def update(
        self,
        gyro_body_rad_s: ArrayLike,
        accel_body_m_s2: ArrayLike,
        mag_body_tesla: ArrayLike | None,
        dt_s: float,
        gps_tilt_rate_world_rad_s: ArrayLike | None = None,
    ) -> NDArray:
        """Advance the attitude by one IMU sample (:func:`mahony_update`: the arguments' units
        and frames) and return it, w x y z, (4,). No magnetometer sample: ``mag_body_tesla``
        None; no GPS tilt aiding: ``gps_tilt_rate_world_rad_s`` None
        (:meth:`GpsTiltAiding.correction_rate_world_rad_s` gives it)."""
        has_mag = mag_body_tesla is not None
        aided = gps_tilt_rate_world_rad_s is not None
        mahony_update(self._r, *vec3(gyro_body_rad_s), *vec3(accel_body_m_s2), has_mag,
                      *(vec3(mag_body_tesla) if has_mag else (0.0, 0.0, 0.0)), aided,
                      *(vec3(gps_tilt_rate_world_rad_s) if aided else (0.0, 0.0, 0.0)), float(dt_s))
        return self.quat_wxyz


class GpsTiltAiding(RecordHolder):
    """Tilt error from GPS velocity: the specific force integrated over windows between
    fixes (:func:`tilt_add_imu`) against the velocity change (:func:`tilt_add_fix`),
    corrected at a constant rate over the next window (:func:`tilt_rate`), on
    :attr:`record` (:data:`TILT_DTYPE`; its fields read as attributes:
    ``last_error_world_rad``, ``window_start_s``, ...) and :attr:`impulses` (the ring of
    :data:`IMPULSE_DTYPE`, oldest at ``head``).

    Args:
        config: the attitude filter's configuration (window, gain, latency).
        gravity_m_s2: magnitude of gravity, m/s^2.
        max_rate_hz: the highest IMU rate, Hz (the physics rate; 500 Hz is the project's
            default): sizes the impulses' ring, which raises
            :class:`sim.estimation.BufferOverflowError` rather than overflow.
    """

    dtype = TILT_DTYPE
    # Beyond this the window is not trusted (a GPS glitch, or a filter far off): 10 deg.
    MAX_ERROR_RAD = math.radians(10.0)

    def __init__(self, config: AttitudeFilterConfig, gravity_m_s2: float, max_rate_hz: float = 500.0) -> None:
        super().__init__()
        r = self._r
        for name in _TILT_GAINS:
            setattr(r.config, name, getattr(config, name))
        r.config.g_up_m_s2[:] = 0.0, 0.0, float(gravity_m_s2)
        r.config.sin_max_error = math.sin(self.MAX_ERROR_RAD)
        r.rate_until_s = -math.inf
        # The IMU samples of two windows and the latency, what tilt_add_imu keeps.
        r.capacity = ring_capacity(2.0 * config.gps_tilt_window_s + config.gps_tilt_latency_s, max_rate_hz)
        self.impulses = np.zeros(r.capacity, IMPULSE_DTYPE).view(np.recarray)

    def add_imu(self, time_s: float, specific_force_world_m_s2: ArrayLike, dt_s: float) -> None:
        """Record one IMU sample's specific-force impulse ``R_est f dt`` (ENU, m/s)."""
        tilt_add_imu(self._r, self.impulses, float(time_s), *vec3(specific_force_world_m_s2), float(dt_s))

    def add_fix(self, time_s: float, vel_enu_m_s: ArrayLike, now_s: float) -> None:
        """Use a GPS velocity (body origin, ENU, m/s) valid at ``time_s``, delivered at ``now_s``."""
        tilt_add_fix(self._r, self.impulses, float(time_s), *vec3(vel_enu_m_s), float(now_s))

    def correction_rate_world_rad_s(self, time_s: float) -> NDArray | None:
        """The tilt correction rate to apply at ``time_s`` (world axes, rad/s), or None
        when no recent window exists (no GPS: the filter runs unaided)."""
        aided, rx, ry, rz = tilt_rate(self._r, float(time_s))
        return np.array([rx, ry, rz]) if aided else None
