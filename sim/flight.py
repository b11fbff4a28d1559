"""One flight: the vehicle, its sensors, the estimator, the controller and the mission, stepped.

The loop, per physics step (500 Hz by default)::

    sensors sample the true measurands        (IMU 250 Hz, mag, baro 50 Hz, GPS 5 Hz)
    the estimator fuses what arrived
    on each IMU sample:
        the navigator (the mission) runs when due, at the position-loop rate (50 Hz), on
        the TRUE state: reached, landed, crashed, metrics
        the controller runs on the ESTIMATE (its rate loop at the IMU rate)
    the recorder takes a sample when due (50 Hz by default)
    the vehicle is stepped with the rotor commands and the wind

The controller and the navigator share one time grid from arming, so that each run of the
position loop sees a fresh setpoint. The metrics (flown length, cross-track error,
energy, navigation error) are sampled at the navigator's rate, from arming to landing.

An interrupt (``KeyboardInterrupt``, or the ``SystemExit`` that ``python -m sim.run``
raises on SIGTERM) ends the mission as INTERRUPTED and :func:`fly` returns normally, so
that the caller can close the recording and report. The recorder is only a
:class:`FlightLog`: this module does not import rerun.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from controllers.cascade import CascadeController, Setpoint
from controllers.mixer import Airframe
from sim.energy import induced_power_w, rotor_disk_area_m2
from sim.estimator import EstimatorConfig, NavigationEstimator, TruthEstimator
from sim.faults import MotorFaults, fault_notes
from sim.mission import EventKind, Mission, MissionEvent, MissionRefused, Status, refusal
from sim.plan import FlightPlan
from sim.position_filter import PositionFilterConfig
from sim.scenario import SimScenario
from sim.sensors import SensorConfig, SensorSuite
from sim.state import VehicleState
from sim.summary import FlightSummary
from sim.vehicle import Vehicle, VehicleParams, load_model
from sim.wind import WindModel

# Floors of the measurement noise the position filter is told (ideal sensors have 0,
# which a Kalman filter cannot take): m, m/s, m.
_MIN_GPS_POS_STD_M = 0.1
_MIN_GPS_VEL_STD_M_S = 0.01
_MIN_BARO_STD_M = 0.01
# How often the progress callback is offered the time, s of simulated time.
PROGRESS_PERIOD_S = 0.5
# Scheduling slack: ticks are due within this fraction of their period (the clock is a
# sum of float timesteps).
_DUE_TOLERANCE = 1e-6


class FlightLog(Protocol):
    """Where a flight's samples go (``sim.recorder.FlightRecorder`` writes them to rerun)."""

    def begin(self, sim: SimScenario, plan: FlightPlan, params: VehicleParams) -> None:
        """The static scene, before the first sample."""

    def sample(
        self,
        time_s: float,
        truth: VehicleState,
        estimate: VehicleState,
        setpoint_enu_m: NDArray,
        thrust_n: NDArray,
        wind_enu_m_s: NDArray,
        cross_track_m: float,
        planned_so_far_m: float,
        flown_so_far_m: float,
    ) -> None:
        """One sample of the flight (see :meth:`sim.recorder.FlightRecorder.sample`)."""

    def gps_fix(self, time_s: float, fix_enu_m: NDArray, truth_enu_m: NDArray) -> None:
        """A GPS fix as delivered (back in ENU), at its time of validity, with the true antenna position."""

    def event(self, event: MissionEvent) -> None:
        """A mission event."""

    def end(self, summary: FlightSummary) -> None:
        """The flight is over."""


@dataclass(frozen=True)
class FlightOptions:
    """Switches of a flight.

    Attributes:
        truth: fly the controller on the ground truth (``TruthEstimator``) instead of
            the navigation estimate: named as such in the summary.
        time_limit_s: overrides the scenario's time limit, s.
    """

    truth: bool = False
    time_limit_s: float | None = None


def estimator_config(sensors: SensorConfig) -> EstimatorConfig:
    """The estimator told the noise of the sensors it fuses, as an autopilot is configured
    for its receiver and barometer (with floors for ideal sensors)."""
    g = sensors.gps
    position = replace(
        PositionFilterConfig(),
        gps_pos_std_h_m=max(g.pos_std_h_m, _MIN_GPS_POS_STD_M),
        gps_pos_std_v_m=max(g.pos_std_v_m, _MIN_GPS_POS_STD_M),
        gps_vel_std_h_m_s=max(g.vel_std_h_m_s, _MIN_GPS_VEL_STD_M_S),
        gps_vel_std_v_m_s=max(g.vel_std_v_m_s, _MIN_GPS_VEL_STD_M_S),
        baro_std_m=max(sensors.baro.noise_std_m, _MIN_BARO_STD_M),
        # A delayed fix must find its time of validity in the filter's history.
        history_s=max(PositionFilterConfig().history_s, 2.0 * g.latency_s + 0.1),
    )
    return EstimatorConfig(position=position)


