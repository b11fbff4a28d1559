"""The compiled sensors (sim.compiled.sensors) against the reference sim.sensors classes.

Both draw from the same generator stream in the same order and do the same scalar
operations, so the samples must be equal to the bit, not only close.
"""

import numpy as np
import pytest

from sim.compiled.sensors import FIX_POS, IMU_BLOCK, CompiledBarometer, CompiledImu, CompiledMagnetometer, GpsQueue, gps_next
from sim.faults import ImuBiasStep
from planner.geodesy import LocalENU
from sim.sensors import Barometer, BaroConfig, Gps, GpsConfig, Imu, ImuConfig, Magnetometer, MagConfig
from sim.state import Measurands

PHYSICS_DT_S = 0.002  # 500 Hz: the IMU (250 Hz) is due every other step


def _measurands(t: float, rng: np.random.Generator) -> Measurands:
    return Measurands(
        time_s=t, specific_force_body_m_s2=rng.normal(0.0, 3.0, 3) + (0.0, 0.0, 9.8),
        omega_body_rad_s=rng.normal(0.0, 1.0, 3), mag_body_tesla=rng.normal(0.0, 3e-5, 3),
        gps_pos_enu_m=np.zeros(3), gps_vel_enu_m_s=np.zeros(3), height_enu_m=float(rng.uniform(0.0, 50.0)),
    )


def _pair(config: ImuConfig, steps: list[ImuBiasStep], warmup: int) -> tuple[Imu, CompiledImu, float, np.random.Generator]:
    """A reference IMU and a twin sampled ``warmup`` physics steps, the twin taken over."""
    reference, twin = Imu(config, np.random.default_rng(7)), Imu(config, np.random.default_rng(7))
    reference.bias_steps, twin.bias_steps = list(steps), list(steps)
    truth = np.random.default_rng(3)
    t = 0.0
    for _ in range(warmup):
        m = _measurands(t, truth)
        reference.sample(m)
        twin.sample(m)
        t += PHYSICS_DT_S
    return reference, CompiledImu(twin), t, truth


@pytest.mark.parametrize("config", [ImuConfig(), ImuConfig(rate_hz=300.0), ImuConfig.ideal()],
                         ids=["default", "300Hz-off-grid", "ideal"])
def test_samples_equal_the_reference_bit_for_bit(config: ImuConfig) -> None:
    # Two bias steps due at the same time (summed), one later; the first during the warm-up.
    steps = [ImuBiasStep(0.05, (0.5, 0.0, 0.0)), ImuBiasStep(1.0, (0.1, 0.0, -0.2), (0.0, 0.01, 0.0)),
             ImuBiasStep(1.0, (0.2, 0.0, 0.0), (0.0, 0.0, 0.02)), ImuBiasStep(2.5, gyro_rad_s=(0.03, 0.0, 0.0))]
    reference, compiled, t, truth = _pair(config, steps, warmup=51)
    taken = 0
    for _ in range(3000):  # 6 s: more than one noise block (IMU_BLOCK samples)
        m = _measurands(t, truth)
        due = compiled.is_due(t)
        sample = reference.sample(m)
        assert compiled.sample(t, m.specific_force_body_m_s2, m.omega_body_rad_s) is (sample is not None) is due
        if sample is not None:
            taken += 1
            np.testing.assert_array_equal(compiled.accel_body_m_s2, sample.accel_body_m_s2)
            np.testing.assert_array_equal(compiled.gyro_body_rad_s, sample.gyro_body_rad_s)
        t += PHYSICS_DT_S
    assert taken == pytest.approx(6.0 * config.rate_hz, abs=1) and taken > IMU_BLOCK
    np.testing.assert_array_equal(compiled.accel_bias_m_s2, reference.accel_bias_m_s2)
    np.testing.assert_array_equal(compiled.gyro_bias_rad_s, reference.gyro_bias_rad_s)
    assert reference.bias_steps == []  # every step applied, by both


def test_takeover_before_the_first_sample() -> None:
    reference, compiled, t, truth = _pair(ImuConfig(), [], warmup=0)
    m = _measurands(t, truth)
    assert compiled.is_due(t)  # the schedule starts at the first call, as the reference's
    sample = reference.sample(m)
    assert compiled.sample(t, m.specific_force_body_m_s2, m.omega_body_rad_s)
    np.testing.assert_array_equal(compiled.accel_body_m_s2, sample.accel_body_m_s2)


@pytest.mark.parametrize("rate_hz", [50.0, 75.0])
def test_magnetometer_and_barometer_equal_the_reference_bit_for_bit(rate_hz: float) -> None:
    ref_mag, twin_mag = (Magnetometer(MagConfig(rate_hz=rate_hz), np.random.default_rng(11)) for _ in range(2))
    ref_baro, twin_baro = (Barometer(BaroConfig(rate_hz=rate_hz), np.random.default_rng(12)) for _ in range(2))
    truth = np.random.default_rng(4)
    t = 0.0
    for _ in range(37):  # taken over mid-flight, after a few samples
        m = _measurands(t, truth)
        for sensor in (ref_mag, twin_mag, ref_baro, twin_baro):
            sensor.sample(m)
        t += PHYSICS_DT_S
    mag, baro = CompiledMagnetometer(twin_mag), CompiledBarometer(twin_baro)
    n_mag = n_baro = 0
    for _ in range(10000):  # 20 s: several noise blocks
        m = _measurands(t, truth)
        expected_mag, expected_baro = ref_mag.sample(m), ref_baro.sample(m)
        assert mag.is_due(t) is (expected_mag is not None)
        assert mag.sample(t, m.mag_body_tesla) is (expected_mag is not None)
        if expected_mag is not None:
            n_mag += 1
            np.testing.assert_array_equal(mag.mag_body_tesla, expected_mag.mag_body_tesla)
        alt = baro.sample(t, m.height_enu_m)
        assert (alt is None) is (expected_baro is None)
        if expected_baro is not None:
            n_baro += 1
            assert alt == expected_baro.alt_m
        t += PHYSICS_DT_S
    assert n_mag == n_baro == pytest.approx(20.0 * rate_hz, abs=1)
    assert baro.drift_m == ref_baro.drift_m != 0.0


def test_gps_queue_delivers_at_the_receivers_arrival_times() -> None:
    """The queue's rule is the receiver's pending_due: a fix arrives at the first step at
    or after its arrival time (within the schedule's slack), one per step, in order."""
    gps = Gps(GpsConfig(), LocalENU(114.3, 34.8, 75.0), np.random.default_rng(1))
    queue = GpsQueue(gps, capacity=2)
    queue.push(0.31, 0.2, np.array([1.0, 2.0, 3.0]), np.zeros(3))
    queue.push(0.31 + 1e-10, 0.2001, np.array([4.0, 5.0, 6.0]), np.ones(3))
    with pytest.raises(RuntimeError, match="in flight"):
        queue.push(0.5, 0.4, np.zeros(3), np.zeros(3))
    assert gps_next(queue.kernel, 0.31 - 2e-9) == -1  # early
    row = gps_next(queue.kernel, 0.31 - 0.5e-9)  # within the slack
    assert row >= 0 and queue.kernel[0][row, FIX_POS] == 1.0
    assert gps_next(queue.kernel, 0.31) >= 0 and len(queue) == 0
    assert gps_next(queue.kernel, 1.0) == -1
