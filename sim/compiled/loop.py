"""The compiled inner flight loop: the physics with drag, the IMU, magnetometer and
barometer, the estimator and the cascade controller, step after step, without returning
to Python.

:func:`run` advances the simulation until a step at which the Python side has work (a motor
fault; a navigator tick that raised mission events; a reset of the position filter to
GPS to note), or until the noise or wind drawn ahead runs out or the log's buffers are
full.
Per step:

* sensing (:func:`sense_step`): :func:`sim.plant.sensors.imu_sample`,
  ``mag_sample``, ``baro_sample``, the GPS receiver (:func:`gps_step`: the fix
  arriving delivered, the fix due taken, both recorded), and
  :mod:`sim.estimation.estimator` fed in ``NavigationEstimator.update``'s order;
* the navigator's tick (:func:`sim.navigation.mission.navigator_tick`) and the recorder's sample
  when due (:func:`nav_and_record`);
* acting: :func:`controllers.cascade.cascade_update_thrust` at each IMU sample
  (``CascadeController.update_thrust``), then :func:`physics_step`
  (:meth:`sim.plant.vehicle.Vehicle.step`: the rotor commands with the motor faults' scale,
  the body drag on the air-relative velocity, ``mj_step2`` then ``mj_step1``).

MuJoCo is called from compiled code through its C library (``mj_step1`` and ``mj_step2``
at their addresses, on the model's and data's, :func:`core.jit.call_c2`); the
state arrays are the ``MjData`` buffers themselves, so what the Python side reads
between calls is current. The simulated time is carried as ``t + timestep`` per step,
the addition MuJoCo makes (the caller checks that the clocks agree).

numba caches all of it on disk after the first compilation (30-40 s, once per
installation); :func:`run`'s cache also depends on the kernels it compiles in
(:func:`core.jit.njit_cached`).
"""

from __future__ import annotations

import ctypes
import glob
import math
import os

import mujoco
import numpy as np

import controllers.attitude as controller_attitude
import controllers.cascade as controller_cascade
import controllers.mixer as controller_mixer
import controllers.pid as controller_pid
import core.pymath as pymath
import sim.plant.drag as drag_module
import sim.navigation.mission as mission_module
import sim.plant.sensors as compiled_sensors
import sim.plant.wind as wind_module
from controllers.cascade import cascade_reset, cascade_update_thrust
from core.rotations import rotate_back, rotation_rows
from sim.plant.drag import drag_force_enu
from sim.estimation.estimator import KERNEL_SOURCES as ESTIMATOR_SOURCES
from sim.estimation.estimator import (est_baro, est_gps, est_pos_std_h_m, est_propagate, est_publish, est_set_mag,
                                      est_unaided_s)
from sim.navigation.mission import RUNNING, navigator_tick, planned_so_far_m, tick_due
from sim.estimation.position_filter import kf_pos_std_h_m
from sim.plant.sensors import (GPS_NOT_DUE, baro_sample, gps_deliver, gps_has_noise, gps_take, has_noise, imu_sample,
                               mag_sample, schedule_is_due)
from sim.plant.wind import wind_step
from core import jit, rotations
from core.jit import call_c2, njit_cached

# The modules the controller's kernels are written in (compiled into the loop).
_CONTROLLER_SOURCES = (controller_cascade, controller_pid, controller_mixer, controller_attitude, pymath, rotations)


def _mujoco_library() -> ctypes.CDLL:
    """MuJoCo's C library, the one the Python bindings load (it ships in the package)."""
    folder = os.path.dirname(mujoco.__file__)
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(folder, pattern)))
        if found:
            return ctypes.CDLL(found[0])
    raise ImportError(f"MuJoCo's C library was not found in {folder}")


_LIB = _mujoco_library()
# Addresses of mj_step1 and mj_step2 (void f(const mjModel *, mjData *)).
_MJ_STEP1_ADDRESS = ctypes.cast(_LIB.mj_step1, ctypes.c_void_p).value
_MJ_STEP2_ADDRESS = ctypes.cast(_LIB.mj_step2, ctypes.c_void_p).value

