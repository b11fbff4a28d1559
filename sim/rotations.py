"""Quaternion and rotation-matrix helpers: Hamilton quaternions, w x y z (MuJoCo's order).

Conventions
-----------
* ``quat_wxyz`` is the rotation *world <- body*: ``v_world = R(q) v_body``.
* Body rates ``omega_body_rad_s`` are expressed in the body frame, so that
  ``q_dot = 1/2 q (x) [0, omega_body]``.
* Pure numpy, no MuJoCo: usable by the controller and on logged data. SciPy and rerun
  use x y z w; convert with :func:`wxyz_to_xyzw` in one place.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def quat_to_rotmat(quat_wxyz: ArrayLike) -> NDArray:
    """Rotation matrix ``R_world_body`` (3x3) of a unit quaternion (w, x, y, z)."""
    # Python floats, not numpy scalars: the same arithmetic at a fraction of the cost
    # (this runs several times per IMU sample).
    w, x, y, z = np.asarray(quat_wxyz, dtype=float).tolist()
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def rotmat_to_quat(R: ArrayLike) -> NDArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    # Pick the largest of (w, x, y, z) as the pivot so the square root stays well away
    # from zero: no loss of precision near 180 deg.
    if tr > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Hamilton product ``a (x) b`` of two quaternions (w, x, y, z)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: ArrayLike) -> NDArray:
    """Conjugate (the inverse of a unit quaternion), w x y z."""
    w, x, y, z = q
    return np.array([w, -x, -y, -z])


def quat_from_rotvec(rotvec_rad: ArrayLike) -> NDArray:
    """Quaternion of a rotation vector (axis times angle, rad): the exponential map."""
    v = np.asarray(rotvec_rad, dtype=float)
    angle = math.sqrt(float(v @ v))
    if angle < 1e-12:
        # Second-order expansion: exact to rounding for the tiny per-step increments.
        return np.array([1.0 - angle * angle / 8.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2]])


def quat_to_rotvec(q: ArrayLike) -> NDArray:
    """Rotation vector (rad) of a unit quaternion, angle in [0, pi]: the logarithm map."""
    w, x, y, z = np.asarray(q, dtype=float)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    angle = 2.0 * math.atan2(s, w)
    return np.array([x, y, z]) * (angle / s)


def quat_from_yaw(yaw_rad: float) -> NDArray:
    """Quaternion of a rotation by ``yaw_rad`` about the world z (up) axis."""
    return np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])


def yaw_of_quat(quat_wxyz: ArrayLike) -> float:
    """Yaw (rad, from east, counter-clockwise) of the body x axis, ZYX convention."""
    w, x, y, z = quat_wxyz
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def attitude_error_rad(q_a: ArrayLike, q_b: ArrayLike) -> float:
    """Angle (rad, in [0, pi]) of the rotation taking attitude ``q_b`` to ``q_a``."""
    dot = abs(float(np.dot(q_a, q_b)))
    return 2.0 * math.acos(min(1.0, dot))


def wxyz_to_xyzw(quat_wxyz: ArrayLike) -> NDArray:
    """Reorder a quaternion (or an array ``(..., 4)`` of them) from w x y z to x y z w."""
    q = np.asarray(quat_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def cross3(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Cross product of two 3-vectors (``numpy.cross`` costs ~20x more for one pair)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )
