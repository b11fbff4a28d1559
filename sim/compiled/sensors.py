"""The IMU, magnetometer and barometer of :mod:`sim.sensors`, compiled, and the queue of
GPS fixes waiting for delivery: what the compiled flight loop samples at the physics rate.

Each ``Compiled*`` class takes over a reference sensor mid-flight (its schedule, biases,
drift, pending bias steps) and draws from the same ``numpy.random.Generator``: in blocks
of several samples, from Python (a generator passed to compiled code costs ~8 us per
call), the same stream as the reference's draws per sample. The samples are therefore
those the reference would have produced: the same draws, in the same order, through the
same scalar operations. ``tests/test_compiled_sensors.py`` holds them to the reference.

The GPS receiver itself stays in Python (its fixes go through pyproj, 5 times a second);
the compiled loop only delivers its queued fixes to the estimator at their arrival time.

Kernel layout, for each sensor: ``(state, ..., noise)``, ``state`` a float64 array whose
first slots are the schedule (:class:`sim.sensors._Scheduled`), ``noise`` the block of
normal draws, one row per sample.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim.sensors import Barometer, Gps, Imu, Magnetometer, _Scheduled

# Slots of every sensor's state array: the schedule, then the noise block's cursor.
_T0 = 0  # time of the first sample, s (NaN before it)
_COUNT = 1  # samples taken; the next is due at t0 + count * period
_LAST = 2  # time of the last sample, s (NaN before it)
_PERIOD = 3  # s
_EPS = 4  # scheduling slack, s (sim.sensors._Scheduled._EPS_S)
_NOISE_NEXT = 5  # row of the noise block the next sample uses
_FIRST_OWN = 6  # a sensor's own slots start here
# IMU: biases, per-sample white noise, bias random walks, next bias step (faults).
_GYRO_BIAS = 6  # rad/s, 3 slots
_ACCEL_BIAS = 9  # m/s^2, 3 slots
_GYRO_STD = 12  # rad/s
_ACCEL_STD = 13  # m/s^2
_GYRO_RW = 14  # rad/s/sqrt(s)
_ACCEL_RW = 15  # m/s^2/sqrt(s)
_NEXT_STEP = 16  # index of the next bias step in the steps array
_IMU_SIZE = 17
# Columns of the IMU's bias-step array: start (s), accelerometer step (m/s^2, 3), gyro step (rad/s, 3).
_STEP_START, _STEP_ACCEL, _STEP_GYRO, _STEP_SIZE = 0, 1, 4, 7
# Magnetometer: white noise, T.
_MAG_STD = 6
_MAG_SIZE = 7
# Barometer: drift (m), drift random walk (m/sqrt(s)), white noise (m).
_BARO_DRIFT = 6
_BARO_RW = 7
_BARO_STD = 8
_BARO_SIZE = 9
# Normal draws per sample, in the reference's order. IMU: accelerometer noise (3), gyro
# noise (3), gyro bias walk (3), accelerometer bias walk (3); magnetometer: noise (3);
# barometer: drift walk, noise.
IMU_DRAWS, MAG_DRAWS, BARO_DRAWS = 12, 3, 2
# Samples drawn ahead per block (about 4 s at the default rates).
IMU_BLOCK, MAG_BLOCK, BARO_BLOCK = 1024, 256, 256


def _schedule(state: NDArray, sensor: _Scheduled) -> None:
    """Copy a reference sensor's schedule (its private fields, read once here)."""
    state[_T0] = math.nan if sensor._t0_s is None else sensor._t0_s
    state[_COUNT] = sensor._count
    state[_LAST] = math.nan if sensor._last_s is None else sensor._last_s
    state[_PERIOD] = sensor.period_s
    state[_EPS] = sensor._EPS_S


