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

One implementation: the geometry the cascade computes at every step is numba-compiled
functions of scalars returning tuples (:func:`quat_from_thrust_yaw`, :func:`attitude_error`,
:func:`body_z`, ...), which the cascade's compiled update calls and which run uncompiled
(``.py_func``) to the same bits; the array functions below wrap them. The norms are sums
of squares left to right, then the square root (a BLAS dot may round differently).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

import core.pymath as pymath
from core.jit import njit_cached
from core.pymath import py_max

# Below this sine of the half angle the rotation vector is the first-order 2 (x, y, z):
# exact to rounding there.
_ROTVEC_SMALL = 1e-9

# -- the one implementation (scalars in, tuples out) ----------------------------------------


@njit_cached(pymath)
def quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product ``a (x) b`` of quaternions ``(w, x, y, z)``, as a 4-tuple."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by + ay * bw + az * bx - ax * bz,
        aw * bz + az * bw + ax * by - ay * bx,
    )


@njit_cached(pymath)
def rotvec(w, x, y, z):
    """Rotation vector (axis times angle, rad, angle in [0, pi]) of a unit quaternion, as
    a 3-tuple."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < _ROTVEC_SMALL:
        # angle ~ 2 s: the first-order term is exact to rounding here.
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, w) / s
    return x * k, y * k, z * k


@njit_cached(pymath)
def attitude_error(w, x, y, z, bw, bx, by, bz):
    """``log(q^-1 (x) q_sp)`` in body axes, rad, as a 3-tuple; ``q = (w, x, y, z)`` the
    attitude and ``q_sp = (bw, bx, by, bz)`` the setpoint, world <- body, unit."""
    qw, qx, qy, qz = quat_mul(w, -x, -y, -z, bw, bx, by, bz)
    return rotvec(qw, qx, qy, qz)


@njit_cached(pymath)
def body_z(w, x, y, z):
    """The body z axis in world axes (third column of ``R_world_body``) of a unit
    quaternion, as a 3-tuple."""
    return 2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)


@njit_cached(pymath)
def quat_from_rows(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """The unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix given by
    its elements, as a 4-tuple."""
    # 4 q_k^2 for k = w, x, y, z from the diagonal; the largest is the best-conditioned
    # pivot, the other three follow from off-diagonal sums and differences.
    d0 = 1.0 + m00 + m11 + m22
    d1 = 1.0 + m00 - m11 - m22
    d2 = 1.0 - m00 + m11 - m22
    d3 = 1.0 - m00 - m11 + m22
    k = 0  # the first largest, as np.argmax
    dk = d0
    if d1 > dk:
        k, dk = 1, d1
    if d2 > dk:
        k, dk = 2, d2
    if d3 > dk:
        k, dk = 3, d3
    r = 0.5 * math.sqrt(py_max(dk, 0.0))  # |q_k|
    s = 0.25 / r
    sk0, sk1, sk2 = m21 - m12, m02 - m20, m10 - m01  # 4 w (x, y, z)
    sy0, sy1, sy2 = m01 + m10, m02 + m20, m12 + m21  # 4 (xy, xz, yz)
    if k == 0:
        q0, q1, q2, q3 = r, sk0 * s, sk1 * s, sk2 * s
    elif k == 1:
        q0, q1, q2, q3 = sk0 * s, r, sy0 * s, sy1 * s
    elif k == 2:
        q0, q1, q2, q3 = sk1 * s, sy0 * s, r, sy2 * s
    else:
        q0, q1, q2, q3 = sk2 * s, sy1 * s, sy2 * s, r
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    q0, q1, q2, q3 = q0 / n, q1 / n, q2 / n, q3 / n
    if not q0 >= 0.0:
        return -q0, -q1, -q2, -q3
    return q0, q1, q2, q3


@njit_cached(pymath)
def quat_from_thrust_yaw(t0, t1, t2, yaw_rad):
    """Attitude whose body z is the thrust direction ``(t0, t1, t2)`` (ENU, any positive
    length, positive up component) and whose ZYX yaw is ``yaw_rad``, as a 4-tuple ``(w,
    x, y, z)`` (see :func:`attitude_from_thrust`)."""
    n3 = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    z0 = t0 / n3
    z1 = t1 / n3
    z2 = t2 / n3
    y0 = -math.sin(yaw_rad)
    y1 = math.cos(yaw_rad)
    # b3 has a positive up component (the tilt limit guarantees it), so it is never
    # parallel to the horizontal y_c and the cross product is well conditioned.
    # b1 = y_c x b3 (y_c = (y0, y1, 0), the zero terms kept), normalised; b2 = b3 x b1.
    b0 = y1 * z2 - 0.0 * z1
    b1 = 0.0 * z0 - y0 * z2
    b2 = y0 * z1 - y1 * z0
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    x0 = b0 / nb
    x1 = b1 / nb
    x2 = b2 / nb
    w0 = z1 * x2 - z2 * x1
    w1 = z2 * x0 - z0 * x2
    w2 = z0 * x1 - z1 * x0
    return quat_from_rows(x0, w0, z0, x1, w1, z1, x2, w2, z2)


# -- the array API -----------------------------------------------------------------------------


def _floats(v: ArrayLike, n: int) -> list[float]:
    out = np.asarray(v, dtype=float).tolist()
    if len(out) != n:
        raise ValueError(f"expected {n} numbers, got {v!r}")
    return out


def quat_to_rotmat(quat_wxyz: ArrayLike) -> NDArray:
    """``R_world_body`` (3, 3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = _floats(quat_wxyz, 4)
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


def rotmat_to_quat(R: ArrayLike) -> NDArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (3, 3)."""
    return np.array(quat_from_rows(*_floats(np.asarray(R, dtype=float).reshape(-1), 9)))


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Hamilton product ``a (x) b`` of quaternions ``(w, x, y, z)``."""
    return np.array(quat_mul(*_floats(a, 4), *_floats(b, 4)))


def yaw_of_quat(quat_wxyz: ArrayLike) -> float:
    """Heading of the body x axis, rad, counter-clockwise from east (ZYX yaw)."""
    w, x, y, z = _floats(quat_wxyz, 4)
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
    return np.array(quat_from_thrust_yaw(*_floats(thrust_dir_enu, 3), float(yaw_rad)))


def attitude_error_body(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike) -> NDArray:
    """Attitude error as a rotation vector in body axes, rad, (3,).

    Args:
        quat_wxyz: current attitude world <- body, (4,).
        quat_sp_wxyz: attitude setpoint world <- body, (4,).

    Returns:
        ``log(q^-1 (x) q_sp)``: rotating the body by this vector (in its own axes) reaches
        the setpoint; roll, pitch, yaw errors for small angles.
    """
    return np.array(attitude_error(*_floats(quat_wxyz, 4), *_floats(quat_sp_wxyz, 4)))
