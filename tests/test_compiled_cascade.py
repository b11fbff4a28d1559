"""The compiled cascade (controllers.compiled) against its readable model (controllers.cascade).

Both run on the same long, seeded random input sequences: states near hover (integrators
running) and far from it (upside down, fast, spinning), setpoint jumps of tens of metres
and of heading, feed-forward, and call times at 250 Hz with repeats, jitter and skipped
ticks. At every call the rotor thrusts must agree to THRUST_TOL_N; every few calls the
complete state (the reference's, copied with ``CompiledCascade.from_controller``) must
agree too; and the branches the sequence is meant to reach are checked to have been
reached, in the reference.

Tolerance: none. The kernels perform the reference's IEEE-754 double operations in its
order (the small matrix and dot products and the attitude setpoint's norms included, as
explicit sums of scalar products in both; no BLAS on either side), and the only library
functions (libm's sqrt, sin, cos, atan2, exp) are the same C library's in both, so the
thrusts and the complete state must agree bit for bit. A difference means that the twin
and the reference have drifted apart: a missed branch, or an operation reordered.
"""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from controllers import compiled as cc
from controllers.cascade import CascadeController, Setpoint
from controllers.gains import LoopRates, load_gains
from controllers.mixer import Airframe, Mixer

THRUST_TOL_N = 0.0  # bit for bit: see the module docstring
STATE_ATOL = 0.0  # state floats (m, m/s, rad, s, N, N m and the like), bit for bit
STATE_RTOL = 0.0
LOOPS = ("position", "velocity", "attitude", "rate")


@pytest.fixture(scope="module")
def airframe():
    vehicle = pytest.importorskip("sim.vehicle")
    return Airframe.from_params(vehicle.VehicleParams.from_model(vehicle.load_model()))


def _default_gains():
    return load_gains()


def _gains_without_separation():
    return load_gains().without_integral_separation()


def _gains_filtered():
    """A derivative term with a low-pass filter on every loop, a vertical acceleration
    limit wide enough for the 0.2 g floor to act, and slow loops off the 250 Hz grid."""
    g = load_gains()
    return replace(
        g,
        rates=LoopRates(rate_hz=250.0, attitude_hz=125.0, position_hz=40.0),
        position=replace(
            g.position,
            xy=replace(g.position.xy, kd=0.2, d_cutoff_hz=10.0),
            z=replace(g.position.z, kd=0.1, d_cutoff_hz=8.0),
        ),
        velocity=replace(g.velocity, z=replace(g.velocity.z, kd=0.05, d_cutoff_hz=15.0, output_limit=12.0)),
        attitude=replace(
            g.attitude,
            roll_pitch=replace(g.attitude.roll_pitch, kd=0.05, d_cutoff_hz=40.0),
            yaw=replace(g.attitude.yaw, kd=0.02, d_cutoff_hz=20.0),
        ),
        rate=replace(g.rate, yaw=replace(g.rate.yaw, kd=0.1, d_cutoff_hz=25.0)),
    )


GAIN_SETS = {"default": _default_gains, "no_separation": _gains_without_separation, "filtered": _gains_filtered}


# -- inputs ----------------------------------------------------------------------------------


def _unit(q):
    return q / np.linalg.norm(q)


def _quat_yaw(yaw_rad):
    return np.array([math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)])


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by + ay * bw + az * bx - ax * bz,
        aw * bz + az * bw + ax * by - ay * bx,
    ])


