"""Frequency- and time-domain figures of a loop's linear model (python-control).

For each :class:`sim.tuning.linear_models.LoopModel`:

* **Margins** of the loop transfer function ``L`` (broken at the loop's PID output, the
  loops inside closed): ``control.stability_margins(..., returnall=True)`` on the
  frequency response sampled densely up to the Nyquist frequency (``FRD``): every gain
  crossover and every phase crossover is kept, so a conditionally stable loop (an
  integrator on a double integrator) reports both gain margins, the *upper* (gain may
  rise by this much) and the *lower* (gain may fall by this much, negative dB). The
  crossover reported is the highest gain crossover, the phase margin the smallest over
  all crossovers.
* **Bandwidth** of the closed loop: the first frequency where ``|T|`` falls 3 dB below
  its DC gain (``control.bandwidth`` handles continuous systems only).
* **Step response**: ``control.step_response`` of the closed-loop state space, then
  ``control.step_info`` on that time series with the DC gain as the final value
  (settling: last time outside 2 % of it). python-control's ``minreal`` would need slycot
  for a state-space system, and the transfer-function route loses digits on the 13 states
  of the position loop; the model instead leaves out the PID states the gains do not use,
  so no uncancelled integrator makes the DC gain (and ``step_info``) NaN.

All frequencies are in rad/s: ``L`` is evaluated at ``z = exp(j w T)``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from sim.tuning.linear_models import LoopModel

# Frequency grid of the margins and the bandwidth: points per decade, and the lowest
# frequency (rad/s), far below any crossover of this cascade (the slowest, altitude's,
# is ~1 rad/s; an integrator's zero sits a decade below it).
POINTS_PER_DECADE = 400
LOWEST_FREQUENCY_RAD_S = 1e-3
# The grid stops this fraction short of Nyquist (pi / T), where a sampled system's
# response is real and the phase test of the margins degenerate.
_NYQUIST_FRACTION = 0.999
# Settling band of step_info and of the tests (2 % of the final value).
SETTLING_THRESHOLD = 0.02
# Horizon of the predicted step response: this many time constants of the slowest
# closed-loop pole, within the bounds below (s).
_HORIZON_TIME_CONSTANTS = 8.0
HORIZON_BOUNDS_S = (3.0, 60.0)


def frequency_grid(period_s: float) -> NDArray:
    """Log-spaced frequencies from ``LOWEST_FREQUENCY_RAD_S`` to just below Nyquist, rad/s."""
    top = _NYQUIST_FRACTION * math.pi / period_s
    n = int(POINTS_PER_DECADE * math.log10(top / LOWEST_FREQUENCY_RAD_S)) + 1
    return np.logspace(math.log10(LOWEST_FREQUENCY_RAD_S), math.log10(top), n)


@dataclass(frozen=True)
class Margins:
    """Stability margins of a loop transfer function.

    Attributes:
        crossover_rad_s: the highest gain crossover (|L| = 1), rad/s; NaN if none.
        phase_margin_deg: the smallest phase margin over all gain crossovers, deg.
        gain_margin_db: upper gain margin (the smallest over phase crossovers where
            |L| < 1), dB; inf if the phase never crosses -180 deg there.
        gain_margin_lower_db: lower gain margin (the largest over phase crossovers
            where |L| > 1, negative), dB; -inf if the loop is not conditionally stable.
        phase_crossover_rad_s: frequency of the upper gain margin, rad/s (NaN if none).
        phase_crossover_lower_rad_s: frequency of the lower gain margin, rad/s (NaN if none).
        stability_margin: smallest distance of L from -1 (the modulus margin).
        crossovers_rad_s: every gain crossover, rad/s.
    """

    crossover_rad_s: float
    phase_margin_deg: float
    gain_margin_db: float
    gain_margin_lower_db: float
    phase_crossover_rad_s: float
    phase_crossover_lower_rad_s: float
    stability_margin: float
    crossovers_rad_s: tuple[float, ...]


def margins(model: LoopModel) -> Margins:
    """The margins of ``model.loop`` (see the module docstring)."""
    w = frequency_grid(model.period_s)
    frd = ct.frd(model.loop.to_ss(), w)
    with warnings.catch_warnings():
        # The FRD's spline is evaluated between its points by brentq: quiet about it.
        warnings.simplefilter("ignore")
        gm, pm, sm, w180, wc, _ = ct.stability_margins(frd, returnall=True)
    gm, pm, sm, w180, wc = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (gm, pm, sm, w180, wc))
    gm_db = 20.0 * np.log10(gm) if gm.size else np.array([])
    upper, lower = gm_db > 0.0, gm_db < 0.0
    i_up = int(np.argmin(np.where(upper, gm_db, np.inf))) if upper.any() else None
    i_lo = int(np.argmax(np.where(lower, gm_db, -np.inf))) if lower.any() else None
    return Margins(
        crossover_rad_s=float(wc.max()) if wc.size else math.nan,
        phase_margin_deg=float(pm.min()) if pm.size else math.inf,
        gain_margin_db=float(gm_db[i_up]) if i_up is not None else math.inf,
        gain_margin_lower_db=float(gm_db[i_lo]) if i_lo is not None else -math.inf,
        phase_crossover_rad_s=float(w180[i_up]) if i_up is not None else math.nan,
        phase_crossover_lower_rad_s=float(w180[i_lo]) if i_lo is not None else math.nan,
        stability_margin=float(sm.min()) if sm.size else math.nan,
        crossovers_rad_s=tuple(float(x) for x in np.sort(wc)),
    )


def closed_loop_bandwidth(model: LoopModel) -> float:
    """First frequency where the closed loop's gain is 3 dB below its DC gain, rad/s (inf: none below Nyquist)."""
    T = model.closed.to_ss(model.output)
    dc = abs(float(np.real(ct.dcgain(T))))
    w = frequency_grid(model.period_s)
    mag = np.abs(np.asarray(T.frequency_response(w).complex).reshape(-1))
    target = dc * 10.0 ** (-3.0 / 20.0)
    below = np.nonzero(mag < target)[0]
    if below.size == 0:
        return math.inf
    k = int(below[0])
    if k == 0:
        return float(w[0])

    def excess(x: float) -> float:
        return float(np.abs(np.asarray(T(np.exp(1j * x * model.period_s))).reshape(-1)[0])) - target

    return float(brentq(excess, w[k - 1], w[k]))


