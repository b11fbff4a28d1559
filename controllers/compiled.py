"""The compiled twin of :meth:`controllers.cascade.CascadeController.update_thrust`.

The Python classes (:mod:`controllers.cascade`, :mod:`controllers.pid`,
:mod:`controllers.mixer`, :mod:`controllers.attitude`) are the readable model of the
flight controller; this module runs the same computation, branch for branch and in the
same order of floating-point operations, as numba ``nopython`` kernels, so that the fused
flight loop can call it at the IMU rate without the interpreter (~1 us a call instead of
~65 us). The tests (``tests/test_compiled_cascade.py``) hold it to the reference: the same
rotor thrusts to rounding over long random sequences that drive every branch (integral
separation, directional anti-windup, speed/acceleration/tilt limits, mixer saturation
with yaw given up first, multi-rate scheduling). A change to the reference must be
mirrored here; the tests say where.

"The same operations in the same order" extends to the library calls: the matrix and
dot products go through BLAS as in the reference (``np.dot``, which numba hands to
scipy's OpenBLAS, the library numpy's wheels use too), and :func:`hypot2` is CPython's
``math.hypot``. Measured on x86-64 the thrusts agree bit for bit; OpenBLAS's small-size
kernels may round the last bit by the memory alignment of their operands, so that is not
guaranteed, only agreement to rounding.

Layout of the data (every index a module-level int, a compile-time constant in numba):

* Estimated state ``est``, float64[:data:`EST_SIZE`]: ``[t, px, py, pz, vx, vy, vz, qw,
  qx, qy, qz, wx, wy, wz]``: time s (not read by the kernel, which takes the time as an
  argument), ENU position m, ENU velocity m/s, attitude world <- body (FLU) as a unit
  quaternion w x y z, body rates rad/s (FLU). Build it with :func:`pack_state`.
* Setpoint ``sp``, float64[:data:`SP_SIZE`]: ``[px, py, pz, yaw, vff_x, vff_y, vff_z,
  aff_x, aff_y, aff_z]``: ENU position m, heading rad (counter-clockwise from east),
  velocity feed-forward m/s, acceleration feed-forward m/s^2. Build it with
  :func:`pack_setpoint`.
* The controller, :attr:`CompiledCascade.kernel`: one tuple of numpy arrays (parameters,
  state and scratch, slots ``K_*``), passed as a single argument to
  :func:`cascade_update_thrust` and :func:`cascade_reset`, which other ``@njit`` code (the
  fused flight loop) may call from inside its own compiled code.

The controller's twelve PID elements are rows of the PID arrays, row ``3 * loop + axis``
with the loops :data:`LOOP_POSITION`, :data:`LOOP_VELOCITY`, :data:`LOOP_ATTITUDE`,
:data:`LOOP_RATE` (axes: ENU x, y, z for the first two, body roll, pitch, yaw for the
others). Optional numbers of the reference (``None``) are a value slot (NaN) plus an int
flag.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controllers import cascade as _cascade
from controllers import mixer as _mixer
from controllers.cascade import CascadeController, Setpoint, VehicleStateLike
from controllers.gains import CascadeGains
from controllers.mixer import Airframe

# -- the estimated state, float64[EST_SIZE] ------------------------------------------------
EST_T = 0  # time, s (informational: the kernel takes time_s as an argument)
EST_POS = 1  # ENU position, m, 3 slots
EST_VEL = 4  # ENU velocity, m/s, 3 slots
EST_QUAT = 7  # attitude world <- body (FLU), w x y z, 4 slots
EST_OMEGA = 11  # body rates, FLU, rad/s, 3 slots
EST_SIZE = 14

# -- the setpoint, float64[SP_SIZE] --------------------------------------------------------
SP_POS = 0  # ENU position, m, 3 slots
SP_YAW = 3  # heading, rad, counter-clockwise from east
SP_VEL_FF = 4  # ENU velocity feed-forward, m/s, 3 slots
SP_ACC_FF = 7  # ENU acceleration feed-forward, m/s^2, 3 slots
SP_SIZE = 10

# -- slots of the kernel tuple -------------------------------------------------------------
# Parameters (constant after construction).
K_PAR = 0  # float64[N_PAR], the scalars PAR_*
K_SCHED_PERIOD = 1  # float64[N_SCHED], loop periods, s
K_GAIN = 2  # float64[N_PID, N_GAIN], PID gains GAIN_* (NaN for None)
K_GAIN_SET = 3  # int64[N_PID, 2], whether the optional gains are set (GAIN_HAS_*)
K_INERTIA = 4  # float64[3, 3], inertia about the CoM in body FLU, kg m^2
K_ALLOCATION = 5  # float64[n, 4], A = pinv(B): wrench to rotor thrusts
K_EFFECTIVENESS = 6  # float64[4, n], B: rotor thrusts to wrench
K_ROTOR_LIMIT = 7  # float64[4, n], rows LIM_*: rotor thrust limits, N
# State (what CascadeController.reset() clears, plus the derivative-filter caches).
K_PID = 8  # float64[N_PID, N_PID_F], PID_* float state
K_PID_INT = 9  # int64[N_PID, N_PID_I], PID_* int state
K_SCHED = 10  # float64[N_SCHED, 2], SCHED_NEXT_S / SCHED_LAST_S (NaN for None)
K_SCHED_SET = 11  # int64[N_SCHED, 2], whether next_s / last_s are set
K_VEL_SP = 12  # float64[3], held velocity setpoint (position loop output), ENU m/s
K_ACC_SP = 13  # float64[3], held thrust acceleration setpoint incl. gravity, ENU m/s^2
K_QUAT_SP = 14  # float64[4], held attitude setpoint world <- body, w x y z
K_RATE_SP = 15  # float64[3], held body-rate setpoint, rad/s
K_TORQUE = 16  # float64[3], held body torque command, FLU N m
K_FLAGS = 17  # int64[N_FLAG], limit flags FLAG_*
K_LAST_TIME = 18  # float64[1], time of the last call, s (set iff FLAG_HAS_LAST_TIME)
K_MIX_THRUST = 19  # float64[n], held rotor thrusts of the last allocation, N
K_MIX_SAT = 20  # int64[4], saturation per wrench axis SAT_* of the last allocation
K_MIX_WRENCH = 21  # float64[2, 4], rows WRENCH_CMD / WRENCH_ACHIEVED, [N, N m, N m, N m]
K_MIX_FRACTION = 22  # float64[2], FRACTION_YAW / FRACTION_ATTITUDE of the last allocation
# Scratch (no meaning between calls): contiguous rows for the BLAS products.
K_WORK3 = 23  # float64[N_W3, 3]
K_WORK4 = 24  # float64[N_W4, 4]
K_WORK_ROTOR = 25  # float64[N_WR, n]
N_KERNEL = 26

PARAMETER_SLOTS = (K_PAR, K_SCHED_PERIOD, K_GAIN, K_GAIN_SET, K_INERTIA, K_ALLOCATION, K_EFFECTIVENESS, K_ROTOR_LIMIT)
STATE_SLOTS = (
    K_PID, K_PID_INT, K_SCHED, K_SCHED_SET, K_VEL_SP, K_ACC_SP, K_QUAT_SP, K_RATE_SP, K_TORQUE,
    K_FLAGS, K_LAST_TIME, K_MIX_THRUST, K_MIX_SAT, K_MIX_WRENCH, K_MIX_FRACTION,
)
SCRATCH_SLOTS = (K_WORK3, K_WORK4, K_WORK_ROTOR)

# K_PAR: scalar parameters. The reference's tolerances are read from its modules at
# construction rather than compiled in: numba's cache watches this file only, so a
# constant compiled in from another module could go stale.
PAR_MASS_KG = 0
PAR_GRAVITY_M_S2 = 1
PAR_WEIGHT_N = 2
PAR_TAN_MAX_TILT = 3  # tan of the tilt limit
PAR_MIN_VERTICAL_ACC_M_S2 = 4  # lowest vertical thrust acceleration of the setpoint
PAR_POS_XY_LIMIT_M_S = 5  # horizontal speed limit (norm), position.xy.output_limit
PAR_VEL_XY_LIMIT_M_S2 = 6  # horizontal acceleration limit (norm), velocity.xy.output_limit
PAR_DUE_TOLERANCE = 7  # schedule tolerance, fraction of the period (cascade._DUE_TOLERANCE)
PAR_SATURATION_RTOL = 8  # relative tolerance of the mixer's unmet-command test
N_PAR = 9

# Loops (row 3 * loop + axis of the PID arrays) and their schedules.
LOOP_POSITION = 0
LOOP_VELOCITY = 1
LOOP_ATTITUDE = 2
LOOP_RATE = 3
N_PID = 12
SCHED_POSITION = 0  # position and velocity loops
SCHED_ATTITUDE = 1
SCHED_RATE = 2  # rate loop and mixer
N_SCHED = 3
SCHED_NEXT_S = 0
SCHED_LAST_S = 1

# K_GAIN columns (units of the loop, see controllers.pid.PIDGains) and K_GAIN_SET columns.
GAIN_KP = 0
GAIN_KI = 1
GAIN_KD = 2
GAIN_EPSILON = 3  # NaN when None (then GAIN_HAS_EPSILON is 0)
GAIN_INTEGRATOR_LIMIT = 4
GAIN_OUTPUT_LIMIT = 5  # inf for the horizontal translational elements (norm-limited)
GAIN_D_CUTOFF_HZ = 6  # NaN when None (then GAIN_HAS_D_CUTOFF is 0)
N_GAIN = 7
GAIN_HAS_EPSILON = 0
GAIN_HAS_D_CUTOFF = 1

# K_PID columns (controllers.pid.PIDState and the PID's derivative-filter cache).
PID_INTEGRAL = 0
PID_PREV_MEASUREMENT = 1  # NaN when None (then PID_HAS_PREV is 0)
PID_DERIVATIVE = 2
PID_OUTPUT = 3
PID_ALPHA_DT_S = 4  # the dt the cached filter coefficient is for (NaN: none yet)
PID_ALPHA_FC_HZ = 5  # the cutoff it is for
PID_ALPHA = 6  # the cached coefficient 1 - exp(-2 pi fc dt)
N_PID_F = 7
# K_PID_INT columns.
PID_HAS_PREV = 0
PID_OUTPUT_SATURATION = 1  # +1, -1, 0
PID_INTEGRATING = 2  # 0/1
N_PID_I = 3

# K_FLAGS.
FLAG_SPEED_SAT = 0  # 2 slots: direction the speed limit cut, per horizontal axis
FLAG_ACC_SAT = 2  # 2 slots: direction the acceleration/tilt limit cut
FLAG_ACC_Z_SAT = 4  # vertical acceleration limit met (+1/-1/0)
FLAG_TILT_LIMITED = 5
FLAG_HAS_LAST_TIME = 6
N_FLAG = 7

# Mixer.
SAT_THRUST = 0
SAT_ROLL = 1
SAT_PITCH = 2
SAT_YAW = 3
WRENCH_CMD = 0
WRENCH_ACHIEVED = 1
FRACTION_YAW = 0
FRACTION_ATTITUDE = 1
LIM_LO = 0  # thrust_min_n
LIM_HI = 1  # thrust_max_n
LIM_LO_SLACK = 2  # thrust_min_n - feasibility slack
LIM_HI_SLACK = 3  # thrust_max_n + feasibility slack
# Scratch rows.
W3_OMEGA = 0
W3_ALPHA = 1
W3_J_OMEGA = 2
W3_J_ALPHA = 3
W3_BODY_Z = 4
W3_B1 = 5
N_W3 = 6
W4_QUAT = 0
W4_WRENCH = 1
N_W4 = 2
WR_F = 0
WR_F_THRUST = 1
WR_F_ATT = 2
WR_F_YAW = 3
WR_BASE = 4
WR_G = 5
WR_H = 6
WR_B = 7
N_WR = 8

# Literals of the reference, repeated (they are literals there too): the small-angle
# branch of the rotation vector (controllers.attitude), the absolute part of the mixer's
# unmet-command tolerance and its pair threshold (controllers.mixer).
_ROTVEC_SMALL = 1e-9
_SATURATION_ATOL = 1e-9
_PAIR_DB_MIN = 1e-12
_DBL_MIN = 2.2250738585072014e-308
# Veltkamp's splitting constant for float64, 2^27 + 1 (exact products without an FMA).
_SPLITTER = 134217729.0
# How this interpreter's math.hypot treats two subnormal coordinates (see hypot2).
_HYPOT_RESCALES_SUBNORMALS = sys.version_info >= (3, 12)


# -- Python's semantics of scalar helpers ------------------------------------------------------


@njit(cache=True)
def _py_max(a, b):
    """``max(a, b)`` of Python: ``b`` only if ``b > a`` (signed zeros, NaN as Python)."""
    return b if b > a else a


@njit(cache=True)
def _py_min(a, b):
    """``min(a, b)`` of Python: ``b`` only if ``b < a``."""
    return b if b < a else a


@njit(cache=True)
def _np_clip(x, lo, hi):
    """``np.clip`` of one float: ``min(max(x, lo), hi)`` with numpy's tie rules."""
    if not math.isnan(x):
        x = x if x > lo else lo
    if not math.isnan(x):
        x = x if x < hi else hi
    return x


