"""Automatic gains for the cascade: sequential loop shaping on the sampled-data models.

The method
==========
The loops are tuned one at a time from the inside out, each on the linear model of
:mod:`sim.tuning.linear_models` with the loops inside it already closed with their *new* gains:

1. roll/pitch rate -> roll/pitch attitude -> horizontal velocity -> horizontal position;
2. yaw rate -> yaw attitude;
3. vertical velocity -> altitude.

For one loop, the PID's shape is fixed by two ratios to its crossover ``w_c``:
the integral zero ``ki / kp = w_c / r_i`` and the derivative lead ``kd / kp = r_d / w_c``
(``r_i`` in :data:`INTEGRAL_RATIOS`, ``r_d`` in :data:`DERIVATIVE_RATIOS`). For each shape
and each ``w_c`` of a log grid, ``kp`` is the gain that puts the loop's gain crossover at
``w_c`` (``|L(w_c)| = 1``; ``L`` is proportional to ``kp`` for a fixed shape); gains are
rounded to :data:`SIGNIFICANT_DIGITS` digits before they are judged, so what is written is
what was checked. A candidate is feasible when the closed loop is stable and it meets
every target of :class:`TuningTargets`:

* phase margin >= 50 deg at every gain crossover (issue 6 asks for 45; 5 deg are kept for
  what the model leaves out);
* upper gain margin >= 6 dB and, if the loop is conditionally stable, lower gain margin
  <= -6 dB; modulus margin ``min |1 + L| >= 0.5`` (peak sensitivity <= 2);
* predicted overshoot of a small step <= 20 % (the margins alone allowed 34 % on these
  type-2 loops, whose integral zero adds overshoot that the phase margin does not show);
* time-scale separation: every gain crossover at most a quarter of the closed-loop
  bandwidth of the loop inside ("each inner loop at least 4x faster than the loop
  around it"; bandwidth, not crossover, because it is how fast the inner loop follows).

The grid tops out at the smallest of the separation limit, a tenth of the loop's
Nyquist frequency and 1.5 / tau of the motor (:data:`MOTOR_CORNER_FACTOR_MAX`: the
linear, noise-free model sees no cost in driving the rotors far beyond their corner;
only this cap bounds the innermost loops, which have no loop inside).

Each shape's highest feasible crossover is found (the grid is walked from the top). Among
the shapes whose crossover is within one grid step of the highest, an inner loop takes
the one with the widest closed-loop bandwidth (it bounds the loop around it), an
outermost loop (position, altitude, yaw) the one whose predicted step settles soonest
(2 % band). Where the current gains have no derivative filter (``d_cutoff_hz: null``) the
derivative stays off (a differenced, unfiltered measurement is noise); where they have no
integral (``ki: 0``) it stays off. Limits, integral-separation thresholds, integrator
clamps, filters and loop rates are the current gains' and are not changed.

The result is checked afterwards by :func:`sim.tuning.loop_analysis.analyse` (python-control's
margins) and, by ``python -m sim.tune --auto``, by the MuJoCo steps of
:mod:`sim.tuning.loop_steps`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import yaml
from numpy.typing import NDArray

from controllers.gains import CascadeGains
from controllers.pid import PIDGains
from sim.tuning.linear_models import LOOPS, Discrete, Level, PlantConstants, close_level, loop_model, open_chain
from sim.tuning.loop_analysis import Margins, closed_loop_bandwidth, frequency_grid, predict_step

# Ratios of the PID's shape to the crossover (see the module docstring).
INTEGRAL_RATIOS = (4.0, 6.0, 10.0, 16.0)
DERIVATIVE_RATIOS = (0.0, 0.25, 0.5, 1.0)
# Crossover grid: log-spaced, this many points per decade, from LOWEST_CROSSOVER_RAD_S
# up to the smallest of the separation limit and the two caps below, rad/s.
GRID_POINTS_PER_DECADE = 40
LOWEST_CROSSOVER_RAD_S = 0.05
# Cap from the sample rate: a tenth of Nyquist (the hold then costs w T / 2 = 9 deg of
# phase): 79 rad/s at 250 Hz, 16 rad/s at 50 Hz.
NYQUIST_FRACTION_MAX = 0.1
# Cap from the rotors: this many times their corner 1 / tau (30 rad/s for the 50 ms motor
# lag of models/quad.xml). Beyond the corner the command must grow as w tau for the same
# response, so gyro noise and manoeuvre thrust excursions grow with the crossover while a
# linear, noise-free model sees no cost; the margins alone would let the rate loop climb
# to the sampling limit.
MOTOR_CORNER_FACTOR_MAX = 1.5
SIGNIFICANT_DIGITS = 3

# The order of tuning: the loops whose models tune the blocks (each its own level's block).
TUNING_ORDER = ("rate_pitch", "pitch", "velocity", "position", "rate_yaw", "yaw", "vertical_velocity", "altitude")
# The loop whose closed-loop bandwidth bounds each loop's crossover (separation rule): the
# loop on the same axis with the chain one level shorter.
INNER_LOOP = {name: inner for name, spec in LOOPS.items() for inner, other in LOOPS.items()
              if (other.axis, other.levels) == (spec.axis, spec.levels[:-1])}


class AutoTuneError(RuntimeError):
    """No gains of the method's family meet the targets for a loop."""


