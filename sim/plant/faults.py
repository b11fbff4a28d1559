"""Injected faults: a GPS jump (multipath), an IMU bias step, a motor losing thrust.

The scenario's ``faults`` section (validated by :mod:`sim.scenario`) is a list::

    faults:
      - {type: gps_jump, start_s: 40, end_s: 55, offset_m: [8, -5, 0]}   # ENU step of the fixes, m
      - {type: imu_bias_step, start_s: 30, accel_m_s2: [0.3, 0, 0], gyro_rad_s: [0, 0, 0.01]}
      - {type: motor_loss, start_s: 50, rotor: 0, thrust_fraction: 0.7}

Times are simulated time from power-on, s. A GPS jump offsets every fix whose time of
validity lies in ``[start_s, end_s)`` (the offset shows in the fix's error); an IMU bias
step adds to the accelerometer's / gyro's bias from the first IMU sample at or after
``start_s`` on (body axes, FRD as the IMU reports); a motor loss scales the thrust
command of ``rotor`` (actuator order, :mod:`sim.plant.vehicle`) by ``thrust_fraction`` from
``start_s`` on, below the controller, which is not told. The gust and the GPS outage
have their own keys (``wind.gusts``, ``sensors.gps.outage``).

Everything here is precomputed or pure: a flight without faults runs the same
operations as before, to the bit. The GPS jumps and IMU bias steps are held in the
sensors' records and applied by their kernels (``sim.plant.sensors.gps_take``,
``imu_sample``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FAULT_TYPES = ("gps_jump", "imu_bias_step", "motor_loss")


@dataclass(frozen=True)
class GpsJump:
    """A step offset of the GPS position in ``[start_s, end_s)``, ENU, m."""

    start_s: float
    end_s: float
    offset_enu_m: tuple[float, float, float]


@dataclass(frozen=True)
class ImuBiasStep:
    """A step of the IMU biases at ``start_s``: accelerometer m/s^2, gyro rad/s, body axes."""

    start_s: float
    accel_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MotorLoss:
    """Rotor ``rotor`` delivers ``thrust_fraction`` of its command from ``start_s`` on."""

    start_s: float
    rotor: int
    thrust_fraction: float = 0.7


@dataclass(frozen=True)
class FaultConfig:
    """All faults of a scenario (the ``faults`` section); empty: none."""

    gps_jumps: tuple[GpsJump, ...] = ()
    imu_bias_steps: tuple[ImuBiasStep, ...] = ()
    motor_losses: tuple[MotorLoss, ...] = ()

    @property
    def any(self) -> bool:
        return bool(self.gps_jumps or self.imu_bias_steps or self.motor_losses)


class MotorFaults:
    """The thrust scale of each rotor over time (:attr:`scale`: what multiplies the
    controller's thrust command while :attr:`active`), switched at the losses' starts
    (:attr:`next_s`, the next one)."""

    def __init__(self, losses: tuple[MotorLoss, ...]) -> None:
        self._changes = sorted(losses, key=lambda m: m.start_s)
        self.scale = np.ones(4)
        self.active = False
        self.next_s = self._changes[0].start_s if self._changes else math.inf

    def advance(self, time_s: float) -> list[MotorLoss]:
        """Switch on the losses due at ``time_s``; the ones switched on."""
        started = []
        while self._changes and self._changes[0].start_s <= time_s:
            m = self._changes.pop(0)
            self.scale[m.rotor] *= m.thrust_fraction
            started.append(m)
        self.active = True
        self.next_s = self._changes[0].start_s if self._changes else math.inf
        return started


def fault_notes(faults: FaultConfig) -> list[tuple[float, str, str]]:
    """The faults' start and end as ``(time_s, message, level)``, sorted by time, for the
    mission's event log."""
    notes: list[tuple[float, str, str]] = []
    for j in faults.gps_jumps:
        e, n, u = j.offset_enu_m
        notes.append((j.start_s, f"GPS jump begins: fixes offset by ({e:g}, {n:g}, {u:g}) m ENU", "warn"))
        notes.append((j.end_s, "GPS jump ends", "info"))
    for s in faults.imu_bias_steps:
        notes.append((s.start_s, f"IMU bias step: accel +{list(s.accel_m_s2)} m/s^2, gyro +{list(s.gyro_rad_s)} rad/s",
                      "warn"))
    for m in faults.motor_losses:
        notes.append((m.start_s, f"motor {m.rotor} loses {100 * (1 - m.thrust_fraction):g} % of its thrust", "warn"))
    notes.sort(key=lambda x: x[0])
    return notes