def fly(
    sim: SimScenario,
    plan: FlightPlan,
    options: FlightOptions = FlightOptions(),
    log: FlightLog | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> FlightSummary:
    """Fly a planned scenario.

    Args:
        sim: the scenario.
        plan: its flight plan (:func:`sim.plan.plan_flight`).
        options: truth / time-limit switches.
        log: where the samples go (a recorder), or None.
        progress: called with ``(sim_time_s, estimated_total_s)`` every
            ``PROGRESS_PERIOD_S`` of simulated time.

    Returns:
        The summary.

    Raises:
        MissionRefused: a mission that cannot be flown (:func:`check_flyable`), before
            anything is stepped or logged.
    """
    model = load_model()
    model.opt.timestep = sim.physics.timestep_s
    vehicle = Vehicle(model)
    params = vehicle.params
    dt = params.timestep_s
    enu = sim.enu
    rng_sensors, rng_wind = np.random.default_rng(sim.seed).spawn(2)
    sensors = SensorSuite(sim.sensors, enu, rng_sensors, dt, sim.faults if sim.faults.any else None)
    est_cfg = estimator_config(sim.sensors)
    if options.truth:
        estimator = TruthEstimator(vehicle.true_state)
        align_s = 0.0
    else:
        estimator = NavigationEstimator.for_vehicle(params, enu, est_cfg)
        align_s = est_cfg.align_time_s
    controller = CascadeController(Airframe.from_params(params), sim.gains)
    wind = WindModel(sim.wind, rng_wind, dt)
    mission = Mission(plan, sim.mission, params.landed_height_m, time_limit_s=options.time_limit_s,
                      align_time_s=align_s)
    problem = refusal(mission)
    if problem is not None:
        raise MissionRefused(problem)
    if mission.time_limit_s < mission.estimated_duration_s:
        mission.note(0.0, EventKind.FAULT, f"time limit of {mission.time_limit_s:.1f} s is shorter than the "
                     f"estimated mission time of {mission.estimated_duration_s:.1f} s: the mission will time out",
                     "warn")
    # Faults (sim.faults): the motors' thrust scale below the controller, and the events
    # of the faults' start and end, noted at the navigator's ticks.
    motors = MotorFaults(sim.faults.motor_losses)
    motor_next_s = motors.next_s
    notes = fault_notes(sim.faults)
    disk_area = rotor_disk_area_m2(model)
    rho = params.air_density_kg_m3

    nav_period = 1.0 / sim.gains.rates.position_hz
    rec_period = 1.0 / sim.recording.rate_hz
    outage = (sim.sensors.gps.outage_start_s, sim.sensors.gps.outage_end_s)
    outage_noted = [outage[0] is None, outage[0] is None]

    if log is not None:
        log.begin(sim, plan, params)

    data = vehicle.data
    qpos, qvel = data.qpos, data.qvel
    stopped = np.zeros(4)
    thrust = stopped
    setpoint: Setpoint | None = None
    no_setpoint = np.full(3, np.nan)
    last_guidance = None
    was_armed = False
    next_nav = next_rec = next_progress = 0.0
    n_logged = 0  # mission events passed to the log
    metrics = _Metrics(rho, disk_area, nav_period)
    n_samples = 0
    gps = sensors.gps
    last_gps_err = gps.last_error_enu_m
    gps_truth: list[tuple[float, NDArray]] = []  # (time of validity, true antenna position)
    wind_now = np.zeros(3)
    wall0 = time.perf_counter()

    def record(t_s: float) -> None:
        nonlocal n_samples
        log.sample(t_s, vehicle.true_state(), estimator.state,
                   setpoint.pos_enu_m if setpoint is not None else no_setpoint,
                   vehicle.rotor_thrust_n, wind_now, metrics.cross_track_m, mission.planned_so_far_m(),
                   metrics.flown_m)
        n_samples += 1

    try:
        while True:
            t = data.time
            # Between IMU samples nothing is sampled (any_due is false): nothing to fuse
            # or control, only the physics to step.
            if sensors.any_due(t):
                readings = sensors.update(vehicle.measurands())
                if log is not None:
                    if gps.last_error_enu_m is not last_gps_err:
                        # A fix was taken now (delivered after the latency, or never in an
                        # outage): keep the true antenna position for the recording.
                        last_gps_err = gps.last_error_enu_m
                        gps_truth.append((t, vehicle.measurands().gps_pos_enu_m))
                    if readings.gps is not None:
                        fix = readings.gps
                        while gps_truth and gps_truth[0][0] < fix.time_s:
                            gps_truth.pop(0)
                        if gps_truth and gps_truth[0][0] == fix.time_s:
                            log.gps_fix(fix.time_s, enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m), gps_truth.pop(0)[1])
                imu = readings.imu
                if imu is not None:
                    estimator.update(readings)
                elif not options.truth and (readings.gps is not None or readings.baro is not None
                                            or readings.mag is not None):
                    estimator.update(readings)
                if imu is not None:
                    if t >= next_nav - _DUE_TOLERANCE * nav_period:
                        # The navigator's grid; restarted from now if ticks were skipped.
                        next_nav = next_nav + nav_period if next_nav + nav_period > t else t + nav_period
                        pos = qpos[0:3].copy()
                        qx, qy = qpos[4], qpos[5]
                        metrics.move_to(pos)
                        guidance = mission.update(t, pos, float(qvel[2]), 1.0 - 2.0 * (qx * qx + qy * qy),
                                                  vehicle.in_contact(), estimator.aligned)
                        if mission.armed:
                            metrics.armed_tick(pos, estimator.state.pos_enu_m, mission.cross_track_m(pos),
                                               vehicle.rotor_thrust_n)
                        if not outage_noted[0] and t >= outage[0]:
                            outage_noted[0] = True
                            mission.note(t, EventKind.SENSOR, "GPS outage begins", "warn")
                        if not outage_noted[1] and t >= outage[1]:
                            outage_noted[1] = True
                            mission.note(t, EventKind.SENSOR, "GPS outage ends")
                        while notes and t >= notes[0][0]:
                            _, text, level = notes.pop(0)
                            mission.note(t, EventKind.FAULT, text, level)
                        if log is not None:
                            for ev in mission.events[n_logged:]:
                                log.event(ev)
                        n_logged = len(mission.events)
                        if mission.finished:
                            break
                        if guidance is not last_guidance and guidance is not None:
                            ref = guidance.reference
                            setpoint = Setpoint(ref.pos_enu_m, guidance.yaw_rad, ref.vel_enu_m_s, ref.acc_enu_m_s2)
                            last_guidance = guidance
                        if progress is not None and t >= next_progress:
                            next_progress = t + PROGRESS_PERIOD_S
                            progress(t, mission.estimated_duration_s)
                    if mission.armed:
                        if not was_armed:
                            controller.reset()
                            was_armed = True
                        thrust = controller.update_thrust(estimator.state, setpoint, t)
                    else:
                        thrust = stopped
            if log is not None and t >= next_rec - _DUE_TOLERANCE * rec_period:
                next_rec = next_rec + rec_period if next_rec + rec_period > t else t + rec_period
                record(t)
            w = wind.sample(t)
            if w is not None:
                wind_now = w
            if t >= motor_next_s:
                motors.advance(t)
                motor_next_s = motors.next_s
            vehicle.step(motors.apply(thrust) if motors.active else thrust, w)
    except (KeyboardInterrupt, SystemExit) as err:
        reason = "Ctrl-C (SIGINT)" if isinstance(err, KeyboardInterrupt) else (str(err) or "SystemExit")
        mission.interrupt(float(data.time), f"interrupted by {reason}")
    except ValueError:
        # A non-finite state trips the checks of VehicleState and the filters before the
        # navigator sees it: that is a divergence, anything else a bug.
        if np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)):
            raise
        mission.diverge(float(data.time), "the simulated state is not finite")
    wall = time.perf_counter() - wall0
    t = float(data.time)

    if log is not None:
        for ev in mission.events[n_logged:]:
            log.event(ev)
        if np.all(np.isfinite(qpos)):
            record(t)  # the final state, so that the recording ends where the summary does
    mission_time = mission.mission_time_s
    reached = {v.name for v in mission.visits}
    summary = FlightSummary(
        scenario=sim.name,
        status=mission.status,
        message=mission.message,
        seed=sim.seed,
        truth=options.truth,
        algorithm=plan.algorithm,
        endpoints=str(plan.endpoints) + (" from home" if plan.from_home else ""),
        order=plan.names,
        targets_total=len(sim.scenario.targets),
        targets_reached=len(reached),
        planned_length_m=plan.planned_length_m,
        route_length_m=float(plan.route.length),
        climb_m=mission.climb_m,
        descent_m=mission.descent_m,
        flown_length_m=metrics.flown_m,
        mission_time_s=mission_time,
        estimated_mission_time_s=mission.estimated_duration_s,
        sim_time_s=t,
        wall_time_s=wall,
        real_time_factor=t / wall if wall > 0.0 else math.inf,
        max_cross_track_m=metrics.cross_track_max_m,
        rms_cross_track_m=metrics.rms(metrics.cross_track_sq),
        energy_j=metrics.energy_j,
        mean_power_w=metrics.energy_j / mission_time if mission_time > 0.0 else 0.0,
        nav_error_max_h_m=metrics.nav_error_max_h_m,
        nav_error_rms_h_m=metrics.rms(metrics.nav_error_sq),
        touchdown_speed_m_s=mission.touchdown_speed_m_s,
        visits=tuple(mission.visits),
        missed=tuple(mission.missed),
        events=tuple(mission.events),
        recording=None,
        pose_samples=n_samples,
        physics_rate_hz=1.0 / dt,
        imu_rate_hz=sim.sensors.imu.rate_hz,
        navigator_rate_hz=sim.gains.rates.position_hz,
    )
    if log is not None:
        log.end(summary)
    return summary


