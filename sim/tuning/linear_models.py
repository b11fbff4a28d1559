"""Linear, sampled-data models of the cascade's loops, built from the compiled MuJoCo model.

Each loop of :class:`controllers.cascade.CascadeController` is linearised about level
hover and modelled exactly as it is simulated: the same timestep, the same integrator,
the same sample rates, the same discrete PID law. Nothing is fitted.

The plant (one axis, about hover)
=================================
The controller turns an angular-acceleration setpoint ``alpha`` into a torque
``J_ctrl alpha`` (the gyroscopic term vanishes at hover), the mixer ``A`` turns it into
rotor thrusts, the rotors (first-order lag ``tau``) push, and the airframe's geometry
``B`` (rotor arms, spin directions, torque ratio) and inertia ``J`` turn thrust back
into an angular acceleration::

    omega' = b act,    act' = (alpha_cmd - act) / tau,    b = [J^-1 B A J_ctrl]_ii

``b`` is 1 when the controller's airframe is the model's (it is read from the same
compiled model), and is computed, not assumed. Vertically ``z'' = b_z act`` with
``b_z = [B A]_00 m_ctrl / m``. Horizontally, at hover the thrust is ``m g`` and a tilt
``theta`` accelerates the vehicle by ``g theta`` (pitch: east; roll: north, sign -).

The discretisation is MuJoCo's own (``models/quad.xml``: Euler, ``dyntype
filterexact``), per physics step ``dt``:

* ``act[k+1] = a act[k] + (1 - a) u[k]`` with ``a = exp(-dt / tau)`` (exact filter);
* the force of step ``k`` uses ``act[k]`` (MuJoCo computes actuator forces from the
  activation at the start of the step: one physics step of actuation delay);
* semi-implicit Euler: ``v[k+1] = v[k] + dt acc[k]``, then ``q[k+1] = q[k] + dt v[k+1]``.

``tests/test_tune_models.py`` checks these matrices against MuJoCo's own finite-difference
linearisation (``mjd_transitionFD``).

Sample rates and delays
=======================
The controller computes in zero simulated time (its input is the state after a physics
step, its output is applied from that step on), holds each loop's output until the loop
runs again (zero-order hold) and runs the loops that are due at one call outermost
first, so a new outer setpoint reaches the inner loop at once. The model reproduces this
by *lifting*: the physics-step plant with its input held for ``n`` steps is the plant
seen by a loop of period ``n dt`` (``A^n``, ``sum_j A^j B``), exact at the sample
instants. The loop is closed at its period, then the closed loop is lifted again to the
period of the loop around it. The only delays are thus the ones the simulation has: the
zero-order holds, the actuation step and the motor lag.

The PID element
===============
:func:`pid_state_space` is the linear range of :class:`controllers.pid.PID` (errors
within the integral-separation threshold, no output clamp, no saturation upstream): the
integrator ``I[k] = I[k-1] + ki dt e[k]``, the derivative on the measurement (differenced,
or the measured rate) through the exact first-order filter ``alpha = 1 - exp(-2 pi f_c
dt)``, and ``u = kp e + I - kd d``.

Loops
=====
``LOOPS`` names them; each is the chain of levels from the rate loop (or, vertically,
the velocity loop) up to the loop itself, the inner ones closed with their gains:

=================  ===========================================  =======  ========
loop               levels, innermost first                      output   unit
=================  ===========================================  =======  ========
rate_roll          rate (roll)                                  p        rad/s
rate_pitch         rate (pitch)                                 q        rad/s
rate_yaw           rate (yaw)                                   r        rad/s
roll               rate, attitude (roll)                        roll     rad
pitch              rate, attitude (pitch)                       pitch    rad
yaw                rate, attitude (yaw)                         yaw      rad
velocity           rate, attitude (pitch), velocity (east)      v_east   m/s
position           ... velocity (east), position (east)         east     m
vertical_velocity  velocity (up)                                v_up     m/s
altitude           velocity (up), position (up)                 up       m
=================  ===========================================  =======  ========

The horizontal loops are modelled along east at zero heading (the pitch axis); north
(the roll axis) has the same model up to the sign of ``g`` and ``b``, which the
controller's inertia scaling makes equal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import control as ct
import numpy as np
from numpy.typing import NDArray

from controllers.gains import CascadeGains
from controllers.mixer import Airframe, Mixer
from controllers.pid import PIDGains

# Axis indices of the mixer's wrench [thrust, roll, pitch, yaw].
_WRENCH_INDEX = {"roll": 1, "pitch": 2, "yaw": 3}
# How far a ratio of periods may be from an integer and still count as one.
_RATIO_TOLERANCE = 1e-6


class LinearModelError(ValueError):
    """Gains or rates the linear model cannot represent; ``str(err)`` is one line, ``field: problem``,
    the field a dotted gains key (``rates.rate_hz``)."""


@dataclass(frozen=True)
class PlantConstants:
    """What the linear plant needs of the vehicle, read from the compiled model.

    Attributes:
        timestep_s: physics timestep, s.
        motor_tau_s: first-order motor time constant, s.
        gravity_m_s2: the model's gravity, m/s^2 (the plant's ``g theta``).
        gravity_ctrl_m_s2: the controller's gravity, m/s^2 (its tilt ``a / g``).
        effectiveness: plant gain ``b`` per axis ``roll``, ``pitch``, ``yaw``
            ((rad/s^2) per (rad/s^2) commanded) and ``vertical`` ((m/s^2) per (m/s^2)).
        com_height_m: height of the centre of mass above the body origin, m (negative:
            below). The state the controller reads is the body origin's, which a rotation
            moves by ``omega x (-com)`` relative to the centre of mass.
    """

    timestep_s: float
    motor_tau_s: float
    gravity_m_s2: float
    gravity_ctrl_m_s2: float
    effectiveness: Mapping[str, float]
    com_height_m: float = 0.0

    def __post_init__(self) -> None:
        missing = {"roll", "pitch", "yaw", "vertical"} - set(self.effectiveness)
        if missing:
            raise ValueError(f"PlantConstants.effectiveness: missing axes {sorted(missing)}")
        for name in ("timestep_s", "motor_tau_s", "gravity_m_s2", "gravity_ctrl_m_s2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"PlantConstants.{name} must be positive, got {getattr(self, name)}")
        object.__setattr__(self, "effectiveness", MappingProxyType(dict(self.effectiveness)))

    @classmethod
    def from_params(cls, params, airframe: Airframe | None = None) -> PlantConstants:
        """The constants of a vehicle (``sim.plant.vehicle.VehicleParams``) flown by a controller.

        Args:
            params: the model's parameters (``VehicleParams.from_model``).
            airframe: what the controller believes (default: the same model, via
                :meth:`controllers.mixer.Airframe.from_params`).
        """
        model_frame = Airframe.from_params(params)
        ctrl_frame = airframe if airframe is not None else model_frame
        # B: the model's rotor geometry (positions about the CoM, spins, torque ratio);
        # A: the controller's allocation.
        B = Mixer(model_frame).effectiveness
        A = Mixer(ctrl_frame).allocation
        BA = B @ A
        J_inv = np.linalg.inv(np.asarray(params.inertia_body_kg_m2))
        J_ctrl = ctrl_frame.inertia_body_kg_m2
        rot = J_inv @ BA[1:, 1:] @ J_ctrl
        b = {axis: float(rot[i - 1, i - 1]) for axis, i in _WRENCH_INDEX.items()}
        b["vertical"] = float(BA[0, 0] * ctrl_frame.mass_kg / params.mass_kg)
        return cls(
            timestep_s=float(params.timestep_s),
            motor_tau_s=float(params.motor_tau_s),
            gravity_m_s2=float(params.gravity_m_s2),
            gravity_ctrl_m_s2=float(ctrl_frame.gravity_m_s2),
            effectiveness=b,
            com_height_m=float(np.asarray(params.com_body_m)[2]),
        )


@dataclass(frozen=True)
class Level:
    """One loop of a chain, as the linear model closes it.

    Attributes:
        name: ``rate``, ``attitude``, ``velocity`` or ``position`` (its gains section).
        key: the dotted gains key of its PID block (``rate.roll_pitch``).
        gains: the PID block.
        rate_key: the dotted gains key of its rate (``rates.rate_hz``).
        period_s: the loop's sample period, s.
        measured: the plant output it feeds back (``omega``, ``angle``, ``vel``, ``pos``).
        measured_rate: the output its derivative term reads (None: it differences).
        output_scale: setpoint of the level inside per unit of this level's output (the
            velocity loop's acceleration becomes a tilt ``a / g``; else 1).
    """

    name: str
    key: str
    gains: PIDGains
    rate_key: str
    period_s: float
    measured: str
    measured_rate: str | None
    output_scale: float = 1.0


@dataclass(frozen=True)
class LoopSpec:
    """A loop of the cascade: the axis it acts on and its chain of levels.

    Attributes:
        name: the loop's name (a key of :data:`LOOPS`).
        axis: ``roll``, ``pitch``, ``yaw`` or ``vertical``.
        levels: innermost first; the last is the loop itself.
        unit: the unit of the controlled output.
    """

    name: str
    axis: str
    levels: tuple[str, ...]
    unit: str


LOOPS: dict[str, LoopSpec] = {
    spec.name: spec
    for spec in (
        LoopSpec("rate_roll", "roll", ("rate",), "rad/s"),
        LoopSpec("rate_pitch", "pitch", ("rate",), "rad/s"),
        LoopSpec("rate_yaw", "yaw", ("rate",), "rad/s"),
        LoopSpec("roll", "roll", ("rate", "attitude"), "rad"),
        LoopSpec("pitch", "pitch", ("rate", "attitude"), "rad"),
        LoopSpec("yaw", "yaw", ("rate", "attitude"), "rad"),
        LoopSpec("velocity", "pitch", ("rate", "attitude", "velocity"), "m/s"),
        LoopSpec("position", "pitch", ("rate", "attitude", "velocity", "position"), "m"),
        LoopSpec("vertical_velocity", "vertical", ("velocity",), "m/s"),
        LoopSpec("altitude", "vertical", ("velocity", "position"), "m"),
    )
}
# Per level: the field of gains.rates that sets its period, the output it feeds back and
# the one its derivative reads (None: it differences).
_LEVEL_SIGNALS = {"rate": ("rate_hz", "omega", None), "attitude": ("attitude_hz", "angle", "omega"),
                  "velocity": ("position_hz", "vel", None), "position": ("position_hz", "pos", "vel")}


def levels_of(spec: LoopSpec, gains: CascadeGains, constants: PlantConstants) -> tuple[Level, ...]:
    """The levels of a loop's chain with their gains and periods."""
    levels = []
    for name in spec.levels:
        rate_field, measured, measured_rate = _LEVEL_SIGNALS[name]
        if name in ("rate", "attitude"):
            block = "yaw" if spec.axis == "yaw" else "roll_pitch"
        else:
            block = "z" if spec.axis == "vertical" else "xy"
        scale = 1.0 / constants.gravity_ctrl_m_s2 if (name, block) == ("velocity", "xy") else 1.0
        levels.append(Level(name, f"{name}.{block}", getattr(getattr(gains, name), block), f"rates.{rate_field}",
                            1.0 / getattr(gains.rates, rate_field), measured, measured_rate, scale))
    return tuple(levels)