@njit(cache=True)
def _sign(x):
    """``(x > 0.0) - (x < 0.0)`` as an int."""
    return (1 if x > 0.0 else 0) - (1 if x < 0.0 else 0)


@njit(cache=True)
def _two_product(a, b):
    """``(p, e)`` with ``p = fl(a b)`` and ``p + e = a b`` exactly (Dekker, Veltkamp split)."""
    p = a * b
    c = _SPLITTER * a
    a1 = c - (c - a)
    a2 = a - a1
    c = _SPLITTER * b
    b1 = c - (c - b)
    b2 = b - b1
    e = a2 * b2 - (((p - a1 * b1) - a2 * b1) - a1 * b2)
    return p, e


@njit(cache=True)
def _vector_norm2(x, y, mx):
    """CPython's ``vector_norm`` (Modules/mathmodule.c, 3.10 on) for two finite
    non-negative coordinates whose maximum ``mx > 0`` is at least 2^-1024."""
    max_e = math.frexp(mx)[1]
    scale = math.ldexp(1.0, -max_e)
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    for v in (x, y):
        v = v * scale  # lossless scaling
        hi, lo = _two_product(v, v)  # lossless squaring
        s = csum + hi  # dl_fast_sum(csum, hi)
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    d = csum - 1.0 + (frac1 + frac2)
    h += d / (2.0 * h)  # differential correction
    return h / scale


