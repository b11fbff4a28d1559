"""Straight-leg setpoints with a trapezoidal speed profile.

A leg from ``a`` to ``b`` accelerates at ``accel_max`` to ``speed_max``, cruises, and
decelerates to rest at ``b``; a short leg never reaches ``speed_max`` (a triangular
profile). Position, velocity and acceleration are continuous in position and velocity,
piecewise constant in acceleration: what a cascaded position controller can follow with
velocity and acceleration feed-forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Reference:
    """A position setpoint with its feed-forward terms, ENU world frame.

    Attributes:
        pos_enu_m: ``(3,)`` position, m.
        vel_enu_m_s: ``(3,)`` velocity feed-forward, m/s.
        acc_enu_m_s2: ``(3,)`` acceleration feed-forward, m/s^2.
    """

    pos_enu_m: NDArray
    vel_enu_m_s: NDArray
    acc_enu_m_s2: NDArray

    @classmethod
    def hold(cls, pos_enu_m: ArrayLike) -> Reference:
        """Hover at a point: zero velocity and acceleration."""
        return cls(np.array(pos_enu_m, dtype=float), np.zeros(3), np.zeros(3))


@dataclass(frozen=True)
class TrapezoidalLeg:
    """A straight leg from ``start`` to ``end`` with speed and acceleration limits.

    Attributes:
        start_enu_m, end_enu_m: ``(3,)`` end points, m.
        speed_max_m_s: cruise speed limit, m/s (> 0).
        accel_max_m_s2: acceleration limit, m/s^2 (> 0).
    """

    start_enu_m: NDArray
    end_enu_m: NDArray
    speed_max_m_s: float
    accel_max_m_s2: float

    def __post_init__(self) -> None:
        if not (self.speed_max_m_s > 0 and self.accel_max_m_s2 > 0):
            raise ValueError("speed and acceleration limits must be positive")
        object.__setattr__(self, "start_enu_m", np.array(self.start_enu_m, dtype=float))
        object.__setattr__(self, "end_enu_m", np.array(self.end_enu_m, dtype=float))

    # The leg is immutable: its length, profile and direction are computed once (the
    # navigator samples the leg 50 times a second).
    @cached_property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_enu_m - self.start_enu_m))

    @cached_property
    def _profile(self) -> tuple[float, float, float]:
        """``(t_accel_s, t_cruise_s, v_peak_m_s)`` of the speed profile."""
        length, v, a = self.length_m, self.speed_max_m_s, self.accel_max_m_s2
        if length * a < v * v:  # triangular: never reaches the speed limit
            t_acc = math.sqrt(length / a)
            return t_acc, 0.0, a * t_acc
        return v / a, (length - v * v / a) / v, v

    @property
    def duration_s(self) -> float:
        t_acc, t_cruise, _ = self._profile
        return 2.0 * t_acc + t_cruise

    def sample(self, t_s: float) -> Reference:
        """The reference ``t_s`` seconds after the leg began (held at the ends outside)."""
        length = self.length_m
        if length == 0.0:
            return Reference.hold(self.end_enu_m)
        t_acc, t_cruise, v_peak = self._profile
        a = self.accel_max_m_s2
        t = min(max(t_s, 0.0), 2.0 * t_acc + t_cruise)
        if t < t_acc:
            s, ds, dds = 0.5 * a * t * t, a * t, a
        elif t < t_acc + t_cruise:
            s, ds, dds = 0.5 * a * (t_acc * t_acc) + v_peak * (t - t_acc), v_peak, 0.0
        else:
            r = 2.0 * t_acc + t_cruise - t  # time left
            s, ds, dds = length - 0.5 * a * r * r, a * r, -a
            if r == 0.0:
                dds = 0.0
        u = self._direction
        return Reference(self.start_enu_m + s * u, ds * u, dds * u)

    @cached_property
    def _direction(self) -> NDArray:
        """Unit vector from start to end (the leg has a length)."""
        return (self.end_enu_m - self.start_enu_m) / self.length_m
