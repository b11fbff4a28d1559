"""State estimation (sim/estimation/estimator.py) in closed-loop flights of the MuJoCo quadrotor.

There is no flight controller yet (issue 4): the vehicle is flown by ``_TruthPD``, a
small geometric PD on the TRUE state defined here as a test fixture, so the flights are
the same whatever the estimator does; the estimator only watches, from its sensors.
"""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from core.rotations import angle_between_rad, cross, quat_from_rotvec, quat_to_rotmat
from planner.geodesy import LocalENU
from sim.estimation.attitude_filter import AttitudeFilterConfig, GpsTiltAiding, MahonyFilter, tilt_add_fix, tilt_rate
from sim.estimation.estimator import EstimatorConfig, NavigationEstimator
from sim.estimation.position_filter import (PositionFilter, PositionFilterConfig, kf_initialise, kf_predict,
                                            kf_update_baro, kf_update_gps)
from sim.plant.sensors import SensorConfig, SensorSuite
from sim.plant.vehicle import Vehicle

ENU = LocalENU(114.3194, 34.8249, 75.0)  # home: Kaifeng (the paper's target A)
SEED = 1
HOVER_M = np.array([0.0, 0.0, 10.0])


class _TruthPD:
    """Test fixture, not product code: position PD -> thrust vector -> geometric attitude PD.

    Natural frequencies 1.2 rad/s (position) and 8 rad/s (attitude, well inside the
    20 rad/s of the 50 ms motor lag); tilt limited to 35 deg; the mixer from the model's
    rotor positions, spin directions and torque/thrust ratio.
    """

    def __init__(self, params, wn_pos=1.2, zeta_pos=0.9, wn_att=8.0, zeta_att=0.8, tilt_max_deg=35.0):
        self.p = params
        r = params.rotor_pos_body_m - params.com_body_m
        A = np.vstack([np.ones(4), r[:, 1], -r[:, 0], -params.rotor_spin * params.torque_per_thrust_m])
        self.mix = np.linalg.inv(A)
        self.kp, self.kd = wn_pos**2, 2.0 * zeta_pos * wn_pos
        self.kr, self.kw = wn_att**2, 2.0 * zeta_att * wn_att
        self.tan_max = math.tan(math.radians(tilt_max_deg))

    def __call__(self, s, pos, vel=np.zeros(3), acc=np.zeros(3), yaw=0.0):
        p = self.p
        a = acc + self.kp * (pos - s.pos_enu_m) + self.kd * (vel - s.vel_enu_m_s)
        F = p.mass_kg * (a + np.array([0.0, 0.0, p.gravity_m_s2]))
        F[2] = max(F[2], 0.2 * p.weight_n)
        h = math.hypot(F[0], F[1])
        if h > self.tan_max * F[2]:
            F[:2] *= self.tan_max * F[2] / h
        b3 = F / np.linalg.norm(F)
        b2 = cross(b3, [math.cos(yaw), math.sin(yaw), 0.0])
        b2 /= np.linalg.norm(b2)
        Rd = np.column_stack([cross(b2, b3), b2, b3])
        R = s.R_world_body
        E = 0.5 * (Rd.T @ R - R.T @ Rd)
        w = s.omega_body_rad_s
        J = p.inertia_body_kg_m2
        tau = J @ (-self.kr * np.array([E[2, 1], E[0, 2], E[1, 0]]) - self.kw * w) + cross(w, J @ w)
        u = self.mix @ np.concatenate([[F @ R[:, 2]], tau])
        return np.clip(u, p.thrust_min_n, p.thrust_max_n)


@dataclass
class _Flight:
    t: np.ndarray  # IMU sample times after alignment, s
    pos_err: np.ndarray  # estimate - truth, ENU, m, (n, 3)
    att_err_rad: np.ndarray  # (n,)
    speed: np.ndarray  # true ground speed, m/s, (n,)
    pos_std: np.ndarray  # the filter's own 1-sigma, m, (n, 3)
    gps_t: np.ndarray  # fix validity times, s
    gps_err: np.ndarray  # fix (back in ENU) - true antenna position, m, (k, 3)

    def window(self, t0, t1):
        i = (self.t >= t0) & (self.t < t1)
        j = (self.gps_t >= t0) & (self.gps_t < t1)
        return self.pos_err[i], self.att_err_rad[i], self.speed[i], self.gps_err[j]


