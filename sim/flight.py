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
steps the very state those objects show, the GPS receiver's included. It returns to this
module at the steps where the Python side has work: a motor fault, a navigator tick that
raised mission events (their messages, the log, notes, progress), a reset of the position
filter to GPS (noted as an event), and to draw noise and wind ahead and empty the log's
full buffers. With ``NUMBA_DISABLE_JIT=1`` the same functions run in the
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

from controllers.cascade import MIN_VERTICAL_ACC_FRACTION_G, CascadeController, new_estimate, new_setpoint
from controllers.gains import CascadeGains
from controllers.mixer import Airframe
from core.jit import without_dispatch
from sim.estimation.attitude_filter import AttitudeFilterConfig
from sim.compiled.loop import (ACT, FLAG_ARMED, FLAG_DRAG, FLAG_MOTOR_FAULTS, FLAG_RESET_CONTROLLER, FLAG_TRUTH,
                               FLAG_WIND, LOOP_DTYPE, N_FLAGS, NEED_NOISE, NEED_ROOM, NEED_WIND, SENSE, TICKED,
                               physics_arrays, record_row)
from sim.compiled.loop import run as loop_run
from sim.plant.energy import rotor_disk_area_m2
from sim.estimation.estimator import EstimatorConfig, NavigationEstimator, est_publish
from sim.estimation.output_predictor import OutputPredictorConfig
from sim.plant.faults import MotorFaults, fault_notes
from sim.navigation.mission import DWELL, LEG, EventKind, Mission, MissionEvent, MissionRefused, Status, refusal
from sim.navigation.plan import FlightPlan
from sim.estimation.position_filter import PositionFilterConfig
from sim.scenario import EstimatorKeys, SimScenario
from sim.plant.sensors import SensorConfig, SensorSuite
from sim.summary import FlightSummary
from sim.plant.camera import CaptureList, Photo, Scene, develop
from sim.plant.vehicle import Vehicle, VehicleParams, load_model, model_path
from sim.plant.wind import ROW_WIDTH, WindModel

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


# One sample of the recording, a row of the buffer a FlightLog lends the flight (written by
# sim.compiled.loop.record_row). World ENU, m, m/s; quaternions w x y z, world <- body (FLU).
SAMPLE_DTYPE = np.dtype([
    ("t", "f8"),  # simulated time, s
    ("pos", "f8", (3,)), ("quat", "f8", (4,)), ("vel", "f8", (3,)),  # the truth (the body frame's origin)
    ("est_pos", "f8", (3,)), ("est_quat", "f8", (4,)),  # the estimate the controller flew on
    ("setpoint", "f8", (3,)),  # position setpoint, m (NaN before the first guidance)
    ("thrust", "f8", (4,)),  # actual (lagged) rotor thrusts, N
    ("wind", "f8", (3,)),  # air velocity, m/s
    ("cross_track", "f8"),  # distance from the planned segment being flown, m
    ("planned", "f8"), ("flown", "f8"),  # path lengths planned so far (behind the setpoint) and flown so far, m
])
# One GPS fix as delivered (written by sim.compiled.loop.gps_step), ENU, m.
FIX_ROW_DTYPE = np.dtype([
    ("t", "f8"),  # its time of validity, s
    ("fix", "f8", (3,)),  # the fix
    ("truth", "f8", (3,)),  # the antenna's true position then
])
# The position filter's status at a GPS fix's step, once aligned (sim.compiled.loop.gps_step).
STATUS_ROW_DTYPE = np.dtype([
    ("t", "f8"),  # s
    ("eph_m", "f8"),  # its horizontal standard deviation, sqrt(P_ee + P_nn) (PX4's eph), m
    ("pos_h_m", "f8", (2,)),  # its own horizontal position (not the output predictor's), E, N, m
    ("cov_h_m2", "f8", (2, 2)),  # and that position's covariance, m^2
    ("rejected_gps_pos_h", "i8"), ("rejected_gps_pos_v", "i8"), ("rejected_gps_vel", "i8"),
    ("rejected_baro", "i8"),  # the gates' rejections so far
    ("gps_resets", "i8"),  # its resets to GPS so far
])


