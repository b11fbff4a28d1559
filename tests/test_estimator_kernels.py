"""The estimator's compiled functions against the same functions uncompiled, bit for bit.

One implementation serves both worlds: sim/estimation/attitude_filter.py, sim/estimation/position_filter.py and
sim/estimation/estimator.py are numba functions over named records, held by the classes. Here each
module's functions are driven on the records of its classes on seeded inputs twice: compiled (in
this process) and uncompiled (``NUMBA_DISABLE_JIT=1``, in a subprocess that runs this file
as a script); every output and the whole final state (records and ring buffers, byte for
byte) must be equal.

The estimator's stream is synthetic and kinematically consistent (no MuJoCo flight),
from t = 0 (the alignment included): a manoeuvre whose vertical accelerations of up to
3.2 m/s^2 take ``|f|`` well outside the accelerometer's gate, rotations about all axes,
magnetometer (between IMU samples: steps with nothing new to publish) and barometer at
50 Hz, GPS at 5 Hz delivered 0.11 s after its time of validity (so every fix is replayed
into the history), a 3.6 s GPS outage (more than two tilt windows: the tilt aiding stops
and restarts), a velocity glitch (a tilt window beyond ``MAX_ERROR_RAD``, rejected) and
one fix delivered 0.8 s late (older than the 0.5 s history: dropped). The clock is kept
as MuJoCo keeps it, ``t += dt``.

Tolerances: none. Both worlds run the same float64 operations in the same order, with no
BLAS or LAPACK, no fused multiply-adds but the alignment's explicit ones (which Python
computes exactly and the processor rounds once, the same), the same correctly rounded
square roots and C library ``sin``/``cos``/``pow``, and CPython's ``hypot``
(``core.pymath.hypot2``).
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.jit import njit_cached

from core.rotations import cross, quat_from_rotvec, quat_multiply, quat_to_rotmat, rotate, rotation_rows
from planner.geodesy import LocalENU
from sim.estimation.attitude_filter import (AttitudeFilterConfig, GpsTiltAiding, MahonyFilter, mahony_initialise,
                                            mahony_update, tilt_add_fix, tilt_add_imu, tilt_rate, triad_quat)
from controllers.cascade import ESTIMATE_DTYPE
from sim.estimation.estimator import NavigationEstimator, est_propagate, est_publish
from sim.flight import estimator_config
from sim.estimation import BufferOverflowError
from sim.estimation.position_filter import (UNCACHED, PositionFilter, PositionFilterConfig, kf_initialise, kf_predict,
                                            kf_update_baro, kf_update_gps)
from sim.plant.sensors import BaroSample, GpsFix, ImuSample, MagSample, SensorConfig, SensorReadings
from sim.plant.vehicle import VehicleParams, load_model

ROOT = Path(__file__).resolve().parents[1]
ENU = LocalENU(114.3194, 34.8249, 75.0)  # home: Kaifeng
PARAMS = VehicleParams.from_model(load_model())
DT = PARAMS.timestep_s  # physics step, 0.002 s
MAX_RATE_HZ = 1.0 / DT  # 500 Hz: what the flight passes (NavigationEstimator.for_vehicle)
IMU_EVERY, MAG_EVERY, BARO_EVERY, GPS_EVERY = 2, 10, 10, 100  # 250, 50, 50, 5 Hz
GPS_LATENCY_STEPS = 55  # 0.11 s
T_MOVE = 1.5  # stationary before (the alignment takes the first second)
DURATION_S = 40.0
OUTAGE_S = (20.0, 23.6)  # no fix valid in [start, end): 3.6 s, more than two tilt windows
GLITCH_FIX_S = 12.0  # this fix's velocity is off by 3 m/s: its tilt window is rejected
STALE_FIX_S, STALE_DELAY_STEPS = 30.0, 400  # delivered 0.8 s late: older than the history


def _truth(t):
    """Position, velocity, acceleration (ENU) and body rate of the synthetic manoeuvre."""
    s = max(t - T_MOVE, 0.0)
    amp = np.array([8.0, 5.0, 4.0])  # m
    w = np.array([0.5, 0.35, 0.9])  # rad/s
    p = amp * (1.0 - np.cos(w * s))
    v = amp * w * np.sin(w * s)
    a = amp * w * w * np.cos(w * s) if s > 0.0 else np.zeros(3)
    omega = np.array([0.5 * math.sin(0.9 * s), 0.4 * math.sin(0.7 * s), 0.3 * math.sin(0.25 * s)])
    return p, v, a, omega


def _stream(seed=7, duration_s=DURATION_S):
    """The readings of every physics step, as the sensors would deliver them."""
    rng = np.random.default_rng(seed)
    g = PARAMS.gravity_m_s2
    lever = PARAMS.gps_pos_body_m
    m_ref = PARAMS.mag_field_enu_tesla
    gyro_bias = np.array([0.010, -0.008, 0.005])  # rad/s, removed by the alignment
    accel_bias = np.array([0.03, -0.02, 0.05])  # m/s^2
    q = quat_from_rotvec([0.0, 0.0, 0.3])  # initial yaw 0.3 rad
    n_steps = int(round(duration_s / DT))
    # The physics clock as MuJoCo keeps it, t += DT per step (not n DT): the tilt windows
    # between fixes are then not exactly their nominal length, as in a flight.
    clock = [0.0]
    for _ in range(n_steps + GPS_LATENCY_STEPS + STALE_DELAY_STEPS):
        clock.append(clock[-1] + DT)
    fixes = []  # (step valid, step delivered, antenna ENU, velocity)
    steps = []
    for n in range(n_steps + 1):
        t = clock[n]
        p, v, a, omega = _truth(t)
        R = quat_to_rotmat(q)
        imu = mag = baro = None
        if n % IMU_EVERY == 0:
            accel = R.T @ (a + np.array([0.0, 0.0, g])) + accel_bias + 0.02 * rng.standard_normal(3)
            gyro = omega + gyro_bias + 2e-3 * rng.standard_normal(3)
            imu = ImuSample(t, accel, gyro)
        if n % MAG_EVERY == MAG_EVERY // 2:  # between IMU samples: steps with the magnetometer alone
            mag = MagSample(t, R.T @ m_ref + 2e-7 * rng.standard_normal(3))
        if n % BARO_EVERY == 0:
            baro = BaroSample(t, float(p[2] + 0.1 * rng.standard_normal()))
        if n % GPS_EVERY == 0 and not OUTAGE_S[0] <= t < OUTAGE_S[1]:
            ant = p + R @ lever + 0.5 * rng.standard_normal(3)
            vel = v + R @ cross(omega, lever) + 0.05 * rng.standard_normal(3)
            if n == round(GLITCH_FIX_S / DT):
                vel = vel + np.array([3.0, 0.0, 0.0])
            delay = STALE_DELAY_STEPS if n == round(STALE_FIX_S / DT) else GPS_LATENCY_STEPS
            fixes.append((n, n + delay, ant, vel))
        steps.append((t, imu, mag, baro))
        # Truth attitude to the next step: the rate at the midpoint.
        q = quat_multiply(q, quat_from_rotvec(_truth(t + 0.5 * DT)[3] * DT))
        q = q / np.linalg.norm(q)
    geo = ENU.to_geodetic(np.array([f[2] for f in fixes]))
    delivered = {}
    for (n_valid, n_deliver, _, vel), (lon, lat, h) in zip(fixes, geo):
        assert n_deliver not in delivered  # at most one fix per physics step
        delivered[n_deliver] = GpsFix(clock[n_valid], clock[n_deliver], float(lon), float(lat), float(h), vel)
    return [
        SensorReadings(t, imu=imu, mag=mag, gps=delivered.get(n), baro=baro)
        for n, (t, imu, mag, baro) in enumerate(steps)
    ]


STREAM = _stream()


def _bytes(*arrays):
    """The arrays' raw bytes (records with their padding, NaNs by bit pattern), as uint8."""
    return np.concatenate([np.frombuffer(a.tobytes(), np.uint8) for a in arrays])


