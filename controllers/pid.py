"""The PID element of every loop of the cascade: the paper's integral-separation PID.

The control law (Zhou et al., section 7) is

    u = Kp e + beta Ki integral(e dt) + Kd de/dt,    beta = 1 if |e| <= epsilon else 0,

engineered the way an autopilot needs it:

* **Integral separation**: the integrator accumulates only while ``|e| <= epsilon`` and is
  frozen (kept, not reset) while ``|e| > epsilon``, so that a large transient (a 5 m step)
  does not wind it up. ``epsilon=None`` integrates always (a plain PID). Two forms
  (``separation``): ``"conditional"`` (the default) keeps the frozen integrator's value in
  the output, conditional integration as autopilots do it; ``"beta"`` is the paper's
  formula to the letter, the integral term leaves the output while ``|e| > epsilon`` and
  comes back, with the value it was frozen at, when the error re-enters the band. The
  default is conditional because the beta form steps the output by the whole integral
  each time the error crosses epsilon (out as it leaves the band, back in as it
  re-enters): the integral is the trim the loop has learnt (a wind's drag, a CoM offset),
  and dropping it at the start of a transient is a kick; conditional integration keeps
  the output continuous.
* **Saturation-aware anti-windup** (as PX4's rate controller): no integration in a
  direction in which the element's own output is clamped, or in which the caller reports
  that the actuator downstream is saturated (``saturation=+1``: the output cannot go
  higher, ``-1``: it cannot go lower). Integration *away* from the limit stays allowed.
* An **integrator clamp** ``|I| <= integrator_limit``; the integrator is stored as its
  contribution to the output (``Ki`` already applied, output units), so a gain change
  does not make the output jump.
* **Derivative on the measurement**, not on the error: a setpoint step gives no
  derivative kick. The caller may pass the measured rate directly (the velocity for a
  position loop, the gyro for an attitude loop), otherwise the measurement is
  differenced. Either way it goes through a first-order low-pass filter with a cutoff in
  Hz, discretised exactly (``alpha = 1 - exp(-2 pi f_c dt)``).
* **Output limits** ``|u| <= output_limit``, a **feed-forward** term inside the limit,
  ``reset()``, and a discrete update with an explicit ``dt``.

One implementation: :func:`pid_step` and :func:`pid_reset`, numba-compiled functions over
one element's record (:data:`PID_DTYPE`: its gains, its state, its derivative filter's
cache), which the cascade's compiled update calls as they are and which run uncompiled
(``.py_func``, ``NUMBA_DISABLE_JIT=1``) to the same bits. :class:`PIDGains` is a frozen,
self-validating dataclass; :class:`PID` holds one record and calls the functions,
:class:`PIDState` is a readable copy of the state. :class:`PIDAxes` runs one element per
axis on arrays (three position axes, three body axes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

import core.pymath as pymath
from controllers.errors import ParameterError
from core.jit import njit_cached
from core.pymath import py_max, py_min


# The forms of the integral separation (see PIDGains.separation).
SEPARATION_FORMS = ("conditional", "beta")


@dataclass(frozen=True)
class PIDGains:
    """Gains and limits of one PID element; units follow the loop it sits in.

    For a loop with error ``e`` in units [E] and output ``u`` in units [U]:

    Attributes:
        kp: proportional gain, [U]/[E].
        ki: integral gain, [U]/([E] s).
        kd: derivative gain on the measurement, [U] s/[E].
        epsilon: integral-separation threshold, [E]: integrate only while ``|e| <=
            epsilon``; None integrates always.
        integrator_limit: clamp of the integrator's contribution, ``|I| <=`` this, [U].
        output_limit: clamp of the output, ``|u| <=`` this, [U].
        d_cutoff_hz: cutoff of the low-pass filter on the measurement's derivative, Hz;
            None leaves it unfiltered.
        separation: the form of the integral separation, ``"conditional"`` (the frozen
            integral stays in the output) or ``"beta"`` (the paper's: it leaves the output
            while ``|e| > epsilon``).

    Raises:
        ParameterError: a non-number, a negative or non-finite gain, a non-positive
            threshold, limit or cutoff, an unknown separation form (the error names the
            field).
    """

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    epsilon: float | None = None
    integrator_limit: float = math.inf
    output_limit: float = math.inf
    d_cutoff_hz: float | None = None
    separation: str = "conditional"

    def __post_init__(self) -> None:
        if self.separation not in SEPARATION_FORMS:
            raise ParameterError("PIDGains", "separation",
                                 f"expected one of {', '.join(SEPARATION_FORMS)}, got {self.separation!r}")
        for f in fields(self):
            if f.name == "separation":
                continue
            value = getattr(self, f.name)
            if value is None and f.name in ("epsilon", "d_cutoff_hz"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ParameterError("PIDGains", f.name, f"expected a number, got {value!r}")
            value = float(value)
            object.__setattr__(self, f.name, value)
            if math.isnan(value):
                raise ParameterError("PIDGains", f.name, "expected a number, got NaN")
            if f.name in ("kp", "ki", "kd"):
                if not (math.isfinite(value) and value >= 0.0):
                    raise ParameterError("PIDGains", f.name, f"must be finite and >= 0, got {value}")
            elif f.name == "d_cutoff_hz":
                if not (math.isfinite(value) and value > 0.0):
                    raise ParameterError("PIDGains", f.name, f"must be finite and > 0 (or null), got {value}")
            elif not value > 0.0:
                # epsilon, integrator_limit, output_limit: inf is allowed (no limit).
                raise ParameterError("PIDGains", f.name, f"must be > 0, got {value}")

    def without_separation(self) -> PIDGains:
        """The same gains with integral separation switched off (``epsilon=None``)."""
        return replace(self, epsilon=None)


# -- the record ----------------------------------------------------------------------------
# Units are those of the loop (see PIDGains): [E] the error's, [U] the output's.
PID_GAINS_DTYPE = np.dtype([
    ("kp", "f8"), ("ki", "f8"), ("kd", "f8"),
    ("epsilon", "f8"),  # NaN: None (no integral separation)
    ("integrator_limit", "f8"), ("output_limit", "f8"),
    ("d_cutoff_hz", "f8"),  # NaN: None (no derivative filter)
    ("beta_separation", "b1"),  # separation "beta": the integral leaves the output outside epsilon
], align=True)
PID_STATE_DTYPE = np.dtype([
    ("integral", "f8"),  # the integrator's contribution to the output, [U]
    ("prev_measurement", "f8"), ("has_prev", "b1"),  # the last measurement, [E]; NaN and False before one
    ("derivative", "f8"),  # filtered derivative of the measurement, [E]/s
    ("output", "f8"),  # the last output, [U]
    ("output_saturation", "i8"),  # +1/-1: the last output was clamped at its upper/lower limit, else 0
    ("integrating", "b1"),  # the last step accumulated the integrator
    ("separated", "b1"),  # the last step's |error| exceeded epsilon (integral separation acted)
], align=True)
# The derivative filter's coefficient 1 - exp(-2 pi fc dt), cached with the dt (s) and the
# cutoff (Hz) it is for (NaN: none yet); reset() keeps it.
PID_FILTER_DTYPE = np.dtype([("alpha_dt_s", "f8"), ("alpha_fc_hz", "f8"), ("alpha", "f8")], align=True)
PID_DTYPE = np.dtype([("gains", PID_GAINS_DTYPE), ("state", PID_STATE_DTYPE), ("filter", PID_FILTER_DTYPE)],
                     align=True)


def write_gains(p: np.record, gains: PIDGains) -> None:
    """Store ``gains`` in the record ``p`` (None as NaN)."""
    g = p.gains
    g.kp, g.ki, g.kd = gains.kp, gains.ki, gains.kd
    g.epsilon = math.nan if gains.epsilon is None else gains.epsilon
    g.integrator_limit, g.output_limit = gains.integrator_limit, gains.output_limit
    g.d_cutoff_hz = math.nan if gains.d_cutoff_hz is None else gains.d_cutoff_hz
    g.beta_separation = gains.separation == "beta"


# -- the one implementation ----------------------------------------------------------------


@njit_cached(pymath)
def pid_step(p, setpoint, measurement, dt, has_rate, measurement_rate, feedforward, saturation):
    """Advance the element of record ``p`` one step (:meth:`PID.update` without the checks).

    Args:
        p: the element's record (:data:`PID_DTYPE`), updated in place.
        setpoint, measurement: [E].
        dt: time step, s, positive and finite (checked by the caller).
        has_rate: whether ``measurement_rate`` ([E]/s) replaces differencing.
        feedforward: [U], inside the output limit.
        saturation: +1/-1/0, the direction in which the actuator downstream is saturated.

    Returns:
        The output, [U].
    """
    g = p.gains
    s = p.state
    error = setpoint - measurement

    has_prev = s.has_prev
    if has_rate:
        raw_rate = measurement_rate
    elif not has_prev:
        # No history: a zero derivative rather than a kick from an unknown past.
        raw_rate = 0.0
    else:
        raw_rate = (measurement - s.prev_measurement) / dt
    fc = g.d_cutoff_hz
    if math.isnan(fc) or not has_prev:  # no filter (d_cutoff_hz None), or no history
        derivative = raw_rate
    else:
        f = p.filter
        if dt != f.alpha_dt_s or fc != f.alpha_fc_hz:
            # The loops run on a fixed grid: exp() only when dt (or the gain) changes.
            f.alpha_dt_s = dt
            f.alpha_fc_hz = fc
            f.alpha = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        d_prev = s.derivative
        derivative = d_prev + f.alpha * (raw_rate - d_prev)
    s.derivative = derivative
    s.prev_measurement = measurement
    s.has_prev = True

    p_term = g.kp * error
    d_term = -g.kd * derivative
    lim = g.output_limit
    eps = g.epsilon
    separated = not math.isnan(eps) and abs(error) > eps  # epsilon None: never
    s.separated = separated
    # The paper's beta form: outside epsilon the integral term is not in the output.
    leave_out = separated and g.beta_separation
    integral = 0.0 if leave_out else s.integral
    # The element's own saturation is judged on the output before this step's
    # increment: integrating further into a clamped output only winds it up.
    unclamped = p_term + integral + d_term + feedforward
    own = 1 if unclamped > lim else (-1 if unclamped < -lim else 0)
    # ki >= 0, so a positive error pushes the output up: blocked when the output, or
    # the actuator downstream, is saturated upwards (and vice versa).
    blocked = (own * error > 0.0) or (saturation * error > 0.0)
    ki = g.ki
    integrating = ki > 0.0 and not separated and not blocked
    s.integrating = integrating
    if integrating:
        ilim = g.integrator_limit
        integral = py_min(py_max(integral + ki * error * dt, -ilim), ilim)
        s.integral = integral

    u = p_term + integral + d_term + feedforward
    if u > lim:
        u = lim
        s.output_saturation = 1
    elif u < -lim:
        u = -lim
        s.output_saturation = -1
    else:
        s.output_saturation = 0
    s.output = u
    return u


# The same step, inlined by numba where the cascade calls it at every IMU sample (the
# attitude and rate loops: no call); the position loop (50 Hz) calls pid_step, which keeps
# the compile time down (each inlined copy is compiled anew).
# (Under NUMBA_DISABLE_JIT pid_step is the function itself.)
pid_step_inline = njit_cached(pymath, inline="always")(getattr(pid_step, "py_func", pid_step))


@njit_cached(pymath)
def pid_reset(p, integral):
    """Forget the history of the element of record ``p`` (the filter's cache is kept);
    preload the integrator with ``integral`` ([U]) within its clamp."""
    s = p.state
    lim = p.gains.integrator_limit
    s.integral = py_min(py_max(integral, -lim), lim)
    s.prev_measurement = math.nan
    s.has_prev = False
    s.derivative = 0.0
    s.output = 0.0
    s.output_saturation = 0
    s.integrating = False
    s.separated = False


# -- the readable API ------------------------------------------------------------------------


@dataclass
class PIDState:
    """The state of one PID element (apart from its gains), a copy of its record's.

    Attributes:
        integral: integrator contribution to the output, output units.
        prev_measurement: measurement of the previous update (None before the first).
        derivative: filtered derivative of the measurement, measurement units / s.
        output: the last output, output units.
        output_saturation: +1/-1 if the last output was clamped at its upper/lower
            limit, else 0.
        integrating: whether the last update accumulated the integrator.
    """

    integral: float = 0.0
    prev_measurement: float | None = None
    derivative: float = 0.0
    output: float = 0.0
    output_saturation: int = 0
    integrating: bool = False


class PID:
    """One discrete PID element with integral separation and anti-windup.

    Args:
        gains: the element's gains and limits.
        record: the record to hold the element in, a 1-element :data:`PID_DTYPE` recarray
            (a view into a larger record, as :class:`controllers.cascade.CascadeController`
            passes); default a new one. Its gains are written and its state reset.

    Attributes:
        record: the element's record (gains, state, filter cache), what :func:`pid_step`
            updates.
    """

    def __init__(self, gains: PIDGains, *, record: np.recarray | None = None) -> None:
        self.record = rec = np.zeros(1, PID_DTYPE).view(np.recarray) if record is None else record
        self.gains = gains
        # The state of reset(), set here without compiled code (a process's first call of a
        # compiled function costs ~0.5 s: not in a constructor).
        rec.state = np.zeros(1, PID_STATE_DTYPE)
        rec.state.prev_measurement = math.nan
        rec.filter.alpha_dt_s = rec.filter.alpha_fc_hz = math.nan  # no coefficient cached yet
        rec.filter.alpha = 0.0

    @property
    def gains(self) -> PIDGains:
        """The element's gains and limits."""
        return self._gains

    @gains.setter
    def gains(self, gains: PIDGains) -> None:
        self._gains = gains
        write_gains(self.record[0], gains)

    @property
    def state(self) -> PIDState:
        """A copy of the element's state."""
        s = self.record[0].state
        return PIDState(
            integral=float(s.integral),
            prev_measurement=float(s.prev_measurement) if s.has_prev else None,
            derivative=float(s.derivative),
            output=float(s.output),
            output_saturation=int(s.output_saturation),
            integrating=bool(s.integrating),
        )

    def reset(self, integral: float = 0.0) -> None:
        """Forget the history; optionally preload the integrator (output units)."""
        pid_reset(self.record[0], float(integral))

    def update(
        self,
        setpoint: float,
        measurement: float,
        dt: float,
        *,
        measurement_rate: float | None = None,
        feedforward: float = 0.0,
        saturation: int = 0,
    ) -> float:
        """Advance one step and return the output (:func:`pid_step`).

        Args:
            setpoint: desired value, [E].
            measurement: measured value, [E].
            dt: time since the previous update, s (> 0).
            measurement_rate: measured time derivative of ``measurement``, [E]/s, used by
                the derivative term instead of differencing (still low-pass filtered).
            feedforward: added to the output inside the output limit, [U].
            saturation: +1 if the actuator downstream cannot follow a larger output, -1
                if it cannot follow a smaller one, 0 if free: the integrator is frozen in
                that direction.

        Returns:
            The output ``u``, [U], within ``[-output_limit, output_limit]``.

        Raises:
            ValueError: ``dt`` not positive and finite.
        """
        _check_dt(dt)
        has_rate = measurement_rate is not None
        return pid_step(self.record[0], float(setpoint), float(measurement), float(dt), has_rate,
                        float(measurement_rate) if has_rate else 0.0, float(feedforward), int(saturation))


def _check_dt(dt: float) -> None:
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"PID.update: dt must be positive and finite, got {dt}")


