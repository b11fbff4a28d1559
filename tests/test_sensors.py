"""Simulated sensors (sim/plant/sensors.py): noise statistics and the GPS's geodetic output."""

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.geodesy import LocalENU
from sim.plant.faults import GpsJump, ImuBiasStep
from sim.plant.sensors import (
    GPS_NOISE_BLOCK_FIXES,
    GPS_QUEUE_CAPACITY,
    IMU_BLOCK,
    MAX_GPS_JUMPS,
    MAX_IMU_BIAS_STEPS,
    Barometer,
    BaroConfig,
    Gps,
    GpsConfig,
    Imu,
    ImuConfig,
    MagConfig,
    Magnetometer,
    SensorConfig,
    SensorSuite,
    gps_next,
    gps_pending_due,
)
from sim.plant.state import Measurands
from sim.plant.vehicle import Vehicle

N = 100_000  # samples per statistic
# 1.5 %: 7 standard errors of a white-noise deviation over 1e5 samples (1 / sqrt(2 N) =
# 0.22 %), 3 of the GPS position's (Gauss-Markov, correlated from fix to fix: ~0.5 %).
# Measured: at most 0.54 % (GPS position), 0.47 % otherwise. (The issue asked for 10 %.)
REL_TOL = 0.015
ENU = LocalENU(114.3194, 34.8249, 75.0)  # Kaifeng (the paper's target A), 75 m

TRUE_F = np.array([0.3, -0.2, 9.8])
TRUE_W = np.array([0.1, -0.05, 0.2])
TRUE_B = np.array([-2.2e-6, 3.1e-5, -4.3e-5])
TRUE_POS = np.array([120.0, -340.0, 35.0])
TRUE_VEL = np.array([8.0, 6.0, -0.5])


def _m(t):
    return Measurands(t, TRUE_F, TRUE_W, TRUE_B, TRUE_POS, TRUE_VEL, float(TRUE_POS[2]))


def _run(sensor, rate_hz, n=N):
    out = []
    for k in range(n):
        s = sensor.sample(_m(k / rate_hz))
        assert s is not None
        out.append(s)
    return out


def _assert_std(samples, expected, what):
    got = np.std(samples, axis=0)
    np.testing.assert_allclose(got, expected, rtol=REL_TOL, err_msg=what)