@dataclass(frozen=True)
class TuningTargets:
    """What every tuned loop must meet.

    Attributes:
        phase_margin_deg: smallest phase margin, deg.
        gain_margin_db: smallest upper gain margin, dB.
        gain_margin_lower_db: largest lower gain margin (conditionally stable loops), dB.
        stability_margin: smallest distance of L from -1 (modulus margin; 0.5 is a peak
            sensitivity of 2, 6 dB, the robust end of Astrom and Hagglund's 1.4-2).
        max_overshoot_pct: largest predicted overshoot of a small step (the linear range:
            the integrators running), percent.
        separation: inner loop's closed-loop bandwidth over this loop's crossover, at least.
    """

    phase_margin_deg: float = 50.0
    gain_margin_db: float = 6.0
    gain_margin_lower_db: float = -6.0
    stability_margin: float = 0.5
    max_overshoot_pct: float = 20.0
    separation: float = 4.0


@dataclass(frozen=True)
class TunedLoop:
    """The outcome for one gains block.

    Attributes:
        loop: the loop whose model tuned it.
        key: the dotted gains key (``rate.roll_pitch``).
        gains: the chosen block.
        crossover_rad_s: its crossover (the grid point it was tuned for), rad/s.
        crossover_limit_rad_s: the separation limit it had to respect (inf: none), rad/s.
        integral_ratio: ``r_i`` (inf: no integral).
        derivative_ratio: ``r_d``.
        margins: read off the search's frequency grid (:func:`grid_margins`).
    """

    loop: str
    key: str
    gains: PIDGains
    crossover_rad_s: float
    crossover_limit_rad_s: float
    integral_ratio: float
    derivative_ratio: float
    margins: Margins


@dataclass(frozen=True)
class AutoTuneResult:
    """Tuned gains and how each block was chosen.

    Attributes:
        gains: the full gains (limits, thresholds and rates of the starting gains).
        loops: one entry per tuned block, in tuning order.
        targets: the targets met.
    """

    gains: CascadeGains
    loops: tuple[TunedLoop, ...]
    targets: TuningTargets


def _round(x: float) -> float:
    return float(f"{x:.{SIGNIFICANT_DIGITS}g}")


def _frequency_response(sys: Discrete, names: tuple[str, ...], w: NDArray) -> NDArray:
    """``C (zI - A)^-1 B + D`` of the named outputs at ``z = exp(j w dt)``, (len(names), len(w))."""
    z = np.exp(1j * w * sys.dt)
    n = sys.A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - sys.A[None]
    X = np.linalg.solve(M, np.broadcast_to(sys.B, (len(w), n, 1)))[:, :, 0]  # (K, n)
    rows = [sys.outputs.index(name) for name in names]
    return (X @ sys.C[rows].T).T + sys.D[rows]


def _pid_loop_response(inner_y: NDArray, inner_yd: NDArray | None, level: Level, gains: PIDGains,
                       w: NDArray, dt: float) -> NDArray:
    """``L(e^{jwT})`` of a PID around an inner system whose y (and ydot) responses are given.

    With the setpoint at zero the PID's output is ``-(kp + ki dt z/(z-1)) y - kd F(z) raw``
    with ``raw = ydot`` or ``(1 - 1/z) y / dt`` and the filter ``F = alpha z / (z - 1 +
    alpha)``: the same law as :func:`sim.tuning.linear_models.pid_state_space`.
    """
    z = np.exp(1j * w * dt)
    s = level.output_scale
    L = (gains.kp + gains.ki * dt * z / (z - 1.0)) * inner_y
    if gains.kd > 0.0:
        alpha = 1.0 if gains.d_cutoff_hz is None else 1.0 - math.exp(-2.0 * math.pi * gains.d_cutoff_hz * dt)
        raw = inner_yd if inner_yd is not None else (1.0 - 1.0 / z) * inner_y / dt
        L = L + gains.kd * alpha * z / (z - 1.0 + alpha) * raw
    return s * L


