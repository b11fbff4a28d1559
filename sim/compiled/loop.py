"""The compiled inner flight loop: the physics with drag, the IMU, magnetometer and
barometer, the estimator and the cascade controller, step after step, without returning
to Python.

:func:`run` advances the simulation until a step at which the Python side has work (a GPS
fix to take, 5 times a second by default; a motor fault; a navigator tick in which the
mission may change, :mod:`sim.compiled.navigator`), or until the noise or wind drawn ahead
runs out. Per step:

* sensing (:func:`sense_step`): :func:`sim.compiled.sensors.imu_sample`,
  ``mag_sample``, ``baro_sample`` (:mod:`sim.sensors`), the GPS fix arriving, and
  :mod:`sim.compiled.estimator` fed in ``NavigationEstimator.update``'s order;
* the navigator's quiet tick and the recorder's sample when due
  (:func:`sim.compiled.navigator.nav_and_record`);
* acting: :func:`controllers.cascade.cascade_update_thrust` at each IMU sample
  (``CascadeController.update_thrust``), then :func:`physics_step`
  (:meth:`sim.vehicle.Vehicle.step`: the rotor commands with the motor faults' scale,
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
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

import controllers.attitude as controller_attitude
import controllers.cascade as controller_cascade
import controllers.mixer as controller_mixer
import controllers.pid as controller_pid
import sim.compiled.estimator as compiled_estimator
import sim.compiled.navigator as compiled_navigator
import sim.compiled.sensors as compiled_sensors
from controllers.cascade import cascade_reset, cascade_update_thrust
from sim.compiled.estimator import est_baro, est_gps, est_propagate, est_publish, est_set_mag
from sim.compiled.navigator import V_WIND, nav_and_record
from sim.compiled.sensors import (FIX_POS, FIX_VALID, FIX_VEL, baro_sample, gps_next, has_noise, imu_sample,
                                  mag_sample, schedule_is_due)
import core.pymath as pymath
from core import jit
from core.jit import call_c2, njit_cached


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
N_FLAGS = 5
# Where a step stands (run's phase), and why run returned.
SENSE, ACT = 0, 1
STOP, NEED_NOISE, NEED_WIND = 0, 1, 2


@dataclass(frozen=True)
class PhysicsArrays:
    """What the compiled physics step needs of a :class:`sim.vehicle.Vehicle`: the model's
    and data's addresses and views into the ``MjData`` buffers (shared, not copied).

    Build it with :func:`physics_arrays`; pass :attr:`kernel` to the njit functions.
    """

    kernel: tuple
    # The vehicle whose model and data the addresses point into: kept alive with them.
    owner: object


def physics_arrays(vehicle) -> PhysicsArrays:
    """The compiled step's view of a vehicle (``sim.vehicle.Vehicle``)."""
    m, d = vehicle.model, vehicle.data
    body = vehicle._body  # the vehicle's own ids and sensor slices, as Vehicle.step uses them
    s = vehicle._s
    # The bindings' addresses of the C structs (what MuJoCo's own C functions receive).
    addresses = np.array([m._address, d._address, _MJ_STEP1_ADDRESS, _MJ_STEP2_ADDRESS], dtype=np.int64)
    sensors = np.array([s["imu_accel"].start, s["imu_gyro"].start, s["imu_mag"].start, s["truth_pos"].start + 2],
                       dtype=np.int64)
    params = np.array([*vehicle.params.drag_cda_body_m2, vehicle.params.air_density_kg_m3, m.opt.timestep])
    kernel = (addresses, vehicle._act_ids.astype(np.int64), d.ctrl, d.qvel, d.xmat[body], d.xfrc_applied[body],
              d.sensordata, sensors, params)
    return PhysicsArrays(kernel, vehicle)


