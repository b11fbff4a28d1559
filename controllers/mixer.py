"""Control allocation: from a desired thrust and body torques to rotor thrusts.

The allocation is built from the airframe's geometry, passed in as data
(:class:`Airframe`; ``sim/`` fills it from the compiled MuJoCo model with
:meth:`Airframe.from_params`), never typed by hand. Rotor ``i`` at ``r_i`` (body FLU, m)
pushes ``f_i`` newtons along its axis ``a_i`` (body +z for a flat multirotor) and its
reaction torque is ``-s_i k f_i`` about that axis (``s_i = +1`` for a rotor spinning
counter-clockwise seen from above, ``k`` the torque/thrust ratio in m), so the body wrench

    w = [thrust_z, tau_x, tau_y, tau_z] = B f,    B[:, i] = [a_i,z ; r_i x a_i - s_i k a_i]

with torques about the centre of mass. ``B`` is the *effectiveness* matrix and its
(pseudo-)inverse ``A`` the *allocation* matrix.

Saturation priorities (PX4's order): thrust and the roll/pitch torques are kept and
**yaw is given up first**, because yaw authority of a multirotor is weak (reaction torque
only) and a yaw error is harmless, while roll/pitch keep the vehicle upright. If even
without yaw the command does not fit, collective thrust is shifted (the smallest shift
that fits), and only if no shift fits are roll and pitch scaled down together. Each step
is an exact one-dimensional feasibility bound, no iteration. The result reports, per
wrench axis, the direction in which the command could not be met, for the integrators
upstream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers.errors import ParameterError

STANDARD_GRAVITY_M_S2 = 9.80665  # m/s^2, CGPM 1901 (the value of models/quad.xml)

# Wrench axes of the allocation, in the order of B's rows.
WRENCH_AXES = ("thrust", "roll", "pitch", "yaw")

# A command is called unmet when the achieved wrench differs from it by more than this
# (relative to the command's size, plus 1e-9 absolute): rounding of the 4x4 solve is
# ~1e-15, so anything larger is a real limit.
_SATURATION_RTOL = 1e-7
# Slack on the rotor limits in the feasibility tests, N: far above rounding (~1e-15 N),
# far below anything a motor resolves.
_FEASIBILITY_SLACK_N = 1e-9


def _readonly(a: ArrayLike) -> NDArray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out


@dataclass(frozen=True)
class Airframe:
    """The constant airframe numbers a multirotor controller needs.

    Attributes:
        mass_kg: total mass, kg.
        inertia_body_kg_m2: inertia about the centre of mass in body FLU axes, kg m^2, (3, 3).
        rotor_pos_body_m: rotor hub positions in body FLU, m, (n, 3).
        rotor_spin: +1 for a rotor spinning counter-clockwise seen from above (reaction
            torque clockwise, negative about its axis), -1 clockwise, (n,).
        torque_per_thrust_m: reaction torque per newton of thrust, N m / N = m.
        thrust_min_n: lower thrust limit of each rotor, N, (n,).
        thrust_max_n: upper thrust limit of each rotor, N, (n,).
        com_body_m: centre of mass in body FLU, m, (3,); torques are taken about it.
        rotor_axis_body: unit thrust directions in body FLU, (n, 3); default body +z.
        gravity_m_s2: magnitude of gravity, m/s^2.

    Raises:
        ParameterError: wrong shapes, non-finite values, non-positive mass or inertia, spins
            other than +-1, ``thrust_max_n <= thrust_min_n``, or a rotor axis not
            pointing up (this allocator is for flat multirotors).
    """

    mass_kg: float
    inertia_body_kg_m2: NDArray
    rotor_pos_body_m: NDArray
    rotor_spin: NDArray
    torque_per_thrust_m: float
    thrust_min_n: NDArray
    thrust_max_n: NDArray
    com_body_m: NDArray = field(default_factory=lambda: np.zeros(3))
    rotor_axis_body: NDArray | None = None
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2

    def __post_init__(self) -> None:
        pos = _readonly(self.rotor_pos_body_m)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 4:
            raise ParameterError("Airframe", "rotor_pos_body_m", f"expected shape (n >= 4, 3), got {pos.shape}")
        n = pos.shape[0]
        axis = np.tile([0.0, 0.0, 1.0], (n, 1)) if self.rotor_axis_body is None else self.rotor_axis_body
        shapes = {
            "inertia_body_kg_m2": (3, 3),
            "rotor_pos_body_m": (n, 3),
            "rotor_spin": (n,),
            "thrust_min_n": (n,),
            "thrust_max_n": (n,),
            "com_body_m": (3,),
            "rotor_axis_body": (n, 3),
        }
        for name, shape in shapes.items():
            a = _readonly(axis if name == "rotor_axis_body" else getattr(self, name))
            if a.shape != shape:
                raise ParameterError("Airframe", name, f"expected shape {shape}, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ParameterError("Airframe", name, f"not finite: {a}")
            object.__setattr__(self, name, a)
        for name in ("mass_kg", "torque_per_thrust_m", "gravity_m_s2"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0.0):
                raise ParameterError("Airframe", name, f"must be positive and finite, got {value}")
            object.__setattr__(self, name, value)
        J = self.inertia_body_kg_m2
        if not (np.allclose(J, J.T) and np.all(np.linalg.eigvalsh(0.5 * (J + J.T)) > 0.0)):
            raise ParameterError("Airframe", "inertia_body_kg_m2", "must be symmetric positive definite")
        if not np.all(np.isin(self.rotor_spin, (-1.0, 1.0))):
            raise ParameterError("Airframe", "rotor_spin", f"must be +-1, got {self.rotor_spin}")
        if not np.all(self.thrust_max_n > self.thrust_min_n):
            raise ParameterError("Airframe", "thrust_max_n", "must exceed thrust_min_n for every rotor")
        norms = np.linalg.norm(self.rotor_axis_body, axis=1)
        if not np.allclose(norms, 1.0, atol=1e-6) or np.any(self.rotor_axis_body[:, 2] < 0.9):
            raise ParameterError("Airframe", "rotor_axis_body", "unit vectors within ~25 deg of body +z expected")

    @property
    def n_rotors(self) -> int:
        """Number of rotors."""
        return int(self.rotor_pos_body_m.shape[0])

    @property
    def weight_n(self) -> float:
        """m g, N."""
        return self.mass_kg * self.gravity_m_s2

    @property
    def max_total_thrust_n(self) -> float:
        """Sum of the rotors' upper thrust limits, N."""
        return float(self.thrust_max_n.sum())

    @classmethod
    def from_params(cls, params: Any) -> Airframe:
        """Copy the fields of a parameter object that has attributes of the same names.

        ``sim.vehicle.VehicleParams`` (read from the compiled MuJoCo model) has them all;
        duck typing keeps ``controllers/`` free of any import of ``sim/`` or MuJoCo.

        Args:
            params: an object with ``mass_kg``, ``inertia_body_kg_m2``,
                ``rotor_pos_body_m``, ``rotor_spin``, ``torque_per_thrust_m``,
                ``thrust_min_n``, ``thrust_max_n`` and optionally ``com_body_m``,
                ``rotor_axis_body``, ``gravity_m_s2``.
        """
        optional = {
            name: getattr(params, name)
            for name in ("com_body_m", "rotor_axis_body", "gravity_m_s2")
            if getattr(params, name, None) is not None
        }
        return cls(
            mass_kg=params.mass_kg,
            inertia_body_kg_m2=params.inertia_body_kg_m2,
            rotor_pos_body_m=params.rotor_pos_body_m,
            rotor_spin=params.rotor_spin,
            torque_per_thrust_m=params.torque_per_thrust_m,
            thrust_min_n=params.thrust_min_n,
            thrust_max_n=params.thrust_max_n,
            **optional,
        )