def _fly(duration_s, reference, *, sensors=None, landed=False, seed=SEED):
    """Fly ``reference(t) -> (pos, vel, acc, yaw)`` on truth; estimate from the sensors."""
    vehicle = Vehicle()
    p = vehicle.params
    if landed:
        vehicle.reset()
    else:
        vehicle.reset(HOVER_M, airborne=True)
    suite = SensorSuite(sensors or SensorConfig(), ENU, np.random.default_rng(seed), p.timestep_s)
    est = NavigationEstimator.for_vehicle(p, ENU, EstimatorConfig())
    pd = _TruthPD(p)
    antenna = {}
    rec, gps = [], []
    for _ in range(int(round(duration_s / p.timestep_s))):
        truth = vehicle.true_state()
        vehicle.step(pd(truth, *reference(truth.time_s)))
        m = vehicle.measurands()
        antenna[round(m.time_s, 6)] = m.gps_pos_enu_m
        readings = suite.update(m)
        e = est.update(readings)
        if readings.gps is not None:
            f = readings.gps
            gps.append((f.time_s, ENU.to_enu(f.lon_deg, f.lat_deg, f.h_m) - antenna[round(f.time_s, 6)]))
        if readings.imu is not None and est.aligned:
            truth = vehicle.true_state()
            rec.append(
                (
                    truth.time_s,
                    e.pos_enu_m - truth.pos_enu_m,
                    angle_between_rad(e.quat_wxyz, truth.quat_wxyz),
                    float(np.linalg.norm(truth.vel_enu_m_s)),
                    np.sqrt(np.diag(est.kf.P)[:3]),
                )
            )
    return _Flight(
        t=np.array([r[0] for r in rec]),
        pos_err=np.array([r[1] for r in rec]),
        att_err_rad=np.array([r[2] for r in rec]),
        speed=np.array([r[3] for r in rec]),
        pos_std=np.array([r[4] for r in rec]),
        gps_t=np.array([g[0] for g in gps]),
        gps_err=np.array([g[1] for g in gps]),
    )


def _rms(v):
    """RMS of the norm of the rows of ``v`` (n, k)."""
    return math.sqrt(np.mean(np.sum(v**2, axis=1)))


def _manoeuvre(t):
    """Take off from the ground, a 10 m box with 90 deg yaw turns and a climb, and back."""
    z = np.zeros(3)
    if t < 1.5:  # on the ground: the estimator aligns (the first second)
        return np.array([0.0, 0.0, 0.0]), z, z, 0.0
    if t < 6.0:
        return HOVER_M, z, z, 0.0
    if t < 10.0:
        return np.array([10.0, 0.0, 10.0]), z, z, 0.0
    if t < 14.0:
        return np.array([10.0, 10.0, 12.0]), z, z, math.pi / 2
    return HOVER_M, z, z, 0.0


def test_attitude_estimate_within_2_deg_rms_of_truth_through_a_scripted_manoeuvre():
    """Default (noisy) sensors, take-off from the ground, steps with tilts up to 35 deg
    and 90 deg yaw turns: the attitude error stays within 2 deg RMS (and 4 deg at worst)."""
    f = _fly(19.0, _manoeuvre, landed=True)
    assert f.t[0] == pytest.approx(1.0, abs=0.01)  # aligned on the ground, then flown
    assert f.speed.max() > 5.0
    rms_deg = math.degrees(math.sqrt(np.mean(f.att_err_rad**2)))
    assert rms_deg < 2.0
    assert math.degrees(f.att_err_rad.max()) < 4.0


def _cruise(t):
    """Hover, then accelerate east at 2.5 m/s^2 to 10 m/s and cruise."""
    a, v, t0 = 2.5, 10.0, 2.0
    z = np.zeros(3)
    if t < t0:
        return HOVER_M, z, z, 0.0
    ta = v / a
    tt = t - t0
    if tt < ta:
        return HOVER_M + [0.5 * a * tt * tt, 0.0, 0.0], np.array([a * tt, 0, 0.0]), np.array([a, 0, 0.0]), 0.0
    return HOVER_M + [0.5 * a * ta * ta + v * (tt - ta), 0.0, 0.0], np.array([v, 0, 0.0]), z, 0.0


def _hover(t):
    z = np.zeros(3)
    return HOVER_M, z, z, 0.0


@pytest.mark.parametrize(
    "case, reference, window_s",
    [("hover", _hover, (2.0, 22.0)), ("cruise at 10 m/s", _cruise, (9.0, 27.0))],
)
def test_position_estimate_rms_is_below_the_gps_error(case, reference, window_s):
    """The estimate's RMS position error is below the RMS error of the GPS fixes it fuses.

    Same flight, same window: the fixes' error is measured end to end (longitude,
    latitude, height back to ENU, against the antenna's true position at the fix's time
    of validity). In 3-D (the barometer carries the height) and horizontally (the
    filter smooths the fixes' white part and compensates their 0.11 s latency, which at
    10 m/s would otherwise cost 1.1 m along track).
    """
    f = _fly(window_s[1], reference)
    pos_err, _, speed, gps_err = f.window(*window_s)
    if case.startswith("cruise"):
        assert np.all(np.abs(speed - 10.0) < 0.5)
    assert len(gps_err) >= 5 * (window_s[1] - window_s[0]) - 1
    assert _rms(pos_err) < _rms(gps_err)
    assert _rms(pos_err[:, :2]) < _rms(gps_err[:, :2])