# -- discrete systems (single input, named outputs) ---------------------------------------


@dataclass(frozen=True)
class Discrete:
    """A single-input discrete state-space system with named outputs.

    ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``.

    Attributes:
        A: (n, n). B: (n, 1). C: (p, n). D: (p, 1).
        dt: sample period, s.
        outputs: the names of the p outputs.
    """

    A: NDArray
    B: NDArray
    C: NDArray
    D: NDArray
    dt: float
    outputs: tuple[str, ...]

    def row(self, name: str) -> tuple[NDArray, NDArray]:
        """The (C, D) rows of an output, shapes (n,) and (1,)."""
        i = self.outputs.index(name)
        return self.C[i], self.D[i]

    def to_ss(self, output: str | None = None) -> ct.StateSpace:
        """A python-control system, of one output or of all."""
        if output is None:
            return ct.ss(self.A, self.B, self.C, self.D, self.dt, outputs=list(self.outputs))
        c, d = self.row(output)
        return ct.ss(self.A, self.B, c[None, :], d[None, :], self.dt)


def physics_plant(constants: PlantConstants, axis: str, depth: str) -> Discrete:
    """One axis of the airframe at hover, per physics step, as MuJoCo integrates it.

    Args:
        constants: the vehicle's constants.
        axis: ``roll``, ``pitch``, ``yaw`` or ``vertical``.
        depth: the outermost quantity needed: rotational axes ``omega``, ``angle``,
            ``vel`` or ``pos`` (translation along east for pitch, north for roll);
            ``vertical``: ``vel`` or ``pos``.

    Returns:
        Input: the angular-acceleration command (rad/s^2) or, vertically, the vertical
        acceleration command about hover (m/s^2). States ``act`` (the lagged command),
        then the chain ``omega, angle, vel, pos`` (or ``vel, pos``), each an output
        (horizontal velocity and position: of the body origin, see ``com_height_m``).
    """
    dt, tau = constants.timestep_s, constants.motor_tau_s
    a = math.exp(-dt / tau)
    b = constants.effectiveness[axis]
    if axis == "vertical":
        names = ("act", "vel", "pos")
        # q'' = b act: v += dt b act; q += dt v_new.
        A = np.array([[a, 0.0, 0.0], [dt * b, 1.0, 0.0], [dt * dt * b, dt, 1.0]])
    else:
        if axis == "yaw" and depth not in ("omega", "angle"):
            raise ValueError("physics_plant: yaw has no translation")
        # Pitch tilts body z towards +east, roll towards -north (FLU, ENU, zero heading).
        sg = constants.gravity_m_s2 * (-1.0 if axis == "roll" else 1.0)
        names = ("act", "omega", "angle", "vel", "pos")
        A = np.array(
            [
                [a, 0.0, 0.0, 0.0, 0.0],
                [dt * b, 1.0, 0.0, 0.0, 0.0],
                [dt * dt * b, dt, 1.0, 0.0, 0.0],
                # The tilt of step k accelerates step k (the force uses qpos[k]).
                [0.0, 0.0, dt * sg, 1.0, 0.0],
                [0.0, 0.0, dt * dt * sg, dt, 1.0],
            ]
        )
    n = names.index(depth) + 1
    A = A[:n, :n]
    B = np.zeros((n, 1))
    B[0, 0] = 1.0 - a
    C = np.eye(n)
    if axis in ("roll", "pitch") and n >= 4:
        # The states are the centre of mass's; the outputs the body origin's, which sits
        # -com above it: v_origin = v_com + omega x (-com) (east: -c_z q; north: +c_z p).
        lever = constants.com_height_m * (1.0 if axis == "roll" else -1.0)
        C[3, 1] = lever
        if n == 5:
            C[4, 2] = lever
    return Discrete(A, B, C, np.zeros((n, 1)), dt, names[:n])


