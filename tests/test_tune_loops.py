"""The shipped default gains, loop by loop: margins, and the linear prediction against MuJoCo.

One evaluation (:func:`sim.tuning.report.evaluate`: every loop's sampled-data model, its
margins, and the same small step flown in MuJoCo on the true state with the loop
isolated) is shared by the tests of this module. The rate and attitude loops' margins are
also computed here independently of :mod:`sim.tuning.linear_models` and :mod:`sim.tuning.loop_analysis`:
a continuous-time plant from the MuJoCo model's numbers, discretised by python-control,
the PID laws written as transfer functions, composed frequency by frequency.
"""

from __future__ import annotations

import math
import warnings

import control as ct
import mujoco
import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.gains import load_gains
from controllers.mixer import Airframe
from sim.tuning.linear_models import LOOPS
from sim.tuning.report import evaluate
from sim.plant.vehicle import VehicleParams, load_model

# The Pade approximant of the half physics step by which MuJoCo's semi-implicit Euler
# lags the angular rate (below); order 3 is exact to 1e-9 rad of phase up to Nyquist.
_PADE_ORDER = 3


@pytest.fixture(scope="module")
def report():
    return evaluate(load_gains(), gains_source="defaults")


@pytest.fixture(scope="module")
def hand_margins():
    return _hand_built_roll_margins()


def _hand_built_roll_margins() -> dict[str, tuple[float, float, float]]:
    """(crossover rad/s, phase margin deg, gain margin dB) of the roll rate loop and the
    roll attitude loop, from the model's numbers and the default gains.

    Plant, from the MuJoCo model: the rotors' first-order lag ``tau`` (the actuators'
    ``dynprm``), the airframe's inertia about the centre of mass (MuJoCo's joint-space
    inertia at rest, the translation eliminated: ``J = M_rr - M_rt M_tt^-1 M_tr``), the
    controller's inertia ``J_c`` (it commands torque ``J_c alpha``), so ``omega / alpha_cmd
    = (J_c / J) / (s (tau s + 1))`` and ``angle = omega / s``. MuJoCo's semi-implicit Euler
    takes a step's velocity from the force at the step's start, a lag of half a step
    ``dt / 2`` against the exact integral, and the position from the new velocity, which
    cancels it: the rate sensed lags by ``dt / 2``, the angle does not. Sampled with a
    zero-order hold at the loops' period (the controller's output is held, applied at once).

    Controller, from controllers/pid.py's law at period ``T``: ``kp + ki T z / (z - 1)`` on
    the error, the derivative of the measurement differenced, ``(1 - 1/z) / T``, through
    the filter ``alpha z / (z - (1 - alpha))``, ``alpha = 1 - exp(-2 pi f_c T)``.
    """
    model = load_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inertia_com = full[3:, 3:] - full[3:, :3] @ np.linalg.solve(full[:3, :3], full[:3, 3:])
    assert np.all(model.actuator_dynprm[:, 0] == model.actuator_dynprm[0, 0])
    tau, dt = float(model.actuator_dynprm[0, 0]), float(model.opt.timestep)
    controller_inertia = Airframe.from_params(VehicleParams.from_model(model)).inertia_body_kg_m2
    b = controller_inertia[0, 0] / inertia_com[0, 0]

    gains = load_gains()
    assert gains.rates.rate_hz == gains.rates.attitude_hz  # one period for both: no lifting here
    assert gains.attitude.roll_pitch.kd == 0.0  # the attitude loop's law below has no derivative
    period = 1.0 / gains.rates.rate_hz
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control on a strictly proper c2d
        delay = ct.tf(*ct.pade(dt / 2.0, _PADE_ORDER))
        rate_plant = ct.c2d(ct.tf([b], [tau, 1.0, 0.0]) * delay, period, "zoh")
        angle_plant = ct.c2d(ct.tf([b], [tau, 1.0, 0.0, 0.0]), period, "zoh")

    def pid_on_error(g, z):
        return g.kp + g.ki * period * z / (z - 1.0)

    def derivative_on_measurement(g, z):
        alpha = 1.0 - math.exp(-2.0 * math.pi * g.d_cutoff_hz * period)
        return g.kd * alpha * z / (z - (1.0 - alpha)) * (1.0 - 1.0 / z) / period

    rate, attitude = gains.rate.roll_pitch, gains.attitude.roll_pitch

    def loops(w):
        z = np.exp(1j * w * period)
        pw, pa = rate_plant(z), angle_plant(z)
        c, d = pid_on_error(rate, z), derivative_on_measurement(rate, z)
        rate_loop = (c + d) * pw  # broken at the rate PID's output
        # Broken at the attitude PID's output, the rate loop closed: u = c (r - w) - d w.
        attitude_loop = pid_on_error(attitude, z) * c * pa / (1.0 + rate_loop)
        return {"rate_roll": rate_loop, "roll": attitude_loop}

    nyquist = 0.999 * math.pi / period
    out = {}
    for name in ("rate_roll", "roll"):
        def gain(w):
            return abs(loops(w)[name]) - 1.0

        # One gain crossover: |L| falls monotonically from far above 1 to far below.
        grid = np.geomspace(0.1, nyquist, 4000)
        mags = np.array([gain(w) for w in grid])
        assert mags[0] > 0.0 > mags[-1] and np.all(np.diff(mags) < 0.0)
        k = int(np.nonzero(mags < 0.0)[0][0])
        wc = brentq(gain, grid[k - 1], grid[k])
        pm = 180.0 + math.degrees(np.angle(loops(wc)[name]))
        # The phase crossover (-180 deg, the phase unwrapped from the gain crossover up).
        grid = np.geomspace(wc, nyquist, 4000)
        angles = np.unwrap(np.angle([loops(w)[name] for w in grid]))
        k = int(np.nonzero(angles <= -math.pi)[0][0])
        w180 = brentq(lambda w: np.interp(w, grid, angles) + math.pi, grid[k - 1], grid[k])
        out[name] = (wc, pm, -20.0 * math.log10(abs(loops(w180)[name])))
    return out


