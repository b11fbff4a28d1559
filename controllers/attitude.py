"""Attitude geometry of the cascade: thrust vector and yaw to an attitude setpoint, and the error.

Conventions (those of ``sim/`` and MuJoCo): Hamilton quaternions ``quat_wxyz``, the
rotation *world <- body* (``v_world = R_world_body v_body``), world ENU, body FLU, yaw
counter-clockwise from east.

These few helpers are kept here rather than imported from ``sim.rotations``: importing
anything under ``sim/`` may pull in MuJoCo (its package ``__init__`` is free to import the
vehicle), and ``controllers/`` must run on a machine without it.

Attitude error (the documented choice): the rotation vector of the quaternion error in
body axes, ``e = log(q^-1 (x) q_sp)`` taken the short way round (``w >= 0``). It is exact
for large errors (a 90 deg yaw step, a 35 deg tilt), has no Euler-angle singularity, and
reduces to the small-angle roll/pitch/yaw errors near the setpoint, so the per-axis PID
gains keep their usual meaning.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


def quat_to_rotmat(quat_wxyz: ArrayLike) -> NDArray:
    """``R_world_body`` (3, 3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = (float(c) for c in quat_wxyz)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array(
        [
            [1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)],
            [2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)],
            [2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)],
        ]
    )


def body_z_axis(quat_wxyz: ArrayLike) -> NDArray:
    """The body z axis in world axes, the third column of ``R_world_body``, (3,)."""
    w, x, y, z = _floats4(quat_wxyz)
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def rotmat_to_quat(R: ArrayLike) -> NDArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (3, 3)."""
    return _rows_to_quat(np.asarray(R, dtype=float).tolist())


def _rows_to_quat(m: list[list[float]]) -> NDArray:
    """:func:`rotmat_to_quat` of the rows of a matrix as lists of floats.

    Python floats rather than numpy: the attitude setpoint is built at the position-loop
    rate, where numpy's per-call cost on a handful of numbers dominates. The norm is the
    sum of squares left to right, as :mod:`controllers.compiled` computes it (a BLAS dot
    may round differently).
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    # 4 q_k^2 for k = w, x, y, z from the diagonal; the largest is the best-conditioned
    # pivot, the other three follow from off-diagonal sums and differences.
    d = [
        1.0 + m00 + m11 + m22,
        1.0 + m00 - m11 - m22,
        1.0 - m00 + m11 - m22,
        1.0 - m00 - m11 + m22,
    ]
    k = d.index(max(d))  # the first largest, as np.argmax
    r = 0.5 * math.sqrt(max(d[k], 0.0))  # |q_k|
    s = 0.25 / r
    sk = m21 - m12, m02 - m20, m10 - m01  # 4 w (x, y, z)
    sym = m01 + m10, m02 + m20, m12 + m21  # 4 (xy, xz, yz)
    if k == 0:
        q = [r, sk[0] * s, sk[1] * s, sk[2] * s]
    elif k == 1:
        q = [sk[0] * s, r, sym[0] * s, sym[1] * s]
    elif k == 2:
        q = [sk[1] * s, sym[0] * s, r, sym[2] * s]
    else:
        q = [sk[2] * s, sym[1] * s, sym[2] * s, r]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q = np.array([c / n for c in q])
    return q if q[0] >= 0.0 else -q


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Hamilton product ``a (x) b`` of quaternions ``(w, x, y, z)``."""
    aw, ax, ay, az = (float(c) for c in a)
    bw, bx, by, bz = (float(c) for c in b)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by + ay * bw + az * bx - ax * bz,
            aw * bz + az * bw + ax * by - ay * bx,
        ]
    )


def quat_to_rotvec(q: ArrayLike) -> NDArray:
    """Rotation vector (axis times angle, rad, angle in [0, pi]) of a unit quaternion."""
    w, x, y, z = (float(c) for c in q)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        # angle ~ 2 s: the first-order term is exact to rounding here.
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    return np.array([x, y, z]) * (2.0 * math.atan2(s, w) / s)


def yaw_of_quat(quat_wxyz: ArrayLike) -> float:
    """Heading of the body x axis, rad, counter-clockwise from east (ZYX yaw)."""
    w, x, y, z = (float(c) for c in quat_wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def attitude_from_thrust(thrust_dir_enu: ArrayLike, yaw_rad: float) -> NDArray:
    """Attitude whose body z is a thrust direction and whose (ZYX) yaw is the mission's.

    Body z is set to the thrust direction ("roll and pitch from the acceleration"); body
    x is chosen perpendicular to the horizontal axis ``y_c = (-sin yaw, cos yaw, 0)``, so
    that its horizontal projection points along the heading and the attitude's ZYX yaw
    (:func:`yaw_of_quat`) equals ``yaw_rad`` exactly for any tilt.

    Args:
        thrust_dir_enu: desired direction of body +z in ENU, (3,), any positive length,
            with a positive up component.
        yaw_rad: desired heading, rad.

    Returns:
        ``quat_wxyz`` world <- body setpoint, (4,).
    """
    t0, t1, t2 = np.asarray(thrust_dir_enu, dtype=float).tolist()
    n3 = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)  # the norms' sums left to right, as the compiled twin's
    z0, z1, z2 = t0 / n3, t1 / n3, t2 / n3
    y0, y1 = -math.sin(yaw_rad), math.cos(yaw_rad)
    # b3 has a positive up component (the tilt limit guarantees it), so it is never
    # parallel to the horizontal y_c and the cross product is well conditioned.
    # b1 = y_c x b3 (y_c = (y0, y1, 0)), normalised; b2 = b3 x b1.
    b0, b1, b2 = y1 * z2 - 0.0 * z1, 0.0 * z0 - y0 * z2, y0 * z1 - y1 * z0
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    x0, x1, x2 = b0 / nb, b1 / nb, b2 / nb
    w0, w1, w2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    return _rows_to_quat([[x0, w0, z0], [x1, w1, z1], [x2, w2, z2]])


def attitude_error_body(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike) -> NDArray:
    """Attitude error as a rotation vector in body axes, rad, (3,).

    Args:
        quat_wxyz: current attitude world <- body, (4,).
        quat_sp_wxyz: attitude setpoint world <- body, (4,).

    Returns:
        ``log(q^-1 (x) q_sp)``: rotating the body by this vector (in its own axes) reaches
        the setpoint; roll, pitch, yaw errors for small angles.
    """
    return np.array(attitude_error_body_list(quat_wxyz, quat_sp_wxyz))


def attitude_error_body_list(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike) -> list[float]:
    """:func:`attitude_error_body` as a list of floats, the same operations on scalars: the
    attitude loop calls it at the IMU rate, where numpy's per-call cost on a quaternion
    would dominate."""
    w, x, y, z = _floats4(quat_wxyz)
    bw, bx, by, bz = _floats4(quat_sp_wxyz)
    aw, ax, ay, az = w, -x, -y, -z
    # quat_multiply(a, b), then quat_to_rotvec, inlined.
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = aw * bx + ax * bw + ay * bz - az * by
    qy = aw * by + ay * bw + az * bx - ax * bz
    qz = aw * bz + az * bw + ax * by - ay * bx
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    s = math.sqrt(qx * qx + qy * qy + qz * qz)
    if s < 1e-9:
        return [2.0 * qx, 2.0 * qy, 2.0 * qz]
    k = 2.0 * math.atan2(s, qw) / s
    return [qx * k, qy * k, qz * k]


def _floats4(q: ArrayLike) -> list[float]:
    if isinstance(q, np.ndarray):
        return q.tolist()
    return [float(c) for c in q]
