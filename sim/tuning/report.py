"""The tuning workflow: each loop's linear analysis beside the same small step flown in MuJoCo.

:func:`evaluate` builds, for each requested loop, the sampled-data model of
:mod:`sim.tuning.linear_models` from the compiled model and the gains, analyses it
(:mod:`sim.tuning.loop_analysis`: crossover, margins, bandwidth, predicted step), sizes a small
step (:func:`sim.tuning.loop_steps.plan_step`) and flies it with the loop isolated
(:func:`sim.tuning.loop_steps.simulate_step`). The result is a :class:`TuningReport` of frozen
:class:`LoopReport` rows, printable as a table or as JSON; ``python -m sim.tune`` is its
command line.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import mujoco

from controllers.gains import CascadeGains
from controllers.mixer import Airframe
from sim.tuning.autotune import inner_bandwidth
from sim.tuning.linear_models import LOOPS, PlantConstants, loop_model
from sim.tuning.loop_analysis import LoopAnalysis, analyse
from sim.tuning.loop_steps import SimulatedStep, StepPlan, plan_step, simulate_step
from sim.plant.vehicle import Vehicle


@dataclass(frozen=True)
class LoopReport:
    """One loop: the linear analysis, the step flown, and how they compare.

    Attributes:
        name: the loop (a key of :data:`sim.tuning.linear_models.LOOPS`).
        gains_key: the dotted key of the loop's own PID block.
        analysis: margins, bandwidth and the unit-step prediction.
        plan: the step's size and length.
        simulated: the MuJoCo step (None when not simulated or unstable).
        separation: closed-loop bandwidth of the loop inside over this loop's crossover
            (inf for an innermost loop).
    """

    name: str
    gains_key: str
    analysis: LoopAnalysis
    plan: StepPlan | None
    simulated: SimulatedStep | None
    separation: float

    @property
    def unit(self) -> str:
        """Unit of the loop's output."""
        return LOOPS[self.name].unit

    def to_json(self) -> dict:
        """The JSON object of ``python -m sim.tune --json`` (non-finite numbers as null)."""
        a = self.analysis
        out = asdict(a.margins)
        del out["crossovers_rad_s"]
        out["bandwidth_rad_s"] = a.bandwidth_rad_s
        lin = a.step.metrics if a.step is not None else None
        sim = self.simulated.metrics if self.simulated is not None else None
        for key in ("overshoot_pct", "settling_s"):
            out[f"{key}_linear"] = getattr(lin, key) if lin else None
            out[f"{key}_sim"] = getattr(sim, key) if sim else None
        out |= {
            "step": self.plan.amplitude if self.plan else None,
            "step_unit": self.unit,
            "step_limited_by": self.plan.limited_by if self.plan else None,
            "stable": a.stable,
            "period_s": a.period_s,
            "separation": self.separation,
            "gains_key": self.gains_key,
        }
        return {k: finite_or_none(v) for k, v in out.items()}


def finite_or_none(v):
    """JSON has no inf or NaN: a non-finite float becomes None (null), anything else is kept."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@dataclass(frozen=True)
class TuningReport:
    """The loops of one gains set.

    Attributes:
        gains: the gains analysed.
        gains_source: where they came from, for display.
        physics_rate_hz: the physics rate of the model flown, Hz.
        loops: one row per loop, in the order requested.
    """

    gains: CascadeGains
    gains_source: str
    physics_rate_hz: float
    loops: tuple[LoopReport, ...]

    def to_json(self) -> dict:
        """``{"loops": {name: {...}}}`` plus the source and the physics rate."""
        return {
            "gains_source": self.gains_source,
            "physics_rate_hz": self.physics_rate_hz,
            "loops": {r.name: r.to_json() for r in self.loops},
        }

    def table(self) -> str:
        """A fixed-width text table, one loop per line."""
        head = (
            f"{'loop':<18} {'crossover':>9} {'PM':>6} {'GM up':>6} {'GM low':>7} {'BW':>7} {'sep':>5}"
            f"  {'step':>16}  {'overshoot %':>13}  {'settling s':>13}\n"
            f"{'':<18} {'rad/s':>9} {'deg':>6} {'dB':>6} {'dB':>7} {'rad/s':>7} {'x':>5}"
            f"  {'':>16}  {'linear':>6} {'sim':>6}  {'linear':>6} {'sim':>6}"
        )
        lines = [head]
        for r in self.loops:
            j = r.to_json()
            step = f"{r.plan.amplitude:.3g} {r.unit}" if r.plan else "-"
            cells = [" ".join(_fmt(j[key], width, digits) for key, width, digits in group) for group in _COLUMNS]
            lines.append(f"{r.name:<18} {cells[0]}  {step:>16}  {cells[1]}  {cells[2]}"
                         + ("" if r.analysis.stable else "  UNSTABLE"))
        return "\n".join(lines)


# The table's columns after the loop's name, in groups: (JSON key, width, decimals).
_COLUMNS = (
    (("crossover_rad_s", 9, 2), ("phase_margin_deg", 6, 1), ("gain_margin_db", 6, 1), ("gain_margin_lower_db", 7, 1),
     ("bandwidth_rad_s", 7, 2), ("separation", 5, 1)),
    (("overshoot_pct_linear", 6, 1), ("overshoot_pct_sim", 6, 1)),
    (("settling_s_linear", 6, 2), ("settling_s_sim", 6, 2)),
)


def _fmt(x: float | None, width: int, digits: int) -> str:
    # No value (a loop not simulated, no lower gain margin, an innermost loop's
    # separation, a response still outside the band at the end): a dash.
    if x is None or not math.isfinite(x):
        return f"{'-':>{width}}"
    return f"{x:{width}.{digits}f}"


def evaluate(
    gains: CascadeGains,
    loops: Sequence[str] | None = None,
    *,
    model: mujoco.MjModel | None = None,
    simulate: bool = True,
    gains_source: str = "gains",
) -> TuningReport:
    """Analyse and fly each loop.

    Args:
        gains: the cascade's gains.
        loops: names from :data:`sim.tuning.linear_models.LOOPS` (default: all, in that order).
        model: the compiled vehicle model (default ``models/quad.xml``), its timestep the
            physics rate flown.
        simulate: also fly the steps in MuJoCo.
        gains_source: a name for the gains, for display.

    Raises:
        KeyError: an unknown loop.
        sim.tuning.linear_models.LinearModelError: rates the model cannot represent.
    """
    vehicle = Vehicle(model)
    constants = PlantConstants.from_params(vehicle.params)
    airframe = Airframe.from_params(vehicle.params)
    rows = []
    for name in LOOPS if loops is None else loops:
        lm = loop_model(constants, gains, name)
        a = analyse(lm)
        plan = sim = None
        if a.step is not None:
            plan = plan_step(lm, a.step, airframe)
            if simulate:
                sim = simulate_step(name, gains, plan.amplitude, plan.duration_s,
                                    final=plan.amplitude * a.step.dc_gain, vehicle=vehicle)
        sep = inner_bandwidth(constants, gains, name) / a.margins.crossover_rad_s if a.stable else math.nan
        rows.append(LoopReport(name, lm.levels[-1].key, a, plan, sim, sep))
    return TuningReport(gains, gains_source, 1.0 / vehicle.params.timestep_s, tuple(rows))