# Slots of the flags array (int64) the Python side sets between calls.
FLAG_ARMED = 0  # the controller runs at each IMU sample; else the rotors are stopped
FLAG_MOTOR_FAULTS = 1  # the rotor commands are scaled by the motor faults' thrust fractions
FLAG_WIND = 2  # the wind samples are used (else still air: drag on the ground velocity)
FLAG_DRAG = 3  # body drag is applied
FLAG_RESET_CONTROLLER = 4  # reset the controller before its next run (cleared then)
FLAG_TRUTH = 5  # fly on the truth: the estimate is the true state at each IMU sample, nothing is fused
N_FLAGS = 6
# Where a step stands (run's phase), and why run returned.
SENSE, ACT = 0, 1
STOP, NEED_NOISE, NEED_WIND, TICKED, NEED_ROOM = 0, 1, 2, 3, 4

# What the loop keeps between its calls beside the components' records: when the Python
# side wants the navigator's ticks back, and the recorder's schedule.
LOOP_DTYPE = np.dtype([
    ("py_from_s", "f8"),  # from this time on every navigator tick is followed by the Python side's work (notes, progress)
    ("due_tolerance", "f8"),  # ticks are due within this fraction of their period
    ("record", "b1"),  # the loop writes the recorder's rows (the flight has a log)
    ("rec_next_s", "f8"),  # the recorder's next sample, s
    ("rec_period_s", "f8"),
    ("rec_samples", "i8"),  # samples recorded
    ("wind_enu_m_s", "f8", (3,)),  # the wind of the last physics step
    ("gps_resets_noted", "i8"),  # the position filter's resets to GPS the Python side has noted (mission events)
], align=True)


# Slots of the sensor addresses in MjData.sensordata (int64): the measurands of
# sim.plant.state.Measurands, then the truth (the body frame's position, attitude, velocity and
# angular velocity in world axes), the GPS antenna's position and velocity, the vehicle's
# contacts with the world (a count).
(_SD_ACCEL, _SD_GYRO, _SD_MAG, _SD_HEIGHT, _SD_POS, _SD_QUAT, _SD_VEL, _SD_ANGVEL, _SD_GPS_POS, _SD_GPS_VEL,
 _SD_CONTACT) = range(11)
# Slots of the addresses (int64): the model, the data, mj_step1, mj_step2.
_MODEL, _DATA, _STEP1, _STEP2 = 0, 1, 2, 3
# Slots of the physics parameters (float64).
_CDA = 0  # drag areas along body x, y, z, m^2
_RHO = 3  # air density, kg/m^3
_DT = 4  # physics timestep, s


def physics_arrays(vehicle) -> tuple:
    """The compiled physics' view of a vehicle (``sim.plant.vehicle.Vehicle``): the model's and
    data's addresses and views into the ``MjData`` buffers (shared, not copied: the caller
    keeps the vehicle, whose model and data they point into, alive)."""
    m, d, a = vehicle.model, vehicle.data, vehicle.addresses
    s = {name: sensor.start for name, sensor in a.sensors.items()}
    # The bindings' addresses of the C structs (what MuJoCo's own C functions receive).
    addresses = np.array([m._address, d._address, _MJ_STEP1_ADDRESS, _MJ_STEP2_ADDRESS], dtype=np.int64)
    sensors = np.array([s["imu_accel"], s["imu_gyro"], s["imu_mag"], s["truth_pos"] + 2, s["truth_pos"],
                        s["truth_quat"], s["truth_linvel"], s["truth_angvel"], s["gps_pos"], s["gps_linvel"],
                        s["truth_contact"]], dtype=np.int64)
    params = np.array([*vehicle.params.drag_cda_body_m2, vehicle.params.air_density_kg_m3, m.opt.timestep])
    return (addresses, a.actuators, d.ctrl, d.qvel, d.xmat[a.body], d.xfrc_applied[a.body], d.sensordata, sensors,
            params)


@njit_cached(jit, drag_module)
def physics_step(phys, thrust_cmd, motor_scale, flags, wind):
    """:meth:`sim.plant.vehicle.Vehicle.step` with the motor faults applied: one timestep."""
    addresses, act_ids, ctrl, qvel, xmat, xfrc, _, _, params = phys
    scaled = flags[FLAG_MOTOR_FAULTS] != 0
    for i in range(act_ids.shape[0]):
        ctrl[act_ids[i]] = thrust_cmd[i] * motor_scale[i] if scaled else thrust_cmd[i]
    if flags[FLAG_DRAG] != 0:
        cx, cy, cz, rho = params[_CDA], params[_CDA + 1], params[_CDA + 2], params[_RHO]
        if flags[FLAG_WIND] != 0:
            drag_force_enu(qvel[0] - wind[0], qvel[1] - wind[1], qvel[2] - wind[2], xmat, cx, cy, cz, rho, xfrc)
        else:
            drag_force_enu(qvel[0], qvel[1], qvel[2], xmat, cx, cy, cz, rho, xfrc)
    call_c2(addresses[_STEP2], addresses[_MODEL], addresses[_DATA])
    call_c2(addresses[_STEP1], addresses[_MODEL], addresses[_DATA])


