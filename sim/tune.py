"""``python -m sim.tune``: each loop's margins and predicted step beside the same step in MuJoCo.

For every loop of the cascade (or those named with ``--loop``; see
:data:`sim.tuning.linear_models.LOOPS`: rate_roll, rate_pitch, rate_yaw, roll, pitch, yaw,
velocity, position, vertical_velocity, altitude) it prints the linear model's crossover,
phase margin, both gain margins, closed-loop bandwidth, the bandwidth separation from the
loop inside, and the predicted overshoot and settling time of a small step beside those
of the same step flown in MuJoCo on the true state with that loop isolated.

Gains: ``controllers/gains.yaml``, then the scenario's ``controller`` section (its gains
file, inline gains and rates; the scenario's ``physics.rate_hz`` sets the timestep), then
``--gains FILE``, each merged over the one before key by key.

``--auto`` tunes every block by the method of :mod:`sim.tuning.autotune` (loop shaping on the
same models; ``--loop`` then only selects what is reported), reports the tuned gains'
loops, and ``--write FILE`` writes the gains reported (tuned or not) as a complete gains
YAML that ``controllers.gains.load_gains`` and a scenario's ``controller.gains_file``
accept. ``--json`` prints ``{"loops": {NAME: {...}}}`` instead of the table (fields: see
:meth:`sim.tuning.report.LoopReport.to_json`; non-finite numbers, such as the lower gain margin
of a loop that has none, are null). ``--out FILE.rrd`` records, per loop, the predicted
and the flown step response on one timeline so that they overlay in the rerun viewer
(:func:`sim.recorder.record_tuning`).

With the vertical velocity loop reported (the default), the two forms of the integral
separation (issue 16 part 6) are flown on one step that crosses its epsilon with a trim in
the integrator (:func:`sim.tuning.loop_steps.compare_separation`): two lines after the
table, ``"separation"`` in the JSON. The beta form's commanded acceleration steps down by
the whole trim at the step and the velocity dips below conditional integration's until
the error is back within epsilon: the bump.

Exit codes: 0 done; 1 a loop's closed loop is unstable, or ``--auto`` found no gains
meeting its targets; 2 bad input or usage (one line on stderr naming the file and field,
no traceback; the output files are checked before any work); 141 (128 + SIGPIPE) for a
success whose reader of stdout went away before the output was written.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from planner.cli_support import OneLineParser, Stdout, unwritable, usage_error
from controllers.gains import DEFAULT_GAINS_PATH, GainsError, gains_from_layers, read_gains_file
from planner.scenario import ScenarioError
from sim.tuning.autotune import AutoTuneError, TuningTargets, autotune, gains_yaml
from sim.tuning.linear_models import LOOPS, LinearModelError, PlantConstants
from sim.tuning.loop_steps import SEPARATION_LOOP, compare_separation
from sim.tuning.report import TuningReport, evaluate, finite_or_none
from sim.plant.vehicle import Vehicle, VehicleParams, load_model
from sim.scenario import load_sim_scenario

PROG = "python -m sim.tune"
EXIT_FAILED = 1


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description="Linear loop analysis of the cascade beside MuJoCo steps; automatic gains.")
    p.add_argument("scenario", nargs="?", help="scenario YAML (its controller and physics sections)")
    p.add_argument("--loop", nargs="+", action="extend", choices=list(LOOPS), metavar="NAME",
                   help=f"loops to report (default: all): {', '.join(LOOPS)}")
    p.add_argument("--gains", metavar="FILE", help="gains YAML merged over the defaults and the scenario's")
    p.add_argument("--auto", action="store_true", help="tune every block (sim.tuning.autotune) and report the tuned gains")
    p.add_argument("--write", metavar="FILE", help="write the reported gains as a complete gains YAML")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--out", metavar="FILE.rrd", help="record the linear and simulated responses with rerun")
    return p


def _load(args) -> tuple:
    """The compiled model, the gains and their source name (raises ScenarioError/GainsError)."""
    model = load_model()
    layers = [(str(DEFAULT_GAINS_PATH), read_gains_file(DEFAULT_GAINS_PATH))]
    source = "controllers/gains.yaml"
    if args.scenario is not None:
        sim = load_sim_scenario(args.scenario)
        model.opt.timestep = sim.physics.timestep_s
        # The scenario's merged gains, as one layer over the defaults.
        layers.append((str(args.scenario), asdict(sim.gains)))
        source = f"{args.scenario} (controller section)"
    if args.gains is not None:
        layers.append((str(args.gains), read_gains_file(args.gains)))
        source = str(args.gains)
    return model, gains_from_layers(layers), source


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 done, 1 unstable or not tunable, 2 bad input)."""
    args = build_parser().parse_args(argv)
    if args.out is not None and Path(args.out).suffix != ".rrd":
        return usage_error(PROG, f"--out {args.out}: expected a .rrd file")
    if problem := unwritable((args.write, "--write"), (args.out, "--out")):
        return usage_error(PROG, problem)
    try:
        model, gains, source = _load(args)
    except (ScenarioError, GainsError) as err:
        return usage_error(PROG, str(err))

    tuned = None
    try:
        if args.auto:
            constants = PlantConstants.from_params(VehicleParams.from_model(model))
            tuned = autotune(constants, gains, TuningTargets())
            gains, source = tuned.gains, f"sim.tuning.autotune, starting from {source}"
        report = evaluate(gains, args.loop, model=model, gains_source=source)
        separation = None
        if (args.loop is None or SEPARATION_LOOP in args.loop) and gains.velocity.z.epsilon is not None \
                and gains.velocity.z.ki > 0.0:
            separation = compare_separation(gains, vehicle=Vehicle(model))
    except LinearModelError as err:  # named in the last layer of gains
        where = (f"{args.gains}: " if args.gains is not None else f"{args.scenario}: controller."
                 if args.scenario is not None else f"{DEFAULT_GAINS_PATH}: ")
        return usage_error(PROG, f"{where}{err}")
    except AutoTuneError as err:
        print(f"{PROG}: {err}", file=sys.stderr)
        return EXIT_FAILED

    if args.write is not None:
        header = _header(report, tuned)
        Path(args.write).write_text(gains_yaml(gains, header), encoding="utf-8")
    if args.out is not None:
        from sim.recorder import record_tuning  # rerun is imported by sim.recorder alone

        record_tuning(args.out, report)

    stdout = Stdout()
    if args.json:
        doc = report.to_json()
        if tuned is not None:
            doc["auto"] = {
                "targets": asdict(tuned.targets),
                "blocks": {t.key: {"kp": t.gains.kp, "ki": t.gains.ki, "kd": t.gains.kd,
                                   "crossover_rad_s": t.crossover_rad_s,
                                   "crossover_limit_rad_s": finite_or_none(t.crossover_limit_rad_s)}
                           for t in tuned.loops},
            }
        if separation is not None:
            b = separation.bump
            doc["separation"] = {"loop": SEPARATION_LOOP, "step_m_s": separation.amplitude,
                                 "epsilon_m_s": separation.epsilon, "trim_m_s2": separation.trim_m_s2,
                                 "acc_step_beta_less_conditional_m_s2": float(separation.acc_z_m_s2["beta"][0]
                                                                              - separation.acc_z_m_s2["conditional"][0]),
                                 "bump_min_m_s": float(b.min()), "bump_min_t_s": float(separation.time_s[b.argmin()])}
        stdout.print(json.dumps(doc, indent=2, allow_nan=False))
    else:
        stdout.print(f"{PROG}: gains {source}; physics {report.physics_rate_hz:g} Hz; "
                     "steps flown on the true state with the loop isolated")
        if tuned is not None:
            stdout.print(_tuned_lines(tuned))
        stdout.print(report.table())
        if separation is not None:
            stdout.print(separation.table())
        if args.write is not None:
            stdout.print(f"{PROG}: gains written to {args.write}")
    return stdout.status(0 if all(r.analysis.stable for r in report.loops) else EXIT_FAILED)