def _imu_stats():
    rate = 250.0
    c = ImuConfig.ideal(rate_hz=rate)
    # The ICM-20602 densities only (no bias).
    white = replace(c, gyro_noise_density_mdps_rthz=4.0, accel_noise_density_ug_rthz=100.0)
    s = _run(Imu(white, np.random.default_rng(1)), rate)
    acc = np.array([x.accel_body_m_s2 for x in s]) - TRUE_F
    gyr = np.array([x.gyro_body_rad_s for x in s]) - TRUE_W
    # Per-sample sigma = density * sqrt(rate), from the datasheet's units.
    _assert_std(acc, 100e-6 * 9.80665 * math.sqrt(rate), "accelerometer white noise")
    _assert_std(gyr, 4e-3 * math.pi / 180.0 * math.sqrt(rate), "gyro white noise")
    assert np.all(np.abs(acc.mean(axis=0)) < 5.0 * 100e-6 * 9.80665 * math.sqrt(rate) / math.sqrt(N))

    walk = replace(c, gyro_bias_random_walk_rad_s_rts=1e-4, accel_bias_random_walk_m_s2_rts=2e-3)
    s = _run(Imu(walk, np.random.default_rng(2)), rate, N + 1)
    # Bias increments over the first sample interval onward: sigma_rw sqrt(dt).
    d_acc = np.diff([x.accel_body_m_s2 for x in s], axis=0)[1:]
    d_gyr = np.diff([x.gyro_body_rad_s for x in s], axis=0)[1:]
    _assert_std(d_acc, 2e-3 * math.sqrt(1.0 / rate), "accelerometer bias random walk")
    _assert_std(d_gyr, 1e-4 * math.sqrt(1.0 / rate), "gyro bias random walk")

    on = replace(c, gyro_turn_on_bias_dps=1.0, accel_turn_on_bias_mg=5.0)
    rng = np.random.default_rng(3)
    biases = [Imu(on, rng) for _ in range(N // 3 + 1)]
    b_acc = np.concatenate([b.rec[0].accel_bias_m_s2 for b in biases])[:N]
    b_gyr = np.concatenate([b.rec[0].gyro_bias_rad_s for b in biases])[:N]
    _assert_std(b_acc, 5e-3 * 9.80665, "accelerometer turn-on bias")
    _assert_std(b_gyr, math.radians(1.0), "gyro turn-on bias")


def _mag_stats():
    s = _run(Magnetometer(MagConfig(rate_hz=50.0, noise_mgauss=2.0), np.random.default_rng(4)), 50.0)
    _assert_std(np.array([x.mag_body_tesla for x in s]) - TRUE_B, 2e-3 * 1e-4, "magnetometer noise")


def _baro_stats():
    rate = 50.0
    s = _run(Barometer(BaroConfig(rate, noise_rms_mbar=0.012, drift_rw_m_rts=0.0), np.random.default_rng(5)), rate)
    # 0.012 mbar through dp/dh = rho0 g0 (ISA sea level): 0.0999 m.
    _assert_std(np.array([x.alt_m for x in s]) - TRUE_POS[2], 1.2 / (1.225 * 9.80665), "baro noise")
    s = _run(Barometer(BaroConfig(rate, noise_rms_mbar=0.0, drift_rw_m_rts=0.02), np.random.default_rng(6)), rate, N + 1)
    _assert_std(np.diff([x.alt_m for x in s])[1:], 0.02 * math.sqrt(1.0 / rate), "baro drift")


def _gps_stats():
    rate, tau = 5.0, 1.0  # a short correlation time: 1e5 fixes span 20,000 tau
    c = GpsConfig(
        rate_hz=rate,
        latency_s=0.0,  # each fix delivered when taken
        pos_gm_std_h_m=2.0,
        pos_gm_std_v_m=3.2,
        pos_gm_tau_s=tau,
        pos_white_std_h_m=0.7,
        pos_white_std_v_m=1.1,
        vel_std_h_m_s=0.05,
        vel_std_v_m_s=0.08,
    )
    gps = Gps(c, ENU, np.random.default_rng(7))
    fixes = _run(gps, rate)
    # End to end: the fix's longitude, latitude, height back to ENU, minus the truth.
    err = ENU.to_enu([f.lon_deg for f in fixes], [f.lat_deg for f in fixes], [f.h_m for f in fixes]) - TRUE_POS
    gm = np.array([2.0, 2.0, 3.2])
    white = np.array([0.7, 0.7, 1.1])
    _assert_std(err, np.hypot(gm, white), "GPS position error")
    # Lag-1 autocovariance of Gauss-Markov + white: exp(-dt / tau) sigma_gm^2.
    lag1 = np.mean((err[1:] - err.mean(0)) * (err[:-1] - err.mean(0)), axis=0)
    expected = math.exp(-1.0 / (rate * tau)) * gm**2
    # Its standard error is ~1 % (the 1e5 fixes are correlated); measured 1.4 %, bound 4 %.
    np.testing.assert_allclose(lag1, expected, rtol=0.04, err_msg="GPS correlation")
    vel = np.array([f.vel_enu_m_s for f in fixes]) - TRUE_VEL
    _assert_std(vel, [0.05, 0.05, 0.08], "GPS velocity noise")


@pytest.mark.parametrize("sensor", ["imu", "magnetometer", "barometer", "gps"])
def test_noise_statistics_match_the_configured_values(sensor):
    """Over 1e5 samples each error's standard deviation is within 1.5 % of its configuration.

    IMU: white noise = density x sqrt(rate) from the ICM-20602's figures, bias random walk
    increments = sigma_rw sqrt(dt), turn-on bias over 1e5 draws; magnetometer and
    barometer white noise and barometer drift; GPS: position error (Gauss-Markov + white,
    end to end through longitude/latitude/height), its lag-1 autocovariance, velocity noise.
    """
    {"imu": _imu_stats, "magnetometer": _mag_stats, "barometer": _baro_stats, "gps": _gps_stats}[sensor]()


def test_noise_free_gps_fix_converted_back_to_enu_equals_the_truth_within_1_mm():
    """Ideal GPS: fixes in lon/lat/h, back through LocalENU, equal the antenna's true ENU
    position at the fix's time of validity, within 1 mm: in flight near home and far away."""
    vehicle = Vehicle()
    vehicle.reset((0.0, 0.0, 30.0), airborne=True, vel_enu_m_s=(10.0, -4.0, 1.0))
    suite = SensorSuite(SensorConfig.ideal(), ENU, np.random.default_rng(0), vehicle.params.timestep_s)
    antenna_at = {}
    fixes = []
    for _ in range(int(2.0 / vehicle.params.timestep_s)):
        vehicle.step(np.full(4, vehicle.params.hover_thrust_per_rotor_n))
        m = vehicle.measurands()
        antenna_at[round(m.time_s, 6)] = m.gps_pos_enu_m
        r = suite.update(m)
        if r.gps is not None:
            assert r.gps.arrival_s - r.gps.time_s == pytest.approx(suite.config.gps.latency_s)
            fixes.append(r.gps)
    assert len(fixes) >= 8
    for f in fixes:
        enu = ENU.to_enu(f.lon_deg, f.lat_deg, f.h_m)
        assert np.linalg.norm(enu - antenna_at[round(f.time_s, 6)]) < 1e-3

    gps = Gps(GpsConfig.ideal(), ENU, np.random.default_rng(0))
    for k, p in enumerate([(0.0, 0.0, 0.2), (5_000.0, -3_000.0, 120.0), (-20_000.0, 15_000.0, 1_500.0)]):
        m = Measurands(k / 5.0, TRUE_F, TRUE_W, TRUE_B, np.array(p), TRUE_VEL, p[2])
        f = gps.take(m)
        assert np.linalg.norm(ENU.to_enu(f.lon_deg, f.lat_deg, f.h_m) - np.array(p)) < 1e-3


def test_imu_samples_follow_the_error_model_on_the_generators_stream():
    """The IMU's noise is drawn in blocks; the samples are those of the error model with
    one draw of 12 normals per sample from the same generator (accelerometer noise, gyro
    noise, gyro and accelerometer bias walks), after the turn-on biases (gyro, then
    accelerometer). Bias steps (faults) add from their start on, summed when due together."""
    c = ImuConfig()
    steps = [ImuBiasStep(0.4, (0.5, 0.0, -0.2)), ImuBiasStep(0.4, (0.1, 0.0, 0.0), (0.0, 0.0, 0.02)),
             ImuBiasStep(0.2, gyro_rad_s=(0.01, 0.0, 0.0))]
    imu = Imu(c, np.random.default_rng(9), steps)
    rng = np.random.default_rng(9)
    gyro_bias = math.radians(c.gyro_turn_on_bias_dps) * rng.standard_normal(3)
    accel_bias = c.accel_turn_on_bias_mg * 1e-3 * 9.80665 * rng.standard_normal(3)
    # White noise per sample: density * sqrt(rate), from the datasheet's units.
    accel_std = c.accel_noise_density_ug_rthz * 1e-6 * 9.80665 * math.sqrt(c.rate_hz)
    gyro_std = math.radians(c.gyro_noise_density_mdps_rthz * 1e-3) * math.sqrt(c.rate_hz)
    dt = 1.0 / c.rate_hz
    n = 3 * IMU_BLOCK  # several blocks
    for k in range(n):
        t = k * dt
        s = imu.sample(_m(t))
        w = rng.standard_normal(12)
        if k > 0:
            gyro_bias = gyro_bias + c.gyro_bias_random_walk_rad_s_rts * math.sqrt(dt) * w[6:9]
            accel_bias = accel_bias + c.accel_bias_random_walk_m_s2_rts * math.sqrt(dt) * w[9:12]
        for step in steps:
            if t - dt < step.start_s <= t:
                accel_bias = accel_bias + step.accel_m_s2
                gyro_bias = gyro_bias + step.gyro_rad_s
        # Tolerance: rounding of the sums' order only (the values are ~10 m/s^2, ~0.2 rad/s).
        np.testing.assert_allclose(s.accel_body_m_s2, TRUE_F + accel_bias + accel_std * w[0:3],
                                   rtol=0, atol=1e-13)
        np.testing.assert_allclose(s.gyro_body_rad_s, TRUE_W + gyro_bias + gyro_std * w[3:6],
                                   rtol=0, atol=1e-14)
    np.testing.assert_allclose(imu.rec[0].accel_bias_m_s2, accel_bias, rtol=0, atol=1e-13)
    assert imu.rec[0].next_bias_step == imu.rec[0].n_bias_steps == 3  # every step applied
    with pytest.raises(ValueError, match="at most"):
        Imu(c, np.random.default_rng(0), [ImuBiasStep(1.0)] * (MAX_IMU_BIAS_STEPS + 1))


def test_gps_fixes_follow_the_error_model_on_the_generators_stream():
    """The receiver's noise is drawn in blocks; the fixes are those of its error model with
    the draws taken fix by fix from the same generator: the Gauss-Markov error's
    stationary start (3 normals, at construction), then per fix the Gauss-Markov step
    ``phi b + sigma sqrt(1 - phi^2) w`` (3, not at the first fix), the white position noise
    (3) and the velocity noise (3). Over several blocks, through a jump (added to the
    error while it lasts) and an outage (no fix, the error processes run on)."""
    c = replace(GpsConfig(), outage_start_s=20.0, outage_end_s=30.0)  # 50 fixes at 5 Hz
    jump = GpsJump(5.0, 15.0, (30.0, -4.0, 2.0))
    gps = Gps(c, ENU, np.random.default_rng(11), [jump])
    rng = np.random.default_rng(11)
    gm_std = np.array([c.pos_gm_std_h_m, c.pos_gm_std_h_m, c.pos_gm_std_v_m])
    white_std = np.array([c.pos_white_std_h_m, c.pos_white_std_h_m, c.pos_white_std_v_m])
    vel_std = np.array([c.vel_std_h_m_s, c.vel_std_h_m_s, c.vel_std_v_m_s])
    gm = gm_std * rng.standard_normal(3)
    dt = 1.0 / c.rate_hz
    phi = math.exp(-dt / c.pos_gm_tau_s)
    n = 3 * GPS_NOISE_BLOCK_FIXES + 5  # several blocks, not a whole number of them (39.2 s)
    taken = 0
    for k in range(n):
        t = k * dt
        fix = gps.take(_m(t))
        if k > 0:
            gm = phi * gm + gm_std * math.sqrt(1.0 - phi * phi) * rng.standard_normal(3)
        err = gm + white_std * rng.standard_normal(3)
        vel = TRUE_VEL + vel_std * rng.standard_normal(3)
        if jump.start_s <= t < jump.end_s:
            err = err + np.array(jump.offset_enu_m)
        # Tolerance: the same float64 operations; 1e-12 m covers a reordering of the sums.
        np.testing.assert_allclose(gps.last_error_enu_m, err, rtol=0, atol=1e-12)
        if c.outage_start_s <= t < c.outage_end_s:
            assert fix is None
            continue
        taken += 1
        np.testing.assert_allclose(fix.vel_enu_m_s, vel, rtol=0, atol=1e-12)
        # Through longitude, latitude and height and back: pyproj's round trip, well under 1 um.
        np.testing.assert_allclose(ENU.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m), TRUE_POS + err, rtol=0, atol=1e-6)
        while gps.deliver(fix.arrival_s) is not None:  # the queue emptied: it holds a few fixes only
            pass
    assert taken == n - round((c.outage_end_s - c.outage_start_s) * c.rate_hz)
    with pytest.raises(ValueError, match="at most"):
        Gps(c, ENU, np.random.default_rng(0), [jump] * (MAX_GPS_JUMPS + 1))


def test_gps_fixes_arrive_after_the_latency_in_order_and_none_in_the_outage():
    """At 10 Hz with a 0.25 s latency (2.5 periods: two or three fixes in flight) and an
    outage over [1, 1.5) s, on a 500 Hz physics clock: each fix is delivered at the first
    step at or after time of validity + latency, in order; the ones valid in the outage
    never; the queue holds them across the hand-over to compiled code (gps_next)."""
    c = replace(GpsConfig.ideal(rate_hz=10.0, latency_s=0.25), outage_start_s=1.0, outage_end_s=1.5)
    gps = Gps(c, ENU, np.random.default_rng(0))
    dt = 0.002
    delivered = []
    for k in range(int(3.0 / dt)):
        t = k * dt
        gps.take(_m(t))
        assert gps.rec[0].tail - gps.rec[0].head <= 3  # in flight
        if k % 2:  # every other step the compiled loop delivers (gps_next), Python hands on after
            if gps_next(gps.rec, t) >= 0:
                assert not gps_pending_due(gps.rec, t)
        while (fix := gps.deliver(t)) is not None:
            delivered.append((t, fix))
    valid = [round(f.time_s, 9) for _, f in delivered]
    expected = [round(0.1 * i, 9) for i in range(28) if not 1.0 <= round(0.1 * i, 9) < 1.5]  # taken by 2.75 s
    assert valid == expected
    for t, f in delivered:
        assert f.arrival_s == pytest.approx(f.time_s + 0.25, abs=1e-12)
        assert f.arrival_s - 1e-9 <= t < f.arrival_s + dt  # the first step at or after the arrival
        np.testing.assert_allclose(ENU.to_enu(f.lon_deg, f.lat_deg, f.h_m), TRUE_POS, atol=1e-6)


def test_the_gps_queue_refuses_more_fixes_in_flight_than_it_holds():
    gps = Gps(GpsConfig.ideal(rate_hz=10.0, latency_s=100.0), ENU, np.random.default_rng(0))
    for k in range(GPS_QUEUE_CAPACITY):
        assert gps.take(_m(0.1 * k)) is not None
    with pytest.raises(RuntimeError, match="in flight"):
        gps.take(_m(0.1 * GPS_QUEUE_CAPACITY))
