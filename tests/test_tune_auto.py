"""Automatic gains (sim.tuning.autotune): they meet the method's targets, load, and fly as predicted."""

from __future__ import annotations

from dataclasses import replace

import pytest

from controllers.gains import load_gains
from sim.tuning.autotune import INNER_LOOP, TuningTargets, autotune, gains_yaml, tune_block
from sim.tuning.linear_models import PlantConstants
from sim.scenario import load_sim_scenario
from sim.tuning.report import evaluate
from sim.plant.vehicle import VehicleParams, load_model

# The search reads crossovers and margins off a 400-point-per-decade grid, python-control
# off its own interpolation of the same response: they agree to these (measured ~1e-5).
CROSSOVER_RTOL = 1e-3
PHASE_TOL_DEG = 0.05


@pytest.fixture(scope="module")
def tuned():
    constants = PlantConstants.from_params(VehicleParams.from_model(load_model()))
    return autotune(constants, load_gains())


@pytest.fixture(scope="module")
def report(tuned):
    return evaluate(tuned.gains, gains_source="auto")


def test_every_block_is_tuned_and_the_limits_are_kept(tuned):
    base = load_gains()
    assert [t.key for t in tuned.loops] == [
        "rate.roll_pitch", "attitude.roll_pitch", "velocity.xy", "position.xy",
        "rate.yaw", "attitude.yaw", "velocity.z", "position.z",
    ]
    g = tuned.gains
    assert g.rates == base.rates and g.limits == base.limits
    for section, block in (("rate", "roll_pitch"), ("velocity", "z"), ("position", "xy")):
        new, old = getattr(getattr(g, section), block), getattr(getattr(base, section), block)
        assert (new.epsilon, new.integrator_limit, new.output_limit, new.d_cutoff_hz) == (
            old.epsilon, old.integrator_limit, old.output_limit, old.d_cutoff_hz)
    # No derivative where the defaults have no derivative filter.
    assert g.rate.yaw.kd == 0.0 and g.velocity.z.kd == 0.0 and g.attitude.roll_pitch.kd == 0.0


def test_the_tuned_loops_meet_the_methods_targets(tuned, report):
    t: TuningTargets = tuned.targets
    rows = {r.name: r for r in report.loops}
    for r in report.loops:
        m = r.analysis.margins
        assert r.analysis.stable, r.name
        assert m.phase_margin_deg >= t.phase_margin_deg - PHASE_TOL_DEG, (r.name, m.phase_margin_deg)
        assert m.gain_margin_db >= t.gain_margin_db, (r.name, m.gain_margin_db)
        assert m.gain_margin_lower_db <= t.gain_margin_lower_db, (r.name, m.gain_margin_lower_db)
        assert m.stability_margin >= t.stability_margin - 1e-3, (r.name, m.stability_margin)
        assert r.analysis.step.metrics.overshoot_pct <= t.max_overshoot_pct + 0.5, r.name
        # Each inner loop at least 4x faster: its closed-loop bandwidth over this
        # loop's crossover.
        if r.name in INNER_LOOP:
            inner_bw = rows[INNER_LOOP[r.name]].analysis.bandwidth_rad_s
            assert inner_bw >= t.separation * m.crossover_rad_s * (1.0 - CROSSOVER_RTOL), r.name
            assert r.separation == pytest.approx(inner_bw / m.crossover_rad_s)


def test_the_tuned_loops_fly_as_predicted(report):
    for r in report.loops:
        lin, sim = r.analysis.step.metrics, r.simulated.metrics
        assert abs(lin.overshoot_pct - sim.overshoot_pct) <= 5.0, (r.name, lin, sim)  # measured <= 0.25


def test_the_written_gains_load_through_load_gains_and_a_scenario(tuned, tmp_path):
    path = tmp_path / "auto_gains.yaml"
    path.write_text(gains_yaml(tuned.gains, "written by a test\nsecond line"), encoding="utf-8")
    assert path.read_text().startswith("# written by a test\n# second line\n")
    assert load_gains(path) == tuned.gains
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        "targets:\n  - {name: a, x: 0, y: 0}\n  - {name: b, x: 30, y: 40}\n"
        f"controller:\n  gains_file: {path.name}\n", encoding="utf-8")
    assert load_sim_scenario(scenario).gains == tuned.gains


def test_a_slower_motor_gets_a_slower_rate_loop_with_the_same_margins():
    # The rate loop's crossover is capped at 1.5 / tau (MOTOR_CORNER_FACTOR_MAX): twice
    # the motor lag, half the crossover, and the phase margin target still met.
    params = VehicleParams.from_model(load_model())
    targets = TuningTargets()
    results = {}
    for tau in (0.05, 0.1):
        constants = replace(PlantConstants.from_params(params), motor_tau_s=tau)
        results[tau] = tune_block(constants, load_gains(), "rate_pitch", targets)
    assert results[0.05].crossover_rad_s <= 30.0 + 1e-9 and results[0.1].crossover_rad_s <= 15.0 + 1e-9
    assert results[0.1].crossover_rad_s < 0.6 * results[0.05].crossover_rad_s  # measured: 15.0 vs 28.3 rad/s
    for r in results.values():
        assert r.margins.phase_margin_deg >= targets.phase_margin_deg
