"""Position and velocity: a linear Kalman filter in ENU, with delayed GPS fixes replayed.

State ``x = [p_enu (3), v_enu (3), b_acc_up, b_baro]`` (m, m/s, m/s^2, m):

* prediction with the accelerometer as input, rotated into ENU by the attitude filter:
  ``a = R f + g_vec - e_z b_acc_up``; ``b_acc_up`` absorbs the accelerometer bias along
  the (nearly vertical) thrust axis. A horizontal accelerometer bias needs no state: the
  attitude filter levels the estimate on the biased specific force, so in steady flight
  the rotated specific force has no horizontal component left.
* barometer: ``z = p_up + b_baro`` (the barometer drifts; GPS height anchors it).
* GPS: ``z = [p, v]`` of the body origin (the antenna's lever arm removed by the caller).

GPS latency: every prediction and measurement update is kept for ``history_s`` with the
posterior it produced. A fix valid at ``t`` (delivered later) is inserted at ``t`` in that
history: the filter rewinds to the posterior just before ``t``, applies the fix and
replays the stored predictions and updates up to now. This is the exact Kalman solution
for a delayed measurement, to within one IMU period of timestamp resolution. A fix older
than the history is dropped (and counted). During a GPS outage the filter simply keeps
predicting, its covariance growing.

Arithmetic. Every step is elementwise float64 arithmetic, without BLAS or LAPACK, so
that the compiled twin (:mod:`sim.compiled.estimator`) can repeat it operation for
operation and get the same bits:

* prediction ``P <- F P F' + Q``: ``F`` is the identity plus ``dt`` from velocity to
  position, ``-dt^2/2`` and ``-dt`` from ``b_acc_up`` to the vertical position and
  velocity, so ``F P`` is a few row updates (``row_i += f row_j``) and ``(F P) F'`` the
  same on the columns; then ``+ Q``, and the upper triangle copied onto the lower one,
  which keeps ``P`` exactly symmetric;
* measurements (the GPS' six components, diagonal noise, and the barometer) are fused
  sequentially, one scalar at a time, as PX4's EKF2 does: for a row ``h`` and noise
  variance ``r``, ``c = P h``, ``s = h'c + r``, ``K = c / s``, ``x += K (z - h'x)`` and
  the Joseph form ``(I - K h') P (I - K h')' + r K K'``, which for a scalar is
  ``P - (K c' + c K') + s K K'`` (symmetric operand by operand). For a diagonal noise
  covariance this equals the batch update exactly in exact arithmetic, and needs no
  matrix inverse.

Pure numpy: no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

N_STATES = 8
_P, _V, _BA, _BB = slice(0, 3), slice(3, 6), 6, 7
N_GPS = 6  # the GPS measures position and velocity: the first six states
# Flat indices (row-major) of the covariance's strict lower triangle, and of the upper
# elements mirrored onto them: P.flat[_LOWER] = P.flat[_UPPER] makes P symmetric.
_LOWER = np.array([i * N_STATES + j for i in range(N_STATES) for j in range(i)])
_UPPER = np.array([j * N_STATES + i for i in range(N_STATES) for j in range(i)])


@dataclass(frozen=True)
class PositionFilterConfig:
    """Noise model and memory of the position filter (tuning, not sensor truth).

    Attributes:
        accel_psd_m2_s3: white acceleration noise spectral density, (m/s^2)^2/Hz; it
            stands mostly for the attitude error times g (0.5 deg of tilt is 0.09 m/s^2).
        accel_bias_rw_m_s2_rts: random walk of ``b_acc_up``, m/s^2/sqrt(s).
        baro_bias_rw_m_rts: random walk of the barometer drift, m/sqrt(s).
        gps_pos_std_h_m, gps_pos_std_v_m: GPS position noise, 1 sigma, m (the total error
            of the default :class:`sim.sensors.GpsConfig`, treated as white).
        gps_vel_std_h_m_s, gps_vel_std_v_m_s: GPS velocity noise, 1 sigma, m/s (likewise).
        baro_std_m: barometer noise, 1 sigma, m (the MS5611 figure of the default BaroConfig).
        init_pos_std_h_m, init_pos_std_v_m, init_vel_std_m_s, init_accel_bias_std_m_s2,
        init_baro_bias_std_m: initial 1-sigma uncertainties.
        history_s: how far back a delayed measurement can be placed, s (longer than the
            GPS latency).
    """

    accel_psd_m2_s3: float = 0.005
    accel_bias_rw_m_s2_rts: float = 2e-3
    baro_bias_rw_m_rts: float = 0.02
    gps_pos_std_h_m: float = 2.1
    gps_pos_std_v_m: float = 3.4
    gps_vel_std_h_m_s: float = 0.05
    gps_vel_std_v_m_s: float = 0.08
    baro_std_m: float = 0.1
    init_pos_std_h_m: float = 2.1
    init_pos_std_v_m: float = 0.2
    init_vel_std_m_s: float = 0.1
    init_accel_bias_std_m_s2: float = 0.05
    init_baro_bias_std_m: float = 0.05
    history_s: float = 0.5

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"PositionFilterConfig.{name} must be a finite number > 0, got {value!r}")


class Transition(NamedTuple):
    """The state transition of a prediction over ``dt``: ``F``'s non-zero off-diagonal
    elements (F is the identity otherwise) and the process noise ``Q``.

    Attributes:
        pos_vel: ``F[i, 3 + i]`` for i < 3 (position from velocity): ``dt``, s.
        pos_acc: ``F[2, 6]`` (vertical position from ``b_acc_up``): ``-dt^2 / 2``, s^2.
        vel_acc: ``F[5, 6]`` (vertical velocity from ``b_acc_up``): ``-dt``, s.
        Q: process noise covariance, (8, 8), read-only.
    """

    pos_vel: float
    pos_acc: float
    vel_acc: float
    Q: NDArray


def predict_covariance(P: NDArray, tr: Transition) -> NDArray:
    """``F P F' + Q`` for the transition ``tr``, as a new array; exactly symmetric.

    ``F P`` adds ``dt`` times the velocity rows 3, 4, 5 to the position rows 0, 1, 2, then
    ``-dt^2/2`` and ``-dt`` times the ``b_acc_up`` row 6 to rows 2 and 5; ``(F P) F'``
    does the same to the columns. Each update is one multiply and one add per element,
    in this order (which the compiled twin's loops follow). Then ``Q`` is added and the
    upper triangle copied onto the lower one: the two halves would otherwise differ by
    rounding, and an exactly symmetric ``P`` stays so through the updates
    (:func:`fuse_scalar`).
    """
    f_pv, f_pa, f_va, Q = tr
    P = P.copy()
    # F P: rows (row 5 is read by the first update before its own).
    P[0:3] += f_pv * P[3:6]
    P[2] += f_pa * P[6]
    P[5] += f_va * P[6]
    # (F P) F': the same on the columns.
    P[:, 0:3] += f_pv * P[:, 3:6]
    P[:, 2] += f_pa * P[:, 6]
    P[:, 5] += f_va * P[:, 6]
    P += Q
    flat = P.reshape(-1)  # a view
    flat[_LOWER] = flat[_UPPER]
    return P


def fuse_scalar(x: NDArray, P: NDArray, c: NDArray, s: float, innovation: float) -> tuple[NDArray, NDArray]:
    """One scalar measurement update, as new arrays: state and covariance.

    Args:
        x: prior state, (8,).
        P: prior covariance, (8, 8), symmetric.
        c: ``P h`` for the measurement's row ``h``, (8,).
        s: the innovation variance ``h'P h + r`` (``r``: the measurement's noise variance).
        innovation: ``z - h'x``.

    Returns:
        ``x + K innovation`` with the gain ``K = c / s``, and the Joseph form
        ``(I - K h') P (I - K h')' + r K K'``. With ``h'P = c'`` and ``h'c + r = s`` it
        expands to ``P - K c' - c K' + s K K'``, computed elementwise as
        ``(P[a, b] - (K[a] c[b] + K[b] c[a])) + (K[a] K[b]) s``: symmetric in ``a, b``
        operand by operand, so a symmetric ``P`` stays exactly symmetric. (The Joseph
        form rather than the shorter ``P - K c'``: for any gain it is a congruence of
        ``P`` plus a positive term, so the rounding error of ``K`` enters only at second
        order, and ``P`` stays positive definite over long runs.)
    """
    K = c / s
    Kc = np.multiply.outer(K, c)
    return x + K * innovation, (P - (Kc + Kc.T)) + np.multiply.outer(K, K) * s


@dataclass(slots=True)
class _Entry:
    """One step of the filter's history: what was done at ``time_s`` and its posterior."""

    time_s: float
    kind: str  # "predict" | "baro" | "gps"
    payload: tuple
    x: NDArray
    P: NDArray