class FlightLog(Protocol):
    """Where a flight's samples go (``sim.recorder.FlightRecorder`` writes them to rerun).

    The log lends the flight its buffers, which the flight fills itself: a row of
    samples at each sample (at the recording rate, and the final state), a row of fixes
    at each GPS fix delivered, a row of status at each GPS fix's step once aligned.
    """

    def begin(self, sim: SimScenario, plan: FlightPlan, params: VehicleParams) -> None:
        """The static scene, before the first sample."""

    def sample_buffer(self) -> tuple[NDArray, NDArray]:
        """The buffer (a record array of ``SAMPLE_DTYPE``) and how many of its rows are
        filled (``rows[0]``, int64 (1,): the flight counts it up as it fills them)."""

    def fix_buffer(self) -> tuple[NDArray, NDArray]:
        """The GPS fixes' buffer (a record array of ``FIX_ROW_DTYPE``: each fix as delivered,
        at its time of validity, with the true antenna position) and its rows filled."""

    def status_buffer(self) -> tuple[NDArray, NDArray]:
        """The position filter's status buffer (a record array of ``STATUS_ROW_DTYPE``, at
        each GPS fix's step, 5 Hz by default, once aligned) and its rows filled."""

    def flush_samples(self) -> None:
        """Take the rows filled of all three buffers (the flight asks when one is full):
        each ``rows[0]`` is 0 again."""

    def event(self, event: MissionEvent) -> None:
        """A mission event."""

    def photos(self, photos: list[Photo]) -> None:
        """The camera's photos (``sim.plant.camera.Photo``), rendered after the flight, before
        :meth:`end`; asked only of a flight with ``FlightOptions.photos`` (issue 14)."""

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
        photos: photograph each target at its dwell start with the scenario's camera (when
            ``camera.enabled``), rendered after the flight, into the log and the summary
            (``python -m sim.run``; ``sim.batch --camera``).
    """

    truth: bool = False
    time_limit_s: float | None = None
    photos: bool = False


def estimator_config(sensors: SensorConfig, gates: EstimatorKeys = EstimatorKeys()) -> EstimatorConfig:
    """The estimator told the noise of the sensors it fuses, as an autopilot is configured
    for its receiver and barometer (with floors for ideal sensors): the GPS position's
    Gauss-Markov error (its sigma and correlation time) and white jitter as the receiver
    has them; the gates, the reset timeout and the output predictor's time constants of
    the scenario's ``estimator`` section."""
    g = sensors.gps
    position = replace(
        PositionFilterConfig(),
        gps_white_std_h_m=max(g.pos_white_std_h_m, _MIN_GPS_POS_STD_M),
        gps_white_std_v_m=max(g.pos_white_std_v_m, _MIN_GPS_POS_STD_M),
        gps_bias_std_h_m=max(g.pos_gm_std_h_m, _MIN_GPS_POS_STD_M),
        gps_bias_std_v_m=max(g.pos_gm_std_v_m, _MIN_GPS_POS_STD_M),
        gps_bias_tau_s=g.pos_gm_tau_s,
        gps_vel_std_h_m_s=max(g.vel_std_h_m_s, _MIN_GPS_VEL_STD_M_S),
        gps_vel_std_v_m_s=max(g.vel_std_v_m_s, _MIN_GPS_VEL_STD_M_S),
        baro_std_m=max(sensors.baro.noise_std_m, _MIN_BARO_STD_M),
        gps_pos_gate_sd=gates.gps_pos_gate_sd,
        gps_vel_gate_sd=gates.gps_vel_gate_sd,
        baro_gate_sd=gates.baro_gate_sd,
        reset_timeout_s=gates.reset_timeout_s,
        # A delayed fix must find its time of validity in the filter's history.
        history_s=max(PositionFilterConfig().history_s, 2.0 * g.latency_s + 0.1),
    )
    # And the tilt aiding the IMU impulses of a window that ended at a delayed fix.
    attitude = replace(AttitudeFilterConfig(),
                       gps_tilt_latency_s=max(AttitudeFilterConfig().gps_tilt_latency_s, g.latency_s + 0.1))
    output = OutputPredictorConfig(tau_pos_s=gates.tau_pos_s, tau_vel_s=gates.tau_vel_s)
    return EstimatorConfig(attitude=attitude, position=position, output=output)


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
    wall0 = time.perf_counter()
    try:
        flight.run()
    except (KeyboardInterrupt, SystemExit) as err:
        reason = "Ctrl-C (SIGINT)" if isinstance(err, KeyboardInterrupt) else (str(err) or "SystemExit")
        flight.mission.interrupt(float(data.time), f"interrupted by {reason}")
    except ValueError:
        # A non-finite state trips the checks of the loop and the filters before the
        # navigator sees it: that is a divergence, anything else a bug.
        if np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)):
            raise
        flight.mission.diverge(float(data.time), "the simulated state is not finite")
    wall = time.perf_counter() - wall0
    return flight.finish(wall)