class _CompiledSensor:
    """A sensor's kernel ``(state, ..., noise)`` and its generator, with the noise drawn in blocks."""

    kernel: tuple
    rng: np.random.Generator

    def _init(self, sensor: _Scheduled, size: int, block: int, draws: int, *middle: NDArray) -> NDArray:
        state = np.zeros(size)
        _schedule(state, sensor)
        state[_NOISE_NEXT] = block  # empty: drawn before the first sample
        self.rng = sensor._rng
        self.kernel = (state, *middle, np.zeros((block, draws)))
        return state

    def is_due(self, time_s: float) -> bool:
        """Whether a sample is due at ``time_s`` (changes nothing)."""
        return schedule_is_due(self.kernel[0], time_s)

    def next_due_s(self) -> float:
        """As :meth:`sim.sensors._Scheduled.next_due_s`."""
        s = self.kernel[0]
        return -math.inf if math.isnan(s[_T0]) else s[_T0] + s[_COUNT] * s[_PERIOD] - s[_EPS]

    def draw_noise(self) -> None:
        """Draw the next block of noise from the generator, if the block is used up."""
        state, noise = self.kernel[0], self.kernel[-1]
        if state[_NOISE_NEXT] == noise.shape[0]:
            noise[:] = self.rng.standard_normal(noise.shape)
            state[_NOISE_NEXT] = 0.0


class CompiledImu(_CompiledSensor):
    """A reference :class:`sim.sensors.Imu`, taken over (only this one may be sampled after:
    they share the generator)."""

    def __init__(self, imu: Imu) -> None:
        c = imu.config
        steps = np.zeros((len(imu.bias_steps), _STEP_SIZE))
        for i, step in enumerate(imu.bias_steps):  # the steps not yet applied, sorted by start
            steps[i, _STEP_START] = step.start_s
            steps[i, _STEP_ACCEL:_STEP_ACCEL + 3] = step.accel_m_s2
            steps[i, _STEP_GYRO:_STEP_GYRO + 3] = step.gyro_rad_s
        s = self._init(imu, _IMU_SIZE, IMU_BLOCK, IMU_DRAWS, steps)
        s[_GYRO_BIAS:_GYRO_BIAS + 3] = imu.gyro_bias_rad_s
        s[_ACCEL_BIAS:_ACCEL_BIAS + 3] = imu.accel_bias_m_s2
        s[_GYRO_STD] = imu._gyro_std
        s[_ACCEL_STD] = imu._accel_std
        s[_GYRO_RW] = c.gyro_bias_random_walk_rad_s_rts
        s[_ACCEL_RW] = c.accel_bias_random_walk_m_s2_rts
        self.accel_body_m_s2 = np.zeros(3)
        self.gyro_body_rad_s = np.zeros(3)

    def sample(self, time_s: float, specific_force_body_m_s2: NDArray, omega_body_rad_s: NDArray) -> bool:
        """Take a sample if one is due: True and the sample in ``accel_body_m_s2`` and
        ``gyro_body_rad_s``, else False."""
        self.draw_noise()
        return imu_sample(self.kernel, time_s, specific_force_body_m_s2, omega_body_rad_s,
                          self.accel_body_m_s2, self.gyro_body_rad_s)

    @property
    def gyro_bias_rad_s(self) -> NDArray:
        """The true gyro bias now, rad/s, (3,)."""
        return self.kernel[0][_GYRO_BIAS:_GYRO_BIAS + 3].copy()

    @property
    def accel_bias_m_s2(self) -> NDArray:
        """The true accelerometer bias now, m/s^2, (3,)."""
        return self.kernel[0][_ACCEL_BIAS:_ACCEL_BIAS + 3].copy()


class CompiledMagnetometer(_CompiledSensor):
    """A reference :class:`sim.sensors.Magnetometer`, taken over."""

    def __init__(self, mag: Magnetometer) -> None:
        s = self._init(mag, _MAG_SIZE, MAG_BLOCK, MAG_DRAWS)
        s[_MAG_STD] = mag.config.noise_std_tesla
        self.mag_body_tesla = np.zeros(3)

    def sample(self, time_s: float, mag_body_tesla: NDArray) -> bool:
        """Take a sample if one is due: True and the sample in ``mag_body_tesla``."""
        self.draw_noise()
        return mag_sample(self.kernel, time_s, mag_body_tesla, self.mag_body_tesla)