def _tuned_lines(tuned) -> str:
    t = tuned.targets
    lines = [f"auto: loop shaping, PM >= {t.phase_margin_deg:g} deg, GM >= {t.gain_margin_db:g} dB, "
             f"|1 + L| >= {t.stability_margin:g}, overshoot <= {t.max_overshoot_pct:g} %, "
             f"inner bandwidth >= {t.separation:g} x crossover"]
    for b in tuned.loops:
        lines.append(f"  {b.key:<20} kp {b.gains.kp:<8.4g} ki {b.gains.ki:<8.4g} kd {b.gains.kd:<8.4g}"
                     f" crossover {b.crossover_rad_s:.3g} rad/s")
    return "\n".join(lines)


def _header(report: TuningReport, tuned) -> str:
    lines = ["Gains of the cascade written by python -m sim.tune"
             + (" --auto (sim.tuning.autotune: sequential loop shaping on the sampled-data models)" if tuned else ""),
             f"Gains: {report.gains_source}. Loadable with controllers.gains.load_gains(path) or as a",
             "scenario's controller.gains_file. Per loop: crossover rad/s, phase margin deg, gain margin dB,",
             "overshoot % of a small step (linear / MuJoCo):"]
    for r in report.loops:
        m = r.analysis.margins
        lin = r.analysis.step.metrics.overshoot_pct if r.analysis.step else float("nan")
        sim = r.simulated.metrics.overshoot_pct if r.simulated else float("nan")
        lines.append(f"  {r.name:<18} {m.crossover_rad_s:6.2f} {m.phase_margin_deg:5.1f} {m.gain_margin_db:5.1f}"
                     f"  {lin:5.1f} / {sim:5.1f}")
    return "\n".join(lines)


if __name__ == "__main__":
    from planner.cli_support import survive_closed_stderr

    survive_closed_stderr()
    sys.exit(main())
