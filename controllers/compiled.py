"""The compiled twin of :meth:`controllers.cascade.CascadeController.update_thrust`.

The Python classes (:mod:`controllers.cascade`, :mod:`controllers.pid`,
:mod:`controllers.mixer`, :mod:`controllers.attitude`) are the readable model of the
flight controller; this module runs the same computation, branch for branch and in the
same order of floating-point operations, as numba ``nopython`` kernels, so that the fused
flight loop can call it at the IMU rate without the interpreter (~0.17 us a call instead
of ~65 us). The tests (``tests/test_compiled_cascade.py``) hold it to the reference: the
same rotor thrusts, bit for bit, over long random sequences that drive every branch (integral
separation, directional anti-windup, speed/acceleration/tilt limits, mixer saturation
with yaw given up first, multi-rate scheduling). A change to the reference must be
mirrored here; the tests say where.

"The same operations in the same order" extends to the library calls. The products
with the inertia, the thrust's projection on the body z axis and the mixer's matrix
products are explicit sums of scalar products in both, in the same order
(:func:`controllers.cascade.mat3_vec`, ``controllers.mixer._mat_vec``; numba without
``fastmath`` neither reorders nor fuses them), and so are the norms of the attitude
setpoint's vectors (:mod:`controllers.attitude`: sums of squares, then the square root);
:func:`hypot2` is CPython's ``math.hypot``. No BLAS call is left on either side, so the
thrusts and the complete state agree bit for bit.

Layout of the data (every index a module-level int, a compile-time constant in numba):

* Estimated state ``est``, float64[:data:`EST_SIZE`]: ``[t, px, py, pz, vx, vy, vz, qw,
  qx, qy, qz, wx, wy, wz]``: time s (not read by the kernel, which takes the time as an
  argument), ENU position m, ENU velocity m/s, attitude world <- body (FLU) as a unit
  quaternion w x y z, body rates rad/s (FLU). Build it with :func:`pack_state`.
* Setpoint ``sp``, float64[:data:`SP_SIZE`]: ``[px, py, pz, yaw, vff_x, vff_y, vff_z,
  aff_x, aff_y, aff_z]``: ENU position m, heading rad (counter-clockwise from east),
  velocity feed-forward m/s, acceleration feed-forward m/s^2. Build it with
  :func:`pack_setpoint`.
* The controller, :attr:`CompiledCascade.kernel`: one tuple of float64 numpy arrays
  (parameters, state and scratch, slots ``K_*``), passed as a single argument to
  :func:`cascade_update_thrust` and :func:`cascade_reset`, which other ``@njit`` code (the
  fused flight loop) may call from inside its own compiled code; :func:`kernel_state`
  reads the state out of it.

The controller's twelve PID elements are rows of ``K_PID`` (gains and state side by
side, as a ``controllers.pid.PID`` holds both), row ``3 * loop + axis`` with the loops
:data:`LOOP_POSITION`, :data:`LOOP_VELOCITY`, :data:`LOOP_ATTITUDE`, :data:`LOOP_RATE`
(axes: ENU x, y, z for the first two, body roll, pitch, yaw for the others); the rotors
are rows of ``K_ROTOR``. Optional numbers of the reference (``None``) are NaN: alone for
the gains (which are never NaN otherwise), with a 0/1 flag beside it for the state (where
NaN could be a value). Integers (flags, saturation directions) are held as floats, which
represent them exactly.

Speed: the entry points unpack the tuple once and hand each loop only the arrays it uses.
numba counts references to every array passed to a compiled function that is not inlined
(an atomic increment and decrement per array and call) unless its optimiser can prove
them redundant; hence few arrays per call (:func:`pid_step` takes one), and on the path
of every IMU sample (the attitude and rate loops) the loops and their PID steps are
inlined into :func:`cascade_update_thrust`, which leaves one compiled call per rate tick,
:func:`mixer_allocate`. None of the loops raises: the entry point checks the time steps
and the wrench, as the reference does before it changes anything.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from controllers import cascade as _cascade
from controllers import mixer as _mixer
from controllers.cascade import CascadeController, Setpoint, VehicleStateLike
from controllers.gains import CascadeGains
from core.pymath import hypot2
from core.pymath import np_clip as _np_clip
from core.pymath import py_max as _py_max
from core.pymath import py_min as _py_min
from core.pymath import sign as _sign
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
# Eight arrays, most of them the twin of one object of the reference (a PID element is a
# row of K_PID with its gains and its state, as controllers.pid.PID holds both; a loop
# schedule a row of K_SCHED; a rotor of the mixer a row of K_ROTOR): few arrays, since
# every array handed to a compiled function that is not inlined costs an atomic
# reference-count increment and decrement, and the loops take only those they use.
K_PAR = 0  # float64[N_PAR], the scalar parameters PAR_*
K_INERTIA = 1  # float64[3, 3], inertia about the CoM in body FLU, kg m^2
K_PID = 2  # float64[N_PID, N_PID_COL], per PID element its gains GAIN_* and state PID_*
K_SCHED = 3  # float64[N_SCHED, N_SCHED_COL], per loop schedule its period and state SCHED_*
K_HOLD = 4  # float64[N_HOLD], the held setpoints, torque, limit flags, last time (HOLD_*)
K_ROTOR = 5  # float64[n, N_ROTOR_COL], per rotor its allocation, limits, held thrust, scratch
K_MIX_OUT = 6  # float64[N_MIX_OUT], the rest of the last allocation's result (MIX_*)
K_WORK = 7  # float64[N_WORK, 4], scratch rows (WORK_*) of the attitude setpoint
N_KERNEL = 8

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

# Loops (row 3 * loop + axis of K_PID) and their schedules (rows of K_SCHED).
LOOP_POSITION = 0
LOOP_VELOCITY = 1
LOOP_ATTITUDE = 2
LOOP_RATE = 3
N_PID = 12
SCHED_POSITION = 0  # position and velocity loops
SCHED_ATTITUDE = 1
SCHED_RATE = 2  # rate loop and mixer
N_SCHED = 3

# K_PID columns. Gains (constant; units of the loop, see controllers.pid.PIDGains):
GAIN_KP = 0
GAIN_KI = 1
GAIN_KD = 2
GAIN_EPSILON = 3  # NaN when None (no integral separation)
GAIN_INTEGRATOR_LIMIT = 4
GAIN_OUTPUT_LIMIT = 5  # inf for the horizontal translational elements (norm-limited)
GAIN_D_CUTOFF_HZ = 6  # NaN when None (no derivative filter)
# State (controllers.pid.PIDState and the PID's derivative-filter cache), floats first:
PID_INTEGRAL = 7
PID_PREV_MEASUREMENT = 8  # NaN when None (then PID_HAS_PREV is 0)
PID_DERIVATIVE = 9
PID_OUTPUT = 10
PID_ALPHA_DT_S = 11  # the dt the cached filter coefficient is for (NaN: none yet)
PID_ALPHA_FC_HZ = 12  # the cutoff it is for
PID_ALPHA = 13  # the cached coefficient 1 - exp(-2 pi fc dt)
# ... then the integers, held as floats (exact): columns PID_FLAGS on.
PID_FLAGS = 14
PID_HAS_PREV = 14  # 0/1
PID_OUTPUT_SATURATION = 15  # +1, -1, 0
PID_INTEGRATING = 16  # 0/1
N_PID_COL = 17

# K_SCHED columns (controllers.cascade._Schedule): the period, then next_s and last_s (NaN
# for None) and, from SCHED_FLAGS on, whether they are set (0/1).
SCHED_PERIOD_S = 0
SCHED_NEXT_S = 1
SCHED_LAST_S = 2
SCHED_FLAGS = 3
SCHED_HAS_NEXT = 3
SCHED_HAS_LAST = 4
N_SCHED_COL = 5

# K_HOLD slots (CascadeController's holds), floats first ...
HOLD_VEL_SP = 0  # 3 slots: velocity setpoint (position loop output), ENU m/s
HOLD_ACC_SP = 3  # 3 slots: thrust acceleration setpoint incl. gravity, ENU m/s^2
HOLD_QUAT_SP = 6  # 4 slots: attitude setpoint world <- body, w x y z
HOLD_RATE_SP = 10  # 3 slots: body-rate setpoint, rad/s
HOLD_TORQUE = 13  # 3 slots: body torque command, FLU N m
HOLD_LAST_TIME = 16  # time of the last call, s (NaN until HOLD_HAS_LAST_TIME)
# ... then the limit flags, integers held as floats (exact): slots HOLD_FLAGS on.
HOLD_FLAGS = 17
HOLD_SPEED_SAT = 17  # 2 slots: direction the speed limit cut, per horizontal axis
HOLD_ACC_SAT = 19  # 2 slots: direction the acceleration/tilt limit cut
HOLD_ACC_Z_SAT = 21  # vertical acceleration limit met (+1/-1/0)
HOLD_TILT_LIMITED = 22  # 0/1
HOLD_HAS_LAST_TIME = 23  # 0/1
N_HOLD = 24

# K_ROTOR columns, row i for rotor i (controllers.mixer.Mixer). Constant:
ROTOR_A = 0  # 4 columns: row i of A = pinv(B), wrench to this rotor's thrust
ROTOR_B = 4  # 4 columns: column i of B, this rotor's thrust to the wrench
ROTOR_LO = 8  # thrust_min_n, N
ROTOR_HI = 9  # thrust_max_n, N
ROTOR_LO_SLACK = 10  # thrust_min_n - feasibility slack, N
ROTOR_HI_SLACK = 11  # thrust_max_n + feasibility slack, N
# State: the thrust of the last allocation, N.
ROTOR_THRUST = 12
# Scratch of the allocation (no meaning between calls).
ROTOR_F = 13  # A w
ROTOR_F_THRUST = 14
ROTOR_F_ATT = 15
ROTOR_F_YAW = 16
ROTOR_BASE = 17
ROTOR_G = 18
ROTOR_H = 19
ROTOR_RATIO = 20  # f_att / u
N_ROTOR_COL = 21

# K_MIX_OUT slots (controllers.mixer.MixerResult, but its thrusts, which are in K_ROTOR).
MIX_WRENCH_CMD = 0  # 4 slots: [thrust N, tau_x, tau_y, tau_z N m] requested
MIX_WRENCH_ACHIEVED = 4  # 4 slots: B thrust
MIX_FRACTION_YAW = 8
MIX_FRACTION_ATTITUDE = 9
MIX_FLAGS = 10  # from here on integers held as floats (exact):
MIX_SAT = 10  # 4 slots: saturation per wrench axis (+1/-1/0), offsets SAT_*
N_MIX_OUT = 14
SAT_THRUST = 0
SAT_ROLL = 1
SAT_PITCH = 2
SAT_YAW = 3

# K_WORK rows: contiguous float64[4] scratch of the attitude setpoint.
WORK_THRUST_DIR = 0  # the acceleration setpoint (3 of the 4 slots)
WORK_B1 = 1  # body x before normalisation (3 of the 4 slots)
WORK_QUAT = 2  # the attitude setpoint before normalisation
N_WORK = 3

# Literals of the reference, repeated (they are literals there too): the small-angle
# branch of the rotation vector (controllers.attitude), the absolute part of the mixer's
# unmet-command tolerance and its pair threshold (controllers.mixer).
_ROTVEC_SMALL = 1e-9
_SATURATION_ATOL = 1e-9
_PAIR_DB_MIN = 1e-12
@njit(cache=True)
def mat3_vec(m, x, y, z):
    """:func:`controllers.cascade.mat3_vec`: ``m (x, y, z)`` of a float64[3, 3], each
    component the left-to-right sum ``(m_i0 x + m_i1 y) + m_i2 z``, as ``(u, v, w)``."""
    return (
        m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
        m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
        m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
    )


# -- the elements --------------------------------------------------------------------------


@njit(cache=True)
def _check_dt(dt):
    """``PIDAxes.update_list``'s check of the loop's time step."""
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError("PID.update: dt must be positive and finite")


@njit(cache=True)
def _check_wrench(w0, w1, w2, w3):
    """``Mixer.allocate``'s check of the wrench."""
    if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2) and math.isfinite(w3)):
        raise ValueError("Mixer.allocate: expected a finite wrench of shape (4,)")


