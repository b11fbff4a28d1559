"""Rotations and Hamilton quaternions: the one implementation everything else calls.

Conventions
-----------
* Quaternions are Hamilton's, stored ``(w, x, y, z)`` (MuJoCo's order), named
  ``quat_wxyz``. An attitude is the rotation *world <- body*: ``v_world = R(q) v_body``,
  the world ENU (x east, y north, z up), the body FLU (x forward, y left, z up).
* A rotation matrix is given by its rows: ``rotation_rows`` returns the nine elements
  ``(R00, R01, R02, R10, ..., R22)``.
* Body rates are in body axes: ``q(t + dt) = q (x) exp(omega dt)``.
* Yaw is the ZYX (heading) angle of the body x axis, counter-clockwise from east.
* rerun and SciPy store ``(x, y, z, w)``: :func:`wxyz_to_xyzw` and :func:`xyzw_to_wxyz`
  are the only reorderings.

Two layers, one piece of math each:

* numba-compiled functions of scalars returning tuples (:func:`rotation_rows`,
  :func:`quat_mul`, :func:`quat_exp`, ...), for the per-step kernels of the controller
  and the estimator, which call them from their own compiled code. They run uncompiled
  too (``NUMBA_DISABLE_JIT=1`` or ``.py_func``) to the same bits: plain float64
  arithmetic, each sum left to right, no BLAS and no fused multiply-add, so the
  operation order is the one written here.
* thin numpy wrappers (:func:`quat_to_rotmat`, :func:`quat_multiply`, ...) for Python
  callers, which call the compiled functions.

The operation orders are those the flight already used: the quaternion product and the
exponential as the Mahony filter integrated the gyro, the matrix elements as every copy
had them, Shepperd's method as the alignment (TRIAD) converted its matrix, the
logarithm as the controller took its attitude error.

Pure numpy and numba: no MuJoCo, no SciPy.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core import pymath
from core.jit import njit_cached
from core.pymath import np_clip, py_max

# Below this rotation angle (rad) the exponential and the logarithm use their
# first-order series: exp(v) = (1, v / 2), log(q) = 2 (x, y, z). The first neglected term
# is a relative a^2 / 24 in both (sin(a/2)/a = (1 - a^2/24 + ...) / 2, and
# 2 atan2(s, w) / s = 2 (1 + s^2/6 + ...) with s = sin(a/2) ~ a/2), which stays below half
# an ulp (2^-53) for a < 5e-8: any cut below that is exact to rounding and continuous with
# the exact formula. At 2e-9 the two branches even give the same floats on either side
# (sin(a/2) rounds to a/2, cos(a/2) to 1, atan2(s, 1) to s), so this value keeps the bits
# of both former cuts (the filter's 1e-12 on the angle, the controller's 1e-9 on s). The
# series avoids 0/0 at a zero rotation.
SMALL_ANGLE_RAD = 2e-9

_kernel = njit_cached(pymath, error_model="numpy")


# -- compiled: scalars in, tuples out ---------------------------------------------------------


@_kernel
def norm3(x, y, z):
    """Euclidean norm of ``(x, y, z)``: the squares summed left to right, then the
    (correctly rounded) square root."""
    return math.sqrt(x * x + y * y + z * z)


@_kernel
def cross3(ax, ay, az, bx, by, bz):
    """``a x b`` of two 3-vectors, as a 3-tuple."""
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@_kernel
def rotation_rows(w, x, y, z):
    """The rotation matrix ``R`` (world <- body) of a unit quaternion, row by row: the
    nine floats ``(R00, R01, R02, R10, ..., R22)``."""
    return (
        1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
        2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x),
        2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y),
    )


@_kernel
def rotate(R, x, y, z):
    """``R v`` for ``R`` from :func:`rotation_rows` (body to world, for an attitude): each
    row's three products summed left to right."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z