def grid_margins(w: NDArray, L: NDArray) -> Margins:
    """Margins of a loop response sampled at ``w`` (crossings interpolated linearly in log w)."""
    mag = np.abs(L)
    lw = np.log(w)
    pms, wcs = [], []
    for k in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
        f = (0.0 - math.log(mag[k])) / (math.log(mag[k + 1]) - math.log(mag[k]))
        Lc = L[k] + f * (L[k + 1] - L[k])
        pms.append(float(np.remainder(np.angle(Lc, deg=True), 360.0) - 180.0))
        wcs.append(float(math.exp(lw[k] + f * (lw[k + 1] - lw[k]))))
    up, lo, w_up, w_lo = math.inf, -math.inf, math.nan, math.nan
    im = L.imag
    for k in np.nonzero(np.diff(np.sign(im)))[0]:
        f = im[k] / (im[k] - im[k + 1])
        Lc = L[k] + f * (L[k + 1] - L[k])
        if Lc.real >= 0.0:
            continue
        gm_db = -20.0 * math.log10(abs(Lc))
        w180 = float(math.exp(lw[k] + f * (lw[k + 1] - lw[k])))
        if gm_db > 0.0 and gm_db < up:
            up, w_up = gm_db, w180
        elif gm_db <= 0.0 and gm_db > lo:
            lo, w_lo = gm_db, w180
    return Margins(max(wcs) if wcs else math.nan, min(pms) if pms else math.inf, up, lo, w_up, w_lo,
                   float(np.abs(1.0 + L).min()), tuple(wcs))


def _meets(m: Margins, targets: TuningTargets, crossover_limit_rad_s: float) -> bool:
    return (
        m.crossover_rad_s <= crossover_limit_rad_s  # False where there is no crossover (NaN)
        and m.phase_margin_deg >= targets.phase_margin_deg
        and m.gain_margin_db >= targets.gain_margin_db
        and m.gain_margin_lower_db <= targets.gain_margin_lower_db
        and m.stability_margin >= targets.stability_margin
    )


# The quick overshoot test simulates this many crossover periods (1 / w_c): the peak of
# a loop with an integral zero r_i = 4-16 below crossover comes within ~3 r_i of them.
_OVERSHOOT_HORIZON = 60.0


def quick_overshoot_pct(closed: Discrete, output: str, crossover_rad_s: float) -> float:
    """Overshoot of the unit-step response over ``_OVERSHOOT_HORIZON / w_c``, percent of
    the final value 1 (every loop of this cascade has unit DC gain)."""
    n = int(math.ceil(_OVERSHOOT_HORIZON / (crossover_rad_s * closed.dt))) + 1
    c, d = closed.row(output)
    # States x_k = sum_{j<k} A^j B, by doubling: x_{k+m} = A^m x_k + x_m.
    A = closed.A
    X = np.zeros((A.shape[0], 1))
    x_m, A_m = closed.B[:, 0].copy(), A.copy()
    while X.shape[1] < n:
        X = np.hstack([X, A_m @ X + x_m[:, None]])
        x_m = A_m @ x_m + x_m
        A_m = A_m @ A_m
    peak = float((c @ X[:, :n]).max() + d[0])
    return max(0.0, 100.0 * (peak - 1.0))


def _with_block(gains: CascadeGains, key: str, pid: PIDGains) -> CascadeGains:
    section, block = key.split(".")
    return replace(gains, **{section: replace(getattr(gains, section), **{block: pid})})