@njit(cache=True)
def schedule_due(sched, i, due_tolerance, time_s):
    """:meth:`controllers.cascade._Schedule.due` of schedule ``i`` (``SCHED_*``).

    Args:
        sched: the slot K_SCHED.
        i: the schedule, its row.
        due_tolerance: ``PAR_DUE_TOLERANCE``, a fraction of the period.
        time_s: the time of the call, s.

    Returns:
        ``(due, dt_s)``: whether the loop runs at ``time_s`` (then it is marked run) and
        the time elapsed since it last ran (its period at the first run).
    """
    period = sched[i, SCHED_PERIOD_S]
    has_next = sched[i, SCHED_HAS_NEXT] != 0.0
    if has_next and time_s < sched[i, SCHED_NEXT_S] - due_tolerance * period:
        return False, 0.0
    dt = period if sched[i, SCHED_HAS_LAST] == 0.0 else time_s - sched[i, SCHED_LAST_S]
    sched[i, SCHED_LAST_S] = time_s
    sched[i, SCHED_HAS_LAST] = 1.0
    nxt = period + (sched[i, SCHED_NEXT_S] if has_next else time_s)
    if nxt <= time_s + due_tolerance * period:
        # The caller skipped ticks: restart the grid from now instead of catching up
        # (within the due tolerance, as the reference).
        nxt = time_s + period
    sched[i, SCHED_NEXT_S] = nxt
    sched[i, SCHED_HAS_NEXT] = 1.0
    return True, dt


