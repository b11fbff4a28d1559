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

The per-sample vector algebra (rotations, norms, the quaternion product) is written out
on Python floats (:func:`rotation_rows`, :func:`rotate`, :func:`rotate_back`,
:func:`norm3`): no BLAS call, whose summation order and fused multiply-adds are the
library's choice, so that the compiled twin (:mod:`sim.compiled.estimator`) can repeat
each operation and get the same bits; and numpy's per-call cost (~1 us on a 3-vector) is
many times this arithmetic's. Pure numpy: no MuJoCo.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sim.rotations import cross3, rotmat_to_quat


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
        for name in (
            "kp_accel_rad_s", "ki_accel_rad_s2", "kp_accel_aided_rad_s", "gps_tilt_gain",
            "ki_gps_rad_s2", "kp_mag_rad_s", "ki_mag_rad_s2",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"AttitudeFilterConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("accel_gate_g", "gyro_bias_limit_rad_s", "gps_tilt_window_s", "gps_tilt_latency_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"AttitudeFilterConfig.{name} must be > 0, got {getattr(self, name)}")


def accel_weight(specific_force_norm_m_s2: float, gravity_m_s2: float, gate_g: float) -> float:
    """Weight in [0, 1] of the accelerometer's tilt correction (1 at |f| = g)."""
    return max(0.0, 1.0 - abs(specific_force_norm_m_s2 - gravity_m_s2) / (gate_g * gravity_m_s2))


def triad_attitude(accel_body: ArrayLike, mag_body: ArrayLike, mag_ref_enu: ArrayLike) -> NDArray:
    """Attitude (w x y z, world <- body) from one gravity and one magnetic observation.

    TRIAD with gravity as the primary vector: roll and pitch come from the accelerometer
    alone, yaw from the horizontal part of the field.

    Args:
        accel_body: specific force at rest (points up), body axes, any units, (3,).
        mag_body: measured magnetic field, body axes, (3,).
        mag_ref_enu: the Earth's field in ENU at the site, same units as ``mag_body``, (3,).

    Returns:
        Unit quaternion, (4,).
    """
    b1 = _unit(accel_body)
    b2 = _unit(cross3(b1, mag_body))
    w1 = np.array([0.0, 0.0, 1.0])
    w2 = _unit(cross3(w1, mag_ref_enu))
    B = np.column_stack([b1, b2, cross3(b1, b2)])
    W = np.column_stack([w1, w2, cross3(w1, w2)])
    return rotmat_to_quat(W @ B.T)


def rotation_rows(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """The rotation matrix ``R`` (world <- body) of a unit quaternion, row by row: nine
    floats ``(R00, R01, R02, R10, ..., R22)``, the elements of
    :func:`sim.rotations.quat_to_rotmat` by the same operations."""
    return (
        1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
        2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
        2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy),
    )


def rotate(R: tuple[float, ...], x: float, y: float, z: float) -> tuple[float, float, float]:
    """``R v`` for ``R`` from :func:`rotation_rows` (body to world): each row's three
    products summed left to right."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z


def rotate_back(R: tuple[float, ...], x: float, y: float, z: float) -> tuple[float, float, float]:
    """``R' v`` for ``R`` from :func:`rotation_rows` (world to body): each column's three
    products summed top to bottom."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z


def norm3(x: float, y: float, z: float) -> float:
    """Euclidean norm of ``(x, y, z)``: the squares summed left to right, then the
    (correctly rounded) square root."""
    return math.sqrt(x * x + y * y + z * z)


def _unit(v: ArrayLike) -> NDArray:
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"cannot normalise {v}")
    return v / n