def tune_block(constants: PlantConstants, gains: CascadeGains, loop: str, targets: TuningTargets,
               crossover_limit_rad_s: float = math.inf) -> TunedLoop:
    """Tune the PID block of ``loop``'s own level on its model (the loops inside closed with ``gains``).

    Raises:
        AutoTuneError: no candidate of the family meets the targets.
    """
    inner, level = open_chain(constants, gains, loop)
    base = level.gains
    dt = inner.dt
    w = frequency_grid(dt)
    names = tuple(filter(None, (level.measured, level.measured_rate)))
    H = _frequency_response(inner, names, w)
    Hy, Hyd = H[0], (H[1] if level.measured_rate else None)

    top = min(NYQUIST_FRACTION_MAX * math.pi / dt, MOTOR_CORNER_FACTOR_MAX / constants.motor_tau_s,
              crossover_limit_rad_s)
    if top <= LOWEST_CROSSOVER_RAD_S:
        raise AutoTuneError(f"{level.key}: the separation limit {crossover_limit_rad_s:.3g} rad/s is too low")
    n = max(2, int(GRID_POINTS_PER_DECADE * math.log10(top / LOWEST_CROSSOVER_RAD_S)) + 1)
    grid = np.logspace(math.log10(top), math.log10(LOWEST_CROSSOVER_RAD_S), n)  # descending
    step = grid[0] / grid[1]
    Hc = _frequency_response(inner, names, grid)

    r_is = INTEGRAL_RATIOS if base.ki > 0.0 else (math.inf,)
    r_ds = DERIVATIVE_RATIOS if (base.d_cutoff_hz is not None or base.kd > 0.0) else (0.0,)
    best: list[tuple[float, float, float, PIDGains, Margins]] = []  # (wc, r_i, r_d, pid, margins)
    for r_i in r_is:
        for r_d in r_ds:
            for j, wc in enumerate(grid):
                # For a fixed shape L is proportional to kp: kp = 1 / |L(wc)| at kp = 1.
                unit = replace(base, kp=1.0, ki=wc / r_i if math.isfinite(r_i) else 0.0, kd=r_d / wc)
                L1c = _pid_loop_response(Hc[0, j:j + 1], Hc[1, j:j + 1] if Hyd is not None else None,
                                         level, unit, grid[j:j + 1], dt)[0]
                kp = _round(1.0 / abs(L1c))
                pid = replace(base, kp=kp, ki=_round(kp * wc / r_i) if math.isfinite(r_i) else 0.0,
                              kd=_round(kp * r_d / wc) if r_d > 0.0 else 0.0)
                m = grid_margins(w, _pid_loop_response(Hy, Hyd, level, pid, w, dt))
                if not _meets(m, targets, crossover_limit_rad_s):
                    continue
                closed, _ = close_level(inner, replace(level, gains=pid))
                if np.abs(np.linalg.eigvals(closed.A)).max() >= 1.0:
                    continue
                if quick_overshoot_pct(closed, level.measured, wc) > targets.max_overshoot_pct:
                    continue
                best.append((float(wc), r_i, r_d, pid, m))
                break
    if not best:
        raise AutoTuneError(f"{level.key}: no PID of the family meets the targets on the {loop} loop")
    top_wc = max(b[0] for b in best)
    contenders = [b for b in best if b[0] >= top_wc / step * (1.0 - 1e-9)]

    def score(candidate) -> tuple[float, float]:
        # An inner loop is judged by its closed-loop bandwidth (it bounds the loop around
        # it), an outermost loop by its settling time; ties go to the higher crossover.
        model = loop_model(constants, _with_block(gains, level.key, candidate[3]), loop)
        if loop in INNER_LOOP.values():
            return -closed_loop_bandwidth(model), -candidate[0]
        settle = predict_step(model).metrics.settling_s
        return (settle if math.isfinite(settle) else math.inf), -candidate[0]

    wc, r_i, r_d, pid, m = min(contenders, key=score)
    return TunedLoop(loop, level.key, pid, wc, crossover_limit_rad_s, r_i, r_d, m)


def inner_bandwidth(constants: PlantConstants, gains: CascadeGains, loop: str) -> float:
    """Closed-loop bandwidth of the loop inside ``loop`` (:data:`INNER_LOOP`), rad/s (inf: none inside)."""
    return closed_loop_bandwidth(loop_model(constants, gains, INNER_LOOP[loop])) if loop in INNER_LOOP else math.inf


def autotune(constants: PlantConstants, gains: CascadeGains, targets: TuningTargets = TuningTargets()) -> AutoTuneResult:
    """Tune every PID block of the cascade by the method of the module docstring.

    Args:
        constants: the vehicle's plant constants.
        gains: the starting gains (their limits, thresholds, filters and rates are kept).
        targets: the margins and separation to meet.

    Raises:
        AutoTuneError: a loop for which no candidate meets the targets.
    """
    current = gains
    done: list[TunedLoop] = []
    for loop in TUNING_ORDER:
        limit = inner_bandwidth(constants, current, loop) / targets.separation
        tuned = tune_block(constants, current, loop, targets, limit)
        current = _with_block(current, tuned.key, tuned.gains)
        done.append(tuned)
    return AutoTuneResult(current, tuple(done), targets)


def gains_yaml(gains: CascadeGains, header: str = "") -> str:
    """A complete gains file (every key of ``controllers/gains.yaml``, each number exact) for ``load_gains``.

    Args:
        gains: the gains to write.
        header: comment lines put first (each prefixed with ``# ``).
    """
    lines = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    # Block style for the sections, flow style for each PID block (one line each).
    return lines + yaml.safe_dump(asdict(gains), sort_keys=False, default_flow_style=None, width=1000)