@njit(cache=True)
def pid_step(pid, j, setpoint, measurement, dt, has_rate, measurement_rate, feedforward, saturation):
    """:meth:`controllers.pid.PID._step` of PID element ``j``: advance it one step.

    Its one array argument (the element's gains and state are a row of it) keeps the call
    free of reference counting.

    Args:
        pid: the slot K_PID.
        j: the element, its row ``3 * LOOP_* + axis``.
        setpoint, measurement: [E].
        dt: time step, s (checked by the caller).
        has_rate: whether ``measurement_rate`` ([E]/s) replaces differencing.
        feedforward: [U], inside the output limit.
        saturation: +1/-1/0 (a float), the direction in which the actuator downstream is
            saturated.

    Returns:
        The output, [U].
    """
    error = setpoint - measurement

    has_prev = pid[j, PID_HAS_PREV] != 0.0
    if has_rate:
        raw_rate = measurement_rate
    elif not has_prev:
        # No history: a zero derivative rather than a kick from an unknown past.
        raw_rate = 0.0
    else:
        raw_rate = (measurement - pid[j, PID_PREV_MEASUREMENT]) / dt
    fc = pid[j, GAIN_D_CUTOFF_HZ]
    if math.isnan(fc) or not has_prev:  # no filter (d_cutoff_hz None), or no history
        derivative = raw_rate
    else:
        if dt != pid[j, PID_ALPHA_DT_S] or fc != pid[j, PID_ALPHA_FC_HZ]:
            pid[j, PID_ALPHA_DT_S] = dt
            pid[j, PID_ALPHA_FC_HZ] = fc
            pid[j, PID_ALPHA] = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        d_prev = pid[j, PID_DERIVATIVE]
        derivative = d_prev + pid[j, PID_ALPHA] * (raw_rate - d_prev)
    pid[j, PID_DERIVATIVE] = derivative
    pid[j, PID_PREV_MEASUREMENT] = measurement
    pid[j, PID_HAS_PREV] = 1.0

    p_term = pid[j, GAIN_KP] * error
    d_term = -pid[j, GAIN_KD] * derivative
    lim = pid[j, GAIN_OUTPUT_LIMIT]
    integral = pid[j, PID_INTEGRAL]
    # Own saturation judged on the output before this step's increment.
    unclamped = p_term + integral + d_term + feedforward
    own = 1.0 if unclamped > lim else (-1.0 if unclamped < -lim else 0.0)

    eps = pid[j, GAIN_EPSILON]
    separated = not math.isnan(eps) and abs(error) > eps  # epsilon None: never
    blocked = (own * error > 0.0) or (saturation * error > 0.0)
    ki = pid[j, GAIN_KI]
    integrating = ki > 0.0 and not separated and not blocked
    pid[j, PID_INTEGRATING] = 1.0 if integrating else 0.0
    if integrating:
        ilim = pid[j, GAIN_INTEGRATOR_LIMIT]
        integral = _py_min(_py_max(integral + ki * error * dt, -ilim), ilim)
        pid[j, PID_INTEGRAL] = integral

    u = p_term + integral + d_term + feedforward
    if u > lim:
        u = lim
        pid[j, PID_OUTPUT_SATURATION] = 1.0
    elif u < -lim:
        u = -lim
        pid[j, PID_OUTPUT_SATURATION] = -1.0
    else:
        pid[j, PID_OUTPUT_SATURATION] = 0.0
    pid[j, PID_OUTPUT] = u
    return u