def random_flight(seed: int, n_calls: int):
    """A list of ``(time_s, state, setpoint)``: regimes of 50-250 calls, each with a new
    setpoint; "near" (within 1 cm, 2 cm/s of it: integrators run), "biased" (near, with a
    constant body-rate offset inside the rate loop's separation threshold: its integrators
    run into their clamp), "walk" (a smooth random motion) and "wild" (an independent
    random state at every call: upside down, 10 m off, 6 rad/s)."""
    rng = np.random.default_rng(seed)
    t = 0.0
    pos = np.array([0.0, 0.0, 2.0])
    vel = np.zeros(3)
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    omega = np.zeros(3)
    setpoint = Setpoint([0.0, 0.0, 2.0])
    regime, left = "near", 0
    bias = np.zeros(3)
    calls = []
    for _ in range(n_calls):
        if left == 0:
            regime = str(rng.choice(["near", "biased", "walk", "wild"], p=[0.25, 0.15, 0.3, 0.3]))
            left = int(rng.integers(50, 250))
            bias = rng.choice([-1.0, 1.0], 3) * rng.uniform(0.5, 0.9, 3)  # rad/s
            ff = rng.random() < 0.4 and regime in ("walk", "wild")
            setpoint = Setpoint(
                pos + rng.uniform(-30.0, 30.0, 3) * [1.0, 1.0, 0.3],
                yaw_rad=float(rng.uniform(-4.0, 4.0)),
                vel_ff_enu_m_s=rng.normal(0.0, 3.0, 3) if ff else None,
                acc_ff_enu_m_s2=rng.normal(0.0, 4.0, 3) if ff else None,
            )
        left -= 1
        r = rng.random()
        if r < 0.85:
            dt = 0.004
        elif r < 0.90:
            dt = 0.0  # the same time again: allowed, nothing is due
        elif r < 0.95:
            dt = float(rng.uniform(0.0002, 0.004))  # jitter
        else:
            # Skipped ticks, off the grid: a skip of exactly k periods followed by a
            # repeated time trips the reference (test_a_repeated_time_after_...).
            dt = float(rng.uniform(0.005, 0.1))
        t += dt
        if regime in ("near", "biased"):
            pos = setpoint.pos_enu_m + rng.normal(0.0, 0.01, 3)
            vel = rng.normal(0.0, 0.02, 3)
            tilt = _unit(np.array([1.0, *rng.normal(0.0, 0.005, 3)]))
            quat = _quat_mul(_quat_yaw(setpoint.yaw_rad), tilt)
            omega = rng.normal(0.0, 0.02, 3) + (bias if regime == "biased" else 0.0)
        elif regime == "walk":
            h = max(dt, 0.004)
            vel = np.clip(vel + rng.normal(0.0, 2.0, 3) * h * 10.0, -15.0, 15.0)
            pos = pos + vel * h
            omega = np.clip(0.98 * omega + rng.normal(0.0, 0.5, 3), -8.0, 8.0)
            quat = _unit(quat + 0.5 * h * _quat_mul(quat, [0.0, *omega]))
        else:
            pos = setpoint.pos_enu_m + rng.normal(0.0, 10.0, 3)
            vel = rng.normal(0.0, 8.0, 3)
            quat = _unit(rng.normal(size=4))
            omega = rng.normal(0.0, 6.0, 3)
        state = SimpleNamespace(pos_enu_m=pos.copy(), vel_enu_m_s=vel.copy(), quat_wxyz=quat.copy(),
                                omega_body_rad_s=omega.copy())
        calls.append((t, state, setpoint))
    return calls


# -- observation of the reference ------------------------------------------------------------


def observe(controller: CascadeController) -> dict:
    """Count, per loop, the PID steps with integral separation and those integrating, by
    wrapping each element's ``_step`` on the instance (results unchanged)."""
    counts = {name: {"separated": 0, "integrating": 0, "at_integrator_limit": 0} for name in LOOPS}
    loops = (controller._position, controller._velocity, controller._attitude, controller._rate)
    for name, axes in zip(LOOPS, loops, strict=True):
        for pid in axes.axes:
            def observed(setpoint, measurement, dt, rate, ff, sat, _step=pid._step, _pid=pid, _c=counts[name]):
                eps = _pid.gains.epsilon
                if eps is not None and _pid.gains.ki > 0.0 and abs(setpoint - measurement) > eps:
                    _c["separated"] += 1
                u = _step(setpoint, measurement, dt, rate, ff, sat)
                _c["integrating"] += _pid.state.integrating
                _c["at_integrator_limit"] += abs(_pid.state.integral) == _pid.gains.integrator_limit
                return u
            pid._step = observed
    return counts


