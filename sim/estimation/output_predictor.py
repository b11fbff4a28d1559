"""The output predictor: the position and velocity the controller is given, smooth.

The position filter (:mod:`sim.estimation.position_filter`) places each delayed GPS fix at
its time of validity and replays its history up to now: its state is the best estimate
at the current time, but it STEPS at every fix (by 0.1-0.3 m standing still, issue 16),
and the position cascade turns a step into a lurch (kp 1.5 x 5 1/s^2: 0.26 m is 11 deg
of tilt at the take-off). PX4's EKF2 does not give its controllers the filter's state
either: its output predictor propagates the IMU at the current time and pulls that
output towards the filter's state with a complementary filter, time constants
``EKF2_TAU_POS`` and ``EKF2_TAU_VEL`` (0.25 s each).

Here the filter's state is already at the current time (the replay brought it there), so
the output is compared with it directly, at each IMU sample, with no buffer of outputs
(EKF2 compares at its delayed fusion horizon and corrects its buffered outputs: the
same thing for a filter that lags). Per IMU sample, of ``dt``:

1. propagate with the acceleration the filter's prediction used (``R f + g_vec``, the
   vertical accelerometer bias removed), by the filter's own formulas:
   ``p += v dt + a dt^2/2``, ``v += a dt``;
2. pull towards the filter's state ``(p_f, v_f)``:
   ``p = p_f - exp(-dt/tau_pos) (p_f - p)``, ``v = v_f - exp(-dt/tau_vel) (v_f - v)``.

Between the filter's corrections both are propagated alike, so the difference
``e = (p_f - p, v_f - v)`` obeys, exactly at the samples: ``e_v(t) = e_v(0) exp(-t/tau_vel)``;
``e_p`` loses ``exp(-dt/tau_pos)`` per sample after gaining ``e_v dt``, so a position
step alone decays as ``exp(-t/tau_pos)``, and a velocity step with ``tau_pos = tau_vel =
tau`` leaves ``e_p(t) = e_v(0) t exp(-t/tau)`` (``t`` at the samples). The correction
factor is the exact discretisation ``exp(-dt/tau)``, where EKF2 takes the first-order
gain ``dt/tau``; and no integral term: EKF2's (``0.1 gain^2`` on the summed error) takes
out an offset its output's own IMU integration leaves, which here is the filter's own;
by the continuous equivalent of its gains (``1/tau``, ``0.1/tau^2``) it would add to each
correction an undershoot of 7 % of it, 1.3 s later, fading with a 2.2 s time constant
(tried: a 5 m step flown on the estimate with ideal sensors overshoots 3.66 % with it,
3.47 % without, 2.06 % given the filter's state).

Resets: a reset to GPS (:func:`sim.estimation.position_filter._reset_to_gps`) is a step on
purpose; the output takes it whole (:func:`op_take_reset`), as EKF2's output takes a
reset's delta (its tracking error, the last fixes' unsmoothed part, goes with it).

What the filter says about itself stays the filter's: ``eph`` (``sqrt(P_ee + P_nn)``),
the gates' test ratios, the coverage of its 3-sigma ellipse are of the filter's state
``kf.x``, not of this output, which lags it by up to the last corrections' 0.1-0.3 m.

State: one record of :data:`OUTPUT_PREDICTOR_DTYPE`; :class:`OutputPredictor` holds one
and calls the kernels (``op_*``); the estimator (:mod:`sim.estimation.estimator`) holds
one in its own record and calls the same kernels. Pure numpy and numba: no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from core.jit import njit_cached
from sim.estimation import RecordHolder, check_config, vec3

_kernel = njit_cached(error_model="numpy")


@dataclass(frozen=True)
class OutputPredictorConfig:
    """The output predictor's time constants.

    Attributes:
        tau_pos_s: the position's, s (PX4 ``EKF2_TAU_POS``, default 0.25 s).
        tau_vel_s: the velocity's, s (PX4 ``EKF2_TAU_VEL``, default 0.25 s).
    """

    tau_pos_s: float = 0.25
    tau_vel_s: float = 0.25

    def __post_init__(self) -> None:
        check_config(self)


OUTPUT_PREDICTOR_DTYPE = np.dtype([
    ("tau_pos_s", "f8"),  # OutputPredictorConfig.tau_pos_s, s
    ("tau_vel_s", "f8"),  # OutputPredictorConfig.tau_vel_s, s
    ("pos_enu_m", "f8", (3,)),  # the output: position, ENU, m
    ("vel_enu_m_s", "f8", (3,)),  # velocity, ENU, m/s
    # The correction factors exp(-dt/tau_pos), exp(-dt/tau_vel) of the last dt (s; NaN: none).
    ("last_dt_s", "f8"),
    ("keep_pos", "f8"),
    ("keep_vel", "f8"),
    ("resets_taken", "i8"),  # the position filter's resets to GPS the output has taken
], align=True)


@_kernel
def op_align(o, x):
    """Start the output at the filter's state ``x`` (its first six elements: position,
    m, and velocity, m/s, ENU)."""
    p, v = o.pos_enu_m, o.vel_enu_m_s
    for i in range(3):
        p[i] = x[i]
        v[i] = x[3 + i]


@_kernel
def op_step(o, dt, ax, ay, az, x):
    """One IMU sample of ``dt`` (s): propagate the output with the acceleration ``a``
    (ENU, m/s^2, the filter's prediction's), then pull it towards the filter's state
    ``x`` (position, velocity: its first six elements, at the same time) by
    ``exp(-dt/tau)`` of the difference."""
    if dt != o.last_dt_s:
        o.last_dt_s = dt
        o.keep_pos = math.exp(-dt / o.tau_pos_s)
        o.keep_vel = math.exp(-dt / o.tau_vel_s)
    p, v = o.pos_enu_m, o.vel_enu_m_s
    half = 0.5 * dt * dt
    p[0] = p[0] + (v[0] * dt + ax * half)
    p[1] = p[1] + (v[1] * dt + ay * half)
    p[2] = p[2] + (v[2] * dt + az * half)
    v[0] = v[0] + ax * dt
    v[1] = v[1] + ay * dt
    v[2] = v[2] + az * dt
    kp, kv = o.keep_pos, o.keep_vel
    for i in range(3):
        p[i] = x[i] - kp * (x[i] - p[i])
        v[i] = x[3 + i] - kv * (x[3 + i] - v[i])


@_kernel
def op_take_reset(o, resets, x):
    """Take a reset of the filter: when its count ``resets`` (the position filter's
    ``gps_resets``) has moved, the horizontal position and the velocity (what the reset
    to GPS sets) to the filter's state ``x``. Returns whether it did."""
    if resets == o.resets_taken:
        return False
    o.resets_taken = resets
    p, v = o.pos_enu_m, o.vel_enu_m_s
    p[0], p[1] = x[0], x[1]
    for i in range(3):
        v[i] = x[3 + i]
    return True


