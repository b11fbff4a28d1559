"""sim.tune's comparison of the two integral-separation forms (issue 16 part 6), checked
against the PID formula u = Kp e + beta Ki int(e) + g (the vertical velocity loop, kd 0):
conditional integration keeps the frozen integral in the output (beta = 1 always), the
paper's form drops it while |e| > epsilon (beta = 0)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from controllers.gains import load_gains
from sim.plant.vehicle import Vehicle
from sim.tune import main
from sim.tuning.loop_steps import SEPARATION_TRIM_FRACTION, compare_separation


@pytest.fixture(scope="module")
def comparison():
    return compare_separation(load_gains(), vehicle=Vehicle())


def test_each_form_commands_the_formula_at_every_tick_of_the_vertical_loop(comparison):
    c, g = comparison, load_gains()
    block, gravity = g.velocity.z, Vehicle().params.gravity_m_s2
    assert c.trim_m_s2 == pytest.approx(SEPARATION_TRIM_FRACTION * gravity, rel=1e-12)
    ticks = int(round((1.0 / g.rates.position_hz) / (c.time_s[1] - c.time_s[0])))
    for form, beta in (("conditional", 1.0), ("beta", 0.0)):
        error = c.amplitude - c.response[form]  # v_sp - v (the vehicle starts at rest)
        k = np.arange(0, len(error), ticks)
        outside = np.abs(error[k]) > c.epsilon  # the integrator frozen at the trim
        assert outside[:3].all()  # the step starts at 2 epsilon of error
        k = k[outside]
        expected = block.kp * error[k] + beta * c.trim_m_s2 + gravity
        # Float64 rounding only: the same sums in another order.
        np.testing.assert_allclose(c.acc_z_m_s2[form][k], expected, rtol=0, atol=1e-9)


def test_the_beta_form_bumps_down_where_the_error_is_beyond_epsilon_and_rejoins(comparison):
    c = comparison
    # At the step both flights have the same error: the difference is -Ki int(e), the trim.
    assert c.acc_z_m_s2["beta"][0] - c.acc_z_m_s2["conditional"][0] == pytest.approx(-c.trim_m_s2, abs=1e-9)
    b = c.bump
    # The missing trim decelerates the climb: the dip is at least the trim over the first
    # position tick (0.02 s: ~0.02 m/s) and at most the trim over the time the error is
    # outside epsilon in the beta flight (the loop pulls back meanwhile). Measured -0.12 m/s
    # at 0.25 s.
    outside = np.abs(c.amplitude - c.response["beta"]) > c.epsilon
    t_out = float(c.time_s[np.argmin(outside)])  # first time within epsilon
    assert -c.trim_m_s2 * t_out <= b.min() <= -c.trim_m_s2 * 0.02
    assert c.time_s[np.argmin(b)] >= t_out - 0.02
    # The integral re-enters within epsilon: both settle to the same velocity (measured
    # 1 mm/s apart after 4 s, against the 0.12 m/s dip).
    assert abs(b[-1]) <= 0.05 * abs(b.min())


def test_sim_tune_prints_the_bump_beside_the_table(capsys):
    assert main(["--loop", "vertical_velocity"]) == 0
    out = capsys.readouterr().out
    assert "integral separation:" in out and "beta less conditional" in out
    assert main(["--loop", "vertical_velocity", "--json"]) == 0
    sep = json.loads(capsys.readouterr().out)["separation"]
    assert sep["acc_step_beta_less_conditional_m_s2"] == pytest.approx(-sep["trim_m_s2"], abs=1e-9)
    assert sep["bump_min_m_s"] < 0.0
    assert main(["--loop", "altitude", "--json"]) == 0  # not asked for: not flown
    assert "separation" not in json.loads(capsys.readouterr().out)