OUTAGE_S = (12.0, 17.0)
# Documented bound of the drift through a T = 5 s outage in hover, 3-sigma terms:
# the velocity error left when the fixes stop, 3 x 0.05 m/s (the GPS velocity noise,
# which the filter barely beats because the tilt it integrates is itself noisy) x T
# = 0.75 m, plus 1/2 a T^2 for the acceleration error of a residual tilt of
# 3 x 0.1 deg (the GPS tilt aiding's noise): 3 x 0.017 m/s^2 -> 0.64 m; in all
# 1.4 m, rounded to 1.5 m horizontally. Vertically the barometer holds the height: 0.3 m.
OUTAGE_DRIFT_BOUND_H_M = 1.5
OUTAGE_DRIFT_BOUND_V_M = 0.3


def test_position_drift_through_a_5_s_gps_outage_in_hover_is_within_the_bound():
    """No fixes from 12 s to 17 s: the estimate keeps predicting (its uncertainty grows)
    and drifts from where it was by at most 1.5 m horizontally, 0.3 m vertically."""
    f = _fly(18.0, _hover, sensors=SensorConfig().with_gps_outage(*OUTAGE_S))
    i0 = np.searchsorted(f.t, OUTAGE_S[0])
    i1 = np.searchsorted(f.t, OUTAGE_S[1] + SensorConfig().gps.latency_s)
    drift = f.pos_err[i0:i1] - f.pos_err[i0]
    assert np.max(np.linalg.norm(drift[:, :2], axis=1)) < OUTAGE_DRIFT_BOUND_H_M
    assert np.max(np.abs(drift[:, 2])) < OUTAGE_DRIFT_BOUND_V_M
    assert f.pos_std[i1 - 1, 0] > f.pos_std[i0, 0]  # it knows it is dead-reckoning


def test_the_mahony_filter_class_steps_in_a_plain_python_loop_and_levels_a_10_degree_error():
    """MahonyFilter's methods on a still vehicle rolled 10 deg, started level: the tilt
    error decays with the accelerometer gain kp, faster than 10 deg exp(-kp t) at 5 s
    (measured 1.75 deg against 2.23); the integral (gyro bias) term then overshoots and
    unlearns slowly (ki 0.01 rad/s^2): measured at most 0.73 deg after 10 s, 0.37 deg at
    40 s; bounds 1 and 0.5 deg."""
    config = AttitudeFilterConfig()
    mag_ref = np.array([0.0, 2.8e-5, -4.5e-5])  # T, ENU: a mid-latitude field
    q_true = quat_from_rotvec([math.radians(10.0), 0.0, 0.0])
    R = quat_to_rotmat(q_true)
    att = MahonyFilter(config, 9.81, mag_ref)
    att.initialise([1.0, 0.0, 0.0, 0.0])
    accel, mag = R.T @ [0.0, 0.0, 9.81], R.T @ mag_ref
    errors = []
    for n in range(1, 40 * 250 + 1):  # 40 s at 250 Hz, the magnetometer at 50 Hz
        q = att.update((0.0, 0.0, 0.0), accel, mag if n % 5 == 0 else None, 0.004)
        errors.append(math.degrees(angle_between_rad(q, q_true)))
    errors = np.array(errors)
    assert errors[5 * 250 - 1] < 10.0 * math.exp(-config.kp_accel_rad_s * 5.0)
    assert errors[10 * 250:].max() < 1.0 and errors[-1] < 0.5


def _tilt_aiding(config=None):
    """A GPS tilt aiding (sim.estimation.attitude_filter) and functions that step it: a fix
    (time of validity, velocity ENU, delivery time), a level and still IMU sample (R f dt
    = g dt up) and the correction rate (None: not aided)."""
    aiding = GpsTiltAiding(config or AttitudeFilterConfig(), 9.81)
    r = aiding.record[0]

    def fix(t, vel, now):
        tilt_add_fix(r, aiding.impulses, t, *vel, now)

    def still_imu(t, dt):
        aiding.add_imu(t, (0.0, 0.0, 9.81), dt)  # the class's method: the same kernel from Python

    def rate(t):
        aided, *w = tilt_rate(r, t)
        return np.array(w) if aided else None

    return aiding, fix, still_imu, rate


