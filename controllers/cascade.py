"""The cascaded integral-separation PID flight controller.

Structure (each arrow one loop, each loop the PID element of :mod:`controllers.pid`)::

    position PID  --v_sp-->  velocity PID  --a_sp-->  + g, tilt limit  --F_sp = m a_sp-->
        attitude setpoint (body z along F_sp, heading = mission yaw)  --q_sp-->
    attitude PID  --omega_sp-->  rate PID  --alpha_sp-->  tau = J alpha + omega x J omega
        [F_sp . body z, tau]  -->  mixer  -->  four rotor thrusts (N)

* Position (m -> m/s; the derivative term, if any, uses the estimated velocity) and
  velocity (m/s -> m/s^2) loops run per world axis. Horizontally their output limits
  (``position.xy.output_limit``, ``velocity.xy.output_limit``) bound the norm, so that a
  limit never turns the direction of travel.
* Tilt limit: the vertical acceleration is kept, the horizontal part is scaled down to
  ``max_tilt`` (PX4's altitude-first priority).
* Collective thrust is the thrust setpoint projected on the *current* body z, so a
  vehicle that has not yet tilted does not climb with the horizontal part of the thrust.
* Tilt before yaw: the heading setpoint follows the mission's at most at
  ``limits.yaw_rate_auto_max_deg_s`` (PX4's ``MPC_YAWRAUTO_MAX``), and the attitude error
  turns only ``limits.yaw_weight`` of a yaw error with the tilt (``MC_YAW_WEIGHT``).
* Attitude error: the body-axis rotation vector of ``q^-1 q_sp``, tilt first (see
  :mod:`controllers.attitude`), valid for large errors; its derivative term uses the gyro.
* The rate loop's output is an angular acceleration; multiplying by the inertia (plus the
  gyroscopic term) makes the gains independent of the airframe's size.
* Anti-windup propagates upwards: the mixer's saturation flags freeze the rate and
  attitude integrators of the saturated axes; its collective-thrust flag freezes the
  vertical velocity and position integrators, as do the vertical acceleration limits
  the position one; the speed, acceleration and tilt limits freeze the horizontal ones
  in the clipped directions. On top of that, each loop's integral separation.

Multi-rate: :meth:`CascadeController.update` is called at the fastest rate (the IMU or
physics rate) with the time; each loop runs when it is due (rates in
:class:`controllers.gains.LoopRates`) with the time elapsed since it last ran as ``dt``,
and its output is held in between (zero-order hold), as on a flight controller where the
position loop runs on the estimator's update and the rate loop on each gyro sample.

Input: any object with the attributes of ``sim.plant.state.VehicleState`` (see
:class:`VehicleStateLike`); ``controllers/`` does not import ``sim/``, so logged data can
be replayed through the same code.

One implementation: :func:`cascade_update_thrust` and :func:`cascade_reset`, numba-compiled
functions over the controller's record (:func:`cascade_dtype`: its parameters, its twelve
PID elements, the loops' schedules, the held setpoints and limit flags, the mixer), which
:class:`CascadeController` holds and calls, and which other compiled code (the simulator's
flight loop) calls on the same record from inside its own. They run uncompiled
(``.py_func``, ``NUMBA_DISABLE_JIT=1``) to the same bits: the products with the inertia
and the thrust's projection on the body z axis are explicit left-to-right sums of scalar
products (no BLAS), and the norm limits use CPython's ``math.hypot``
(:func:`core.pymath.hypot2`).

The state estimate and the setpoint cross the interface as records: ``est``, a 1-element
:data:`ESTIMATE_DTYPE` array (:func:`pack_state`), and ``sp``, a 1-element
:data:`SETPOINT_DTYPE` array (:func:`pack_setpoint`); their fields are named as those of
:class:`VehicleStateLike` and :class:`Setpoint`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

import controllers.attitude as attitude_module
import controllers.mixer as mixer_module
import controllers.pid as pid_module
import core.pymath as pymath
import core.rotations as rotations
from controllers.attitude import attitude_error_tilt_first, quat_from_thrust_yaw
from controllers.errors import ParameterError
from controllers.gains import CascadeGains, load_gains
from controllers.mixer import Airframe, Mixer, MixerResult, check_wrench, mixer_allocate, mixer_dtype
from controllers.pid import PID_DTYPE, PIDAxes, pid_reset, pid_step, pid_step_inline
from core.jit import njit_cached
from core.pymath import hypot2, py_max, py_min, sign
from core.rotations import cross3, quat_yaw, rotation_rows

# Lowest vertical acceleration (thrust over mass, vertical part) the setpoint may ask
# for, as a fraction of g: keeps the thrust vector pointing up, so that the attitude
# setpoint exists, also when descending fast; PX4's default minimum thrust (MPC_THR_MIN)
# is 0.12 of full throttle, about 0.25 g for a thrust-to-weight ratio of 2.
MIN_VERTICAL_ACC_FRACTION_G = 0.2

# Loops are due when the time reaches their next tick within this fraction of the
# period: the caller's clock is a sum of float timesteps.
_DUE_TOLERANCE = 1e-6

# -- the interface arrays ---------------------------------------------------------------------
# The estimated state (what sim.estimation.estimator publishes), the fields of VehicleStateLike:
ESTIMATE_DTYPE = np.dtype([
    ("time_s", "f8"),  # informational: the update takes the time as an argument
    ("pos_enu_m", "f8", (3,)),
    ("vel_enu_m_s", "f8", (3,)),
    ("quat_wxyz", "f8", (4,)),  # attitude world <- body (FLU)
    ("omega_body_rad_s", "f8", (3,)),
], align=True)
# The setpoint, the fields of Setpoint:
SETPOINT_DTYPE = np.dtype([
    ("pos_enu_m", "f8", (3,)),
    ("yaw_rad", "f8"),  # heading, counter-clockwise from east
    ("vel_ff_enu_m_s", "f8", (3,)),
    ("acc_ff_enu_m_s2", "f8", (3,)),
], align=True)

# -- the record ---------------------------------------------------------------------------------
# The PID elements are rows pid[loop, axis]: axes ENU x, y, z for the position and velocity
# loops, body roll, pitch, yaw for the attitude and rate loops.
LOOPS = ("position", "velocity", "attitude", "rate")
LOOP_POSITION, LOOP_VELOCITY, LOOP_ATTITUDE, LOOP_RATE = range(4)
# The schedules: the position and velocity loops share one; the rate loop runs the mixer.
SCHEDULES = ("position", "attitude", "rate")
SCHED_POSITION, SCHED_ATTITUDE, SCHED_RATE = range(3)

CASCADE_PARAMS_DTYPE = np.dtype([
    ("mass_kg", "f8"), ("gravity_m_s2", "f8"), ("weight_n", "f8"),
    ("inertia_body_kg_m2", "f8", (3, 3)),  # about the centre of mass, body FLU
    ("tan_max_tilt", "f8"),  # tan of the tilt limit
    ("min_vertical_acc_m_s2", "f8"),  # lowest vertical thrust acceleration of the setpoint
    ("pos_xy_limit_m_s", "f8"),  # horizontal speed limit (norm), position.xy.output_limit
    ("vel_xy_limit_m_s2", "f8"),  # horizontal acceleration limit (norm), velocity.xy.output_limit
    ("yaw_rate_auto_max_rad_s", "f8"),  # slew rate of the heading setpoint (inf: none)
    ("yaw_weight", "f8"),  # share of the yaw error turned with the tilt, (0, 1]
], align=True)
SCHEDULE_DTYPE = np.dtype([
    ("period_s", "f8"),
    ("next_s", "f8"), ("has_next", "b1"),  # the next tick, s (NaN and False before the first run)
    ("last_s", "f8"), ("has_last", "b1"),  # the last run, s
    ("ran", "b1"),  # the loop ran at the last call
], align=True)
HOLD_DTYPE = np.dtype([  # the loops' outputs, held between their runs
    ("vel_sp_enu_m_s", "f8", (3,)),  # position loop
    ("acc_sp_enu_m_s2", "f8", (3,)),  # thrust acceleration incl. gravity, after the tilt limit
    ("quat_sp_wxyz", "f8", (4,)),  # attitude setpoint world <- body
    ("rate_sp_body_rad_s", "f8", (3,)),  # attitude loop (or the rate mode's)
    ("torque_body_nm", "f8", (3,)),  # rate loop, FLU
    ("yaw_sp_rad", "f8"), ("has_yaw_sp", "b1"),  # the heading setpoint flown, slewed to the mission's
], align=True)
LIMITS_DTYPE = np.dtype([  # the limits met at the last run of the position loop
    ("speed_sat", "i8", (2,)),  # direction (+1/-1/0) the speed limit cut, per horizontal axis
    ("acc_sat", "i8", (2,)),  # direction the acceleration/tilt limit cut
    ("acc_z_sat", "i8"),  # vertical acceleration limit met (+1/-1/0)
    ("tilt_limited", "b1"),
], align=True)


@functools.cache
def cascade_dtype(n_rotors: int) -> np.dtype:
    """The record of a cascade controller of ``n_rotors`` rotors."""
    return np.dtype([
        ("params", CASCADE_PARAMS_DTYPE),
        ("pid", PID_DTYPE, (4, 3)),
        ("schedule", SCHEDULE_DTYPE, (3,)),
        ("hold", HOLD_DTYPE),
        ("limits", LIMITS_DTYPE),
        ("last_time_s", "f8"), ("has_last_time", "b1"),  # the time of the last call
        # Rate mode (set_rate_mode): the rate loop flies this body-rate setpoint, rad/s.
        ("rate_mode", "b1"), ("rate_mode_sp_body_rad_s", "f8", (3,)),
        ("mixer", mixer_dtype(n_rotors)),
    ], align=True)


class VehicleStateLike(Protocol):
    """What the controller reads of a state estimate (``sim.plant.state.VehicleState`` has it).

    Attributes:
        pos_enu_m: position in the local ENU frame, m, (3,).
        vel_enu_m_s: velocity in ENU, m/s, (3,).
        quat_wxyz: attitude world <- body (FLU), unit quaternion w x y z, (4,).
        omega_body_rad_s: body rates in body FLU axes, rad/s, (3,).
    """

    pos_enu_m: NDArray
    vel_enu_m_s: NDArray
    quat_wxyz: NDArray
    omega_body_rad_s: NDArray


def _vector(value: ArrayLike | None, name: str, owner: str = "Setpoint") -> NDArray:
    a = np.zeros(3) if value is None else np.array(value, dtype=float)
    # all(map(isfinite)) on a list: a tenth of np.all(np.isfinite()) on a 3-vector.
    if a.shape != (3,) or not all(map(math.isfinite, a.tolist())):
        raise ParameterError(owner, name, f"expected 3 finite numbers, got {value!r}")
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Setpoint:
    """Where the vehicle should be: position, heading and optional feed-forward.

    Attributes:
        pos_enu_m: position setpoint in ENU, m, (3,).
        yaw_rad: heading setpoint, rad, counter-clockwise from east.
        vel_ff_enu_m_s: velocity feed-forward in ENU, m/s, (3,); default zero.
        acc_ff_enu_m_s2: acceleration feed-forward in ENU, m/s^2, (3,); default zero.
    """

    pos_enu_m: NDArray
    yaw_rad: float = 0.0
    vel_ff_enu_m_s: NDArray | None = None
    acc_ff_enu_m_s2: NDArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_enu_m", _vector(self.pos_enu_m, "pos_enu_m"))
        object.__setattr__(self, "vel_ff_enu_m_s", _vector(self.vel_ff_enu_m_s, "vel_ff_enu_m_s"))
        object.__setattr__(self, "acc_ff_enu_m_s2", _vector(self.acc_ff_enu_m_s2, "acc_ff_enu_m_s2"))
        if not math.isfinite(self.yaw_rad):
            raise ParameterError("Setpoint", "yaw_rad", f"expected a finite number, got {self.yaw_rad!r}")
        object.__setattr__(self, "yaw_rad", float(self.yaw_rad))


@dataclass(frozen=True)
class ControlCommand:
    """The controller's output at one call: rotor thrusts and the setpoints behind them.

    Attributes:
        time_s: the time of the call, s.
        thrust_n: rotor thrust commands, N, (n,), actuator order of the airframe.
        collective_thrust_n: collective thrust requested of the mixer, N.
        torque_body_nm: body torque requested of the mixer, FLU, N m, (3,).
        vel_setpoint_enu_m_s: output of the position loop, m/s, (3,).
        acc_setpoint_enu_m_s2: thrust acceleration setpoint including gravity, after the
            tilt limit, m/s^2, (3,).
        attitude_setpoint_quat_wxyz: attitude setpoint world <- body, (4,).
        rate_setpoint_body_rad_s: output of the attitude loop, rad/s, (3,).
        mixer: the allocation (achieved wrench, per-axis saturation flags).
        tilt_limited: whether the tilt limit clipped the horizontal acceleration.
        loops_run: the loops that ran at this call, fastest last (``"position"``,
            ``"attitude"``, ``"rate"``).
    """

    time_s: float
    thrust_n: NDArray
    collective_thrust_n: float
    torque_body_nm: NDArray
    vel_setpoint_enu_m_s: NDArray
    acc_setpoint_enu_m_s2: NDArray
    attitude_setpoint_quat_wxyz: NDArray
    rate_setpoint_body_rad_s: NDArray
    mixer: MixerResult
    tilt_limited: bool
    loops_run: tuple[str, ...] = field(default=())

    @property
    def saturation(self) -> NDArray:
        """Mixer saturation per axis (thrust, roll, pitch, yaw): +1, -1 or 0, (4,)."""
        return self.mixer.saturation




# -- the one implementation -------------------------------------------------------------------
# What the functions compile in from other files (their disk cache watches those too).
_compiled = njit_cached(pid_module, mixer_module, attitude_module, rotations, pymath)
_compiled_inline = njit_cached(pid_module, mixer_module, attitude_module, rotations, pymath, inline="always")


@_compiled
def schedule_due(s, time_s):
    """Whether the loop of schedule record ``s`` is due at ``time_s`` (then it is marked
    run), and the time elapsed since it last ran (its period at the first run), s."""
    period = s.period_s
    has_next = s.has_next
    if has_next and time_s < s.next_s - _DUE_TOLERANCE * period:
        s.ran = False
        return False, 0.0
    dt = time_s - s.last_s if s.has_last else period
    s.last_s = time_s
    s.has_last = True
    nxt = period + (s.next_s if has_next else time_s)
    if nxt <= time_s + _DUE_TOLERANCE * period:
        # The caller skipped ticks (or calls slower than the loop): restart the grid from
        # now instead of catching up. Within the due tolerance too, else a tick landing
        # within rounding of now would make a second call at the same time due again,
        # with dt = 0.
        nxt = time_s + period
    s.next_s = nxt
    s.has_next = True
    s.ran = True
    return True, dt


@_compiled
def mat3_vec(m, x, y, z):
    """``m (x, y, z)`` of a float64[3, 3], each component the left-to-right sum ``(m_i0 x +
    m_i1 y) + m_i2 z``, as a 3-tuple."""
    return (
        m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
        m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
        m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
    )


@_compiled
def limit_norm_xy(x, y, limit):
    """Scale ``(x, y)`` to a norm of at most ``limit``.

    Returns:
        ``(cut_x, cut_y, x, y)``: per axis the direction (+1/-1) in which it was cut, else
        0, and the (scaled) components.
    """
    norm = hypot2(x, y)
    if norm <= limit:
        return 0, 0, x, y
    k = limit / norm
    x *= k
    y *= k
    return sign(x), sign(y), x, y


@_compiled
def _check_dt(dt):
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError("PID.update: dt must be positive and finite")


@_compiled
def _run_position(r, est, sp, dt):
    """The position and velocity loops, the limits, the attitude setpoint (into ``r.hold``)."""
    lim = r.limits
    # Limits met downstream at the last run freeze the integrators in their direction:
    # horizontally the speed limit (position loop) and the acceleration and tilt limits
    # (both loops); vertically the mixer's collective thrust, and for the position loop
    # also the vertical acceleration limits.
    thrust_sat = r.mixer.saturation[0]
    acc_sat_x = lim.acc_sat[0]
    acc_sat_y = lim.acc_sat[1]
    z_sat = thrust_sat if thrust_sat != 0 else lim.acc_z_sat
    pos_sat_x = lim.speed_sat[0] if lim.speed_sat[0] != 0 else acc_sat_x
    pos_sat_y = lim.speed_sat[1] if lim.speed_sat[1] != 0 else acc_sat_y
    vx = est.vel_enu_m_s[0]
    vy = est.vel_enu_m_s[1]
    vz = est.vel_enu_m_s[2]

    pos = r.pid[LOOP_POSITION]
    # The derivative term (if any) uses the estimated velocity.
    v0 = pid_step(pos[0], sp.pos_enu_m[0], est.pos_enu_m[0], dt, True, vx, sp.vel_ff_enu_m_s[0], pos_sat_x)
    v1 = pid_step(pos[1], sp.pos_enu_m[1], est.pos_enu_m[1], dt, True, vy, sp.vel_ff_enu_m_s[1], pos_sat_y)
    v2 = pid_step(pos[2], sp.pos_enu_m[2], est.pos_enu_m[2], dt, True, vz, sp.vel_ff_enu_m_s[2], z_sat)
    cut_x, cut_y, v0, v1 = limit_norm_xy(v0, v1, r.params.pos_xy_limit_m_s)
    lim.speed_sat[0] = cut_x
    lim.speed_sat[1] = cut_y

    vel = r.pid[LOOP_VELOCITY]
    a0 = pid_step(vel[0], v0, vx, dt, False, 0.0, sp.acc_ff_enu_m_s2[0], acc_sat_x)
    a1 = pid_step(vel[1], v1, vy, dt, False, 0.0, sp.acc_ff_enu_m_s2[1], acc_sat_y)
    a2 = pid_step(vel[2], v2, vz, dt, False, 0.0, sp.acc_ff_enu_m_s2[2], thrust_sat)
    min_vertical = r.params.min_vertical_acc_m_s2
    acc_z = a2 + r.params.gravity_m_s2
    a2 = py_max(acc_z, min_vertical)
    lim.acc_z_sat = -1 if acc_z < min_vertical else vel[2].state.output_saturation
    # Altitude first: the tilt limit scales the horizontal part, never the vertical.
    max_h = py_min(r.params.vel_xy_limit_m_s2, a2 * r.params.tan_max_tilt)
    cut_x, cut_y, a0, a1 = limit_norm_xy(a0, a1, max_h)
    lim.acc_sat[0] = cut_x
    lim.acc_sat[1] = cut_y
    lim.tilt_limited = cut_x != 0 or cut_y != 0

    h = r.hold
    h.vel_sp_enu_m_s[0], h.vel_sp_enu_m_s[1], h.vel_sp_enu_m_s[2] = v0, v1, v2
    h.acc_sp_enu_m_s2[0], h.acc_sp_enu_m_s2[1], h.acc_sp_enu_m_s2[2] = a0, a1, a2
    q = h.quat_sp_wxyz
    q[0], q[1], q[2], q[3] = quat_from_thrust_yaw(a0, a1, a2, _slew_yaw(r, est, sp.yaw_rad, dt))


@_compiled
def _slew_yaw(r, est, yaw_rad, dt):
    """The heading setpoint flown (into ``r.hold``), rad: the mission's ``yaw_rad``, reached
    at no more than the auto yaw rate limit the short way round, from the estimated heading
    at the first run after a reset (PX4's MPC_YAWRAUTO_MAX)."""
    h = r.hold
    if not h.has_yaw_sp:
        h.yaw_sp_rad = quat_yaw(est.quat_wxyz[0], est.quat_wxyz[1], est.quat_wxyz[2], est.quat_wxyz[3])
        h.has_yaw_sp = True
    d = yaw_rad - h.yaw_sp_rad
    d = math.atan2(math.sin(d), math.cos(d))  # to [-pi, pi]
    step = r.params.yaw_rate_auto_max_rad_s * dt
    if abs(d) <= step:  # always so without a limit (inf): the mission's yaw, exactly
        h.yaw_sp_rad = yaw_rad
    else:
        y = h.yaw_sp_rad + (step if d > 0.0 else -step)
        h.yaw_sp_rad = math.atan2(math.sin(y), math.cos(y))
    return h.yaw_sp_rad


# The attitude and rate loops run at every IMU sample: inlined into cascade_update_thrust
# with their PID steps, which leaves the mixer as the one compiled call per rate tick.


@_compiled_inline
def _run_attitude(r, est, dt):
    """The attitude loop: the attitude error to the body-rate setpoint (into ``r.hold``),
    or the rate mode's setpoint."""
    rate_sp = r.hold.rate_sp_body_rad_s
    if r.rate_mode:
        for i in range(3):
            rate_sp[i] = r.rate_mode_sp_body_rad_s[i]
    else:
        q = r.hold.quat_sp_wxyz
        ex, ey, ez = attitude_error_tilt_first(est.quat_wxyz[0], est.quat_wxyz[1], est.quat_wxyz[2],
                                               est.quat_wxyz[3], q[0], q[1], q[2], q[3], r.params.yaw_weight)
        att = r.pid[LOOP_ATTITUDE]
        sat = r.mixer.saturation
        # The loop's "measurement" is the attitude relative to the setpoint, -error; its
        # rate is the gyro's, so the derivative term (if any) needs no differencing.
        r0 = pid_step_inline(att[0], 0.0, -ex, dt, True, est.omega_body_rad_s[0], 0.0, sat[1])
        r1 = pid_step_inline(att[1], 0.0, -ey, dt, True, est.omega_body_rad_s[1], 0.0, sat[2])
        r2 = pid_step_inline(att[2], 0.0, -ez, dt, True, est.omega_body_rad_s[2], 0.0, sat[3])
        rate_sp[0], rate_sp[1], rate_sp[2] = r0, r1, r2


@_compiled_inline
def _run_rate(r, est, dt):
    """The rate loop up to the mixer: the torque (into ``r.hold``) and the collective thrust.

    Returns:
        The wrench for the mixer, ``(thrust N, tau_x, tau_y, tau_z N m)``.
    """
    wx, wy, wz = est.omega_body_rad_s[0], est.omega_body_rad_s[1], est.omega_body_rad_s[2]
    h = r.hold
    rate = r.pid[LOOP_RATE]
    sat = r.mixer.saturation
    alpha0 = pid_step_inline(rate[0], h.rate_sp_body_rad_s[0], wx, dt, False, 0.0, 0.0, sat[1])
    alpha1 = pid_step_inline(rate[1], h.rate_sp_body_rad_s[1], wy, dt, False, 0.0, 0.0, sat[2])
    alpha2 = pid_step_inline(rate[2], h.rate_sp_body_rad_s[2], wz, dt, False, 0.0, 0.0, sat[3])
    J = r.params.inertia_body_kg_m2
    hx, hy, hz = mat3_vec(J, wx, wy, wz)
    tx, ty, tz = mat3_vec(J, alpha0, alpha1, alpha2)
    # J alpha + omega x (J omega): the gyroscopic torque the rotating body needs.
    gx, gy, gz = cross3(wx, wy, wz, hx, hy, hz)
    tx, ty, tz = tx + gx, ty + gy, tz + gz
    h.torque_body_nm[0], h.torque_body_nm[1], h.torque_body_nm[2] = tx, ty, tz
    # Collective thrust: the thrust setpoint on the current body z axis.
    R = rotation_rows(est.quat_wxyz[0], est.quat_wxyz[1], est.quat_wxyz[2], est.quat_wxyz[3])
    bx, by, bz = R[2], R[5], R[8]
    a = h.acc_sp_enu_m_s2
    thrust = py_max(r.params.mass_kg * (a[0] * bx + a[1] * by + a[2] * bz), 0.0)
    return thrust, tx, ty, tz


@_compiled
def cascade_reset(ctl):
    """Clear every integrator, filter, hold and schedule of the controller record ``ctl``
    (1-element :func:`cascade_dtype` array): the state of power-on (the derivative filters'
    cached coefficients and the rate mode are kept); the mixer's result that of the weight
    alone."""
    r = ctl[0]
    for loop in range(4):
        for axis in range(3):
            pid_reset(r.pid[loop, axis], 0.0)
    for i in range(3):
        s = r.schedule[i]
        s.next_s = math.nan
        s.has_next = False
        s.last_s = math.nan
        s.has_last = False
        s.ran = False
    h = r.hold
    for i in range(3):
        h.vel_sp_enu_m_s[i] = 0.0
        h.acc_sp_enu_m_s2[i] = 0.0
        h.rate_sp_body_rad_s[i] = 0.0
        h.torque_body_nm[i] = 0.0
    h.acc_sp_enu_m_s2[2] = r.params.gravity_m_s2
    h.yaw_sp_rad = math.nan
    h.has_yaw_sp = False
    h.quat_sp_wxyz[0] = 1.0
    for i in range(1, 4):
        h.quat_sp_wxyz[i] = 0.0
    lim = r.limits
    for i in range(2):
        lim.speed_sat[i] = 0
        lim.acc_sat[i] = 0
    lim.acc_z_sat = 0
    lim.tilt_limited = False
    r.last_time_s = math.nan
    r.has_last_time = False
    mixer_allocate(r.mixer, r.params.weight_n, 0.0, 0.0, 0.0)


@_compiled
def cascade_update_thrust(ctl, est, sp, time_s, thrust_out):
    """Run the loops of the controller record ``ctl`` due at ``time_s`` and write the rotor
    thrusts into ``thrust_out`` (:meth:`CascadeController.update_thrust`).

    Args:
        ctl: the controller's record, a 1-element :func:`cascade_dtype` array, updated.
        est: the estimated state, a 1-element :data:`ESTIMATE_DTYPE` array (its
            ``time_s`` is not read).
        sp: the setpoint, a 1-element :data:`SETPOINT_DTYPE` array.
        time_s: the time of the state, s; non-decreasing from call to call.
        thrust_out: float64[n], written: the rotor thrusts, N, actuator order; between runs
            of the rate loop the last ones.

    Raises:
        ValueError: time going backwards, wrong array sizes, a non-positive loop step, a
            non-finite wrench (each before the part it guards changes anything).
    """
    r = ctl[0]
    rotor = r.mixer.rotor
    n = rotor.shape[0]
    if thrust_out.shape[0] != n:
        raise ValueError("cascade_update_thrust: thrust_out must have n_rotors elements")
    if r.has_last_time and time_s < r.last_time_s:
        raise ValueError("CascadeController.update: time went backwards")
    r.last_time_s = time_s
    r.has_last_time = True
    due, dt = schedule_due(r.schedule[SCHED_POSITION], time_s)
    if due:
        _check_dt(dt)
        _run_position(r, est[0], sp[0], dt)
    due, dt = schedule_due(r.schedule[SCHED_ATTITUDE], time_s)
    if due:
        _check_dt(dt)
        _run_attitude(r, est[0], dt)
    due, dt = schedule_due(r.schedule[SCHED_RATE], time_s)
    if due:
        _check_dt(dt)
        w0, w1, w2, w3 = _run_rate(r, est[0], dt)
        check_wrench(w0, w1, w2, w3)
        mixer_allocate(r.mixer, w0, w1, w2, w3)
    for i in range(n):
        thrust_out[i] = rotor[i].thrust_n


# -- the readable API ---------------------------------------------------------------------------


def new_estimate() -> np.recarray:
    """An ``est`` record, a 1-element :data:`ESTIMATE_DTYPE` recarray of zeros."""
    return np.zeros(1, ESTIMATE_DTYPE).view(np.recarray)


def new_setpoint() -> np.recarray:
    """An ``sp`` record, a 1-element :data:`SETPOINT_DTYPE` recarray of zeros."""
    return np.zeros(1, SETPOINT_DTYPE).view(np.recarray)


def _check_record(out: NDArray, dtype: np.dtype, owner: str) -> None:
    if out.shape != (1,) or out.dtype != dtype:
        raise ValueError(f"{owner}: out must be a 1-element array of its record, got {out.dtype}{out.shape}")


def pack_state(state_like: VehicleStateLike, out: NDArray | None = None, *, time_s: float | None = None) -> NDArray:
    """A state estimate as an ``est`` record (:data:`ESTIMATE_DTYPE`, 1 element).

    Args:
        state_like: an object with ``pos_enu_m``, ``vel_enu_m_s``, ``quat_wxyz``,
            ``omega_body_rad_s`` (and ``time_s``, as ``sim.plant.state.VehicleState``).
        out: a record to fill; default a new one (:func:`new_estimate`).
        time_s: the time, s; default ``state_like.time_s`` (required where the state
            has none, as :class:`VehicleStateLike`).

    Raises:
        ValueError: no time (neither ``time_s`` nor ``state_like.time_s``), a wrong ``out``.
    """
    if time_s is None:
        time_s = getattr(state_like, "time_s", None)
        if time_s is None:
            raise ValueError("pack_state: the state has no time_s; pass time_s")
    if out is None:
        out = new_estimate()
    _check_record(out, ESTIMATE_DTYPE, "pack_state")
    e = out[0]
    e["time_s"] = time_s
    for name in ("pos_enu_m", "vel_enu_m_s", "quat_wxyz", "omega_body_rad_s"):
        e[name] = getattr(state_like, name)
    return out


def pack_setpoint(setpoint: Setpoint, out: NDArray | None = None) -> NDArray:
    """A :class:`Setpoint` as an ``sp`` record (:data:`SETPOINT_DTYPE`, 1 element).

    Raises:
        ValueError: a wrong ``out``.
    """
    if out is None:
        out = new_setpoint()
    _check_record(out, SETPOINT_DTYPE, "pack_setpoint")
    p = out[0]
    for name in SETPOINT_DTYPE.names:
        p[name] = getattr(setpoint, name)
    return out


def _frozen(a: NDArray) -> NDArray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


class CascadeController:
    """Position -> velocity -> attitude -> rate cascade with a mixer, run multi-rate.

    Args:
        airframe: mass, inertia and rotor geometry (from the model, via
            :meth:`controllers.mixer.Airframe.from_params`).
        gains: the gains; default :func:`controllers.gains.load_gains` (the defaults for
            ``models/quad.xml``).

    Attributes:
        loops: the PID elements of each loop (``"position"``, ``"velocity"``,
            ``"attitude"``, ``"rate"``), views into :attr:`record`.
    """

    def __init__(self, airframe: Airframe, gains: CascadeGains | None = None) -> None:
        self.airframe = airframe
        self.gains = g = gains if gains is not None else load_gains()
        self._record = r = np.zeros(1, cascade_dtype(airframe.n_rotors)).view(np.recarray)
        self._mixer = Mixer(airframe, record=r.mixer.view(np.recarray))
        p = r.params
        p.mass_kg, p.gravity_m_s2, p.weight_n = airframe.mass_kg, airframe.gravity_m_s2, airframe.weight_n
        p.inertia_body_kg_m2[0] = airframe.inertia_body_kg_m2
        p.tan_max_tilt = math.tan(g.limits.max_tilt_rad)
        p.min_vertical_acc_m_s2 = MIN_VERTICAL_ACC_FRACTION_G * airframe.gravity_m_s2
        # Horizontal limits act on the norm, so that a clamp does not turn the direction of
        # travel; the per-axis elements are left unclamped.
        p.pos_xy_limit_m_s = g.position.xy.output_limit
        p.vel_xy_limit_m_s2 = g.velocity.xy.output_limit
        p.yaw_rate_auto_max_rad_s = math.radians(g.limits.yaw_rate_auto_max_deg_s)
        p.yaw_weight = g.limits.yaw_weight
        pos_xy = replace(g.position.xy, output_limit=math.inf)
        vel_xy = replace(g.velocity.xy, output_limit=math.inf)
        loop_gains = ((pos_xy, pos_xy, g.position.z), (vel_xy, vel_xy, g.velocity.z),
                      (g.attitude.roll_pitch, g.attitude.roll_pitch, g.attitude.yaw),
                      (g.rate.roll_pitch, g.rate.roll_pitch, g.rate.yaw))
        self.loops = {name: PIDAxes(lg, record=r.pid[0, i].view(np.recarray))
                      for i, (name, lg) in enumerate(zip(LOOPS, loop_gains, strict=True))}
        r.schedule.period_s[0] = [1.0 / g.rates.position_hz, 1.0 / g.rates.attitude_hz, 1.0 / g.rates.rate_hz]
        self._est = new_estimate()
        self._sp = new_setpoint()
        self._thrust = np.zeros(airframe.n_rotors)
        # cascade_reset at the first use of the record, not here: a process's first call of
        # a compiled function costs ~0.5 s (numba's start), which a constructor should not.
        self._reset_pending = True

    @property
    def record(self) -> np.recarray:
        """The controller's complete parameters and state, a 1-element :func:`cascade_dtype`
        recarray: what :func:`cascade_update_thrust` and :func:`cascade_reset` take, here
        or from other compiled code (which update it in place)."""
        if self._reset_pending:
            self.reset()
        return self._record

    @property
    def mixer(self) -> Mixer:
        """The allocation, a view into :attr:`record` (allocating with it changes the
        thrusts the controller holds)."""
        if self._reset_pending:  # the state of power-on, the mixer's result included
            self.reset()
        return self._mixer

    @property
    def rate_mode(self) -> NDArray | None:
        """The body-rate setpoint flown instead of the attitude loop's (rad/s, FLU, (3,)),
        or None: attitude control (see :meth:`set_rate_mode`)."""
        return self.record.rate_mode_sp_body_rad_s[0].copy() if self.record.rate_mode[0] else None

    def set_rate_mode(self, rate_sp_body_rad_s: ArrayLike | None) -> None:
        """Fly the rate loop on a fixed body-rate setpoint instead of the attitude loop's
        output (an autopilot's rate, or acro, mode: to test and tune the rate loop on its
        own); None returns to attitude control. Everything else (schedules, the rate PID
        and its anti-windup, the gyroscopic term, the mixer, the loops above feeding the
        collective thrust) runs as usual; the attitude loop does not run meanwhile."""
        if rate_sp_body_rad_s is None:
            self.record.rate_mode = False
            return
        rate = _vector(rate_sp_body_rad_s, "rate_sp_body_rad_s", "CascadeController.set_rate_mode")
        self.record.rate_mode_sp_body_rad_s[0] = rate
        self.record.rate_mode = True

    def reset(self) -> None:
        """Clear every integrator, filter, hold and schedule: the state of power-on
        (:func:`cascade_reset`)."""
        self._reset_pending = False
        cascade_reset(self._record)

    def update(self, state: VehicleStateLike, setpoint: Setpoint, time_s: float) -> ControlCommand:
        """Run the loops that are due at ``time_s`` and return the rotor thrusts.

        Args:
            state: the estimated (or true) state, see :class:`VehicleStateLike`.
            setpoint: position, yaw and feed-forward.
            time_s: the time of the state, s; non-decreasing from call to call.

        Returns:
            The command (copies, read-only); between runs of the rate loop it repeats the
            last thrusts.

        Raises:
            ValueError: time going backwards.
        """
        self.update_thrust(state, setpoint, time_s)
        r = self.record
        h = r.hold[0]
        m = self.mixer.result()
        for a in (m.thrust_n, m.wrench_cmd, m.wrench_achieved, m.saturation):
            a.flags.writeable = False
        return ControlCommand(
            time_s=time_s,
            thrust_n=m.thrust_n,
            collective_thrust_n=float(m.wrench_cmd[0]),
            torque_body_nm=_frozen(h.torque_body_nm),
            vel_setpoint_enu_m_s=_frozen(h.vel_sp_enu_m_s),
            acc_setpoint_enu_m_s2=_frozen(h.acc_sp_enu_m_s2),
            attitude_setpoint_quat_wxyz=_frozen(h.quat_sp_wxyz),
            rate_setpoint_body_rad_s=_frozen(h.rate_sp_body_rad_s),
            mixer=m,
            tilt_limited=bool(r.limits.tilt_limited[0]),
            loops_run=tuple(name for name, ran in zip(SCHEDULES, r.schedule.ran[0].tolist(), strict=True) if ran),
        )

    def update_thrust(self, state: VehicleStateLike, setpoint: Setpoint, time_s: float) -> NDArray:
        """:meth:`update` returning only the rotor thrusts, N, (n,), a new read-only array
        (:func:`cascade_update_thrust`)."""
        pack_state(state, self._est, time_s=time_s)
        pack_setpoint(setpoint, self._sp)
        cascade_update_thrust(self.record, self._est, self._sp, float(time_s), self._thrust)
        thrust = self._thrust.copy()
        thrust.flags.writeable = False
        return thrust