@njit(cache=True)
def hypot2(x, y):
    """``math.hypot(x, y)`` as CPython >= 3.10 computes it (its ``vector_norm``), for the
    compiled controller and estimator alike.

    The C library's ``hypot`` (what numba's ``math.hypot`` calls) differs from Python's in
    the last bit for ~0.5 % of arguments; this mirrors CPython's algorithm (lossless
    scaling, exact squares and sums, one differential correction) so that the norm limits
    cut at the same bit. Two subnormal coordinates follow the running interpreter's rule.
    Agreement with the running interpreter is a test of this module.
    """
    x = abs(x)
    y = abs(y)
    mx = 0.0
    if x > mx:
        mx = x
    if y > mx:
        mx = y
    if math.isinf(mx):
        return mx
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if mx == 0.0:
        return mx
    if math.frexp(mx)[1] < -1023:  # both subnormal (ldexp(1, -max_e) would overflow)
        if _HYPOT_RESCALES_SUBNORMALS:  # CPython 3.12 on: into the normal range first
            return _DBL_MIN * _vector_norm2(x / _DBL_MIN, y / _DBL_MIN, mx / _DBL_MIN)
        # CPython 3.10 and 3.11: divide by the maximum, compensated sum, no correction.
        csum = 1.0
        frac = 0.0
        for v in (x, y):
            v = v / mx
            v = v * v
            old = csum
            csum += v
            frac += (old - csum) + v
        return mx * math.sqrt(csum - 1.0 + frac)
    return _vector_norm2(x, y, mx)


# -- the elements --------------------------------------------------------------------------


@njit(cache=True)
def _check_dt(dt):
    """``PIDAxes.update_list``'s check of the loop's time step."""
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError("PID.update: dt must be positive and finite")


@njit(cache=True)
def schedule_due(sched, is_set, periods, due_tolerance, i, time_s):
    """:meth:`controllers.cascade._Schedule.due` of schedule ``i`` (``SCHED_*``).

    Args:
        sched, is_set, periods: the slots K_SCHED, K_SCHED_SET, K_SCHED_PERIOD.
        due_tolerance: ``PAR_DUE_TOLERANCE``, a fraction of the period.
        i: the schedule.
        time_s: the time of the call, s.

    Returns:
        ``(due, dt_s)``: whether the loop runs at ``time_s`` (then it is marked run) and
        the time elapsed since it last ran (its period at the first run).
    """
    period = periods[i]
    has_next = is_set[i, SCHED_NEXT_S] != 0
    if has_next and time_s < sched[i, SCHED_NEXT_S] - due_tolerance * period:
        return False, 0.0
    dt = period if is_set[i, SCHED_LAST_S] == 0 else time_s - sched[i, SCHED_LAST_S]
    sched[i, SCHED_LAST_S] = time_s
    is_set[i, SCHED_LAST_S] = 1
    nxt = period + (sched[i, SCHED_NEXT_S] if has_next else time_s)
    if nxt <= time_s + due_tolerance * period:
        # The caller skipped ticks: restart the grid from now instead of catching up
        # (within the due tolerance, as the reference).
        nxt = time_s + period
    sched[i, SCHED_NEXT_S] = nxt
    is_set[i, SCHED_NEXT_S] = 1
    return True, dt