def test_gps_tilt_aiding_skips_a_window_without_imu_samples() -> None:
    """Two fixes a window apart with no IMU impulse between them (S = 0): nothing to
    compare, so no correction, and no NaN (the rejection test lets none through)."""
    aiding, fix, still_imu, rate = _tilt_aiding()
    fix(0.0, np.zeros(3), 0.11)
    fix(1.0, np.array([0.5, 0.0, 0.0]), 1.11)
    assert rate(1.2) is None
    assert np.all(np.isfinite(aiding.last_error_world_rad))
    # With the impulses of a level, still vehicle (R f dt = g dt up): a zero error.
    fix(2.0, np.zeros(3), 2.11)  # a second empty window: it only moves the window start
    for k in range(1, 251):
        still_imu(2.0 + k * 0.004, 0.004)
    fix(3.0, np.zeros(3), 3.11)
    w = rate(3.2)
    assert w is not None and np.allclose(w, 0.0, atol=1e-12)


def test_a_glitched_fix_is_left_out_of_the_tilt_windows() -> None:
    """A fix whose velocity is off by 3 m/s: its window is rejected (a 17 deg error) and
    keeps its start, so that the next fix closes a 1.2 s window from that start, which
    leaves the glitch out and is accepted with the true (zero) error. Starting the next
    window from the glitched velocity would have spoiled it too."""
    dt = 0.004  # 250 Hz
    aiding, fix, still_imu, rate = _tilt_aiding()

    def hover_until(t0: float, t1: float) -> None:
        for k in range(1, int(round((t1 - t0) / dt)) + 1):
            still_imu(t0 + k * dt, dt)

    fix(0.0, np.zeros(3), 0.11)
    hover_until(0.0, 1.0)
    fix(1.0, np.zeros(3), 1.11)  # accepted: zero error
    hover_until(1.0, 2.0)
    fix(2.0, np.array([3.0, 0.0, 0.0]), 2.11)  # the glitch: rejected
    assert aiding.window_start_s == 1.0 and aiding.rejected == 1
    hover_until(2.0, 2.2)
    fix(2.2, np.zeros(3), 2.31)  # the window (1.0, 2.2]: accepted
    assert aiding.window_start_s == 2.2
    assert np.allclose(aiding.last_error_world_rad, 0.0, atol=1e-12)
    w = rate(2.4)
    assert w is not None and np.allclose(w, 0.0, atol=1e-12)


def test_the_tilt_windows_keep_the_impulses_a_long_gps_latency_needs() -> None:
    """A receiver 0.8 s late: a window ends at a fix valid 0.8 s ago and may span two
    windows, so the impulses are kept for 2 windows + 0.8 s and more (they were kept for a
    fixed 0.5 s, and such windows lost their oldest samples)."""
    from dataclasses import replace as dc_replace

    from sim.flight import estimator_config

    late = SensorConfig()
    late = dc_replace(late, gps=dc_replace(late.gps, latency_s=0.8))
    cfg = estimator_config(late).attitude
    assert cfg.gps_tilt_latency_s >= 0.8
    assert estimator_config(SensorConfig()).attitude.gps_tilt_latency_s == 0.5  # the default receiver: as before
    aiding, _, still_imu, _ = _tilt_aiding(cfg)
    dt = 0.004
    n = int(round((2.0 * cfg.gps_tilt_window_s + 0.8) / dt))
    for k in range(n + 1):
        still_imu(k * dt, dt)
    assert aiding.impulses.time_s[aiding.head] == 0.0  # the oldest, 2.8 s old, still there


# -- the position filter's arithmetic (sim/estimation/position_filter.py) ------------------------

