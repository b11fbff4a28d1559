"""The compiled estimator (sim/compiled/estimator.py) against its reference, NavigationEstimator.

A reference estimator is aligned on a synthetic stationary start, fed alone for two
seconds (so that its history, impulses, tilt window and transition cache are all in
use), then copied into the compiled one; both are fed the same seeded 40 s stream and
must publish the same estimate at every step.

The stream is synthetic and kinematically consistent (no MuJoCo flight): a manoeuvre
whose vertical accelerations of up to 3.2 m/s^2 take ``|f|`` well outside the
accelerometer's gate, rotations about all axes, magnetometer (between IMU samples:
steps with nothing to publish) and barometer at 50 Hz, GPS at 5 Hz delivered 0.11 s after its time of validity (so every fix is replayed into
the history), a 3.6 s GPS outage (more than two tilt windows: the tilt aiding stops and
restarts), a velocity glitch (a tilt window beyond ``MAX_ERROR_RAD``, rejected) and one
fix delivered 0.8 s late (older than the 0.5 s history: dropped).

Tolerances: none. Both sides run the same float64 operations in the same order, with no
BLAS or LAPACK (the prediction is row and column updates, the measurements are fused one
scalar at a time), no fused multiply-adds, and the same correctly rounded square roots
and C library ``sin``/``cos``: every published estimate, the filters' full states and
the history's posteriors must be equal bit for bit. (The one documented departure,
numba's ``round(dt, 9)``, needs a ``dt`` within an ulp of a half-nanosecond boundary,
which the stream's IMU periods are not.)
"""

import math
import time

import numpy as np
import pytest
from numba import njit

from planner.geodesy import LocalENU
from sim.compiled.estimator import (
    _KINDS,
    C_FQ_CUR,
    C_FQ_LEN,
    C_HIST_HEAD,
    C_IMP_HEAD,
    C_TILT_ACCEPTED,
    C_TILT_REJECTED,
    EST_OMEGA,
    EST_POS,
    EST_QUAT,
    EST_SIZE,
    EST_T,
    EST_VEL,
    FQ_CACHE_SIZE,
    FQ_UNCACHED,
    S_LAST_DT,
    S_RATE_UNTIL,
    BufferOverflowError,
    CompiledEstimator,
    est_propagate,
    est_publish,
    history_capacity,
    impulse_capacity,
)
from sim.estimator import NavigationEstimator
from sim.flight import estimator_config
from sim.rotations import cross3, quat_from_rotvec, quat_multiply, quat_to_rotmat
from sim.sensors import BaroSample, GpsFix, ImuSample, MagSample, SensorConfig, SensorReadings
from sim.vehicle import VehicleParams, load_model

ENU = LocalENU(114.3194, 34.8249, 75.0)  # home: Kaifeng
PARAMS = VehicleParams.from_model(load_model())
DT = PARAMS.timestep_s  # physics step, 0.002 s
MAX_RATE_HZ = 1.0 / DT  # 500 Hz: what the flight loop passes
IMU_EVERY, MAG_EVERY, BARO_EVERY, GPS_EVERY = 2, 10, 10, 100  # 250, 50, 50, 5 Hz
GPS_LATENCY_STEPS = 55  # 0.11 s
T_MOVE = 1.5  # stationary before (the alignment takes the first second)
T_COPY = 3.05  # the compiled copy starts here (a fix valid at 3.0 s is still to come)
DURATION_S = 40.0
OUTAGE_S = (20.0, 23.6)  # no fix valid in [start, end): 3.6 s, more than two tilt windows
GLITCH_FIX_S = 12.0  # this fix's velocity is off by 3 m/s: its tilt window is rejected
STALE_FIX_S, STALE_DELAY_STEPS = 30.0, 400  # delivered 0.8 s late: older than the history

# Bit for bit: see the module's docstring.
POS_TOL_M = 0.0
VEL_TOL_M_S = 0.0
QUAT_TOL = 0.0
OMEGA_TOL_RAD_S = 0.0


def _config():
    return estimator_config(SensorConfig())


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
            vel = v + R @ cross3(omega, lever) + 0.05 * rng.standard_normal(3)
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


