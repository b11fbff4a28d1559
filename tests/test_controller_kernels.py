"""The controller's compiled functions against themselves uncompiled, bit for bit.

One implementation, two ways to run it: numba-compiled (what the classes and the flight
loop call) and interpreted (``.py_func``, ``NUMBA_DISABLE_JIT=1``: for debugging, and the
plain Python that a reader checks). Per kernel module (:mod:`controllers.pid`,
:mod:`controllers.mixer`, :mod:`controllers.attitude`, :mod:`controllers.cascade`) both
run on the same long, seeded inputs and must give the same outputs and leave the same
record, byte for byte.

The cascade's inputs: states near hover (integrators running) and far from it (upside
down, fast, spinning), setpoint jumps of tens of metres and of heading, feed-forward, and
call times at 250 Hz with repeats, jitter and skipped ticks; they are checked to reach
the branches they are meant to (integral separation, directional anti-windup, the speed,
acceleration and tilt limits, mixer saturation with yaw given up first, multi-rate
scheduling). The uncompiled cascade runs in a subprocess under ``NUMBA_DISABLE_JIT=1``, so
that every function it calls is interpreted too.

Tolerance: none. numba without ``fastmath`` performs the same IEEE-754 double operations
in the source's order, and the only library functions (libm's sqrt, sin, cos, atan2, exp)
are the same C library's in both; ``max``, ``min``, ``clip`` and ``hypot`` are
:mod:`core.pymath`'s, which agree with CPython's. A difference means a construct that
numba and CPython evaluate differently.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from numba import njit

from controllers import attitude, cascade, mixer, pid
from controllers.cascade import (LOOP_VELOCITY, LOOPS, CascadeController, Setpoint, cascade_reset,
                                 cascade_update_thrust, pack_setpoint, pack_state)
from controllers.gains import LoopRates, load_gains
from controllers.mixer import Airframe, Mixer
from controllers.pid import PIDGains
from core.pymath import hypot2
from sim.plant.vehicle import VehicleParams, load_model

REPO = Path(__file__).resolve().parents[1]


def model_airframe() -> Airframe:
    return Airframe.from_params(VehicleParams.from_model(load_model()))


@pytest.fixture(scope="module")
def airframe():
    return model_airframe()


def _leaves(x: np.ndarray, name: str = ""):
    """``(name, array)`` of every field of a structured array, nested fields walked (the
    padding between fields, which copies need not keep, left out)."""
    if x.dtype.names is None:
        yield name, x
        return
    for field in x.dtype.names:
        yield from _leaves(np.asarray(x[field]), f"{name}.{field}" if name else field)


def record_bytes(rec: np.ndarray) -> bytes:
    """Every field's bytes, in order: equal iff the records are equal bit for bit (signed
    zeros and NaN payloads included)."""
    return b"".join(a.tobytes() for _, a in _leaves(np.asarray(rec)))


def assert_same_record(a: np.ndarray, b: np.ndarray, where: str = "") -> None:
    """Two records equal bit for bit; on a difference, name the fields that differ."""
    differ = [f"{name}: {x!r} vs {y!r}" for (name, x), (_, y) in zip(_leaves(np.asarray(a)), _leaves(np.asarray(b)))
              if x.tobytes() != y.tobytes()]
    assert not differ, f"records differ {where}: " + "; ".join(differ)


def bits(values) -> tuple[str, ...]:
    """Floats (a tuple, or one) as their exact bits: -0.0 and NaN compare as what they are."""
    if not isinstance(values, tuple):
        values = (values,)
    return tuple(float(v).hex() for v in values)


def _default_gains():
    return load_gains()


def _gains_without_separation():
    return load_gains().without_integral_separation()


def _gains_filtered():
    """A derivative term with a low-pass filter on every loop, a vertical acceleration
    limit wide enough for the 0.2 g floor to act, slow loops off the 250 Hz grid, and the
    paper's beta form of the separation in the velocity and rate loops."""
    g = load_gains()
    return replace(
        g,
        rates=LoopRates(rate_hz=250.0, attitude_hz=125.0, position_hz=40.0),
        position=replace(
            g.position,
            xy=replace(g.position.xy, kd=0.2, d_cutoff_hz=10.0),
            z=replace(g.position.z, kd=0.1, d_cutoff_hz=8.0),
        ),
        velocity=replace(g.velocity, xy=replace(g.velocity.xy, separation="beta"),
                         z=replace(g.velocity.z, kd=0.05, d_cutoff_hz=15.0, output_limit=12.0, separation="beta")),
        attitude=replace(
            g.attitude,
            roll_pitch=replace(g.attitude.roll_pitch, kd=0.05, d_cutoff_hz=40.0),
            yaw=replace(g.attitude.yaw, kd=0.02, d_cutoff_hz=20.0),
        ),
        rate=replace(g.rate, roll_pitch=replace(g.rate.roll_pitch, separation="beta"),
                     yaw=replace(g.rate.yaw, kd=0.1, d_cutoff_hz=25.0, separation="beta")),
    )


