"""The simulated quadrotor: the MuJoCo model of ``models/quad.xml`` and its thin step.

Frames and units: world ENU (origin at the home point on the ground), body FLU, SI units,
quaternions w x y z world <- body (see ``models/quad.xml``).

Every vehicle number is read from the compiled model into :class:`VehicleParams`; nothing
here repeats a number of the XML. :class:`Vehicle` owns the mutable ``MjData`` and is
stepped with four rotor thrust commands and, optionally, the wind.

Timing of one :meth:`Vehicle.step` (Euler integrator, split step): controls and the drag
force are set on the current state, ``mj_step2`` computes forces and accelerations
(the accelerometer) and integrates, then ``mj_step1`` computes positions, velocities and
the position/velocity sensors (gyro, magnetometer, ground truth) of the new state. After a
step, the truth and the gyro describe ``time_s``; the accelerometer describes the specific
force during the step that just ended, as an integrating IMU would.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.rotations import quat_from_yaw, quat_to_rotmat, rotate_vector_back
from sim.plant.drag import drag_force_enu
from sim.plant.state import Measurands, VehicleState

BODY_NAME = "quad"
ROTOR_ACTUATORS = ("thrust0", "thrust1", "thrust2", "thrust3")
IMU_SITE = "imu"
GPS_SITE = "gps"
DRAG_NUMERIC = "drag_cda_body_m2"
# The sensors of models/quad.xml read here: the ideal IMU, the body frame's true motion
# (world axes), the GPS antenna's, and the vehicle's contacts with the world (a count).
SENSORS = ("imu_accel", "imu_gyro", "imu_mag", "truth_pos", "truth_quat", "truth_linvel", "truth_angvel", "gps_pos",
           "gps_linvel", "truth_contact")
# Simulated time given to the landed vehicle's contact to settle at reset, s (the
# contact's time constant is MuJoCo's default 0.02 s).
_SETTLE_S = 0.3
AIR_DENSITY_NUMERIC = "air_density_kg_m3"


def model_path() -> Path:
    """Path of ``models/quad.xml`` (the one place it is located).

    A wheel install ships ``models/`` as the package ``sim.models`` (see
    ``pyproject.toml``); a source checkout or editable install reads the repository's.
    """
    sim_dir = Path(__file__).resolve().parents[1]
    installed = sim_dir / "models" / "quad.xml"
    return installed if installed.is_file() else sim_dir.parent / "models" / "quad.xml"


def load_model(path: str | Path | None = None) -> mujoco.MjModel:
    """The compiled ``MjModel`` of the MJCF file ``path`` (default :func:`model_path`)."""
    return mujoco.MjModel.from_xml_path(str(path if path is not None else model_path()))


@dataclass(frozen=True)
class VehicleParams:
    """Constant vehicle parameters, read from the compiled model (:meth:`from_model`).

    Attributes:
        mass_kg: total mass (``mj_getTotalmass``), kg.
        inertia_body_kg_m2: inertia tensor about the centre of mass in body axes, kg m^2, (3, 3).
        com_body_m: centre of mass in the body frame, m, (3,).
        gravity_m_s2: magnitude of the model's gravity, m/s^2.
        rotor_pos_body_m: rotor hub positions in the body frame, m, (4, 3), actuator order.
        rotor_axis_body: unit thrust directions in the body frame, (4, 3).
        rotor_spin: +1 for a rotor spinning counter-clockwise seen from above (reaction
            torque clockwise, negative about body z), -1 clockwise; from the gear sign, (4,).
        torque_per_thrust_m: reaction yaw torque per newton of thrust, N m / N = m.
        thrust_min_n, thrust_max_n: control range of each rotor, N, (4,).
        motor_tau_s: first-order motor time constant, s.
        drag_cda_body_m2: drag area Cd*A along body x, y, z, m^2, (3,).
        air_density_kg_m3: air density used by the drag, kg/m^3.
        imu_pos_body_m, gps_pos_body_m: IMU and GPS antenna sites in the body frame, m, (3,).
        mag_field_enu_tesla: the model's Earth magnetic field in ENU, T, (3,).
        landed_height_m: height of the body origin above the ground when the feet touch it, m.
        timestep_s: physics timestep, s.
    """

    mass_kg: float
    inertia_body_kg_m2: NDArray
    com_body_m: NDArray
    gravity_m_s2: float
    rotor_pos_body_m: NDArray
    rotor_axis_body: NDArray
    rotor_spin: NDArray
    torque_per_thrust_m: float
    thrust_min_n: NDArray
    thrust_max_n: NDArray
    motor_tau_s: float
    drag_cda_body_m2: NDArray
    air_density_kg_m3: float
    imu_pos_body_m: NDArray
    gps_pos_body_m: NDArray
    mag_field_enu_tesla: NDArray
    landed_height_m: float
    timestep_s: float

    def __post_init__(self) -> None:
        shapes = {"inertia_body_kg_m2": (3, 3), "rotor_pos_body_m": (4, 3), "rotor_axis_body": (4, 3),
                  **dict.fromkeys(("rotor_spin", "thrust_min_n", "thrust_max_n"), (4,)),
                  **dict.fromkeys(("com_body_m", "drag_cda_body_m2", "imu_pos_body_m", "gps_pos_body_m",
                                   "mag_field_enu_tesla"), (3,))}
        for name, shape in shapes.items():
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != shape:
                raise ValueError(f"VehicleParams.{name}: expected shape {shape}, got {a.shape}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        for name in ("mass_kg", "gravity_m_s2", "torque_per_thrust_m", "motor_tau_s", "timestep_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"VehicleParams.{name} must be positive, got {getattr(self, name)}")
        if not np.all(np.isin(self.rotor_spin, (-1.0, 1.0))):
            raise ValueError(f"VehicleParams.rotor_spin must be +-1, got {self.rotor_spin}")
        if not np.all(self.thrust_max_n > self.thrust_min_n):
            raise ValueError("VehicleParams: thrust_max_n must exceed thrust_min_n")

    @property
    def weight_n(self) -> float:
        """m g, N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def hover_thrust_per_rotor_n(self) -> float:
        """Thrust of each of the four rotors in level hover, m g / 4, N."""
        return self.weight_n / 4.0

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> VehicleParams:
        """Read the parameters from a compiled quadrotor model.

        Raises:
            ValueError: the model lacks a named element, or a rotor actuator is not a
                first-order (filter) site actuator with thrust along the site axis.
        """
        body = _id(model, mujoco.mjtObj.mjOBJ_BODY, BODY_NAME)
        R_body_inertial = quat_to_rotmat(model.body_iquat[body])
        inertia = R_body_inertial @ np.diag(model.body_inertia[body]) @ R_body_inertial.T

        rotor_pos, rotor_axis, spin, ratio, tmin, tmax, taus = [], [], [], [], [], [], []
        filters = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))
        for name in ROTOR_ACTUATORS:
            a = _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if model.actuator_trntype[a] != int(mujoco.mjtTrn.mjTRN_SITE):
                raise ValueError(f"actuator {name!r} is not a site actuator")
            if model.actuator_dyntype[a] not in filters:
                raise ValueError(f"actuator {name!r} has no first-order (filter) dynamics")
            site = model.actuator_trnid[a, 0]
            if model.site_bodyid[site] != body:
                raise ValueError(f"actuator {name!r} acts on a site outside body {BODY_NAME!r}")
            gear = model.actuator_gear[a]
            if not np.allclose(gear[:2], 0.0) or gear[2] <= 0.0 or not np.allclose(gear[3:5], 0.0):
                raise ValueError(f"actuator {name!r}: gear must be (0 0 f 0 0 q) with f > 0, got {gear}")
            R_body_site = quat_to_rotmat(model.site_quat[site])
            rotor_pos.append(model.site_pos[site].copy())
            rotor_axis.append(R_body_site[:, 2])
            # Reaction torque -s k T about the rotor axis: a negative gear torque is a
            # counter-clockwise rotor (s = +1).
            spin.append(-np.sign(gear[5]))
            ratio.append(abs(gear[5]) / gear[2])
            tmin.append(model.actuator_ctrlrange[a, 0] * gear[2])
            tmax.append(model.actuator_ctrlrange[a, 1] * gear[2])
            taus.append(model.actuator_dynprm[a, 0])
        if not (np.allclose(ratio, ratio[0]) and np.allclose(taus, taus[0])):
            raise ValueError(f"rotors differ in torque ratio {ratio} or time constant {taus}")

        return cls(
            mass_kg=float(mujoco.mj_getTotalmass(model)),
            inertia_body_kg_m2=inertia,
            com_body_m=model.body_ipos[body].copy(),
            gravity_m_s2=float(np.linalg.norm(model.opt.gravity)),
            rotor_pos_body_m=np.array(rotor_pos),
            rotor_axis_body=np.array(rotor_axis),
            rotor_spin=np.array(spin),
            torque_per_thrust_m=float(ratio[0]),
            thrust_min_n=np.array(tmin),
            thrust_max_n=np.array(tmax),
            motor_tau_s=float(taus[0]),
            drag_cda_body_m2=_numeric(model, DRAG_NUMERIC, 3),
            air_density_kg_m3=float(_numeric(model, AIR_DENSITY_NUMERIC, 1)[0]),
            imu_pos_body_m=model.site_pos[_id(model, mujoco.mjtObj.mjOBJ_SITE, IMU_SITE)].copy(),
            gps_pos_body_m=model.site_pos[_id(model, mujoco.mjtObj.mjOBJ_SITE, GPS_SITE)].copy(),
            mag_field_enu_tesla=model.opt.magnetic.copy(),
            landed_height_m=_landed_height_m(model, body),
            timestep_s=float(model.opt.timestep),
        )


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        raise ValueError(f"the model has no {objtype.name.removeprefix('mjOBJ_').lower()} named {name!r}")
    return i


