"""Position and velocity: a linear Kalman filter in ENU, with delayed GPS fixes replayed,
innovation gates and a reset to GPS.

State ``x = [p_enu (3), v_enu (3), b_acc_up, b_baro, b_gps_enu (3)]`` (m, m/s, m/s^2, m, m):

* prediction with the accelerometer as input, rotated into ENU by the attitude filter:
  ``a = R f + g_vec - e_z b_acc_up``; ``b_acc_up`` absorbs the accelerometer bias along
  the (nearly vertical) thrust axis. A horizontal accelerometer bias needs no state: the
  attitude filter levels the estimate on the biased specific force, so in steady flight
  the rotated specific force has no horizontal component left.
* barometer: ``z = p_up + b_baro`` (the barometer drifts; GPS height anchors it).
* GPS: ``z = [p + b_gps, v]`` of the body origin (the antenna's lever arm removed by the
  caller). ``b_gps`` is the receiver's slowly varying position error (atmosphere,
  multipath): a first-order Gauss-Markov process per axis, ``db = -b / tau dt + dw``,
  with the stationary standard deviation and correlation time of the receiver
  (:class:`sim.plant.sensors.GpsConfig`, through ``sim.flight.estimator_config``); only
  the rest, the fix-to-fix jitter, is white measurement noise. Fused as white noise at
  5 Hz, the correlated error would be averaged away as if it were independent, and the
  filter would claim a fraction of the true error (issue 16: 0.24 m against 2-3 m).
  With the error a state, ``p`` and ``b_gps`` are told apart only by the inertial
  prediction, so the position's variance stays near the receiver's error, as it should.

Gates (PX4 EKF2's innovation consistency checks). Before a fix is fused, each component's
test ratio ``nu^2 / (gate^2 S)`` is taken from the prior (``nu`` the innovation, ``S`` its
variance, ``gate`` in standard deviations): the horizontal position (E and N together,
rejected if either fails), the vertical position and the velocity (its three components
together) are fused or rejected as groups (``EKF2_GPS_P_GATE``, ``EKF2_GPS_V_GATE``), the
barometer alone (``EKF2_BARO_GATE``). Rejections are counted in the record, per sensor.

Reset (EKF2's ``shouldResetGpsFusion``): when neither the horizontal position nor the
velocity has passed its gate for ``reset_timeout_s``, or the horizontal position alone for
twice that, the next fix resets the horizontal position and the velocity to the fix, with
its variance (the horizontal GPS error state to zero, as at the initialisation), and the
reset is counted (``gps_resets``, ``last_reset_s``). So does the first fix after no fix
at all for longer than ``reset_timeout_s`` (an outage), as EKF2 restarts GPS fusion
after a loss of the data: dead-reckoned through the outage, the velocity may be off by
more than its grown variance admits, and gating it would lose the GPS for good.

GPS latency: every prediction and measurement update is kept for ``history_s`` with the
posterior it produced. A fix valid at ``t`` (delivered later) is inserted at ``t`` in that
history: the filter rewinds to the posterior just before ``t``, applies the fix and
replays the stored predictions and updates up to now. This is the exact Kalman solution
for a delayed measurement, to within one IMU period of timestamp resolution. A fix older
than the history is dropped (and counted). During a GPS outage the filter simply keeps
predicting, its covariance growing. The gates are applied again in a replay (the replayed
measurement meets a new prior), but only the measurement's first fusion counts its
rejections, moves the reset timers and may reset.

Arithmetic. Every step is elementwise float64 arithmetic, without BLAS or LAPACK, in
functions that numba compiles (``kf_*``) and that run unchanged, and to the same bits,
uncompiled (``NUMBA_DISABLE_JIT=1`` or ``.py_func``):

* prediction ``P <- F P F' + Q``: ``F`` is sparse, so ``F P F'`` is a few row and column
  updates (:func:`_predict`), and the upper triangle copied onto the lower one keeps
  ``P`` exactly symmetric;
* measurements (the GPS' six components, diagonal noise, and the barometer) are fused
  sequentially, one scalar at a time, as PX4's EKF2 does, in the Joseph form
  (:func:`_fuse_scalar`). For a diagonal noise covariance this equals the batch update
  exactly in exact arithmetic, and needs no matrix inverse.

State. :data:`POSITION_FILTER_DTYPE` (constants in ``config``, then the state, the
transition cache and the history ring's head and count) and the history, a ring of
:data:`ENTRY_DTYPE` (see :mod:`sim.estimation`) sized at construction.
:class:`PositionFilter` builds both. :func:`kf_pos_std_h_m` is the horizontal position's
standard deviation (PX4's ``eph``). Pure numpy and numba: no MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

import sim.estimation as estimation
from core.jit import njit_cached
from sim.estimation import (BufferOverflowError, RecordHolder, check_config, ring_append, ring_capacity, ring_pop,
                            ring_slot, vec3)

# The kernels call the rings' functions: their disk cache depends on sim/estimation/__init__.py.
_kernel = njit_cached(estimation, error_model="numpy")

N_STATES = 11
N_GPS = 6  # the GPS measures position (plus its error state) and velocity
GPS_BIAS = 8  # index of the first GPS error state (east, north, up)

# History entry kinds.
KIND_INIT = 0  # only ever a rewind point
KIND_PREDICT = 1  # payload: dt (s), accel_world (m/s^2, 3)
KIND_BARO = 2  # payload: altitude (m)
KIND_GPS = 3  # payload: z = position (m, 3), velocity (m/s, 3)
PAYLOAD_SIZE = 6

# The transition cache holds at most this many transitions, keyed on round(dt, 9); the
# record has one slot more, for a transition built once the cache is full.
TRANSITION_CACHE_SIZE = 64
UNCACHED = TRANSITION_CACHE_SIZE

# History entries per physics step at most: a prediction, a barometer update, a fix.
ENTRIES_PER_STEP = 3


@dataclass(frozen=True)
class PositionFilterConfig:
    """Noise model, gates and memory of the position filter (tuning, not sensor truth).

    The defaults are those of the default receiver and barometer; a flight derives the
    GPS and barometer figures from the sensors it flies (``sim.flight.estimator_config``).

    Attributes:
        accel_psd_m2_s3: white acceleration noise spectral density, (m/s^2)^2/Hz; it
            stands mostly for the attitude error times g (0.5 deg of tilt is 0.09 m/s^2).
        accel_bias_rw_m_s2_rts: random walk of ``b_acc_up``, m/s^2/sqrt(s).
        baro_bias_rw_m_rts: random walk of the barometer drift, m/sqrt(s).
        gps_white_std_h_m, gps_white_std_v_m: the GPS position's white (fix-to-fix) noise,
            1 sigma, m (:class:`sim.plant.sensors.GpsConfig` ``pos_white_std_*``).
        gps_bias_std_h_m, gps_bias_std_v_m: stationary 1 sigma of the GPS position's
            Gauss-Markov error, per horizontal axis and vertically, m (``pos_gm_std_*``).
        gps_bias_tau_s: its correlation time, s (``pos_gm_tau_s``).
        gps_vel_std_h_m_s, gps_vel_std_v_m_s: GPS velocity noise, 1 sigma, m/s.
        baro_std_m: barometer noise, 1 sigma, m (the MS5611 figure of the default BaroConfig).
        gps_pos_gate_sd, gps_vel_gate_sd, baro_gate_sd: innovation gates, in standard
            deviations of the innovation (PX4 ``EKF2_GPS_P_GATE``, ``EKF2_GPS_V_GATE``,
            ``EKF2_BARO_GATE``: 5 each; the velocity's 10 here, see
            :class:`sim.scenario.EstimatorKeys`).
        reset_timeout_s: the reset to GPS after rejected fixes, s: with neither horizontal
            position nor velocity accepted for this long, or the horizontal position alone
            for twice this long (PX4's EKF2 hard-codes 7 s, ``reset_timeout_max``; 10 s
            here, so that the horizontal position alone must fail for 20 s: a multipath
            jump of 15 s, the case of issue 16, is ridden out on the velocity).
        init_pos_std_v_m, init_vel_std_m_s, init_accel_bias_std_m_s2,
        init_baro_bias_std_m: initial 1-sigma uncertainties (the horizontal position's is
            the GPS error's: the filter starts at a fix).
        history_s: how far back a delayed measurement can be placed, s (longer than the
            GPS latency).
    """

    accel_psd_m2_s3: float = 0.005
    accel_bias_rw_m_s2_rts: float = 2e-3
    baro_bias_rw_m_rts: float = 0.02
    gps_white_std_h_m: float = 0.71
    gps_white_std_v_m: float = 1.13
    gps_bias_std_h_m: float = 2.0
    gps_bias_std_v_m: float = 3.2
    gps_bias_tau_s: float = 60.0
    gps_vel_std_h_m_s: float = 0.05
    gps_vel_std_v_m_s: float = 0.08
    baro_std_m: float = 0.1
    gps_pos_gate_sd: float = 5.0
    gps_vel_gate_sd: float = 10.0  # PX4: 5 (see sim.scenario.EstimatorKeys)
    baro_gate_sd: float = 5.0
    reset_timeout_s: float = 10.0
    init_pos_std_v_m: float = 0.2
    init_vel_std_m_s: float = 0.1
    init_accel_bias_std_m_s2: float = 0.05
    init_baro_bias_std_m: float = 0.05
    history_s: float = 0.5

    def __post_init__(self) -> None:
        check_config(self)


# -- the records -------------------------------------------------------------------------

POSITION_FILTER_CONFIG_DTYPE = np.dtype([
    ("history_s", "f8"),  # PositionFilterConfig.history_s, s
    ("accel_psd_m2_s3", "f8"),
    # The random walks' variances per second: accel_bias_rw_m_s2_rts^2, (m/s^2)^2/s, and
    # baro_bias_rw_m_rts^2, m^2/s (squared in Python, as the process noise always was).
    ("accel_bias_var_rate", "f8"),
    ("baro_bias_var_rate", "f8"),
    # White noise variances of the GPS' components (position E, N, U, m^2; velocity E, N,
    # U, (m/s)^2) and of the barometer (m^2): the measurement noise covariances are
    # diagonal, which is what lets the components be fused one at a time.
    ("gps_var", "f8", (N_GPS,)),
    ("baro_var_m2", "f8"),
    # The GPS position error states: stationary variances E, N, U (m^2), correlation time (s).
    ("gps_bias_var", "f8", (3,)),
    ("gps_bias_tau_s", "f8"),
    # Gates, standard deviations of the innovation: GPS position, GPS velocity, barometer.
    ("gps_pos_gate_sd", "f8"),
    ("gps_vel_gate_sd", "f8"),
    ("baro_gate_sd", "f8"),
    ("reset_timeout_s", "f8"),
    ("init_var", "f8", (N_STATES,)),  # the initial covariance's diagonal (see kf_initialise)
], align=True)

# A prediction's transition over dt: F's non-zero off-diagonal elements (F is the
# identity otherwise), the GPS error states' decay and the process noise Q.
TRANSITION_DTYPE = np.dtype([
    ("key_s", "f8"),  # round(dt, 9), s
    ("pos_vel_s", "f8"),  # F[i, 3 + i], i < 3 (position from velocity): dt
    ("pos_acc_s2", "f8"),  # F[2, 6] (vertical position from b_acc_up): -dt^2 / 2
    ("vel_acc_s", "f8"),  # F[5, 6] (vertical velocity from b_acc_up): -dt
    ("bias_decay", "f8"),  # F[b, b], b >= GPS_BIAS: exp(-dt / tau)
    ("Q", "f8", (N_STATES, N_STATES)),
], align=True)

# One step of the history: what was done at time_s, and the posterior it produced.
ENTRY_DTYPE = np.dtype([
    ("time_s", "f8"),
    ("kind", "i8"),  # KIND_*
    ("payload", "f8", (PAYLOAD_SIZE,)),
    ("x", "f8", (N_STATES,)),
    ("P", "f8", (N_STATES, N_STATES)),
], align=True)

POSITION_FILTER_DTYPE = np.dtype([
    ("config", POSITION_FILTER_CONFIG_DTYPE),
    ("time_s", "f8"),  # time of the last prediction (or initialisation), s
    ("x", "f8", (N_STATES,)),
    ("P", "f8", (N_STATES, N_STATES)),
    ("dropped_fixes", "i8"),  # fixes older than the history
    ("replayed_fixes", "i8"),  # delayed fixes inserted into the history and replayed (diagnostic)
    # The gates: measurements rejected (GPS fixes whose horizontal position, vertical
    # position, velocity was rejected; barometer samples), and the test ratios of the
    # last ones (innovation^2 / (gate^2 S), the largest of a group's: > 1 rejects).
    ("rejected_gps_pos_h", "i8"),
    ("rejected_gps_pos_v", "i8"),
    ("rejected_gps_vel", "i8"),
    ("rejected_baro", "i8"),
    ("gps_pos_h_test_ratio", "f8"),
    ("gps_vel_test_ratio", "f8"),
    ("baro_test_ratio", "f8"),
    # The reset to GPS: validity times of the last fix whose horizontal position, velocity
    # passed the gate (or of the initialisation, or the last reset), s; resets done.
    ("last_pos_h_fused_s", "f8"),
    ("last_vel_fused_s", "f8"),
    ("last_fix_s", "f8"),  # validity time of the last fix received (fused or not), s
    ("gps_resets", "i8"),
    ("last_reset_s", "f8"),  # NaN: none
    # The transition cache: slots [0, n_cached) by key, slot UNCACHED for one built past it.
    ("n_cached", "i8"),
    ("current", "i8"),  # slot of the last transition used (-1: none yet)
    ("last_dt_s", "f8"),  # its dt (NaN: none)
    ("transitions", TRANSITION_DTYPE, (TRANSITION_CACHE_SIZE + 1,)),
    # The history ring (its entries in their own array): oldest at head, count entries.
    ("capacity", "i8"),
    ("head", "i8"),
    ("count", "i8"),
    # Scratch of the scalar updates: P h and the gain.
    ("ph", "f8", (N_STATES,)),
    ("gain", "f8", (N_STATES,)),
], align=True)


# -- the steps ---------------------------------------------------------------------------


@_kernel
def _transition(kf, dt):
    """Select the transition for ``dt`` (a ``dt`` other than the last one: the callers test
    ``dt != kf.last_dt_s`` first, the IMU period's shortcut) in ``kf.current``: found in
    the cache by ``round(dt, 9)`` or built there (in slot UNCACHED once the cache is full).

    ``Q``: ``q dt^3/3`` on the positions, ``q dt^2/2`` between position and velocity,
    ``q dt`` on the velocities (white acceleration noise ``q``), the bias random walks, and
    the Gauss-Markov GPS errors' ``sigma^2 (1 - exp(-2 dt / tau))`` (the exact
    discretisation: their variance stays ``sigma^2`` in the stationary state).
    """
    kf.last_dt_s = dt
    key = round(dt, 9)
    n = kf.n_cached
    for i in range(n):
        if kf.transitions[i].key_s == key:
            kf.current = i
            return
    slot = n if n < TRANSITION_CACHE_SIZE else UNCACHED
    tr = kf.transitions[slot]
    tr.key_s = key
    tr.pos_vel_s = dt
    tr.pos_acc_s2 = -0.5 * dt * dt
    tr.vel_acc_s = -dt
    c = kf.config
    tau = c.gps_bias_tau_s
    tr.bias_decay = math.exp(-dt / tau)
    q = c.accel_psd_m2_s3
    Q = tr.Q
    Q[:, :] = 0.0  # its non-zero entries are those _predict adds
    for i in range(3):
        Q[i, i] = q * dt ** 3.0 / 3.0  # dt**3: C pow, as CPython's float power
        Q[i, 3 + i] = Q[3 + i, i] = q * (dt * dt) / 2.0  # (numba makes dt**2 a product: the same)
        Q[3 + i, 3 + i] = q * dt
        Q[GPS_BIAS + i, GPS_BIAS + i] = c.gps_bias_var[i] * -math.expm1(-2.0 * dt / tau)
    Q[6, 6] = c.accel_bias_var_rate * dt
    Q[7, 7] = c.baro_bias_var_rate * dt
    if n < TRANSITION_CACHE_SIZE:
        kf.n_cached = n + 1
    kf.current = slot


@_kernel
def _predict(kf, dt, ax, ay, az):
    """Propagate by ``dt`` (s) with the acceleration ``R f + g_vec`` (ENU, m/s^2).

    The state: ``p += v dt + (a - e_z b_acc_up) dt^2/2``, ``v += (a - e_z b_acc_up) dt``,
    ``b_gps *= exp(-dt / tau)``. Then ``P <- F P F' + Q``: ``F P`` adds ``dt`` times the
    velocity rows 3, 4, 5 to the position rows 0, 1, 2, then ``-dt^2/2`` and ``-dt`` times
    the ``b_acc_up`` row 6 to rows 2 and 5, and scales the GPS error rows by the decay;
    ``(F P) F'`` does the same to the columns, each update one multiply (and one add) per
    element. Then ``Q`` is added and the upper triangle copied onto the lower one: the
    two halves would otherwise differ by rounding, and an exactly symmetric ``P`` stays so
    through the updates (:func:`_fuse_scalar`).
    """
    if dt == 0.0:
        return
    if dt != kf.last_dt_s:
        _transition(kf, dt)
    x, P = kf.x, kf.P
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    tr = kf.transitions[kf.current]
    f_pv, f_pa, f_va, f_bb, Q = tr.pos_vel_s, tr.pos_acc_s2, tr.vel_acc_s, tr.bias_decay, tr.Q
    az -= x[6]
    x[0] = px + (vx * dt + 0.5 * ax * dt * dt)
    x[1] = py + (vy * dt + 0.5 * ay * dt * dt)
    x[2] = pz + (vz * dt + 0.5 * az * dt * dt)
    x[3] = vx + ax * dt
    x[4] = vy + ay * dt
    x[5] = vz + az * dt
    for b in range(GPS_BIAS, N_STATES):
        x[b] = f_bb * x[b]
    # F P then (F P) F', on the upper triangle only (j >= i), in place. F P: P[0:3] +=
    # f_pv P[3:6]; P[2] += f_pa P[6]; P[5] += f_va P[6]; P[8:11] *= f_bb. Element (i, j)
    # of a row update reads rows 3-6 at column j: rows 3, 4 and 6 are never written, row 5
    # is read (by row 2) before it is written, and below the diagonal nothing is written,
    # so every read finds P's old value (P is symmetric: its lower triangle is the upper's).
    for i in range(3):
        for j in range(i, N_STATES):
            P[i, j] = P[i, j] + f_pv * P[3 + i, j]
    for j in range(2, N_STATES):
        P[2, j] = P[2, j] + f_pa * P[6, j]
    for j in range(5, N_STATES):
        P[5, j] = P[5, j] + f_va * P[6, j]
    for b in range(GPS_BIAS, N_STATES):
        for j in range(b, N_STATES):
            P[b, j] = f_bb * P[b, j]
    # (F P) F': the same on the columns. Row i of the result reads only row i of F P, at
    # columns at or right of j (3 + j, 5, 6): upper triangle, and column 5 is read (by
    # column 2) before it is written.
    for i in range(N_STATES):
        for j in range(i, 3):
            P[i, j] = P[i, j] + f_pv * P[i, 3 + j]
        if i <= 2:
            P[i, 2] = P[i, 2] + f_pa * P[i, 6]
        if i <= 5:
            P[i, 5] = P[i, 5] + f_va * P[i, 6]
        for b in range(max(i, GPS_BIAS), N_STATES):
            P[i, b] = f_bb * P[i, b]
    # + Q on the upper triangle (Q's non-zero entries: see _transition), then the upper
    # triangle onto the lower one.
    for i in range(3):
        P[i, i] = P[i, i] + Q[i, i]
        P[i, 3 + i] = P[i, 3 + i] + Q[i, 3 + i]
        P[3 + i, 3 + i] = P[3 + i, 3 + i] + Q[3 + i, 3 + i]
    for i in range(6, N_STATES):
        P[i, i] = P[i, i] + Q[i, i]
    for i in range(1, N_STATES):
        for j in range(i):
            P[i, j] = P[j, i]


@_kernel
def _fuse_scalar(kf, s, innovation):
    """One scalar measurement update in place, ``kf.ph`` holding ``c = P h`` for the
    measurement's row ``h`` and ``s`` the innovation variance ``h'P h + r`` (``r``: the
    noise variance).

    The gain ``K = c / s`` (into ``kf.gain``), ``x += K innovation``, and the Joseph form
    ``(I - K h') P (I - K h')' + r K K'``. With ``h'P = c'`` and ``h'c + r = s`` it expands
    to ``P - K c' - c K' + s K K'``, computed elementwise as
    ``(P[a, b] - (K[a] c[b] + K[b] c[a])) + (K[a] K[b]) s``: symmetric in ``a, b`` operand
    by operand, so a symmetric ``P`` stays exactly symmetric. (The Joseph form rather
    than the shorter ``P - K c'``: for any gain it is a congruence of ``P`` plus a
    positive term, so the rounding error of ``K`` enters only at second order, and ``P``
    stays positive definite over long runs.)
    """
    x, P, c, K = kf.x, kf.P, kf.ph, kf.gain
    for a in range(N_STATES):
        K[a] = c[a] / s
    for a in range(N_STATES):
        x[a] = x[a] + K[a] * innovation
    # The upper triangle, mirrored: the element (b, a) would be the same operations on the
    # same operands swapped (a product and a sum of two, each commutative in IEEE), so the
    # same bits as the full square.
    for a in range(N_STATES):
        ka, ca = K[a], c[a]
        for b in range(a, N_STATES):
            v = (P[a, b] - (ka * c[b] + K[b] * ca)) + ka * K[b] * s
            P[a, b] = v
            P[b, a] = v


@_kernel
def _test_ratio(innovation, s, gate_sd):
    """PX4's innovation test ratio ``nu^2 / (gate^2 S)``: above 1, the measurement is
    more than ``gate_sd`` standard deviations of its innovation off, and rejected."""
    return innovation * innovation / (gate_sd * gate_sd * s)


@_kernel
def _fuse_baro(kf, alt_m, live):
    """Gate and fuse ``z = p_up + b_baro`` (m): the row ``h = e_2 + e_7``. ``live``: the
    sample's first fusion (not a replay), which counts a rejection."""
    c, P, x = kf.ph, kf.P, kf.x
    for a in range(N_STATES):
        c[a] = P[a, 2] + P[a, 7]  # P h
    s = c[2] + c[7] + kf.config.baro_var_m2
    innovation = alt_m - (x[2] + x[7])
    ratio = _test_ratio(innovation, s, kf.config.baro_gate_sd)
    if live:
        kf.baro_test_ratio = ratio
    if ratio <= 1.0:
        _fuse_scalar(kf, s, innovation)
    elif live:
        kf.rejected_baro += 1


@_kernel
def _fuse_gps_position(kf, i, z):
    """Fuse the GPS position's component ``i`` (E, N, U), ``z = p_i + b_gps_i`` (m): the row
    ``h = e_i + e_(GPS_BIAS + i)``."""
    c, P, x = kf.ph, kf.P, kf.x
    b = GPS_BIAS + i
    for a in range(N_STATES):
        c[a] = P[a, i] + P[a, b]
    _fuse_scalar(kf, c[i] + c[b] + kf.config.gps_var[i], z - (x[i] + x[b]))


@_kernel
def _fuse_gps_velocity(kf, i, z):
    """Fuse the GPS velocity's component ``i`` (E, N, U), ``z = v_i`` (m/s): the row
    ``h = e_(3 + i)`` (``P h`` is a column, ``h'P h + r`` its diagonal element plus the noise)."""
    c, P, x = kf.ph, kf.P, kf.x
    k = 3 + i
    for a in range(N_STATES):
        c[a] = P[a, k]
    _fuse_scalar(kf, P[k, k] + kf.config.gps_var[k], z - x[k])


@_kernel
def _fuse_gps_vertical(kf, z):
    """The GPS height of a fix that resets the horizontal state, gated as usual."""
    c, P, x = kf.config, kf.P, kf.x
    b = GPS_BIAS + 2
    s = ((P[2, 2] + P[2, b]) + (P[b, 2] + P[b, b])) + c.gps_var[2]
    if _test_ratio(z - (x[2] + x[b]), s, c.gps_pos_gate_sd) <= 1.0:
        _fuse_gps_position(kf, 2, z)
    else:
        kf.rejected_gps_pos_v += 1


@_kernel
def _reset_to_gps(kf, time_s, z0, z1, z3, z4, z5):
    """EKF2's reset to GPS: the horizontal position to the fix ``(z0, z1)`` (m), the
    velocity to ``(z3, z4, z5)`` (m/s), with the fix's variances, as at the
    initialisation: the horizontal GPS error states to zero with their stationary
    variance, the position's variance the error's and the jitter's, the two correlated
    (the fix is the position plus the error), no correlation with the rest."""
    x, P, c = kf.x, kf.P, kf.config
    x[0], x[1], x[3], x[4], x[5], x[GPS_BIAS], x[GPS_BIAS + 1] = z0, z1, z3, z4, z5, 0.0, 0.0
    for k in (0, 1, 3, 4, 5, GPS_BIAS, GPS_BIAS + 1):
        for a in range(N_STATES):
            P[k, a] = 0.0
            P[a, k] = 0.0
    for i in range(2):
        b, vb = GPS_BIAS + i, c.gps_bias_var[i]
        P[i, i] = vb + c.gps_var[i]
        P[b, b] = vb
        P[i, b] = P[b, i] = -vb
    for k in range(3, 6):
        P[k, k] = c.gps_var[k]
    kf.gps_resets += 1
    kf.last_reset_s = time_s
    kf.last_pos_h_fused_s = time_s
    kf.last_vel_fused_s = time_s


@_kernel
def _fuse_gps(kf, time_s, z0, z1, z2, z3, z4, z5, live):
    """Gate and fuse a fix ``z = [p + b_gps, v]`` (ENU, m and m/s) valid at ``time_s`` (s),
    component by component.

    The test ratios from the prior (before any component is fused): the horizontal
    position's two, the vertical position's, the velocity's three; each group is fused
    if all its ratios are at most 1, else rejected. ``live``: the fix's first fusion (not
    a replay), which counts rejections, moves the reset timers and resets to the fix when
    they have run out (:func:`_reset_to_gps`).
    """
    z = (z0, z1, z2, z3, z4, z5)
    P, x, c = kf.P, kf.x, kf.config
    if live:
        since_fix = time_s - kf.last_fix_s
        kf.last_fix_s = time_s
        if since_fix > c.reset_timeout_s:
            # The first fix after a loss of the GPS longer than the timeout: EKF2 restarts
            # GPS fusion with a reset to it (having dead-reckoned, the filter's velocity may
            # be off by more than its grown variance admits).
            _fuse_gps_vertical(kf, z2)
            _reset_to_gps(kf, time_s, z0, z1, z3, z4, z5)
            return
    var = c.gps_var
    ratio_h = ratio_v = ratio_vel = 0.0
    for i in range(3):
        b = GPS_BIAS + i
        r = _test_ratio(z[i] - (x[i] + x[b]), ((P[i, i] + P[i, b]) + (P[b, i] + P[b, b])) + var[i], c.gps_pos_gate_sd)
        if i == 2:
            ratio_v = r
        elif r > ratio_h:
            ratio_h = r
        k = 3 + i
        r = _test_ratio(z[k] - x[k], P[k, k] + var[k], c.gps_vel_gate_sd)
        if r > ratio_vel:
            ratio_vel = r
    pos_h_ok, pos_v_ok, vel_ok = ratio_h <= 1.0, ratio_v <= 1.0, ratio_vel <= 1.0
    for i in range(3):
        if (pos_v_ok if i == 2 else pos_h_ok):
            _fuse_gps_position(kf, i, z[i])
    if vel_ok:
        for i in range(3):
            _fuse_gps_velocity(kf, i, z[3 + i])
    if not live:
        return
    kf.gps_pos_h_test_ratio = ratio_h
    kf.gps_vel_test_ratio = ratio_vel
    if pos_h_ok:
        kf.last_pos_h_fused_s = time_s
    else:
        kf.rejected_gps_pos_h += 1
    if not pos_v_ok:
        kf.rejected_gps_pos_v += 1
    if vel_ok:
        kf.last_vel_fused_s = time_s
    else:
        kf.rejected_gps_vel += 1
    timeout = c.reset_timeout_s
    since_pos, since_vel = time_s - kf.last_pos_h_fused_s, time_s - kf.last_vel_fused_s
    if (since_pos > timeout and since_vel > timeout) or since_pos > 2.0 * timeout:
        _reset_to_gps(kf, time_s, z0, z1, z3, z4, z5)


@_kernel
def _copy_posterior(src, dst):
    """``dst.x, dst.P = src.x, src.P`` (the filter's record or a history entry, either way)."""
    x, P, dx, dP = src.x, src.P, dst.x, dst.P
    for a in range(N_STATES):
        dx[a] = x[a]
        for b in range(N_STATES):
            dP[a, b] = P[a, b]


@_kernel
def _write(e, time_s, kind, p0, p1, p2, p3, p4, p5):
    """A history entry's step: ``time_s``, ``kind``, payload ``p0..p5``."""
    e.time_s = time_s
    e.kind = kind
    pl = e.payload
    pl[0], pl[1], pl[2], pl[3], pl[4], pl[5] = p0, p1, p2, p3, p4, p5


@_kernel
def _record(kf, history, time_s, kind, p0, p1, p2, p3, p4, p5):
    """Append an entry (``time_s``, ``kind``, payload ``p0..p5``, the posterior ``kf.x``,
    ``kf.P``), then keep one entry at or before ``time_s - history_s`` as the rewind point."""
    slot = ring_append(kf)
    if slot < 0:
        raise BufferOverflowError("the position filter's history is full (max_rate_hz too low for the sensor rates)")
    e = history[slot]
    _write(e, time_s, kind, p0, p1, p2, p3, p4, p5)
    _copy_posterior(kf, e)
    horizon = time_s - kf.config.history_s
    while kf.count > 1 and history[ring_slot(kf, 1)].time_s <= horizon:
        ring_pop(kf)


@_kernel
def kf_initialise(kf, history, time_s, px, py, pz, vx, vy, vz):
    """Start from a position (ENU, m: the horizontal from a GPS fix, the height from the
    barometer) and velocity (m/s) with the configured initial uncertainty at ``time_s``
    (s); the history restarts with this as its rewind point, the reset timers from now.

    The covariance is diagonal (``init_var``) but for the horizontal position and its GPS
    error: the position was taken from a fix, ``p = z - 0`` with ``z = p_true + b + w``,
    so its error is ``b + w`` and the error state's (``0 - b``) is its opposite part:
    ``cov = -sigma_b^2``, the variances ``sigma_b^2 + sigma_w^2`` and ``sigma_b^2``.
    """
    kf.time_s = time_s
    x, P, c = kf.x, kf.P, kf.config
    x[:] = 0.0
    x[0], x[1], x[2], x[3], x[4], x[5] = px, py, pz, vx, vy, vz
    P[:, :] = 0.0
    for a in range(N_STATES):
        P[a, a] = c.init_var[a]
    for i in range(2):
        P[i, GPS_BIAS + i] = P[GPS_BIAS + i, i] = -c.gps_bias_var[i]
    kf.last_pos_h_fused_s = time_s
    kf.last_vel_fused_s = time_s
    kf.last_fix_s = time_s
    kf.head = 0
    kf.count = 0
    _record(kf, history, time_s, KIND_INIT, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@_kernel
def kf_predict(kf, history, time_s, ax, ay, az):
    """Propagate to ``time_s`` (s, at or after the filter's) with the rotated specific
    force plus gravity, ``R f + g_vec``: the measured acceleration in ENU, m/s^2."""
    dt = time_s - kf.time_s
    if dt < 0.0:
        raise ValueError("PositionFilter.predict: time goes back")
    _predict(kf, dt, ax, ay, az)
    kf.time_s = time_s
    _record(kf, history, time_s, KIND_PREDICT, dt, ax, ay, az, 0.0, 0.0)


@_kernel
def kf_update_baro(kf, history, time_s, alt_m):
    """Gate and fuse a barometric altitude (m) taken at ``time_s`` (s, now)."""
    _fuse_baro(kf, alt_m, True)
    _record(kf, history, time_s, KIND_BARO, alt_m, 0.0, 0.0, 0.0, 0.0, 0.0)


@_kernel
def _replay(kf, e):
    """Redo a history entry's step (not its recording; gated again, nothing counted)."""
    pl = e.payload
    kind = e.kind
    if kind == KIND_PREDICT:
        _predict(kf, pl[0], pl[1], pl[2], pl[3])
    elif kind == KIND_BARO:
        _fuse_baro(kf, pl[0], False)
    elif kind == KIND_GPS:
        _fuse_gps(kf, e.time_s, pl[0], pl[1], pl[2], pl[3], pl[4], pl[5], False)
    else:  # an "init" entry is only ever a rewind point
        raise AssertionError("an 'init' history entry cannot be replayed")


@_kernel
def kf_update_gps(kf, history, time_s, z0, z1, z2, z3, z4, z5):
    """Gate and fuse a GPS position (ENU, m) and velocity (m/s) of the body origin valid at
    ``time_s`` (s, maybe past): at its place in the history (rewind to the posterior
    before it, insert, replay the later entries); a fix older than the history is
    dropped and counted (``kf.dropped_fixes``)."""
    n = kf.count
    i = n - 1  # the fix goes after the last entry at or before its time
    while i >= 0 and history[ring_slot(kf, i)].time_s > time_s:
        i -= 1
    if i == n - 1:  # not delayed: fused now
        _fuse_gps(kf, time_s, z0, z1, z2, z3, z4, z5, True)
        _record(kf, history, time_s, KIND_GPS, z0, z1, z2, z3, z4, z5)
        return
    if i < 0:
        kf.dropped_fixes += 1
        return
    if ring_append(kf) < 0:
        raise BufferOverflowError("the position filter's history is full (max_rate_hz too low for the sensor rates)")
    # Rewind to the posterior at the fix's time; make room at i + 1, the later entries
    # one slot on (their posteriors are rewritten by the replay); insert the fix.
    _copy_posterior(history[ring_slot(kf, i)], kf)
    for m in range(n - 1, i, -1):
        src = history[ring_slot(kf, m)]
        pl = src.payload
        _write(history[ring_slot(kf, m + 1)], src.time_s, src.kind, pl[0], pl[1], pl[2], pl[3], pl[4], pl[5])
    e = history[ring_slot(kf, i + 1)]
    _write(e, time_s, KIND_GPS, z0, z1, z2, z3, z4, z5)
    # Fuse it (its first fusion) and replay the later entries, each with its new posterior.
    _fuse_gps(kf, time_s, z0, z1, z2, z3, z4, z5, True)
    _copy_posterior(kf, e)
    for m in range(i + 2, n + 1):
        e = history[ring_slot(kf, m)]
        _replay(kf, e)
        _copy_posterior(kf, e)
    kf.replayed_fixes += 1


@_kernel
def kf_pos_std_h_m(kf):
    """The horizontal position's standard deviation, ``sqrt(P_ee + P_nn)``, m: the radial
    RMS error the filter claims (PX4 EKF2's ``eph``, which its position-loss failsafe
    compares with ``COM_POS_FS_EPH``)."""
    return math.sqrt(kf.P[0, 0] + kf.P[1, 1])


# -- the readable API --------------------------------------------------------------------


class PositionFilter(RecordHolder):
    """Kalman filter for position, velocity, vertical accelerometer bias, baro drift and
    the GPS position error, with innovation gates and the reset to GPS.

    Holds :attr:`record` (:data:`POSITION_FILTER_DTYPE`; its fields read as attributes:
    ``x``, ``P``, ``time_s``, ``dropped_fixes``, ``rejected_gps_pos_h``, ``gps_resets``,
    ...) and :attr:`history` (the ring of :data:`ENTRY_DTYPE`), and steps them with the
    ``kf_*`` functions.

    Args:
        config: noise model and gates.
        max_rate_hz: the highest rate of the filter's steps, Hz (the physics rate; 500 Hz
            is the project's default): sizes the history, which raises
            :class:`sim.estimation.BufferOverflowError` rather than overflow.
    """

    dtype = POSITION_FILTER_DTYPE

    def __init__(self, config: PositionFilterConfig, max_rate_hz: float = 500.0) -> None:
        super().__init__()
        c = self.config = config
        r, p = self._r, self._r.config
        p.history_s = c.history_s
        p.accel_psd_m2_s3 = c.accel_psd_m2_s3
        p.accel_bias_var_rate = c.accel_bias_rw_m_s2_rts**2
        p.baro_bias_var_rate = c.baro_bias_rw_m_rts**2
        p.gps_var[:] = [c.gps_white_std_h_m**2] * 2 + [c.gps_white_std_v_m**2] + [c.gps_vel_std_h_m_s**2] * 2 + [
            c.gps_vel_std_v_m_s**2]
        p.baro_var_m2 = c.baro_std_m**2
        p.gps_bias_var[:] = [c.gps_bias_std_h_m**2] * 2 + [c.gps_bias_std_v_m**2]
        p.gps_bias_tau_s = c.gps_bias_tau_s
        p.gps_pos_gate_sd, p.gps_vel_gate_sd, p.baro_gate_sd = c.gps_pos_gate_sd, c.gps_vel_gate_sd, c.baro_gate_sd
        p.reset_timeout_s = c.reset_timeout_s
        # A horizontal position taken from a fix errs by the GPS error and the jitter.
        pos_var_h = c.gps_bias_std_h_m**2 + c.gps_white_std_h_m**2
        p.init_var[:] = [pos_var_h] * 2 + [c.init_pos_std_v_m**2] + [c.init_vel_std_m_s**2] * 3 + [
            c.init_accel_bias_std_m_s2**2, c.init_baro_bias_std_m**2] + list(p.gps_bias_var)
        r.P[:] = np.eye(N_STATES)
        r.current = -1
        r.last_dt_s = math.nan
        r.last_reset_s = math.nan
        r.gps_pos_h_test_ratio = r.gps_vel_test_ratio = r.baro_test_ratio = math.nan
        # The horizon's physics steps times the entries per step, the rewind point and a delayed insertion.
        r.capacity = ENTRIES_PER_STEP * ring_capacity(c.history_s, max_rate_hz) + 2
        self.history = np.zeros(r.capacity, ENTRY_DTYPE).view(np.recarray)

    @property
    def pos_std_h_m(self) -> float:
        """The horizontal position's standard deviation, m (:func:`kf_pos_std_h_m`)."""
        return float(kf_pos_std_h_m(self._r))

    def initialise(self, time_s: float, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """Start from a position (ENU, m) and velocity (m/s) with the configured initial uncertainty."""
        kf_initialise(self._r, self.history, float(time_s), *vec3(pos_enu_m), *vec3(vel_enu_m_s))

    def predict(self, time_s: float, accel_world_m_s2: ArrayLike) -> None:
        """Propagate to ``time_s`` (s, at or after the filter's) with ``R f + g_vec``, the
        measured acceleration in ENU, m/s^2, (3,)."""
        kf_predict(self._r, self.history, float(time_s), *vec3(accel_world_m_s2))

    def update_baro(self, time_s: float, alt_m: float) -> None:
        """Gate and fuse a barometric altitude (m, taken now)."""
        kf_update_baro(self._r, self.history, float(time_s), float(alt_m))

    def update_gps(self, time_s: float, pos_enu_m: ArrayLike, vel_enu_m_s: ArrayLike) -> None:
        """Gate and fuse a GPS position (m) and velocity (m/s) of the body origin, ENU, valid
        at ``time_s`` (maybe past); a fix older than the history is dropped (``dropped_fixes``)."""
        kf_update_gps(self._r, self.history, float(time_s), *vec3(pos_enu_m), *vec3(vel_enu_m_s))