def hold(sys: Discrete, n: int) -> Discrete:
    """The system seen at every ``n``-th sample with its input held for ``n`` samples.

    Exact lifting of a zero-order hold: ``A^n`` and ``sum_{j<n} A^j B``; outputs are
    sampled at the first of the ``n`` fast samples.
    """
    if n == 1:
        return sys
    An = np.eye(sys.A.shape[0])
    Bn = np.zeros_like(sys.B)
    for _ in range(n):
        Bn = sys.A @ Bn + sys.B
        An = sys.A @ An
    return Discrete(An, Bn, sys.C, sys.D, sys.dt * n, sys.outputs)


def period_ratio(slow_s: float, fast_s: float, field: str) -> int:
    """``slow_s / fast_s`` as an integer.

    Raises:
        LinearModelError: the ratio is not an integer (``field`` names the rate).
    """
    ratio = slow_s / fast_s
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > _RATIO_TOLERANCE * ratio:
        raise LinearModelError(f"{field}: a period of {1e3 * slow_s:g} ms is not a multiple of {1e3 * fast_s:g} ms "
                               "(the loop inside); the sampled-data model needs integer ratios")
    return n


def pid_state_space(gains: PIDGains, dt: float, *, rate_input: bool) -> Discrete:
    """The linear range of :class:`controllers.pid.PID` at period ``dt``.

    Inputs are stacked ``[r, y, ydot]`` (setpoint, measurement, measured rate) in the
    ``B``/``D`` columns, so this is the one multi-input :class:`Discrete`. States (only
    those the gains use): the integrator ``I[k-1]``; for the derivative the last
    measurement ``y[k-1]`` (differenced) and the filtered derivative ``d[k-1]``.

    Args:
        gains: the PID block.
        dt: its period, s.
        rate_input: the derivative reads ``ydot`` (else it differences ``y``).

    Returns:
        Output ``u``; ``B`` (n, 3), ``D`` (1, 3).
    """
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    alpha = 1.0 if gains.d_cutoff_hz is None else 1.0 - math.exp(-2.0 * math.pi * gains.d_cutoff_hz * dt)
    D = np.array([[kp, -kp, 0.0]])
    use_i, use_d = ki > 0.0, kd > 0.0
    n = int(use_i) + (int(use_d) * (1 if rate_input else 2))
    A = np.zeros((n, n))
    B = np.zeros((n, 3))
    Cm = np.zeros((1, n))
    i = 0
    if use_i:
        # I[k] = I[k-1] + ki dt (r - y); u includes I[k].
        A[i, i] = 1.0
        B[i, :] = [ki * dt, -ki * dt, 0.0]
        Cm[0, i] = 1.0
        D = D + np.array([[ki * dt, -ki * dt, 0.0]])
        i += 1
    if use_d:
        if rate_input:
            raw_in, raw_x = np.array([0.0, 0.0, 1.0]), np.zeros(n)
            j_d = i
        else:
            j_y, j_d = i, i + 1
            # y[k-1] <- y[k]; raw = (y - y[k-1]) / dt.
            B[j_y, :] = [0.0, 1.0, 0.0]
            raw_in = np.array([0.0, 1.0 / dt, 0.0])
            raw_x = np.zeros(n)
            raw_x[j_y] = -1.0 / dt
        # d[k] = (1 - alpha) d[k-1] + alpha raw; u -= kd d[k].
        A[j_d, :] += alpha * raw_x
        A[j_d, j_d] += 1.0 - alpha
        B[j_d, :] += alpha * raw_in
        Cm[0, :] -= kd * (alpha * raw_x)
        Cm[0, j_d] -= kd * (1.0 - alpha)
        D = D - kd * alpha * raw_in[None, :]
    return Discrete(A, B, Cm, D, dt, ("u",))