def _numeric(model: mujoco.MjModel, name: str, size: int) -> NDArray:
    i = _id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if model.numeric_size[i] != size:
        raise ValueError(f"numeric {name!r}: expected {size} values, got {model.numeric_size[i]}")
    adr = model.numeric_adr[i]
    return model.numeric_data[adr : adr + size].copy()


def _landed_height_m(model: mujoco.MjModel, body: int) -> float:
    # The lowest colliding point of the level vehicle, from its geoms' bounding spheres:
    # exact for the spherical feet, which are the lowest geoms by design.
    lowest = np.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == body and model.geom_contype[g] != 0:
            lowest = min(lowest, model.geom_pos[g, 2] - model.geom_rbound[g])
    if not np.isfinite(lowest):
        raise ValueError(f"body {BODY_NAME!r} has no colliding geom to land on")
    return float(-lowest)


@dataclass(frozen=True)
class ModelAddresses:
    """Where the vehicle's parts are in its compiled model, for code that indexes ``MjData``'s
    buffers itself (the compiled flight loop, :mod:`sim.compiled.loop`). Build with :meth:`of`.

    Attributes:
        body: the quadrotor body's id.
        actuators: the rotor actuators' ids (into ``MjData.ctrl``), ``ROTOR_ACTUATORS``' order, int64 (4,).
        activations: their activations' addresses (into ``MjData.act``: the lagged thrusts, N), int64 (4,).
        sensors: the slice of ``MjData.sensordata`` of each sensor of ``SENSORS``.
    """

    body: int
    actuators: NDArray
    activations: NDArray
    sensors: dict[str, slice]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelAddresses:
        actuators = np.array([_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ROTOR_ACTUATORS], dtype=np.int64)
        sensors = {}
        for name in SENSORS:
            i = _id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
            sensors[name] = slice(int(model.sensor_adr[i]), int(model.sensor_adr[i] + model.sensor_dim[i]))
        return cls(_id(model, mujoco.mjtObj.mjOBJ_BODY, BODY_NAME), actuators,
                   model.actuator_actadr[actuators].astype(np.int64), sensors)


