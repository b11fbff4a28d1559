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

Two engines step this loop (:class:`FlightOptions`): ``python`` runs the readable classes
at every physics step; ``compiled`` (the default) runs the first second (the estimator's
alignment on the ground) the same way, then hands the sensors, estimator, controller and
physics to :mod:`sim.compiled`, and with them the navigator's quiet ticks (setpoint and
metrics, when nothing can happen in the mission) and the recorder's samples
(:mod:`sim.compiled.navigator`). It keeps in Python, through the same methods, the rest:
every tick where the mission might change (events, phases, failures), the GPS receiver,
the faults. Both fly the same mission to rounding (``tests/test_compiled_flight.py``).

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
from sim.attitude_filter import AttitudeFilterConfig
from sim.energy import induced_power_w, rotor_disk_area_m2
from sim.estimator import EstimatorConfig, NavigationEstimator, TruthEstimator
from sim.faults import MotorFaults, fault_notes
from sim.mission import EventKind, Mission, MissionEvent, MissionRefused, Status, refusal
from sim.plan import FlightPlan
from sim.position_filter import PositionFilterConfig
from sim.scenario import SimScenario
from sim.sensors import GpsFix, SensorConfig, SensorSuite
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
# The engines (FlightOptions.engine).
ENGINES = ("compiled", "python")
# The compiled loop hands over to the Python side this long before its next event is due,
# s: far above the rounding of the clocks (1e-13 s after hours), far below a timestep.
_HANDOFF_MARGIN_S = 1e-9
# Wind samples drawn ahead for the compiled loop, physics steps.
_WIND_AHEAD_STEPS = 256
_STOPPED = np.zeros(4)
_STOPPED.flags.writeable = False
_NO_SETPOINT = np.full(3, np.nan)
_NO_SETPOINT.flags.writeable = False


