"""The vehicle's state as the controller consumes it, and the true values sensors measure.

One type for the ground truth and for the estimate, so a controller can be switched from
one to the other without a code change. Pure numpy: ``controllers/`` may import it
without importing MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.rotations import quat_to_rotmat


@dataclass(frozen=True)
class VehicleState:
    """Position, velocity, attitude and body rates of the vehicle at one instant.

    Attributes:
        time_s: simulated time the state refers to, seconds.
        pos_enu_m: body-frame origin in the local ENU world frame, metres, shape (3,).
        vel_enu_m_s: velocity of that origin in ENU, m/s, shape (3,).
        quat_wxyz: attitude world <- body (body FLU), unit quaternion w x y z, shape (4,).
        omega_body_rad_s: angular velocity of the body in body axes, rad/s, shape (3,).
    """

    time_s: float
    pos_enu_m: NDArray
    vel_enu_m_s: NDArray
    quat_wxyz: NDArray
    omega_body_rad_s: NDArray

    def __post_init__(self) -> None:
        for name, size in (("pos_enu_m", 3), ("vel_enu_m_s", 3), ("quat_wxyz", 4), ("omega_body_rad_s", 3)):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (size,):
                raise ValueError(f"VehicleState.{name}: expected shape ({size},), got {a.shape}")
            # A sum is NaN or infinite if any element is: cheaper than isfinite().all().
            if not math.isfinite(a.sum()):
                raise ValueError(f"VehicleState.{name} is not finite: {a}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @classmethod
    def trusted(
        cls, time_s: float, pos_enu_m: NDArray, vel_enu_m_s: NDArray, quat_wxyz: NDArray,
        omega_body_rad_s: NDArray,
    ) -> VehicleState:
        """A state from float arrays of the right shapes, handed over (not copied).

        For producers that build fresh arrays at every sample (the estimator, 250 Hz):
        the shape checks and defensive copies of ``__init__`` cost about 10 us, more than
        the attitude filter's arithmetic. The arrays become read-only, the caller must
        not keep writing to them; the finiteness check is kept (it is what turns a
        diverged filter into an error rather than a silent NaN).
        """
        arrays = {"pos_enu_m": pos_enu_m, "vel_enu_m_s": vel_enu_m_s, "quat_wxyz": quat_wxyz,
                  "omega_body_rad_s": omega_body_rad_s}
        for name, a in arrays.items():
            if not math.isfinite(sum(a.tolist())):
                raise ValueError(f"VehicleState.{name} is not finite: {a}")
            a.flags.writeable = False
        self = object.__new__(cls)
        # A frozen dataclass keeps its fields in __dict__ (no __slots__): set them there.
        self.__dict__.update(time_s=time_s, **arrays)
        return self

    @property
    def R_world_body(self) -> NDArray:
        """Rotation matrix world <- body, 3x3."""
        return quat_to_rotmat(self.quat_wxyz)


@dataclass(frozen=True)
class Measurands:
    """The true values the sensors measure, at one physics step.

    Attributes:
        time_s: simulated time, s.
        specific_force_body_m_s2: specific force at the IMU in IMU (= body) axes during
            the step that just ended, m/s^2, (3,); +g up at rest.
        omega_body_rad_s: angular rate in body axes, rad/s, (3,).
        mag_body_tesla: Earth magnetic field in body axes, T, (3,).
        gps_pos_enu_m, gps_vel_enu_m_s: GPS antenna position and velocity in ENU, m, m/s, (3,).
        height_enu_m: height of the body origin above the home point (ENU z), m.
    """

    time_s: float
    specific_force_body_m_s2: NDArray
    omega_body_rad_s: NDArray
    mag_body_tesla: NDArray
    gps_pos_enu_m: NDArray
    gps_vel_enu_m_s: NDArray
    height_enu_m: float