class _BatchPositionFilter:
    """The textbook forms the position filter's arithmetic replaces, for comparison,
    built here from the model of sim/estimation/position_filter.py's docstring: ``F P F' + Q`` as
    matrix products (``F``: identity, ``dt`` from velocity to position, ``-dt^2/2`` and
    ``-dt`` from the vertical accelerometer bias to the vertical position and velocity,
    ``exp(-dt / tau)`` on the Gauss-Markov GPS errors; ``Q``: white acceleration noise, the
    two bias random walks and the GPS errors' ``sigma^2 (1 - exp(-2 dt / tau))``), and a
    measurement update with the gain from a linear solve, ``K = P H' (H P H' + R)^-1``, and
    the Joseph form ``(I - K H) P (I - K H)' + K R K'``."""

    @staticmethod
    def predict_covariance(P, dt, c):
        F = np.eye(N)
        F[0:3, 3:6] = dt * np.eye(3)
        F[2, 6], F[5, 6] = -0.5 * dt * dt, -dt
        F[8:11, 8:11] = math.exp(-dt / c.gps_bias_tau_s) * np.eye(3)
        q = c.accel_psd_m2_s3
        Q = np.zeros((N, N))
        Q[0:3, 0:3] = q * dt**3 / 3.0 * np.eye(3)
        Q[0:3, 3:6] = Q[3:6, 0:3] = q * dt**2 / 2.0 * np.eye(3)
        Q[3:6, 3:6] = q * dt * np.eye(3)
        Q[6, 6] = c.accel_bias_rw_m_s2_rts**2 * dt
        Q[7, 7] = c.baro_bias_rw_m_rts**2 * dt
        gm = np.array([c.gps_bias_std_h_m, c.gps_bias_std_h_m, c.gps_bias_std_v_m]) ** 2
        Q[8:11, 8:11] = np.diag(gm * (1.0 - math.exp(-2.0 * dt / c.gps_bias_tau_s)))
        return F @ P @ F.T + Q

    @staticmethod
    def update(x, P, z, H, R):
        PHt = P @ H.T
        K = np.linalg.solve(H @ PHt + R, PHt.T).T
        I_KH = np.eye(N) - K @ H
        return x + K @ (z - H @ x), I_KH @ P @ I_KH.T + K @ R @ K.T


N = 11  # the position filter's states: p, v (ENU), b_acc_up, b_baro, b_gps (ENU)
# No gate or reset in the way of the arithmetic's checks (they have their own tests).
UNGATED = PositionFilterConfig(gps_pos_gate_sd=1e9, gps_vel_gate_sd=1e9, baro_gate_sd=1e9, reset_timeout_s=1e9)


