"""One flight: the vehicle, its sensors, the estimator, the controller and the mission, stepped.

The loop, per physics step (500 Hz by default)::

    sensors sample the true measurands        (IMU 250 Hz, mag, baro 50 Hz, GPS 5 Hz)
    the estimator fuses what arrived          (or, flying on truth, the true state is taken)
    on each IMU sample:
        the navigator (the mission) runs when due, at the position-loop rate (50 Hz):
        sequenced on the ESTIMATE (reached, the land detector), scored on the TRUE state
        (closest approaches, touchdown, crashed, metrics)
        the controller runs on the ESTIMATE (its rate loop at the IMU rate)
    the recorder takes a sample when due (50 Hz by default)
    the vehicle is stepped with the rotor commands and the wind

One loop steps it (:func:`sim.compiled.loop.run`), from the first step to the last: every
component is a set of numba functions over its own records, which the readable classes
(``sim.plant.sensors``, ``sim.estimation.estimator``, ``controllers``, ``sim.navigation.mission``) hold, so the loop
steps the very state those objects show. It returns to this module at the steps where
the Python side has work: a GPS fix to take (the receiver uses pyproj, 5 times a second),
a motor fault, a navigator tick near the ground (where MuJoCo's contacts are asked) or
one that raised mission events (their messages, the log, notes, progress), and to draw
noise and wind ahead. With ``NUMBA_DISABLE_JIT=1`` the same functions run in the
interpreter, for debugging (the same flight to the last bit, far slower).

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

from controllers.cascade import MIN_VERTICAL_ACC_FRACTION_G, SP_SIZE, CascadeController
from controllers.gains import CascadeGains
from controllers.mixer import Airframe
from core.jit import without_dispatch
from sim.estimation.attitude_filter import AttitudeFilterConfig
from sim.compiled.loop import (ACT, FLAG_ARMED, FLAG_DRAG, FLAG_MOTOR_FAULTS, FLAG_RESET_CONTROLLER, FLAG_TRUTH,
                               FLAG_WIND, LOOP_DTYPE, N_FLAGS, NEED_NOISE, NEED_WIND, SENSE, TICKED, physics_arrays,
                               truth_addresses)
from sim.compiled.loop import run as loop_run
from sim.plant.energy import rotor_disk_area_m2
from sim.estimation.estimator import EST_POS, EST_QUAT, EST_SIZE, EstimatorConfig, NavigationEstimator, est_gps, est_publish, \
    state_of
from sim.plant.faults import MotorFaults, fault_notes
from sim.navigation.mission import EventKind, Mission, MissionEvent, MissionRefused, Status, navigator_tick, refusal
from sim.navigation.plan import FlightPlan
from sim.estimation.position_filter import PositionFilterConfig
from sim.scenario import SimScenario
from sim.plant.sensors import SAMPLE_SLACK_S, GpsFix, SensorConfig, SensorSuite
from sim.plant.state import VehicleState
from sim.summary import FlightSummary
from sim.plant.vehicle import Vehicle, VehicleParams, load_model
from sim.plant.wind import WindModel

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
# The loop hands over to the Python side this long before its next event is due,
# s: far above the rounding of the clocks (1e-13 s after hours), far below a timestep.
_HANDOFF_MARGIN_S = 1e-9
# Wind samples drawn ahead for the loop, physics steps.
_WIND_AHEAD_STEPS = 256


class FlightLog(Protocol):
    """Where a flight's samples go (``sim.recorder.FlightRecorder`` writes them to rerun).

    A log may also have ``sample_arrays`` (as ``FlightRecorder.sample_arrays``: the same
    sample from the arrays themselves, copied at once): the flight then uses it instead
    of :meth:`sample`, to build no state objects per sample. And it may lend its sample
    buffer (``sample_buffer``, ``buffered_samples`` and ``samples_written``, as
    ``FlightRecorder``'s): the loop then writes most samples' rows into it itself, and
    the Python side's samples (``sample_arrays`` or :meth:`sample`) come after the rows
    reported written.
    """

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
        truth: fly the controller on the ground truth (the model's frame sensors, at
            the IMU's samples) instead of the navigation estimate: named as such in the
            summary.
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
    # And the tilt aiding the IMU impulses of a window that ended at a delayed fix.
    attitude = replace(AttitudeFilterConfig(),
                       gps_tilt_latency_s=max(AttitudeFilterConfig().gps_tilt_latency_s, g.latency_s + 0.1))
    return EstimatorConfig(attitude=attitude, position=position)


def land_thrust_range_n(params: VehicleParams, gains: CascadeGains) -> tuple[float, float]:
    """The land detector's thrust range, N: the cascade's lowest collective thrust command
    when level (its vertical acceleration setpoint is g plus the vertical velocity loop's
    output, bounded by that loop's output limit, and never below
    ``MIN_VERTICAL_ACC_FRACTION_G`` g) and the hover thrust (the weight): PX4's
    ``MPC_THR_MIN`` and ``MPC_THR_HOVER``."""
    g = params.gravity_m_s2
    lowest = max(MIN_VERTICAL_ACC_FRACTION_G * g, g - gains.velocity.z.output_limit)
    return params.mass_kg * lowest, params.weight_n


def fly(
    sim: SimScenario,
    plan: FlightPlan,
    options: FlightOptions = FlightOptions(),
    log: FlightLog | None = None,
    progress: Callable[[float, float], None] | None = None,
    stop: Callable[[], str | None] | None = None,
) -> FlightSummary:
    """Fly a planned scenario.

    Args:
        sim: the scenario.
        plan: its flight plan (:func:`sim.navigation.plan.plan_flight`).
        options: truth / time-limit switches.
        log: where the samples go (a recorder), or None.
        progress: called with ``(sim_time_s, estimated_total_s)`` every
            ``PROGRESS_PERIOD_S`` of simulated time.
        stop: asked at each step the Python side handles (about 6 times a second of
            simulated time, at most): a reason ends the flight there as INTERRUPTED
            (``python -m sim.run`` passes the signals it received), None flies on.

    Returns:
        The summary.

    Raises:
        MissionRefused: a mission that cannot be flown (:func:`check_flyable`), before
            anything is stepped or logged.
    """
    flight = _Flight(sim, plan, options, log, progress, stop)
    data = flight.data
    qpos, qvel = data.qpos, data.qvel
    wall0 = time.perf_counter()
    try:
        flight.run()
    except (KeyboardInterrupt, SystemExit) as err:
        reason = "Ctrl-C (SIGINT)" if isinstance(err, KeyboardInterrupt) else (str(err) or "SystemExit")
        flight.mission.interrupt(float(data.time), f"interrupted by {reason}")
    except ValueError:
        # A non-finite state trips the checks of the loop and the filters before the
        # navigator sees it: that is a divergence, anything else a bug.
        if np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)):
            raise
        flight.mission.diverge(float(data.time), "the simulated state is not finite")
    wall = time.perf_counter() - wall0
    return flight.finish(wall)


class _Flight:
    """One flight's objects and bookkeeping, and the Python side of its loop.

    :meth:`run` steps :func:`sim.compiled.loop.run` over the components' own records and
    does, at the steps it hands back, what only Python does: the GPS receiver, the
    navigator's ticks near the ground (:meth:`_nav_tick`), what follows a tick with events
    (:meth:`_after_tick`), the motor faults, the recorder's samples the loop could not
    buffer.
    """

    def __init__(self, sim: SimScenario, plan: FlightPlan, options: FlightOptions, log: FlightLog | None,
                 progress: Callable[[float, float], None] | None = None,
                 stop: Callable[[], str | None] | None = None) -> None:
        self.sim, self.plan, self.options, self.log, self.progress = sim, plan, options, log, progress
        self.stop = stop
        model = load_model()
        model.opt.timestep = sim.physics.timestep_s
        self.vehicle = vehicle = Vehicle(model)
        self.params = params = vehicle.params
        self.dt = params.timestep_s
        self.enu = sim.enu
        rng_sensors, rng_wind = np.random.default_rng(sim.seed).spawn(2)
        self.sensors = SensorSuite(sim.sensors, self.enu, rng_sensors, self.dt,
                                   sim.faults if sim.faults.any else None)
        est_cfg = estimator_config(sim.sensors)
        # Flying on truth, the estimator is not stepped (the loop publishes the true state),
        # but it is there all the same: the loop's types, and so its compiled code, are one.
        self.estimator = NavigationEstimator.for_vehicle(params, self.enu, est_cfg)
        self.truth = options.truth
        align_s = 0.0 if options.truth else est_cfg.align_time_s
        self.controller = CascadeController(Airframe.from_params(params), sim.gains)
        self.wind = WindModel(sim.wind, rng_wind, self.dt)
        self.nav_period = 1.0 / sim.gains.rates.position_hz
        self.mission = mission = Mission(plan, sim.mission, params.landed_height_m,
                                         time_limit_s=options.time_limit_s, align_time_s=align_s,
                                         period_s=self.nav_period, air_density_kg_m3=params.air_density_kg_m3,
                                         disk_area_m2=rotor_disk_area_m2(model),
                                         thrust_range_n=land_thrust_range_n(params, sim.gains))
        problem = refusal(mission)
        if problem is not None:
            raise MissionRefused(problem)
        if mission.time_limit_s < mission.estimated_duration_s:
            mission.note(0.0, EventKind.FAULT, f"time limit of {mission.time_limit_s:.1f} s is shorter than the "
                         f"estimated mission time of {mission.estimated_duration_s:.1f} s: the mission will time out",
                         "warn")
        # Faults (sim.plant.faults): the motors' thrust scale below the controller, and the events
        # of the faults' start and end, noted at the navigator's ticks.
        self.motors = MotorFaults(sim.faults.motor_losses)
        self.motor_next_s = self.motors.next_s
        self.notes = fault_notes(sim.faults)
        self.outage = (sim.sensors.gps.outage_start_s, sim.sensors.gps.outage_end_s)
        self.outage_noted = [self.outage[0] is None, self.outage[0] is None]
        if log is not None:
            log.begin(sim, plan, params)

        self.data = vehicle.data
        self.sp = np.zeros(SP_SIZE)  # the controller's setpoint, as the mission's tick writes it
        # What the recording shows of the setpoint, ENU, m (NaN until the first guidance).
        self.setpoint_pos = mission.record[0].setpoint_shown_enu_m
        self.est = np.zeros(EST_SIZE)  # the published estimate (EST_* layout)
        self.thrust_cmd = np.zeros(len(vehicle._act_adr))  # the rotor commands, N, as the controller holds them
        est_publish(self.estimator.kernel, self.est)
        self.was_armed = False
        self.next_progress = 0.0
        self.n_logged = 0  # mission events passed to the log
        self.n_samples = 0
        # (time of validity, true antenna position, the fix in ENU)
        self.gps_truth: list[tuple[float, NDArray, NDArray]] = []
        # The loop's own record: when the Python side wants the navigator's ticks back, the
        # recorder's schedule and the rows it buffered, the wind of the last step.
        self.loop = np.zeros(1, LOOP_DTYPE).view(np.recarray)
        self._lp = lp = self.loop[0]  # a view of the one element
        lp.clear_z_m, lp.due_tolerance = vehicle.contact_free_height_m(), _DUE_TOLERANCE
        lp.rec_next_s, lp.rec_period_s = 0.0, 1.0 / sim.recording.rate_hz
        # The loop writes the recorder's rows into its buffer itself where the log lends it.
        self.kernel_rec = log is not None and hasattr(log, "sample_buffer")
        lp.record = self.kernel_rec

    # -- the Python side's work ------------------------------------------------------

    def _record(self, t_s: float) -> None:
        """A recorder's sample taken here (the loop's buffer is full, or the log has none)."""
        m, lp, log, vehicle, est = self.mission.record[0], self._lp, self.log, self.vehicle, self.est
        if hasattr(log, "sample_arrays"):  # the arrays themselves: no VehicleState to build
            log.sample_arrays(t_s, vehicle.sensor("truth_pos"), vehicle.sensor("truth_quat"),
                              vehicle.sensor("truth_linvel"), est[EST_POS:EST_POS + 3], est[EST_QUAT:EST_QUAT + 4],
                              self.setpoint_pos, vehicle.rotor_thrust_n, lp.wind_enu_m_s, float(m.cross_track_m),
                              self.mission.planned_so_far_m(), float(m.flown_m))
        else:
            log.sample(t_s, vehicle.true_state(), state_of(est), self.setpoint_pos, vehicle.rotor_thrust_n,
                       lp.wind_enu_m_s.copy(), float(m.cross_track_m), self.mission.planned_so_far_m(),
                       float(m.flown_m))
        self.n_samples += 1

    def _record_due(self, t: float) -> None:
        lp = self._lp
        period = lp.rec_period_s
        if self.log is not None and t >= lp.rec_next_s - _DUE_TOLERANCE * period:
            nxt = lp.rec_next_s + period
            lp.rec_next_s = nxt if nxt > t else t + period
            self._record(t)

    def _log_gps(self, fix: GpsFix) -> None:
        """Log a fix delivered, with the true antenna position kept when it was taken."""
        gps_truth = self.gps_truth
        while gps_truth and gps_truth[0][0] < fix.time_s:
            gps_truth.pop(0)
        if gps_truth and gps_truth[0][0] == fix.time_s:
            _, truth, fix_enu = gps_truth.pop(0)
            self.log.gps_fix(fix.time_s, fix_enu, truth)

    def _nav_tick(self, t: float) -> bool:
        """The navigator's tick (the mission, the metrics, the setpoint:
        :func:`sim.navigation.mission.navigator_tick`, what the loop runs itself away from the
        ground), with MuJoCo's contacts for its scoring, then its events. True when the
        mission has finished."""
        mission, data = self.mission, self.data
        navigator_tick(mission.record, mission.targets, mission.segments, mission.queue, t, data.qpos, data.qvel,
                       self.est, self.vehicle.rotor_thrust_n, self.thrust_cmd, self.vehicle.in_contact(),
                       self.truth or self.estimator.aligned, self.sp)
        return self._after_tick(t)

    def _after_tick(self, t: float) -> bool:
        """What follows a navigator tick: the notes due (GPS outage, faults), the events to
        the log, the progress report. True when the mission has finished."""
        mission = self.mission
        outage, outage_noted = self.outage, self.outage_noted
        if not outage_noted[0] and t >= outage[0]:
            outage_noted[0] = True
            mission.note(t, EventKind.SENSOR, "GPS outage begins", "warn")
        if not outage_noted[1] and t >= outage[1]:
            outage_noted[1] = True
            mission.note(t, EventKind.SENSOR, "GPS outage ends")
        notes = self.notes
        while notes and t >= notes[0][0]:
            _, text, level = notes.pop(0)
            mission.note(t, EventKind.FAULT, text, level)
        self._log_events()
        if mission.finished:
            return True
        if self.progress is not None and t >= self.next_progress:
            self.next_progress = t + PROGRESS_PERIOD_S
            self.progress(t, mission.estimated_duration_s)
        return False

    def _log_events(self) -> None:
        self.mission.drain()
        if self.log is not None:
            for ev in self.mission.events[self.n_logged:]:
                self.log.event(ev)
        self.n_logged = len(self.mission.events)

    def _sync_rows(self) -> None:
        """Count the rows the loop wrote into the recorder's buffer (after each return)."""
        if self.kernel_rec:
            lp, log = self._lp, self.log
            added = int(lp.rec_rows) - log.buffered_samples
            if added:
                self.n_samples += added
                log.samples_written(added)

    # -- the loop --------------------------------------------------------------------

    def run(self) -> None:
        """Step the loop until the mission finishes. The Python side runs at the steps the
        loop hands back, after their sensing half and before their acting half."""
        vehicle, mission, motors, data, log = self.vehicle, self.mission, self.motors, self.data, self.log
        gps, est, lp = self.sensors.gps, self.est, self._lp
        est_k = self.estimator.kernel
        phys = physics_arrays(vehicle).kernel  # (self.vehicle keeps the model and data alive)
        if self.kernel_rec:
            buffer, cols = log.sample_buffer()
            cols = np.asarray(cols, dtype=np.int64)
        else:  # placeholders of the same types (the loop never writes them)
            buffer, cols = np.zeros((1, 1)), np.zeros(12, dtype=np.int64)
        nav = (mission.record, mission.targets, mission.segments, mission.queue, self.loop, data.qpos, data.qvel,
               data.act, vehicle._act_adr.astype(np.int64), np.zeros(len(vehicle._act_adr)), truth_addresses(vehicle),
               buffer, cols)
        thrust = self.thrust_cmd
        imu_out, mag_out = np.zeros(6), np.zeros(3)
        flags = np.zeros(N_FLAGS, dtype=np.int64)
        flags[FLAG_DRAG] = vehicle.drag_enabled
        still = self.wind.still
        flags[FLAG_WIND] = not still
        flags[FLAG_MOTOR_FAULTS] = motors.active
        flags[FLAG_TRUTH] = self.truth
        # The wind of the coming steps, drawn ahead (it does not depend on the vehicle).
        wind_buf = np.zeros((1 if still else _WIND_AHEAD_STEPS, 3))
        wind_pos = wind_buf.shape[0]
        qpos, qvel = data.qpos, data.qvel
        t = data.time
        phase, have_imu = SENSE, False
        step = None  # run, after its first call without numba's type dispatch (the same types each time)
        while True:
            lp.py_from_s = self._python_nav_from()
            if self.kernel_rec:
                lp.rec_rows = log.buffered_samples  # the Python side may have added rows, or flushed them
            args = (phase, have_imu, self._next_python_time(), t, phys, self.sensors.records, est_k,
                    self.controller.record, nav, self.sp, est, thrust, imu_out, mag_out, flags, motors.scale,
                    wind_buf, wind_pos)
            if step is None:
                (t, phase, have_imu, wind_pos, reason), step = without_dispatch(loop_run, *args)
            else:
                t, phase, have_imu, wind_pos, reason = step(*args)
            self._sync_rows()
            if self.stop is not None and (why := self.stop()) is not None:
                mission.interrupt(float(data.time), f"interrupted by {why}")
                return
            if reason == NEED_NOISE:
                self.sensors.draw_noise()
                continue
            if reason == NEED_WIND:
                self.wind.fill(t, self.dt, wind_buf)
                wind_pos = 0
                continue
            # A step in the Python side's hands, its sensing done (STOP, or TICKED: the
            # navigator's tick done too).
            if t != data.time:
                raise AssertionError(f"the loop's clock {t!r} differs from MuJoCo's {data.time!r}")
            if not (math.isfinite(est[EST_POS]) and math.isfinite(qpos[2]) and math.isfinite(qvel[2])):
                raise ValueError("the simulated or estimated state is not finite")
            if gps.is_due(t):
                m = vehicle.measurands()
                fix = gps.take(m)
                if fix is not None:
                    antenna = gps.queued_antenna_enu_m()
                    if log is not None:
                        self.gps_truth.append((t, m.gps_pos_enu_m, antenna))
                    if fix.arrival_s <= t + SAMPLE_SLACK_S and not self.truth:
                        # No latency: delivered at once, after the step's other sensors
                        # (gps.deliver below takes it off the queue).
                        est_gps(est_k, fix.time_s, antenna, fix.vel_enu_m_s, t)
                        est_publish(est_k, est)
            # The fixes delivered up to now, for the recording.
            while (delivered := gps.deliver(t)) is not None:
                if log is not None:
                    self._log_gps(delivered)
            if have_imu:
                if reason == TICKED:
                    if self._after_tick(t):
                        return
                elif mission.due(t, _DUE_TOLERANCE) and self._nav_tick(t):
                    return
                if mission.record[0].reset_controller:  # the land detector's ground contact began
                    mission.record[0].reset_controller = False
                    flags[FLAG_RESET_CONTROLLER] = 1
                if mission.armed and not self.was_armed:
                    flags[FLAG_RESET_CONTROLLER] = 1
                    self.was_armed = True
                flags[FLAG_ARMED] = mission.armed
            self._record_due(t)
            if t >= self.motor_next_s:
                motors.advance(t)
                self.motor_next_s = motors.next_s
                flags[FLAG_MOTOR_FAULTS] = motors.active
            phase = ACT

    def _next_python_time(self) -> float:
        """A time before which the Python side has no work (a GPS fix to take, motor faults;
        the recorder where the loop does not buffer its samples). Early by a margin far
        above the clocks' rounding: a step handed to the Python side with nothing due is
        handled all the same."""
        lp = self._lp
        t = min(
            lp.rec_next_s - _DUE_TOLERANCE * lp.rec_period_s if self.log is not None and not self.kernel_rec
            else math.inf,
            self.sensors.gps.next_due_s(), self.motor_next_s,
        )
        return t - _HANDOFF_MARGIN_S

    def _python_nav_from(self) -> float:
        """The time from which the navigator's ticks are followed by the Python side's work,
        whatever the mission does: a note due (GPS outage, fault) or a progress report, s."""
        t = self.next_progress if self.progress is not None else math.inf
        for start, noted in zip(self.outage, self.outage_noted):
            if not noted:
                t = min(t, start)
        if self.notes:
            t = min(t, self.notes[0][0])
        return t

    # -- the end ---------------------------------------------------------------------

    def finish(self, wall: float) -> FlightSummary:
        """The final record and the summary."""
        self._sync_rows()  # what the loop wrote since its last return (an interrupt)
        sim, plan, mission, data = self.sim, self.plan, self.mission, self.data
        m = mission.record[0]

        def rms(sum_sq: float) -> float:
            return math.sqrt(sum_sq / m.n_metric) if m.n_metric else 0.0

        t = float(data.time)
        if self.log is not None:
            self._log_events()
            if np.all(np.isfinite(data.qpos)):
                self._record(t)  # the final state, so that the recording ends where the summary does
        mission_time = mission.mission_time_s
        summary = FlightSummary(
            scenario=sim.name,
            status=mission.status,
            message=mission.message,
            seed=sim.seed,
            truth=self.options.truth,
            algorithm=plan.algorithm,
            endpoints=str(plan.endpoints) + (" from home" if plan.from_home else ""),
            order=plan.names,
            targets_total=len(sim.scenario.targets),
            targets_reached=mission.targets_within,
            planned_length_m=plan.planned_length_m,
            route_length_m=float(plan.route.length),
            climb_m=mission.climb_m,
            descent_m=mission.descent_m,
            flown_length_m=float(m.flown_m),
            mission_time_s=mission_time,
            estimated_mission_time_s=mission.estimated_duration_s,
            sim_time_s=t,
            wall_time_s=wall,
            real_time_factor=t / wall if wall > 0.0 else math.inf,
            max_cross_track_m=float(m.cross_track_max_m),
            rms_cross_track_m=rms(float(m.cross_track_sq_m2)),
            energy_j=float(m.energy_j),
            mean_power_w=float(m.energy_j) / mission_time if mission_time > 0.0 else 0.0,
            nav_error_max_h_m=float(m.nav_error_max_h_m),
            nav_error_rms_h_m=rms(float(m.nav_error_sq_m2)),
            touchdown_speed_m_s=mission.touchdown_speed_m_s,
            max_tilt_deg=mission.max_tilt_deg,
            max_altitude_deficit_m=mission.max_altitude_deficit_m,
            max_altitude_deficit_est_m=mission.max_altitude_deficit_est_m,
            true_miss_m=tuple(mission.true_misses),
            visits=tuple(mission.visits),
            missed=tuple(mission.missed),
            events=tuple(mission.events),
            recording=None,
            pose_samples=self.n_samples,
            physics_rate_hz=1.0 / self.dt,
            imu_rate_hz=sim.sensors.imu.rate_hz,
            navigator_rate_hz=sim.gains.rates.position_hz,
        )
        if self.log is not None:
            self.log.end(summary)
        return summary