class OutputPredictor(RecordHolder):
    """The complementary filter between the position filter and the controller (PX4
    EKF2's output predictor): holds :attr:`record` (:data:`OUTPUT_PREDICTOR_DTYPE`; its
    fields read as attributes: ``pos_enu_m``, ``vel_enu_m_s``, ...) and steps it with the
    ``op_*`` kernels.

    Args:
        config: the time constants.
    """

    dtype = OUTPUT_PREDICTOR_DTYPE

    def __init__(self, config: OutputPredictorConfig) -> None:
        super().__init__()
        self.config = config
        r = self._r
        r.tau_pos_s, r.tau_vel_s = config.tau_pos_s, config.tau_vel_s
        r.last_dt_s = math.nan
        self._x = np.zeros(6)

    def _target(self, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike) -> np.ndarray:
        self._x[:3], self._x[3:] = vec3(pos_enu_m), vec3(vel_enu_m_s)
        return self._x

    def align(self, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike) -> None:
        """Start at the filter's position (m) and velocity (m/s), ENU (:func:`op_align`)."""
        op_align(self._r, self._target(pos_enu_m, vel_enu_m_s))

    def step(self, dt: float, accel_enu_m_s2: ArrayLike, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike) -> None:
        """One IMU sample of ``dt`` (s) with the acceleration (ENU, m/s^2), pulled towards
        the filter's position (m) and velocity (m/s) at its end (:func:`op_step`)."""
        op_step(self._r, float(dt), *vec3(accel_enu_m_s2), self._target(pos_enu_m, vel_enu_m_s))
