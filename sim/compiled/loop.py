"""The compiled inner flight loop: the physics with drag, the IMU, magnetometer and
barometer, the estimator and the cascade controller, step after step, without returning
to Python.

:func:`run` advances the simulation until a step at which the Python side has work (the
navigator and the recorder, 50 times a second by default; a GPS fix to take, 5 times a
second; a motor fault), or until the noise or wind drawn ahead runs out. Per step:

* sensing (:func:`sense_step`): :func:`sim.compiled.sensors.imu_sample`,
  ``mag_sample``, ``baro_sample`` (:mod:`sim.sensors`), the GPS fix arriving, and
  :mod:`sim.compiled.estimator` fed in ``NavigationEstimator.update``'s order;
* acting: :func:`controllers.compiled.cascade_update_thrust` at each IMU sample
  (``CascadeController.update_thrust``), then :func:`physics_step`
  (:meth:`sim.vehicle.Vehicle.step`: the rotor commands with the motor faults' scale,
  the body drag on the air-relative velocity, ``mj_step2`` then ``mj_step1``).

MuJoCo is called from compiled code through its C library (``mj_step1`` and ``mj_step2``
at their addresses, on the model's and data's, :func:`sim.compiled.jit.call_c2`); the
state arrays are the ``MjData`` buffers themselves, so what the Python side reads
between calls is current. The simulated time is carried as ``t + timestep`` per step,
the addition MuJoCo makes (the caller checks that the clocks agree).

numba caches all of it on disk after the first compilation (about a minute, once per
installation); :func:`run`'s cache also depends on the kernels it compiles in
(:func:`sim.compiled.jit.njit_cached`).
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

import controllers.compiled as compiled_controller
import sim.compiled.estimator as compiled_estimator
import sim.compiled.sensors as compiled_sensors
from controllers.compiled import cascade_reset, cascade_update_thrust
from sim.compiled.estimator import est_baro, est_gps, est_propagate, est_publish, est_set_mag
from sim.compiled.sensors import (FIX_POS, FIX_VALID, FIX_VEL, baro_sample, gps_next, has_noise, imu_sample,
                                  mag_sample, schedule_is_due)
from sim.compiled import jit
from sim.compiled.jit import call_c2, njit_cached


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
def drag_force_enu(vel_air_enu, xmat, params, out):
    """:func:`sim.vehicle.drag_force_enu_n` into ``out``: quadratic body drag, ENU, N."""
    R = xmat.reshape((3, 3))
    v_body = np.dot(R.T, vel_air_enu)
    speed = math.sqrt(np.dot(v_body, v_body))
    k = -0.5 * params[_RHO] * speed
    f_body = np.empty(3)
    for i in range(3):
        f_body[i] = k * params[_CDA + i] * v_body[i]
    out[:] = np.dot(R, f_body)


@njit_cached(jit)
def physics_step(phys, thrust_cmd, motor_scale, flags, wind):
    """:meth:`sim.vehicle.Vehicle.step` with the motor faults applied: one timestep."""
    addresses, act_ids, ctrl, qvel, xmat, xfrc, _, _, params = phys
    scaled = flags[FLAG_MOTOR_FAULTS] != 0
    for i in range(act_ids.shape[0]):
        ctrl[act_ids[i]] = thrust_cmd[i] * motor_scale[i] if scaled else thrust_cmd[i]
    if flags[FLAG_DRAG] != 0:
        v_air = np.empty(3)
        for i in range(3):
            v_air[i] = qvel[i] - wind[i] if flags[FLAG_WIND] != 0 else qvel[i]
        f = np.empty(3)
        drag_force_enu(v_air, xmat, params, f)
        xfrc[0] = f[0]
        xfrc[1] = f[1]
        xfrc[2] = f[2]
    call_c2(addresses[_STEP2], addresses[_MODEL], addresses[_DATA])
    call_c2(addresses[_STEP1], addresses[_MODEL], addresses[_DATA])


@njit_cached(compiled_controller, compiled_estimator, compiled_sensors, jit)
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


@njit_cached(compiled_controller, compiled_estimator, compiled_sensors, jit)
def run(phase, have_imu, until_s, time_s, phys, sensors, estimator, controller, setpoint, est, thrust, imu_out,
        mag_out, flags, motor_scale, wind, wind_pos):
    """Step the closed loop until the Python side is needed.

    Each physics step has two halves: sensing (:func:`sense_step`) and acting (the
    controller at an IMU sample, armed, else the rotors stopped; then the physics step
    with the wind sample ``wind[wind_pos]``). The loop returns, with the reason:

    * ``STOP``: at the first step at or after ``until_s``, its sensing done: the Python
      side's work of that step (navigator, recorder, GPS fix, faults) comes next, then
      this function again with ``phase=ACT``;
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
        estimator, controller: the compiled estimator's and controller's kernels.
        setpoint: the controller's setpoint (``controllers.compiled`` layout).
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
            if time_s >= until_s:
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
            wind_pos += 1
        time_s = time_s + dt
        phase = SENSE