@njit_cached(pymath, *ESTIMATOR_SOURCES)
def publish_truth(time_s, sensordata, adr, est):
    """The true state into the published estimate ``est`` (the controller's record): the
    body frame's position, velocity and attitude, and its angular velocity in body axes."""
    p, q, v, w = adr[_SD_POS], adr[_SD_QUAT], adr[_SD_VEL], adr[_SD_ANGVEL]
    e = est[0]
    e.time_s = time_s
    for i in range(3):
        e.pos_enu_m[i] = sensordata[p + i]
        e.vel_enu_m_s[i] = sensordata[v + i]
    for i in range(4):
        e.quat_wxyz[i] = sensordata[q + i]
    R = rotation_rows(sensordata[q], sensordata[q + 1], sensordata[q + 2], sensordata[q + 3])
    om = e.omega_body_rad_s
    om[0], om[1], om[2] = rotate_back(R, sensordata[w], sensordata[w + 1], sensordata[w + 2])


@njit_cached(*ESTIMATOR_SOURCES, compiled_sensors)
def _hand_on_fix(time_s, gps, row, estimator, truth, loop, gps_log):
    """A fix delivered: fused (unless flying on ``truth``) and recorded (with a log)."""
    f = gps[0].fixes[row]
    if not truth:
        est_gps(estimator, f.valid_s, f.antenna_enu_m, f.vel_enu_m_s, time_s)
    if loop[0].record:
        fixes, rows = gps_log[0], gps_log[1]
        b = fixes[rows[0]]
        b.t = f.valid_s
        b.fix[:] = f.antenna_enu_m
        b.truth[:] = f.truth_enu_m
        rows[0] += 1
    return not truth


@njit_cached(*ESTIMATOR_SOURCES, compiled_sensors)
def gps_step(time_s, sensordata, adr, gps, estimator, truth, loop, gps_log):
    """The GPS receiver's part of a step's sensing: the fix arriving now delivered (at most
    one a step, in order of arrival), then the fix due now taken (:func:`sim.plant.sensors.gps_take`)
    and delivered at once if it has no latency. Each fix delivered is fused (unless flying
    on ``truth``) and recorded. At a fix's step, once aligned, the position filter's status
    is recorded (its horizontal position, covariance and standard deviation, gate
    rejections, resets to GPS: the log's status rows). A reset to GPS that a fix caused is
    noted by the Python side (:func:`gps_reset_to_note`).

    Args:
        gps_log: the log's fix rows (``sim.flight.FIX_ROW_DTYPE``) and their count, its
            status rows (``sim.flight.STATUS_ROW_DTYPE``) and theirs, each with room for
            a row (with a log: ``loop[0].record``).

    Returns:
        Whether a fix was fused.
    """
    fused = False
    row = gps_deliver(gps, time_s)
    if row >= 0:
        fused = _hand_on_fix(time_s, gps, row, estimator, truth, loop, gps_log)
    p, v = adr[_SD_GPS_POS], adr[_SD_GPS_VEL]
    taken = gps_take(gps, time_s, sensordata[p], sensordata[p + 1], sensordata[p + 2], sensordata[v],
                     sensordata[v + 1], sensordata[v + 2])
    if taken == GPS_NOT_DUE:
        return fused
    row = gps_deliver(gps, time_s)  # no latency: delivered at once
    if row >= 0:
        fused = _hand_on_fix(time_s, gps, row, estimator, truth, loop, gps_log) or fused
    r = estimator.nav[0]
    if r.aligned:
        kf, lp = r.kf, loop[0]
        if lp.record:
            status, rows = gps_log[2], gps_log[3]
            b = status[rows[0]]
            b.t, b.eph_m = time_s, kf_pos_std_h_m(kf)
            for i in range(2):
                b.pos_h_m[i] = kf.x[i]
                for j in range(2):
                    b.cov_h_m2[i, j] = kf.P[i, j]
            b.rejected_gps_pos_h, b.rejected_gps_pos_v = kf.rejected_gps_pos_h, kf.rejected_gps_pos_v
            b.rejected_gps_vel, b.rejected_baro, b.gps_resets = kf.rejected_gps_vel, kf.rejected_baro, kf.gps_resets
            rows[0] += 1
    return fused


