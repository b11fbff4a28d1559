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
* Attitude error: the body-axis rotation vector of ``q^-1 q_sp`` (see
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

Input: any object with the attributes of ``sim.state.VehicleState`` (see
:class:`VehicleStateLike`); ``controllers/`` does not import ``sim/``, so logged data can
be replayed through the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.attitude import attitude_error_body_list, attitude_from_thrust, body_z_axis
from controllers.errors import ParameterError
from controllers.gains import CascadeGains, load_gains
from controllers.mixer import Airframe, Mixer, MixerResult
from controllers.pid import PIDAxes

# Lowest vertical acceleration (thrust over mass, vertical part) the setpoint may ask
# for, as a fraction of g: keeps the thrust vector pointing up, so that the attitude
# setpoint exists, also when descending fast; PX4's default minimum thrust (MPC_THR_MIN)
# is 0.12 of full throttle, about 0.25 g for a thrust-to-weight ratio of 2.
MIN_VERTICAL_ACC_FRACTION_G = 0.2

# Loops are due when the time reaches their next tick within this fraction of the
# period: the caller's clock is a sum of float timesteps.
_DUE_TOLERANCE = 1e-6
_ZEROS3 = (0.0, 0.0, 0.0)


class VehicleStateLike(Protocol):
    """What the controller reads of a state estimate (``sim.state.VehicleState`` has it).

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


class _Schedule:
    """When one loop is due, and the time elapsed since it last ran."""

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 1.0 / rate_hz
        self.reset()

    def reset(self) -> None:
        self.next_s: float | None = None
        self.last_s: float | None = None

    def due(self, time_s: float) -> float | None:
        """The loop's ``dt`` (s) if it is due at ``time_s`` (and mark it run), else None."""
        period = self.period_s
        if self.next_s is not None and time_s < self.next_s - _DUE_TOLERANCE * period:
            return None
        dt = period if self.last_s is None else time_s - self.last_s
        self.last_s = time_s
        self.next_s = period + (time_s if self.next_s is None else self.next_s)
        if self.next_s <= time_s + _DUE_TOLERANCE * period:
            # The caller skipped ticks (or calls slower than the loop): restart the grid
            # from now instead of catching up. Within the due tolerance too, else a tick
            # landing within rounding of now would make a second call at the same time
            # due again, with dt = 0.
            self.next_s = time_s + period
        return dt


def mat3_vec(m: list[list[float]], x: float, y: float, z: float) -> list[float]:
    """The product of a 3x3 matrix, given as its rows of Python floats, with ``(x, y, z)``.

    Each component is the left-to-right sum ``(m_i0 x + m_i1 y) + m_i2 z``. Scalar
    arithmetic rather than BLAS: on a 3-vector numpy's call costs several times the nine
    products, and a BLAS kernel may round differently (fused multiply-adds, an order of
    summation that depends on the CPU and on the operands' alignment). This order is the
    one :mod:`controllers.compiled` repeats, so that the two agree bit for bit.
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    return [m00 * x + m01 * y + m02 * z, m10 * x + m11 * y + m12 * z, m20 * x + m21 * y + m22 * z]


def dot3(a: list[float], b: list[float]) -> float:
    """The dot product of two 3-vectors of Python floats, ``(a0 b0 + a1 b1) + a2 b2`` (the
    order of :func:`mat3_vec`, for the same reasons)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _limit_norm_xy(v: list[float], limit: float) -> list[int]:
    """Scale ``v[:2]`` in place to a horizontal norm of at most ``limit``.

    Returns:
        Per horizontal axis, the direction (+1/-1) in which it was cut, else 0, [2] int.
    """
    norm = math.hypot(v[0], v[1])
    if norm <= limit:
        return [0, 0]
    k = limit / norm
    v[0] *= k
    v[1] *= k
    return [(x > 0.0) - (x < 0.0) for x in v[:2]]


class CascadeController:
    """Position -> velocity -> attitude -> rate cascade with a mixer, run multi-rate.

    Args:
        airframe: mass, inertia and rotor geometry (from the model, via
            :meth:`controllers.mixer.Airframe.from_params`).
        gains: the gains; default :func:`controllers.gains.load_gains` (the defaults for
            ``models/quad.xml``).
    """

    def __init__(self, airframe: Airframe, gains: CascadeGains | None = None) -> None:
        self.airframe = airframe
        self.gains = gains if gains is not None else load_gains()
        self.mixer = Mixer(airframe)
        g = self.gains
        # Horizontal limits act on the norm (below), so that a clamp does not turn the
        # direction of travel; the per-axis elements are left unclamped.
        pos_xy = replace(g.position.xy, output_limit=math.inf)
        vel_xy = replace(g.velocity.xy, output_limit=math.inf)
        self._position = PIDAxes((pos_xy, pos_xy, g.position.z))
        self._velocity = PIDAxes((vel_xy, vel_xy, g.velocity.z))
        self._attitude = PIDAxes((g.attitude.roll_pitch, g.attitude.roll_pitch, g.attitude.yaw))
        self._rate = PIDAxes((g.rate.roll_pitch, g.rate.roll_pitch, g.rate.yaw))
        self._pos_schedule = _Schedule(g.rates.position_hz)
        self._att_schedule = _Schedule(g.rates.attitude_hz)
        self._rate_schedule = _Schedule(g.rates.rate_hz)
        self._J = airframe.inertia_body_kg_m2
        self._J_rows = self._J.tolist()  # for mat3_vec, on Python floats
        self._tan_max_tilt = math.tan(g.limits.max_tilt_rad)
        self._min_vertical_acc = MIN_VERTICAL_ACC_FRACTION_G * airframe.gravity_m_s2
        self._rate_mode: NDArray | None = None
        self.reset()

    @property
    def rate_mode(self) -> NDArray | None:
        """The body-rate setpoint flown instead of the attitude loop's (rad/s, FLU, (3,)),
        or None: attitude control (see :meth:`set_rate_mode`)."""
        return None if self._rate_mode is None else self._rate_mode.copy()

    def set_rate_mode(self, rate_sp_body_rad_s: ArrayLike | None) -> None:
        """Fly the rate loop on a fixed body-rate setpoint instead of the attitude loop's
        output (an autopilot's rate, or acro, mode: to test and tune the rate loop on its
        own); None returns to attitude control. Everything else (schedules, the rate PID
        and its anti-windup, the gyroscopic term, the mixer, the loops above feeding the
        collective thrust) runs as usual; the attitude loop does not run meanwhile."""
        self._rate_mode = (None if rate_sp_body_rad_s is None
                           else _vector(rate_sp_body_rad_s, "rate_sp_body_rad_s", "CascadeController.set_rate_mode"))

    def reset(self) -> None:
        """Clear every integrator, filter, hold and schedule: the state of power-on."""
        for loop in (self._position, self._velocity, self._attitude, self._rate):
            loop.reset()
        for schedule in (self._pos_schedule, self._att_schedule, self._rate_schedule):
            schedule.reset()
        gravity = self.airframe.gravity_m_s2
        self._vel_sp = np.zeros(3)
        self._acc_sp = np.array([0.0, 0.0, gravity])
        self._quat_sp = np.array([1.0, 0.0, 0.0, 0.0])
        self._rate_sp = np.zeros(3)
        self._torque = np.zeros(3)
        self._speed_sat = [0, 0]
        self._acc_sat = [0, 0]
        self._acc_z_sat = 0
        self._tilt_limited = False
        self._set_mixer_result(self.mixer.allocate(np.array([self.airframe.weight_n, 0.0, 0.0, 0.0])))
        self._last_time_s: float | None = None

    def update(self, state: VehicleStateLike, setpoint: Setpoint, time_s: float) -> ControlCommand:
        """Run the loops that are due at ``time_s`` and return the rotor thrusts.

        Args:
            state: the estimated (or true) state, see :class:`VehicleStateLike`.
            setpoint: position, yaw and feed-forward.
            time_s: the time of the state, s; non-decreasing from call to call.

        Returns:
            The command; between runs of the rate loop it repeats the last thrusts.

        Raises:
            ValueError: time going backwards.
        """
        ran = self._run_due(state, setpoint, time_s)
        m = self._mixer_result
        # The command shares the held setpoints (new arrays at every run of a loop):
        # read-only, so that a caller's change cannot reach the controller's state.
        for held in (self._torque, self._vel_sp, self._acc_sp, self._quat_sp, self._rate_sp, m.thrust_n):
            held.flags.writeable = False
        return ControlCommand(
            time_s=time_s,
            thrust_n=m.thrust_n,
            collective_thrust_n=float(m.wrench_cmd[0]),
            torque_body_nm=self._torque,
            vel_setpoint_enu_m_s=self._vel_sp,
            acc_setpoint_enu_m_s2=self._acc_sp,
            attitude_setpoint_quat_wxyz=self._quat_sp,
            rate_setpoint_body_rad_s=self._rate_sp,
            mixer=m,
            tilt_limited=self._tilt_limited,
            loops_run=tuple(ran),
        )

    def update_thrust(self, state: VehicleStateLike, setpoint: Setpoint, time_s: float) -> NDArray:
        """:meth:`update` returning only the rotor thrusts, N, (n,), read-only.

        The flight loop's path: it reads nothing else of the command, and building the
        :class:`ControlCommand` at every IMU sample would cost about as much as the
        rate loop itself.
        """
        self._run_due(state, setpoint, time_s)
        thrust = self._mixer_result.thrust_n
        thrust.flags.writeable = False
        return thrust

    def _run_due(self, state: VehicleStateLike, setpoint: Setpoint, time_s: float) -> list[str]:
        """Run the loops due at ``time_s``; return their names, fastest last."""
        if self._last_time_s is not None and time_s < self._last_time_s:
            raise ValueError(f"CascadeController.update: time went backwards ({time_s} < {self._last_time_s})")
        self._last_time_s = time_s
        ran = []
        dt = self._pos_schedule.due(time_s)
        if dt is not None:
            self._run_position(state, setpoint, dt)
            ran.append("position")
        dt = self._att_schedule.due(time_s)
        if dt is not None:
            self._run_attitude(state, dt)
            ran.append("attitude")
        dt = self._rate_schedule.due(time_s)
        if dt is not None:
            self._run_rate(state, dt)
            ran.append("rate")
        return ran

    # -- the loops ---------------------------------------------------------------------

    def _run_position(self, state: VehicleStateLike, sp: Setpoint, dt: float) -> None:
        vel = np.asarray(state.vel_enu_m_s, dtype=float).tolist()
        # Limits met downstream at the last run freeze the integrators in their direction:
        # horizontally the speed limit (position loop) and the acceleration and tilt limits
        # (both loops); vertically the mixer's collective thrust, and for the position
        # loop also the vertical acceleration limits.
        thrust_sat = self._mixer_sat[0]
        vel_sat = [*self._acc_sat, thrust_sat]
        z_sat = thrust_sat or self._acc_z_sat
        pos_sat = [s if s != 0 else a for s, a in zip(self._speed_sat, self._acc_sat)] + [z_sat]
        vel_sp = self._position.update_list(
            sp.pos_enu_m, state.pos_enu_m, dt,
            measurement_rate=vel, feedforward=sp.vel_ff_enu_m_s, saturation=pos_sat,
        )
        self._speed_sat = _limit_norm_xy(vel_sp, self.gains.position.xy.output_limit)

        acc = self._velocity.update_list(vel_sp, vel, dt, feedforward=sp.acc_ff_enu_m_s2, saturation=vel_sat)
        acc_z = acc[2] + self.airframe.gravity_m_s2
        acc[2] = max(acc_z, self._min_vertical_acc)
        self._acc_z_sat = -1 if acc_z < self._min_vertical_acc else self._velocity.axes[2].state.output_saturation
        # Altitude first: the tilt limit scales the horizontal part, never the vertical.
        max_h = min(self.gains.velocity.xy.output_limit, acc[2] * self._tan_max_tilt)
        self._acc_sat = _limit_norm_xy(acc, max_h)
        self._tilt_limited = any(self._acc_sat)
        self._vel_sp = np.array(vel_sp)
        self._acc_sp = np.array(acc)
        self._quat_sp = attitude_from_thrust(self._acc_sp, sp.yaw_rad)

    # The attitude and rate loops run at the IMU rate (250 Hz): they work on Python floats
    # (numpy costs ~1 us per call on a 3-vector, several times the arithmetic), the
    # products with the inertia and the thrust's projection included (mat3_vec, dot3).

    def _run_attitude(self, state: VehicleStateLike, dt: float) -> None:
        if self._rate_mode is not None:
            # A fresh array each run: update() marks the held setpoints read-only.
            self._rate_sp = self._rate_mode.copy()
            return
        ex, ey, ez = attitude_error_body_list(state.quat_wxyz, self._quat_sp)
        # The loop's "measurement" is the attitude relative to the setpoint, -error; its
        # rate is the gyro's, so the derivative term (if any) needs no differencing.
        self._rate_sp = np.array(self._attitude.update_list(
            _ZEROS3, [-ex, -ey, -ez], dt,
            measurement_rate=state.omega_body_rad_s, saturation=self._mixer_sat[1:],
        ))

    def _run_rate(self, state: VehicleStateLike, dt: float) -> None:
        wx, wy, wz = np.asarray(state.omega_body_rad_s, dtype=float).tolist()
        alpha = self._rate.update_list(self._rate_sp, [wx, wy, wz], dt, saturation=self._mixer_sat[1:])
        J = self._J_rows
        hx, hy, hz = mat3_vec(J, wx, wy, wz)
        # J alpha + omega x (J omega): the gyroscopic torque the rotating body needs.
        tx, ty, tz = mat3_vec(J, *alpha)
        torque = [tx + (wy * hz - wz * hy), ty + (wz * hx - wx * hz), tz + (wx * hy - wy * hx)]
        self._torque = np.array(torque)
        # Collective thrust: the thrust setpoint on the current body z axis.
        body_z = body_z_axis(state.quat_wxyz).tolist()
        thrust = max(self.airframe.mass_kg * dot3(self._acc_sp.tolist(), body_z), 0.0)
        self._set_mixer_result(self.mixer.allocate(np.array([thrust, *torque])))

    def _set_mixer_result(self, result: MixerResult) -> None:
        self._mixer_result = result
        # The saturation flags as Python ints, for the anti-windup of the loops above.
        self._mixer_sat = result.saturation.tolist()
