"""Straight-leg setpoints with a trapezoidal speed profile.

A leg from ``a`` to ``b`` accelerates at ``accel_max`` to ``speed_max``, cruises, and
decelerates to rest at ``b``; a short leg never reaches ``speed_max`` (a triangular
profile). Position, velocity and acceleration are continuous in position and velocity,
piecewise constant in acceleration: what a cascaded position controller can follow with
velocity and acceleration feed-forward.

The leg is a record (:data:`LEG_DTYPE`) and two numba functions, :func:`leg_init` and
:func:`leg_sample`: the mission's compiled tick plans and samples its legs with them. A
reference is a float64[3, 3] whose rows ``REF_*`` are the position (m), the velocity
feed-forward (m/s) and the acceleration feed-forward (m/s^2), ENU.
"""

from __future__ import annotations

import math

import numpy as np

from core.jit import njit_cached
from core import pymath
from core.pymath import py_max, py_min

_kernel = njit_cached(pymath)

LEG_DTYPE = np.dtype([
    ("start_enu_m", "f8", (3,)),
    ("end_enu_m", "f8", (3,)),
    ("dir_enu", "f8", (3,)),  # unit vector from start to end (zero for a zero-length leg)
    ("speed_max_m_s", "f8"),
    ("accel_max_m_s2", "f8"),
    ("length_m", "f8"),
    ("t_accel_s", "f8"),  # acceleration (and braking) time, s
    ("t_cruise_s", "f8"),  # time at the peak speed, s
    ("v_peak_m_s", "f8"),
    ("duration_s", "f8"),
], align=True)

# The rows of a reference: position, velocity feed-forward, acceleration feed-forward.
REF_POS, REF_VEL, REF_ACC = 0, 1, 2


@_kernel
def leg_init(leg, start, end, speed_max_m_s, accel_max_m_s2):
    """Plan a leg (a :data:`LEG_DTYPE` record) from ``start`` to ``end`` (ENU, m, (3,)), with a
    cruise speed limit, m/s, and an acceleration limit, m/s^2 (both > 0: the scenario's check)."""
    dx, dy, dz = end[0] - start[0], end[1] - start[1], end[2] - start[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    v, a = speed_max_m_s, accel_max_m_s2
    for i in range(3):
        leg.start_enu_m[i] = start[i]
        leg.end_enu_m[i] = end[i]
    leg.speed_max_m_s, leg.accel_max_m_s2, leg.length_m = v, a, length
    if length * a < v * v:  # triangular: never reaches the speed limit
        t_acc = math.sqrt(length / a)
        leg.t_accel_s, leg.t_cruise_s, leg.v_peak_m_s = t_acc, 0.0, a * t_acc
    else:
        leg.t_accel_s, leg.t_cruise_s, leg.v_peak_m_s = v / a, (length - v * v / a) / v, v
    leg.duration_s = 2.0 * leg.t_accel_s + leg.t_cruise_s
    if length == 0.0:
        leg.dir_enu[0] = leg.dir_enu[1] = leg.dir_enu[2] = 0.0
    else:
        leg.dir_enu[0], leg.dir_enu[1], leg.dir_enu[2] = dx / length, dy / length, dz / length


@_kernel
def reference_hold(ref, pos):
    """A hover at ``pos`` into ``ref`` (float64[3, 3], rows ``REF_*``)."""
    for i in range(3):
        ref[REF_POS, i] = pos[i]
        ref[REF_VEL, i] = 0.0
        ref[REF_ACC, i] = 0.0


@_kernel
def leg_sample(leg, t_s, ref):
    """The reference ``t_s`` seconds after the leg began (held at the ends outside) into ``ref``."""
    length = leg.length_m
    if length == 0.0:
        reference_hold(ref, leg.end_enu_m)
        return
    t_acc, t_cruise, v_peak, a = leg.t_accel_s, leg.t_cruise_s, leg.v_peak_m_s, leg.accel_max_m_s2
    t = py_min(py_max(t_s, 0.0), 2.0 * t_acc + t_cruise)
    if t < t_acc:
        s, ds, dds = 0.5 * a * t * t, a * t, a
    elif t < t_acc + t_cruise:
        s, ds, dds = 0.5 * a * (t_acc * t_acc) + v_peak * (t - t_acc), v_peak, 0.0
    else:
        r = 2.0 * t_acc + t_cruise - t  # time left
        s, ds, dds = length - 0.5 * a * r * r, a * r, -a
        if r == 0.0:
            dds = 0.0
    u = leg.dir_enu
    for i in range(3):
        ref[REF_POS, i] = leg.start_enu_m[i] + s * u[i]
        ref[REF_VEL, i] = ds * u[i]
        ref[REF_ACC, i] = dds * u[i]