@njit_cached()
def gps_reset_to_note(loop, estimator):
    """Whether the position filter reset to GPS since the Python side last noted it
    (``gps_resets_noted``): :func:`run` then hands the step over, for the mission event."""
    r = estimator.nav[0]
    return r.aligned and r.kf.gps_resets > loop[0].gps_resets_noted


@njit_cached(pymath, *ESTIMATOR_SOURCES, compiled_sensors, jit)
def sense_step(time_s, phys, sensors, estimator, est, imu_out, mag_out, truth, loop, gps_log):
    """The sensing half of a step: the sensors due (IMU, magnetometer, barometer, the GPS
    receiver: :func:`gps_step`), then the estimator fed in the reference's order
    (magnetometer held, IMU propagation, barometer, GPS fix) and the estimate published if
    anything was fused (``NavigationEstimator.update``); or, flying on ``truth``, the true
    state published at the IMU's samples. The sensors' noise blocks must hold what is due
    (:func:`noise_short`).

    Returns:
        Whether an IMU sample was taken (the controller then runs).
    """
    imu, mag, baro, gps = sensors
    sensordata, adr = phys[6], phys[7]
    a, g, m, h = adr[_SD_ACCEL], adr[_SD_GYRO], adr[_SD_MAG], adr[_SD_HEIGHT]
    accel, gyro = imu_out[0:3], imu_out[3:6]
    have_imu = imu_sample(imu, time_s, sensordata[a:a + 3], sensordata[g:g + 3], accel, gyro)
    if truth:
        # The sensors sample all the same (their noise streams stay those of the flight
        # on the estimate); the fixes are recorded, not fused.
        mag_sample(mag, time_s, sensordata[m:m + 3], mag_out)
        baro_sample(baro, time_s, sensordata[h])
        gps_step(time_s, sensordata, adr, gps, estimator, truth, loop, gps_log)
        if have_imu:
            publish_truth(time_s, sensordata, adr, est)
        return have_imu
    if mag_sample(mag, time_s, sensordata[m:m + 3], mag_out):
        est_set_mag(estimator, mag_out)
    fused = have_imu
    if have_imu:
        est_propagate(estimator, time_s, gyro, accel)
    alt = baro_sample(baro, time_s, sensordata[h])
    if not math.isnan(alt):
        est_baro(estimator, time_s, alt)
        fused = True
    if gps_step(time_s, sensordata, adr, gps, estimator, truth, loop, gps_log):
        fused = True
    if fused:
        est_publish(estimator, est)
    return have_imu


@njit_cached(compiled_sensors)
def noise_short(time_s, sensors):
    """Whether a sensor due at ``time_s`` has used up its block of noise."""
    imu, mag, baro, gps = sensors
    return ((not has_noise(imu) and schedule_is_due(imu, time_s))
            or (not has_noise(mag) and schedule_is_due(mag, time_s))
            or (not has_noise(baro) and schedule_is_due(baro, time_s))
            or (not gps_has_noise(gps) and schedule_is_due(gps, time_s)))


@njit_cached()
def log_full(loop, navigator, gps_log):
    """Whether one of the log's buffers (samples, fixes, status) has no room for a step's
    row (a step writes at most one row to each)."""
    buf, rows = navigator[10], navigator[11]
    return loop[0].record and (rows[0] >= buf.shape[0] or gps_log[1][0] >= gps_log[0].shape[0]
                               or gps_log[3][0] >= gps_log[2].shape[0])


@njit_cached(mission_module, *ESTIMATOR_SOURCES)
def record_row(time_s, loop, mission, segments, sensordata, adr, est, thrust, buf, rows):
    """The recorder's sample, when due, as the next row of its buffer ``buf`` (a record
    array of ``sim.flight.SAMPLE_DTYPE``, its first ``rows[0]`` rows filled); ``thrust``
    the rotors' thrusts now, N.

    The buffer has room (:func:`log_full`, before the step's sensing).
    """
    lp = loop[0]
    period = lp.rec_period_s
    if time_s < lp.rec_next_s - lp.due_tolerance * period:
        return
    n = rows[0]
    if n >= buf.shape[0]:
        raise RuntimeError("the recorder's sample buffer is full (log_full: emptied before a step)")
    nxt = lp.rec_next_s + period
    lp.rec_next_s = nxt if nxt > time_s else time_s + period
    m = mission[0]
    row = buf[n]
    p, q, v = adr[_SD_POS], adr[_SD_QUAT], adr[_SD_VEL]
    row.t = time_s
    row.pos[:] = sensordata[p:p + 3]
    row.quat[:] = sensordata[q:q + 4]
    row.vel[:] = sensordata[v:v + 3]
    row.est_pos[:] = est[0].pos_enu_m
    row.est_quat[:] = est[0].quat_wxyz
    row.setpoint[:] = m.setpoint_shown_enu_m
    row.thrust[:] = thrust
    row.wind[:] = lp.wind_enu_m_s
    row.cross_track = m.cross_track_m
    row.planned = planned_so_far_m(mission, segments)
    row.flown = m.flown_m
    rows[0] = n + 1
    lp.rec_samples += 1