# -- the drivers: each runs one module's functions on its classes' records ----------------


def _drive_position():
    """sim.estimation.position_filter: predictions (the first 100 IMU periods distinct: the
    transition cache fills and is passed), barometer, fixes 0.11 s late (replayed), one
    0.8 s late (dropped), a 4 s outage, a 30 m jump of the fixes from 18 s (rejected by
    the gate, then reset to after 2 x 2 s) and a barometer glitch (rejected)."""
    rng = np.random.default_rng(11)
    pf = PositionFilter(PositionFilterConfig(reset_timeout_s=2.0), max_rate_hz=MAX_RATE_HZ)
    r, history = pf.record[0], pf.history
    kf_initialise(r, history, 0.0, 10.0, -5.0, 20.0, 0.5, 0.0, -0.1)
    t, pending = 0.0, []
    xs, Ps, slots = [], [], []
    for n in range(1, 6001):  # 24 s at 250 Hz
        t += 0.004 + (1e-6 * n if n <= 100 else 0.0)
        a = np.array([0.3 * math.sin(0.2 * t), 0.2 * math.cos(0.3 * t), 0.1]) + 0.05 * rng.standard_normal(3)
        kf_predict(r, history, t, *a)
        slots.append(int(pf.current))
        if n % 5 == 0:
            kf_update_baro(r, history, t, 20.0 + 0.1 * rng.standard_normal() + (5.0 if n == 1000 else 0.0))
        if n % 50 == 0 and not 2000 <= n < 3000:
            z = np.concatenate([[10.0, -5.0, 20.0] + 2.0 * rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
            z[0] += 30.0 if n >= 4500 else 0.0
            pending.append((t + (0.8 if n == 4000 else 0.11), t, z))
            pending.sort(key=lambda p: p[0])
        while pending and pending[0][0] <= t + 1e-9:
            _, t_valid, z = pending.pop(0)
            kf_update_gps(r, history, t_valid, *z)
        xs.append(pf.x)
        Ps.append(pf.P)
    assert pf.gps_resets >= 1 and pf.rejected_gps_pos_h >= 20 and pf.rejected_baro >= 1  # the driver drives them
    return dict(x=np.array(xs), P=np.array(Ps), slots=np.array(slots), dropped=np.array(pf.dropped_fixes),
                replayed=np.array(pf.replayed_fixes), resets=np.array(pf.gps_resets),
                rejected=np.array([pf.rejected_gps_pos_h, pf.rejected_gps_pos_v, pf.rejected_gps_vel, pf.rejected_baro]),
                state=_bytes(pf.record, pf.history))


def _drive_attitude():
    """sim.estimation.attitude_filter: the Mahony filter on random rates and specific forces (|f|
    inside and outside the gate, the magnetometer one sample in five), the GPS tilt
    aiding on velocities integrated from a 2 deg tilted specific force (windows accepted),
    one glitched (rejected), an outage (aiding off, then on); TRIAD on random vectors."""
    rng = np.random.default_rng(12)
    cfg = AttitudeFilterConfig()
    ref = PARAMS.mag_field_enu_tesla
    att = MahonyFilter(cfg, 9.81, ref)
    mahony_initialise(att.record[0], *quat_from_rotvec([0.1, -0.2, 0.3]), 0.01, -0.01, 0.005)
    aid = GpsTiltAiding(cfg, 9.81, max_rate_hz=MAX_RATE_HZ)
    ra, rt = att.record[0], aid.record[0]
    tilt = rotation_rows(*quat_from_rotvec([0.035, -0.02, 0.0]).tolist())
    t, dt, vel, vels = 0.0, 0.004, np.zeros(3), {}
    quats, biases, weights, rates = [], [], [], []
    for n in range(1, 5001):  # 20 s
        t += dt
        gyro = 0.3 * rng.standard_normal(3)
        accel = np.array([0.0, 0.0, 9.81]) + 1.2 * rng.standard_normal(3)
        mag = quat_to_rotmat(att.quat_wxyz).T @ ref + 2e-7 * rng.standard_normal(3) if n % 5 == 0 else None
        aided, *rate = tilt_rate(rt, t)
        mahony_update(ra, *gyro, *accel, mag is not None, *(np.zeros(3) if mag is None else mag), aided, *rate, dt)
        q = att.quat_wxyz
        f_world = np.array(rotate(rotation_rows(*q.tolist()), *accel.tolist()))
        tilt_add_imu(rt, aid.impulses, t, *f_world, dt)
        vel = vel + (np.array(rotate(tilt, *f_world.tolist())) - [0.0, 0.0, 9.81]) * dt
        vels[n] = vel
        if n % 50 == 0 and n > 25 and not 2500 <= n < 3500:  # valid 0.1 s ago, delivered now
            v = vels[n - 25] + 0.02 * rng.standard_normal(3) + ([3.0, 0.0, 0.0] if n == 1550 else 0.0)
            tilt_add_fix(rt, aid.impulses, t - 0.1, *v, t)
        quats.append(q)
        biases.append(att.gyro_bias_rad_s)
        weights.append(att.last_accel_weight)
        rates.append(np.array(rate) if aided else np.full(3, np.nan))
    triads = [triad_quat(*(9.81 * 250 * np.array([0.0, 0.0, 1.0]) + 50.0 * rng.standard_normal(3)),
                         *(250 * ref + 2e-6 * rng.standard_normal(3)), *ref) for _ in range(200)]
    return dict(quat=np.array(quats), bias=np.array(biases), weight=np.array(weights), rate=np.array(rates),
                triad=np.array(triads), accepted=np.array(aid.record.accepted[0]),
                rejected=np.array(aid.record.rejected[0]), state=_bytes(att.record, aid.record, aid.impulses))


def _drive_estimator():
    """sim.estimation.estimator: NavigationEstimator on the stream from t = 0 (alignment included)."""
    nav = NavigationEstimator.for_vehicle(PARAMS, ENU, estimator_config(SensorConfig()))
    published, weights, aided, aligned = [], [], [], []
    for r in STREAM:
        s = nav.update(r)
        published.append(np.concatenate([[s.time_s], s.pos_enu_m, s.vel_enu_m_s, s.quat_wxyz, s.omega_body_rad_s]))
        if r.imu is not None:
            weights.append(nav.att.last_accel_weight)
            aided.append(tilt_rate(nav.record.tilt[0], r.imu.time_s)[0])
            aligned.append(nav.aligned)
    k = nav.kernel
    tilt = k.nav.tilt[0]
    return dict(published=np.array(published), weight=np.array(weights), aided=np.array(aided),
                aligned=np.array(aligned), dropped=np.array(nav.kf.dropped_fixes),
                replayed=np.array(nav.kf.replayed_fixes), accepted=np.array(tilt.accepted),
                rejected=np.array(tilt.rejected), state=_bytes(k.nav, k.history, k.impulses))


DRIVERS = {"position_filter": _drive_position, "attitude_filter": _drive_attitude, "estimator": _drive_estimator}


@pytest.fixture(scope="module")
def uncompiled(tmp_path_factory):
    """The drivers' outputs with NUMBA_DISABLE_JIT=1 (this file run as a script)."""
    out = tmp_path_factory.mktemp("uncompiled") / "out.npz"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    subprocess.run([sys.executable, __file__, str(out)], env=env, cwd=ROOT, check=True, timeout=600)
    with np.load(out) as f:
        return {key: f[key] for key in f.files}


def _assert_same(name, compiled, uncompiled):
    for key, value in compiled.items():
        want = uncompiled[f"{name}/{key}"]
        assert value.shape == want.shape, key
        assert value.tobytes() == want.tobytes(), f"{name}: {key} differs between compiled and uncompiled"


def test_position_filter_compiled_and_uncompiled_agree_bit_for_bit(uncompiled):
    out = _drive_position()
    _assert_same("position_filter", out, uncompiled)
    # The branches were exercised: the transition cache filled by the first 64 periods,
    # the later ones built in the uncached slot; replayed and dropped fixes.
    assert list(out["slots"][:64]) == list(range(64)) and np.all(out["slots"][64:] == UNCACHED)
    # 120 fixes, 20 of them in the outage, the last one still on its way, one too late.
    assert out["dropped"] == 1 and out["replayed"] == 120 - 20 - 1 - 1
    np.testing.assert_array_equal(out["P"][-1], out["P"][-1].T)


def test_attitude_filter_compiled_and_uncompiled_agree_bit_for_bit(uncompiled):
    out = _drive_attitude()
    _assert_same("attitude_filter", out, uncompiled)
    # About one window a second, 16 s with fixes: the glitched one rejected.
    assert out["accepted"] >= 12 and out["rejected"] >= 1
    w = out["weight"]
    assert np.mean(w == 0.0) > 0.2 and np.mean(w > 0.5) > 0.2  # the gate shut and open
    none = np.isnan(out["rate"][:, 0])
    assert none[:20].all() and none[3000:3400].any() and not none[-100:].any()  # aiding off, on, off, on


def test_navigation_estimator_compiled_and_uncompiled_agree_bit_for_bit(uncompiled):
    out = _drive_estimator()
    _assert_same("estimator", out, uncompiled)
    # Aligned after the first second; the branches were exercised.
    aligned = out["aligned"]
    assert not aligned[:250].any() and aligned[250:].all()
    assert out["dropped"] == 1 and out["replayed"] > 100
    assert out["accepted"] > 20 and out["rejected"] >= 1
    w = out["weight"][aligned]
    assert np.mean(w == 0.0) > 0.3 and np.mean(w > 0.5) > 0.05  # the gate shut and open
    aided = out["aided"][aligned]
    first_off = np.argmin(aided[np.argmax(aided):]) + np.argmax(aided)
    assert aided.any() and not aided[first_off] and aided[first_off:].any()  # on, off in the outage, on again


@njit_cached()
def _fly_imu(k, times, gyros, accels, est_out):
    """What the fused flight loop does at each IMU sample, from compiled code."""
    for i in range(times.shape[0]):
        est_propagate(k, times[i], gyros[i], accels[i])
        est_publish(k, est_out[i:i + 1])


def test_est_functions_called_from_compiled_code_agree_with_the_class():
    """est_propagate and est_publish called from an njit loop (row views as inputs, as the
    fused loop passes them), from t = 0, give the same estimate as NavigationEstimator.update."""
    a = NavigationEstimator.for_vehicle(PARAMS, ENU, estimator_config(SensorConfig()))
    b = NavigationEstimator.for_vehicle(PARAMS, ENU, estimator_config(SensorConfig()))
    mag = MagSample(0.0, np.array([0.0, 2.2e-5, -4.0e-5]))
    a.update(SensorReadings(0.0, mag=mag))
    b.update(SensorReadings(0.0, mag=mag))
    imu = [r.imu for r in STREAM[:3000] if r.imu is not None]
    times = np.array([s.time_s for s in imu])
    gyros = np.array([s.gyro_body_rad_s for s in imu])
    accels = np.array([s.accel_body_m_s2 for s in imu])
    est = np.zeros(len(imu), ESTIMATE_DTYPE).view(np.recarray)
    _fly_imu(a.kernel, times, gyros, accels, est)
    for i, s in enumerate(imu):
        st = b.update(SensorReadings(s.time_s, imu=s))
        assert est.time_s[i] == st.time_s
        for name in ("pos_enu_m", "vel_enu_m_s", "quat_wxyz", "omega_body_rad_s"):
            np.testing.assert_array_equal(est[name][i], getattr(st, name))
    assert a.aligned and b.aligned
    np.testing.assert_array_equal(_bytes(*a.kernel), _bytes(*b.kernel))


def test_capacities_cover_the_horizons_at_the_physics_rate():
    """At 500 Hz: the history holds 3 entries (prediction, barometer, fix) per step of its
    0.5 s, the rewind point and an insertion; the impulses, one per step of 2 windows of
    1 s and the 0.5 s latency."""
    cfg = estimator_config(SensorConfig())
    assert PositionFilter(cfg.position, 500.0).capacity >= 3 * 0.5 * 500 + 2
    assert GpsTiltAiding(cfg.attitude, 9.81, 500.0).capacity >= (2 * 1.0 + 0.5) * 500


@pytest.mark.parametrize("max_rate_hz, buffer", [(20.0, "history"), (100.0, "impulse")])
def test_a_full_buffer_raises(max_rate_hz, buffer):
    """A max_rate_hz below the IMU rate: the history (20 Hz sizing) or the tilt aiding's
    impulses (100 Hz) fill up after the alignment, and the functions raise instead of
    dropping samples."""
    nav = NavigationEstimator(estimator_config(SensorConfig()), ENU, PARAMS.gravity_m_s2, PARAMS.mag_field_enu_tesla,
                              PARAMS.gps_pos_body_m, max_rate_hz=max_rate_hz)
    with pytest.raises(BufferOverflowError, match=buffer):
        for r in STREAM[:3000]:
            nav.update(r)
    assert nav.aligned


if __name__ == "__main__":  # the uncompiled run (see the fixture `uncompiled`)
    np.savez(sys.argv[1], **{f"{name}/{key}": value for name, drive in DRIVERS.items()
                             for key, value in drive().items()})