# The same step inlined by numba where the calls are on the rate path (the attitude and
# rate loops, 250 Hz: no call, no reference counting); the position loop (50 Hz) calls
# pid_step, which keeps the compile time down (each inlined copy is compiled anew).
_pid_step_inline = njit(cache=True, inline="always")(pid_step.py_func)


@njit(cache=True)
def _pid_reset(pid):
    """``PIDAxes.reset()`` of every loop: a fresh ``PIDState`` (the filter cache is kept)."""
    for j in range(N_PID):
        lim = pid[j, GAIN_INTEGRATOR_LIMIT]
        pid[j, PID_INTEGRAL] = _py_min(_py_max(0.0, -lim), lim)
        pid[j, PID_PREV_MEASUREMENT] = math.nan
        pid[j, PID_DERIVATIVE] = 0.0
        pid[j, PID_OUTPUT] = 0.0
        pid[j, PID_HAS_PREV] = 0.0
        pid[j, PID_OUTPUT_SATURATION] = 0.0
        pid[j, PID_INTEGRATING] = 0.0


@njit(cache=True)
def limit_norm_xy(x, y, limit):
    """``cascade._limit_norm_xy``: scale ``(x, y)`` to a norm of at most ``limit``.

    Returns:
        ``(cut_x, cut_y, x, y)``: per axis the direction (+1.0/-1.0) in which it was cut,
        else 0.0, and the (scaled) components.
    """
    norm = hypot2(x, y)
    if norm <= limit:
        return 0.0, 0.0, x, y
    s = limit / norm
    x *= s
    y *= s
    return float(_sign(x)), float(_sign(y)), x, y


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
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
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
    n3 = math.sqrt(thrust_dir[0] * thrust_dir[0] + thrust_dir[1] * thrust_dir[1] + thrust_dir[2] * thrust_dir[2])
    z0 = thrust_dir[0] / n3
    z1 = thrust_dir[1] / n3
    z2 = thrust_dir[2] / n3
    y0 = -math.sin(yaw_rad)
    y1 = math.cos(yaw_rad)
    # b1 = y_c x b3 with y_c = (y0, y1, 0), the zero terms kept as in the reference.
    b1[0] = y1 * z2 - 0.0 * z1
    b1[1] = 0.0 * z0 - y0 * z2
    b1[2] = y0 * z1 - y1 * z0
    nb = math.sqrt(b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2])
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
def _fraction_interval(rotor, base_col, direction_col):
    """``mixer._fraction_interval`` with the rotor limits widened by the feasibility slack:
    the interval of ``s`` with ``lo <= base + s direction <= hi`` for every rotor, ``(s_lo,
    s_hi)`` (empty: ``s_lo > s_hi``); ``base`` and ``direction`` are columns of K_ROTOR."""
    s_lo = -math.inf
    s_hi = math.inf
    for i in range(rotor.shape[0]):
        b_i = rotor[i, base_col]
        d_i = rotor[i, direction_col]
        l_i = rotor[i, ROTOR_LO_SLACK]
        h_i = rotor[i, ROTOR_HI_SLACK]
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
def mixer_allocate(rotor, out, rtol, w0, w1, w2, w3):
    """:meth:`controllers.mixer.Mixer.allocate` of the wrench ``(w0, w1, w2, w3)`` =
    ``[thrust_z N, tau_x, tau_y, tau_z N m]``, finite (checked by the caller): rotor
    thrusts within the limits, yaw given up first, then a collective shift, then
    roll/pitch scaled.

    Args:
        rotor: the slot K_ROTOR: the allocation and limits, read; the thrusts
            (``ROTOR_THRUST``) and the scratch columns, written.
        out: the slot K_MIX_OUT, written: the wrench commanded and achieved, the
            saturation flags, the yaw and roll/pitch fractions.
        rtol: ``PAR_SATURATION_RTOL``.
    """
    n = rotor.shape[0]
    out[MIX_WRENCH_CMD] = w0
    out[MIX_WRENCH_CMD + 1] = w1
    out[MIX_WRENCH_CMD + 2] = w2
    out[MIX_WRENCH_CMD + 3] = w3
    feasible = True
    for i in range(n):
        # A w, in mixer._mat_vec's order.
        f = (rotor[i, ROTOR_A] * w0 + rotor[i, ROTOR_A + 1] * w1 + rotor[i, ROTOR_A + 2] * w2
             + rotor[i, ROTOR_A + 3] * w3)
        rotor[i, ROTOR_F] = f
        if not (rotor[i, ROTOR_LO_SLACK] <= f and f <= rotor[i, ROTOR_HI_SLACK]):
            feasible = False
    if feasible:
        for i in range(n):
            rotor[i, ROTOR_THRUST] = _py_min(_py_max(rotor[i, ROTOR_F], rotor[i, ROTOR_LO]), rotor[i, ROTOR_HI])
        out[MIX_WRENCH_ACHIEVED] = w0
        out[MIX_WRENCH_ACHIEVED + 1] = w1
        out[MIX_WRENCH_ACHIEVED + 2] = w2
        out[MIX_WRENCH_ACHIEVED + 3] = w3
        for a in range(4):
            out[MIX_SAT + a] = 0.0
        out[MIX_FRACTION_YAW] = 1.0
        out[MIX_FRACTION_ATTITUDE] = 1.0
        return

    for i in range(n):
        f_thrust = rotor[i, ROTOR_A] * w0  # u = A[:, 0]
        f_att = rotor[i, ROTOR_A + 1] * w1 + rotor[i, ROTOR_A + 2] * w2
        rotor[i, ROTOR_F_THRUST] = f_thrust
        rotor[i, ROTOR_F_ATT] = f_att
        rotor[i, ROTOR_F_YAW] = rotor[i, ROTOR_A + 3] * w3
        rotor[i, ROTOR_BASE] = f_thrust + f_att

    # 1. Thrust, roll and pitch exactly, with as much of the yaw as fits.
    kappa = 1.0
    lam_lo, lam_hi = _fraction_interval(rotor, ROTOR_BASE, ROTOR_F_YAW)
    if not (lam_lo <= lam_hi and lam_hi >= 0.0 and lam_lo <= 1.0):
        # 2. Not even with yaw given up: roll/pitch with a collective shift t (units of u):
        # g_i <= t + kappa b_i <= h_i; each pair with b_j > b_i bounds kappa.
        for i in range(n):
            u_i = rotor[i, ROTOR_A]
            f_thrust = rotor[i, ROTOR_F_THRUST]
            rotor[i, ROTOR_G] = (rotor[i, ROTOR_LO] - f_thrust) / u_i
            rotor[i, ROTOR_H] = (rotor[i, ROTOR_HI] - f_thrust) / u_i
            rotor[i, ROTOR_RATIO] = rotor[i, ROTOR_F_ATT] / u_i
        bound = math.inf  # np.min(slack[pairs] / db[pairs], initial=np.inf)
        for i in range(n):
            for j in range(n):
                db = rotor[j, ROTOR_RATIO] - rotor[i, ROTOR_RATIO]
                if db > _PAIR_DB_MIN:
                    r = (rotor[j, ROTOR_H] - rotor[i, ROTOR_G]) / db
                    if r < bound or math.isnan(r):
                        bound = r
        kappa = _np_clip(bound, 0.0, 1.0)
        t_low = -math.inf  # np.max(g - kappa * b)
        t_high = math.inf  # np.min(h - kappa * b)
        for i in range(n):
            b_i = rotor[i, ROTOR_RATIO]
            lo_i = rotor[i, ROTOR_G] - kappa * b_i
            hi_i = rotor[i, ROTOR_H] - kappa * b_i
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
            rotor[i, ROTOR_BASE] = rotor[i, ROTOR_F_THRUST] + t * rotor[i, ROTOR_A] + kappa * rotor[i, ROTOR_F_ATT]
        lam_lo, lam_hi = _fraction_interval(rotor, ROTOR_BASE, ROTOR_F_YAW)
    # 3. The largest yaw fraction in [0, 1] that fits (the yaw never reverses).
    lam = _py_min(_py_max(lam_hi, 0.0), 1.0) if lam_lo <= lam_hi else 0.0

    for i in range(n):
        rotor[i, ROTOR_THRUST] = _np_clip(rotor[i, ROTOR_BASE] + lam * rotor[i, ROTOR_F_YAW], rotor[i, ROTOR_LO],
                                          rotor[i, ROTOR_HI])
    for a in range(4):
        achieved = rotor[0, ROTOR_B + a] * rotor[0, ROTOR_THRUST]  # B thrust, in mixer._mat_vec's order
        for i in range(1, n):
            achieved = achieved + rotor[i, ROTOR_B + a] * rotor[i, ROTOR_THRUST]
        out[MIX_WRENCH_ACHIEVED + a] = achieved
        w_a = out[MIX_WRENCH_CMD + a]
        diff = w_a - achieved
        tol = rtol * abs(w_a) + _SATURATION_ATOL
        out[MIX_SAT + a] = 1.0 if diff > tol else (-1.0 if diff < -tol else 0.0)
    out[MIX_FRACTION_YAW] = lam
    out[MIX_FRACTION_ATTITUDE] = kappa