class FlightLog(Protocol):
    """Where a flight's samples go (``sim.recorder.FlightRecorder`` writes them to rerun).

    A log may also have ``sample_arrays`` (as ``FlightRecorder.sample_arrays``: the same
    sample from the arrays themselves, copied at once): the compiled engine then uses it
    instead of :meth:`sample`, to build no state objects per sample. And it may lend its
    sample buffer (``sample_buffer``, ``buffered_samples`` and ``samples_written``, as
    ``FlightRecorder``'s): the compiled loop then writes most samples' rows into it
    itself, and the Python side's samples (``sample_arrays`` or :meth:`sample`) come
    after the rows reported written.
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
        truth: fly the controller on the ground truth (``TruthEstimator``) instead of
            the navigation estimate: named as such in the summary.
        time_limit_s: overrides the scenario's time limit, s.
        engine: ``"compiled"`` (default): after the estimator's alignment, the per-step
            work runs in :mod:`sim.compiled`; ``"python"``: the readable classes at every
            step, the reference the compiled engine is tested against. Flying on truth
            always uses the Python engine.
    """

    truth: bool = False
    time_limit_s: float | None = None
    engine: str = "compiled"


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
        options: truth / time-limit / engine switches.
        log: where the samples go (a recorder), or None.
        progress: called with ``(sim_time_s, estimated_total_s)`` every
            ``PROGRESS_PERIOD_S`` of simulated time.

    Returns:
        The summary.

    Raises:
        MissionRefused: a mission that cannot be flown (:func:`check_flyable`), before
            anything is stepped or logged.
    """
    flight = _Flight(sim, plan, options, log, progress)
    data = flight.data
    qpos, qvel = data.qpos, data.qvel
    wall0 = time.perf_counter()
    try:
        if options.engine == "python" or options.truth:
            flight.run_python()
        elif flight.run_python(until_aligned=True):
            # Aligned (the first second, on the ground): the rest in compiled code.
            flight.run_compiled()
    except (KeyboardInterrupt, SystemExit) as err:
        reason = "Ctrl-C (SIGINT)" if isinstance(err, KeyboardInterrupt) else (str(err) or "SystemExit")
        flight.mission.interrupt(float(data.time), f"interrupted by {reason}")
    except ValueError:
        # A non-finite state trips the checks of VehicleState and the filters before the
        # navigator sees it: that is a divergence, anything else a bug.
        if np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel)):
            raise
        flight.mission.diverge(float(data.time), "the simulated state is not finite")
    wall = time.perf_counter() - wall0
    return flight.finish(wall)


class _Flight:
    """One flight's objects and bookkeeping, stepped by either engine.

    :meth:`run_python` steps the readable classes at every physics step;
    :meth:`run_compiled` hands the per-step work (IMU, estimator propagation, controller,
    physics) to :mod:`sim.compiled`, with the navigator's quiet ticks and the recorder's
    samples (:mod:`sim.compiled.navigator`, twins of :meth:`_nav_tick` and :meth:`_record`),
    and keeps in Python the navigator's other ticks, the GPS receiver and the faults,
    through the same methods (:meth:`_nav_tick`, :meth:`_record`, :meth:`_log_gps`), so
    that both engines fly the same mission logic.
    """

    def __init__(self, sim: SimScenario, plan: FlightPlan, options: FlightOptions, log: FlightLog | None,
                 progress: Callable[[float, float], None] | None) -> None:
        if options.engine not in ENGINES:
            raise ValueError(f"FlightOptions.engine must be one of {ENGINES}, got {options.engine!r}")
        self.sim, self.plan, self.options, self.log, self.progress = sim, plan, options, log, progress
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
        if options.truth:
            self.estimator = TruthEstimator(vehicle.true_state)
            align_s = 0.0
        else:
            self.estimator = NavigationEstimator.for_vehicle(params, self.enu, est_cfg)
            align_s = est_cfg.align_time_s
        # The estimate as the Python side reads it (the compiled engine replaces both).
        self.estimate: Callable[[], VehicleState] = lambda: self.estimator.state
        self.estimate_pos: Callable[[], NDArray] = lambda: self.estimator.state.pos_enu_m
        self.controller = CascadeController(Airframe.from_params(params), sim.gains)
        self.wind = WindModel(sim.wind, rng_wind, self.dt)
        self.mission = mission = Mission(plan, sim.mission, params.landed_height_m,
                                         time_limit_s=options.time_limit_s, align_time_s=align_s)
        problem = refusal(mission)
        if problem is not None:
            raise MissionRefused(problem)
        if mission.time_limit_s < mission.estimated_duration_s:
            mission.note(0.0, EventKind.FAULT, f"time limit of {mission.time_limit_s:.1f} s is shorter than the "
                         f"estimated mission time of {mission.estimated_duration_s:.1f} s: the mission will time out",
                         "warn")
        # Faults (sim.faults): the motors' thrust scale below the controller, and the events
        # of the faults' start and end, noted at the navigator's ticks.
        self.motors = MotorFaults(sim.faults.motor_losses)
        self.motor_next_s = self.motors.next_s
        self.notes = fault_notes(sim.faults)
        self.nav_period = 1.0 / sim.gains.rates.position_hz
        self.rec_period = 1.0 / sim.recording.rate_hz
        self.outage = (sim.sensors.gps.outage_start_s, sim.sensors.gps.outage_end_s)
        self.outage_noted = [self.outage[0] is None, self.outage[0] is None]
        self.metrics = _Metrics(params.air_density_kg_m3, rotor_disk_area_m2(model), self.nav_period)
        if log is not None:
            log.begin(sim, plan, params)

        self.data = vehicle.data
        self.thrust = _STOPPED
        self.setpoint: Setpoint | None = None
        self.setpoint_pos: NDArray = _NO_SETPOINT  # what the recording shows, ENU, m
        self.steer: Callable[[object], None] = self._steer
        self.last_guidance = None
        self.was_armed = False
        self.next_nav = self.next_rec = self.next_progress = 0.0
        self.n_logged = 0  # mission events passed to the log
        self.n_samples = 0
        self.last_gps_err = self.sensors.gps.last_error_enu_m
        # (time of validity, true antenna position, the fix in ENU if already converted)
        self.gps_truth: list[tuple[float, NDArray, NDArray | None]] = []
        self.wind_now = np.zeros(3)
        # The compiled engine's: whether its loop takes the navigator's and the recorder's
        # ticks, and what writes its state back into the objects above.
        self.kernel_nav = self.kernel_rec = False
        self.sync: Callable[[], None] = lambda: None

    # -- shared by both engines ------------------------------------------------------

    def _record(self, t_s: float) -> None:
        self.log.sample(t_s, self.vehicle.true_state(), self.estimate(),
                        self.setpoint_pos,
                        self.vehicle.rotor_thrust_n, self.wind_now, self.metrics.cross_track_m,
                        self.mission.planned_so_far_m(), self.metrics.flown_m)
        self.n_samples += 1

    def _record_due(self, t: float) -> None:
        if self.log is not None and t >= self.next_rec - _DUE_TOLERANCE * self.rec_period:
            self.next_rec = self.next_rec + self.rec_period if self.next_rec + self.rec_period > t else t + self.rec_period
            self._record(t)

    def _log_gps(self, t: float, fix: GpsFix | None, taken: bool = True) -> None:
        """Keep the true antenna position of each fix taken now (unless ``taken`` is False:
        the caller keeps it), and log a fix delivered."""
        gps = self.sensors.gps
        if taken and gps.last_error_enu_m is not self.last_gps_err:
            # A fix was taken now (delivered after the latency, or never in an outage):
            # keep the true antenna position for the recording.
            self.last_gps_err = gps.last_error_enu_m
            self.gps_truth.append((t, self.vehicle.measurands().gps_pos_enu_m, None))
        if fix is not None:
            gps_truth = self.gps_truth
            while gps_truth and gps_truth[0][0] < fix.time_s:
                gps_truth.pop(0)
            if gps_truth and gps_truth[0][0] == fix.time_s:
                _, truth, fix_enu = gps_truth.pop(0)
                if fix_enu is None:
                    fix_enu = self.enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m)
                self.log.gps_fix(fix.time_s, fix_enu, truth)

    def _nav_due(self, t: float) -> bool:
        return t >= self.next_nav - _DUE_TOLERANCE * self.nav_period

    def _nav_tick(self, t: float) -> bool:
        """The navigator's tick (on the TRUE state): mission, metrics, events, setpoint.
        True when the mission has finished."""
        # The navigator's grid; restarted from now if ticks were skipped.
        nav_period = self.nav_period
        self.next_nav = self.next_nav + nav_period if self.next_nav + nav_period > t else t + nav_period
        qpos, qvel, mission, metrics = self.data.qpos, self.data.qvel, self.mission, self.metrics
        pos = qpos[0:3].copy()
        qx, qy = qpos[4], qpos[5]
        metrics.move_to(pos)
        guidance = mission.update(t, pos, float(qvel[2]), 1.0 - 2.0 * (qx * qx + qy * qy),
                                  self.vehicle.in_contact(), self.estimator.aligned)
        if mission.armed:
            metrics.armed_tick(pos, self.estimate_pos(), mission.cross_track_m(pos),
                               self.vehicle.rotor_thrust_n)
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
        if guidance is not self.last_guidance and guidance is not None:
            self.steer(guidance)
            self.last_guidance = guidance
        if self.progress is not None and t >= self.next_progress:
            self.next_progress = t + PROGRESS_PERIOD_S
            self.progress(t, mission.estimated_duration_s)
        return False

    def _steer(self, guidance) -> None:
        """The controller's new setpoint (``steer``; the compiled engine packs it instead)."""
        ref = guidance.reference
        self.setpoint = Setpoint(ref.pos_enu_m, guidance.yaw_rad, ref.vel_enu_m_s, ref.acc_enu_m_s2)
        self.setpoint_pos = self.setpoint.pos_enu_m

    def _log_events(self) -> None:
        if self.log is not None:
            for ev in self.mission.events[self.n_logged:]:
                self.log.event(ev)
        self.n_logged = len(self.mission.events)

    # -- the engines -----------------------------------------------------------------

    def run_python(self, until_aligned: bool = False) -> bool:
        """Step the readable classes at every physics step until the mission finishes
        (False) or, with ``until_aligned``, until the estimator has aligned (True)."""
        sensors, estimator, controller, vehicle = self.sensors, self.estimator, self.controller, self.vehicle
        mission, wind, motors, data, log = self.mission, self.wind, self.motors, self.data, self.log
        truth = self.options.truth
        while True:
            t = data.time
            # Between IMU samples nothing is sampled (any_due is false): nothing to fuse
            # or control, only the physics to step.
            if sensors.any_due(t):
                readings = sensors.update(vehicle.measurands())
                if log is not None:
                    self._log_gps(t, readings.gps)
                imu = readings.imu
                if imu is not None:
                    estimator.update(readings)
                elif not truth and (readings.gps is not None or readings.baro is not None
                                    or readings.mag is not None):
                    estimator.update(readings)
                if imu is not None:
                    if self._nav_due(t) and self._nav_tick(t):
                        return False
                    if mission.armed:
                        if not self.was_armed:
                            controller.reset()
                            self.was_armed = True
                        self.thrust = controller.update_thrust(estimator.state, self.setpoint, t)
                    else:
                        self.thrust = _STOPPED
            self._record_due(t)
            w = wind.sample(t)
            if w is not None:
                self.wind_now = w
            if t >= self.motor_next_s:
                motors.advance(t)
                self.motor_next_s = motors.next_s
            vehicle.step(motors.apply(self.thrust) if motors.active else self.thrust, w)
            if until_aligned and estimator.aligned:
                return True

    def run_compiled(self) -> None:
        """Step the compiled loop (:mod:`sim.compiled`) from an aligned estimator until the
        mission finishes. The Python side runs at the steps where it has work (navigator,
        recorder, GPS fix to take, motor faults), after their sensing half and before
        their acting half, in the Python engine's order."""
        # Imported here: numba loads (or compiles) the kernels on first use, and the Python
        # engine needs none of it.
        from controllers.cascade import SP_ACC_FF, SP_POS, SP_SIZE, SP_VEL_FF, SP_YAW, pack_setpoint
        from sim.compiled.estimator import (EST_POS, EST_QUAT, EST_SIZE, CompiledEstimator, est_gps, est_publish,
                                            state_of)
        from sim.compiled.loop import (ACT, FLAG_ARMED, FLAG_DRAG, FLAG_MOTOR_FAULTS, FLAG_RESET_CONTROLLER,
                                       FLAG_WIND, N_FLAGS, NEED_NOISE, NEED_WIND, SENSE, physics_arrays, run)
        from core.jit import without_dispatch
        from sim.compiled.navigator import NI_REC, NavigatorKernel
        from sim.compiled.sensors import CompiledBarometer, CompiledImu, CompiledMagnetometer, GpsQueue

        vehicle, mission, motors, data = self.vehicle, self.mission, self.motors, self.data
        gps = self.sensors.gps
        compiled_sensors = (CompiledImu(self.sensors.imu), CompiledMagnetometer(self.sensors.mag),
                            CompiledBarometer(self.sensors.baro))
        queue = GpsQueue(gps)
        for fix in gps.pending:  # taken before the hand-over, still to be delivered
            queue.push(fix.arrival_s, fix.time_s, self.enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m), fix.vel_enu_m_s)
        sensors_k = tuple(c.kernel for c in compiled_sensors) + (queue.kernel,)
        est_k = CompiledEstimator.from_navigation(self.estimator, max_rate_hz=1.0 / self.dt).kernel
        ctl_k = self.controller.record  # the controller's own state: the loop updates it in place
        physics = physics_arrays(vehicle)  # (self.vehicle keeps the model and data alive, too)
        phys = physics.kernel
        est = np.zeros(EST_SIZE)  # the published estimate
        est_publish(est_k, est)
        self.estimate = lambda: state_of(est)
        self.estimate_pos = lambda: est[EST_POS:EST_POS + 3].copy()
        sp = np.zeros(SP_SIZE)  # the controller's setpoint
        if self.setpoint is not None:
            pack_setpoint(self.setpoint, sp)

        def steer(guidance) -> None:
            # The mission's guidance straight into the setpoint array (Setpoint's checks are
            # for callers; a non-finite guidance would stop the flight at the next step).
            ref = guidance.reference
            sp[SP_POS:SP_POS + 3] = ref.pos_enu_m
            sp[SP_YAW] = guidance.yaw_rad
            sp[SP_VEL_FF:SP_VEL_FF + 3] = ref.vel_enu_m_s
            sp[SP_ACC_FF:SP_ACC_FF + 3] = ref.acc_enu_m_s2
            self.setpoint_pos = ref.pos_enu_m

        self.steer = steer
        if hasattr(self.log, "sample_arrays"):
            # The recorder takes the arrays themselves: no VehicleState to build per sample.
            truth_pos, truth_quat, truth_vel = (vehicle.sensor(n) for n in ("truth_pos", "truth_quat", "truth_linvel"))
            est_pos, est_quat = est[EST_POS:EST_POS + 3], est[EST_QUAT:EST_QUAT + 4]

            def record(t_s: float) -> None:
                self.log.sample_arrays(t_s, truth_pos, truth_quat, truth_vel, est_pos, est_quat, self.setpoint_pos,
                                       vehicle.rotor_thrust_n, self.wind_now, self.metrics.cross_track_m,
                                       mission.planned_so_far_m(), self.metrics.flown_m)
                self.n_samples += 1

            self._record = record
        # The navigator's quiet ticks and the recorder's samples in compiled code (the
        # recorder's only if it lends its buffer); the others come back here.
        navk = NavigatorKernel(self, record=hasattr(self.log, "sample_buffer"),
                               clear_z_m=vehicle.contact_free_height_m(), due_tolerance=_DUE_TOLERANCE)
        self.kernel_nav, self.kernel_rec = True, bool(navk.navi[NI_REC])
        self.sync = navk.store
        thrust = np.array(self.thrust, dtype=float)
        imu_out, mag_out = np.zeros(6), np.zeros(3)
        flags = np.zeros(N_FLAGS, dtype=np.int64)
        flags[FLAG_ARMED] = mission.armed
        flags[FLAG_DRAG] = vehicle.drag_enabled
        still = self.wind.still
        flags[FLAG_WIND] = not still
        flags[FLAG_MOTOR_FAULTS] = motors.active
        # The wind of the coming steps, drawn ahead (it does not depend on the vehicle).
        wind_buf = np.zeros((1 if still else _WIND_AHEAD_STEPS, 3))
        wind_pos = wind_buf.shape[0]
        log = self.log
        qpos, qvel = data.qpos, data.qvel
        to_enu = self.enu.to_enu
        eps = gps._EPS_S
        t = data.time
        phase, have_imu = SENSE, False
        step = None  # run, after its first call without numba's type dispatch (the same types each time)
        while True:
            navk.load(self._python_nav_from())
            args = (phase, have_imu, self._next_python_time(), t, phys, sensors_k, est_k, ctl_k, navk.kernel, sp, est,
                    thrust, imu_out, mag_out, flags, motors.scale, wind_buf, wind_pos)
            if step is None:
                (t, phase, have_imu, wind_pos, reason), step = without_dispatch(run, *args)
            else:
                t, phase, have_imu, wind_pos, reason = step(*args)
            navk.store()
            if reason == NEED_NOISE:
                for sensor in compiled_sensors:
                    sensor.draw_noise()
                continue
            if reason == NEED_WIND:
                self._draw_wind(t, wind_buf)
                wind_pos = 0
                continue
            # A step in the Python side's hands, its sensing done (reason STOP).
            if t != data.time:
                raise AssertionError(f"the compiled loop's clock {t!r} differs from MuJoCo's {data.time!r}")
            if not (math.isfinite(est[EST_POS]) and math.isfinite(qpos[2]) and math.isfinite(qvel[2])):
                raise ValueError("the simulated or estimated state is not finite")
            if gps.is_due(t):
                m = vehicle.measurands()
                fix = gps.take(m)
                if fix is not None:
                    antenna = to_enu(fix.lon_deg, fix.lat_deg, fix.h_m)
                    if log is not None:
                        self.gps_truth.append((t, m.gps_pos_enu_m, antenna))
                    if fix.arrival_s <= t + eps:
                        # No latency: delivered at once, after the step's other sensors.
                        est_gps(est_k, fix.time_s, antenna, fix.vel_enu_m_s, t)
                        est_publish(est_k, est)
                    else:
                        queue.push(fix.arrival_s, fix.time_s, antenna, fix.vel_enu_m_s)
            # The fixes the compiled loop delivered up to now, for the recording.
            while (delivered := gps.deliver(t)) is not None:
                if log is not None:
                    self._log_gps(t, delivered, taken=False)
            if have_imu:
                if self._nav_due(t) and self._nav_tick(t):
                    return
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

    def _draw_wind(self, t: float, out: NDArray) -> None:
        """The wind of the physics steps from ``t`` on, one row per step (what
        ``WindModel.sample`` gives at each step's time)."""
        self.wind.fill(t, self.dt, out)

    def _next_python_time(self) -> float:
        """A time before which the Python side has no work in the compiled engine (a GPS
        fix to take, motor faults; the navigator and the recorder where the compiled
        loop does not take their ticks). Early by a margin far above the clocks'
        rounding: a step handed to the Python side with nothing due is handled all the
        same."""
        t = min(
            self.next_nav - _DUE_TOLERANCE * self.nav_period if not self.kernel_nav else math.inf,
            self.next_rec - _DUE_TOLERANCE * self.rec_period if self.log is not None and not self.kernel_rec
            else math.inf,
            self.sensors.gps.next_due_s(), self.motor_next_s,
        )
        return t - _HANDOFF_MARGIN_S

    def _python_nav_from(self) -> float:
        """The time from which the navigator's ticks are the Python side's again, whatever
        the mission does: a note due (GPS outage, fault) or a progress report, s."""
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
        self.sync()  # what the compiled loop changed since its last return (an interrupt)
        sim, plan, mission, metrics, data = self.sim, self.plan, self.mission, self.metrics, self.data
        t = float(data.time)
        if self.log is not None:
            self._log_events()
            if np.all(np.isfinite(data.qpos)):
                self._record(t)  # the final state, so that the recording ends where the summary does
        mission_time = mission.mission_time_s
        reached = {v.name for v in mission.visits}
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
            pose_samples=self.n_samples,
            physics_rate_hz=1.0 / self.dt,
            imu_rate_hz=sim.sensors.imu.rate_hz,
            navigator_rate_hz=sim.gains.rates.position_hz,
        )
        if self.log is not None:
            self.log.end(summary)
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
            x, y, z = pos_enu_m.tolist()
            x0, y0, z0 = self._prev.tolist()
            dx, dy, dz = x - x0, y - y0, z - z0
            self.flown_m += math.sqrt(dx * dx + dy * dy + dz * dz)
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


def prepare_engine(sim: SimScenario, plan: FlightPlan) -> float:
    """Load the compiled engine's kernels, compiling them first if numba's disk cache has
    none (30-40 s, once per installation): a flight of the scenario cut short just
    after the hand-over to compiled code. Returns the wall time it took, s."""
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
                      align_time_s=align_s)
    return refusal(mission)