def test_every_loop_of_the_defaults_has_at_least_45_degrees_of_phase_margin(report):
    # The design's rule for every loop (a requirement, not a measured value): >= 45 deg of
    # phase margin and >= 6 dB of gain margin, no conditionally stable loop.
    assert [r.name for r in report.loops] == list(LOOPS)
    for r in report.loops:
        m = r.analysis.margins
        assert r.analysis.stable, r.name
        # Measured: 46.0 deg (velocity) to 70.4 deg (altitude).
        assert m.phase_margin_deg >= 45.0, (r.name, m.phase_margin_deg)
        # Upper gain margins of 6.3 dB (velocity) to 32 dB; no loop is conditionally stable.
        assert m.gain_margin_db >= 6.0, (r.name, m.gain_margin_db)
        assert m.gain_margin_lower_db == -math.inf


@pytest.mark.parametrize("name", ["rate_roll", "roll"])
def test_the_rate_and_attitude_margins_equal_a_hand_built_model(report, hand_margins, name):
    """sim.tune's margins against the transfer functions built here (see
    :func:`_hand_built_roll_margins`). Measured: rate loop 16.163 vs 16.161 rad/s, 58.177
    vs 58.185 deg, 30.45 vs 30.68 dB; attitude 7.083 vs 7.083 rad/s, 61.850 vs 61.850 deg,
    10.646 vs 10.649 dB. Tolerances: 0.3 % of the crossover and 0.1 deg (4-5x those); 0.5 dB
    of gain margin, whose phase crossover (246 rad/s for the rate loop, a third of
    Nyquist) is where modelling the Euler step as a pure half-step delay is roughest."""
    m = {r.name: r.analysis.margins for r in report.loops}[name]
    wc, pm, gm = hand_margins[name]
    assert m.crossover_rad_s == pytest.approx(wc, rel=3e-3)
    assert m.phase_margin_deg == pytest.approx(pm, abs=0.1)
    assert m.gain_margin_db == pytest.approx(gm, abs=0.5)