class PositionFilter:
    """Kalman filter for position, velocity, vertical accelerometer bias and baro drift.

    Args:
        config: noise model.
        gravity_m_s2: magnitude of gravity, m/s^2.
    """

    def __init__(self, config: PositionFilterConfig, gravity_m_s2: float) -> None:
        self.config = config
        self._g_vec = np.array([0.0, 0.0, -float(gravity_m_s2)])
        self.x = np.zeros(N_STATES)
        self.P = np.eye(N_STATES)
        self.time_s = 0.0
        self._history: list[_Entry] = []
        self._fq_cache: dict[float, Transition] = {}
        self._last_dt = math.nan  # the dt of the last transition looked up, and it
        self._last_fq: Transition | None = None
        c = config
        # Noise variances of the GPS' components (position E, N, U, velocity E, N, U),
        # m^2 and (m/s)^2, and of the barometer, m^2: the measurement noise covariances
        # are diagonal, which is what lets the components be fused one at a time.
        self._r_gps = (
            [c.gps_pos_std_h_m**2] * 2
            + [c.gps_pos_std_v_m**2]
            + [c.gps_vel_std_h_m_s**2] * 2
            + [c.gps_vel_std_v_m_s**2]
        )
        self._r_baro = c.baro_std_m**2
        self.dropped_fixes = 0

    # -- state -----------------------------------------------------------------------

    def initialise(self, time_s: float, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Start from a position and velocity with the configured initial uncertainty."""
        c = self.config
        self.time_s = float(time_s)
        self.x = np.zeros(N_STATES)
        self.x[_P] = pos_enu_m
        self.x[_V] = vel_enu_m_s
        self.P = np.diag(
            [c.init_pos_std_h_m**2] * 2
            + [c.init_pos_std_v_m**2]
            + [c.init_vel_std_m_s**2] * 3
            + [c.init_accel_bias_std_m_s2**2, c.init_baro_bias_std_m**2]
        )
        self._history = [_Entry(self.time_s, "init", (), self.x.copy(), self.P.copy())]

    @property
    def pos_enu_m(self) -> NDArray:
        """Estimated position, ENU, m, (3,)."""
        return self.x[_P].copy()

    @property
    def vel_enu_m_s(self) -> NDArray:
        """Estimated velocity, ENU, m/s, (3,)."""
        return self.x[_V].copy()

    @property
    def pos_std_m(self) -> NDArray:
        """1-sigma position uncertainty per ENU axis, m, (3,)."""
        return np.sqrt(np.diag(self.P)[_P])

    # -- public steps (recorded in the history) ---------------------------------------

    def predict(self, time_s: float, accel_world_m_s2: NDArray) -> None:
        """Propagate to ``time_s`` with the rotated specific force plus gravity.

        Args:
            time_s: new time, s (at or after the filter's).
            accel_world_m_s2: ``R f + g_vec``: the measured acceleration in ENU, m/s^2, (3,).
        """
        dt = time_s - self.time_s
        if dt < 0.0:
            raise ValueError(f"PositionFilter.predict: time goes back from {self.time_s} to {time_s}")
        payload = (dt, np.array(accel_world_m_s2, dtype=float))
        self._predict(*payload)  # what _do("predict", payload) dispatches to
        self.time_s = float(time_s)
        self._record(time_s, "predict", payload)

    def update_baro(self, time_s: float, alt_m: float) -> None:
        """Fuse a barometric altitude (taken now)."""
        payload = (float(alt_m),)
        self._do("baro", payload)
        self._record(time_s, "baro", payload)

    def update_gps(self, time_s: float, pos_enu_m: NDArray, vel_enu_m_s: NDArray) -> None:
        """Fuse a GPS position and velocity of the body origin valid at ``time_s`` (maybe past).

        Returns nothing; a fix older than the history is dropped (``dropped_fixes``).
        """
        payload = (np.concatenate([pos_enu_m, vel_enu_m_s]),)
        h = self._history
        if time_s >= h[-1].time_s:
            self._do("gps", payload)
            self._record(time_s, "gps", payload)
            return
        k = len(h) - 1
        while k >= 0 and h[k].time_s > time_s:
            k -= 1
        if k < 0:
            self.dropped_fixes += 1
            return
        # Rewind to the posterior at the fix's time, insert the fix, replay to now.
        self.x, self.P = h[k].x.copy(), h[k].P.copy()
        self._do("gps", payload)
        h.insert(k + 1, _Entry(time_s, "gps", payload, self.x, self.P))
        for e in h[k + 2 :]:
            self._do(e.kind, e.payload)
            e.x, e.P = self.x, self.P

    # -- internals -------------------------------------------------------------------

    def _record(self, time_s: float, kind: str, payload: tuple) -> None:
        h = self._history
        # No copies: x and P are never written in place after a step (every step assigns
        # new arrays), so the history can share them.
        h.append(_Entry(float(time_s), kind, payload, self.x, self.P))
        horizon = time_s - self.config.history_s
        # Keep one entry at or before the horizon as the rewind point.
        drop = 0
        while drop + 1 < len(h) and h[drop + 1].time_s <= horizon:
            drop += 1
        if drop:
            del h[:drop]

    def _do(self, kind: str, payload: tuple) -> None:
        if kind == "predict":
            self._predict(*payload)
        elif kind == "baro":
            self._update_baro(payload[0])
        elif kind == "gps":
            self._update_gps(payload[0])
        else:  # "init" is only ever a rewind point
            raise AssertionError(kind)

    def _transition(self, dt: float) -> Transition:
        if dt == self._last_dt:
            # The IMU period, nearly always: skip the rounding and the dictionary.
            return self._last_fq
        key = round(dt, 9)
        cached = self._fq_cache.get(key)
        if cached is not None:
            self._last_dt, self._last_fq = dt, cached
            return cached
        c = self.config
        q = c.accel_psd_m2_s3
        Q = np.zeros((N_STATES, N_STATES))
        for i in range(3):
            Q[i, i] = q * dt**3 / 3.0
            Q[i, 3 + i] = Q[3 + i, i] = q * dt**2 / 2.0
            Q[3 + i, 3 + i] = q * dt
        Q[_BA, _BA] = c.accel_bias_rw_m_s2_rts**2 * dt
        Q[_BB, _BB] = c.baro_bias_rw_m_rts**2 * dt
        Q.flags.writeable = False
        tr = Transition(dt, -0.5 * dt * dt, -dt, Q)
        if len(self._fq_cache) < 64:
            self._fq_cache[key] = tr
        self._last_dt, self._last_fq = dt, tr
        return tr

    def _predict(self, dt: float, accel_world_m_s2: NDArray) -> None:
        if dt == 0.0:
            return
        # x[_P] += x[_V] dt + a dt^2 / 2; x[_V] += a dt, on Python floats (numpy costs
        # ~1 us per call on these 3-vectors; the operations, and so the bits, are the same).
        px, py, pz, vx, vy, vz, ba, bb = self.x.tolist()
        ax, ay, az = accel_world_m_s2.tolist()
        az -= ba
        self.x = np.array([
            px + (vx * dt + 0.5 * ax * dt * dt), py + (vy * dt + 0.5 * ay * dt * dt),
            pz + (vz * dt + 0.5 * az * dt * dt), vx + ax * dt, vy + ay * dt, vz + az * dt, ba, bb,
        ])
        self.P = predict_covariance(self.P, self._transition(dt))

    def _update_baro(self, alt_m: float) -> None:
        """Fuse ``z = p_up + b_baro``: the row ``h = e_2 + e_7``."""
        P, x = self.P, self.x
        c = P[:, 2] + P[:, _BB]  # P h
        s = float(c[2] + c[_BB]) + self._r_baro  # h'P h + r
        self.x, self.P = fuse_scalar(x, P, c, s, alt_m - float(x[2] + x[_BB]))

    def _update_gps(self, z: NDArray) -> None:
        """Fuse a fix ``z = [p, v]`` component by component: the rows ``h = e_i``, i < 6."""
        x, P = self.x, self.P
        for i in range(N_GPS):
            # P e_i is the column i; e_i'P e_i + r its diagonal element plus the noise.
            x, P = fuse_scalar(x, P, P[:, i], float(P[i, i]) + self._r_gps[i], float(z[i] - x[i]))
        self.x, self.P = x, P