def assert_same_state(reference: CascadeController, compiled: cc.CompiledCascade, where: str = "") -> None:
    """Every part of ``compiled``'s state (cc.kernel_state) equals the reference's: the
    integers exactly, the floats to STATE_ATOL."""
    got = cc.kernel_state(compiled.kernel)
    expected = cc.kernel_state(cc.CompiledCascade.from_controller(reference).kernel)
    assert got.keys() == expected.keys()
    for name, b in expected.items():
        a = got[name]
        assert a.dtype == b.dtype and a.shape == b.shape, name
        if a.dtype == np.int64:
            np.testing.assert_array_equal(a, b, err_msg=f"{name} {where}")
        else:
            np.testing.assert_allclose(a, b, rtol=STATE_RTOL, atol=STATE_ATOL, err_msg=f"{name} {where}")


def run_both(reference, compiled, calls, *, check_state_every=25, stats=None):
    """Drive both with ``calls``; return the largest thrust difference, N."""
    worst = 0.0
    for i, (t, state, setpoint) in enumerate(calls):
        expected = reference.update_thrust(state, setpoint, t)
        got = compiled.update_thrust(state, setpoint, t)
        diff = float(np.max(np.abs(got - expected)))
        assert diff <= THRUST_TOL_N, f"call {i} at t={t}: thrusts {got} vs reference {expected}"
        worst = max(worst, diff)
        if stats is not None:
            m = reference._mixer_result
            stats["sat"].append(m.saturation.copy())
            stats["yaw_fraction"].append(m.yaw_fraction)
            stats["attitude_fraction"].append(m.attitude_fraction)
            stats["speed_sat"] += any(reference._speed_sat)
            stats["tilt_limited"] += reference._tilt_limited
            stats["acc_z_sat"] += reference._acc_z_sat != 0
            stats["min_vertical"] += reference._acc_sp[2] == reference._min_vertical_acc
            stats["rate_not_run"] += reference._rate_schedule.last_s != t
            stats["zero_thrust_cmd"] += m.wrench_cmd[0] == 0.0
        if check_state_every and i % check_state_every == 0:
            assert_same_state(reference, compiled, f"after call {i}")
    assert_same_state(reference, compiled, "at the end")
    return worst


def _new_stats():
    return {"sat": [], "yaw_fraction": [], "attitude_fraction": [], "speed_sat": 0, "tilt_limited": 0,
            "acc_z_sat": 0, "min_vertical": 0, "rate_not_run": 0, "zero_thrust_cmd": 0}


# -- tests -----------------------------------------------------------------------------------


@pytest.mark.parametrize("gain_set", list(GAIN_SETS))
def test_thrusts_equal_the_reference_on_a_long_random_sequence(airframe, gain_set):
    gains = GAIN_SETS[gain_set]()
    reference = CascadeController(airframe, gains)
    compiled = cc.CompiledCascade(airframe, gains)
    counts = observe(reference)
    stats = _new_stats()
    worst = run_both(reference, compiled, random_flight(seed=11, n_calls=3000), stats=stats)
    assert worst <= THRUST_TOL_N

    # The branches were reached (in the reference, which the compiled twin followed).
    sat = np.array(stats["sat"])
    for axis, name in enumerate(("thrust", "roll", "pitch", "yaw")):
        assert np.any(sat[:, axis] == 1) and np.any(sat[:, axis] == -1), f"mixer {name} saturation both ways"
    yaw_fraction = np.array(stats["yaw_fraction"])
    # Yaw given up partly, and wholly (to the mixer's 1e-9 N feasibility slack).
    assert np.any((yaw_fraction > 0.01) & (yaw_fraction < 0.99)) and np.any(yaw_fraction < 1e-6), "yaw given up"
    assert np.any(np.array(stats["attitude_fraction"]) < 1.0), "roll/pitch scaled down"
    assert stats["zero_thrust_cmd"] > 0, "thrust setpoint behind the rotors (clamped at 0)"
    assert stats["speed_sat"] > 0 and stats["tilt_limited"] > 0 and stats["acc_z_sat"] > 0
    assert stats["rate_not_run"] > 0, "calls between loop ticks"
    for loop in LOOPS:
        assert counts[loop]["integrating"] > 0, f"{loop} integrator never ran"
        if gain_set == "no_separation":
            assert counts[loop]["separated"] == 0
        else:
            assert counts[loop]["separated"] > 0, f"{loop}: integral separation never acted"
    assert sum(c["at_integrator_limit"] for c in counts.values()) > 0, "an integrator reached its clamp"
    if gain_set == "filtered":
        assert stats["min_vertical"] > 0, "the 0.2 g floor of the vertical acceleration"