def close_level(inner: Discrete, level: Level) -> tuple[Discrete, Discrete]:
    """Close one level around ``inner`` (already at the level's period).

    Returns:
        ``(closed, loop)``: the closed loop from the level's setpoint to every output of
        ``inner`` plus ``e_<level>`` and ``u_<level>``; the loop transfer function broken
        at the PID's output, ``L = -u / w`` with ``w`` injected there, setpoint zero.
    """
    pid = pid_state_space(level.gains, inner.dt, rate_input=level.measured_rate is not None)
    for name in filter(None, (level.measured, level.measured_rate)):
        if np.any(inner.row(name)[1] != 0.0):
            raise ValueError(f"close_level: output {name!r} has a direct feedthrough")
    cy = inner.row(level.measured)[0]
    cyd = np.zeros_like(cy) if level.measured_rate is None else inner.row(level.measured_rate)[0]
    # The PID's inputs [r, y, ydot] = Er r + Ex x.
    Er = np.array([[1.0], [0.0], [0.0]])
    Ex = np.vstack([np.zeros_like(cy), cy, cyd])
    s = level.output_scale
    n, m = inner.A.shape[0], pid.A.shape[0]
    # u = Cc xc + Dc (Er r + Ex x); inner input v = s u.
    u_x = pid.D @ Ex  # (1, n)
    u_c = pid.C  # (1, m)
    u_r = pid.D @ Er  # (1, 1)
    A = np.block([[inner.A + s * inner.B @ u_x, s * inner.B @ u_c], [pid.B @ Ex, pid.A]])
    B = np.vstack([s * inner.B @ u_r, pid.B @ Er])
    C_in = np.hstack([inner.C + s * inner.D @ u_x, s * inner.D @ u_c])
    D_in = s * inner.D @ u_r
    e_x = np.hstack([-cy, np.zeros(m)])[None, :]
    C = np.vstack([C_in, e_x, np.hstack([u_x, u_c])])
    D = np.vstack([D_in, [[1.0]], u_r])
    outputs = (*inner.outputs, f"e_{level.name}", f"u_{level.name}")
    closed = Discrete(A, B, C, D, inner.dt, outputs)

    A_open = np.block([[inner.A, np.zeros((n, m))], [pid.B @ Ex, pid.A]])
    B_open = np.vstack([s * inner.B, np.zeros((m, 1))])
    loop = Discrete(A_open, B_open, -np.hstack([u_x, u_c]), np.zeros((1, 1)), inner.dt, ("L",))
    return closed, loop