@njit(cache=True)
def kernel_allocate(k, w):
    """:func:`mixer_allocate` of the wrench ``w`` (float64[4]) into the kernel's result slots.

    Raises:
        ValueError: a non-finite wrench, or not 4 numbers.
    """
    if w.shape[0] != 4:
        raise ValueError("Mixer.allocate: expected a finite wrench of shape (4,)")
    w0, w1, w2, w3 = w[0], w[1], w[2], w[3]
    _check_wrench(w0, w1, w2, w3)
    mixer_allocate(k[K_ROTOR], k[K_MIX_OUT], k[K_PAR][PAR_SATURATION_RTOL], w0, w1, w2, w3)


# -- the loops (CascadeController._run_*) ----------------------------------------------------
# Each takes the arrays it reads or writes, and the time step checked by the caller (as
# PIDAxes.update_list checks it before any element steps); none raises. The attitude and
# rate loops, which run at every IMU sample, are inlined into cascade_update_thrust with
# their PID steps: per rate tick, the mixer is the one compiled call left.


@njit(cache=True)
def _run_position(par, pid, hold, mix_out, work, est, sp, dt):
    """``CascadeController._run_position``: position and velocity loops, limits, attitude
    setpoint (written to ``hold``)."""
    # Limits met downstream at the last run freeze the integrators in their direction.
    thrust_sat = mix_out[MIX_SAT + SAT_THRUST]
    acc_sat_x = hold[HOLD_ACC_SAT]
    acc_sat_y = hold[HOLD_ACC_SAT + 1]
    speed_sat_x = hold[HOLD_SPEED_SAT]
    speed_sat_y = hold[HOLD_SPEED_SAT + 1]
    z_sat = thrust_sat if thrust_sat != 0.0 else hold[HOLD_ACC_Z_SAT]  # `thrust_sat or acc_z_sat`
    pos_sat_x = speed_sat_x if speed_sat_x != 0.0 else acc_sat_x
    pos_sat_y = speed_sat_y if speed_sat_y != 0.0 else acc_sat_y
    vx = est[EST_VEL]
    vy = est[EST_VEL + 1]
    vz = est[EST_VEL + 2]

    jp = 3 * LOOP_POSITION
    # The derivative term (if any) uses the estimated velocity.
    v0 = pid_step(pid, jp, sp[SP_POS], est[EST_POS], dt, True, vx, sp[SP_VEL_FF], pos_sat_x)
    v1 = pid_step(pid, jp + 1, sp[SP_POS + 1], est[EST_POS + 1], dt, True, vy, sp[SP_VEL_FF + 1], pos_sat_y)
    v2 = pid_step(pid, jp + 2, sp[SP_POS + 2], est[EST_POS + 2], dt, True, vz, sp[SP_VEL_FF + 2], z_sat)
    cut_x, cut_y, v0, v1 = limit_norm_xy(v0, v1, par[PAR_POS_XY_LIMIT_M_S])
    hold[HOLD_SPEED_SAT] = cut_x
    hold[HOLD_SPEED_SAT + 1] = cut_y

    jv = 3 * LOOP_VELOCITY
    a0 = pid_step(pid, jv, v0, vx, dt, False, 0.0, sp[SP_ACC_FF], acc_sat_x)
    a1 = pid_step(pid, jv + 1, v1, vy, dt, False, 0.0, sp[SP_ACC_FF + 1], acc_sat_y)
    a2 = pid_step(pid, jv + 2, v2, vz, dt, False, 0.0, sp[SP_ACC_FF + 2], thrust_sat)
    min_vertical = par[PAR_MIN_VERTICAL_ACC_M_S2]
    acc_z = a2 + par[PAR_GRAVITY_M_S2]
    a2 = _py_max(acc_z, min_vertical)
    hold[HOLD_ACC_Z_SAT] = -1.0 if acc_z < min_vertical else pid[jv + 2, PID_OUTPUT_SATURATION]
    # Altitude first: the tilt limit scales the horizontal part, never the vertical.
    max_h = _py_min(par[PAR_VEL_XY_LIMIT_M_S2], a2 * par[PAR_TAN_MAX_TILT])
    cut_x, cut_y, a0, a1 = limit_norm_xy(a0, a1, max_h)
    hold[HOLD_ACC_SAT] = cut_x
    hold[HOLD_ACC_SAT + 1] = cut_y
    hold[HOLD_TILT_LIMITED] = 1.0 if (cut_x != 0.0 or cut_y != 0.0) else 0.0

    hold[HOLD_VEL_SP], hold[HOLD_VEL_SP + 1], hold[HOLD_VEL_SP + 2] = v0, v1, v2
    hold[HOLD_ACC_SP], hold[HOLD_ACC_SP + 1], hold[HOLD_ACC_SP + 2] = a0, a1, a2
    thrust_dir = work[WORK_THRUST_DIR, :3]
    thrust_dir[0], thrust_dir[1], thrust_dir[2] = a0, a1, a2
    attitude_from_thrust(thrust_dir, sp[SP_YAW], hold[HOLD_QUAT_SP:HOLD_QUAT_SP + 4], work[WORK_B1, :3],
                         work[WORK_QUAT])


