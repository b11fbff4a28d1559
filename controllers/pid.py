"""The PID element of every loop of the cascade: the paper's integral-separation PID.

The control law (Zhou et al., section 7) is

    u = Kp e + beta Ki integral(e dt) + Kd de/dt,    beta = 1 if |e| <= epsilon else 0,

engineered the way an autopilot needs it:

* **Integral separation**: the integrator accumulates only while ``|e| <= epsilon`` and is
  frozen (kept, not reset) while ``|e| > epsilon``, so that a large transient (a 5 m step)
  does not wind it up. ``epsilon=None`` integrates always (a plain PID).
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

:class:`PIDGains` is a frozen, self-validating dataclass; the mutable state lives in
:class:`PIDState`, apart from the gains. :class:`PIDAxes` runs one element per axis on
arrays (three position axes, three body axes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError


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

    Raises:
        ParameterError: a non-number, a negative or non-finite gain, a non-positive
            threshold, limit or cutoff (the error names the field).
    """

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    epsilon: float | None = None
    integrator_limit: float = math.inf
    output_limit: float = math.inf
    d_cutoff_hz: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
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


@dataclass
class PIDState:
    """Mutable state of one PID element (apart from its gains).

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
    """

    def __init__(self, gains: PIDGains) -> None:
        self.gains = gains
        self.state = PIDState()
        # The derivative filter's coefficient, cached with the dt and cutoff it is for.
        self._alpha_dt = self._alpha_fc = math.nan
        self._alpha = 0.0

    def reset(self, integral: float = 0.0) -> None:
        """Forget the history; optionally preload the integrator (output units)."""
        lim = self.gains.integrator_limit
        self.state = PIDState(integral=min(max(float(integral), -lim), lim))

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
        """Advance one step and return the output.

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
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"PID.update: dt must be positive and finite, got {dt}")
        return self._step(
            setpoint, measurement, dt,
            None if measurement_rate is None else float(measurement_rate), feedforward, saturation,
        )

    def _step(
        self, setpoint: float, measurement: float, dt: float, measurement_rate: float | None,
        feedforward: float, saturation: int,
    ) -> float:
        """:meth:`update` without the argument checks, positional: the hot path of
        :class:`PIDAxes`, called three times per loop at the IMU rate, where keyword
        parsing and re-validation would cost more than the arithmetic (``dt`` is checked
        by the caller)."""
        g, s = self.gains, self.state
        error = setpoint - measurement

        prev = s.prev_measurement
        if measurement_rate is not None:
            raw_rate = measurement_rate
        elif prev is None:
            # No history: a zero derivative rather than a kick from an unknown past.
            raw_rate = 0.0
        else:
            raw_rate = (measurement - prev) / dt
        fc = g.d_cutoff_hz
        if fc is None or prev is None:
            derivative = raw_rate
        else:
            if dt != self._alpha_dt or fc != self._alpha_fc:
                # The loops run on a fixed grid: exp() only when dt (or the gain) changes.
                self._alpha_dt, self._alpha_fc = dt, fc
                self._alpha = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
            derivative = s.derivative + self._alpha * (raw_rate - s.derivative)
        s.derivative = derivative
        s.prev_measurement = measurement

        p_term = g.kp * error
        d_term = -g.kd * derivative
        lim = g.output_limit
        integral = s.integral
        # The element's own saturation is judged on the output before this step's
        # increment: integrating further into a clamped output only winds it up.
        unclamped = p_term + integral + d_term + feedforward
        own = 1 if unclamped > lim else (-1 if unclamped < -lim else 0)

        eps = g.epsilon
        separated = eps is not None and abs(error) > eps
        # ki >= 0, so a positive error pushes the output up: blocked when the output, or
        # the actuator downstream, is saturated upwards (and vice versa).
        blocked = (own * error > 0.0) or (saturation * error > 0.0)
        ki = g.ki
        s.integrating = integrating = ki > 0.0 and not separated and not blocked
        if integrating:
            ilim = g.integrator_limit
            s.integral = integral = min(max(integral + ki * error * dt, -ilim), ilim)

        u = p_term + integral + d_term + feedforward
        if u > lim:
            u, s.output_saturation = lim, 1
        elif u < -lim:
            u, s.output_saturation = -lim, -1
        else:
            s.output_saturation = 0
        s.output = u
        return u


class PIDAxes:
    """Independent PID elements, one per axis, updated together on arrays.

    Args:
        gains: one :class:`PIDGains` per axis (for example ``(xy, xy, z)``).
    """

    def __init__(self, gains: Sequence[PIDGains]) -> None:
        self.axes = tuple(PID(g) for g in gains)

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
        return np.array(self.update_list(setpoint, measurement, dt, measurement_rate, feedforward, saturation))

    def update_list(
        self,
        setpoint: ArrayLike,
        measurement: ArrayLike,
        dt: float,
        measurement_rate: ArrayLike | None = None,
        feedforward: ArrayLike | None = None,
        saturation: ArrayLike | None = None,
    ) -> list[float]:
        """:meth:`update` returning a list of floats: the cascade's hot path, which works on
        Python floats (numpy costs ~1 us per call on a 3-vector, the arithmetic of one
        PID element a fraction of that)."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"PID.update: dt must be positive and finite, got {dt}")
        n = len(self.axes)
        rate = (None,) * n if measurement_rate is None else _floats(measurement_rate)
        ff = (0.0,) * n if feedforward is None else _floats(feedforward)
        if saturation is None:
            sat = (0,) * n
        elif isinstance(saturation, (list, tuple)):
            sat = saturation
        else:
            sat = [int(x) for x in np.asarray(saturation).tolist()]
        return [
            pid._step(s, m, dt, r, f, u)
            for pid, s, m, r, f, u in zip(
                self.axes, _floats(setpoint), _floats(measurement), rate, ff, sat, strict=True
            )
        ]

    @property
    def integral(self) -> NDArray:
        """Integrator contributions, output units, (n,)."""
        return np.array([pid.state.integral for pid in self.axes])

    @property
    def output_saturation(self) -> NDArray:
        """Per-axis output clamp direction of the last update (+1, -1, 0), (n,)."""
        return np.array([pid.state.output_saturation for pid in self.axes], dtype=int)


def _floats(values: ArrayLike) -> list | tuple:
    """``values`` as a sequence of Python numbers (no copy for a list or tuple)."""
    if isinstance(values, (list, tuple)):
        return values
    return np.asarray(values, dtype=float).tolist()