def effectiveness_matrix(airframe: Airframe) -> NDArray:
    """The matrix ``B`` (4, n) mapping rotor thrusts (N) to ``[thrust_z N, tau_x, tau_y, tau_z N m]``."""
    r = airframe.rotor_pos_body_m - airframe.com_body_m
    a = airframe.rotor_axis_body
    moment = np.cross(r, a) - (airframe.rotor_spin * airframe.torque_per_thrust_m)[:, None] * a
    return np.vstack([a[:, 2], moment.T])


@dataclass(frozen=True)
class MixerResult:
    """The outcome of one allocation.

    Attributes:
        thrust_n: rotor thrust commands, N, (n,), within the rotor limits.
        wrench_cmd: the requested ``[thrust_z N, tau_x, tau_y, tau_z N m]``, (4,).
        wrench_achieved: the wrench ``B thrust_n`` actually delivered, (4,).
        saturation: per wrench axis (thrust, roll, pitch, yaw), +1 if the command was
            not met because it asked for more than is possible, -1 for less, 0 if met,
            (4,) int.
        yaw_fraction: the fraction of the yaw torque delivered, in [0, 1].
        attitude_fraction: the fraction of the roll/pitch torque delivered, in [0, 1].
    """

    thrust_n: NDArray
    wrench_cmd: NDArray
    wrench_achieved: NDArray
    saturation: NDArray
    yaw_fraction: float
    attitude_fraction: float

    @property
    def saturated(self) -> bool:
        """Whether any axis of the command was not met."""
        return bool(np.any(self.saturation != 0))


