"""The output predictor (sim.estimation.output_predictor, PX4 EKF2's) against its definition.

Between the filter's corrections the output and the filter are propagated with the same
acceleration, so their difference ``e = (p_f - p, v_f - v)`` follows, at the samples:
``e_v(t) = e_v(0) exp(-t / tau_vel)``, a position step alone ``e_p(t) = e_p(0) exp(-t / tau_pos)``,
and a velocity step with equal time constants ``e_p(t) = e_v(0) t exp(-t / tau)``
(``p_f - p`` gains ``e_v dt``, then both parts lose ``exp(-dt / tau)`` per sample). These are
exact at the samples (the correction factor is ``exp(-dt / tau)``), so the tolerances are
rounding's: 1e-12 relative, 1e-9 m on positions of up to 100 m. For unequal time constants
the continuous solution ``e_v(0) (exp(-t/tau_p) - exp(-t/tau_v)) / (1/tau_v - 1/tau_p)``
differs from the sampled one by O(dt / tau): measured 0.4 % of the peak at dt = 4 ms, tau
0.25 / 0.5 s; 1 % allowed.

In the estimator: fed a stationary vehicle's readings with 5 Hz fixes delivered 0.11 s
late (each replayed), the filter's state steps at every fix and the published estimate
does not; eph stays the filter's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.geodesy import LocalENU
from sim.estimation.estimator import NavigationEstimator
from sim.estimation.output_predictor import OutputPredictor, OutputPredictorConfig, op_take_reset
from sim.flight import estimator_config
from sim.plant.sensors import BaroSample, GpsFix, ImuSample, MagSample, SensorConfig, SensorReadings
from sim.plant.vehicle import VehicleParams, load_model

DT = 0.004  # s, the IMU period (250 Hz)
TAU = 0.25  # s, EKF2_TAU_POS and EKF2_TAU_VEL's default


def _run(config, e_p0, e_v0, accel, n):
    """The output started off the filter by ``e_p0`` (m) and ``e_v0`` (m/s), both then
    propagated with the constant ``accel`` (m/s^2) for ``n`` samples; the filter's state
    is exact for a constant acceleration (p0 + v0 t + a t^2 / 2). Returns the times (s)
    and the differences filter - output, position and velocity, (n, 3) each."""
    p0, v0, a = np.array([3.0, -4.0, 10.0]), np.array([5.0, 2.0, -1.0]), np.asarray(accel, dtype=float)
    out = OutputPredictor(config)
    out.align(p0 - e_p0, v0 - e_v0)
    t, e_p, e_v = [], [], []
    for k in range(1, n + 1):
        tk = k * DT
        pf, vf = p0 + v0 * tk + 0.5 * a * tk * tk, v0 + a * tk
        out.step(DT, a, pf, vf)
        t.append(tk)
        e_p.append(pf - out.pos_enu_m)
        e_v.append(vf - out.vel_enu_m_s)
    return np.array(t), np.array(e_p), np.array(e_v)


def test_a_position_step_decays_as_exp_minus_t_over_tau_pos():
    step = np.array([0.26, -0.13, 0.05])  # m: seed 16's steps (issue 16)
    t, e_p, e_v = _run(OutputPredictorConfig(TAU, TAU), step, np.zeros(3), [0.4, -0.3, 0.2], 500)
    expected = step * np.exp(-t / TAU)[:, None]
    assert np.allclose(e_p, expected, rtol=1e-12, atol=1e-9)
    assert np.all(np.abs(e_v) < 1e-9)  # no velocity error arises from a position step
    # Two time constants on (0.5 s, sample 125), exp(-2) of the step is left: 35 mm of 0.26 m.
    assert t[124] == pytest.approx(2.0 * TAU, rel=1e-12)
    assert e_p[124, 0] == pytest.approx(0.26 * math.exp(-2.0), rel=1e-9)


def test_a_velocity_step_decays_as_exp_minus_t_over_tau_vel_and_moves_the_position_by_t_exp():
    step = np.array([0.1, 0.05, -0.2])  # m/s
    t, e_p, e_v = _run(OutputPredictorConfig(TAU, TAU), np.zeros(3), step, [0.0, 0.0, 0.0], 500)
    decay = np.exp(-t / TAU)[:, None]
    assert np.allclose(e_v, step * decay, rtol=1e-12, atol=1e-12)
    assert np.allclose(e_p, step * (t[:, None] * decay), rtol=1e-12, atol=1e-9)
    # Its largest position error: e_v(0) tau / e at t = tau (9.2 mm for 0.1 m/s).
    assert e_p[:, 0].max() == pytest.approx(0.1 * TAU / math.e, rel=1e-3)


def test_unequal_time_constants_follow_the_continuous_solution_to_o_of_dt_over_tau():
    tau_p, tau_v = 0.25, 0.5
    t, e_p, e_v = _run(OutputPredictorConfig(tau_p, tau_v), np.zeros(3), np.array([0.2, 0.0, 0.0]), np.zeros(3), 500)
    assert np.allclose(e_v[:, 0], 0.2 * np.exp(-t / tau_v), rtol=1e-12)
    continuous = 0.2 * (np.exp(-t / tau_p) - np.exp(-t / tau_v)) / (1.0 / tau_v - 1.0 / tau_p)
    peak = np.argmax(continuous)
    assert e_p[peak, 0] == pytest.approx(continuous[peak], rel=0.01)
    assert np.max(np.abs(e_p[:, 0] - continuous)) < 0.01 * continuous[peak]


def test_a_reset_is_taken_whole_horizontally_and_the_height_stays_smooth():
    out = OutputPredictor(OutputPredictorConfig())
    out.align([0.0, 0.0, 10.0], [0.0, 0.0, 0.0])
    x = np.array([30.0, -20.0, 12.0, 1.0, -1.0, 0.5])
    r = out.record[0]
    assert not op_take_reset(r, 0, x)  # no reset counted: nothing taken
    assert op_take_reset(r, 1, x)
    assert list(out.pos_enu_m) == [30.0, -20.0, 10.0] and list(out.vel_enu_m_s) == [1.0, -1.0, 0.5]
    assert not op_take_reset(r, 1, x)  # taken once


def test_bad_time_constants_are_refused():
    for bad in (0.0, -0.25, math.inf, math.nan):
        with pytest.raises(ValueError, match="tau_pos_s"):
            OutputPredictorConfig(tau_pos_s=bad)


PARAMS = VehicleParams.from_model(load_model())
ENU = LocalENU(114.3194, 34.8249, 75.0)


def _standing(seed=3, duration_s=12.0, latency_steps=55):
    """A vehicle standing level at the home point, facing east: exact IMU and field,
    barometer at 50 Hz (0.1 m), fixes at 5 Hz (0.7 m, 0.05 m/s white) delivered
    ``latency_steps`` physics steps late."""
    rng = np.random.default_rng(seed)
    dt = PARAMS.timestep_s
    lever = np.asarray(PARAMS.gps_pos_body_m)
    n_steps = int(round(duration_s / dt))
    clock = [k * dt for k in range(n_steps + latency_steps + 1)]
    fixes = {}
    for n in range(0, n_steps + 1, 100):
        ant = lever + 0.7 * rng.standard_normal(3)
        lon, lat, h = ENU.to_geodetic(ant[None, :])[0]
        fixes[n + latency_steps] = GpsFix(clock[n], clock[n + latency_steps], float(lon), float(lat), float(h),
                                          0.05 * rng.standard_normal(3))
    g = np.array([0.0, 0.0, PARAMS.gravity_m_s2])
    for n in range(n_steps + 1):
        t = clock[n]
        yield SensorReadings(t, imu=ImuSample(t, g, np.zeros(3)) if n % 2 == 0 else None,
                             mag=MagSample(t, np.asarray(PARAMS.mag_field_enu_tesla)) if n % 10 == 5 else None,
                             baro=BaroSample(t, float(0.1 * rng.standard_normal())) if n % 10 == 0 else None,
                             gps=fixes.get(n))


def test_standing_still_the_filter_steps_at_each_fix_and_the_published_estimate_does_not():
    nav = NavigationEstimator.for_vehicle(PARAMS, ENU, estimator_config(SensorConfig()))
    kf, out = nav.kernel.nav[0].kf, nav.kernel.nav[0].out
    tau = nav.config.output.tau_pos_s
    rows = []
    for readings in _standing():
        s = nav.update(readings)
        if readings.imu is not None and nav.aligned:
            rows.append(np.concatenate([s.pos_enu_m, kf.x[:3], out.vel_enu_m_s]))
            assert nav.pos_std_h_m == math.sqrt(kf.P[0, 0] + kf.P[1, 1])  # eph: the filter's own
    rows = np.array(rows)
    assert nav.kf.replayed_fixes >= 50  # every fix was replayed (delivered 0.11 s late)
    published, filtered, vel = rows[:, 0:2], rows[:, 3:5], rows[:, 6:8]
    step_f = np.max(np.linalg.norm(np.diff(filtered, axis=0), axis=1))
    step_o = np.max(np.linalg.norm(np.diff(published, axis=0), axis=1))
    gap = np.max(np.linalg.norm(filtered - published, axis=1))
    speed = np.max(np.linalg.norm(vel, axis=1))
    dt = 2 * PARAMS.timestep_s
    # Per IMU sample the output moves by its velocity and by (1 - exp(-dt/tau)) of its gap
    # to the filter, at most (the definition); the filter itself steps by whole corrections.
    assert step_o <= (1.0 - math.exp(-dt / tau)) * gap + speed * dt + 1e-9
    # Measured (seed 3): the filter steps by up to 0.60 m (0.16 m RMS), the published
    # estimate by 11 mm at most.
    assert step_f > 0.1
    assert step_o < step_f / 10.0