class PIDAxes:
    """Independent PID elements, one per axis, updated together on arrays.

    Args:
        gains: one :class:`PIDGains` per axis (for example ``(xy, xy, z)``).
        record: the records to hold them in, an (n,) :data:`PID_DTYPE` recarray (a view
            into a larger record); default new ones.

    Attributes:
        record: the elements' records, (n,).
        axes: one :class:`PID` per axis, each over its row of ``record``.
    """

    def __init__(self, gains: Sequence[PIDGains], *, record: np.recarray | None = None) -> None:
        self.record = np.zeros(len(gains), PID_DTYPE).view(np.recarray) if record is None else record
        self.axes = tuple(PID(g, record=self.record[i:i + 1]) for i, g in enumerate(gains))

    def __len__(self) -> int:
        return len(self.axes)

    def reset(self, integral: ArrayLike | None = None) -> None:
        """Reset every axis; optionally preload the integrators (output units, (n,))."""
        values = np.zeros(len(self.axes)) if integral is None else np.asarray(integral, dtype=float)
        for pid, i in zip(self.axes, values, strict=True):
            pid.reset(float(i))

    def update(
        self,
        setpoint: ArrayLike,
        measurement: ArrayLike,
        dt: float,
        *,
        measurement_rate: ArrayLike | None = None,
        feedforward: ArrayLike | None = None,
        saturation: ArrayLike | None = None,
    ) -> NDArray:
        """Advance every axis one step; arguments as :meth:`PID.update`, arrays of shape (n,).

        Returns:
            Outputs, shape (n,).
        """
        n = len(self.axes)
        rate = [None] * n if measurement_rate is None else np.broadcast_to(measurement_rate, n).tolist()
        ff = np.zeros(n) if feedforward is None else feedforward
        sat = np.zeros(n, dtype=int) if saturation is None else saturation
        sp, meas, ff, sat = (np.broadcast_to(a, n).tolist() for a in (setpoint, measurement, ff, sat))
        return np.array([pid.update(s, m, dt, measurement_rate=r, feedforward=f, saturation=u)
                         for pid, s, m, r, f, u in zip(self.axes, sp, meas, rate, ff, sat, strict=True)])

    @property
    def integral(self) -> NDArray:
        """Integrator contributions, output units, (n,)."""
        return self.record.state.integral.copy()

    @property
    def output_saturation(self) -> NDArray:
        """Per-axis output clamp direction of the last update (+1, -1, 0), (n,)."""
        return self.record.state.output_saturation.astype(int)