# Slots of the sensor addresses in MjData.sensordata (int64): the measurands of sim.state.Measurands.
_SD_ACCEL, _SD_GYRO, _SD_MAG, _SD_HEIGHT = 0, 1, 2, 3
# Slots of the addresses (int64): the model, the data, mj_step1, mj_step2.
_MODEL, _DATA, _STEP1, _STEP2 = 0, 1, 2, 3
# Slots of the physics parameters (float64).
_CDA = 0  # drag areas along body x, y, z, m^2
_RHO = 3  # air density, kg/m^3
_DT = 4  # physics timestep, s


@njit(cache=True)
def drag_force_enu(vx, vy, vz, xmat, params, out):
    """:func:`sim.vehicle.drag_force_enu_n` of the air velocity ``(vx, vy, vz)`` (ENU,
    m/s) into ``out``: quadratic body drag, ENU, N, with the same operations."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (xmat[0], xmat[1], xmat[2], xmat[3], xmat[4], xmat[5], xmat[6],
                                                    xmat[7], xmat[8])
    bx = r00 * vx + r10 * vy + r20 * vz  # v_body = R^T v_air
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    k = -0.5 * params[_RHO] * math.sqrt(bx * bx + by * by + bz * bz)
    fx, fy, fz = k * params[_CDA] * bx, k * params[_CDA + 1] * by, k * params[_CDA + 2] * bz
    out[0] = r00 * fx + r01 * fy + r02 * fz
    out[1] = r10 * fx + r11 * fy + r12 * fz
    out[2] = r20 * fx + r21 * fy + r22 * fz


@njit_cached(jit)
def physics_step(phys, thrust_cmd, motor_scale, flags, wind):
    """:meth:`sim.vehicle.Vehicle.step` with the motor faults applied: one timestep."""
    addresses, act_ids, ctrl, qvel, xmat, xfrc, _, _, params = phys
    scaled = flags[FLAG_MOTOR_FAULTS] != 0
    for i in range(act_ids.shape[0]):
        ctrl[act_ids[i]] = thrust_cmd[i] * motor_scale[i] if scaled else thrust_cmd[i]
    if flags[FLAG_DRAG] != 0:
        if flags[FLAG_WIND] != 0:
            drag_force_enu(qvel[0] - wind[0], qvel[1] - wind[1], qvel[2] - wind[2], xmat, params, xfrc)
        else:
            drag_force_enu(qvel[0], qvel[1], qvel[2], xmat, params, xfrc)
    call_c2(addresses[_STEP2], addresses[_MODEL], addresses[_DATA])
    call_c2(addresses[_STEP1], addresses[_MODEL], addresses[_DATA])


@njit_cached(pymath, compiled_estimator, compiled_sensors, jit)
def sense_step(time_s, phys, sensors, estimator, est, imu_out, mag_out):
    """The sensing half of a step: the sensors due (IMU, magnetometer, barometer, the GPS
    fix arriving), then the estimator fed in the reference's order (magnetometer held,
    IMU propagation, barometer, GPS fix) and the estimate published if anything was fused
    (``NavigationEstimator.update``). Their noise blocks must hold what is due
    (:func:`noise_short`).

    Returns:
        Whether an IMU sample was taken (the controller then runs).
    """
    imu, mag, baro, gps = sensors
    sensordata, adr = phys[6], phys[7]
    a, g, m, h = adr[_SD_ACCEL], adr[_SD_GYRO], adr[_SD_MAG], adr[_SD_HEIGHT]
    accel, gyro = imu_out[0:3], imu_out[3:6]
    have_imu = imu_sample(imu, time_s, sensordata[a:a + 3], sensordata[g:g + 3], accel, gyro)
    if mag_sample(mag, time_s, sensordata[m:m + 3], mag_out):
        est_set_mag(estimator, mag_out)
    fused = have_imu
    if have_imu:
        est_propagate(estimator, time_s, gyro, accel)
    alt = baro_sample(baro, time_s, sensordata[h])
    if not math.isnan(alt):
        est_baro(estimator, time_s, alt)
        fused = True
    row = gps_next(gps, time_s)  # at most one fix per step, as the receiver delivers them
    if row >= 0:
        fix = gps[0][row]
        est_gps(estimator, fix[FIX_VALID], fix[FIX_POS:FIX_POS + 3], fix[FIX_VEL:FIX_VEL + 3], time_s)
        fused = True
    if fused:
        est_publish(estimator, est)
    return have_imu


@njit_cached(compiled_sensors)
def noise_short(time_s, sensors):
    """Whether a sensor due at ``time_s`` has used up its block of noise."""
    imu, mag, baro, _ = sensors
    return ((not has_noise(imu) and schedule_is_due(imu[0], time_s))
            or (not has_noise(mag) and schedule_is_due(mag[0], time_s))
            or (not has_noise(baro) and schedule_is_due(baro[0], time_s)))


@njit_cached(controller_cascade, controller_pid, controller_mixer, controller_attitude, pymath, compiled_estimator,
             compiled_navigator, compiled_sensors, jit)
def run(phase, have_imu, until_s, time_s, phys, sensors, estimator, controller, navigator, setpoint, est, thrust,
        imu_out, mag_out, flags, motor_scale, wind, wind_pos):
    """Step the closed loop until the Python side is needed.

    Each physics step has two halves: sensing (:func:`sense_step`) and acting (the
    controller at an IMU sample, armed, else the rotors stopped; then the physics step
    with the wind sample ``wind[wind_pos]``). The loop returns, with the reason:

    * ``STOP``: at the first step at or after ``until_s``, or at a step whose navigator
      tick or recorder sample is the Python side's (:func:`sim.compiled.navigator.nav_and_record`),
      its sensing done: the Python side's work of that step (navigator, recorder, GPS fix,
      faults) comes next, then this function again with ``phase=ACT``;
    * ``NEED_NOISE``: a sensor due has no noise left (the Python side draws the next
      block), before the step's sensing;
    * ``NEED_WIND``: no wind sample left, before the step's acting.

    Args:
        phase: where the step at ``time_s`` stands: ``SENSE`` (nothing done) or ``ACT``.
        have_imu: with ``phase=ACT``, whether the step's sensing took an IMU sample.
        until_s: the time from which the Python side has work, s.
        time_s: the simulated time (``MjData.time``), s.
        phys: :attr:`PhysicsArrays.kernel`.
        sensors: the compiled IMU's, magnetometer's, barometer's and GPS queue's kernels.
        estimator: the compiled estimator's kernel.
        controller: the controller's record (``CascadeController.record``).
        navigator: :attr:`sim.compiled.navigator.NavigatorKernel.kernel` (the quiet
            navigator ticks and the recorder's samples; its wind row is written).
        setpoint: the controller's setpoint (``controllers.cascade`` ``SP_*`` layout).
        est: the published estimate (written), float64[14].
        thrust: the rotor commands held between IMU samples (written), N.
        imu_out, mag_out: the last IMU sample (specific force, angular rate) and
            magnetometer sample (written).
        flags: see ``FLAG_*``; ``FLAG_RESET_CONTROLLER`` is cleared when done.
        motor_scale: the rotors' thrust fractions (motor faults).
        wind: wind samples for the coming steps, ENU, m/s, (n, 3) (one row in still air).
        wind_pos: index of the next wind sample.

    Returns:
        ``(time_s, phase, have_imu, wind_pos, reason)``.
    """
    dt = phys[8][_DT]
    use_wind = flags[FLAG_WIND] != 0
    while True:
        if phase == SENSE:
            if noise_short(time_s, sensors):
                return time_s, SENSE, have_imu, wind_pos, NEED_NOISE
            have_imu = sense_step(time_s, phys, sensors, estimator, est, imu_out, mag_out)
            phase = ACT
            if time_s >= until_s or not nav_and_record(time_s, have_imu, navigator, phys[6], est, setpoint):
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
        physics_step(phys, thrust, motor_scale, flags, wind[wind_pos] if use_wind else wind[0])
        if use_wind:
            wind_now = navigator[2][V_WIND]
            for i in range(3):
                wind_now[i] = wind[wind_pos, i]
            wind_pos += 1
        time_s = time_s + dt
        phase = SENSE
