"""The cascade flying the MuJoCo quadrotor of ``models/quad.xml``: on truth and on the estimate.

Every flight runs the controller at the physics rate (500 Hz; the loops run at their own
rates inside) and records the truth. Steps start in hover at 2 m; overshoot is the peak
beyond the target as a fraction of the step, settling the last time the response is
outside a band of 2 % of the step around the target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import control as ct
import numpy as np
from numpy.typing import NDArray
import pytest

from controllers.cascade import CascadeController, Setpoint
from controllers.gains import CascadeGains, load_gains
from controllers.mixer import Airframe
from core.rotations import quat_to_rotmat, yaw_of_quat
from planner.geodesy import LocalENU
from sim.estimation.estimator import NavigationEstimator
from sim.flight import estimator_config
from sim.plant.sensors import SensorConfig, SensorSuite
from sim.plant.vehicle import Vehicle

HOVER_M = np.array([0.0, 0.0, 2.0])


@dataclass(frozen=True)
class Flight:
    """What a test flight recorded, one row per physics step.

    Attributes:
        time_s: (n,) s.
        pos_enu_m: true position, (n, 3) m.
        quat_wxyz: true attitude, (n, 4).
        est_pos_enu_m: the controller's input (the estimate, or the truth), (n, 3) m.
        gps_error_enu_m: the GPS receiver's current position error, (n, 3) m (NaN on truth).
        thrust_n: rotor commands, (n, 4) N.
    """

    time_s: np.ndarray
    pos_enu_m: np.ndarray
    quat_wxyz: np.ndarray
    est_pos_enu_m: np.ndarray
    gps_error_enu_m: np.ndarray
    thrust_n: np.ndarray

    def after(self, t0_s: float) -> np.ndarray:
        """Mask of the samples at or after ``t0_s``."""
        return self.time_s >= t0_s - 1e-9


@dataclass(frozen=True)
class StepMetrics:
    """Overshoot (fraction of the step) and 2 % settling time (s) of a step response."""

    overshoot: float
    settling_s: float


def step_metrics(time_s: np.ndarray, y: np.ndarray, y0: float, y1: float, t0_s: float = 0.0) -> StepMetrics:
    """Overshoot and 2 % settling time of ``y`` stepping from ``y0`` to ``y1`` at ``t0_s``."""
    keep = time_s >= t0_s - 1e-9
    t, progress = time_s[keep] - t0_s, (y[keep] - y0) / (y1 - y0)
    outside = np.nonzero(np.abs(progress - 1.0) > 0.02)[0]
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] + 1 < len(t):
        settling = float(t[outside[-1] + 1])
    else:
        settling = math.inf  # still outside the band at the end of the record
    return StepMetrics(max(0.0, float(progress.max()) - 1.0), settling)


def new_vehicle():
    v = Vehicle()
    return v, Airframe.from_params(v.params)


def fly_on_truth(
    setpoint, duration_s: float, *, gains: CascadeGains | None = None, wind_enu_m_s=None, landed: bool = False
) -> Flight:
    """Fly the controller on the ground truth from hover at 2 m (or landed at home).

    Args:
        setpoint: a :class:`Setpoint`, or a function of the time returning one.
        duration_s: simulated time, s.
        gains: default: the shipped defaults.
        wind_enu_m_s: constant wind, m/s, (3,); default still air.
        landed: start on the ground, motors stopped, instead of hovering at 2 m.
    """
    v, airframe = new_vehicle()
    if landed:
        v.reset()
    else:
        v.reset(HOVER_M, airborne=True)
    controller = CascadeController(airframe, gains)
    n = int(round(duration_s / v.params.timestep_s))
    rec = _Recorder(n)
    for k in range(n):
        t = v.time_s
        truth = v.true_state()
        cmd = controller.update(truth, setpoint(t) if callable(setpoint) else setpoint, t)
        v.step(cmd.thrust_n, wind_enu_m_s)
        rec.row(k, t, truth, truth.pos_enu_m, None, cmd.thrust_n)
    return rec.flight()


class _Recorder:
    def __init__(self, n: int) -> None:
        self.t = np.empty(n)
        self.pos, self.est, self.gps = np.empty((n, 3)), np.empty((n, 3)), np.full((n, 3), np.nan)
        self.quat, self.thrust = np.empty((n, 4)), np.empty((n, 4))

    def row(self, k, t, truth, est_pos, gps_error, thrust) -> None:
        self.t[k], self.pos[k], self.quat[k], self.est[k], self.thrust[k] = (
            t, truth.pos_enu_m, truth.quat_wxyz, est_pos, thrust
        )
        if gps_error is not None:
            self.gps[k] = gps_error

    def flight(self) -> Flight:
        return Flight(self.t, self.pos, self.quat, self.est, self.gps, self.thrust)


def fly_on_estimate(setpoint, duration_s: float, *, seed: int = 7, ideal_sensors: bool = False) -> Flight:
    """Take off from the home point and fly on the navigation estimator's output.

    The controller starts once the estimator has aligned (1 s on the ground); the
    simulated sensors are the defaults of ``sim.plant.sensors`` (or ideal ones), and the
    estimator is told their noise as a flight tells it (``sim.flight.estimator_config``).
    """
    v, airframe = new_vehicle()
    v.reset()  # landed at the home point, at rest on its feet
    enu = LocalENU(114.3194, 34.8249, 0.0)  # Kaifeng, the paper's home point
    config = SensorConfig.ideal() if ideal_sensors else SensorConfig()
    sensors = SensorSuite(config, enu, np.random.default_rng(seed), v.params.timestep_s)
    estimator = NavigationEstimator.for_vehicle(v.params, enu, estimator_config(config))
    controller = CascadeController(airframe)
    n = int(round(duration_s / v.params.timestep_s))
    rec = _Recorder(n)
    stopped = np.zeros(4)
    for k in range(n):
        t = v.time_s
        estimate = estimator.update(sensors.update(v.measurands()))
        thrust = stopped
        if estimator.aligned:
            thrust = controller.update(estimate, setpoint(t) if callable(setpoint) else setpoint, t).thrust_n
        v.step(thrust)
        rec.row(k, t, v.true_state(), estimate.pos_enu_m, sensors.gps.last_error_enu_m, thrust)
    return rec.flight()


# -- cached flights (each is used by more than one test) --------------------------------------

STEP_S = 7.0
STEPS = {
    "east 5 m": (np.array([5.0, 0.0, 2.0]), 0),
    "climb 2 m": (np.array([0.0, 0.0, 4.0]), 2),
}


@lru_cache(maxsize=None)
def step_flight(name: str, separation: bool) -> Flight:
    gains = load_gains() if separation else load_gains().without_integral_separation()
    return fly_on_truth(Setpoint(STEPS[name][0]), STEP_S, gains=gains)


def metrics_of(name: str, separation: bool) -> StepMetrics:
    target, axis = STEPS[name]
    f = step_flight(name, separation)
    return step_metrics(f.time_s, f.pos_enu_m[:, axis], HOVER_M[axis], target[axis])


# -- hover -------------------------------------------------------------------------------------


def test_hover_30_s_on_truth_within_5_cm():
    # Take off from the ground, 8 s to climb and settle, then 30 s of hover.
    f = fly_on_truth(Setpoint(HOVER_M), 38.0, landed=True)
    hover = f.after(8.0)
    error = np.linalg.norm(f.pos_enu_m[hover] - HOVER_M, axis=1)
    assert error.max() < 0.006  # measured: 2.87 mm (the take-off's tail), bound 2x
    assert np.all(f.thrust_n >= 0.0)


def test_hover_30_s_on_the_estimate_stays_within_the_gps_error():
    f = fly_on_estimate(Setpoint(HOVER_M), 38.0)
    hover = f.after(8.0)
    # The controller holds its estimate on the setpoint ...
    est_error = f.est_pos_enu_m[hover] - HOVER_M
    # Seeded noise: measured 10.0, 10.2, 2.2 cm RMS and 34 cm at worst; bounds 1.5x. (The
    # position filter models the GPS error's 60 s correlation since issue 16: it learns its
    # absolute position from the error's mean reversion, and each fix steps the estimate
    # by K_p x innovation, K_p ~ 0.08 of ~0.8 m, about 6 cm at 5 Hz, which the position
    # loop follows with its lag. With the fixes fused as white 2.1 m noise the steps were
    # about 2.5x smaller: 3.8, 2.7, 2.2 cm RMS, 10.2 cm at worst.)
    assert np.sqrt(np.mean(est_error**2, axis=0)).max() < 0.15
    assert np.abs(est_error).max() < 0.5
    # ... so the truth is off by the estimate's error, the GPS error filtered: per axis
    # no larger (RMS) than the receiver's own error over the same 30 s (metres, for a
    # u-blox M8N); vertically the barometer makes it far smaller.
    true_error = f.pos_enu_m[hover] - HOVER_M
    rms_true = np.sqrt(np.mean(true_error**2, axis=0))
    rms_gps = np.sqrt(np.mean(f.gps_error_enu_m[hover] ** 2, axis=0))
    assert np.all(rms_true <= 1.1 * rms_gps + 0.1)  # measured: 1.46, 0.76, 0.08 m vs 2.73, 0.87, 1.74 m


# -- steps ---------------------------------------------------------------------------------------


# Measured (overshoot, settling s, largest excursion of the other axes m) of each step, and
# the bounds: overshoot 0.5 points (the requirement is 10 %), settling 0.3 s above the
# measured (the requirement is 4 s; the 2 % band's crossing moves in steps of the
# response's slow tail), the other axes 1.5x.
STEP_BOUNDS = {
    # measured: 0.08 %, 2.17 s, 5.6 cm of height (attitude kp 7: 0.10 %, 2.20 s, 5.3 cm)
    "east 5 m": (0.005, 2.5, 0.08),
    # measured: 0.15 %, 2.78 s, 1e-15 m (nothing pushes sideways); 2.35 s with the vertical
    # velocity integrator's ki 1.0 before 3.0 (controllers/gains.yaml)
    "climb 2 m": (0.005, 3.1, 1e-6),
}


@pytest.mark.parametrize("name", list(STEPS))
def test_step_overshoots_less_than_10_percent_and_settles_within_4_s(name):
    m = metrics_of(name, separation=True)
    max_overshoot, max_settling_s, max_others_m = STEP_BOUNDS[name]
    assert m.overshoot < max_overshoot
    assert m.settling_s < max_settling_s
    # The other axes stay put: altitude during the horizontal step, position in the climb.
    target, axis = STEPS[name]
    f = step_flight(name, True)
    others = [i for i in range(3) if i != axis]
    assert np.abs(f.pos_enu_m[:, others] - HOVER_M[others]).max() < max_others_m


@pytest.mark.parametrize("name", list(STEPS))
def test_switching_integral_separation_off_increases_the_overshoot(name):
    on, off = metrics_of(name, separation=True), metrics_of(name, separation=False)
    # Without separation the position integrator accumulates the whole transit's error
    # (the saturation-aware anti-windup alone does not stop it: nothing saturates
    # downstream for most of the transit).
    # Measured: 4.01 % vs 0.08 % (east), 3.82 % vs 0.15 % (climb).
    assert off.overshoot > 0.03 and off.overshoot > on.overshoot + 0.03
    assert off.settling_s > 4.0  # outside the 2 % band at the end of the 7 s record


def test_steps_flown_on_the_estimator_with_ideal_sensors_meet_the_same_bounds():
    # The whole chain (5 Hz GPS with 110 ms latency, 250 Hz IMU, the filters) with the
    # sensor noise switched off: 5 m east and 2 m up at once, 8 s after power-on.
    def mission(t):
        return Setpoint(HOVER_M if t < 8.0 else [5.0, 0.0, 4.0])

    f = fly_on_estimate(mission, 15.0, ideal_sensors=True)
    start = f.pos_enu_m[f.after(8.0)][0]
    for axis, y1 in ((0, 5.0), (2, 4.0)):
        m = step_metrics(f.time_s, f.pos_enu_m[:, axis], start[axis], y1, t0_s=8.0)
        # Measured: 3.84 % and 2.24 s east, 1.84 % and 2.20 s up, with the attitude kp 6.5
        # (PX4's MC_ROLL_P); with kp 7 3.47 % and 2.20 s east (the output predictor's 0.25 s
        # lag of the filter's corrections in the loop; given the filter's state, 2.06 % and
        # 1.98 s; EKF2's integral term in the output predictor: 3.66 %), 1.61 % and 2.27 s up
        # (0.71 % and 2.50 s given the filter's state; the
        # estimator told the ideal sensors' floors, 0.1 m of correlated GPS error, and a
        # 10-sigma velocity gate, since issue 16; with the white-noise filter 0.97 % and
        # 1.66 s, 0.19 % and 2.59 s); bounds 5 % and 3 s, about half above the larger
        # overshoot (the requirement: 10 % and 4 s).
        assert m.overshoot < 0.05 and m.settling_s < 3.0, (axis, m)


def test_a_90_degree_yaw_step_settles_within_3_s():
    """The heading setpoint slews at the auto yaw rate limit (45 deg/s): it alone needs
    (90 - 1.8) / 45 = 1.96 s to enter the 2 % band, a lower bound of the settling time."""
    f = fly_on_truth(Setpoint(HOVER_M, yaw_rad=math.pi / 2), 5.0)
    yaw = np.array([yaw_of_quat(q) for q in f.quat_wxyz])
    m = step_metrics(f.time_s, yaw, 0.0, math.pi / 2)
    rate = math.radians(load_gains().limits.yaw_rate_auto_max_deg_s)
    assert 0.98 * math.pi / 2 / rate < m.settling_s < 2.6  # measured: 2.28 s (the requirement: 3 s)
    assert m.overshoot < 0.002  # measured: 0.075 %
    # The heading turns at about the limit: measured peak 47.2 deg/s, 4.8 % above the
    # 45 deg/s ramp (the yaw and rate loops' second-order catch-up); bound 10 %.
    yaw_rate = np.diff(np.unwrap(yaw)) / np.diff(f.time_s)
    assert yaw_rate.max() < 1.10 * rate
    # The position is held meanwhile (a yaw torque moves no rotor's thrust sum): 3.7e-16 m.
    assert np.abs(f.pos_enu_m - HOVER_M).max() < 1e-6


def test_a_90_degree_yaw_step_with_the_full_attitude_error_settles_at_the_yaw_loops_pace():
    """yaw_weight 1 and no heading slew: the full attitude error, the yaw loop alone."""
    g = load_gains(overrides={"limits": {"yaw_weight": 1.0, "yaw_rate_auto_max_deg_s": math.inf}})
    f = fly_on_truth(Setpoint(HOVER_M, yaw_rad=math.pi / 2), 5.0, gains=g)
    yaw = np.array([yaw_of_quat(q) for q in f.quat_wxyz])
    m = step_metrics(f.time_s, yaw, 0.0, math.pi / 2)
    assert m.settling_s < 1.4  # measured: 1.192 s (the requirement: 3 s)
    assert m.overshoot < 0.001  # measured: 0.012 %
    assert np.abs(f.pos_enu_m - HOVER_M).max() < 1e-6  # measured: 1.3e-11 m


def _tilt_deg(f: Flight) -> NDArray:
    """The angle between body z and world up at every sample, deg."""
    return np.degrees(np.arccos(np.clip([quat_to_rotmat(q)[2, 2] for q in f.quat_wxyz], -1.0, 1.0)))


@pytest.mark.parametrize("yaw_deg", [180.0, 170.0, 90.0])
def test_a_heading_reversal_at_a_leg_start_tilts_no_more_than_the_limit(yaw_deg):
    """A leg start: 20 m behind, the heading turned by up to 180 deg at once. Tilt before
    yaw keeps the tilt within 3 deg of the 35 deg limit (measured 37.1 deg for each step:
    the velocity loop's transient above the setpoint's limit) and the height within 0.5 m
    (measured 7.7 cm below)."""
    limit = load_gains().limits.max_tilt_deg
    f = fly_on_truth(Setpoint(HOVER_M + [-20.0, 0.0, 0.0], yaw_rad=math.radians(yaw_deg)), 10.0)
    assert _tilt_deg(f).max() < limit + 3.0
    assert (f.pos_enu_m[:, 2] - HOVER_M[2]).min() > -0.5


def test_with_the_full_attitude_error_a_heading_reversal_cartwheels():
    """What tilt before yaw prevents: the full attitude error with the heading stepped by
    180 deg tilts the vehicle to 75.6 deg and drops it 1.05 m (measured)."""
    g = load_gains(overrides={"limits": {"yaw_weight": 1.0, "yaw_rate_auto_max_deg_s": math.inf}})
    f = fly_on_truth(Setpoint(HOVER_M + [-20.0, 0.0, 0.0], yaw_rad=math.pi), 10.0, gains=g)
    assert _tilt_deg(f).max() > 60.0
    assert (f.pos_enu_m[:, 2] - HOVER_M[2]).min() < -0.5


# -- wind ----------------------------------------------------------------------------------------


def test_constant_wind_the_integrators_remove_the_steady_state_error():
    wind = np.array([5.0, 0.0, 0.0])  # m/s, blowing towards the east
    f = fly_on_truth(Setpoint(HOVER_M), 30.0, wind_enu_m_s=wind)
    last = f.after(25.0)
    assert np.abs(f.pos_enu_m[last] - HOVER_M).max() < 0.0005  # measured: 0.24 mm (peak 4.7 cm at ~1 s)


def test_without_integrators_the_wind_leaves_the_offset_of_the_proportional_loops():
    wind = np.array([5.0, 0.0, 0.0])
    no_i = {"position": {"xy": {"ki": 0}, "z": {"ki": 0}}, "velocity": {"xy": {"ki": 0}, "z": {"ki": 0}}}
    f = fly_on_truth(Setpoint(HOVER_M), 15.0, gains=load_gains(overrides=no_i), wind_enu_m_s=wind)
    p = new_vehicle()[0].params
    # Drag on the hovering vehicle, F = 1/2 rho CdA_x |w| w (body x into the wind); the
    # velocity loop needs v_sp = -a / kv_v, the position loop an error v_sp / kp.
    accel = 0.5 * p.air_density_kg_m3 * p.drag_cda_body_m2[0] * wind[0] ** 2 / p.mass_kg
    g = load_gains()
    predicted = accel / (g.velocity.xy.kp * g.position.xy.kp)
    offset = f.pos_enu_m[f.after(12.0), 0].mean() - HOVER_M[0]
    assert offset == pytest.approx(predicted, rel=0.01)  # measured 0.0680 m vs 0.0681 m: 0.14 %


# -- the linear prediction ---------------------------------------------------------------------


def test_a_small_climb_agrees_with_python_controls_sampled_data_model():
    """A 0.1 m climb with separation off (so the loops are linear) against the discrete
    closed loop of python-control: the vertical PI-PI cascade at the position rate, the
    plant (first-order motor lag, double integrator) discretised with a zero-order hold."""
    gains = load_gains().without_integral_separation()
    step_m = 0.1
    f = fly_on_truth(Setpoint(HOVER_M + [0.0, 0.0, step_m]), 6.0, gains=gains)

    p = new_vehicle()[0].params
    Ts = 1.0 / gains.rates.position_hz
    tau = p.motor_tau_s
    # States z, z', thrust acceleration a (lagged): a' = (u - a) / tau.
    plant = ct.c2d(ct.ss([[0, 1, 0], [0, 0, 1], [0, 0, -1 / tau]], [[0], [0], [1 / tau]], np.eye(3)[:2], 0), Ts)
    plant = ct.ss(plant.A, plant.B, plant.C, plant.D, Ts, inputs=["u"], outputs=["z", "v"])

    def pi(g, inp, out):
        # The PID element: I_k = I_(k-1) + ki Ts e_k, u_k = kp e_k + I_k.
        return ct.ss([[1.0]], [[g.ki * Ts]], [[1.0]], [[g.kp + g.ki * Ts]], Ts, inputs=[inp], outputs=[out])

    loop = ct.interconnect(
        [
            plant,
            pi(gains.position.z, "ep", "vsp"),
            pi(gains.velocity.z, "ev", "u"),
            ct.summing_junction(["r", "-z"], "ep", dt=Ts),
            ct.summing_junction(["vsp", "-v"], "ev", dt=Ts),
        ],
        inputs=["r"],
        outputs=["z"],
    )
    n = int(round(6.0 / Ts))
    t = np.arange(n) * Ts
    predicted = ct.forced_response(loop, t, np.full(n, step_m)).outputs
    simulated = f.pos_enu_m[np.round(t / p.timestep_s).astype(int), 2] - HOVER_M[2]
    # Measured: 0.091 mm (MuJoCo's Euler steps and the 500 Hz physics under the 50 Hz
    # loops, which the zero-order-hold model leaves out); bound 0.2 mm, 0.2 % of the step.
    assert np.abs(simulated - predicted).max() < 2e-4