@njit(cache=True)
def pid_step(
    gain, gain_set, st, st_i, j, setpoint, measurement, dt, has_rate, measurement_rate, feedforward, saturation
):
    """:meth:`controllers.pid.PID._step` of PID row ``j``: advance it one step.

    Args:
        gain, gain_set, st, st_i: the slots K_GAIN, K_GAIN_SET, K_PID, K_PID_INT.
        j: the PID row, ``3 * LOOP_* + axis``.
        setpoint, measurement: [E].
        dt: time step, s (checked by the caller).
        has_rate: whether ``measurement_rate`` ([E]/s) replaces differencing.
        feedforward: [U], inside the output limit.
        saturation: +1/-1/0, the direction in which the actuator downstream is saturated.

    Returns:
        The output, [U].
    """
    error = setpoint - measurement

    has_prev = st_i[j, PID_HAS_PREV] != 0
    if has_rate:
        raw_rate = measurement_rate
    elif not has_prev:
        # No history: a zero derivative rather than a kick from an unknown past.
        raw_rate = 0.0
    else:
        raw_rate = (measurement - st[j, PID_PREV_MEASUREMENT]) / dt
    if gain_set[j, GAIN_HAS_D_CUTOFF] == 0 or not has_prev:
        derivative = raw_rate
    else:
        fc = gain[j, GAIN_D_CUTOFF_HZ]
        if dt != st[j, PID_ALPHA_DT_S] or fc != st[j, PID_ALPHA_FC_HZ]:
            st[j, PID_ALPHA_DT_S] = dt
            st[j, PID_ALPHA_FC_HZ] = fc
            st[j, PID_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        d_prev = st[j, PID_DERIVATIVE]
        derivative = d_prev + st[j, PID_ALPHA] * (raw_rate - d_prev)
    st[j, PID_DERIVATIVE] = derivative
    st[j, PID_PREV_MEASUREMENT] = measurement
    st_i[j, PID_HAS_PREV] = 1

    p_term = gain[j, GAIN_KP] * error
    d_term = -gain[j, GAIN_KD] * derivative
    lim = gain[j, GAIN_OUTPUT_LIMIT]
    integral = st[j, PID_INTEGRAL]
    # Own saturation judged on the output before this step's increment.
    unclamped = p_term + integral + d_term + feedforward
    own = 1 if unclamped > lim else (-1 if unclamped < -lim else 0)

    separated = gain_set[j, GAIN_HAS_EPSILON] != 0 and abs(error) > gain[j, GAIN_EPSILON]
    blocked = (own * error > 0.0) or (saturation * error > 0.0)
    ki = gain[j, GAIN_KI]
    integrating = ki > 0.0 and not separated and not blocked
    st_i[j, PID_INTEGRATING] = 1 if integrating else 0
    if integrating:
        ilim = gain[j, GAIN_INTEGRATOR_LIMIT]
        integral = _py_min(_py_max(integral + ki * error * dt, -ilim), ilim)
        st[j, PID_INTEGRAL] = integral

    u = p_term + integral + d_term + feedforward
    if u > lim:
        u = lim
        st_i[j, PID_OUTPUT_SATURATION] = 1
    elif u < -lim:
        u = -lim
        st_i[j, PID_OUTPUT_SATURATION] = -1
    else:
        st_i[j, PID_OUTPUT_SATURATION] = 0
    st[j, PID_OUTPUT] = u
    return u


@njit(cache=True)
def _pid_reset(gain, st, st_i):
    """``PIDAxes.reset()`` of every loop: a fresh ``PIDState`` (the filter cache is kept)."""
    for j in range(N_PID):
        lim = gain[j, GAIN_INTEGRATOR_LIMIT]
        st[j, PID_INTEGRAL] = _py_min(_py_max(0.0, -lim), lim)
        st[j, PID_PREV_MEASUREMENT] = math.nan
        st[j, PID_DERIVATIVE] = 0.0
        st[j, PID_OUTPUT] = 0.0
        st_i[j, PID_HAS_PREV] = 0
        st_i[j, PID_OUTPUT_SATURATION] = 0
        st_i[j, PID_INTEGRATING] = 0


@njit(cache=True)
def limit_norm_xy(x, y, limit):
    """``cascade._limit_norm_xy``: scale ``(x, y)`` to a norm of at most ``limit``.

    Returns:
        ``(cut_x, cut_y, x, y)``: per axis the direction (+1/-1) in which it was cut, else
        0, and the (scaled) components.
    """
    norm = hypot2(x, y)
    if norm <= limit:
        return 0, 0, x, y
    s = limit / norm
    x *= s
    y *= s
    return _sign(x), _sign(y), x, y


# -- attitude geometry (controllers.attitude) ------------------------------------------------


@njit(cache=True)
def _rows_to_quat(m00, m01, m02, m10, m11, m12, m20, m21, m22, q):
    """``attitude._rows_to_quat``: the unit quaternion (``w >= 0``) of a rotation matrix,
    written into ``q`` (contiguous float64[4])."""
    d0 = 1.0 + m00 + m11 + m22
    d1 = 1.0 + m00 - m11 - m22
    d2 = 1.0 - m00 + m11 - m22
    d3 = 1.0 - m00 - m11 + m22
    # The first largest (d.index(max(d))).
    kk = 0
    dk = d0
    if d1 > dk:
        kk, dk = 1, d1
    if d2 > dk:
        kk, dk = 2, d2
    if d3 > dk:
        kk, dk = 3, d3
    r = 0.5 * math.sqrt(_py_max(dk, 0.0))  # |q_k|
    s = 0.25 / r
    sk0, sk1, sk2 = m21 - m12, m02 - m20, m10 - m01  # 4 w (x, y, z)
    sy0, sy1, sy2 = m01 + m10, m02 + m20, m12 + m21  # 4 (xy, xz, yz)
    if kk == 0:
        q[0], q[1], q[2], q[3] = r, sk0 * s, sk1 * s, sk2 * s
    elif kk == 1:
        q[0], q[1], q[2], q[3] = sk0 * s, r, sy0 * s, sy1 * s
    elif kk == 2:
        q[0], q[1], q[2], q[3] = sk1 * s, sy0 * s, r, sy2 * s
    else:
        q[0], q[1], q[2], q[3] = sk2 * s, sy1 * s, sy2 * s, r
    n = math.sqrt(np.dot(q, q))  # the reference's BLAS dot
    for i in range(4):
        q[i] = q[i] / n
    if not q[0] >= 0.0:
        for i in range(4):
            q[i] = -q[i]


@njit(cache=True)
def attitude_from_thrust(thrust_dir, yaw_rad, quat_out, b1, q):
    """:func:`controllers.attitude.attitude_from_thrust` into ``quat_out`` (float64[4]).

    ``thrust_dir`` (contiguous float64[3]) is the desired body +z in ENU, any positive
    length, positive up component; the heading is ``yaw_rad``. ``b1`` (float64[3]) and
    ``q`` (float64[4]) are contiguous scratch.
    """
    n3 = math.sqrt(np.dot(thrust_dir, thrust_dir))
    z0 = thrust_dir[0] / n3
    z1 = thrust_dir[1] / n3
    z2 = thrust_dir[2] / n3
    y0 = -math.sin(yaw_rad)
    y1 = math.cos(yaw_rad)
    # b1 = y_c x b3 with y_c = (y0, y1, 0), the zero terms kept as in the reference.
    b1[0] = y1 * z2 - 0.0 * z1
    b1[1] = 0.0 * z0 - y0 * z2
    b1[2] = y0 * z1 - y1 * z0
    nb = math.sqrt(np.dot(b1, b1))
    x0 = b1[0] / nb
    x1 = b1[1] / nb
    x2 = b1[2] / nb
    w0 = z1 * x2 - z2 * x1
    w1 = z2 * x0 - z0 * x2
    w2 = z0 * x1 - z1 * x0
    _rows_to_quat(x0, w0, z0, x1, w1, z1, x2, w2, z2, q)
    for i in range(4):
        quat_out[i] = q[i]


@njit(cache=True)
def attitude_error_body(w, x, y, z, bw, bx, by, bz):
    """:func:`controllers.attitude.attitude_error_body`: ``log(q^-1 (x) q_sp)`` in body
    axes, rad, as ``(ex, ey, ez)``; ``q = (w, x, y, z)``, ``q_sp = (bw, bx, by, bz)``."""
    aw, ax, ay, az = w, -x, -y, -z
    qw = aw * bw - ax * bx - ay * by - az * bz
    qx = aw * bx + ax * bw + ay * bz - az * by
    qy = aw * by + ay * bw + az * bx - ax * bz
    qz = aw * bz + az * bw + ax * by - ay * bx
    if qw < 0.0:
        qw, qx, qy, qz = -qw, -qx, -qy, -qz
    s = math.sqrt(qx * qx + qy * qy + qz * qz)
    if s < _ROTVEC_SMALL:
        return 2.0 * qx, 2.0 * qy, 2.0 * qz
    c = 2.0 * math.atan2(s, qw) / s
    return qx * c, qy * c, qz * c


# -- the mixer (controllers.mixer.Mixer.allocate) --------------------------------------------


@njit(cache=True)
def _fraction_interval(base, direction, lo, hi):
    """``mixer._fraction_interval``: the interval of ``s`` with ``lo <= base + s direction
    <= hi`` for every rotor, ``(s_lo, s_hi)`` (empty: ``s_lo > s_hi``)."""
    s_lo = -math.inf
    s_hi = math.inf
    for i in range(base.shape[0]):
        b_i = base[i]
        d_i = direction[i]
        l_i = lo[i]
        h_i = hi[i]
        if d_i > 0.0:
            s_lo = _py_max(s_lo, (l_i - b_i) / d_i)
            s_hi = _py_min(s_hi, (h_i - b_i) / d_i)
        elif d_i < 0.0:
            s_lo = _py_max(s_lo, (h_i - b_i) / d_i)
            s_hi = _py_min(s_hi, (l_i - b_i) / d_i)
        elif not (l_i <= b_i and b_i <= h_i):
            return 1.0, 0.0
    return s_lo, s_hi


@njit(cache=True)
def mixer_allocate(A, B, lim, rtol, work, w, thrust, sat, wrench, fraction):
    """:meth:`controllers.mixer.Mixer.allocate` of the wrench ``w`` (contiguous float64[4],
    ``[thrust_z N, tau_x, tau_y, tau_z N m]``): rotor thrusts within the limits, yaw given up
    first, then a collective shift, then roll/pitch scaled.

    Args:
        A, B, lim: the slots K_ALLOCATION, K_EFFECTIVENESS, K_ROTOR_LIMIT.
        rtol: ``PAR_SATURATION_RTOL``.
        work: K_WORK_ROTOR, scratch.
        w: the wrench.
        thrust, sat, wrench, fraction: the result slots K_MIX_THRUST, K_MIX_SAT,
            K_MIX_WRENCH, K_MIX_FRACTION, written.

    Raises:
        ValueError: a non-finite wrench.
    """
    for i in range(4):
        if not math.isfinite(w[i]):
            raise ValueError("Mixer.allocate: expected a finite wrench of shape (4,)")
    lo = lim[LIM_LO]
    hi = lim[LIM_HI]
    lo_s = lim[LIM_LO_SLACK]
    hi_s = lim[LIM_HI_SLACK]
    n = A.shape[0]
    for i in range(4):
        wrench[WRENCH_CMD, i] = w[i]
    f = work[WR_F]
    np.dot(A, w, f)  # the reference's BLAS product
    feasible = True
    for i in range(n):
        if not (lo_s[i] <= f[i] and f[i] <= hi_s[i]):
            feasible = False
            break
    if feasible:
        for i in range(n):
            thrust[i] = _py_min(_py_max(f[i], lo[i]), hi[i])
        for i in range(4):
            wrench[WRENCH_ACHIEVED, i] = w[i]
            sat[i] = 0
        fraction[FRACTION_YAW] = 1.0
        fraction[FRACTION_ATTITUDE] = 1.0
        return

    f_thrust = work[WR_F_THRUST]
    f_att = work[WR_F_ATT]
    f_yaw = work[WR_F_YAW]
    base = work[WR_BASE]
    for i in range(n):
        f_thrust[i] = A[i, 0] * w[0]  # u = A[:, 0]
        f_att[i] = A[i, 1] * w[1] + A[i, 2] * w[2]
        f_yaw[i] = A[i, 3] * w[3]
        base[i] = f_thrust[i] + f_att[i]

    # 1. Thrust, roll and pitch exactly, with as much of the yaw as fits.
    kappa = 1.0
    lam_lo, lam_hi = _fraction_interval(base, f_yaw, lo_s, hi_s)
    if not (lam_lo <= lam_hi and lam_hi >= 0.0 and lam_lo <= 1.0):
        # 2. Not even with yaw given up: roll/pitch with a collective shift t (units of u):
        # g_i <= t + kappa b_i <= h_i; each pair with b_j > b_i bounds kappa.
        g = work[WR_G]
        h = work[WR_H]
        b = work[WR_B]
        for i in range(n):
            u_i = A[i, 0]
            g[i] = (lo[i] - f_thrust[i]) / u_i
            h[i] = (hi[i] - f_thrust[i]) / u_i
            b[i] = f_att[i] / u_i
        bound = math.inf  # np.min(slack[pairs] / db[pairs], initial=np.inf)
        for i in range(n):
            for j in range(n):
                db = b[j] - b[i]
                if db > _PAIR_DB_MIN:
                    r = (h[j] - g[i]) / db
                    if r < bound or math.isnan(r):
                        bound = r
        kappa = _np_clip(bound, 0.0, 1.0)
        t_low = -math.inf  # np.max(g - kappa * b)
        t_high = math.inf  # np.min(h - kappa * b)
        for i in range(n):
            lo_i = g[i] - kappa * b[i]
            hi_i = h[i] - kappa * b[i]
            if lo_i > t_low or math.isnan(lo_i):
                t_low = lo_i
            if hi_i < t_high or math.isnan(hi_i):
                t_high = hi_i
        # The smallest change of collective thrust that fits (0 if none is needed).
        if t_low <= t_high:
            t = _py_min(_py_max(0.0, t_low), t_high)
        else:
            t = 0.5 * (t_low + t_high)
        for i in range(n):
            base[i] = f_thrust[i] + t * A[i, 0] + kappa * f_att[i]
        lam_lo, lam_hi = _fraction_interval(base, f_yaw, lo_s, hi_s)
    # 3. The largest yaw fraction in [0, 1] that fits (the yaw never reverses).
    lam = _py_min(_py_max(lam_hi, 0.0), 1.0) if lam_lo <= lam_hi else 0.0

    for i in range(n):
        thrust[i] = _np_clip(base[i] + lam * f_yaw[i], lo[i], hi[i])
    achieved = wrench[WRENCH_ACHIEVED]
    np.dot(B, thrust, achieved)
    for i in range(4):
        diff = w[i] - achieved[i]
        tol = rtol * abs(w[i]) + _SATURATION_ATOL
        sat[i] = 1 if diff > tol else (-1 if diff < -tol else 0)
    fraction[FRACTION_YAW] = lam
    fraction[FRACTION_ATTITUDE] = kappa


@njit(cache=True)
def kernel_allocate(k, w):
    """:func:`mixer_allocate` of the wrench ``w`` into the kernel's result slots."""
    mixer_allocate(
        k[K_ALLOCATION], k[K_EFFECTIVENESS], k[K_ROTOR_LIMIT], k[K_PAR][PAR_SATURATION_RTOL], k[K_WORK_ROTOR],
        w, k[K_MIX_THRUST], k[K_MIX_SAT], k[K_MIX_WRENCH], k[K_MIX_FRACTION],
    )


# -- the loops (CascadeController._run_*) ----------------------------------------------------


@njit(cache=True)
def _run_position(k, est, sp, dt):
    """``CascadeController._run_position``: position and velocity loops, limits, attitude
    setpoint."""
    par = k[K_PAR]
    flags = k[K_FLAGS]
    gain, gain_set, st, st_i = k[K_GAIN], k[K_GAIN_SET], k[K_PID], k[K_PID_INT]
    # Limits met downstream at the last run freeze the integrators in their direction.
    thrust_sat = k[K_MIX_SAT][SAT_THRUST]
    acc_sat_x = flags[FLAG_ACC_SAT]
    acc_sat_y = flags[FLAG_ACC_SAT + 1]
    speed_sat_x = flags[FLAG_SPEED_SAT]
    speed_sat_y = flags[FLAG_SPEED_SAT + 1]
    z_sat = thrust_sat if thrust_sat != 0 else flags[FLAG_ACC_Z_SAT]  # `thrust_sat or acc_z_sat`
    pos_sat_x = speed_sat_x if speed_sat_x != 0 else acc_sat_x
    pos_sat_y = speed_sat_y if speed_sat_y != 0 else acc_sat_y
    vx = est[EST_VEL]
    vy = est[EST_VEL + 1]
    vz = est[EST_VEL + 2]

    _check_dt(dt)
    jp = 3 * LOOP_POSITION
    # The derivative term (if any) uses the estimated velocity.
    v0 = pid_step(gain, gain_set, st, st_i, jp, sp[SP_POS], est[EST_POS], dt, True, vx, sp[SP_VEL_FF], pos_sat_x)
    v1 = pid_step(
        gain, gain_set, st, st_i, jp + 1, sp[SP_POS + 1], est[EST_POS + 1], dt, True, vy, sp[SP_VEL_FF + 1], pos_sat_y
    )
    v2 = pid_step(
        gain, gain_set, st, st_i, jp + 2, sp[SP_POS + 2], est[EST_POS + 2], dt, True, vz, sp[SP_VEL_FF + 2], z_sat
    )
    cut_x, cut_y, v0, v1 = limit_norm_xy(v0, v1, par[PAR_POS_XY_LIMIT_M_S])
    flags[FLAG_SPEED_SAT] = cut_x
    flags[FLAG_SPEED_SAT + 1] = cut_y

    _check_dt(dt)
    jv = 3 * LOOP_VELOCITY
    a0 = pid_step(gain, gain_set, st, st_i, jv, v0, vx, dt, False, 0.0, sp[SP_ACC_FF], acc_sat_x)
    a1 = pid_step(gain, gain_set, st, st_i, jv + 1, v1, vy, dt, False, 0.0, sp[SP_ACC_FF + 1], acc_sat_y)
    a2 = pid_step(gain, gain_set, st, st_i, jv + 2, v2, vz, dt, False, 0.0, sp[SP_ACC_FF + 2], thrust_sat)
    min_vertical = par[PAR_MIN_VERTICAL_ACC_M_S2]
    acc_z = a2 + par[PAR_GRAVITY_M_S2]
    a2 = _py_max(acc_z, min_vertical)
    flags[FLAG_ACC_Z_SAT] = -1 if acc_z < min_vertical else st_i[jv + 2, PID_OUTPUT_SATURATION]
    # Altitude first: the tilt limit scales the horizontal part, never the vertical.
    max_h = _py_min(par[PAR_VEL_XY_LIMIT_M_S2], a2 * par[PAR_TAN_MAX_TILT])
    cut_x, cut_y, a0, a1 = limit_norm_xy(a0, a1, max_h)
    flags[FLAG_ACC_SAT] = cut_x
    flags[FLAG_ACC_SAT + 1] = cut_y
    flags[FLAG_TILT_LIMITED] = 1 if (cut_x != 0 or cut_y != 0) else 0

    vel_sp = k[K_VEL_SP]
    vel_sp[0], vel_sp[1], vel_sp[2] = v0, v1, v2
    acc_sp = k[K_ACC_SP]
    acc_sp[0], acc_sp[1], acc_sp[2] = a0, a1, a2
    attitude_from_thrust(acc_sp, sp[SP_YAW], k[K_QUAT_SP], k[K_WORK3][W3_B1], k[K_WORK4][W4_QUAT])


@njit(cache=True)
def _run_attitude(k, est, dt):
    """``CascadeController._run_attitude``: attitude error to the body-rate setpoint."""
    q_sp = k[K_QUAT_SP]
    ex, ey, ez = attitude_error_body(
        est[EST_QUAT], est[EST_QUAT + 1], est[EST_QUAT + 2], est[EST_QUAT + 3],
        q_sp[0], q_sp[1], q_sp[2], q_sp[3],
    )
    sat = k[K_MIX_SAT]
    gain, gain_set, st, st_i = k[K_GAIN], k[K_GAIN_SET], k[K_PID], k[K_PID_INT]
    _check_dt(dt)
    ja = 3 * LOOP_ATTITUDE
    # Measurement: the attitude relative to the setpoint (-error); its rate: the gyro.
    r0 = pid_step(gain, gain_set, st, st_i, ja, 0.0, -ex, dt, True, est[EST_OMEGA], 0.0, sat[SAT_ROLL])
    r1 = pid_step(gain, gain_set, st, st_i, ja + 1, 0.0, -ey, dt, True, est[EST_OMEGA + 1], 0.0, sat[SAT_PITCH])
    r2 = pid_step(gain, gain_set, st, st_i, ja + 2, 0.0, -ez, dt, True, est[EST_OMEGA + 2], 0.0, sat[SAT_YAW])
    rate_sp = k[K_RATE_SP]
    rate_sp[0], rate_sp[1], rate_sp[2] = r0, r1, r2


@njit(cache=True)
def _run_rate(k, est, dt):
    """``CascadeController._run_rate``: rate loop, torque, collective thrust, mixer."""
    work3 = k[K_WORK3]
    omega = work3[W3_OMEGA]
    for i in range(3):
        omega[i] = est[EST_OMEGA + i]
    wx, wy, wz = omega[0], omega[1], omega[2]
    rate_sp = k[K_RATE_SP]
    sat = k[K_MIX_SAT]
    gain, gain_set, st, st_i = k[K_GAIN], k[K_GAIN_SET], k[K_PID], k[K_PID_INT]
    _check_dt(dt)
    jr = 3 * LOOP_RATE
    alpha = work3[W3_ALPHA]
    alpha[0] = pid_step(gain, gain_set, st, st_i, jr, rate_sp[0], wx, dt, False, 0.0, 0.0, sat[SAT_ROLL])
    alpha[1] = pid_step(gain, gain_set, st, st_i, jr + 1, rate_sp[1], wy, dt, False, 0.0, 0.0, sat[SAT_PITCH])
    alpha[2] = pid_step(gain, gain_set, st, st_i, jr + 2, rate_sp[2], wz, dt, False, 0.0, 0.0, sat[SAT_YAW])
    J = k[K_INERTIA]
    h = work3[W3_J_OMEGA]
    np.dot(J, omega, h)  # the reference's BLAS products
    tau = work3[W3_J_ALPHA]
    np.dot(J, alpha, tau)
    hx, hy, hz = h[0], h[1], h[2]
    torque = k[K_TORQUE]
    # J alpha + omega x (J omega): the gyroscopic torque the rotating body needs.
    torque[0] = tau[0] + (wy * hz - wz * hy)
    torque[1] = tau[1] + (wz * hx - wx * hz)
    torque[2] = tau[2] + (wx * hy - wy * hx)
    # Collective thrust: the thrust setpoint on the current body z axis.
    qw, qx, qy, qz = est[EST_QUAT], est[EST_QUAT + 1], est[EST_QUAT + 2], est[EST_QUAT + 3]
    body_z = work3[W3_BODY_Z]
    body_z[0] = 2.0 * (qx * qz + qw * qy)
    body_z[1] = 2.0 * (qy * qz - qw * qx)
    body_z[2] = 1.0 - 2.0 * (qx * qx + qy * qy)
    thrust = _py_max(k[K_PAR][PAR_MASS_KG] * np.dot(k[K_ACC_SP], body_z), 0.0)
    w = k[K_WORK4][W4_WRENCH]
    w[0], w[1], w[2], w[3] = thrust, torque[0], torque[1], torque[2]
    kernel_allocate(k, w)


# -- the entry points ------------------------------------------------------------------------


@njit(cache=True)
def cascade_reset(k):
    """The state of :meth:`CascadeController.reset`: integrators, filters, holds,
    schedules cleared, the mixer's result that of the weight alone."""
    _pid_reset(k[K_GAIN], k[K_PID], k[K_PID_INT])
    sched = k[K_SCHED]
    is_set = k[K_SCHED_SET]
    for i in range(N_SCHED):
        for c in range(2):
            sched[i, c] = math.nan
            is_set[i, c] = 0
    par = k[K_PAR]
    for i in range(3):
        k[K_VEL_SP][i] = 0.0
        k[K_ACC_SP][i] = 0.0
        k[K_RATE_SP][i] = 0.0
        k[K_TORQUE][i] = 0.0
    k[K_ACC_SP][2] = par[PAR_GRAVITY_M_S2]
    q_sp = k[K_QUAT_SP]
    q_sp[0], q_sp[1], q_sp[2], q_sp[3] = 1.0, 0.0, 0.0, 0.0
    flags = k[K_FLAGS]
    for i in range(N_FLAG):
        flags[i] = 0
    k[K_LAST_TIME][0] = math.nan
    w = k[K_WORK4][W4_WRENCH]
    w[0], w[1], w[2], w[3] = par[PAR_WEIGHT_N], 0.0, 0.0, 0.0
    kernel_allocate(k, w)


@njit(cache=True)
def cascade_update_thrust(k, est, sp, time_s, thrust_out):
    """:meth:`CascadeController.update_thrust`: run the loops due at ``time_s`` and write
    the rotor thrusts (N, actuator order, float64[n]) into ``thrust_out``.

    Args:
        k: :attr:`CompiledCascade.kernel`.
        est: the estimated state, float64[EST_SIZE] (``est[EST_T]`` is not read).
        sp: the setpoint, float64[SP_SIZE].
        time_s: the time of the state, s; non-decreasing from call to call.
        thrust_out: float64[n], written; between runs of the rate loop the last thrusts.

    Raises:
        ValueError: time going backwards, wrong array sizes, a non-positive loop step, a
            non-finite wrench.
    """
    if est.shape[0] != EST_SIZE or sp.shape[0] != SP_SIZE:
        raise ValueError("cascade_update_thrust: est and sp must have EST_SIZE and SP_SIZE elements")
    thrust = k[K_MIX_THRUST]
    n = thrust.shape[0]
    if thrust_out.shape[0] != n:
        raise ValueError("cascade_update_thrust: thrust_out must have n_rotors elements")
    flags = k[K_FLAGS]
    last = k[K_LAST_TIME]
    if flags[FLAG_HAS_LAST_TIME] != 0 and time_s < last[0]:
        raise ValueError("CascadeController.update: time went backwards")
    last[0] = time_s
    flags[FLAG_HAS_LAST_TIME] = 1
    sched, is_set, periods = k[K_SCHED], k[K_SCHED_SET], k[K_SCHED_PERIOD]
    tol = k[K_PAR][PAR_DUE_TOLERANCE]
    due, dt = schedule_due(sched, is_set, periods, tol, SCHED_POSITION, time_s)
    if due:
        _run_position(k, est, sp, dt)
    due, dt = schedule_due(sched, is_set, periods, tol, SCHED_ATTITUDE, time_s)
    if due:
        _run_attitude(k, est, dt)
    due, dt = schedule_due(sched, is_set, periods, tol, SCHED_RATE, time_s)
    if due:
        _run_rate(k, est, dt)
    for i in range(n):
        thrust_out[i] = thrust[i]


# -- Python side -------------------------------------------------------------------------------


def pack_state(state_like: VehicleStateLike, out: NDArray | None = None, *, time_s: float | None = None) -> NDArray:
    """A state estimate as the kernel's ``est`` layout, float64[EST_SIZE].

    Args:
        state_like: an object with ``pos_enu_m``, ``vel_enu_m_s``, ``quat_wxyz``,
            ``omega_body_rad_s`` (and ``time_s``, as ``sim.state.VehicleState``).
        out: an array to fill (float64[EST_SIZE]); default a new one.
        time_s: the time, s; default ``state_like.time_s`` (required where the state
            has none, as :class:`controllers.cascade.VehicleStateLike`).

    Raises:
        ValueError: no time (neither ``time_s`` nor ``state_like.time_s``), a wrong ``out``.
    """
    if time_s is None:
        time_s = getattr(state_like, "time_s", None)
        if time_s is None:
            raise ValueError("pack_state: the state has no time_s; pass time_s")
    if out is None:
        out = np.empty(EST_SIZE)
    elif out.shape != (EST_SIZE,) or out.dtype != np.float64:
        raise ValueError(f"pack_state: out must be float64[{EST_SIZE}], got {out.dtype}{out.shape}")
    out[EST_T] = time_s
    out[EST_POS:EST_POS + 3] = state_like.pos_enu_m
    out[EST_VEL:EST_VEL + 3] = state_like.vel_enu_m_s
    out[EST_QUAT:EST_QUAT + 4] = state_like.quat_wxyz
    out[EST_OMEGA:EST_OMEGA + 3] = state_like.omega_body_rad_s
    return out


def pack_setpoint(setpoint: Setpoint, out: NDArray | None = None) -> NDArray:
    """A :class:`controllers.cascade.Setpoint` as the kernel's ``sp`` layout, float64[SP_SIZE].

    Raises:
        ValueError: a wrong ``out``.
    """
    if out is None:
        out = np.empty(SP_SIZE)
    elif out.shape != (SP_SIZE,) or out.dtype != np.float64:
        raise ValueError(f"pack_setpoint: out must be float64[{SP_SIZE}], got {out.dtype}{out.shape}")
    out[SP_POS:SP_POS + 3] = setpoint.pos_enu_m
    out[SP_YAW] = setpoint.yaw_rad
    out[SP_VEL_FF:SP_VEL_FF + 3] = setpoint.vel_ff_enu_m_s
    out[SP_ACC_FF:SP_ACC_FF + 3] = setpoint.acc_ff_enu_m_s2
    return out


def _optional(value: float | None) -> tuple[float, int]:
    """An optional number as (value or NaN, is-set flag)."""
    return (math.nan, 0) if value is None else (float(value), 1)


def _kernel_of(controller: CascadeController) -> tuple[NDArray, ...]:
    """The kernel tuple holding a copy of ``controller``'s parameters and complete state.

    Reads the reference's private attributes on purpose: this is the one place that
    knows how the readable model stores its state, and the tests compare through it.
    """
    c = controller
    airframe = c.airframe
    mixer = c.mixer
    n = airframe.n_rotors
    k: list[NDArray | None] = [None] * N_KERNEL

    par = np.zeros(N_PAR)
    par[PAR_MASS_KG] = airframe.mass_kg
    par[PAR_GRAVITY_M_S2] = airframe.gravity_m_s2
    par[PAR_WEIGHT_N] = airframe.weight_n
    par[PAR_TAN_MAX_TILT] = c._tan_max_tilt
    par[PAR_MIN_VERTICAL_ACC_M_S2] = c._min_vertical_acc
    par[PAR_POS_XY_LIMIT_M_S] = c.gains.position.xy.output_limit
    par[PAR_VEL_XY_LIMIT_M_S2] = c.gains.velocity.xy.output_limit
    par[PAR_DUE_TOLERANCE] = _cascade._DUE_TOLERANCE
    par[PAR_SATURATION_RTOL] = _mixer._SATURATION_RTOL
    k[K_PAR] = par

    schedules = (c._pos_schedule, c._att_schedule, c._rate_schedule)
    k[K_SCHED_PERIOD] = np.array([s.period_s for s in schedules], dtype=np.float64)
    sched = np.full((N_SCHED, 2), math.nan)
    sched_set = np.zeros((N_SCHED, 2), dtype=np.int64)
    for i, s in enumerate(schedules):
        sched[i, SCHED_NEXT_S], sched_set[i, SCHED_NEXT_S] = _optional(s.next_s)
        sched[i, SCHED_LAST_S], sched_set[i, SCHED_LAST_S] = _optional(s.last_s)
    k[K_SCHED] = sched
    k[K_SCHED_SET] = sched_set

    gain = np.zeros((N_PID, N_GAIN))
    gain_set = np.zeros((N_PID, 2), dtype=np.int64)
    pid_f = np.zeros((N_PID, N_PID_F))
    pid_i = np.zeros((N_PID, N_PID_I), dtype=np.int64)
    loops = {LOOP_POSITION: c._position, LOOP_VELOCITY: c._velocity, LOOP_ATTITUDE: c._attitude, LOOP_RATE: c._rate}
    for loop, axes in loops.items():
        for axis, pid in enumerate(axes.axes):
            j = 3 * loop + axis
            g, s = pid.gains, pid.state
            gain[j, GAIN_KP], gain[j, GAIN_KI], gain[j, GAIN_KD] = g.kp, g.ki, g.kd
            gain[j, GAIN_EPSILON], gain_set[j, GAIN_HAS_EPSILON] = _optional(g.epsilon)
            gain[j, GAIN_INTEGRATOR_LIMIT] = g.integrator_limit
            gain[j, GAIN_OUTPUT_LIMIT] = g.output_limit
            gain[j, GAIN_D_CUTOFF_HZ], gain_set[j, GAIN_HAS_D_CUTOFF] = _optional(g.d_cutoff_hz)
            pid_f[j, PID_INTEGRAL] = s.integral
            pid_f[j, PID_PREV_MEASUREMENT], pid_i[j, PID_HAS_PREV] = _optional(s.prev_measurement)
            pid_f[j, PID_DERIVATIVE] = s.derivative
            pid_f[j, PID_OUTPUT] = s.output
            pid_f[j, PID_ALPHA_DT_S] = pid._alpha_dt
            pid_f[j, PID_ALPHA_FC_HZ] = pid._alpha_fc
            pid_f[j, PID_ALPHA] = pid._alpha
            pid_i[j, PID_OUTPUT_SATURATION] = s.output_saturation
            pid_i[j, PID_INTEGRATING] = 1 if s.integrating else 0
    k[K_GAIN], k[K_GAIN_SET], k[K_PID], k[K_PID_INT] = gain, gain_set, pid_f, pid_i

    k[K_INERTIA] = np.array(c._J, dtype=np.float64, order="C")
    k[K_ALLOCATION] = np.array(mixer._A, dtype=np.float64, order="C")
    k[K_EFFECTIVENESS] = np.array(mixer._B, dtype=np.float64, order="C")
    k[K_ROTOR_LIMIT] = np.array([mixer._lo, mixer._hi, mixer._lo_slack, mixer._hi_slack], dtype=np.float64)

    k[K_VEL_SP] = np.array(c._vel_sp, dtype=np.float64)
    k[K_ACC_SP] = np.array(c._acc_sp, dtype=np.float64)
    k[K_QUAT_SP] = np.array(c._quat_sp, dtype=np.float64)
    k[K_RATE_SP] = np.array(c._rate_sp, dtype=np.float64)
    k[K_TORQUE] = np.array(c._torque, dtype=np.float64)
    flags = np.zeros(N_FLAG, dtype=np.int64)
    flags[FLAG_SPEED_SAT:FLAG_SPEED_SAT + 2] = c._speed_sat
    flags[FLAG_ACC_SAT:FLAG_ACC_SAT + 2] = c._acc_sat
    flags[FLAG_ACC_Z_SAT] = c._acc_z_sat
    flags[FLAG_TILT_LIMITED] = 1 if c._tilt_limited else 0
    last_time, flags[FLAG_HAS_LAST_TIME] = _optional(c._last_time_s)
    k[K_FLAGS] = flags
    k[K_LAST_TIME] = np.array([last_time])

    m = c._mixer_result
    k[K_MIX_THRUST] = np.array(m.thrust_n, dtype=np.float64)
    k[K_MIX_SAT] = np.array(c._mixer_sat, dtype=np.int64)  # what the loops read
    k[K_MIX_WRENCH] = np.array([m.wrench_cmd, m.wrench_achieved], dtype=np.float64)
    k[K_MIX_FRACTION] = np.array([m.yaw_fraction, m.attitude_fraction], dtype=np.float64)

    k[K_WORK3] = np.zeros((N_W3, 3))
    k[K_WORK4] = np.zeros((N_W4, 4))
    k[K_WORK_ROTOR] = np.zeros((N_WR, n))
    assert all(a is not None and a.flags.c_contiguous for a in k)
    return tuple(k)


class CompiledCascade:
    """The cascade controller as numba kernels over one tuple of arrays.

    Args:
        airframe: mass, inertia and rotor geometry.
        gains: the gains; default :func:`controllers.gains.load_gains`.

    Attributes:
        kernel: the tuple of arrays (parameters, state, scratch; slots ``K_*``) to pass to
            :func:`cascade_update_thrust` and :func:`cascade_reset`. The arrays are the
            controller's state: mutated in place, never replaced.
    """

    def __init__(self, airframe: Airframe, gains: CascadeGains | None = None) -> None:
        # The parameters are derived by the reference itself (horizontal output limits
        # lifted onto the norm, pinv of the effectiveness, periods...) and copied: one
        # derivation, and a state that is that of a freshly reset controller by
        # construction.
        self._load(CascadeController(airframe, gains))

    def _load(self, controller: CascadeController) -> None:
        self.airframe = controller.airframe
        self.gains = controller.gains
        self.kernel = _kernel_of(controller)
        self._est = np.zeros(EST_SIZE)
        self._sp = np.zeros(SP_SIZE)

    @classmethod
    def from_controller(cls, controller: CascadeController) -> CompiledCascade:
        """A compiled copy of a reference controller with its complete current state
        (integrators, filters and their caches, holds, schedules, limit flags, mixer
        result, last time): run on the same inputs, both give the same thrusts.

        Raises:
            ValueError: the controller is in rate mode (``set_rate_mode``), which the
                compiled twin does not have.
        """
        if controller.rate_mode is not None:
            raise ValueError("CompiledCascade.from_controller: the controller is in rate mode, "
                             "which the compiled twin does not have")
        self = cls.__new__(cls)
        self._load(controller)
        return self

    @property
    def n_rotors(self) -> int:
        """Number of rotors (length of the thrust vector)."""
        return int(self.kernel[K_MIX_THRUST].shape[0])

    def reset(self) -> None:
        """:meth:`CascadeController.reset`, via :func:`cascade_reset`."""
        cascade_reset(self.kernel)

    def update_thrust(self, state_like: VehicleStateLike, setpoint: Setpoint, time_s: float) -> NDArray:
        """:meth:`CascadeController.update_thrust` via :func:`cascade_update_thrust`.

        Returns:
            The rotor thrusts, N, (n,), a new array.

        Raises:
            ValueError: time going backwards (as the reference).
        """
        est = pack_state(state_like, self._est, time_s=time_s)
        sp = pack_setpoint(setpoint, self._sp)
        thrust = np.empty(self.n_rotors)
        cascade_update_thrust(self.kernel, est, sp, float(time_s), thrust)
        return thrust