class CompiledBarometer(_CompiledSensor):
    """A reference :class:`sim.sensors.Barometer`, taken over."""

    def __init__(self, baro: Barometer) -> None:
        s = self._init(baro, _BARO_SIZE, BARO_BLOCK, BARO_DRAWS)
        s[_BARO_DRIFT] = baro.drift_m
        s[_BARO_RW] = baro.config.drift_rw_m_rts
        s[_BARO_STD] = baro.config.noise_std_m

    def sample(self, time_s: float, height_m: float) -> float | None:
        """The altitude sample if one is due, m, else None."""
        self.draw_noise()
        alt = baro_sample(self.kernel, time_s, height_m)
        return None if math.isnan(alt) else alt

    @property
    def drift_m(self) -> float:
        """The barometer's drift now, m."""
        return float(self.kernel[0][_BARO_DRIFT])


# Columns of the GPS queue: arrival (s), time of validity (s), antenna ENU (m, 3), velocity ENU (m/s, 3).
FIX_ARRIVAL, FIX_VALID, FIX_POS, FIX_VEL, FIX_SIZE = 0, 1, 2, 5, 8
# Slots of its index array: next to deliver, next free (both grow; modulo the capacity).
_HEAD, _TAIL = 0, 1


class GpsQueue:
    """The fixes a reference :class:`sim.sensors.Gps` has taken and not yet delivered, for
    the compiled loop to deliver at their arrival (the receiver's ``pending_due`` rule).

    The fixes are given already converted to the antenna's ENU position (pyproj, in
    Python, when taken). ``capacity``: more fixes in flight at once is an error.
    """

    def __init__(self, gps: Gps, capacity: int = 64) -> None:
        self.kernel = (np.zeros((capacity, FIX_SIZE)), np.zeros(2, dtype=np.int64), np.array([gps._EPS_S]))

    def push(self, arrival_s: float, time_valid_s: float, antenna_enu_m: NDArray, vel_enu_m_s: NDArray) -> None:
        """Queue a fix (in order of arrival)."""
        fixes, index, _ = self.kernel
        if index[_TAIL] - index[_HEAD] == fixes.shape[0]:
            raise RuntimeError(f"GpsQueue: more than {fixes.shape[0]} fixes in flight")
        row = fixes[index[_TAIL] % fixes.shape[0]]
        row[FIX_ARRIVAL], row[FIX_VALID] = arrival_s, time_valid_s
        row[FIX_POS:FIX_POS + 3] = antenna_enu_m
        row[FIX_VEL:FIX_VEL + 3] = vel_enu_m_s
        index[_TAIL] += 1

    def __len__(self) -> int:
        index = self.kernel[1]
        return int(index[_TAIL] - index[_HEAD])


# -- kernels -------------------------------------------------------------------------


@njit(cache=True)
def schedule_is_due(s, time_s):
    """:meth:`sim.sensors._Scheduled.is_due` on a state array."""
    t0 = s[_T0]
    return math.isnan(t0) or time_s + s[_EPS] >= t0 + s[_COUNT] * s[_PERIOD]


@njit(cache=True)
def _schedule_take(s, time_s):
    """:meth:`sim.sensors._Scheduled._due`: dt since the previous sample (0 for the first),
    or -1 if no sample is due."""
    if math.isnan(s[_T0]):
        s[_T0] = time_s
    eps, period, t0 = s[_EPS], s[_PERIOD], s[_T0]
    if time_s + eps < t0 + s[_COUNT] * period:
        return -1.0
    dt = 0.0 if math.isnan(s[_LAST]) else time_s - s[_LAST]
    s[_LAST] = time_s
    # Catch up on the grid when the physics step does not divide the period.
    s[_COUNT] = max(s[_COUNT] + 1.0, math.floor((time_s + eps - t0) / period) + 1.0)
    return dt


@njit(cache=True)
def has_noise(k):
    """Whether a sensor's noise block holds another sample's draws."""
    return k[0][_NOISE_NEXT] < k[-1].shape[0]


