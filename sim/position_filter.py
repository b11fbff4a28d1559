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
predicting, its covariance growing. Pure numpy: no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

N_STATES = 8
_P, _V, _BA, _BB = slice(0, 3), slice(3, 6), 6, 7
_EYE = np.eye(N_STATES)
_EYE.flags.writeable = False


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
        self._fq_cache: dict[float, tuple[NDArray, NDArray]] = {}
        self._last_dt = math.nan  # the dt of the last transition built, and it
        self._last_fq: tuple[NDArray, NDArray] | None = None
        c = config
        self._H_gps = np.zeros((6, N_STATES))
        self._H_gps[0:6, 0:6] = np.eye(6)
        self._R_gps = np.diag(
            [c.gps_pos_std_h_m**2] * 2
            + [c.gps_pos_std_v_m**2]
            + [c.gps_vel_std_h_m_s**2] * 2
            + [c.gps_vel_std_v_m_s**2]
        )
        self._H_baro = np.zeros((1, N_STATES))
        self._H_baro[0, 2] = 1.0
        self._H_baro[0, _BB] = 1.0
        self._R_baro = np.array([[c.baro_std_m**2]])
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
            z = np.array([payload[0]])
            self._update(z, self._H_baro, self._R_baro)
        elif kind == "gps":
            self._update(payload[0], self._H_gps, self._R_gps)
        else:  # "init" is only ever a rewind point
            raise AssertionError(kind)

    def _transition(self, dt: float) -> tuple[NDArray, NDArray]:
        if dt == self._last_dt:
            # The IMU period, nearly always: skip the rounding and the dictionary.
            return self._last_fq
        key = round(dt, 9)
        cached = self._fq_cache.get(key)
        if cached is not None:
            self._last_dt, self._last_fq = dt, cached
            return cached
        c = self.config
        F = np.eye(N_STATES)
        F[0:3, 3:6] = dt * np.eye(3)
        F[2, _BA] = -0.5 * dt * dt
        F[5, _BA] = -dt
        q = c.accel_psd_m2_s3
        Q = np.zeros((N_STATES, N_STATES))
        for i in range(3):
            Q[i, i] = q * dt**3 / 3.0
            Q[i, 3 + i] = Q[3 + i, i] = q * dt**2 / 2.0
            Q[3 + i, 3 + i] = q * dt
        Q[_BA, _BA] = c.accel_bias_rw_m_s2_rts**2 * dt
        Q[_BB, _BB] = c.baro_bias_rw_m_rts**2 * dt
        if len(self._fq_cache) < 64:
            self._fq_cache[key] = (F, Q)
        self._last_dt, self._last_fq = dt, (F, Q)
        return F, Q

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
        F, Q = self._transition(dt)
        # np.dot rather than @: the same BLAS product, with less overhead per call.
        self.P = np.dot(np.dot(F, self.P), F.T) + Q

    def _update(self, z: NDArray, H: NDArray, R: NDArray) -> None:
        P = self.P
        PHt = P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T
        self.x = self.x + K @ (z - H @ self.x)
        # Joseph form: stays symmetric positive definite through thousands of updates.
        I_KH = _EYE - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T