def _position_filter(config=UNGATED):
    """A position filter (default noise model, no gates unless given) started at the
    origin at t = 0, and its record, which the ``kf_*`` functions step."""
    pf = PositionFilter(config)
    kf_initialise(pf.record[0], pf.history, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return pf, pf.record[0]


def _gps_and_baro_models(pf):
    """``H`` and ``R`` of a GPS fix (position plus the GPS error state, and velocity, ENU)
    and of the barometer (``p_up + b_baro``), from the filter's configuration."""
    c = pf.config
    H_gps = np.hstack([np.eye(6), np.zeros((6, 2)), np.vstack([np.eye(3), np.zeros((3, 3))])])
    R_gps = np.diag(np.array([c.gps_white_std_h_m, c.gps_white_std_h_m, c.gps_white_std_v_m,
                              c.gps_vel_std_h_m_s, c.gps_vel_std_h_m_s, c.gps_vel_std_v_m_s]) ** 2)
    H_baro = np.zeros((1, N))
    H_baro[0, 2] = H_baro[0, 7] = 1.0
    return (H_gps, R_gps), (H_baro, np.array([[c.baro_std_m**2]]))


def _random_covariance(rng):
    """A random SPD covariance of the filter's size: a random correlation matrix scaled by
    standard deviations from 0.01 to 3 (the filter's range: m, m/s, m/s^2)."""
    A = rng.standard_normal((N, N))
    C = A @ A.T + 0.5 * np.eye(N)
    d = np.sqrt(np.diag(C))
    std = np.exp(rng.uniform(math.log(0.01), math.log(3.0), N))
    return C / np.outer(d, d) * np.outer(std, std)


def test_sequential_scalar_updates_equal_the_batch_update():
    """The GPS fix fused one component at a time (diagonal R) and the barometer's scalar
    update give the batch update's state and covariance, to 1e-12 relative, on random
    SPD covariances (in exact arithmetic they are equal)."""
    pf, r = _position_filter()
    (H_gps, R_gps), (H_baro, R_baro) = _gps_and_baro_models(pf)
    worst_x = worst_P = 0.0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        P = _random_covariance(rng)
        x = 30.0 * rng.standard_normal(N)
        z = (H_gps @ x) + 3.0 * rng.standard_normal(6)
        # Fused now (at the filter's time): no replay.
        for z_batch, H, R, fuse in ((z, H_gps, R_gps, lambda: kf_update_gps(r, pf.history, 0.0, *z)),
                                    (z[2:3] + x[7] - x[10], H_baro, R_baro,
                                     lambda: kf_update_baro(r, pf.history, 0.0, z[2] + x[7] - x[10]))):
            kf_initialise(r, pf.history, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            r.x[:], r.P[:] = x, P
            fuse()
            x_b, P_b = _BatchPositionFilter.update(x, P, z_batch, H, R)
            worst_x = max(worst_x, np.max(np.abs(pf.x - x_b)) / np.max(np.abs(x_b)))
            worst_P = max(worst_P, np.max(np.abs(pf.P - P_b)) / np.max(np.abs(P_b)))
    assert worst_x <= 1e-12
    assert worst_P <= 1e-12


def test_structured_prediction_equals_the_matrix_product():
    """The prediction's covariance (row and column updates) is ``F P F' + Q`` to rounding,
    and exactly symmetric."""
    pf, r = _position_filter()
    for seed, dt in enumerate((0.004, 0.002, 0.0037, 0.1)):
        P = _random_covariance(np.random.default_rng(seed))
        kf_initialise(r, pf.history, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        r.P[:] = P
        kf_predict(r, pf.history, dt, 0.0, 0.0, 0.0)
        got = pf.P
        want = _BatchPositionFilter.predict_covariance(P, dt, pf.config)
        np.testing.assert_array_equal(got, got.T)
        assert np.max(np.abs(got - want)) <= 1e-14 * np.max(np.abs(want))


def test_covariance_stays_symmetric_positive_definite_through_a_long_run():
    """Two minutes at 250 Hz (30 000 predictions, 6 000 barometer updates, 500 GPS fixes,
    a 20 s GPS outage), fixes delivered 0.11 s late and replayed: ``P`` stays exactly
    symmetric (the prediction mirrors its upper triangle, the scalar updates are
    symmetric operand by operand) and positive definite. Each step agrees with the
    textbook batch formulas (matrix products, linear solve) from the same prior to
    1e-12 relative, and replaying the late fixes ends on exactly the estimate of fusing
    them on time."""
    pf, r = _position_filter()  # fixes delivered late, replayed
    seq, rs = _position_filter()  # the same fixes fused on time, checked step by step
    (H_gps, R_gps), (H_baro, R_baro) = _gps_and_baro_models(pf)
    rng = np.random.default_rng(3)
    home = np.array([10.0, -5.0, 20.0])
    kf_initialise(r, pf.history, 0.0, *home, 0.0, 0.0, 0.0)
    seq.initialise(0.0, home)  # the class's methods: the same kernels from Python
    dt, latency = 0.004, 0.11
    pending = []
    min_eig = math.inf
    worst = {"predict": 0.0, "x": 0.0, "P": 0.0}

    def rel(a, b):
        return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))

    for n in range(1, 30_001):
        t = n * dt
        a_world = np.array([0.3 * math.sin(0.2 * t), 0.2 * math.cos(0.3 * t), 0.1 * math.sin(t)])
        a_world += 0.05 * rng.standard_normal(3)
        P_prior = seq.P
        kf_predict(r, pf.history, t, *a_world)
        seq.predict(t, a_world)
        # (The filter reuses the transition of the first 0.004 s period for the later
        # ones, which differ from it by rounding of n dt.)
        worst["predict"] = max(worst["predict"], rel(seq.P, _BatchPositionFilter.predict_covariance(P_prior, dt, seq.config)))
        xb, Pb = seq.x, seq.P
        if n % 5 == 0:
            alt = home[2] + 0.1 * rng.standard_normal()
            kf_update_baro(r, pf.history, t, alt)
            seq.update_baro(t, alt)
            xb, Pb = _BatchPositionFilter.update(xb, Pb, np.array([alt]), H_baro, R_baro)
        if n % 50 == 0 and not 60.0 <= t < 80.0:
            z = np.concatenate([home + 2.0 * rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
            pending.append((t + latency, t, z))
            seq.update_gps(t, z[:3], z[3:])
            xb, Pb = _BatchPositionFilter.update(xb, Pb, z, H_gps, R_gps)
        worst["x"] = max(worst["x"], rel(seq.x, xb))
        worst["P"] = max(worst["P"], rel(seq.P, Pb))
        while pending and pending[0][0] <= t + 1e-9:
            _, t_valid, z = pending.pop(0)
            kf_update_gps(r, pf.history, t_valid, *z)
        if n % 100 == 0:
            for P in (pf.P, seq.P):
                assert np.array_equal(P, P.T)
                min_eig = min(min_eig, float(np.linalg.eigvalsh(P)[0]))
    for _, t_valid, z in pending:  # the last ones, still within the history
        kf_update_gps(r, pf.history, t_valid, *z)
    assert min_eig > 0.0
    assert worst["predict"] <= 1e-14 and worst["x"] <= 1e-12 and worst["P"] <= 1e-12, worst
    assert pf.dropped_fixes == 0
    np.testing.assert_array_equal(pf.x, seq.x)
    np.testing.assert_array_equal(pf.P, seq.P)


# -- the gates and the reset to GPS (PX4 EKF2's innovation checks) ---------------------------


def _still_filter(seconds, config=PositionFilterConfig()):
    """A gated position filter (default config) started at the origin and predicted for
    ``seconds`` at 250 Hz on a still vehicle (zero acceleration): its covariance grown."""
    pf = PositionFilter(config)
    pf.initialise(0.0, np.zeros(3))
    for n in range(1, int(round(seconds * 250)) + 1):
        pf.predict(n * 0.004, np.zeros(3))
    return pf


@pytest.mark.parametrize("share", [0.98, 1.02])
@pytest.mark.parametrize("component", ["east position", "north velocity", "barometer"])
def test_the_gates_reject_an_innovation_beyond_the_gate_and_count_it(component, share):
    """One measurement off by ``share`` times its gate in standard deviations of its
    innovation, S = H P H' + R computed here with numpy from the filter's prior, the other
    components exact: at 0.98 it is fused (the batch update's state, 1e-12 relative), at
    1.02 rejected (the default gates: 5 sigma for the positions and the barometer, PX4's
    EKF2_GPS_P_GATE and EKF2_BARO_GATE; 10 for the velocity, EKF2_GPS_V_GATE's 5 widened)
    and counted, and the fix's other groups are fused without it: a position rejected
    takes the north position with it (the horizontal pair is one test), a velocity
    component all three."""
    defaults = PositionFilterConfig()
    gate = {"east position": defaults.gps_pos_gate_sd, "north velocity": defaults.gps_vel_gate_sd,
            "barometer": defaults.baro_gate_sd}[component]
    sigmas = share * gate
    assert (defaults.gps_pos_gate_sd, defaults.gps_vel_gate_sd, defaults.baro_gate_sd) == (5.0, 10.0, 5.0)
    pf = _still_filter(2.0)
    r = pf.record[0]
    (H_gps, R_gps), (H_baro, R_baro) = _gps_and_baro_models(pf)
    x, P = pf.x, pf.P
    if component == "barometer":
        s = H_baro[0] @ P @ H_baro[0] + R_baro[0, 0]
        alt = H_baro[0] @ x + sigmas * math.sqrt(s)
        kf_update_baro(r, pf.history, pf.time_s, alt)
        rejected = pf.rejected_baro
        x_b, _ = _BatchPositionFilter.update(x, P, np.array([alt]), H_baro, R_baro)
        kept = [] if share > 1.0 else [0]
        H, R, z = H_baro, R_baro, np.array([alt])
    else:
        row = 0 if component == "east position" else 4
        z = H_gps @ x
        z[row] += sigmas * math.sqrt(H_gps[row] @ P @ H_gps[row] + R_gps[row, row])
        kf_update_gps(r, pf.history, pf.time_s, *z)
        rejected = pf.rejected_gps_pos_h if row == 0 else pf.rejected_gps_vel
        group = [0, 1] if row == 0 else [3, 4, 5]
        kept = [i for i in range(6) if share < 1.0 or i not in group]
        H, R = H_gps, R_gps
    assert rejected == (1 if share > 1.0 else 0)
    if kept:
        x_b, _ = _BatchPositionFilter.update(x, P, z[kept], H[kept], R[np.ix_(kept, kept)])
    else:
        x_b = x
    assert np.max(np.abs(pf.x - x_b)) <= 1e-12 * max(1.0, np.max(np.abs(x_b)))
    assert pf.rejected_gps_pos_v == 0 and pf.gps_resets == 0


def _jumped_fixes(pf, t0, t1, pos_offset, vel_offset, rng):
    """A still vehicle at the origin from ``pf.time_s`` to ``t1``: predictions at 250 Hz,
    fixes at 5 Hz (the filter's own white noise on the truth), offset from ``t0`` on by
    ``pos_offset`` (m) and ``vel_offset`` (m/s), east. Returns the fixes' times, their east
    positions, the resets counted and the estimate's east position after each."""
    c = pf.config
    times, resets, east, est_east = [], [], [], []
    n0 = int(round(pf.time_s / 0.004))
    for n in range(n0 + 1, int(round(t1 / 0.004)) + 1):
        t = n * 0.004
        pf.predict(t, np.zeros(3))
        if n % 50 == 0:
            pos = rng.standard_normal(3) * [c.gps_white_std_h_m, c.gps_white_std_h_m, c.gps_white_std_v_m]
            vel = rng.standard_normal(3) * [c.gps_vel_std_h_m_s, c.gps_vel_std_h_m_s, c.gps_vel_std_v_m_s]
            if t >= t0 - 1e-9:
                pos[0] += pos_offset
                vel[0] += vel_offset
            pf.update_gps(t, pos, vel)
            times.append(t)
            resets.append(pf.gps_resets)
            east.append(pos[0])
            est_east.append(pf.x[0])
    return np.array(times), np.array(resets), np.array(east), np.array(est_east)


@pytest.mark.parametrize("velocity_too", [False, True])
def test_sustained_rejection_resets_to_gps_as_ekf2(velocity_too):
    """Fixes 30 m off from t0 = 10 s on, every one rejected: EKF2's shouldResetGpsFusion
    resets to GPS when neither horizontal position nor velocity has been fused for the
    timeout T (the velocity off by 3 m/s too), or the position alone for 2 T (the velocity
    still agreeing). The reset comes at the first fix more than that after the last
    accepted one (t0 - 0.2 s), within one fix period; the position then is the fix's and
    (the position alone having failed) the later fixes, still offset, are accepted, with a
    position variance that of the GPS error again: one reset, counted and timed."""
    T = 3.0
    pf = _still_filter(0.0, PositionFilterConfig(reset_timeout_s=T))
    t0 = 10.0
    timeout = T if velocity_too else 2.0 * T
    times, resets, east, est_east = _jumped_fixes(pf, t0, t0 + timeout + 3.0, 30.0, 3.0 if velocity_too else 0.0,
                                                  np.random.default_rng(5))
    k = np.argmax(resets > 0)
    first = times[k]
    assert est_east[k] == east[k]  # reset to the fix
    assert resets[-1] == 1 and pf.gps_resets == 1
    assert (t0 - 0.2) + timeout < first <= (t0 - 0.2) + timeout + 0.2 + 1e-9
    assert pf.last_reset_s == pytest.approx(first, abs=1e-9)
    rejected_before = np.sum((times >= t0 - 1e-9) & (times <= first + 1e-9))
    assert pf.rejected_gps_pos_h == rejected_before  # every fix of the jump up to the reset; none after
    assert pf.rejected_gps_vel == (rejected_before if velocity_too else 0)
    if velocity_too:  # (the fixes' velocity, 3 m/s off, then contradicts their position)
        return
    c = pf.config
    assert abs(pf.x[0] - 30.0) < 4.0 * c.gps_white_std_h_m  # at the fixes, which it now follows
    # The covariance the reset leaves, predicted for 3 s and updated by the later fixes: its
    # horizontal position variance still that of the GPS error (within 30 %), not of a
    # filter that had dead-reckoned for 20 s.
    assert pf.P[0, 0] == pytest.approx(c.gps_bias_std_h_m**2 + c.gps_white_std_h_m**2, rel=0.3)


def test_the_reset_sets_the_fix_and_its_variances():
    """Right at the reset: the horizontal position and the velocity are the fix's, the
    horizontal GPS error states zero, and the covariance of those seven states the
    initialisation's (independent of the rest). The filter has had no fix for 4 s, more
    than T: its first fix (36 m off) resets it, ungated, as EKF2 restarts GPS fusion after
    a loss of the data."""
    T = 1.0
    pf = _still_filter(0.0, PositionFilterConfig(reset_timeout_s=T))
    r = pf.record[0]
    for n in range(1, 1001):
        pf.predict(n * 0.004, np.zeros(3))
    z = np.array([30.0, -20.0, 0.5, 0.3, -0.2, 0.1])
    kf_update_gps(r, pf.history, pf.time_s, *z)
    c = pf.config
    assert pf.gps_resets == 1 and pf.rejected_gps_pos_h == 0 and pf.last_reset_s == pf.time_s
    np.testing.assert_array_equal(pf.x[[0, 1, 3, 4, 5, 8, 9]], [30.0, -20.0, 0.3, -0.2, 0.1, 0.0, 0.0])
    idx = [0, 1, 3, 4, 5, 8, 9]
    vb, vw = c.gps_bias_std_h_m**2, c.gps_white_std_h_m**2
    want = np.diag([vb + vw, vb + vw, c.gps_vel_std_h_m_s**2, c.gps_vel_std_h_m_s**2, c.gps_vel_std_v_m_s**2, vb, vb])
    want[0, 5] = want[5, 0] = want[1, 6] = want[6, 1] = -vb
    np.testing.assert_allclose(pf.P[np.ix_(idx, idx)], want, rtol=1e-12)
    rest = [2, 6, 7, 10]
    assert np.all(pf.P[np.ix_(idx, rest)] == 0.0)


def test_the_horizontal_sigma_is_px4s_eph():
    """pos_std_h_m (the accessor a failsafe reads) is sqrt(P_ee + P_nn); from a fix, before
    any fusion, the GPS error's total per axis times sqrt 2."""
    pf = _still_filter(0.0)
    c = pf.config
    assert pf.pos_std_h_m == pytest.approx(math.sqrt(2.0 * (c.gps_bias_std_h_m**2 + c.gps_white_std_h_m**2)), rel=1e-12)
    est = NavigationEstimator(EstimatorConfig(), ENU, 9.81, (0.0, 2.8e-5, -4.5e-5))
    assert est.pos_std_h_m == math.inf  # nothing known before the alignment