class _Flight:
    """One flight's objects and bookkeeping, and the Python side of its loop.

    :meth:`run` steps :func:`sim.compiled.loop.run` over the components' own records and
    does, at the steps it hands back, what only Python does: what follows a navigator
    tick with events (:meth:`_after_tick`), the note of a reset to GPS, the motor faults,
    drawing noise and wind, emptying the log's full buffers.
    """

    def __init__(self, sim: SimScenario, plan: FlightPlan, options: FlightOptions, log: FlightLog | None,
                 progress: Callable[[float, float], None] | None = None,
                 stop: Callable[[], str | None] | None = None) -> None:
        self.sim, self.plan, self.options, self.log, self.progress, self.stop = sim, plan, options, log, progress, stop
        model = load_model()
        model.opt.timestep = sim.physics.timestep_s
        self.vehicle = vehicle = Vehicle(model)
        params = vehicle.params
        self.dt = params.timestep_s
        rng_sensors, rng_wind = np.random.default_rng(sim.seed).spawn(2)
        self.sensors = SensorSuite(sim.sensors, sim.enu, rng_sensors, self.dt, sim.faults if sim.faults.any else None)
        # Flying on truth, the estimator is not stepped (the loop publishes the true state),
        # but it is there all the same: the loop's types, and so its compiled code, are one.
        self.estimator = NavigationEstimator.for_vehicle(params, sim.enu, estimator_config(sim.sensors, sim.estimator))
        # A view of the position filter's record, read at every fix (finding a nested record costs ~10 us).
        self._kf = self.estimator.kernel.nav[0].kf
        self.truth = options.truth
        self.controller = CascadeController(Airframe.from_params(params), sim.gains)
        self.wind = WindModel(sim.wind, rng_wind, self.dt)
        self.mission = mission = _mission(sim, plan, options, params, period_s=1.0 / sim.gains.rates.position_hz,
                                          air_density_kg_m3=params.air_density_kg_m3,
                                          disk_area_m2=rotor_disk_area_m2(model))
        problem = refusal(mission)
        if problem is not None:
            raise MissionRefused(problem)
        if mission.time_limit_s < mission.estimated_duration_s:
            mission.note(0.0, EventKind.FAULT, f"time limit of {mission.time_limit_s:.1f} s is shorter than the "
                         f"estimated mission time of {mission.estimated_duration_s:.1f} s: the mission will time out",
                         "warn")
        # Faults (sim.plant.faults): the motors' thrust scale below the controller. The notes
        # (time, kind, message, level) of the GPS outage's and the faults' start and end,
        # noted at the navigator's ticks, those due at one tick in this order.
        self.motors = MotorFaults(sim.faults.motor_losses)
        self.motor_next_s = self.motors.next_s
        gps = sim.sensors.gps
        outage = [] if gps.outage_start_s is None else [
            (gps.outage_start_s, EventKind.SENSOR, "GPS outage begins", "warn"),
            (gps.outage_end_s, EventKind.SENSOR, "GPS outage ends", "info")]
        self.notes = outage + [(t, EventKind.FAULT, text, level) for t, text, level in fault_notes(sim.faults)]
        if log is not None:
            log.begin(sim, plan, params)
        # The camera (issue 14): the true poses to photograph, taken at each dwell start (and the
        # video's, from the recording's samples), rendered after the flight (:meth:`finish`).
        self.capture = (CaptureList(sim.camera.rate_hz if log is not None else 0.0)
                        if options.photos and sim.camera.enabled else None)
        self.photographed: set[int] = set()  # the targets (plan indices) whose dwell start was taken
        self.await_dwell = False  # a target reached by the estimate, its dwell not yet begun

        self.data = vehicle.data
        self.sp = new_setpoint()  # the controller's setpoint, as the mission's tick writes it
        self.est = new_estimate()  # the published estimate, the controller's input
        # The rotor commands, N, as the controller holds them (the land detector's thrust).
        self.thrust_cmd = np.zeros(len(vehicle.addresses.activations))
        est_publish(self.estimator.kernel, self.est)
        self.was_armed = False
        self.next_progress = 0.0
        self.n_logged = 0  # mission events passed to the log
        # The loop's own record: when the Python side wants the navigator's ticks back, the
        # recorder's schedule, the wind of the last step.
        self.loop = np.zeros(1, LOOP_DTYPE).view(np.recarray)
        self._lp = lp = self.loop[0]  # a view of the one element
        self.phys = physics_arrays(vehicle)  # (self.vehicle keeps the model and data they point into alive)
        lp.due_tolerance = _DUE_TOLERANCE
        lp.rec_next_s, lp.rec_period_s = 0.0, 1.0 / sim.recording.rate_hz
        lp.record = log is not None
        # The log's buffers, which the loop fills (without a log, one row of each, never written).
        self.buffer, self.rows = log.sample_buffer() if log is not None else log_buffer(SAMPLE_DTYPE)
        fixes, fix_rows = log.fix_buffer() if log is not None else log_buffer(FIX_ROW_DTYPE)
        status, status_rows = log.status_buffer() if log is not None else log_buffer(STATUS_ROW_DTYPE)
        self.gps_log = (fixes, fix_rows, status, status_rows)

    # -- the Python side's work ------------------------------------------------------

    def _after_tick(self, t: float) -> bool:
        """What follows a navigator tick: the notes due (GPS outage, faults), the events to
        the log, the progress report. True when the mission has finished."""
        mission = self.mission
        if self.capture is not None:
            self._camera_tick(t)
        for note in [n for n in self.notes if t >= n[0]]:
            self.notes.remove(note)
            mission.note(t, *note[1:])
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

    def _room_for_a_row(self) -> None:
        """Empty the log's buffers if one is full (the loop waits for it with the row due)."""
        fixes, fix_rows, status, status_rows = self.gps_log
        if self.rows[0] == len(self.buffer) or fix_rows[0] == len(fixes) or status_rows[0] == len(status):
            self._video_samples()
            self.log.flush_samples()

    # -- the camera (issue 14) ---------------------------------------------------------

    def _camera_tick(self, t: float) -> None:
        """At a navigator tick the Python side follows: a target's dwell that starts at this
        tick is photographed (the true pose now). From the tick its target is reached by the
        estimate to its dwell start, every tick is followed (:meth:`_python_nav_from`): the
        mission starts a dwell at a tick that raises no event."""
        m = self.mission.record[0]
        k = int(m.k)
        named = 0 <= k < len(self.plan.names)
        if m.phase == DWELL and named and k not in self.photographed:
            self.photographed.add(k)
            self.capture.target(t, k, self.data.qpos)
        self.await_dwell = bool(m.phase == LEG and named and k not in self.photographed
                                and math.isfinite(m.reached_s))

    def _video_samples(self) -> None:
        """The recorder's samples buffered, offered to the video (before they are flushed)."""
        if self.capture is not None and self.capture.video_rate_hz > 0.0:
            rows = self.buffer[:int(self.rows[0])]
            self.capture.video(rows.t, rows.pos, rows.quat)

    def _develop(self, t: float) -> tuple[list[Photo], tuple | None, int | None, str | None]:
        """Render the captures: the photos, the visits' figures (in :attr:`Mission.visits`'
        order), the targets photographed (in frame), and why there are no photos (no GL)."""
        if self.capture is None:
            return [], None, None, None
        self._video_samples()
        plan = self.plan
        scene = Scene(plan.names, plan.targets_enu_m, plan.home_enu_m, plan.cruise_altitude_m, plan.cruise_path_enu_m)
        captures = self.capture.captures
        photos, why = develop(captures, self.vehicle.model, str(model_path()), scene, self.sim.camera)
        if why is not None:
            self.mission.note(t, EventKind.SENSOR, f"camera: no photos: {why}", "warn")
            return [], tuple(None for t_ in self.mission.targets if t_.visited), None, why
        by_target = {c.target: p.figure for c, p in zip(captures, photos) if c.target >= 0}
        figures = tuple(by_target.get(k) for k, tg in enumerate(self.mission.targets) if tg.visited)
        in_frame = {plan.names[c.target] for c, p in zip(captures, photos) if c.target >= 0 and p.figure.in_frame}
        return photos, figures, len(in_frame), None

    # -- the loop --------------------------------------------------------------------

    def run(self) -> None:
        """Step the loop until the mission finishes. The Python side runs at the steps the
        loop hands back, after their sensing half and before their acting half."""
        vehicle, mission, motors, data = self.vehicle, self.mission, self.motors, self.data
        est, lp = self.est, self._lp
        est_k = self.estimator.kernel
        act_adr = vehicle.addresses.activations
        nav = (mission.record, mission.targets, mission.segments, mission.queue, self.loop, data.qpos, data.qvel,
               data.act, act_adr, np.zeros(len(act_adr)), self.buffer, self.rows)
        thrust = self.thrust_cmd
        imu_out, mag_out = np.zeros(6), np.zeros(3)
        flags = np.zeros(N_FLAGS, dtype=np.int64)
        still = self.wind.still
        flags[[FLAG_DRAG, FLAG_WIND, FLAG_MOTOR_FAULTS, FLAG_TRUTH]] = (vehicle.drag_enabled, not still, motors.active,
                                                                        self.truth)
        # The wind's rows of the coming steps, drawn ahead (the mean wind, the gusts and the
        # turbulence's normals do not depend on the vehicle; the loop shapes the turbulence
        # at each step's airspeed).
        wind_buf = np.zeros((1 if still else _WIND_AHEAD_STEPS, ROW_WIDTH))
        wind_pos = wind_buf.shape[0]
        qpos, qvel = data.qpos, data.qvel
        t = data.time
        phase, have_imu = SENSE, False
        step = None  # run, after its first call without numba's type dispatch (the same types each time)
        turbulence = self.wind.record
        while True:
            lp.py_from_s = self._python_nav_from()
            # A time before which the Python side has no work (motor faults), early by a margin far
            # above the clocks' rounding: a step handed back with nothing due is handled all the same.
            until = self.motor_next_s - _HANDOFF_MARGIN_S
            args = (phase, have_imu, until, t, self.phys, self.sensors.records, est_k, self.controller.record, nav,
                    self.sp, est, thrust, imu_out, mag_out, flags, motors.scale, wind_buf, wind_pos, turbulence,
                    self.gps_log)
            if step is None:
                (t, phase, have_imu, wind_pos, reason), step = without_dispatch(loop_run, *args)
            else:
                t, phase, have_imu, wind_pos, reason = step(*args)
            self._room_for_a_row()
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
            if reason == NEED_ROOM:
                continue  # the buffers emptied above
            # A step in the Python side's hands, its sensing done (STOP, or TICKED: the
            # navigator's tick done too).
            if t != data.time:
                raise AssertionError(f"the loop's clock {t!r} differs from MuJoCo's {data.time!r}")
            if not (math.isfinite(est.pos_enu_m[0, 0]) and math.isfinite(qpos[2]) and math.isfinite(qvel[2])):
                raise ValueError("the simulated or estimated state is not finite")
            self._note_gps_reset(t)
            if have_imu:
                if reason == TICKED and self._after_tick(t):
                    return
                if mission.record[0].reset_controller:  # the land detector's ground contact began
                    mission.record[0].reset_controller = False
                    flags[FLAG_RESET_CONTROLLER] = 1
                if mission.armed and not self.was_armed:
                    flags[FLAG_RESET_CONTROLLER] = 1
                    self.was_armed = True
                flags[FLAG_ARMED] = mission.armed
            if t >= self.motor_next_s:
                motors.advance(t)
                self.motor_next_s = motors.next_s
                flags[FLAG_MOTOR_FAULTS] = motors.active
            phase = ACT

    def _note_gps_reset(self, t: float) -> None:
        """A reset of the position filter to GPS since the last one noted, as a mission
        event at ``t``, the step of the reset (the loop hands it over: ``gps_reset_to_note``)."""
        kf, lp = self._kf, self._lp
        if kf.gps_resets > lp.gps_resets_noted:
            lp.gps_resets_noted = n = int(kf.gps_resets)
            self.mission.note(t, EventKind.SENSOR, f"position and velocity reset to GPS at {kf.last_reset_s:.1f} s: "
                              f"fixes rejected by the gates (reset {n})", "warn")

    def _python_nav_from(self) -> float:
        """The time from which the navigator's ticks are followed by the Python side's work,
        whatever the mission does: a note due (GPS outage, fault) or a progress report, s."""
        t = min((note[0] for note in self.notes), default=math.inf)
        if self.await_dwell:
            t = -math.inf  # the camera's: every tick until the dwell starts (_camera_tick)
        return min(t, self.next_progress) if self.progress is not None else t

    # -- the end ---------------------------------------------------------------------

    def finish(self, wall: float) -> FlightSummary:
        """The final record and the summary."""
        sim, plan, mission, data, lp = self.sim, self.plan, self.mission, self.data, self._lp
        m = mission.record[0]

        def rms(sum_sq: float) -> float:
            return math.sqrt(sum_sq / m.n_metric) if m.n_metric else 0.0

        t = float(data.time)
        if self.log is not None:
            self._log_events()
            if np.all(np.isfinite(data.qpos)):
                # The final state, so that the recording ends where the summary does (interpreted:
                # a compiled call from here would compile another signature, for one row).
                self._room_for_a_row()
                lp.rec_next_s = t  # due now
                getattr(record_row, "py_func", record_row)(t, self.loop, mission.record, mission.segments,
                                                           data.sensordata, self.phys[7], self.est,
                                                           self.vehicle.rotor_thrust_n, self.buffer, self.rows)
        photos, figures, photographed, camera_warning = self._develop(t)
        if self.log is not None:
            self._log_events()  # the camera's warning, if any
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
            **gate_counts(self.estimator.kernel.nav[0].kf),
            failsafe=mission.failsafe,
            visits=tuple(mission.visits),
            missed=tuple(mission.missed),
            events=tuple(mission.events),
            recording=None,
            pose_samples=int(lp.rec_samples),
            physics_rate_hz=1.0 / self.dt,
            imu_rate_hz=sim.sensors.imu.rate_hz,
            navigator_rate_hz=sim.gains.rates.position_hz,
            photos=figures,
            targets_photographed=photographed,
            camera_warning=camera_warning,
        )
        if self.log is not None:
            if photos:
                self.log.photos(photos)
            self.log.end(summary)
        return summary