def _gains_full_attitude():
    """Yaw flown with the tilt and the heading setpoint unslewed: the full attitude error."""
    g = load_gains()
    return replace(g, limits=replace(g.limits, yaw_weight=1.0, yaw_rate_auto_max_deg_s=math.inf))


GAIN_SETS = {"default": _default_gains, "no_separation": _gains_without_separation, "filtered": _gains_filtered,
             "full_attitude": _gains_full_attitude}


def _hexarotor():
    """A flat hexarotor (PX4 hex-x numbering), rotor limits 0.2-8 N: the functions are
    written for n rotors."""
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


# -- the cascade's inputs --------------------------------------------------------------------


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
            dt = float(rng.uniform(0.005, 0.1))  # skipped ticks, off the grid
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


# The cascade runs: (gain set, airframe, seed, calls). Compiled and interpreted alike.
# Seeds whose first half (before fly's reset) reaches every branch in a few hundred calls:
# the interpreted cascade costs ~4 ms a call.
FLIGHTS = {
    "filtered": ("filtered", "model", 12, 800),
    "default": ("default", "model", 12, 1000),
    "full_attitude": ("full_attitude", "model", 2, 1000),
    "hexa": ("default", "hexa", 12, 600),
}


def fly(gain_set: str, frame: str, seed: int, n_calls: int, snapshot_every: int = 50) -> dict[str, np.ndarray]:
    """Drive a :class:`CascadeController` through ``random_flight`` (reset halfway), and
    return every call's thrusts and the record every ``snapshot_every`` calls (as bytes)."""
    c = CascadeController(model_airframe() if frame == "model" else _hexarotor(), GAIN_SETS[gain_set]())
    thrust, records = [], []
    for i, (t, state, setpoint) in enumerate(random_flight(seed, n_calls)):
        if i == n_calls // 2:
            c.reset()
            t0 = t
        thrust.append(c.update_thrust(state, setpoint, t - t0 if i >= n_calls // 2 else t))
        if i % snapshot_every == 0 or i == n_calls - 1:
            records.append(np.frombuffer(record_bytes(c.record), np.uint8))
    return {"thrust": np.array(thrust), "records": np.array(records)}


def _fly_uncompiled(tmp_path: Path) -> dict[str, dict[str, np.ndarray]]:
    """:func:`fly` of every :data:`FLIGHTS` in a subprocess under ``NUMBA_DISABLE_JIT=1``."""
    out = tmp_path / "uncompiled.npz"
    code = (
        "import importlib.util, sys, numpy as np\n"
        f"spec = importlib.util.spec_from_file_location('kernels_test', {str(Path(__file__))!r})\n"
        "m = importlib.util.module_from_spec(spec); spec.loader.exec_module(m)\n"
        "from numba import config; assert config.DISABLE_JIT\n"
        "res = {}\n"
        "for name, args in m.FLIGHTS.items():\n"
        "    for key, value in m.fly(*args).items():\n"
        "        res[f'{name}/{key}'] = value\n"
        f"np.savez({str(out)!r}, **res)\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    result = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    data = np.load(out)
    return {name: {key: data[f"{name}/{key}"] for key in ("thrust", "records")} for name in FLIGHTS}


def test_the_cascade_flies_the_same_compiled_and_interpreted(tmp_path):
    uncompiled = _fly_uncompiled(tmp_path)
    for name, args in FLIGHTS.items():
        compiled = fly(*args)
        got, expected = compiled["thrust"], uncompiled[name]["thrust"]
        assert got.shape == expected.shape
        for i in range(len(got)):
            assert got[i].tobytes() == expected[i].tobytes(), f"{name}: call {i}: {got[i]} vs {expected[i]}"
        np.testing.assert_array_equal(compiled["records"], uncompiled[name]["records"], err_msg=name)


def _observe(controller: CascadeController, calls) -> dict:
    """Run the compiled controller through ``calls`` and count, from its record after each
    call, the branches taken."""
    r = controller.record
    stats = {"sat_pos": np.zeros(4, int), "sat_neg": np.zeros(4, int), "yaw_partly": 0, "yaw_none": 0,
             "attitude_scaled": 0, "zero_thrust_cmd": 0, "speed_sat": 0, "tilt_limited": 0, "acc_z_sat": 0,
             "min_vertical": 0, "rate_not_run": 0, "at_integrator_limit": 0,
             "integrating": np.zeros(4, int), "separated": np.zeros(4, int), "yaw_slewing": 0}
    for t, state, setpoint in calls:
        controller.update_thrust(state, setpoint, t)
        if r.schedule.ran[0, cascade.SCHED_POSITION]:  # the heading is set where the position loop runs
            stats["yaw_slewing"] += r.hold.yaw_sp_rad[0] != setpoint.yaw_rad
        m = r.mixer[0]
        stats["sat_pos"] += m.saturation == 1
        stats["sat_neg"] += m.saturation == -1
        stats["yaw_partly"] += 0.01 < m.yaw_fraction < 0.99
        stats["yaw_none"] += m.yaw_fraction < 1e-6  # to the mixer's 1e-9 N feasibility slack
        stats["attitude_scaled"] += m.attitude_fraction < 1.0
        stats["zero_thrust_cmd"] += m.wrench_cmd[0] == 0.0
        lim = r.limits[0]
        stats["speed_sat"] += bool(np.any(lim.speed_sat != 0))
        stats["tilt_limited"] += bool(lim.tilt_limited)
        stats["acc_z_sat"] += lim.acc_z_sat != 0
        stats["min_vertical"] += r.hold.acc_sp_enu_m_s2[0, 2] == r.params.min_vertical_acc_m_s2[0]
        stats["rate_not_run"] += not r.schedule.ran[0, cascade.SCHED_RATE]
        s = r.pid.state[0]
        stats["integrating"] += s.integrating.any(axis=1)
        stats["separated"] += s.separated.any(axis=1)
        stats["at_integrator_limit"] += int(np.sum(np.abs(s.integral) == r.pid.gains.integrator_limit[0]))
    return stats


@pytest.mark.parametrize("name", list(FLIGHTS))
def test_the_cascade_sequences_reach_every_branch(name):
    gain_set, frame, seed, n_calls = FLIGHTS[name]
    frame = model_airframe() if frame == "model" else _hexarotor()
    calls = random_flight(seed, n_calls)[: n_calls // 2]  # before fly's reset
    stats = _observe(CascadeController(frame, GAIN_SETS[gain_set]()), calls)
    for axis, axis_name in enumerate(mixer.WRENCH_AXES):
        assert stats["sat_pos"][axis] > 0 and stats["sat_neg"][axis] > 0, f"mixer {axis_name} saturation both ways"
    assert stats["yaw_partly"] > 0 and stats["yaw_none"] > 0, "yaw given up partly and wholly"
    assert stats["attitude_scaled"] > 0, "roll/pitch scaled down"
    assert stats["zero_thrust_cmd"] > 0, "thrust setpoint behind the rotors (clamped at 0)"
    assert stats["speed_sat"] > 0 and stats["tilt_limited"] > 0 and stats["acc_z_sat"] > 0
    assert stats["rate_not_run"] > 0, "calls between loop ticks"
    for loop, loop_name in enumerate(LOOPS):
        assert stats["integrating"][loop] > 0, f"{loop_name} integrator never ran"
        assert stats["separated"][loop] > 0, f"{loop_name}: integral separation never acted"
    assert stats["at_integrator_limit"] > 0, "an integrator reached its clamp"
    if gain_set == "filtered":
        assert stats["min_vertical"] > 0, "the 0.2 g floor of the vertical acceleration"
    if gain_set == "full_attitude":
        assert stats["yaw_slewing"] == 0, "without a yaw rate limit the mission's heading is flown at once"
    else:
        assert stats["yaw_slewing"] > 0, "the heading setpoint slewed towards the mission's"


def test_without_separation_no_element_separates(airframe):
    stats = _observe(CascadeController(airframe, _gains_without_separation()), random_flight(11, 600))
    assert np.all(stats["separated"] == 0) and np.all(stats["integrating"] > 0)


# -- the cascade's record: reset, refusals, calls from other compiled code --------------------


def test_a_fresh_controller_holds_the_weight_in_equal_thrusts(airframe):
    for make in GAIN_SETS.values():
        c = CascadeController(airframe, make())
        np.testing.assert_allclose(c.record.mixer.rotor.thrust_n[0], airframe.weight_n / 4.0, rtol=1e-12)
        assert c.record.mixer.saturation[0].tolist() == [0, 0, 0, 0]


def test_reset_is_the_state_of_a_fresh_controller_but_the_filter_caches(airframe):
    """The derivative filters' cached coefficients survive a reset (as in the element)."""
    gains = _gains_filtered()
    calls = random_flight(seed=7, n_calls=800)
    c = CascadeController(airframe, gains)
    for t, state, setpoint in calls:
        c.update_thrust(state, setpoint, t)
    assert not np.isnan(c.record.pid.filter.alpha_dt_s[0, LOOP_VELOCITY, 2])  # a cache in use
    c.reset()
    fresh = CascadeController(airframe, gains).record.copy()
    fresh.pid.filter[0] = c.record.pid.filter[0]  # what reset keeps
    fresh.mixer.rotor.work[0] = c.record.mixer.rotor.work[0]  # the allocation's scratch
    assert_same_record(c.record, fresh, "after reset")


def test_time_going_backwards_is_refused_before_anything_changes(airframe):
    c = CascadeController(airframe)
    calls = random_flight(seed=3, n_calls=60)
    for t, state, setpoint in calls:
        c.update_thrust(state, setpoint, t)
    t, state, setpoint = calls[-1]
    before = c.record.copy()
    with pytest.raises(ValueError, match="time went backwards"):
        c.update_thrust(state, setpoint, t - 1e-6)
    assert_same_record(c.record, before, "after the refused call")
    c.update_thrust(state, setpoint, t)  # the same time again is fine


def test_a_repeated_time_after_a_skipped_tick_runs_nothing(airframe):
    """A loop faster than the calls (rate loop 500 Hz, calls at 250 Hz) restarts its grid
    at every call; a second call at the same time must find nothing due (it once ran the
    loop again with dt = 0, which the PID refuses: the restart ignored the due tolerance)."""
    gains = replace(load_gains(), rates=LoopRates(rate_hz=500.0, attitude_hz=250.0, position_hz=50.0))
    c = CascadeController(airframe, gains)
    t = 0.0
    for _, state, setpoint in random_flight(seed=1, n_calls=300):
        t += 0.004
        first = c.update(state, setpoint, t)
        assert first.loops_run == ("position", "attitude", "rate") or first.loops_run == ("attitude", "rate")
        again = c.update(state, setpoint, t)
        assert again.loops_run == ()
        np.testing.assert_array_equal(again.thrust_n, first.thrust_n)


@njit
def _fly(ctl, est_seq, sp_seq, times, thrust_seq):
    """The flight loop's use: the functions called from compiled code, reset first."""
    cascade_reset(ctl)
    for i in range(times.shape[0]):
        cascade_update_thrust(ctl, est_seq[i], sp_seq[i], times[i], thrust_seq[i])


def test_the_functions_run_inside_other_compiled_code_on_the_controllers_record(airframe):
    calls = random_flight(seed=13, n_calls=1000)
    est = np.array([pack_state(s, time_s=t) for t, s, _ in calls])
    sp = np.array([pack_setpoint(p) for _, _, p in calls])
    times = np.array([t for t, _, _ in calls])
    thrust = np.zeros((len(calls), airframe.n_rotors))
    inside = CascadeController(airframe)
    inside.update_thrust(*calls[0][1:], 0.0)  # dirty state: _fly resets it
    _fly(inside.record, est, sp, times, thrust)
    outside = CascadeController(airframe)
    expected = np.array([outside.update_thrust(s, p, t) for t, s, p in calls])
    np.testing.assert_array_equal(thrust, expected)
    assert_same_record(inside.record, outside.record)


def test_pack_state_and_setpoint_fill_the_named_records():
    from sim.plant.state import VehicleState

    q = _unit(np.array([0.9, 0.1, -0.2, 0.3]))
    s = VehicleState(1.25, [1.0, 2.0, 3.0], [4.0, 5.0, 6.0], q, [7.0, 8.0, 9.0])
    est = pack_state(s)
    assert est.shape == (1,) and est.dtype == cascade.ESTIMATE_DTYPE
    assert est.time_s[0] == 1.25
    np.testing.assert_array_equal(est.pos_enu_m[0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(est.vel_enu_m_s[0], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(est.quat_wxyz[0], q)
    np.testing.assert_array_equal(est.omega_body_rad_s[0], [7.0, 8.0, 9.0])
    buf = cascade.new_estimate()
    assert pack_state(s, buf, time_s=2.0) is buf and buf.time_s[0] == 2.0
    timeless = SimpleNamespace(pos_enu_m=np.zeros(3), vel_enu_m_s=np.zeros(3), quat_wxyz=q,
                               omega_body_rad_s=np.zeros(3))
    with pytest.raises(ValueError, match="time_s"):
        pack_state(timeless)
    with pytest.raises(ValueError, match="out"):
        pack_state(s, np.zeros(14))

    sp = pack_setpoint(Setpoint([1.0, 2.0, 3.0], 0.5, [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]))
    assert sp.shape == (1,) and sp.dtype == cascade.SETPOINT_DTYPE
    np.testing.assert_array_equal(sp.pos_enu_m[0], [1.0, 2.0, 3.0])
    assert sp.yaw_rad[0] == 0.5
    np.testing.assert_array_equal(sp.vel_ff_enu_m_s[0], [4.0, 5.0, 6.0])
    np.testing.assert_array_equal(sp.acc_ff_enu_m_s2[0], [7.0, 8.0, 9.0])
    with pytest.raises(ValueError, match="out"):
        pack_setpoint(Setpoint([0.0, 0.0, 0.0]), cascade.new_estimate())


def test_the_cascade_helpers_agree_uncompiled():
    rng = np.random.default_rng(6)
    s_c = np.zeros(1, cascade.SCHEDULE_DTYPE).view(np.recarray)
    s_c.period_s = 0.004
    s_p = s_c.copy()
    t = 0.0
    for _ in range(3000):
        t += float(rng.choice([0.0, 0.004, 0.002, 0.013, 0.004 * (1 + 1e-7)]))
        assert bits(cascade.schedule_due(s_c[0], t)) == bits(cascade.schedule_due.py_func(s_p[0], t))
        assert_same_record(s_c, s_p)
        m = rng.normal(size=(3, 3)) * np.exp(rng.uniform(-20.0, 20.0))
        x, y, z = (rng.normal(size=3) * np.exp(rng.uniform(-20.0, 20.0, 3))).tolist()
        assert bits(cascade.mat3_vec(m, x, y, z)) == bits(cascade.mat3_vec.py_func(m, x, y, z))
        limit = float(rng.uniform(0.0, 3.0))
        assert bits(cascade.limit_norm_xy(x, y, limit)) == bits(cascade.limit_norm_xy.py_func(x, y, limit))


# -- the PID element -----------------------------------------------------------------------------


def test_a_fresh_pid_is_in_the_state_reset_leaves():
    """PID() sets the fresh state without compiled code; it must be pid_reset's."""
    p = pid.PID(PIDGains(kp=1.0, ki=1.0, kd=0.5, integrator_limit=0.5, d_cutoff_hz=5.0))
    fresh = p.record.copy()
    for k in range(5):
        p.update(1.0, 0.1 * k, 0.01)
    p.record.filter = fresh.filter  # the cache reset keeps
    p.reset()
    assert_same_record(p.record, fresh)


def test_the_pid_step_agrees_uncompiled():
    rng = np.random.default_rng(21)
    branches = {"separated": 0, "integrating": 0, "blocked": 0, "clamped": 0, "saturated": 0, "filtered": 0}
    for _ in range(40):
        gains = PIDGains(kp=rng.uniform(0, 3), ki=rng.uniform(0, 3), kd=rng.uniform(0, 1),
                         epsilon=None if rng.random() < 0.3 else rng.uniform(0.1, 2.0),
                         integrator_limit=rng.uniform(0.05, 1.0), output_limit=rng.uniform(0.5, 4.0),
                         d_cutoff_hz=None if rng.random() < 0.3 else rng.uniform(1.0, 30.0))
        a = pid.PID(gains).record
        b = a.copy()
        for k in range(400):
            sp, meas = rng.normal(0.0, 2.0, 2).tolist()
            dt = 0.004 if rng.random() < 0.8 else float(rng.uniform(0.001, 0.02))
            has_rate = bool(rng.random() < 0.5)
            args = (sp, meas, dt, has_rate, float(rng.normal()), float(rng.normal()), int(rng.integers(-1, 2)))
            assert bits(pid.pid_step(a[0], *args)) == bits(pid.pid_step.py_func(b[0], *args))
            assert_same_record(a, b, f"step {k}")
            s = a[0].state
            branches["separated"] += bool(s.separated)
            branches["integrating"] += bool(s.integrating)
            branches["blocked"] += gains.ki > 0 and not s.separated and not s.integrating
            branches["clamped"] += abs(s.integral) == gains.integrator_limit
            branches["saturated"] += s.output_saturation != 0
            branches["filtered"] += gains.d_cutoff_hz is not None and bool(s.has_prev)
            if rng.random() < 0.02:
                integral = float(rng.normal())
                pid.pid_reset(a[0], integral)
                pid.pid_reset.py_func(b[0], integral)
                assert_same_record(a, b, "after reset")
    assert all(n > 0 for n in branches.values()), branches


# -- the mixer ----------------------------------------------------------------------------------


def _mixer_airframes(model):
    """The model's quad, a hexarotor, and a quad whose rotor limits admit no common
    collective thrust (rotor 0 at least 3 N, rotor 1 at most 1 N): the branches of the
    allocation that a sane airframe never reaches (no shift fits, no yaw fits)."""
    odd = replace(model, thrust_min_n=np.array([3.0, 0.0, 0.0, 0.0]), thrust_max_n=np.array([8.34, 1.0, 8.34, 8.34]))
    return {"model": model, "hexa": _hexarotor(), "odd": odd}


def test_the_mixer_agrees_uncompiled(airframe):
    rng = np.random.default_rng(4)
    for name, frame in _mixer_airframes(airframe).items():
        a = Mixer(frame).record
        b = a.copy()
        fractions = []
        for i in range(2500):
            w = [rng.uniform(-5.0, 1.5 * frame.max_total_thrust_n), *rng.normal(0.0, [1.0, 1.0, 0.3])]
            if i % 5 == 0:
                w[rng.integers(0, 4)] = 0.0  # a zero axis (a rotor's direction of zero length)
            mixer.mixer_allocate(a[0], *w)
            mixer.mixer_allocate.py_func(b[0], *w)
            assert_same_record(a, b, f"{name} {w}")
            fractions.append((a[0].yaw_fraction, a[0].attitude_fraction))
        fractions = np.array(fractions)
        assert np.any(fractions[:, 0] < 1.0) and np.any(fractions[:, 1] < 1.0), name
        if name == "odd":
            assert np.any(np.all(fractions == 0.0, axis=1)), "neither a shift nor any yaw fits"
    with pytest.raises(ValueError, match="finite"):
        Mixer(airframe).allocate([np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        mixer.check_wrench(0.0, math.inf, 0.0, 0.0)


# -- the attitude geometry ------------------------------------------------------------------------


def test_the_attitude_geometry_agrees_uncompiled():
    """The cascade's own geometry (core.rotations, which it is built from, has its own test)."""
    rng = np.random.default_rng(9)
    for i in range(5000):
        q = _unit(rng.normal(size=4)).tolist()
        qs = _unit(rng.normal(size=4)).tolist()
        if i % 10 == 0:  # near the setpoint: the rotation vector's small-angle branch
            qs = _unit(np.array(q) + rng.normal(0.0, 1e-11, 4)).tolist()
        assert bits(attitude.attitude_error(*q, *qs)) == bits(attitude.attitude_error.py_func(*q, *qs)), (q, qs)
        t = [*rng.normal(0.0, 5.0, 2), float(rng.uniform(0.5, 20.0))]
        yaw = float(rng.uniform(-4.0, 4.0))
        assert bits(attitude.quat_from_thrust_yaw(*t, yaw)) == bits(attitude.quat_from_thrust_yaw.py_func(*t, yaw))


# -- core.pymath, as the controller uses it ------------------------------------------------------


def test_hypot2_is_pythons_hypot():
    """The norm limits cut where CPython's math.hypot says (its algorithm, not the C
    library's, which differs in the last bit for ~0.5 % of arguments)."""
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(20000, 2)) * np.exp(rng.uniform(-30.0, 30.0, size=(20000, 1)))
    special = [(0.0, 0.0), (-0.0, 3.0), (math.inf, math.nan), (math.nan, 1.0), (5e-324, 1e-320), (1e308, 1e308)]
    # Both coordinates subnormal: CPython's rule changed in 3.12 (hypot2 follows the running one).
    tiny = rng.uniform(0.0, 2.2e-308, size=(2000, 2))
    special += [tuple(p) for p in tiny.tolist()] + [(2.2e-308, 1e-310), (4e-320, 4e-320)]
    for x, y in [*xs.tolist(), *special]:
        expected, got = math.hypot(x, y), hypot2(x, y)
        assert got == expected or (math.isnan(got) and math.isnan(expected)), (x, y)