def test_the_figures_gains_yaml_quotes_are_the_hand_built_models(hand_margins):
    """controllers/gains.yaml quotes the attitude loop at "a crossover of 7.1 rad/s with 62
    deg of phase margin" and the rate loop at "58 deg of phase margin at a crossover of 16
    rad/s and a gain margin of 30 dB": each to its last digit (half a unit; the rate
    loop's gain margin to 1 dB). Measured: 7.083 rad/s, 61.85 deg; 16.16 rad/s, 58.19 deg,
    30.7 dB."""
    wc, pm, _ = hand_margins["roll"]
    assert wc == pytest.approx(7.1, abs=0.05) and pm == pytest.approx(62.0, abs=0.5)
    wc, pm, gm = hand_margins["rate_roll"]
    assert wc == pytest.approx(16.0, abs=0.5) and pm == pytest.approx(58.0, abs=0.5)
    assert gm == pytest.approx(30.0, abs=1.0)


def test_linear_and_simulated_steps_agree_in_overshoot_and_settling(report):
    for r in report.loops:
        lin, sim = r.analysis.step.metrics, r.simulated.metrics
        # Measured: within 0.01 points for the rotational loops, 0.09 (velocity) and 0.10
        # (vertical velocity: quadratic drag, which the linearisation about hover drops);
        # tolerance 0.3 points.
        assert abs(lin.overshoot_pct - sim.overshoot_pct) <= 0.3, (r.name, lin, sim)
        # Settling: the linear response is sampled at the loop's period, so its settling
        # time is known to one period (measured: 2 ms at 250 Hz, 10-18 ms at 50 Hz); the
        # drag's 1e-4 m/s moves the vertical velocity's slow tail across the 2 % band edge
        # 0.236 s earlier (tolerance 0.3 s there).
        bound = 0.3 if r.name == "vertical_velocity" else r.analysis.period_s
        assert abs(lin.settling_s - sim.settling_s) <= bound + 1e-9, (r.name, lin, sim)


# At the sample instants, |flown - predicted| over the step, measured, and the bound (3-10x):
# the rate, yaw and altitude-free rotational loops to rounding (1e-13); roll and pitch
# 1.4e-4 (the attitude's rotation vector at 2.6 deg: not linear in the quaternion); the
# translational loops carry the tilt's cos and, vertically, the quadratic drag.
_SAMPLE_ERROR_BOUND = {"rate_roll": 1e-12, "rate_pitch": 1e-12, "rate_yaw": 1e-12, "yaw": 1e-12,
                       "roll": 5e-4, "pitch": 5e-4, "velocity": 3e-3, "position": 5e-4,
                       "vertical_velocity": 3e-3, "altitude": 5e-4}


def test_the_simulated_step_follows_the_predicted_one_sample_by_sample(report):
    """The models are MuJoCo's own discretisation: at the loop's sample instants the
    flown response is the predicted one (measured, per unit of the step: 8e-14 for the
    rate loops, 4e-15 yaw, 1.4e-4 roll and pitch, 9.3e-4 velocity, 1.4e-4 position,
    1.05e-3 vertical velocity, 9.7e-5 altitude)."""
    assert set(_SAMPLE_ERROR_BOUND) == set(LOOPS)
    for r in report.loops:
        p, s = r.analysis.step, r.simulated
        keep = p.time_s <= s.time_s[-1] + 1e-9
        idx = np.round(p.time_s[keep] / (s.time_s[1] - s.time_s[0])).astype(int)
        error = np.abs(s.response[idx] - r.plan.amplitude * p.response[keep]).max()
        assert error <= _SAMPLE_ERROR_BOUND[r.name] * r.plan.amplitude, (r.name, error / r.plan.amplitude)


def test_the_steps_are_small_enough_to_stay_linear(report):
    gains = load_gains()
    for r in report.loops:
        if r.name in ("position", "altitude"):
            # The position loops' integral separation bounds their steps to half of it.
            eps = gains.position.xy.epsilon if r.name == "position" else gains.position.z.epsilon
            assert r.plan.amplitude == pytest.approx(eps / 2.0) and r.plan.limited_by.endswith(".epsilon")
        # A rate step turns the airframe by 0.2 rad at most; any other step tilts it by
        # 3 deg at most.
        bound = 0.2 if r.name in ("rate_roll", "rate_pitch") else 0.05
        assert r.simulated.max_tilt_rad <= bound + 1e-3, r.name