class _Metrics:
    """Flown length, cross-track and navigation errors and energy, at the navigator's rate.

    Args:
        air_density_kg_m3, disk_area_m2: for the induced power (:mod:`sim.energy`).
        period_s: the navigator's period, s (the energy's integration step).
    """

    def __init__(self, air_density_kg_m3: float, disk_area_m2: float, period_s: float) -> None:
        self._rho, self._area, self._dt = air_density_kg_m3, disk_area_m2, period_s
        self._prev: NDArray | None = None
        self.flown_m = 0.0
        self.cross_track_m = 0.0
        self.cross_track_max_m = 0.0
        self.cross_track_sq = 0.0
        self.nav_error_max_h_m = 0.0
        self.nav_error_sq = 0.0
        self.energy_j = 0.0
        self.n = 0

    def move_to(self, pos_enu_m: NDArray) -> None:
        """Add the way from the last armed tick to here to the flown length."""
        if self._prev is not None:
            d = pos_enu_m - self._prev
            self.flown_m += math.sqrt(float(d @ d))
            self._prev = pos_enu_m

    def armed_tick(self, pos_enu_m: NDArray, est_pos_enu_m: NDArray, cross_track_m: float,
                   thrust_n: NDArray) -> None:
        """Metrics of one tick while armed (the first starts the flown length)."""
        if self._prev is None:
            self._prev = pos_enu_m
        self.cross_track_m = cross_track_m
        self.cross_track_max_m = max(self.cross_track_max_m, cross_track_m)
        self.cross_track_sq += cross_track_m * cross_track_m
        e = est_pos_enu_m - pos_enu_m
        nav_h = math.hypot(e[0], e[1])
        self.nav_error_max_h_m = max(self.nav_error_max_h_m, nav_h)
        self.nav_error_sq += nav_h * nav_h
        self.energy_j += induced_power_w(thrust_n, self._rho, self._area) * self._dt
        self.n += 1

    def rms(self, sum_sq: float) -> float:
        return math.sqrt(sum_sq / self.n) if self.n else 0.0


def exit_code(status: Status) -> int:
    """The CLI's exit code for a mission status: 0 completed, 1 any failure."""
    return 0 if status.succeeded else 1


def check_flyable(sim: SimScenario, plan: FlightPlan, options: FlightOptions = FlightOptions()) -> str | None:
    """Why the planned mission cannot be flown (one line), or None: what :func:`fly`
    would refuse, found without stepping anything (``python -m sim.run`` exits 2 on it)."""
    model = load_model()
    params = VehicleParams.from_model(model)
    align_s = 0.0 if options.truth else estimator_config(sim.sensors).align_time_s
    mission = Mission(plan, sim.mission, params.landed_height_m, time_limit_s=options.time_limit_s,
                      align_time_s=align_s)
    return refusal(mission)