def exit_code(status: Status) -> int:
    """The CLI's exit code for a mission status: 0 completed, 1 any failure."""
    return 0 if status.succeeded else 1


def prepare_engine(sim: SimScenario, plan: FlightPlan) -> float:
    """Load the loop's compiled code, compiling it first if numba's disk cache has none
    (once per installation): a flight of the scenario cut short just after the
    alignment. Returns the wall time it took, s."""
    wall0 = time.perf_counter()
    cut = estimator_config(sim.sensors).align_time_s + 0.5
    try:
        fly(sim, plan, FlightOptions(time_limit_s=cut))
    except MissionRefused:
        pass  # nothing to fly: the caller reports the refusal
    return time.perf_counter() - wall0


def check_flyable(sim: SimScenario, plan: FlightPlan, options: FlightOptions = FlightOptions()) -> str | None:
    """Why the planned mission cannot be flown (one line), or None: what :func:`fly`
    would refuse, found without stepping anything (``python -m sim.run`` exits 2 on it)."""
    model = load_model()
    params = VehicleParams.from_model(model)
    align_s = 0.0 if options.truth else estimator_config(sim.sensors).align_time_s
    mission = Mission(plan, sim.mission, params.landed_height_m, time_limit_s=options.time_limit_s,
                      align_time_s=align_s, thrust_range_n=land_thrust_range_n(params, sim.gains))
    return refusal(mission)