@njit(cache=True, inline="always")  # into cascade_update_thrust
def _run_attitude(pid, hold, mix_out, est, dt):
    """``CascadeController._run_attitude``: attitude error to the body-rate setpoint
    (written to ``hold``)."""
    ex, ey, ez = attitude_error_body(
        est[EST_QUAT], est[EST_QUAT + 1], est[EST_QUAT + 2], est[EST_QUAT + 3],
        hold[HOLD_QUAT_SP], hold[HOLD_QUAT_SP + 1], hold[HOLD_QUAT_SP + 2], hold[HOLD_QUAT_SP + 3],
    )
    ja = 3 * LOOP_ATTITUDE
    # Measurement: the attitude relative to the setpoint (-error); its rate: the gyro.
    r0 = _pid_step_inline(pid, ja, 0.0, -ex, dt, True, est[EST_OMEGA], 0.0, mix_out[MIX_SAT + SAT_ROLL])
    r1 = _pid_step_inline(pid, ja + 1, 0.0, -ey, dt, True, est[EST_OMEGA + 1], 0.0, mix_out[MIX_SAT + SAT_PITCH])
    r2 = _pid_step_inline(pid, ja + 2, 0.0, -ez, dt, True, est[EST_OMEGA + 2], 0.0, mix_out[MIX_SAT + SAT_YAW])
    hold[HOLD_RATE_SP], hold[HOLD_RATE_SP + 1], hold[HOLD_RATE_SP + 2] = r0, r1, r2


@njit(cache=True, inline="always")  # into cascade_update_thrust
def _run_rate(par, J, pid, hold, mix_out, est, dt):
    """``CascadeController._run_rate`` up to the mixer: rate loop, torque (written to
    ``hold``), collective thrust.

    Returns:
        The wrench for the mixer, ``(thrust N, tau_x, tau_y, tau_z N m)``.
    """
    wx, wy, wz = est[EST_OMEGA], est[EST_OMEGA + 1], est[EST_OMEGA + 2]
    jr = 3 * LOOP_RATE
    sat = MIX_SAT
    alpha0 = _pid_step_inline(pid, jr, hold[HOLD_RATE_SP], wx, dt, False, 0.0, 0.0, mix_out[sat + SAT_ROLL])
    alpha1 = _pid_step_inline(pid, jr + 1, hold[HOLD_RATE_SP + 1], wy, dt, False, 0.0, 0.0, mix_out[sat + SAT_PITCH])
    alpha2 = _pid_step_inline(pid, jr + 2, hold[HOLD_RATE_SP + 2], wz, dt, False, 0.0, 0.0, mix_out[sat + SAT_YAW])
    hx, hy, hz = mat3_vec(J, wx, wy, wz)
    tx, ty, tz = mat3_vec(J, alpha0, alpha1, alpha2)
    # J alpha + omega x (J omega): the gyroscopic torque the rotating body needs.
    tx = tx + (wy * hz - wz * hy)
    ty = ty + (wz * hx - wx * hz)
    tz = tz + (wx * hy - wy * hx)
    hold[HOLD_TORQUE], hold[HOLD_TORQUE + 1], hold[HOLD_TORQUE + 2] = tx, ty, tz
    # Collective thrust: the thrust setpoint on the current body z axis.
    qw, qx, qy, qz = est[EST_QUAT], est[EST_QUAT + 1], est[EST_QUAT + 2], est[EST_QUAT + 3]
    bx = 2.0 * (qx * qz + qw * qy)
    by = 2.0 * (qy * qz - qw * qx)
    bz = 1.0 - 2.0 * (qx * qx + qy * qy)
    proj = hold[HOLD_ACC_SP] * bx + hold[HOLD_ACC_SP + 1] * by + hold[HOLD_ACC_SP + 2] * bz  # cascade.dot3
    thrust = _py_max(par[PAR_MASS_KG] * proj, 0.0)
    return thrust, tx, ty, tz