class MahonyFilter:
    """Mahony attitude filter: mutable state (quaternion, gyro bias), constant gains.

    Args:
        config: gains.
        gravity_m_s2: magnitude of gravity, m/s^2.
        mag_ref_enu_tesla: the Earth's magnetic field at the site in ENU, T, (3,).
    """

    def __init__(
        self, config: AttitudeFilterConfig, gravity_m_s2: float, mag_ref_enu_tesla: ArrayLike
    ) -> None:
        self.config = config
        self.gravity_m_s2 = float(gravity_m_s2)
        ref = np.asarray(mag_ref_enu_tesla, dtype=float)
        h = math.hypot(ref[0], ref[1])
        if h == 0.0:
            raise ValueError("the reference magnetic field has no horizontal component: yaw is unobservable")
        self._mag_ref_h = np.array([ref[0] / h, ref[1] / h, 0.0])
        self._mag_ref_h0, self._mag_ref_h1 = float(self._mag_ref_h[0]), float(self._mag_ref_h[1])
        self.mag_ref_enu_tesla = ref
        self.quat_wxyz = np.array([1.0, 0.0, 0.0, 0.0])
        self.gyro_bias_rad_s = np.zeros(3)
        self.last_accel_weight = 0.0

    def initialise(self, quat_wxyz: ArrayLike, gyro_bias_rad_s: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Set the attitude and the gyro bias (for instance after a stationary alignment)."""
        q = np.asarray(quat_wxyz, dtype=float)
        self.quat_wxyz = q / np.linalg.norm(q)
        self.gyro_bias_rad_s = np.array(gyro_bias_rad_s, dtype=float)

    def update(
        self,
        gyro_body_rad_s: NDArray,
        accel_body_m_s2: NDArray,
        mag_body_tesla: NDArray | None,
        dt_s: float,
        gps_tilt_rate_world_rad_s: NDArray | None = None,
    ) -> NDArray:
        """Advance the attitude by one IMU sample.

        Args:
            gyro_body_rad_s: measured angular rate, rad/s, (3,).
            accel_body_m_s2: measured specific force, m/s^2, (3,).
            mag_body_tesla: latest magnetometer sample, T, (3,), or None.
            dt_s: time since the previous sample, s.
            gps_tilt_rate_world_rad_s: the GPS tilt correction as a rate in world axes
                (:meth:`GpsTiltAiding.correction_rate_world_rad_s`), rad/s, (3,); None
                when GPS aiding is not running (the accelerometer gain is then the
                unaided one).

        Returns:
            The new attitude, w x y z, (4,).
        """
        # This runs at the IMU rate: the vector algebra is written out on Python floats
        # (see the module's docstring), in the order the compiled twin repeats.
        c = self.config
        qw, qx, qy, qz = self.quat_wxyz.tolist()
        R = rotation_rows(qw, qx, qy, qz)
        # R[2, :] = R^T e_z: the estimated world vertical in body axes.
        ux, uy, uz = R[6], R[7], R[8]
        tx = ty = tz = 0.0  # tilt error (accelerometer), body axes
        yx = yy = yz = 0.0  # yaw error (magnetometer), body axes
        gx = gy = gz = 0.0  # tilt error (GPS), body axes
        kp_accel = c.kp_accel_rad_s if gps_tilt_rate_world_rad_s is None else c.kp_accel_aided_rad_s
        ki_accel = c.ki_accel_rad_s2 * kp_accel / c.kp_accel_rad_s if c.kp_accel_rad_s > 0.0 else 0.0

        ax, ay, az = accel_body_m_s2.tolist()
        f_norm = norm3(ax, ay, az)
        w = accel_weight(f_norm, self.gravity_m_s2, c.accel_gate_g) if f_norm > 0.0 else 0.0
        self.last_accel_weight = w
        if w > 0.0:
            ax, ay, az = ax / f_norm, ay / f_norm, az / f_norm
            # w (a x v_hat) rotates the estimate so that its vertical moves towards the measured one.
            tx, ty, tz = w * (ay * uz - az * uy), w * (az * ux - ax * uz), w * (ax * uy - ay * ux)

        if mag_body_tesla is not None:
            m0, m1, _ = rotate(R, *mag_body_tesla.tolist())
            h = math.hypot(m0, m1)
            if h > 0.0:
                # Horizontal field direction: estimated vs reference, error about the world
                # vertical only, then into body axes.
                ez_err = (m0 * self._mag_ref_h1 - m1 * self._mag_ref_h0) / h
                yx, yy, yz = ez_err * ux, ez_err * uy, ez_err * uz

        if gps_tilt_rate_world_rad_s is not None:
            gx, gy, gz = rotate_back(R, *gps_tilt_rate_world_rad_s.tolist())

        ki_mag, ki_gps, lim = c.ki_mag_rad_s2, c.ki_gps_rad_s2, c.gyro_bias_limit_rad_s
        bx, by, bz = self.gyro_bias_rad_s.tolist()
        bx = min(max(bx + -(ki_accel * tx + ki_mag * yx + ki_gps * gx) * dt_s, -lim), lim)
        by = min(max(by + -(ki_accel * ty + ki_mag * yy + ki_gps * gy) * dt_s, -lim), lim)
        bz = min(max(bz + -(ki_accel * tz + ki_mag * yz + ki_gps * gz) * dt_s, -lim), lim)
        self.gyro_bias_rad_s = np.array([bx, by, bz])
        kp_mag = c.kp_mag_rad_s
        wx, wy, wz = gyro_body_rad_s.tolist()
        vx = (wx - bx + kp_accel * tx + kp_mag * yx + gx) * dt_s
        vy = (wy - by + kp_accel * ty + kp_mag * yy + gy) * dt_s
        vz = (wz - bz + kp_accel * tz + kp_mag * yz + gz) * dt_s
        # q (x) quat_from_rotvec(omega dt), written out.
        angle = norm3(vx, vy, vz)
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
        self.quat_wxyz = np.array([nw / n, nx / n, ny / n, nz / n])
        return self.quat_wxyz


class GpsTiltAiding:
    """Tilt error from GPS velocity: the integrated specific force against the velocity change.

    Over each window ``(t_j, t_k]`` between two GPS fixes about ``gps_tilt_window_s``
    apart, ``S = sum R_est f dt`` (the IMU's velocity change without gravity, in the
    estimated world frame) must equal ``T = v_k - v_j - g_vec (t_k - t_j)``; the
    rotation taking ``S`` to ``T``, horizontal part only, is the tilt error. It is
    corrected at a constant rate over the next window. A window whose error is beyond
    :attr:`MAX_ERROR_RAD` is rejected and its start kept: the next fix closes a longer
    window that leaves the suspect velocity out.

    Args:
        config: the attitude filter's configuration (window, gain).
        gravity_m_s2: magnitude of gravity, m/s^2.
    """

    # Beyond this the window is not trusted (a GPS glitch, or a filter far off): 10 deg.
    MAX_ERROR_RAD = math.radians(10.0)

    def __init__(self, config: AttitudeFilterConfig, gravity_m_s2: float) -> None:
        self.config = config
        self._g_up = np.array([0.0, 0.0, float(gravity_m_s2)])
        self._impulses: deque[tuple[float, NDArray]] = deque()
        self._window_start: tuple[float, NDArray] | None = None
        self._rate_world = np.zeros(3)
        self._rate_until_s = -math.inf
        self.last_error_world_rad = np.zeros(3)

    def add_imu(self, time_s: float, specific_force_world_m_s2: NDArray, dt_s: float) -> None:
        """Record one IMU sample's specific-force impulse ``R_est f dt`` (ENU, m/s)."""
        impulses = self._impulses
        impulses.append((time_s, specific_force_world_m_s2 * dt_s))
        # Keep two windows plus the GPS latency (a deque: one drop per sample, at 250 Hz).
        horizon = time_s - 2.0 * self.config.gps_tilt_window_s - self.config.gps_tilt_latency_s
        while impulses and impulses[0][0] < horizon:
            impulses.popleft()

    def add_fix(self, time_s: float, vel_enu_m_s: NDArray, now_s: float) -> None:
        """Use a GPS velocity (body origin, ENU, m/s) valid at ``time_s``, delivered at ``now_s``."""
        c = self.config
        start = self._window_start
        if start is None or time_s - start[0] > 2.0 * c.gps_tilt_window_s or time_s <= start[0]:
            # First fix, or after an outage: start a new window.
            self._window_start = (time_s, np.array(vel_enu_m_s, dtype=float))
            return
        if time_s - start[0] + 1e-9 < c.gps_tilt_window_s:
            return
        t0, v0 = start
        S = np.zeros(3)
        for t, impulse in self._impulses:
            if t0 < t <= time_s + 1e-9:
                S += impulse
        T = vel_enu_m_s - v0 + self._g_up * (time_s - t0)
        den = norm3(*S.tolist()) * norm3(*T.tolist())
        if not den > 0.0:
            # No IMU sample in the window (or no velocity change): nothing to compare.
            self._window_start = (time_s, np.array(vel_enu_m_s, dtype=float))
            return
        axis = cross3(S, T) / den
        axis[2] = 0.0  # tilt only: yaw is the magnetometer's
        if not norm3(*axis.tolist()) <= math.sin(self.MAX_ERROR_RAD):  # NaN rejected too
            # Not trusted: most likely this fix's velocity glitched. The window keeps its
            # start, so that the next fix closes a longer one without this velocity
            # (beyond two windows a new one starts), rather than starting from it.
            return
        self._window_start = (time_s, np.array(vel_enu_m_s, dtype=float))
        self.last_error_world_rad = axis
        window = time_s - t0
        self._rate_world = c.gps_tilt_gain * axis / window
        self._rate_until_s = now_s + window

    def correction_rate_world_rad_s(self, time_s: float) -> NDArray | None:
        """The tilt correction rate to apply at ``time_s`` (world axes, rad/s), or None
        when no recent window exists (no GPS: the filter runs unaided)."""
        if time_s > self._rate_until_s + self.config.gps_tilt_window_s:
            return None
        if time_s > self._rate_until_s:
            return np.zeros(3)
        return self._rate_world
