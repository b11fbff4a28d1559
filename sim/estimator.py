"""State estimation: what the vehicle believes about itself, from its sensors alone.

:class:`NavigationEstimator` joins the Mahony attitude filter
(:mod:`sim.attitude_filter`) and the position Kalman filter (:mod:`sim.position_filter`):

1. Stationary alignment (the first ``align_time_s`` of IMU samples, on the ground before
   take-off): the mean gyro is the gyro bias, the mean specific force and field give the
   initial attitude (TRIAD), the latest GPS fix and barometer the initial position.
   This is what an autopilot does at boot. The vehicle must be still meanwhile; the
   output is the initial guess, with ``aligned`` False.
2. Then, per IMU sample: attitude update, then a position prediction with the specific
   force rotated into ENU; barometer and GPS fixes as they arrive. A GPS fix is
   converted from longitude/latitude/height to ENU through the same
   :class:`planner.geodesy.LocalENU` the planner uses, the antenna's lever arm removed,
   and placed at its time of validity (latency handled by replay in the position filter).

The aligned path is plain float64 arithmetic, elementwise or on Python floats, without
BLAS or LAPACK: :mod:`sim.compiled.estimator` repeats it operation for operation, for
the compiled flight loop, and must give the same bits.

:class:`TruthEstimator` has the same interface and returns the ground truth: the switch
for flying on truth, named as such. Both return :class:`sim.state.VehicleState`, the
type the controller consumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.geodesy import LocalENU
from sim.attitude_filter import (AttitudeFilterConfig, GpsTiltAiding, MahonyFilter, rotate, rotation_rows,
                                 triad_attitude)
from sim.position_filter import PositionFilter, PositionFilterConfig
from sim.sensors import GpsFix, SensorReadings
from sim.state import VehicleState

if TYPE_CHECKING:  # sim.vehicle imports MuJoCo; the estimator itself must not need it
    from sim.vehicle import VehicleParams


@dataclass(frozen=True)
class EstimatorConfig:
    """Configuration of :class:`NavigationEstimator`.

    Attributes:
        attitude: Mahony filter gains.
        position: position filter noise model.
        align_time_s: duration of the stationary alignment, s (1 s: 250 gyro samples
            average the ICM-20602's white noise to 0.004 deg/s).
        initial_pos_enu_m: position assumed until a GPS fix arrives, ENU, m (the home
            point on the ground, where the vehicle is switched on).
    """

    attitude: AttitudeFilterConfig = field(default_factory=AttitudeFilterConfig)
    position: PositionFilterConfig = field(default_factory=PositionFilterConfig)
    align_time_s: float = 1.0
    initial_pos_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.align_time_s) and self.align_time_s > 0.0):
            raise ValueError(f"EstimatorConfig.align_time_s must be > 0, got {self.align_time_s!r}")
        if len(self.initial_pos_enu_m) != 3:
            raise ValueError(
                f"EstimatorConfig.initial_pos_enu_m must have 3 values, got {self.initial_pos_enu_m!r}"
            )


class StateEstimator(Protocol):
    """What the flight loop needs of an estimator."""

    @property
    def aligned(self) -> bool:
        """Whether the estimate can be flown on."""

    @property
    def state(self) -> VehicleState:
        """The latest estimate."""

    def update(self, readings: SensorReadings) -> VehicleState:
        """Fuse one physics step's sensor readings; return the latest estimate."""


class NavigationEstimator:
    """Attitude (Mahony) and position/velocity (Kalman) estimation from IMU, magnetometer,
    barometer and GPS.

    Args:
        config: filter configuration.
        enu: the world's local frame, for converting GPS fixes to ENU.
        gravity_m_s2: magnitude of gravity, m/s^2.
        mag_ref_enu_tesla: the Earth's field at the site in ENU, T, (3,) (a real autopilot
            takes the declination and inclination from a world magnetic model).
        gps_antenna_body_m: GPS antenna position in the body frame, m, (3,).
    """

    def __init__(
        self,
        config: EstimatorConfig,
        enu: LocalENU,
        gravity_m_s2: float,
        mag_ref_enu_tesla: ArrayLike,
        gps_antenna_body_m: ArrayLike = (0.0, 0.0, 0.0),
    ) -> None:
        self.config = config
        self.enu = enu
        self.gravity_m_s2 = float(gravity_m_s2)
        self._g_vec = np.array([0.0, 0.0, -self.gravity_m_s2])
        self._lever_body_m = np.asarray(gps_antenna_body_m, dtype=float)
        self.attitude = MahonyFilter(config.attitude, gravity_m_s2, mag_ref_enu_tesla)
        self.position = PositionFilter(config.position, gravity_m_s2)
        self.tilt_aiding = GpsTiltAiding(config.attitude, gravity_m_s2)
        self._mag: NDArray | None = None
        self._last_fix: GpsFix | None = None
        self._last_baro_m: float | None = None
        self._align_t0: float | None = None
        self._align_sum = np.zeros(9)  # gyro, accel, mag
        self._align_n = 0
        self._align_mag_n = 0
        self._aligned = False
        self._last_imu_s: float | None = None
        self._omega_body_rad_s = np.zeros(3)
        self._state = VehicleState(
            time_s=0.0,
            pos_enu_m=np.asarray(config.initial_pos_enu_m, dtype=float),
            vel_enu_m_s=np.zeros(3),
            quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            omega_body_rad_s=np.zeros(3),
        )

    @classmethod
    def for_vehicle(
        cls, params: VehicleParams, enu: LocalENU, config: EstimatorConfig | None = None
    ) -> NavigationEstimator:
        """An estimator for a :class:`sim.vehicle.VehicleParams` (gravity, field, antenna)."""
        return cls(
            config if config is not None else EstimatorConfig(),
            enu,
            params.gravity_m_s2,
            params.mag_field_enu_tesla,
            params.gps_pos_body_m,
        )

    @property
    def aligned(self) -> bool:
        """Whether the stationary alignment is over and the estimate can be flown on."""
        return self._aligned

    @property
    def state(self) -> VehicleState:
        """The latest estimate."""
        return self._state

    @property
    def gyro_bias_rad_s(self) -> NDArray:
        """Current gyro bias estimate, rad/s, (3,)."""
        return self.attitude.gyro_bias_rad_s.copy()

    def update(self, readings: SensorReadings) -> VehicleState:
        """Fuse one physics step's readings: the magnetometer (held for the attitude
        filter), then the IMU, the barometer and the GPS fix."""
        if readings.mag is not None:
            self._mag = readings.mag.mag_body_tesla
        if readings.imu is not None:
            if self._aligned:
                imu = readings.imu
                self._propagate(imu.time_s, imu.gyro_body_rad_s, imu.accel_body_m_s2)
            else:
                self._align(readings)
        if readings.baro is not None:
            self._last_baro_m = readings.baro.alt_m
            if self._aligned:
                self.position.update_baro(readings.baro.time_s, readings.baro.alt_m)
        if readings.gps is not None:
            self._last_fix = readings.gps
            if self._aligned:
                pos, vel = self._gps_body_origin(readings.gps)
                self.position.update_gps(readings.gps.time_s, pos, vel)
                self.tilt_aiding.add_fix(readings.gps.time_s, vel, readings.time_s)
        if readings.imu is not None or (
            self._aligned and (readings.gps is not None or readings.baro is not None)
        ):
            self._publish()
        return self._state

    # -- internals -------------------------------------------------------------------

    def _align(self, readings: SensorReadings) -> None:
        imu = readings.imu
        if self._align_t0 is None:
            self._align_t0 = imu.time_s
        self._align_sum[0:3] += imu.gyro_body_rad_s
        self._align_sum[3:6] += imu.accel_body_m_s2
        self._align_n += 1
        if self._mag is not None:
            self._align_sum[6:9] += self._mag
            self._align_mag_n += 1
        self._last_imu_s = imu.time_s
        gyro_mean = self._align_sum[0:3] / self._align_n
        self._omega_body_rad_s = imu.gyro_body_rad_s - gyro_mean
        if self._align_mag_n == 0:
            return
        quat = triad_attitude(self._align_sum[3:6], self._align_sum[6:9], self.attitude.mag_ref_enu_tesla)
        self.attitude.initialise(quat, gyro_mean)
        if imu.time_s - self._align_t0 + 1e-9 < self.config.align_time_s:
            return
        pos = np.array(self.config.initial_pos_enu_m, dtype=float)
        if self._last_fix is not None:
            pos, _ = self._gps_body_origin(self._last_fix)
        if self._last_baro_m is not None:
            pos[2] = self._last_baro_m
        self.position.initialise(imu.time_s, pos)
        self._aligned = True

    def _propagate(self, time_s: float, gyro: NDArray, accel: NDArray) -> None:
        dt = time_s - self._last_imu_s
        self._last_imu_s = time_s
        gps_tilt_rate = self.tilt_aiding.correction_rate_world_rad_s(time_s)
        q = self.attitude.update(gyro, accel, self._mag, dt, gps_tilt_rate)
        self._omega_body_rad_s = gyro - self.attitude.gyro_bias_rad_s
        # R f on Python floats (no BLAS: the compiled twin repeats the same operations).
        f_world = np.array(rotate(rotation_rows(*q.tolist()), *accel.tolist()))
        self.tilt_aiding.add_imu(time_s, f_world, dt)
        self.position.predict(time_s, f_world + self._g_vec)

    def _gps_body_origin(self, fix: GpsFix) -> tuple[NDArray, NDArray]:
        """The fix moved from the antenna to the body origin, ENU position and velocity."""
        ant = self.enu.to_enu(fix.lon_deg, fix.lat_deg, fix.h_m)
        # The current attitude stands for the one at the fix's time: over the 0.1 s of
        # latency the lever arm's direction changes by well under a centimetre.
        R = rotation_rows(*self.attitude.quat_wxyz.tolist())
        lx, ly, lz = self._lever_body_m.tolist()
        lever = np.array(rotate(R, lx, ly, lz))
        wx, wy, wz = self._omega_body_rad_s.tolist()
        # omega x lever (sim.rotations.cross3's operations), rotated into ENU.
        lever_vel = rotate(R, wy * lz - wz * ly, wz * lx - wx * lz, wx * ly - wy * lx)
        vel = fix.vel_enu_m_s - np.array(lever_vel)
        return ant - lever, vel

    def _publish(self) -> None:
        t = self._last_imu_s if self._last_imu_s is not None else 0.0
        if self._aligned:
            x = self.position.x
            pos, vel = x[0:3].copy(), x[3:6].copy()
        else:
            pos, vel = self._state.pos_enu_m, np.zeros(3)
        # Fresh arrays the filters do not write to again (they assign new ones): no checks
        # of shapes, no copies (VehicleState.trusted), at every IMU sample.
        self._state = VehicleState.trusted(t, pos, vel, self.attitude.quat_wxyz.copy(), self._omega_body_rad_s)


class TruthEstimator:
    """Ground truth behind the estimator interface: fly on truth, knowingly.

    Args:
        truth: a callable returning the true state now (``Vehicle.true_state``).
    """

    def __init__(self, truth: Callable[[], VehicleState]) -> None:
        self._truth = truth
        self._state = truth()

    @property
    def aligned(self) -> bool:
        """Always True: the truth needs no alignment."""
        return True

    @property
    def state(self) -> VehicleState:
        """The true state at the last update."""
        return self._state

    def update(self, readings: SensorReadings) -> VehicleState:
        """Ignore the readings and return the true state."""
        self._state = self._truth()
        return self._state