@dataclass(frozen=True)
class LoopModel:
    """The linear model of one loop with the current gains.

    Attributes:
        spec: which loop.
        levels: its chain, innermost first.
        loop: the loop transfer function ``L`` (broken at the loop's PID output, the
            loops inside closed), at the loop's period.
        closed: the closed loop from the loop's setpoint to every output (the plant's
            quantities, and ``e_*``/``u_*`` of every level of the chain).
    """

    spec: LoopSpec
    levels: tuple[Level, ...]
    loop: Discrete
    closed: Discrete

    @property
    def period_s(self) -> float:
        """The loop's sample period, s."""
        return self.loop.dt

    @property
    def output(self) -> str:
        """Name of the controlled output of ``closed`` (``omega``, ``angle``, ``vel``, ``pos``)."""
        return self.levels[-1].measured


def open_chain(constants: PlantConstants, gains: CascadeGains, name: str) -> tuple[Discrete, Level]:
    """The system the loop ``name`` closes around, and the loop's level.

    Returns:
        ``(inner, level)``: the plant with the loops inside closed, lifted to the loop's
        period (input: the loop's output, before ``level.output_scale``), and the level.

    Raises:
        KeyError: an unknown loop.
        LinearModelError: loop periods that are not integer multiples of the loop
            inside (or of the physics timestep).
    """
    spec = LOOPS[name]
    levels = levels_of(spec, gains, constants)
    sys = physics_plant(constants, spec.axis, levels[-1].measured)
    fast = constants.timestep_s
    for k, level in enumerate(levels):
        sys = hold(sys, period_ratio(level.period_s, fast, level.rate_key))
        fast = level.period_s
        if k < len(levels) - 1:
            sys, _ = close_level(sys, level)
    return sys, levels[-1]


def loop_model(constants: PlantConstants, gains: CascadeGains, name: str) -> LoopModel:
    """Build the linear model of loop ``name`` (a key of :data:`LOOPS`).

    Raises:
        KeyError: an unknown loop.
        LinearModelError: see :func:`open_chain`.
    """
    inner, level = open_chain(constants, gains, name)
    closed, loop = close_level(inner, level)
    return LoopModel(LOOPS[name], levels_of(LOOPS[name], gains, constants), loop, closed)