class Mixer:
    """Allocate a body wrench to the rotors of an airframe, yaw given up first.

    Args:
        airframe: geometry and limits of the vehicle.

    Raises:
        ValueError: the geometry cannot produce independent thrust, roll, pitch and yaw
            (rank of ``B`` below 4), or collective thrust does not raise every rotor.
    """

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe
        B = effectiveness_matrix(airframe)
        if np.linalg.matrix_rank(B) < 4:
            raise ValueError("Mixer: the rotor geometry cannot control thrust, roll, pitch and yaw independently")
        self._B = _readonly(B)
        self._A = _readonly(np.linalg.pinv(B))
        # Per unit of collective thrust, every rotor must push more: the thrust shift of
        # the desaturation below relies on it.
        self._u = self._A[:, 0]
        if np.any(self._u <= 0.0):
            raise ValueError("Mixer: collective thrust does not raise every rotor; unsupported geometry")
        self._lo = airframe.thrust_min_n
        self._hi = airframe.thrust_max_n
        self._lo_slack = self._lo - _FEASIBILITY_SLACK_N
        self._hi_slack = self._hi + _FEASIBILITY_SLACK_N
        self._lo_list, self._hi_list = self._lo.tolist(), self._hi.tolist()
        self._A_rows, self._B_rows = self._A.tolist(), self._B.tolist()  # for the products in allocate
        self._lo_slack_list, self._hi_slack_list = self._lo_slack.tolist(), self._hi_slack.tolist()

    @property
    def effectiveness(self) -> NDArray:
        """``B`` (4, n): rotor thrusts to wrench."""
        return self._B

    @property
    def allocation(self) -> NDArray:
        """``A = B^+`` (n, 4): wrench to rotor thrusts, without limits."""
        return self._A

    def wrench(self, thrust_n: ArrayLike) -> NDArray:
        """The wrench ``[thrust_z N, tau_x, tau_y, tau_z N m]`` (4,) of rotor thrusts (n,) in N."""
        return self._B @ np.asarray(thrust_n, dtype=float)

    def allocate(self, wrench_cmd: ArrayLike) -> MixerResult:
        """Rotor thrusts for a wrench, within the rotor limits, yaw given up first.

        Args:
            wrench_cmd: ``[thrust_z N, tau_x N m, tau_y N m, tau_z N m]`` about the centre
                of mass in body FLU axes, (4,).

        Returns:
            The thrusts, the wrench achieved, and the per-axis saturation.
        """
        w = np.asarray(wrench_cmd, dtype=float)
        # Called at the IMU rate: the checks and the feasible case (nearly every call) run
        # on Python floats, where numpy would cost ~1 us per call on these 4-vectors.
        wl = w.tolist()
        if w.shape != (4,) or not all(map(math.isfinite, wl)):
            raise ValueError(f"Mixer.allocate: expected a finite wrench of shape (4,), got {w}")
        A, lo, hi, u = self._A, self._lo, self._hi, self._u
        # f = A w, each rotor's sum left to right (see _mat_vec).
        w0, w1, w2, w3 = wl
        fl = [a0 * w0 + a1 * w1 + a2 * w2 + a3 * w3 for a0, a1, a2, a3 in self._A_rows]
        # Rotor limits widened by rounding slack, so that exactly feasible commands (a
        # rotor at 0 N) are not sent down the saturation path by a -1e-17.
        lo_s, hi_s = self._lo_slack, self._hi_slack
        for lo_i, f_i, hi_i in zip(self._lo_slack_list, fl, self._hi_slack_list):
            if not lo_i <= f_i <= hi_i:
                break
        else:
            # Feasible: np.clip(f, lo, hi), element by element.
            clipped = np.array([min(max(f_i, lo_i), hi_i) for lo_i, f_i, hi_i in zip(self._lo_list, fl, self._hi_list)])
            return MixerResult(clipped, w, w.copy(), np.zeros(4, dtype=int), 1.0, 1.0)

        f_thrust = u * w[0]
        f_att = A[:, 1] * w[1] + A[:, 2] * w[2]
        f_yaw = A[:, 3] * w[3]

        # 1. Thrust, roll and pitch exactly, with as much of the yaw as fits.
        kappa = 1.0
        base = f_thrust + f_att
        lam_lo, lam_hi = _fraction_interval(base, f_yaw, lo_s, hi_s)
        if not (lam_lo <= lam_hi and lam_hi >= 0.0 and lam_lo <= 1.0):
            # 2. Not even with yaw given up: roll/pitch with a collective shift t,
            # lo <= f_thrust + t u + kappa f_att <= hi. In units of u: g_i <= t + kappa b_i
            # <= h_i for every rotor. A t exists iff g_i - kappa b_i <= h_j - kappa b_j for
            # all pairs: each pair with b_j > b_i bounds kappa by (h_j - g_i) / (b_j - b_i).
            g = (lo - f_thrust) / u
            h = (hi - f_thrust) / u
            b = f_att / u
            db = b[None, :] - b[:, None]  # db[i, j] = b_j - b_i
            slack = h[None, :] - g[:, None]  # h_j - g_i
            pairs = db > 1e-12
            kappa = float(np.clip(np.min(slack[pairs] / db[pairs], initial=np.inf), 0.0, 1.0))
            t_low = float(np.max(g - kappa * b))
            t_high = float(np.min(h - kappa * b))
            # The smallest change of collective thrust that fits (0 if none is needed).
            t = min(max(0.0, t_low), t_high) if t_low <= t_high else 0.5 * (t_low + t_high)
            base = f_thrust + t * u + kappa * f_att
            lam_lo, lam_hi = _fraction_interval(base, f_yaw, lo_s, hi_s)
        # 3. The largest yaw fraction in [0, 1] that fits (the yaw never reverses).
        lam = min(max(lam_hi, 0.0), 1.0) if lam_lo <= lam_hi else 0.0

        f = np.clip(base + lam * f_yaw, lo, hi)
        achieved = np.array(_mat_vec(self._B_rows, f.tolist()))
        diff = w - achieved
        tol = _SATURATION_RTOL * np.abs(w) + 1e-9
        saturation = np.where(diff > tol, 1, np.where(diff < -tol, -1, 0)).astype(int)
        return MixerResult(f, w, achieved, saturation, lam, kappa)