def test_from_controller_copies_the_complete_state(airframe):
    gains = _gains_filtered()  # filtered derivatives: the coefficient caches are state too
    calls = random_flight(seed=5, n_calls=2200)
    reference = CascadeController(airframe, gains)
    for t, state, setpoint in calls[:700]:
        reference.update_thrust(state, setpoint, t)
    # A controller in flight: schedules, holds, flags and the filter caches all set.
    assert reference._pos_schedule.next_s is not None and not math.isnan(reference._position.axes[0]._alpha)
    assert any(pid.state.integral != 0.0 for loop in (reference._velocity, reference._rate) for pid in loop.axes)
    compiled = cc.CompiledCascade.from_controller(reference)
    assert_same_state(reference, compiled, "after the copy")
    worst = run_both(reference, compiled, calls[700:])
    assert worst <= THRUST_TOL_N


def test_a_fresh_compiled_cascade_is_a_fresh_controller(airframe):
    for make in GAIN_SETS.values():
        gains = make()
        compiled = cc.CompiledCascade(airframe, gains)
        assert_same_state(CascadeController(airframe, gains), compiled)
        assert compiled.n_rotors == airframe.n_rotors == 4
        thrust = compiled.kernel[cc.K_ROTOR][:, cc.ROTOR_THRUST]
        np.testing.assert_allclose(thrust, airframe.weight_n / 4.0, rtol=1e-12)


def test_reset_equals_the_reference_reset(airframe):
    gains = _gains_filtered()
    calls = random_flight(seed=7, n_calls=1600)
    reference = CascadeController(airframe, gains)
    compiled = cc.CompiledCascade(airframe, gains)
    run_both(reference, compiled, calls[:800], check_state_every=0)
    reference.reset()
    compiled.reset()
    # Including what reset keeps: the filter coefficient caches.
    assert_same_state(reference, compiled, "after reset")
    fresh = cc.kernel_state(cc.CompiledCascade(airframe, gains).kernel)
    state = cc.kernel_state(compiled.kernel)
    for name in fresh:
        if name != "pid":
            np.testing.assert_array_equal(state[name], fresh[name], err_msg=name)
    cached = [cc.PID_ALPHA_DT_S, cc.PID_ALPHA_FC_HZ, cc.PID_ALPHA]
    np.testing.assert_array_equal(np.delete(state["pid"], cached, axis=1), np.delete(fresh["pid"], cached, axis=1))
    # After a reset the clock may start again from zero.
    restart = [(t - calls[800][0], s, sp) for t, s, sp in calls[800:]]
    assert run_both(reference, compiled, restart) <= THRUST_TOL_N