@njit_cached(mission_module, *ESTIMATOR_SOURCES)
def position_trust(mission, estimator_nav, truth, time_s):
    """What the mission's position-loss failsafe reads, written into its record before a
    navigator tick: the estimator's horizontal standard deviation (eph) and its time
    without horizontal aiding (``estimator_nav``: ``NavigationEstimator.kernel.nav``);
    flying on ``truth``, 0 and 0 (the truth is never lost)."""
    m = mission[0]
    if truth:
        m.pos_eph_m, m.pos_unaided_s = 0.0, 0.0
    else:
        r = estimator_nav[0]
        m.pos_eph_m, m.pos_unaided_s = est_pos_std_h_m(r), est_unaided_s(r, time_s)


@njit_cached(mission_module, *ESTIMATOR_SOURCES, controller_cascade)
def nav_and_record(time_s, have_imu, aligned, nav, sensordata, adr, est, sp, thrust_cmd, estimator_nav, truth):
    """The navigator's tick (at an IMU sample, when due) and the recorder's sample (when
    due) of one step, after its sensing.

    The tick is the mission's own (:func:`sim.navigation.mission.navigator_tick`); it is left to the
    Python side only for a lost estimate (which stops the flight there). The true ground
    contact it scores is the model's contact sensor (``truth_contact``: MuJoCo's contacts
    of the step, found by ``mj_step1``).

    Args:
        nav: the mission's records, the loop's record, MuJoCo's state arrays, the rotors'
            thrusts (written), the recorder's buffer and its rows filled (see ``sim.flight``).
        thrust_cmd: the rotor commands held, N (the land detector's thrust).
        estimator_nav, truth: the estimator's record and whether the flight is on truth
            (:func:`position_trust`).

    Returns:
        ``STOP`` if the estimate is lost (not finite: the step's tick not taken),
        ``TICKED`` if it must follow the tick taken here (events, notes, progress), -1 if not.
    """
    mission, targets, segments, events, loop, qpos, qvel, act, act_adr, thrust, buf, rows = nav
    lp = loop[0]
    ticked = False
    tick = have_imu and tick_due(mission, time_s, lp.due_tolerance)
    if tick or lp.record:
        for i in range(act_adr.shape[0]):  # the rotors' thrusts now, for the energy and the recording
            thrust[i] = act[act_adr[i]]
    if tick:
        if not math.isfinite(est[0].pos_enu_m[0]):
            return STOP
        position_trust(mission, estimator_nav, truth, time_s)
        navigator_tick(mission, targets, segments, events, time_s, qpos, qvel, est, thrust, thrust_cmd,
                       sensordata[adr[_SD_CONTACT]] > 0.0, aligned, sp)
        m = mission[0]
        if m.status != RUNNING:
            return TICKED  # the flight ends at this step: no sample after the tick that ended it
        ticked = m.n_events > 0 or time_s >= lp.py_from_s
    if lp.record:
        record_row(time_s, loop, mission, segments, sensordata, adr, est, thrust, buf, rows)
    return TICKED if ticked else -1


