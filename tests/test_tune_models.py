"""The loops' linear models: MuJoCo's own linearisation, the PID law, lifting, closed forms."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from controllers.gains import LoopRates, RotationGains, load_gains
from controllers.mixer import Airframe, Mixer
from controllers.pid import PID, PIDGains
from sim.tuning.autotune import _frequency_response, _pid_loop_response
from sim.tuning.linear_models import LOOPS, PlantConstants, hold, loop_model, open_chain, physics_plant, pid_state_space
from sim.tuning.loop_analysis import analyse, frequency_grid, margins
from sim.plant.vehicle import Vehicle

HOVER_M = np.array([0.0, 0.0, 10.0])


@pytest.fixture(scope="module")
def vehicle():
    return Vehicle()


@pytest.fixture(scope="module")
def constants(vehicle):
    return PlantConstants.from_params(vehicle.params)


def _simulate(A, B, C, u):
    x = np.zeros(A.shape[0])
    out = []
    for uk in u:
        out.append(C @ x)
        x = A @ x + B @ np.atleast_1d(uk)
    return np.array(out)


def test_the_controller_airframe_and_the_model_give_unit_effectiveness(vehicle, constants):
    # J^-1 B A J: the controller's inertia scaling and allocation invert the model's
    # geometry exactly (both read from the compiled model).
    for axis in ("roll", "pitch", "yaw", "vertical"):
        assert constants.effectiveness[axis] == pytest.approx(1.0, abs=1e-12)
    # The plant's other constants are MuJoCo's: the actuators' first-order time constant
    # (dyntype filterexact, dynprm[0]), the timestep, the gravity.
    m = vehicle.model
    assert np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_FILTEREXACT)
    assert constants.motor_tau_s == pytest.approx(float(m.actuator_dynprm[0, 0]), rel=1e-15)
    assert np.all(m.actuator_dynprm[:, 0] == m.actuator_dynprm[0, 0])
    assert constants.timestep_s == m.opt.timestep
    assert constants.gravity_m_s2 == pytest.approx(-float(m.opt.gravity[2]), rel=1e-15)


@pytest.mark.parametrize(
    ("axis", "wrench", "outputs"),
    [
        # axis, wrench row, [(plant output, FD state index)]: FD x = [dq (6), qvel (6), act (4)];
        # free joint: translation in world axes, rotation in body axes.
        ("pitch", 2, [("omega", 10), ("angle", 4), ("vel", 6), ("pos", 0)]),
        ("roll", 1, [("omega", 9), ("angle", 3), ("vel", 7), ("pos", 1)]),
        ("yaw", 3, [("omega", 11), ("angle", 5)]),
        ("vertical", 0, [("vel", 8), ("pos", 2)]),
    ],
)
def test_the_physics_plant_matches_mujocos_finite_difference_linearisation(vehicle, constants, axis, wrench, outputs):
    m, d = vehicle.model, vehicle.data
    vehicle.reset(HOVER_M, airborne=True)
    nx = 2 * m.nv + m.na
    A = np.zeros((nx, nx))
    B = np.zeros((nx, m.nu))
    mujoco.mjd_transitionFD(m, d, 1e-6, True, A, B, None, None)
    airframe = Airframe.from_params(vehicle.params)
    # One unit of the plant's input (rad/s^2, or m/s^2 vertically) as rotor thrusts.
    scale = airframe.mass_kg if axis == "vertical" else airframe.inertia_body_kg_m2[wrench - 1, wrench - 1]
    b_ctrl = Mixer(airframe).allocation[:, wrench] * scale
    depth = outputs[-1][0]
    plant = physics_plant(constants, axis, depth)
    u = np.zeros(200)
    u[:100] = 1.0  # a 0.2 s pulse, then 0.2 s of coasting
    ours = _simulate(plant.A, plant.B, plant.C, u)
    fd = _simulate(A, (B @ b_ctrl)[:, None], np.eye(nx), u)
    for name, index in outputs:
        y, ref = ours[:, plant.outputs.index(name)], fd[:, index]
        # FD with eps 1e-6 (centred): measured 4e-9 of the peak, 1.0e-6 for the vertical
        # position (the FD's error on the integral of gravity's step); bound 3e-6.
        assert np.abs(y - ref).max() <= 3e-6 * np.abs(ref).max(), (name, np.abs(y - ref).max() / np.abs(ref).max())


def test_the_pid_state_space_is_the_controllers_pid_in_its_linear_range():
    rng = np.random.default_rng(3)
    dt = 0.004
    for rate_input in (False, True):
        gains = PIDGains(kp=2.0, ki=3.0, kd=0.4, d_cutoff_hz=20.0)
        pid = PID(gains)
        ss = pid_state_space(gains, dt, rate_input=rate_input)
        r, y, yd = rng.normal(size=(3, 300)) * 0.1
        # The PID's first update has no past: its derivative is then the raw one (0 when
        # differencing), unfiltered. The model starts in the state that gives the same:
        # states [integral, (last y,) filtered derivative].
        x = np.zeros(ss.A.shape[0])
        if rate_input:
            x[1] = yd[0]
        else:
            x[1] = y[0]
        for k in range(300):
            v = np.array([r[k], y[k], yd[k]])
            u_model = (ss.C @ x + ss.D @ v).item()
            u_pid = pid.update(r[k], y[k], dt, measurement_rate=yd[k] if rate_input else None)
            assert u_model == pytest.approx(u_pid, abs=1e-12)
            x = ss.A @ x + ss.B @ v


def test_holding_the_input_lifts_the_system_exactly(constants):
    plant = physics_plant(constants, "pitch", "pos")
    lifted = hold(plant, 10)
    u_slow = np.sin(np.arange(30) * 0.3)
    slow = _simulate(lifted.A, lifted.B, lifted.C, u_slow[:, None])
    fast = _simulate(plant.A, plant.B, plant.C, np.repeat(u_slow, 10)[:, None])
    np.testing.assert_allclose(slow, fast[::10], rtol=0, atol=1e-12)


def test_margins_of_a_sampled_integrator_with_a_one_step_delay_match_the_closed_form():
    """With an instantaneous motor, the rate loop at the physics rate under P control is
    ``L = kp T / (z (z - 1))``: crossover ``(2/T) asin(kp T / 2)``, phase margin
    ``90 deg - 1.5 w_c T``, phase crossover ``pi / (3T)`` with gain margin ``1 / (kp T)``."""
    T, kp = 0.002, 40.0
    constants = PlantConstants(T, 1e-12, 9.80665, 9.80665, {"roll": 1.0, "pitch": 1.0, "yaw": 1.0, "vertical": 1.0})
    g = load_gains()
    p_only = PIDGains(kp=kp)
    g = replace(g, rates=LoopRates(rate_hz=500, attitude_hz=250, position_hz=50),
                rate=RotationGains(p_only, p_only))
    m = margins(loop_model(constants, g, "rate_roll"))
    wc = 2.0 / T * math.asin(kp * T / 2.0)
    assert m.crossover_rad_s == pytest.approx(wc, rel=1e-4)
    assert m.phase_margin_deg == pytest.approx(90.0 - math.degrees(1.5 * wc * T), abs=0.01)
    assert m.phase_crossover_rad_s == pytest.approx(math.pi / (3.0 * T), rel=1e-4)
    assert m.gain_margin_db == pytest.approx(-20.0 * math.log10(kp * T), abs=0.01)
    assert m.gain_margin_lower_db == -math.inf


def test_the_search_s_frequency_response_is_the_state_space_loop(constants):
    g = load_gains()
    for name in LOOPS:
        inner, level = open_chain(constants, g, name)
        w = frequency_grid(inner.dt)[::50]
        names = tuple(filter(None, (level.measured, level.measured_rate)))
        H = _frequency_response(inner, names, w)
        fast = _pid_loop_response(H[0], H[1] if level.measured_rate else None, level, level.gains, w, inner.dt)
        ref = np.asarray(loop_model(constants, g, name).loop.to_ss().frequency_response(w).complex).reshape(-1)
        np.testing.assert_allclose(fast, ref, rtol=1e-7, atol=1e-12)


def test_every_loop_has_unit_dc_gain_and_a_stable_closed_loop(constants):
    g = load_gains()
    for name in LOOPS:
        a = analyse(loop_model(constants, g, name))
        assert a.stable
        assert a.step.dc_gain == pytest.approx(1.0, abs=1e-9)
        assert a.step.response[-1] == pytest.approx(1.0, abs=0.02)  # settled within the 2 % band