@dataclass(frozen=True)
class StepMetrics:
    """Overshoot and settling of a step response, as ``control.step_info`` defines them.

    Attributes:
        overshoot_pct: peak beyond the final value, percent of the final value.
        settling_s: last time outside 2 % of the final value, s after the step; NaN if
            the response has not settled by the end of the record.
    """

    overshoot_pct: float
    settling_s: float


def step_metrics(time_s: NDArray, response: NDArray, final: float) -> StepMetrics:
    """Metrics of a recorded step response (``response`` relative to its start).

    Args:
        time_s: sample times from the step, s, (n,).
        response: the output minus its value before the step, (n,).
        final: the value it should settle at (the step times the DC gain).
    """
    info = ct.step_info(np.asarray(response, dtype=float), np.asarray(time_s, dtype=float),
                        yfinal=final, SettlingTimeThreshold=SETTLING_THRESHOLD)
    return StepMetrics(float(info["Overshoot"]), float(info["SettlingTime"]))


@dataclass(frozen=True)
class StepPrediction:
    """The linear model's unit-step response.

    Attributes:
        time_s: sample times (the loop's period), s, (n,).
        response: the controlled output per unit step, (n,).
        signals: every output of the closed model per unit step (the plant's quantities,
            ``e_*`` and ``u_*`` of each level), name -> (n,).
        dc_gain: the closed loop's DC gain.
        metrics: overshoot and settling.
    """

    time_s: NDArray
    response: NDArray
    signals: dict[str, NDArray]
    dc_gain: float
    metrics: StepMetrics


def spectral_radius(model: LoopModel) -> float:
    """Largest |eigenvalue| of the closed loop (< 1: stable)."""
    return float(np.abs(np.linalg.eigvals(model.closed.A)).max())


def predict_step(model: LoopModel) -> StepPrediction:
    """The closed loop's unit-step response and its metrics, over ``_HORIZON_TIME_CONSTANTS``
    time constants of the slowest closed-loop pole, within ``HORIZON_BOUNDS_S``.

    Raises:
        ValueError: the closed loop is unstable.
    """
    rho = spectral_radius(model)
    if not rho < 1.0:
        raise ValueError(f"loop {model.spec.name}: the closed loop is unstable (|z| = {rho:.4f})")
    T = model.period_s
    slowest_tau_s = -T / math.log(rho) if rho > 0.0 else T
    horizon_s = min(max(_HORIZON_TIME_CONSTANTS * slowest_tau_s, HORIZON_BOUNDS_S[0]), HORIZON_BOUNDS_S[1])
    t = np.arange(int(round(horizon_s / T)) + 1) * T
    y = np.asarray(ct.step_response(model.closed.to_ss(), T=t).outputs).reshape(len(model.closed.outputs), -1)
    signals = dict(zip(model.closed.outputs, y))
    main = signals[model.output]
    dc = float(np.real(ct.dcgain(model.closed.to_ss(model.output))))
    return StepPrediction(t, main, signals, dc, step_metrics(t, main, dc))


@dataclass(frozen=True)
class LoopAnalysis:
    """Everything the linear model says about one loop.

    Attributes:
        period_s: the loop's sample period, s.
        margins: of the loop transfer function.
        bandwidth_rad_s: of the closed loop, rad/s.
        step: the unit-step prediction.
        stable: whether the closed loop is stable (else ``step`` is None).
    """

    period_s: float
    margins: Margins
    bandwidth_rad_s: float
    step: StepPrediction | None
    stable: bool


def analyse(model: LoopModel) -> LoopAnalysis:
    """Margins, bandwidth and step prediction of one loop."""
    stable = spectral_radius(model) < 1.0
    return LoopAnalysis(
        period_s=model.period_s,
        margins=margins(model),
        bandwidth_rad_s=closed_loop_bandwidth(model) if stable else math.nan,
        step=predict_step(model) if stable else None,
        stable=stable,
    )