def test_time_going_backwards_raises_like_the_reference(airframe):
    reference = CascadeController(airframe)
    compiled = cc.CompiledCascade(airframe)
    calls = random_flight(seed=3, n_calls=60)
    run_both(reference, compiled, calls)
    t, state, setpoint = calls[-1]
    for controller in (reference, compiled):
        with pytest.raises(ValueError, match="time went backwards"):
            controller.update_thrust(state, setpoint, t - 1e-6)
        controller.update_thrust(state, setpoint, t)  # the same time again is fine
    assert_same_state(reference, compiled, "after the refused call")
    later = [(t + 0.004 * (i + 1), s, sp) for i, (_, s, sp) in enumerate(calls)]
    assert run_both(reference, compiled, later) <= THRUST_TOL_N


def test_a_repeated_time_after_a_skipped_tick_is_not_run_twice_in_either(airframe):
    """A loop faster than the calls (rate loop 500 Hz, calls at 250 Hz) restarts its grid
    at every call; a second call at the same time must find nothing due (it once ran the
    loop again with dt = 0, which the PID refuses: the restart ignored the due tolerance).
    Both controllers must do the same at every call."""
    gains = replace(load_gains(), rates=LoopRates(rate_hz=500.0, attitude_hz=250.0, position_hz=50.0))
    reference = CascadeController(airframe, gains)
    compiled = cc.CompiledCascade(airframe, gains)
    t = 0.0
    for _, state, setpoint in random_flight(seed=1, n_calls=300):
        t += 0.004
        for controller in (reference, compiled):
            controller.update_thrust(state, setpoint, t)
        first = np.array(reference.update_thrust(state, setpoint, t))
        # Again at the same time: nothing runs, the same thrusts are held.
        assert reference.update(state, setpoint, t).loops_run == ()
        np.testing.assert_array_equal(reference.update_thrust(state, setpoint, t), first)
        np.testing.assert_allclose(compiled.update_thrust(state, setpoint, t), first, rtol=0, atol=1e-9)
        assert_same_state(reference, compiled, f"t={t}")


def _hexarotor():
    """A flat hexarotor (PX4 hex-x numbering), rotor limits 0.2-8 N."""
    angles = np.radians([90.0, 270.0, 330.0, 150.0, 30.0, 210.0])
    return Airframe(
        mass_kg=2.0,
        inertia_body_kg_m2=np.diag([0.03, 0.03, 0.05]),
        rotor_pos_body_m=0.275 * np.column_stack([np.cos(angles), np.sin(angles), np.zeros(6)]),
        rotor_spin=np.array([-1.0, 1.0, -1.0, 1.0, 1.0, -1.0]),
        torque_per_thrust_m=0.016,
        thrust_min_n=np.full(6, 0.2),
        thrust_max_n=np.full(6, 8.0),
    )


def test_a_hexarotor_flies_like_the_reference():
    """The kernels are written for n rotors."""
    hexa = _hexarotor()
    reference = CascadeController(hexa)
    compiled = cc.CompiledCascade(hexa)
    assert compiled.n_rotors == 6
    stats = _new_stats()
    assert run_both(reference, compiled, random_flight(seed=2, n_calls=1500), stats=stats) <= THRUST_TOL_N
    assert np.any(np.array(stats["sat"]) != 0)


def _mixer_airframes(model_airframe):
    """The model's quad, a hexarotor, and a quad whose rotor limits admit no common
    collective thrust (rotor 0 at least 3 N, rotor 1 at most 1 N): the branches of the
    allocation that a sane airframe never reaches (no shift fits, no yaw fits)."""
    odd = replace(model_airframe, thrust_min_n=np.array([3.0, 0.0, 0.0, 0.0]),
                  thrust_max_n=np.array([8.34, 1.0, 8.34, 8.34]))
    return {"model": model_airframe, "hexa": _hexarotor(), "odd": odd}