@njit_cached(*_CONTROLLER_SOURCES, *ESTIMATOR_SOURCES, mission_module, compiled_sensors, drag_module, wind_module, jit)
def run(phase, have_imu, until_s, time_s, phys, sensors, estimator, controller, navigator, setpoint, est, thrust,
        imu_out, mag_out, flags, motor_scale, wind, wind_pos, turbulence, gps_log):
    """Step the closed loop until the Python side is needed.

    Each physics step has two halves: sensing (:func:`sense_step`) and acting (the
    controller at an IMU sample, armed, else the rotors stopped; then the physics step
    in the wind of the row ``wind[wind_pos]``, its turbulence shaped at the vehicle's
    airspeed then, :func:`sim.plant.wind.wind_step`). The loop returns, with the reason:

    * ``STOP``: at the first step at or after ``until_s``, or at a step whose estimate is
      lost (:func:`nav_and_record`) or with a reset to GPS to note (:func:`gps_step`),
      its sensing done: the Python side's work of that step (the note, the faults) comes
      next, then this function again with ``phase=ACT``;
    * ``TICKED``: as ``STOP``, but the navigator's tick was taken here and the Python
      side follows it (its events, notes, progress report);
    * ``NEED_NOISE``: a sensor due has no noise left (the Python side draws the next
      block), before the step's sensing;
    * ``NEED_WIND``: no wind sample left, before the step's acting;
    * ``NEED_ROOM``: one of the log's buffers is full (:func:`log_full`), before the
      step's sensing.

    Args:
        phase: where the step at ``time_s`` stands: ``SENSE`` (nothing done) or ``ACT``.
        have_imu: with ``phase=ACT``, whether the step's sensing took an IMU sample.
        until_s: the time from which the Python side has work, s.
        time_s: the simulated time (``MjData.time``), s.
        phys: :func:`physics_arrays`.
        sensors: the IMU's, magnetometer's, barometer's and GPS receiver's records
            (:attr:`sim.plant.sensors.SensorSuite.records`).
        estimator: the estimator's records (``NavigationEstimator.kernel``).
        controller: the controller's record (``CascadeController.record``).
        navigator: the navigator's and recorder's arrays (:func:`nav_and_record`; the
            wind of each step is written into its loop record).
        setpoint: the controller's setpoint, its ``sp`` record (``controllers.cascade``).
        est: the published estimate, the controller's ``est`` record (written).
        thrust: the rotor commands held between IMU samples (written), N.
        imu_out, mag_out: the last IMU sample (specific force, angular rate) and
            magnetometer sample (written).
        flags: see ``FLAG_*``; ``FLAG_RESET_CONTROLLER`` is cleared when done.
        motor_scale: the rotors' thrust fractions (motor faults).
        wind: the wind's rows for the coming steps (``sim.plant.wind.WindModel.fill``: the
            mean wind and gusts, the turbulence's normals), (n, ``ROW_WIDTH``) (one row in
            still air).
        wind_pos: index of the next wind row.
        turbulence: the turbulence's record (``WindModel.record``), advanced at each step.
        gps_log: the log's rows of GPS fixes and the filter's status (:func:`gps_step`).

    Returns:
        ``(time_s, phase, have_imu, wind_pos, reason)``.
    """
    dt = phys[8][_DT]
    use_wind = flags[FLAG_WIND] != 0
    truth = flags[FLAG_TRUTH] != 0
    while True:
        if phase == SENSE:
            if noise_short(time_s, sensors):
                return time_s, SENSE, have_imu, wind_pos, NEED_NOISE
            if log_full(navigator[4], navigator, gps_log):
                return time_s, SENSE, have_imu, wind_pos, NEED_ROOM
            have_imu = sense_step(time_s, phys, sensors, estimator, est, imu_out, mag_out, truth, navigator[4], gps_log)
            phase = ACT
            handoff = nav_and_record(time_s, have_imu, truth or estimator.nav[0].aligned, navigator, phys[6], phys[7],
                                     est, setpoint, thrust, estimator.nav, truth)
            if navigator[0][0].reset_controller:  # the land detector's ground contact began
                navigator[0][0].reset_controller = False
                flags[FLAG_RESET_CONTROLLER] = 1
            if handoff >= 0:
                return time_s, ACT, have_imu, wind_pos, handoff
            if time_s >= until_s or gps_reset_to_note(navigator[4], estimator):
                return time_s, ACT, have_imu, wind_pos, STOP
        if use_wind and wind_pos >= wind.shape[0]:
            return time_s, ACT, have_imu, wind_pos, NEED_WIND
        if have_imu:
            if flags[FLAG_ARMED] != 0:
                if flags[FLAG_RESET_CONTROLLER] != 0:
                    cascade_reset(controller)
                    flags[FLAG_RESET_CONTROLLER] = 0
                cascade_update_thrust(controller, est, setpoint, time_s, thrust)
            else:
                thrust[:] = 0.0
        wind_now = navigator[4][0].wind_enu_m_s  # the wind of the step (0 in still air)
        if use_wind:
            wind_step(turbulence, wind[wind_pos], phys[3], wind_now)
            wind_pos += 1
        physics_step(phys, thrust, motor_scale, flags, wind_now)
        time_s = time_s + dt
        phase = SENSE
