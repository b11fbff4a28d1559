"""The shipped default gains, loop by loop: margins, and the linear prediction against MuJoCo.

One evaluation (:func:`sim.tuning.evaluate`: every loop's sampled-data model, its
margins, and the same small step flown in MuJoCo on the true state with the loop
isolated) is shared by the tests of this module.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.gains import load_gains
from sim.linear_models import LOOPS
from sim.tuning import evaluate


@pytest.fixture(scope="module")
def report():
    return evaluate(load_gains(), gains_source="defaults")


def test_every_loop_of_the_defaults_has_at_least_45_degrees_of_phase_margin(report):
    assert [r.name for r in report.loops] == list(LOOPS)
    for r in report.loops:
        m = r.analysis.margins
        assert r.analysis.stable, r.name
        # Measured: 48.2 deg (velocity) to 70.4 deg (altitude).
        assert m.phase_margin_deg >= 45.0, (r.name, m.phase_margin_deg)
        # Upper gain margins of 6.3 dB (velocity) to 32 dB; no loop is conditionally stable.
        assert m.gain_margin_db >= 6.0, (r.name, m.gain_margin_db)
        assert m.gain_margin_lower_db == -math.inf


def test_the_attitude_loop_has_the_figures_gains_yaml_quotes(report):
    # controllers/gains.yaml: "a crossover of 7.7 rad/s with 59 deg of phase margin".
    m = {r.name: r.analysis.margins for r in report.loops}["roll"]
    assert m.crossover_rad_s == pytest.approx(7.7, rel=0.02)  # 7.64 rad/s
    assert m.phase_margin_deg == pytest.approx(59.0, abs=1.0)  # 59.4 deg


def test_linear_and_simulated_overshoots_of_a_small_step_agree_within_5_points(report):
    for r in report.loops:
        lin, sim = r.analysis.step.metrics, r.simulated.metrics
        # Measured: within 0.11 points (vertical velocity: quadratic drag, which the
        # linearisation about hover drops).
        assert abs(lin.overshoot_pct - sim.overshoot_pct) <= 5.0, (r.name, lin, sim)
        # Settling: the linear response is sampled at the loop's rate (up to 20 ms
        # coarser); the drag's 1e-4 m/s moves the vertical velocity's slow tail across
        # the 2 % band edge 0.24 s earlier.
        assert abs(lin.settling_s - sim.settling_s) <= 0.3, (r.name, lin, sim)


def test_the_simulated_step_follows_the_predicted_one_sample_by_sample(report):
    """The models are MuJoCo's own discretisation: at the loop's sample instants the
    flown response is the predicted one to 0.2 % of the step (measured: 1e-13 for the
    rate, yaw and altitude loops; 1.4e-4 for roll and pitch, the attitude's rotation
    vector at 2.6 deg; 1e-3 for the vertical velocity, drag)."""
    for r in report.loops:
        p, s = r.analysis.step, r.simulated
        keep = p.time_s <= s.time_s[-1] + 1e-9
        idx = np.round(p.time_s[keep] / (s.time_s[1] - s.time_s[0])).astype(int)
        error = np.abs(s.response[idx] - r.plan.amplitude * p.response[keep]).max()
        assert error <= 2e-3 * r.plan.amplitude, (r.name, error / r.plan.amplitude)


def test_the_steps_are_small_enough_to_stay_linear(report):
    for r in report.loops:
        if r.name in ("position", "altitude"):
            # The position loops' 5 cm integral separation bounds their steps to 2.5 cm.
            assert r.plan.amplitude == pytest.approx(0.025) and r.plan.limited_by.endswith(".epsilon")
        # A rate step turns the airframe by 0.2 rad at most; any other step tilts it by
        # 3 deg at most.
        bound = 0.2 if r.name in ("rate_roll", "rate_pitch") else 0.05
        assert r.simulated.max_tilt_rad <= bound + 1e-3, r.name
