"""The sensors' compiled functions (sim/plant/sensors.py) against themselves uncompiled.

Every per-sample function runs compiled and as its ``.py_func`` (with the functions it
calls swapped for theirs too, so that nothing of the second run is compiled) on the
same seeded inputs and records: the outputs and the whole records must agree to the
bit. The models' physics (noise levels, delivery times) is tested through the classes in
tests/test_sensors.py.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import replace

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import sim.plant.sensors as sensors
from planner.geodesy import LocalENU
from sim.plant.faults import GpsJump, ImuBiasStep
from sim.plant.sensors import BaroConfig, Barometer, Gps, GpsConfig, Imu, ImuConfig, MagConfig, Magnetometer

PHYSICS_DT_S = 0.002  # 500 Hz: the IMU (250 Hz) is due every other step
ENU = LocalENU(114.3, 34.8, 75.0)


@contextlib.contextmanager
def uncompiled():
    """Every compiled function of sim.plant.sensors replaced by its Python function (for calls
    made from Python; the compiled ones keep what they compiled in)."""
    saved = {k: v for k, v in vars(sensors).items() if isinstance(v, CPUDispatcher)}
    try:
        for name, fn in saved.items():
            setattr(sensors, name, fn.py_func)
        yield
    finally:
        for name, fn in saved.items():
            setattr(sensors, name, fn)


def _fill_noise(records, rng):
    """The same next block of draws into each record of one sensor (what draw_noise does)."""
    block = rng.standard_normal(records[0][0].noise.shape)
    for rec in records:
        rec[0].noise[:] = block
        rec[0].noise_next = 0


def _bits(x):
    """An output as exact, comparable values: floats as their hex form (every bit, NaN too)."""
    if isinstance(x, (tuple, list)):
        return [_bits(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    return float(x).hex()


def _assert_same_record(a, b):
    assert a.tobytes() == b.tobytes()  # NaN included, bit for bit


def _run_twice(make_rec, step, n_steps, seed):
    """Step a record ``n_steps`` times compiled, and a copy uncompiled, on the same inputs;
    the outputs of each step and the records must be equal to the bit."""
    compiled_rec = make_rec()
    python_rec = compiled_rec.copy()
    outputs = {}
    for name, rec, ctx in (("compiled", compiled_rec, contextlib.nullcontext), ("python", python_rec, uncompiled)):
        inputs, noise = np.random.default_rng(seed), np.random.default_rng(seed + 1)
        out = []
        with ctx():
            for k in range(n_steps):
                t = k * PHYSICS_DT_S
                if "noise" in rec.dtype.names and not sensors.has_noise(rec) and sensors.schedule_is_due(rec, t):
                    _fill_noise([rec], noise)
                out.append(step(rec, t, inputs))
        outputs[name] = out
    _assert_same_record(compiled_rec, python_rec)
    assert len(outputs["compiled"]) == n_steps
    for c, p in zip(outputs["compiled"], outputs["python"]):
        assert _bits(c) == _bits(p)
    return compiled_rec, outputs["compiled"]


@pytest.mark.parametrize("config", [ImuConfig(), ImuConfig(rate_hz=300.0), ImuConfig.ideal()],
                         ids=["default", "300Hz-off-grid", "ideal"])
def test_imu_sample_compiled_equals_uncompiled(config):
    # Two bias steps due at the same time (summed), one later.
    steps = [ImuBiasStep(1.0, (0.1, 0.0, -0.2), (0.0, 0.01, 0.0)), ImuBiasStep(1.0, (0.2, 0.0, 0.0), (0.0, 0.0, 0.02)),
             ImuBiasStep(2.5, gyro_rad_s=(0.03, 0.0, 0.0)), ImuBiasStep(0.05, (0.5, 0.0, 0.0))]

    def step(rec, t, rng):
        f, w = rng.normal(0.0, 3.0, 3) + (0.0, 0.0, 9.8), rng.normal(0.0, 1.0, 3)
        accel, gyro = np.full(3, np.nan), np.full(3, np.nan)
        taken = sensors.imu_sample(rec, t, f, w, accel, gyro)
        return taken, accel.tolist(), gyro.tolist()

    # 6 s: more than one noise block (IMU_BLOCK samples) at 250 Hz and 300 Hz.
    rec, out = _run_twice(lambda: Imu(config, np.random.default_rng(7), steps).rec, step, 3000, seed=3)
    taken = sum(o[0] for o in out)
    assert taken == pytest.approx(6.0 * config.rate_hz, abs=1) and taken > sensors.IMU_BLOCK
    assert rec[0].next_bias_step == rec[0].n_bias_steps == 4  # every step applied


@pytest.mark.parametrize("rate_hz", [50.0, 75.0])
def test_magnetometer_and_barometer_compiled_equal_uncompiled(rate_hz):
    def mag_step(rec, t, rng):
        out = np.full(3, np.nan)
        return sensors.mag_sample(rec, t, rng.normal(0.0, 3e-5, 3), out), out.tolist()

    def baro_step(rec, t, rng):
        return sensors.baro_sample(rec, t, float(rng.uniform(0.0, 50.0)))

    # 20 s: several noise blocks.
    mag, out = _run_twice(lambda: Magnetometer(MagConfig(rate_hz=rate_hz), np.random.default_rng(11)).rec,
                          mag_step, 10000, seed=4)
    assert sum(o[0] for o in out) == pytest.approx(20.0 * rate_hz, abs=1)
    baro, out = _run_twice(lambda: Barometer(BaroConfig(rate_hz=rate_hz), np.random.default_rng(12)).rec,
                           baro_step, 10000, seed=5)
    assert sum(not math.isnan(a) for a in out) == pytest.approx(20.0 * rate_hz, abs=1)
    assert baro[0].drift_m != 0.0


def test_schedule_and_gps_queue_compiled_equal_uncompiled():
    """The schedule (taken, due, next due) and the queue (due, next) on a receiver whose
    fixes are queued with random latencies, some zero."""

    def make():
        gps = Gps(GpsConfig(rate_hz=7.0), ENU, np.random.default_rng(1)).rec
        return gps

    def step(rec, t, rng):
        due, next_due = sensors.schedule_is_due(rec, t), sensors.schedule_next_due_s(rec)
        dt = sensors.schedule_take(rec, t)
        if dt >= 0.0:  # queue a fix as Gps.take does, with a latency of 0 to 0.4 s
            r = rec[0]
            r.fixes[r.tail % sensors.GPS_QUEUE_CAPACITY].arrival_s = t + float(rng.choice([0.0, rng.uniform(0.0, 0.4)]))
            r.tail += 1
        return due, next_due, dt, sensors.gps_pending_due(rec, t), sensors.gps_next(rec, t)

    rec, out = _run_twice(make, step, 3000, seed=6)
    assert sum(o[2] >= 0.0 for o in out) == pytest.approx(6.0 * 7.0, abs=1)
    assert sum(o[4] >= 0 for o in out) >= 6.0 * 7.0 - 3  # all but the last few delivered


def test_gps_receiver_compiled_equals_uncompiled():
    """The receiver's error model (gps_take) and its delivery to compiled callers
    (gps_deliver), through a jump, an outage and several top-ups of its stream: two
    receivers from the same seed, one stepped compiled, one uncompiled, their records and
    outputs equal to the bit."""
    config = replace(GpsConfig(rate_hz=10.0, latency_s=0.15), outage_start_s=8.0, outage_end_s=11.0)
    jumps = [GpsJump(3.0, 6.0, (12.0, -3.0, 1.0)), GpsJump(5.0, 9.0, (0.5, 0.5, -2.0))]
    outputs = {}
    for name, ctx in (("compiled", contextlib.nullcontext), ("python", uncompiled)):
        gps = Gps(config, ENU, np.random.default_rng(21), jumps)
        inputs = np.random.default_rng(22)
        out = []
        with ctx():
            for k in range(10000):  # 20 s: 200 fixes, three top-ups of the stream
                t = k * PHYSICS_DT_S
                if not sensors.gps_has_noise(gps.rec) and sensors.schedule_is_due(gps.rec, t):
                    gps.draw_noise()
                p, v = inputs.uniform(-500.0, 500.0, 3).tolist(), inputs.normal(0.0, 5.0, 3).tolist()
                out.append((sensors.gps_take(gps.rec, t, *p, *v), sensors.gps_deliver(gps.rec, t)))
        outputs[name] = (gps.rec, out)
    (compiled_rec, compiled_out), (python_rec, python_out) = outputs["compiled"], outputs["python"]
    _assert_same_record(compiled_rec, python_rec)
    assert _bits(compiled_out) == _bits(python_out)
    taken = [row for row, _ in compiled_out if row >= 0]
    in_outage = sum(row == sensors.GPS_IN_OUTAGE for row, _ in compiled_out)
    assert in_outage == 30 and len(taken) == 200 - 30  # 3 s of 10 Hz fixes in the outage
    # Each delivered once, but the last (valid at 19.9 s, due at 20.05 s, after the run).
    assert sum(row >= 0 for _, row in compiled_out) == len(taken) - 1