class Vehicle:
    """The quadrotor in MuJoCo: reset it, step it with rotor thrusts, read truth and measurands.

    Args:
        model: a compiled model (default :func:`load_model`).
        drag_enabled: apply body drag (switch off for free-fall checks).
    """

    def __init__(self, model: mujoco.MjModel | None = None, *, drag_enabled: bool = True) -> None:
        self.model = model if model is not None else load_model()
        self.data = d = mujoco.MjData(self.model)
        self.params = VehicleParams.from_model(self.model)
        self.drag_enabled = drag_enabled
        self.addresses = a = ModelAddresses.of(self.model)
        # Views into MjData for the drag of each step, made once (its buffers are allocated
        # once, reset included).
        self._qvel_lin = d.qvel[0:3]
        self._xmat_rows = d.xmat[a.body]  # R_world_body row by row, (9,)
        self._xfrc_force = d.xfrc_applied[a.body, 0:3]
        self._cda = self.params.drag_cda_body_m2.tolist()
        self.reset()

    # -- state -----------------------------------------------------------------------

    def reset(
        self,
        pos_enu_m: ArrayLike | None = None,
        yaw_rad: float = 0.0,
        *,
        vel_enu_m_s: ArrayLike = (0.0, 0.0, 0.0),
        airborne: bool = False,
    ) -> None:
        """Put the vehicle at rest (or moving), level, with consistent motor states.

        Args:
            pos_enu_m: body origin in ENU, m, (3,); default: landed at the home point,
                the contact settled (``_SETTLE_S`` of simulated time with the motors
                stopped, then the clock restarted at 0), so that the accelerometer reads
                +g from the first sample. A given position is used as it is (motors
                stopped and not ``airborne``: the vehicle falls from there).
            yaw_rad: heading, rad, counter-clockwise from east.
            vel_enu_m_s: initial velocity, m/s, (3,).
            airborne: motors spinning at hover thrust (``data.act`` and ``ctrl`` = m g / 4)
                so that the vehicle does not sag at start; otherwise motors stopped.
        """
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        landed = pos_enu_m is None
        d.qpos[0:3] = (0.0, 0.0, self.params.landed_height_m) if landed else pos_enu_m
        d.qpos[3:7] = quat_from_yaw(yaw_rad)
        thrust = self.params.hover_thrust_per_rotor_n if airborne else 0.0
        d.act[self.addresses.activations] = thrust
        d.ctrl[self.addresses.actuators] = thrust
        if landed and not airborne:
            # The feet start exactly touching: without settling, the soft contact would
            # first let the vehicle sink for a few steps (the accelerometer reading 0).
            for _ in range(int(round(_SETTLE_S / m.opt.timestep))):
                mujoco.mj_step(m, d)
            d.qvel[:] = 0.0
            d.time = 0.0
        d.qvel[0:3] = vel_enu_m_s
        mujoco.mj_forward(m, d)

    def step(self, thrust_cmd_n: ArrayLike, wind_enu_m_s: ArrayLike | None = None) -> None:
        """Advance one physics timestep.

        Args:
            thrust_cmd_n: commanded thrust of each rotor, N, (4,), actuator order (PX4
                quad-X: front-right, rear-left, front-left, rear-right); clamped by MuJoCo
                to the control range, then lagged by the motor time constant.
            wind_enu_m_s: air velocity in ENU during this step, m/s, (3,) (constant wind
                plus gusts, as the caller models them); None for still air. Drag acts
                on the velocity relative to the air.
        """
        m, d = self.model, self.data
        d.ctrl[self.addresses.actuators] = thrust_cmd_n
        if self.drag_enabled:
            # xfrc_applied acts at the body's centre of mass, in world axes.
            v, (cx, cy, cz) = self._qvel_lin, self._cda
            w = (0.0, 0.0, 0.0) if wind_enu_m_s is None else wind_enu_m_s
            drag_force_enu(v[0] - w[0], v[1] - w[1], v[2] - w[2], self._xmat_rows, cx, cy, cz,
                           self.params.air_density_kg_m3, self._xfrc_force)
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)

    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return float(self.data.time)

    @property
    def rotor_thrust_n(self) -> NDArray:
        """Actual (lagged) thrust of each rotor, N, (4,)."""
        return self.data.act[self.addresses.activations]

    def true_state(self) -> VehicleState:
        """The ground truth from the model's frame sensors (the body frame, not the CoM)."""
        # Fresh copies handed to VehicleState.trusted (finiteness still checked): the
        # truth is read at the IMU rate when flying on it.
        sd, s = self.data.sensordata.copy(), self.addresses.sensors
        quat = sd[s["truth_quat"]]
        return VehicleState.trusted(
            float(self.data.time), sd[s["truth_pos"]], sd[s["truth_linvel"]], quat,
            rotate_vector_back(quat, sd[s["truth_angvel"]]),
        )

    def measurands(self) -> Measurands:
        """What ideal sensors would read now (see the module docstring for the timing)."""
        # One copy of all sensor data, the fields views into it (one copy instead of five,
        # at every physics step).
        sd, s = self.data.sensordata.copy(), self.addresses.sensors
        return Measurands(
            time_s=float(self.data.time),
            specific_force_body_m_s2=sd[s["imu_accel"]],
            omega_body_rad_s=sd[s["imu_gyro"]],
            mag_body_tesla=sd[s["imu_mag"]],
            gps_pos_enu_m=sd[s["gps_pos"]],
            gps_vel_enu_m_s=sd[s["gps_linvel"]],
            height_enu_m=float(sd[s["truth_pos"].start + 2]),
        )

    def in_contact(self) -> bool:
        """Whether any vehicle geom touches the world (landed, or crashed): the model's
        ``truth_contact`` sensor, as of the last ``mj_step1`` or ``mj_forward``."""
        return bool(self.data.sensordata[self.addresses.sensors["truth_contact"].start] > 0.0)