def _mat_vec(rows: list[list[float]], v: list[float]) -> list[float]:
    """The product of a matrix, given as its rows of Python floats, with the vector ``v``.

    Each component is the left-to-right sum ``((r_0 v_0 + r_1 v_1) + r_2 v_2) + ...``.
    Scalar arithmetic rather than BLAS: on these few numbers numpy's call costs more than
    the products, and a BLAS kernel may round differently (fused multiply-adds, an order
    of summation that depends on the CPU and on the operands' alignment). This order is
    the one :mod:`controllers.compiled` repeats, so that the two agree bit for bit.
    """
    out = []
    for row in rows:
        acc = row[0] * v[0]
        for r_i, v_i in zip(row[1:], v[1:]):
            acc = acc + r_i * v_i
        out.append(acc)
    return out


def _fraction_interval(base: NDArray, direction: NDArray, lo: NDArray, hi: NDArray) -> tuple[float, float]:
    """The interval of ``s`` with ``lo <= base + s direction <= hi`` for every rotor (empty: lo > hi)."""
    s_lo, s_hi = -np.inf, np.inf
    for b_i, d_i, l_i, h_i in zip(base.tolist(), direction.tolist(), lo.tolist(), hi.tolist()):
        if d_i > 0.0:
            s_lo, s_hi = max(s_lo, (l_i - b_i) / d_i), min(s_hi, (h_i - b_i) / d_i)
        elif d_i < 0.0:
            s_lo, s_hi = max(s_lo, (h_i - b_i) / d_i), min(s_hi, (l_i - b_i) / d_i)
        elif not l_i <= b_i <= h_i:
            return 1.0, 0.0
    return s_lo, s_hi
