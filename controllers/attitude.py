"""Attitude geometry of the cascade: thrust vector and yaw to an attitude setpoint, and the error.

Conventions (those of :mod:`core.rotations`, whose functions these are built from):
Hamilton quaternions ``quat_wxyz``, the rotation *world <- body* (``v_world =
R_world_body v_body``), world ENU, body FLU, yaw counter-clockwise from east.

Attitude error (the documented choice): the rotation vector of the quaternion error in
body axes, ``e = log(q^-1 (x) q_sp)`` taken the short way round (``w >= 0``). It is exact
for large errors (a 90 deg yaw step, a 35 deg tilt), has no Euler-angle singularity, and
reduces to the small-angle roll/pitch/yaw errors near the setpoint, so the per-axis PID
gains keep their usual meaning.

Tilt before yaw (:func:`attitude_error_tilt_first`): a multirotor turns its thrust with
roll and pitch in tenths of a second, but its yaw authority is reaction torque only. The
full error of a large yaw step mixes roll and pitch components into the error while the
body yaws, and the vehicle cartwheels. So the setpoint is split, as in D. Brescianini,
M. Hehn and R. D'Andrea, "Nonlinear quadrocopter attitude control", ETH Zurich technical
report 2013, and as PX4's multicopter attitude controller does with ``MC_YAW_WEIGHT``:
first the *reduced* attitude, the shortest rotation that brings the body z onto the
setpoint's (tilt only, the current heading kept), then only a fraction ``yaw_weight`` of
the remaining rotation about body z. The yaw component of the error is divided by the
weight again, so that near the setpoint the yaw loop keeps its gain; far from it the tilt
error is that of the thrust direction alone.

One implementation: numba-compiled functions of scalars returning tuples
(:func:`quat_from_thrust_yaw`, :func:`attitude_error`), which the cascade's compiled
update calls and which run uncompiled (``.py_func``) to the same bits; the array
functions below wrap them.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

import core.pymath as pymath
import core.rotations as rotations
from core.jit import njit_cached
from core.rotations import as_floats, cross3, norm3, quat_from_rows, quat_log, quat_mul, rotation_rows, w_nonnegative

# Below this value of cos(angle) between the body z axis and the setpoint's, the two point
# (nearly) opposite ways and the shortest rotation between them has no defined axis; the
# full error is used then (it is as good a way out as any: a vehicle upside down).
_ANTIPARALLEL_COS = -1.0 + 1e-5

# -- the one implementation (scalars in, tuples out) ----------------------------------------


@njit_cached(pymath, rotations)
def attitude_error(w, x, y, z, bw, bx, by, bz):
    """``log(q^-1 (x) q_sp)`` in body axes, rad, as a 3-tuple; ``q = (w, x, y, z)`` the
    attitude and ``q_sp = (bw, bx, by, bz)`` the setpoint, world <- body, unit."""
    qw, qx, qy, qz = quat_mul(w, -x, -y, -z, bw, bx, by, bz)
    return quat_log(qw, qx, qy, qz)


@njit_cached(pymath, rotations)
def attitude_error_tilt_first(w, x, y, z, bw, bx, by, bz, yaw_weight):
    """The attitude error with priority to the thrust direction, rad, body axes, as a
    3-tuple: :func:`attitude_error` towards the setpoint whose rotation about body z
    beyond the reduced (tilt-only) attitude is scaled by ``yaw_weight`` in (0, 1], its z
    component divided by ``yaw_weight`` (see the module's docstring); ``yaw_weight >= 1``
    is the full error itself."""
    if yaw_weight >= 1.0:
        return attitude_error(w, x, y, z, bw, bx, by, bz)
    R = rotation_rows(w, x, y, z)
    S = rotation_rows(bw, bx, by, bz)
    # The body z axes in world ENU: the third columns.
    c = R[2] * S[2] + R[5] * S[5] + R[8] * S[8]
    if c < _ANTIPARALLEL_COS:
        ex, ey, ez = attitude_error(w, x, y, z, bw, bx, by, bz)
        return ex, ey, ez / yaw_weight
    # The shortest rotation (world frame) taking body z onto the setpoint's: the quaternion
    # (1 + cos, axis sin) normalised, then applied to the attitude.
    ax, ay, az = cross3(R[2], R[5], R[8], S[2], S[5], S[8])
    n = math.sqrt((1.0 + c) * (1.0 + c) + ax * ax + ay * ay + az * az)
    rw, rx, ry, rz = quat_mul((1.0 + c) / n, ax / n, ay / n, az / n, w, x, y, z)
    # What is left is a rotation about body z (both attitudes have the setpoint's z axis).
    mw, mx, my, mz = quat_mul(rw, -rx, -ry, -rz, bw, bx, by, bz)
    mw, mx, my, mz = w_nonnegative(mw, mx, my, mz)
    half = yaw_weight * math.atan2(mz, mw)
    dw, dx, dy, dz = quat_mul(rw, rx, ry, rz, math.cos(half), 0.0, 0.0, math.sin(half))
    ex, ey, ez = attitude_error(w, x, y, z, dw, dx, dy, dz)
    return ex, ey, ez / yaw_weight


@njit_cached(pymath, rotations)
def quat_from_thrust_yaw(t0, t1, t2, yaw_rad):
    """Attitude whose body z is the thrust direction ``(t0, t1, t2)`` (ENU, any positive
    length, positive up component) and whose ZYX yaw is ``yaw_rad``, as a 4-tuple ``(w,
    x, y, z)`` (see :func:`attitude_from_thrust`)."""
    n3 = norm3(t0, t1, t2)
    z0 = t0 / n3
    z1 = t1 / n3
    z2 = t2 / n3
    y0 = -math.sin(yaw_rad)
    y1 = math.cos(yaw_rad)
    # b3 has a positive up component (the tilt limit guarantees it), so it is never
    # parallel to the horizontal y_c and the cross product is well conditioned.
    # b1 = y_c x b3 (y_c = (y0, y1, 0)), normalised; b2 = b3 x b1.
    b0, b1, b2 = cross3(y0, y1, 0.0, z0, z1, z2)
    nb = norm3(b0, b1, b2)
    x0 = b0 / nb
    x1 = b1 / nb
    x2 = b2 / nb
    w0, w1, w2 = cross3(z0, z1, z2, x0, x1, x2)
    return quat_from_rows(x0, w0, z0, x1, w1, z1, x2, w2, z2)


# -- the array API -----------------------------------------------------------------------------


def attitude_from_thrust(thrust_dir_enu: ArrayLike, yaw_rad: float) -> NDArray:
    """Attitude whose body z is a thrust direction and whose (ZYX) yaw is the mission's.

    Body z is set to the thrust direction ("roll and pitch from the acceleration"); body
    x is chosen perpendicular to the horizontal axis ``y_c = (-sin yaw, cos yaw, 0)``, so
    that its horizontal projection points along the heading and the attitude's ZYX yaw
    (:func:`core.rotations.yaw_of_quat`) equals ``yaw_rad`` exactly for any tilt.

    Args:
        thrust_dir_enu: desired direction of body +z in ENU, (3,), any positive length,
            with a positive up component.
        yaw_rad: desired heading, rad.

    Returns:
        ``quat_wxyz`` world <- body setpoint, (4,).
    """
    return np.array(quat_from_thrust_yaw(*as_floats(thrust_dir_enu, 3), float(yaw_rad)))


def attitude_error_body(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike) -> NDArray:
    """Attitude error as a rotation vector in body axes, rad, (3,).

    Args:
        quat_wxyz: current attitude world <- body, (4,).
        quat_sp_wxyz: attitude setpoint world <- body, (4,).

    Returns:
        ``log(q^-1 (x) q_sp)``: rotating the body by this vector (in its own axes) reaches
        the setpoint; roll, pitch, yaw errors for small angles.
    """
    return np.array(attitude_error(*as_floats(quat_wxyz, 4), *as_floats(quat_sp_wxyz, 4)))


def attitude_error_body_tilt_first(quat_wxyz: ArrayLike, quat_sp_wxyz: ArrayLike, yaw_weight: float) -> NDArray:
    """The tilt-first attitude error (:func:`attitude_error_tilt_first`), rad, body axes, (3,).

    Args:
        quat_wxyz: current attitude world <- body, (4,).
        quat_sp_wxyz: attitude setpoint world <- body, (4,).
        yaw_weight: share of the rotation about body z flown with the tilt, (0, 1]; 1 is
            :func:`attitude_error_body`.
    """
    return np.array(attitude_error_tilt_first(*as_floats(quat_wxyz, 4), *as_floats(quat_sp_wxyz, 4),
                                              float(yaw_weight)))
