"""A small step of one loop of the cascade, flown in MuJoCo with that loop isolated.

The vehicle starts in level hover at ``HOVER_M`` (rotors at hover thrust, at rest: an
exact equilibrium), the controller flies on the TRUE state (sensors are not simulated,
so the comparison with the linear model is free of noise and latency), and the step is applied
at the first call (t = 0, when every loop runs). The real
:class:`controllers.cascade.CascadeController` flies, with the loops *outside* the one
under test opened and its setpoint injected where the outer loop's output would be:

=================  =====================================================================
loop               how it is isolated
=================  =====================================================================
rate_*             the controller's rate mode (``set_rate_mode``: the rate setpoint
                   held, the attitude loop off); horizontal loops zeroed, so that the
                   thrust stays vertical; altitude held
roll, pitch        horizontal velocity (and position) gains zeroed; the tilt setpoint is
                   the acceleration feed-forward ``(g tan theta, -g tan phi)``; altitude
                   and heading held
yaw                the heading setpoint, not slewed (the auto yaw rate limit off);
                   position held by the full cascade
velocity           horizontal position gains zeroed; the velocity feed-forward is the
                   velocity setpoint; altitude held
position           the position setpoint (east); the full cascade
vertical_velocity  vertical position gains zeroed; vertical velocity feed-forward
altitude           the position setpoint (up); the full cascade
=================  =====================================================================

The step is *small*: :func:`plan_step` sizes it from the linear model's prediction so
that every loop of the chain stays in its linear range (errors within half their
integral-separation threshold, outputs within half their limits, rotor thrusts within a
quarter of their margin from hover, tilts small), so that the comparison is of the
model, not of the non-linearities the model leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from controllers.cascade import CascadeController, Setpoint
from controllers.gains import CascadeGains, TranslationGains
from controllers.mixer import Airframe, Mixer
from controllers.pid import PIDGains
from core.rotations import quat_to_rotmat, quat_to_rotvec, yaw_of_quat
from sim.tuning.linear_models import LOOPS, LoopModel
from sim.tuning.loop_analysis import StepMetrics, StepPrediction, step_metrics
from sim.plant.vehicle import Vehicle

# Hover point of the step flights, ENU m: high enough that the ground plays no part.
HOVER_M = (0.0, 0.0, 10.0)

# Largest step of each loop, in its unit: the linear-range limits of plan_step usually
# cut it further (the position loop's 5 cm integral separation allows 2.5 cm).
MAX_STEP = {
    "rate_roll": 0.2, "rate_pitch": 0.2, "rate_yaw": 0.2,  # rad/s
    "roll": 0.05, "pitch": 0.05, "yaw": 0.1,  # rad (2.9 deg, 5.7 deg)
    "velocity": 0.2, "vertical_velocity": 0.2,  # m/s
    "position": 0.2, "altitude": 0.2,  # m
}
# Fractions of the limits a small step may use: of the integral-separation threshold and
# output limit of each PID, and of each rotor's thrust range left at hover.
LINEAR_FRACTION = 0.5
THRUST_MARGIN_FRACTION = 0.25
# Largest tilt the step may cause, rad (3 deg: sin and tan within 0.05 % of the angle).
MAX_TILT_RAD = 0.05
# A rate step turns the airframe without an attitude loop: the attitude it reaches by the
# end of the record is bounded by this, rad.
MAX_RATE_STEP_ANGLE_RAD = 0.2
# Record length: the predicted settling time times this, plus the pad, within the bounds, s.
DURATION_FACTOR = 1.5
DURATION_PAD_S = 1.0
DURATION_BOUNDS_S = (2.0, 30.0)
# The rate loops, in the order of the body axes; the translational loops' ENU axes.
_RATE_LOOPS = ("rate_roll", "rate_pitch", "rate_yaw")
_ENU_AXIS = {"velocity": 0, "position": 0, "vertical_velocity": 2, "altitude": 2}


@dataclass(frozen=True)
class StepPlan:
    """The size and length of a small step.

    Attributes:
        amplitude: the step, in the loop's unit.
        duration_s: the simulated record after the step, s.
        limited_by: what sized it (``"MAX_STEP"``, or the gains key / limit that did).
    """

    amplitude: float
    duration_s: float
    limited_by: str


def plan_step(model: LoopModel, prediction: StepPrediction, airframe: Airframe) -> StepPlan:
    """Size a step that keeps every loop of the chain in its linear range.

    Args:
        model: the loop's linear model.
        prediction: its unit-step prediction (:func:`sim.tuning.loop_analysis.predict_step`).
        airframe: the controller's airframe (inertia, mass, rotor limits).
    """
    name = model.spec.name
    bounds: list[tuple[float, str]] = [(MAX_STEP[name], "MAX_STEP")]
    sig = prediction.signals

    def bound(peak_per_unit: float, limit: float, what: str) -> None:
        if peak_per_unit > 0.0 and math.isfinite(limit):
            bounds.append((limit / peak_per_unit, what))

    for level in model.levels:
        g = level.gains
        if g.epsilon is not None:
            bound(np.abs(sig[f"e_{level.name}"]).max(), LINEAR_FRACTION * g.epsilon, f"{level.key}.epsilon")
        bound(np.abs(sig[f"u_{level.name}"]).max(), LINEAR_FRACTION * g.output_limit, f"{level.key}.output_limit")

    # Rotor thrusts: the innermost level's output is an angular acceleration (times the
    # inertia, a torque) or, vertically, an acceleration (times the mass, a thrust).
    mixer = Mixer(airframe)
    hover = airframe.weight_n / airframe.n_rotors
    margin = float(min(np.min(hover - airframe.thrust_min_n), np.min(airframe.thrust_max_n - hover)))
    inner = model.levels[0]
    if model.spec.axis == "vertical":
        per_unit = airframe.mass_kg * float(np.abs(mixer.allocation[:, 0]).max())
    else:
        i = {"roll": 0, "pitch": 1, "yaw": 2}[model.spec.axis]
        per_unit = float(airframe.inertia_body_kg_m2[i, i] * np.abs(mixer.allocation[:, 1 + i]).max())
    bound(np.abs(sig[f"u_{inner.name}"]).max() * per_unit, THRUST_MARGIN_FRACTION * margin, "rotor thrust")
    if "angle" in sig and model.spec.axis != "yaw":
        bound(np.abs(sig["angle"]).max(), MAX_TILT_RAD, "MAX_TILT_RAD")

    settle = prediction.metrics.settling_s
    if not math.isfinite(settle):
        settle = float(prediction.time_s[-1])
    duration = min(max(DURATION_FACTOR * settle + DURATION_PAD_S, DURATION_BOUNDS_S[0]), DURATION_BOUNDS_S[1])
    if model.spec.levels == ("rate",):
        bound(duration, MAX_RATE_STEP_ANGLE_RAD, "MAX_RATE_STEP_ANGLE_RAD")
    amplitude, limited_by = min(bounds, key=lambda b: b[0])
    return StepPlan(float(amplitude), float(duration), limited_by)


@dataclass(frozen=True)
class SimulatedStep:
    """A step flown in MuJoCo.

    Attributes:
        time_s: time from the step, one sample per physics step, s, (n,).
        response: the controlled output minus its value before the step, (n,).
        metrics: overshoot and settling (final value: the amplitude times the linear
            model's DC gain).
        max_tilt_rad: the largest tilt from level during the flight, rad.
    """

    time_s: NDArray
    response: NDArray
    metrics: StepMetrics
    max_tilt_rad: float


def _open(block: PIDGains) -> PIDGains:
    """The block with kp = ki = kd = 0 (output: the feed-forward alone), limits kept."""
    return replace(block, kp=0.0, ki=0.0, kd=0.0)


def isolated_gains(gains: CascadeGains, loop: str) -> CascadeGains:
    """The gains with the loops outside ``loop`` opened (see the module docstring)."""
    pos, vel = gains.position, gains.velocity
    if loop.startswith("rate_") or loop in ("roll", "pitch"):
        return replace(gains, position=TranslationGains(_open(pos.xy), pos.z),
                       velocity=TranslationGains(_open(vel.xy), vel.z))
    if loop == "velocity":
        return replace(gains, position=TranslationGains(_open(pos.xy), pos.z))
    if loop == "vertical_velocity":
        return replace(gains, position=TranslationGains(pos.xy, _open(pos.z)))
    if loop == "yaw":
        # The heading step goes to the attitude loop itself, not slewed at the auto yaw
        # rate limit (the setpoint generation outside the loop).
        return replace(gains, limits=replace(gains.limits, yaw_rate_auto_max_deg_s=math.inf))
    return gains


def _setpoint(loop: str, amplitude: float, gravity_m_s2: float) -> Setpoint:
    hover = np.array(HOVER_M)
    if loop == "roll":
        # Body z towards -north tilts by +roll (FLU, zero heading).
        return Setpoint(hover, acc_ff_enu_m_s2=[0.0, -gravity_m_s2 * math.tan(amplitude), 0.0])
    if loop == "pitch":
        return Setpoint(hover, acc_ff_enu_m_s2=[gravity_m_s2 * math.tan(amplitude), 0.0, 0.0])
    if loop == "yaw":
        return Setpoint(hover, yaw_rad=amplitude)
    if loop in _ENU_AXIS:
        step = np.zeros(3)
        step[_ENU_AXIS[loop]] = amplitude
        return Setpoint(hover, vel_ff_enu_m_s=step) if "velocity" in loop else Setpoint(hover + step)
    return Setpoint(hover)  # rate loops: the setpoint only holds altitude


def _measure(loop: str, vehicle: Vehicle) -> float:
    s = vehicle.true_state()
    if loop.startswith("rate_"):
        return float(s.omega_body_rad_s[_RATE_LOOPS.index(loop)])
    if loop in ("roll", "pitch"):
        # The attitude loop's own error measure (a rotation vector), at zero heading.
        return float(quat_to_rotvec(s.quat_wxyz)[0 if loop == "roll" else 1])
    if loop == "yaw":
        return yaw_of_quat(s.quat_wxyz)
    return float((s.vel_enu_m_s if "velocity" in loop else s.pos_enu_m)[_ENU_AXIS[loop]])


def simulate_step(
    loop: str,
    gains: CascadeGains,
    amplitude: float,
    duration_s: float,
    *,
    final: float | None = None,
    vehicle: Vehicle | None = None,
) -> SimulatedStep:
    """Fly a step of one loop in MuJoCo on the true state.

    Args:
        loop: a key of :data:`sim.tuning.linear_models.LOOPS`.
        gains: the cascade's gains (the loops outside ``loop`` are opened here).
        amplitude: the step, in the loop's unit (rad/s, rad, m/s, m).
        duration_s: record length after the step, s.
        final: the value the response settles at (default: ``amplitude``, the DC gain
            of every loop of this cascade being 1).
        vehicle: the vehicle to fly (default: a new :class:`sim.plant.vehicle.Vehicle`).

    Returns:
        The recorded response and its metrics.
    """
    if loop not in LOOPS:
        raise KeyError(f"unknown loop {loop!r}")
    v = vehicle if vehicle is not None else Vehicle()
    v.reset(np.array(HOVER_M), airborne=True)
    airframe = Airframe.from_params(v.params)
    controller = CascadeController(airframe, isolated_gains(gains, loop))
    if loop.startswith("rate_"):
        rate_sp = np.zeros(3)
        rate_sp[_RATE_LOOPS.index(loop)] = amplitude
        controller.set_rate_mode(rate_sp)
    t, y, tilt, _ = _fly(loop, v, controller, _setpoint(loop, amplitude, airframe.gravity_m_s2), duration_s)
    final = amplitude if final is None else final
    return SimulatedStep(t, y, step_metrics(t, y, final), tilt)


def _fly(loop: str, v: Vehicle, controller: CascadeController, setpoint: Setpoint,
         duration_s: float) -> tuple[NDArray, NDArray, float, NDArray]:
    """Fly ``setpoint`` from the vehicle's state for ``duration_s``: the times (s), the
    loop's measure less its start, the largest tilt (rad) and the vertical thrust
    acceleration commanded at each step (m/s^2, after the limits)."""
    n = int(round(duration_s / v.params.timestep_s)) + 1
    t, y, acc_z = np.empty(n), np.empty(n), np.empty(n)
    tilt = 0.0
    y0 = _measure(loop, v)
    for k in range(n):
        t[k] = v.time_s
        y[k] = _measure(loop, v) - y0
        tilt = max(tilt, math.acos(min(1.0, quat_to_rotmat(v.data.qpos[3:7])[2, 2])))
        cmd = controller.update(v.true_state(), setpoint, t[k])
        acc_z[k] = cmd.acc_setpoint_enu_m_s2[2]
        v.step(cmd.thrust_n)
    return t, y, tilt, acc_z


# -- the two forms of the integral separation on one step (issue 16 part 6) ---------------------
# A vertical-velocity step of SEPARATION_STEP_EPSILONS times the loop's epsilon, flown
# with a trim in its integrator: the controller is told a mass SEPARATION_TRIM_FRACTION
# lighter than the vehicle's (an unmodelled payload), so that hover needs an integral of
# g f (the integrator starts there: an exact equilibrium). Then the paper's beta form
# drops that integral from the output while |e| > epsilon (u = Kp e + beta Ki int(e)),
# which conditional integration keeps: the bump, where the error crosses epsilon.
SEPARATION_LOOP = "vertical_velocity"
SEPARATION_STEP_EPSILONS = 2.0
SEPARATION_TRIM_FRACTION = 0.1  # of g: 10 % of the weight carried by the integrator
SEPARATION_DURATION_S = 4.0


@dataclass(frozen=True)
class SeparationComparison:
    """The same step flown with each form of the integral separation.

    Attributes:
        amplitude: the vertical velocity step, m/s.
        epsilon: the vertical velocity loop's integral-separation threshold, m/s.
        trim_m_s2: the integral the hover needs (and starts with), m/s^2.
        time_s: time from the step, s, (n,).
        response: ``{"conditional": ..., "beta": ...}``, the vertical velocity less its
            start, m/s, (n,) each.
        acc_z_m_s2: the same, the vertical thrust acceleration commanded, m/s^2.
    """

    amplitude: float
    epsilon: float
    trim_m_s2: float
    time_s: NDArray
    response: dict[str, NDArray]
    acc_z_m_s2: dict[str, NDArray]

    @property
    def bump(self) -> NDArray:
        """The beta form's response less the conditional one's, m/s, (n,)."""
        return self.response["beta"] - self.response["conditional"]

    def table(self) -> str:
        """Two lines for ``sim.tune``'s report."""
        b = self.bump
        k = int(np.argmin(b))
        return (f"integral separation: a {self.amplitude:.2f} m/s {SEPARATION_LOOP} step ({SEPARATION_STEP_EPSILONS:g} x "
                f"epsilon {self.epsilon:g} m/s) with {self.trim_m_s2:.2f} m/s^2 of trim in the integrator (a "
                f"{SEPARATION_TRIM_FRACTION:.0%} heavier vehicle)\n"
                f"  beta less conditional: the commanded acceleration {self.acc_z_m_s2['beta'][0] - self.acc_z_m_s2['conditional'][0]:+.2f} "
                f"m/s^2 at the step; the velocity {b[k]:+.3f} m/s at t = {self.time_s[k]:.2f} s, "
                f"{b[-1]:+.3f} m/s at {self.time_s[-1]:.1f} s")


def compare_separation(gains: CascadeGains, *, vehicle: Vehicle | None = None) -> SeparationComparison:
    """Fly :data:`SEPARATION_LOOP`'s step with a trim in the integrator, once with each form
    of the integral separation (``velocity.z.separation``), everything else alike.

    Raises:
        ValueError: the vertical velocity loop has no integral separation (epsilon None)
            or no integrator.
    """
    block = gains.velocity.z
    if block.epsilon is None or block.ki <= 0.0:
        raise ValueError("compare_separation: velocity.z needs an integrator and an epsilon")
    v = vehicle if vehicle is not None else Vehicle()
    amplitude = SEPARATION_STEP_EPSILONS * block.epsilon
    trim = SEPARATION_TRIM_FRACTION * v.params.gravity_m_s2
    true_frame = Airframe.from_params(v.params)
    airframe = replace(true_frame, mass_kg=true_frame.mass_kg / (1.0 + SEPARATION_TRIM_FRACTION))
    response, acc = {}, {}
    for form in ("conditional", "beta"):
        g = replace(gains, velocity=TranslationGains(gains.velocity.xy, replace(block, separation=form)))
        v.reset(np.array(HOVER_M), airborne=True)
        controller = CascadeController(airframe, isolated_gains(g, SEPARATION_LOOP))
        controller.reset()
        controller.loops["velocity"].reset([0.0, 0.0, trim])
        t, response[form], _, acc[form] = _fly(SEPARATION_LOOP, v, controller,
                                               _setpoint(SEPARATION_LOOP, amplitude, airframe.gravity_m_s2),
                                               SEPARATION_DURATION_S)
    return SeparationComparison(float(amplitude), float(block.epsilon), float(trim), t, response, acc)