@njit(cache=True)
def _noise_row(k):
    s, noise = k[0], k[-1]
    row = int(s[_NOISE_NEXT])
    if row >= noise.shape[0]:
        raise RuntimeError("the sensor's noise block is used up (draw_noise)")
    s[_NOISE_NEXT] = row + 1
    return noise[row]


@njit(cache=True)
def imu_sample(k, time_s, specific_force, omega, accel_out, gyro_out):
    """:meth:`sim.sensors.Imu.sample`: True and the sample written out if one is due."""
    s, steps, _ = k
    dt = _schedule_take(s, time_s)
    if dt < 0.0:
        return False
    w = _noise_row(k)
    a0, a1, a2 = w[0], w[1], w[2]
    g0, g1, g2 = w[3], w[4], w[5]
    wg0, wg1, wg2 = w[6], w[7], w[8]
    wa0, wa1, wa2 = w[9], w[10], w[11]
    if dt > 0.0:
        sq = math.sqrt(dt)
        kg = s[_GYRO_RW] * sq
        ka = s[_ACCEL_RW] * sq
        s[_GYRO_BIAS] += kg * wg0
        s[_GYRO_BIAS + 1] += kg * wg1
        s[_GYRO_BIAS + 2] += kg * wg2
        s[_ACCEL_BIAS] += ka * wa0
        s[_ACCEL_BIAS + 1] += ka * wa1
        s[_ACCEL_BIAS + 2] += ka * wa2
    # sim.faults.bias_steps_due: the steps due now, summed, added to the biases.
    i = int(s[_NEXT_STEP])
    if i < steps.shape[0] and steps[i, _STEP_START] <= time_s:
        da = np.zeros(3)
        dg = np.zeros(3)
        while i < steps.shape[0] and steps[i, _STEP_START] <= time_s:
            for j in range(3):
                da[j] += steps[i, _STEP_ACCEL + j]
                dg[j] += steps[i, _STEP_GYRO + j]
            i += 1
        s[_NEXT_STEP] = i
        for j in range(3):
            s[_ACCEL_BIAS + j] += da[j]
            s[_GYRO_BIAS + j] += dg[j]
    sa, sg = s[_ACCEL_STD], s[_GYRO_STD]
    accel_out[0] = (specific_force[0] + s[_ACCEL_BIAS]) + sa * a0
    accel_out[1] = (specific_force[1] + s[_ACCEL_BIAS + 1]) + sa * a1
    accel_out[2] = (specific_force[2] + s[_ACCEL_BIAS + 2]) + sa * a2
    gyro_out[0] = (omega[0] + s[_GYRO_BIAS]) + sg * g0
    gyro_out[1] = (omega[1] + s[_GYRO_BIAS + 1]) + sg * g1
    gyro_out[2] = (omega[2] + s[_GYRO_BIAS + 2]) + sg * g2
    return True


@njit(cache=True)
def mag_sample(k, time_s, mag_true, out):
    """:meth:`sim.sensors.Magnetometer.sample`: True and the sample written out if one is due."""
    if _schedule_take(k[0], time_s) < 0.0:
        return False
    w = _noise_row(k)
    std = k[0][_MAG_STD]
    for i in range(3):
        out[i] = mag_true[i] + std * w[i]
    return True


@njit(cache=True)
def baro_sample(k, time_s, height_m):
    """:meth:`sim.sensors.Barometer.sample`: the altitude, m, if one is due, else NaN."""
    s = k[0]
    dt = _schedule_take(s, time_s)
    if dt < 0.0:
        return math.nan
    w = _noise_row(k)
    s[_BARO_DRIFT] += s[_BARO_RW] * math.sqrt(dt) * w[0]
    return height_m + s[_BARO_DRIFT] + s[_BARO_STD] * w[1]


@njit(cache=True)
def gps_next(q, time_s):
    """The row of the next fix to deliver at ``time_s`` (removed from the queue), or -1."""
    fixes, index, eps = q
    if index[_HEAD] == index[_TAIL]:
        return -1
    row = index[_HEAD] % fixes.shape[0]
    if fixes[row, FIX_ARRIVAL] <= time_s + eps[0]:
        index[_HEAD] += 1
        return row
    return -1