# -- the entry points ------------------------------------------------------------------------


@njit(cache=True)
def cascade_reset(k):
    """The state of :meth:`CascadeController.reset`: integrators, filters, holds,
    schedules cleared, the mixer's result that of the weight alone."""
    par, _, pid, sched, hold, rotor, mix_out, _ = k
    _pid_reset(pid)
    for i in range(N_SCHED):
        sched[i, SCHED_NEXT_S] = math.nan
        sched[i, SCHED_LAST_S] = math.nan
        sched[i, SCHED_HAS_NEXT] = 0.0
        sched[i, SCHED_HAS_LAST] = 0.0
    for i in range(N_HOLD):
        hold[i] = 0.0
    hold[HOLD_ACC_SP + 2] = par[PAR_GRAVITY_M_S2]
    hold[HOLD_QUAT_SP] = 1.0
    hold[HOLD_LAST_TIME] = math.nan
    mixer_allocate(rotor, mix_out, par[PAR_SATURATION_RTOL], par[PAR_WEIGHT_N], 0.0, 0.0, 0.0)


@njit(cache=True)
def cascade_update_thrust(k, est, sp, time_s, thrust_out):
    """:meth:`CascadeController.update_thrust`: run the loops due at ``time_s`` and write
    the rotor thrusts (N, actuator order, float64[n]) into ``thrust_out``.

    The kernel tuple is unpacked here, once; each loop gets the arrays it uses.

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
    par, J, pid, sched, hold, rotor, mix_out, work = k
    if est.shape[0] != EST_SIZE or sp.shape[0] != SP_SIZE:
        raise ValueError("cascade_update_thrust: est and sp must have EST_SIZE and SP_SIZE elements")
    n = rotor.shape[0]
    if thrust_out.shape[0] != n:
        raise ValueError("cascade_update_thrust: thrust_out must have n_rotors elements")
    if hold[HOLD_HAS_LAST_TIME] != 0.0 and time_s < hold[HOLD_LAST_TIME]:
        raise ValueError("CascadeController.update: time went backwards")
    hold[HOLD_LAST_TIME] = time_s
    hold[HOLD_HAS_LAST_TIME] = 1.0
    tol = par[PAR_DUE_TOLERANCE]
    due, dt = schedule_due(sched, SCHED_POSITION, tol, time_s)
    if due:
        _check_dt(dt)
        _run_position(par, pid, hold, mix_out, work, est, sp, dt)
    due, dt = schedule_due(sched, SCHED_ATTITUDE, tol, time_s)
    if due:
        _check_dt(dt)
        _run_attitude(pid, hold, mix_out, est, dt)
    due, dt = schedule_due(sched, SCHED_RATE, tol, time_s)
    if due:
        _check_dt(dt)
        w0, w1, w2, w3 = _run_rate(par, J, pid, hold, mix_out, est, dt)
        _check_wrench(w0, w1, w2, w3)
        mixer_allocate(rotor, mix_out, par[PAR_SATURATION_RTOL], w0, w1, w2, w3)
    for i in range(n):
        thrust_out[i] = rotor[i, ROTOR_THRUST]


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


def _optional(value: float | None) -> tuple[float, float]:
    """An optional number as (value or NaN, is-set flag 1.0/0.0)."""
    return (math.nan, 0.0) if value is None else (float(value), 1.0)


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
    k[K_INERTIA] = np.array(c._J, dtype=np.float64, order="C")

    pid = np.zeros((N_PID, N_PID_COL))
    loops = {LOOP_POSITION: c._position, LOOP_VELOCITY: c._velocity, LOOP_ATTITUDE: c._attitude, LOOP_RATE: c._rate}
    for loop, axes in loops.items():
        for axis, element in enumerate(axes.axes):
            row = pid[3 * loop + axis]
            g, s = element.gains, element.state
            row[GAIN_KP], row[GAIN_KI], row[GAIN_KD] = g.kp, g.ki, g.kd
            row[GAIN_EPSILON] = _optional(g.epsilon)[0]
            row[GAIN_INTEGRATOR_LIMIT] = g.integrator_limit
            row[GAIN_OUTPUT_LIMIT] = g.output_limit
            row[GAIN_D_CUTOFF_HZ] = _optional(g.d_cutoff_hz)[0]
            row[PID_INTEGRAL] = s.integral
            row[PID_PREV_MEASUREMENT], row[PID_HAS_PREV] = _optional(s.prev_measurement)
            row[PID_DERIVATIVE] = s.derivative
            row[PID_OUTPUT] = s.output
            row[PID_ALPHA_DT_S] = element._alpha_dt
            row[PID_ALPHA_FC_HZ] = element._alpha_fc
            row[PID_ALPHA] = element._alpha
            row[PID_OUTPUT_SATURATION] = s.output_saturation
            row[PID_INTEGRATING] = 1.0 if s.integrating else 0.0
    k[K_PID] = pid

    sched = np.zeros((N_SCHED, N_SCHED_COL))
    for i, s in enumerate((c._pos_schedule, c._att_schedule, c._rate_schedule)):
        sched[i, SCHED_PERIOD_S] = s.period_s
        sched[i, SCHED_NEXT_S], sched[i, SCHED_HAS_NEXT] = _optional(s.next_s)
        sched[i, SCHED_LAST_S], sched[i, SCHED_HAS_LAST] = _optional(s.last_s)
    k[K_SCHED] = sched

    hold = np.zeros(N_HOLD)
    hold[HOLD_VEL_SP:HOLD_VEL_SP + 3] = c._vel_sp
    hold[HOLD_ACC_SP:HOLD_ACC_SP + 3] = c._acc_sp
    hold[HOLD_QUAT_SP:HOLD_QUAT_SP + 4] = c._quat_sp
    hold[HOLD_RATE_SP:HOLD_RATE_SP + 3] = c._rate_sp
    hold[HOLD_TORQUE:HOLD_TORQUE + 3] = c._torque
    hold[HOLD_SPEED_SAT:HOLD_SPEED_SAT + 2] = c._speed_sat
    hold[HOLD_ACC_SAT:HOLD_ACC_SAT + 2] = c._acc_sat
    hold[HOLD_ACC_Z_SAT] = c._acc_z_sat
    hold[HOLD_TILT_LIMITED] = 1.0 if c._tilt_limited else 0.0
    hold[HOLD_LAST_TIME], hold[HOLD_HAS_LAST_TIME] = _optional(c._last_time_s)
    k[K_HOLD] = hold

    m = c._mixer_result
    rotor = np.zeros((n, N_ROTOR_COL))
    rotor[:, ROTOR_A:ROTOR_A + 4] = mixer._A
    rotor[:, ROTOR_B:ROTOR_B + 4] = mixer._B.T
    rotor[:, ROTOR_LO] = mixer._lo
    rotor[:, ROTOR_HI] = mixer._hi
    rotor[:, ROTOR_LO_SLACK] = mixer._lo_slack
    rotor[:, ROTOR_HI_SLACK] = mixer._hi_slack
    rotor[:, ROTOR_THRUST] = m.thrust_n
    k[K_ROTOR] = rotor
    mix_out = np.zeros(N_MIX_OUT)
    mix_out[MIX_WRENCH_CMD:MIX_WRENCH_CMD + 4] = m.wrench_cmd
    mix_out[MIX_WRENCH_ACHIEVED:MIX_WRENCH_ACHIEVED + 4] = m.wrench_achieved
    mix_out[MIX_FRACTION_YAW] = m.yaw_fraction
    mix_out[MIX_FRACTION_ATTITUDE] = m.attitude_fraction
    mix_out[MIX_SAT:MIX_SAT + 4] = c._mixer_sat  # what the loops read
    k[K_MIX_OUT] = mix_out

    k[K_WORK] = np.zeros((N_WORK, 4))
    assert all(a is not None and a.dtype == np.float64 and a.flags.c_contiguous for a in k)
    return tuple(k)


def kernel_state(kernel: tuple[NDArray, ...]) -> dict[str, NDArray]:
    """The controller's state held in a kernel, by name, as new arrays: what
    :meth:`CascadeController.reset` clears, the derivative filters' caches, and the
    constants stored beside them (the PID gains, the loop periods). The integers (flags,
    held as floats in the kernel) come as int64 arrays; the rotors' allocation, limits and
    the scratch are left out.

    Entries: ``pid`` (float64[N_PID, PID_FLAGS]: gains and float state, columns
    ``GAIN_*``, ``PID_*``), ``pid_flags`` (int64[N_PID, 3]: ``PID_HAS_PREV`` on),
    ``schedule`` (float64[N_SCHED, SCHED_FLAGS]), ``schedule_set`` (int64[N_SCHED, 2]),
    ``hold`` (float64[HOLD_FLAGS]), ``flags`` (int64[N_HOLD - HOLD_FLAGS]),
    ``mixer_thrust`` (float64[n], N), ``mixer_result`` (float64[MIX_FLAGS]: wrenches and
    fractions), ``mixer_saturation`` (int64[4]).
    """
    pid, sched, hold = kernel[K_PID], kernel[K_SCHED], kernel[K_HOLD]
    mix_out = kernel[K_MIX_OUT]
    return {
        "pid": pid[:, :PID_FLAGS].copy(),
        "pid_flags": pid[:, PID_FLAGS:].astype(np.int64),
        "schedule": sched[:, :SCHED_FLAGS].copy(),
        "schedule_set": sched[:, SCHED_FLAGS:].astype(np.int64),
        "hold": hold[:HOLD_FLAGS].copy(),
        "flags": hold[HOLD_FLAGS:].astype(np.int64),
        "mixer_thrust": kernel[K_ROTOR][:, ROTOR_THRUST].copy(),
        "mixer_result": mix_out[:MIX_FLAGS].copy(),
        "mixer_saturation": mix_out[MIX_FLAGS:].astype(np.int64),
    }


class CompiledCascade:
    """The cascade controller as numba kernels over one tuple of arrays.

    Args:
        airframe: mass, inertia and rotor geometry.
        gains: the gains; default :func:`controllers.gains.load_gains`.

    Attributes:
        kernel: the tuple of arrays (parameters, state, scratch; slots ``K_*``) to pass to
            :func:`cascade_update_thrust` and :func:`cascade_reset`. The arrays are the
            controller's state: mutated in place, never replaced (:func:`kernel_state`
            reads it).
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
        return int(self.kernel[K_ROTOR].shape[0])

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