def test_the_mixer_allocates_like_the_reference_alone(airframe):
    rng = np.random.default_rng(4)
    for name, frame in _mixer_airframes(airframe).items():
        mixer = Mixer(frame)
        k = cc.CompiledCascade(frame).kernel
        w = np.zeros(4)
        fractions = []
        for i in range(2500):
            w[:] = [rng.uniform(-5.0, 1.5 * frame.max_total_thrust_n), *rng.normal(0.0, [1.0, 1.0, 0.3])]
            if i % 5 == 0:
                w[rng.integers(0, 4)] = 0.0  # a zero axis (a rotor's direction of zero length)
            expected = mixer.allocate(w)
            cc.kernel_allocate(k, w)
            out = k[cc.K_MIX_OUT]
            # Pure arithmetic in the reference's order on both sides: the same bits.
            np.testing.assert_array_equal(k[cc.K_ROTOR][:, cc.ROTOR_THRUST], expected.thrust_n, err_msg=f"{name} {w}")
            np.testing.assert_array_equal(out[cc.MIX_SAT:cc.MIX_SAT + 4], expected.saturation, err_msg=f"{name} {w}")
            np.testing.assert_array_equal(out[cc.MIX_WRENCH_CMD:cc.MIX_WRENCH_CMD + 4], w)
            achieved = out[cc.MIX_WRENCH_ACHIEVED:cc.MIX_WRENCH_ACHIEVED + 4]
            np.testing.assert_array_equal(achieved, expected.wrench_achieved, err_msg=f"{name} {w}")
            got_fractions = out[[cc.MIX_FRACTION_YAW, cc.MIX_FRACTION_ATTITUDE]]
            np.testing.assert_array_equal(got_fractions, [expected.yaw_fraction, expected.attitude_fraction])
            fractions.append(got_fractions.copy())
        fractions = np.array(fractions)
        assert np.any(fractions[:, 0] < 1.0) and np.any(fractions[:, 1] < 1.0), name
        if name == "odd":
            assert np.any(np.all(fractions == 0.0, axis=1)), "neither a shift nor any yaw fits"
    w[:] = [np.nan, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="finite"):
        Mixer(airframe).allocate(w)
    with pytest.raises(ValueError, match="finite"):
        cc.kernel_allocate(k, w)


@njit
def _fly(k, est_seq, sp_seq, times, thrust_seq):
    """The fused flight loop's use: the kernels called from compiled code, reset first."""
    cc.cascade_reset(k)
    for i in range(times.shape[0]):
        cc.cascade_update_thrust(k, est_seq[i], sp_seq[i], times[i], thrust_seq[i])


def test_the_kernels_run_inside_other_compiled_code(airframe):
    calls = random_flight(seed=13, n_calls=1000)
    est = np.array([cc.pack_state(s, time_s=t) for t, s, _ in calls])
    sp = np.array([cc.pack_setpoint(p) for _, _, p in calls])
    times = np.array([t for t, _, _ in calls])
    thrust = np.zeros((len(calls), airframe.n_rotors))
    compiled = cc.CompiledCascade(airframe)
    compiled.update_thrust(*calls[0][1:], 0.0)  # dirty state: _fly resets it
    _fly(compiled.kernel, est, sp, times, thrust)
    reference = CascadeController(airframe)
    expected = np.array([reference.update_thrust(s, p, t) for t, s, p in calls])
    assert np.max(np.abs(thrust - expected)) <= THRUST_TOL_N


def test_the_kernel_is_one_tuple_of_contiguous_arrays(airframe):
    k = cc.CompiledCascade(airframe).kernel
    assert isinstance(k, tuple) and len(k) == cc.N_KERNEL
    slots = sorted(v for name, v in vars(cc).items() if name.startswith("K_") and isinstance(v, int))
    assert slots == list(range(cc.N_KERNEL))
    for a in k:
        assert isinstance(a, np.ndarray) and a.flags.c_contiguous and a.dtype == np.float64
    shapes = {cc.K_PAR: (cc.N_PAR,), cc.K_INERTIA: (3, 3), cc.K_PID: (cc.N_PID, cc.N_PID_COL),
              cc.K_SCHED: (cc.N_SCHED, cc.N_SCHED_COL), cc.K_HOLD: (cc.N_HOLD,),
              cc.K_ROTOR: (airframe.n_rotors, cc.N_ROTOR_COL), cc.K_MIX_OUT: (cc.N_MIX_OUT,),
              cc.K_WORK: (cc.N_WORK, 4)}
    assert {slot: k[slot].shape for slot in shapes} == shapes