@_kernel
def rotate_back(R, x, y, z):
    """``R' v`` for ``R`` from :func:`rotation_rows` (world to body): each column's three
    products summed top to bottom."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    return r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z


@_kernel
def quat_mul(aw, ax, ay, az, bw, bx, by, bz):
    """Hamilton product ``a (x) b`` of quaternions ``(w, x, y, z)``, as a 4-tuple (each
    component summed over ``a``'s components in the order w, x, y, z)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@_kernel
def quat_conj(w, x, y, z):
    """The conjugate (for a unit quaternion, the inverse rotation), as a 4-tuple."""
    return w, -x, -y, -z


@_kernel
def quat_normalised(w, x, y, z):
    """``q / |q|``, the norm's squares summed in the order w, x, y, z, as a 4-tuple."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@_kernel
def quat_exp(vx, vy, vz):
    """The unit quaternion of a rotation vector (axis times angle, rad): the exponential
    map, as a 4-tuple; the series below :data:`SMALL_ANGLE_RAD`."""
    angle = norm3(vx, vy, vz)
    if angle < SMALL_ANGLE_RAD:
        return 1.0 - angle * angle / 8.0, 0.5 * vx, 0.5 * vy, 0.5 * vz
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), s * vx, s * vy, s * vz


@_kernel
def quat_log(w, x, y, z):
    """The rotation vector (axis times angle, rad, angle in [0, pi]: the short way round)
    of a unit quaternion: the logarithm map (times two), as a 3-tuple; the series below
    :data:`SMALL_ANGLE_RAD`."""
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = norm3(x, y, z)  # sin(angle / 2)
    if 2.0 * s < SMALL_ANGLE_RAD:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, w) / s
    return x * k, y * k, z * k


@_kernel
def shepperd(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """The quaternion ``(w, x, y, z)`` of a rotation matrix given by its elements, by
    Shepperd's method, not yet normalised nor given a sign (see :func:`quat_from_rows`).

    The largest of ``|w|, |x|, |y|, |z|`` (found from the trace and the diagonal) is the
    pivot: its square root stays well away from zero, so there is no loss of precision
    near 180 deg (S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and
    Control 1(3), 1978).
    """
    tr = m00 + m11 + m22
    if tr > py_max(py_max(m00, m11), m22):
        s = 2.0 * math.sqrt(1.0 + tr)  # 4 w
        return 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    if m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)  # 4 x
        return (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    if m11 >= m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)  # 4 y
        return (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)  # 4 z
    return (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s


@_kernel
def w_nonnegative(w, x, y, z):
    """``q`` or ``-q`` (the same rotation), the one with ``w >= 0``, as a 4-tuple."""
    if w >= 0.0:
        return w, x, y, z
    return -w, -x, -y, -z


@_kernel
def quat_from_rows(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """The unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix given by
    its elements (row by row, as :func:`rotation_rows` returns them), as a 4-tuple."""
    w, x, y, z = shepperd(m00, m01, m02, m10, m11, m12, m20, m21, m22)
    w, x, y, z = quat_normalised(w, x, y, z)
    return w_nonnegative(w, x, y, z)


@_kernel
def quat_yaw(w, x, y, z):
    """The ZYX yaw of a unit quaternion: the heading of the body x axis, rad,
    counter-clockwise from east, in [-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@_kernel
def yaw_quat(yaw_rad):
    """The quaternion of a rotation by ``yaw_rad`` about the world z (up) axis, as a
    4-tuple."""
    return math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)


@_kernel
def roll_pitch_yaw(w, x, y, z):
    """The ZYX Euler angles ``(roll, pitch, yaw)`` of a unit quaternion, rad (``R = Rz(yaw)
    Ry(pitch) Rx(roll)``; pitch in [-pi/2, pi/2])."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(np_clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch, quat_yaw(w, x, y, z)


@_kernel
def quat_angle(aw, ax, ay, az, bw, bx, by, bz):
    """The angle (rad, in [0, pi]) of the rotation between attitudes ``a`` and ``b``: that
    of ``a^-1 (x) b``, as ``2 atan2(|vector part|, |w|)``, which unlike ``2 acos(|a . b|)``
    keeps its precision for small angles."""
    dw, dx, dy, dz = quat_mul(aw, -ax, -ay, -az, bw, bx, by, bz)
    return 2.0 * math.atan2(norm3(dx, dy, dz), abs(dw))


@_kernel
def euler_zyx_rows(quat_wxyz, out):
    """:func:`roll_pitch_yaw` of each row of ``quat_wxyz`` (n, 4) into ``out`` (n, 3), rad."""
    for i in range(quat_wxyz.shape[0]):
        q = quat_wxyz[i]
        out[i, 0], out[i, 1], out[i, 2] = roll_pitch_yaw(q[0], q[1], q[2], q[3])


# -- the array API, for Python callers --------------------------------------------------------


def as_floats(v: ArrayLike, n: int) -> list[float]:
    """The ``n`` numbers of ``v`` (any shape) as Python floats, for the compiled functions."""
    out = np.asarray(v, dtype=float).reshape(-1).tolist()
    if len(out) != n:
        raise ValueError(f"expected {n} numbers, got {v!r}")
    return out


def quat_to_rotmat(quat_wxyz: ArrayLike) -> NDArray:
    """``R_world_body`` (3, 3) of a unit quaternion ``(w, x, y, z)`` (4,)."""
    return np.array(rotation_rows(*as_floats(quat_wxyz, 4))).reshape(3, 3)


def rotmat_to_quat(R: ArrayLike) -> NDArray:
    """The unit quaternion ``(w, x, y, z)`` (4,) with ``w >= 0`` of a rotation matrix (3, 3)."""
    return np.array(quat_from_rows(*as_floats(R, 9)))


def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray:
    """Hamilton product ``a (x) b`` of quaternions ``(w, x, y, z)``, (4,)."""
    return np.array(quat_mul(*as_floats(a, 4), *as_floats(b, 4)))


def quat_conjugate(quat_wxyz: ArrayLike) -> NDArray:
    """The conjugate (for a unit quaternion, the inverse), (4,)."""
    return np.array(quat_conj(*as_floats(quat_wxyz, 4)))


def rotate_vector(quat_wxyz: ArrayLike, v: ArrayLike) -> NDArray:
    """``R(q) v``, (3,): a body vector in world axes, for an attitude ``q``."""
    return np.array(rotate(rotation_rows(*as_floats(quat_wxyz, 4)), *as_floats(v, 3)))


def rotate_vector_back(quat_wxyz: ArrayLike, v: ArrayLike) -> NDArray:
    """``R(q)' v``, (3,): a world vector in body axes, for an attitude ``q``."""
    return np.array(rotate_back(rotation_rows(*as_floats(quat_wxyz, 4)), *as_floats(v, 3)))


def quat_from_rotvec(rotvec_rad: ArrayLike) -> NDArray:
    """The unit quaternion (4,) of a rotation vector (axis times angle, rad, (3,))."""
    return np.array(quat_exp(*as_floats(rotvec_rad, 3)))


def quat_to_rotvec(quat_wxyz: ArrayLike) -> NDArray:
    """The rotation vector (rad, (3,), angle in [0, pi]) of a unit quaternion (4,)."""
    return np.array(quat_log(*as_floats(quat_wxyz, 4)))


def yaw_of_quat(quat_wxyz: ArrayLike) -> float:
    """Heading of the body x axis, rad, counter-clockwise from east (ZYX yaw)."""
    return quat_yaw(*as_floats(quat_wxyz, 4))


def quat_from_yaw(yaw_rad: float) -> NDArray:
    """The quaternion (4,) of a rotation by ``yaw_rad`` about the world z (up) axis."""
    return np.array(yaw_quat(float(yaw_rad)))


def angle_between_rad(q_a: ArrayLike, q_b: ArrayLike) -> float:
    """The angle (rad, in [0, pi]) of the rotation between two attitudes (4,)."""
    return quat_angle(*as_floats(q_a, 4), *as_floats(q_b, 4))


def cross(a: ArrayLike, b: ArrayLike) -> NDArray:
    """``a x b`` of two 3-vectors, (3,) (``numpy.cross`` costs ~20x more for one pair)."""
    return np.array(cross3(*as_floats(a, 3), *as_floats(b, 3)))


def euler_zyx_rad(quat_wxyz: ArrayLike) -> NDArray:
    """Roll, pitch, yaw (ZYX Euler angles, rad) of quaternions (n, 4), (n, 3)."""
    q = np.ascontiguousarray(quat_wxyz, dtype=float).reshape(-1, 4)
    out = np.empty((q.shape[0], 3))
    euler_zyx_rows(q, out)
    return out


def wxyz_to_xyzw(quat_wxyz: ArrayLike) -> NDArray:
    """MuJoCo's order to rerun's and SciPy's: ``(w, x, y, z)`` to ``(x, y, z, w)``, for one
    quaternion (4,) or an array of them (..., 4)."""
    return np.asarray(quat_wxyz, dtype=float)[..., [1, 2, 3, 0]]


def xyzw_to_wxyz(quat_xyzw: ArrayLike) -> NDArray:
    """rerun's and SciPy's order to MuJoCo's: the inverse of :func:`wxyz_to_xyzw`."""
    return np.asarray(quat_xyzw, dtype=float)[..., [3, 0, 1, 2]]