def _reference():
    return NavigationEstimator.for_vehicle(PARAMS, ENU, _config())


def _aligned_reference(until_s=T_COPY):
    """A reference fed the stream up to ``until_s`` (aligned at 1 s), and where it stopped."""
    nav = _reference()
    i = 0
    while STREAM[i].time_s <= until_s + 1e-9:
        nav.update(STREAM[i])
        i += 1
    assert nav.aligned
    return nav, i


def _count_replays(nav):
    """Wrap the reference's update_gps to count the fixes it inserts into its history."""
    pos = nav.position
    original = pos.update_gps
    counts = {"replayed": 0}

    def update_gps(time_s, pos_enu_m, vel_enu_m_s):
        h = pos._history
        if time_s < h[-1].time_s and h[0].time_s <= time_s:
            counts["replayed"] += 1
        original(time_s, pos_enu_m, vel_enu_m_s)

    pos.update_gps = update_gps
    return counts


def _diff(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def _assert_same_filter_state(comp, nav):
    """The position filters' complete states are equal: state, covariance (exactly
    symmetric), history (times, kinds, posteriors), transition cache and current
    transition."""
    k, pos = comp.kernel, nav.position
    np.testing.assert_array_equal(k.x, pos.x)
    np.testing.assert_array_equal(k.P, pos.P)
    np.testing.assert_array_equal(k.P, k.P.T)
    np.testing.assert_array_equal(comp.pos_std_m, pos.pos_std_m)
    h = pos._history
    assert comp.history_len == len(h)
    slots = [(k.counts[C_HIST_HEAD] + i) % k.hist_t.shape[0] for i in range(len(h))]
    assert [k.hist_t[j] for j in slots] == [e.time_s for e in h]
    assert [_KINDS[e.kind] for e in h] == [k.hist_kind[j] for j in slots]
    for j, e in zip(slots, h):
        np.testing.assert_array_equal(k.hist_x[j], e.x)
        np.testing.assert_array_equal(k.hist_P[j], e.P)
    assert list(k.fq_key[:k.counts[C_FQ_LEN]]) == list(pos._fq_cache)
    assert k.scalars[S_LAST_DT] == pos._last_dt or (math.isnan(pos._last_dt) and math.isnan(k.scalars[S_LAST_DT]))
    tr, cur = pos._last_fq, k.counts[C_FQ_CUR]
    if tr is not None:
        assert list(k.fq_tr[cur]) == [tr.pos_vel, tr.pos_acc, tr.vel_acc]
        np.testing.assert_array_equal(k.fq_Q[cur], tr.Q)


def test_compiled_estimator_publishes_the_reference_estimate_at_every_step():
    nav, start = _aligned_reference()
    t0 = time.perf_counter()
    comp = CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    for name in ("time_s", "pos_enu_m", "vel_enu_m_s", "quat_wxyz", "omega_body_rad_s"):
        np.testing.assert_array_equal(getattr(comp.state, name), getattr(nav.state, name))
    replays = _count_replays(nav)
    worst = dict(pos=0.0, vel=0.0, quat=0.0, omega=0.0, bias=0.0, weight=0.0, rate=0.0)
    weights, rate_kinds = [], []
    published = 0
    for r in STREAM[start:]:
        nav.update(r)
        comp.update(r)
        e, c = nav.state, comp.state
        assert c.time_s == e.time_s
        worst["pos"] = max(worst["pos"], _diff(c.pos_enu_m, e.pos_enu_m))
        worst["vel"] = max(worst["vel"], _diff(c.vel_enu_m_s, e.vel_enu_m_s))
        worst["quat"] = max(worst["quat"], _diff(c.quat_wxyz, e.quat_wxyz))
        worst["omega"] = max(worst["omega"], _diff(c.omega_body_rad_s, e.omega_body_rad_s))
        published += r.imu is not None or r.gps is not None or r.baro is not None
        if r.imu is not None:
            worst["bias"] = max(worst["bias"], _diff(comp.gyro_bias_rad_s, nav.gyro_bias_rad_s))
            w = nav.attitude.last_accel_weight
            worst["weight"] = max(worst["weight"], abs(comp.last_accel_weight - w))
            weights.append(w)
            ref_rate = nav.tilt_aiding.correction_rate_world_rad_s(r.imu.time_s)
            comp_rate = comp.tilt_rate_world_rad_s(r.imu.time_s)
            assert (ref_rate is None) == (comp_rate is None)
            if ref_rate is None:
                rate_kinds.append("none")
            else:
                worst["rate"] = max(worst["rate"], _diff(comp_rate, ref_rate))
                rate_kinds.append("rate" if np.any(ref_rate != 0.0) else "zero")
    print(f"\ncompiled estimator vs reference over {published} publications "
          f"(first call compiled in {time.perf_counter() - t0:.1f} s incl. the run): "
          + ", ".join(f"{k} {v:.2e}" for k, v in worst.items()))

    assert worst["pos"] <= POS_TOL_M
    assert worst["vel"] <= VEL_TOL_M_S
    assert worst["quat"] <= QUAT_TOL
    assert worst["omega"] <= OMEGA_TOL_RAD_S
    assert worst["bias"] <= OMEGA_TOL_RAD_S
    assert worst["weight"] == 0.0
    assert worst["rate"] == 0.0

    # The filters' full states agree at the end too.
    _assert_same_filter_state(comp, nav)
    k = comp.kernel
    tilt = nav.tilt_aiding
    assert comp.impulses_len == len(tilt._impulses)
    assert k.imp_t[k.counts[C_IMP_HEAD]] == tilt._impulses[0][0]
    assert k.scalars[S_RATE_UNTIL] == tilt._rate_until_s
    np.testing.assert_array_equal(k.tilt_error, tilt.last_error_world_rad)

    # The branches were exercised, on both sides alike.
    assert comp.dropped_fixes == nav.position.dropped_fixes == 1
    assert comp.replayed_fixes == replays["replayed"] > 100
    assert k.counts[C_TILT_REJECTED] >= 1 and k.counts[C_TILT_ACCEPTED] > 20
    weights = np.array(weights)
    assert np.mean(weights == 0.0) > 0.3 and np.mean(weights > 0.5) > 0.05  # the gate shut and open
    # Tilt aiding: a rate, then none in the outage, then a rate again.
    first_none = rate_kinds.index("none")
    assert "rate" in rate_kinds[:first_none] and "zero" in rate_kinds[:first_none]
    assert "rate" in rate_kinds[first_none:]


def test_a_copy_made_at_the_alignment_instant_agrees_too():
    """Copied at the step that completes the alignment (no prediction yet, so no
    transition built, no impulses): the estimates agree for the next 3 s."""
    nav, start = _aligned_reference(until_s=1.0)
    assert nav.position._last_fq is None and not nav.tilt_aiding._impulses  # (init and a baro update)
    comp = CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    for r in STREAM[start:start + 1500]:
        nav.update(r)
        comp.update(r)
        e, c = nav.state, comp.state
        assert c.time_s == e.time_s
        assert _diff(c.pos_enu_m, e.pos_enu_m) <= POS_TOL_M
        assert _diff(c.vel_enu_m_s, e.vel_enu_m_s) <= VEL_TOL_M_S
        assert _diff(c.quat_wxyz, e.quat_wxyz) <= QUAT_TOL
        assert _diff(c.omega_body_rad_s, e.omega_body_rad_s) <= OMEGA_TOL_RAD_S
    _assert_same_filter_state(comp, nav)


def test_a_copy_with_a_full_transition_cache_agrees_too():
    """The reference's transition cache filled (64 distinct IMU periods) and one
    transition built past it, uncached: the copy takes both, and the next distinct
    period is built uncached on both sides alike."""
    nav, start = _aligned_reference()
    pos = nav.position
    a = np.array([0.01, -0.02, 0.03])
    t = pos.time_s
    for i in range(FQ_CACHE_SIZE - len(pos._fq_cache) + 1):
        t += 1e-6 * (i + 1)  # distinct dts (keys a microsecond apart), 2 ms in all
        pos.predict(t, a)
    assert len(pos._fq_cache) == FQ_CACHE_SIZE and pos._last_fq not in pos._fq_cache.values()
    comp = CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    assert comp.kernel.counts[C_FQ_CUR] == FQ_UNCACHED
    _assert_same_filter_state(comp, nav)
    while STREAM[start].imu is None or STREAM[start].imu.time_s <= t:
        start += 1
    slots = []
    for r in STREAM[start:start + 500]:  # the first period is a new one, then 0.004 s (cached)
        nav.update(r)
        comp.update(r)
        for name in ("pos_enu_m", "vel_enu_m_s", "quat_wxyz", "omega_body_rad_s"):
            np.testing.assert_array_equal(getattr(comp.state, name), getattr(nav.state, name))
        slots.append(int(comp.kernel.counts[C_FQ_CUR]))
    _assert_same_filter_state(comp, nav)
    assert slots[0] == FQ_UNCACHED and slots[-1] < FQ_CACHE_SIZE


@njit(cache=True)
def _fly_imu(k, times, gyros, accels, est_out):
    """What the fused flight loop does at each IMU sample, from compiled code."""
    for i in range(times.shape[0]):
        est_propagate(k, times[i], gyros[i], accels[i])
        est_publish(k, est_out[i])


def test_kernel_functions_called_from_compiled_code_agree_with_the_python_side():
    """The est_* functions called from an njit loop (row views as inputs, as the fused
    loop passes them) give the same estimate as CompiledEstimator.update."""
    nav, start = _aligned_reference()
    a = CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    b = CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    imu = [r.imu for r in STREAM[start:start + 1000] if r.imu is not None]
    times = np.array([s.time_s for s in imu])
    gyros = np.array([s.gyro_body_rad_s for s in imu])
    accels = np.array([s.accel_body_m_s2 for s in imu])
    est = np.zeros((len(imu), EST_SIZE))
    _fly_imu(a.kernel, times, gyros, accels, est)
    for i, s in enumerate(imu):
        b.update(SensorReadings(s.time_s, imu=s))
        st = b.state
        assert est[i, EST_T] == st.time_s
        np.testing.assert_array_equal(est[i, EST_POS:EST_POS + 3], st.pos_enu_m)
        np.testing.assert_array_equal(est[i, EST_VEL:EST_VEL + 3], st.vel_enu_m_s)
        np.testing.assert_array_equal(est[i, EST_QUAT:EST_QUAT + 4], st.quat_wxyz)
        np.testing.assert_array_equal(est[i, EST_OMEGA:EST_OMEGA + 3], st.omega_body_rad_s)


def test_from_navigation_needs_an_aligned_estimator():
    nav = _reference()
    with pytest.raises(ValueError, match="not aligned"):
        CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)
    for r in STREAM[:100]:  # half the alignment
        nav.update(r)
    assert not nav.aligned
    with pytest.raises(ValueError, match="not aligned"):
        CompiledEstimator.from_navigation(nav, MAX_RATE_HZ)


def test_capacities_cover_the_horizons_at_the_physics_rate():
    cfg = _config()
    assert history_capacity(cfg.position.history_s, 500.0) >= 3 * 0.5 * 500 + 2
    assert impulse_capacity(cfg.attitude.gps_tilt_window_s, cfg.attitude.gps_tilt_latency_s, 500.0) >= \
        (2 * 1.0 + 0.5) * 500


@pytest.mark.parametrize("max_rate_hz, buffer", [(20.0, "history"), (100.0, "impulse")])
def test_a_full_buffer_raises(max_rate_hz, buffer):
    """A max_rate_hz below the IMU rate: the history (20 Hz sizing) or the tilt aiding's
    impulses (100 Hz) fill up, and the kernel raises instead of dropping samples."""
    nav, start = _aligned_reference(until_s=1.05)
    comp = CompiledEstimator.from_navigation(nav, max_rate_hz)
    with pytest.raises(BufferOverflowError, match=buffer):
        for r in STREAM[start:start + 2000]:
            comp.update(r)