def log_buffer(dtype: np.dtype, size: int = 1) -> tuple[NDArray, NDArray]:
    """A buffer a :class:`FlightLog` lends the flight (a record array of ``size`` rows of
    ``dtype``: ``SAMPLE_DTYPE``, ``FIX_ROW_DTYPE`` or ``STATUS_ROW_DTYPE``) and its rows
    filled (int64 (1,), 0); one row for a flight without a log (never written)."""
    return np.zeros(size, dtype).view(np.recarray), np.zeros(1, dtype=np.int64)


def gate_counts(kf: np.void) -> dict[str, int]:
    """The position filter's gate rejections and resets (its record), as the summary's fields."""
    return dict(rejected_gps_pos_h=int(kf.rejected_gps_pos_h), rejected_gps_pos_v=int(kf.rejected_gps_pos_v),
                rejected_gps_vel=int(kf.rejected_gps_vel), rejected_baro=int(kf.rejected_baro),
                gps_resets=int(kf.gps_resets))


def exit_code(status: Status) -> int:
    """The CLI's exit code for a mission status: 0 completed, 1 any failure."""
    return 0 if status.succeeded else 1


def prepare_engine(sim: SimScenario, plan: FlightPlan) -> float:
    """Load the loop's compiled code, compiling it first if numba's disk cache has none
    (once per installation): a flight of the scenario cut short just after the
    alignment. Returns the wall time it took, s."""
    wall0 = time.perf_counter()
    cut = estimator_config(sim.sensors, sim.estimator).align_time_s + 0.5
    try:
        fly(sim, plan, FlightOptions(time_limit_s=cut))
    except MissionRefused:
        pass  # nothing to fly: the caller reports the refusal
    return time.perf_counter() - wall0


def check_flyable(sim: SimScenario, plan: FlightPlan, options: FlightOptions = FlightOptions()) -> str | None:
    """Why the planned mission cannot be flown (one line), or None: what :func:`fly`
    would refuse, found without stepping anything (``python -m sim.run`` exits 2 on it)."""
    return refusal(_mission(sim, plan, options, VehicleParams.from_model(load_model())))


def _mission(sim: SimScenario, plan: FlightPlan, options: FlightOptions, params: VehicleParams, **kw) -> Mission:
    """The flight's mission (``kw``: :class:`sim.navigation.mission.Mission`'s options); on
    truth, nothing to align."""
    align_s = 0.0 if options.truth else estimator_config(sim.sensors, sim.estimator).align_time_s
    return Mission(plan, sim.mission, params.landed_height_m, time_limit_s=options.time_limit_s,
                   align_time_s=align_s, thrust_range_n=land_thrust_range_n(params, sim.gains),
                   failsafe=sim.failsafe, **kw)