def test_pack_state_and_setpoint_follow_the_documented_layout():
    state_mod = pytest.importorskip("sim.state")
    q = _unit(np.array([0.9, 0.1, -0.2, 0.3]))
    s = state_mod.VehicleState(1.25, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0], q, [7.0, 8.0, 9.0])
    est = cc.pack_state(s)
    assert est.shape == (cc.EST_SIZE,) == (14,)
    assert est[cc.EST_T] == 1.25
    np.testing.assert_array_equal(est[cc.EST_POS:cc.EST_POS + 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(est[cc.EST_VEL:cc.EST_VEL + 3], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(est[cc.EST_QUAT:cc.EST_QUAT + 4], q)
    np.testing.assert_array_equal(est[cc.EST_OMEGA:cc.EST_OMEGA + 3], [7.0, 8.0, 9.0])
    buf = np.zeros(cc.EST_SIZE)
    assert cc.pack_state(s, buf, time_s=2.0) is buf and buf[cc.EST_T] == 2.0
    timeless = SimpleNamespace(pos_enu_m=np.zeros(3), vel_enu_m_s=np.zeros(3), quat_wxyz=q,
                               omega_body_rad_s=np.zeros(3))
    with pytest.raises(ValueError, match="time_s"):
        cc.pack_state(timeless)
    with pytest.raises(ValueError, match="out"):
        cc.pack_state(s, np.zeros(3))

    sp = cc.pack_setpoint(Setpoint([1.0, 2.0, 3.0], 0.5, [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]))
    assert sp.shape == (cc.SP_SIZE,) == (10,)
    np.testing.assert_array_equal(sp, [1.0, 2.0, 3.0, 0.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    assert (cc.SP_POS, cc.SP_YAW, cc.SP_VEL_FF, cc.SP_ACC_FF) == (0, 3, 4, 7)
    np.testing.assert_array_equal(cc.pack_setpoint(Setpoint([1.0, 2.0, 3.0]))[cc.SP_YAW:], np.zeros(7))


def test_mat3_vec_is_the_references():
    """The rate loop's products with the inertia: the same sums as cascade.mat3_vec, bit for bit."""
    from controllers.cascade import mat3_vec
    rng = np.random.default_rng(6)
    for _ in range(500):
        m = rng.normal(size=(3, 3)) * np.exp(rng.uniform(-20.0, 20.0))
        x, y, z = (rng.normal(size=3) * np.exp(rng.uniform(-20.0, 20.0, 3))).tolist()
        assert list(cc.mat3_vec(m, x, y, z)) == mat3_vec(m.tolist(), x, y, z)


def test_hypot2_is_pythons_hypot():
    """The norm limits cut where the reference's math.hypot says (CPython's algorithm, not
    the C library's, which differs in the last bit for ~0.5 % of arguments)."""
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(20000, 2)) * np.exp(rng.uniform(-30.0, 30.0, size=(20000, 1)))
    special = [(0.0, 0.0), (-0.0, 3.0), (math.inf, math.nan), (math.nan, 1.0), (5e-324, 1e-320), (1e308, 1e308)]
    # Both coordinates subnormal: CPython's rule changed in 3.12 (hypot2 follows the running one).
    tiny = rng.uniform(0.0, 2.2e-308, size=(2000, 2))
    special += [tuple(p) for p in tiny.tolist()] + [(2.2e-308, 1e-310), (4e-320, 4e-320)]
    for x, y in [*xs.tolist(), *special]:
        expected, got = math.hypot(x, y), cc.hypot2(x, y)
        assert got == expected or (math.isnan(got) and math.isnan(expected)), (x, y)
