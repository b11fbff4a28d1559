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
    w, x, y, z = (float(c) for c in quat_wxyz)
    return np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])


def _cross(a: NDArray, b: NDArray) -> NDArray:
    # np.cross costs ~20 us on 3-vectors; the attitude setpoint is built at 50 Hz+.
    ax, ay, az = a.tolist()
    bx, by, bz = b.tolist()
    return np.array([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def rotmat_to_quat(R: ArrayLike) -> NDArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (3, 3)."""
    m = np.asarray(R, dtype=float)
    # 4 q_k^2 for k = w, x, y, z from the diagonal; the largest is the best-conditioned
    # pivot, the other three follow from off-diagonal sums and differences.
    d = np.array(
        [
            1.0 + m[0, 0] + m[1, 1] + m[2, 2],
            1.0 + m[0, 0] - m[1, 1] - m[2, 2],
            1.0 - m[0, 0] + m[1, 1] - m[2, 2],
            1.0 - m[0, 0] - m[1, 1] + m[2, 2],
        ]
    )
    k = int(np.argmax(d))
    r = 0.5 * math.sqrt(max(d[k], 0.0))  # |q_k|
    s = 0.25 / r
    sk = m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]  # 4 w (x, y, z)
    sym = m[0, 1] + m[1, 0], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1]  # 4 (xy, xz, yz)
    if k == 0:
        q = [r, sk[0] * s, sk[1] * s, sk[2] * s]
    elif k == 1:
        q = [sk[0] * s, r, sym[0] * s, sym[1] * s]
    elif k == 2:
        q = [sk[1] * s, sym[0] * s, r, sym[2] * s]
    else:
        q = [sk[2] * s, sym[1] * s, sym[2] * s, r]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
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
    b3 = np.asarray(thrust_dir_enu, dtype=float)
    b3 = b3 / np.linalg.norm(b3)
    y_c = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    # b3 has a positive up component (the tilt limit guarantees it), so it is never
    # parallel to the horizontal y_c and the cross product is well conditioned.
    b1 = _cross(y_c, b3)
    b1 /= np.linalg.norm(b1)
    b2 = _cross(b3, b1)
    return rotmat_to_quat(np.column_stack([b1, b2, b3]))


def attitude_error_body(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike) -> NDArray:
    """Attitude error as a rotation vector in body axes, rad, (3,).

    Args:
        quat_wxyz: current attitude world <- body, (4,).
        quat_sp_wxyz: attitude setpoint world <- body, (4,).

    Returns:
        ``log(q^-1 (x) q_sp)``: rotating the body by this vector (in its own axes) reaches
        the setpoint; roll, pitch, yaw errors for small angles.
    """
    w, x, y, z = (float(c) for c in quat_wxyz)
    return quat_to_rotvec(quat_multiply((w, -x, -y, -z), quat_sp_wxyz))
