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

One implementation: :func:`mixer_allocate`, a numba-compiled function over the mixer's
record (:func:`mixer_dtype`: per rotor its row of ``A``, its column of ``B``, its limits,
its last thrust; the last allocation's result), which the cascade's compiled update calls
and which runs uncompiled (``.py_func``) to the same bits. :class:`Mixer` holds a record
and calls it. The matrix products are explicit left-to-right sums of scalar products
(``((r_0 v_0 + r_1 v_1) + r_2 v_2) + ...``): a BLAS kernel may round differently (fused
multiply-adds, an order of summation that depends on the CPU and on the operands'
alignment).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

import core.pymath as pymath
from controllers.errors import ParameterError
from core.jit import njit_cached
from core.pymath import np_clip, py_max, py_min

STANDARD_GRAVITY_M_S2 = 9.80665  # m/s^2, CGPM 1901 (the value of models/quad.xml)

# Wrench axes of the allocation, in the order of B's rows.
WRENCH_AXES = ("thrust", "roll", "pitch", "yaw")

# A command is called unmet when the achieved wrench differs from it by more than this
# (relative to the command's size, plus 1e-9 absolute): rounding of the 4x4 solve is
# ~1e-15, so anything larger is a real limit.
_SATURATION_RTOL = 1e-7
_SATURATION_ATOL = 1e-9
# Slack on the rotor limits in the feasibility tests, N: far above rounding (~1e-15 N),
# far below anything a motor resolves.
_FEASIBILITY_SLACK_N = 1e-9
# Pairs of rotors whose roll/pitch shares differ by less than this (in units of the
# collective's) do not bound the roll/pitch scale.
_PAIR_DB_MIN = 1e-12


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

        ``sim.plant.vehicle.VehicleParams`` (read from the compiled MuJoCo model) has them all;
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


# -- the record ----------------------------------------------------------------------------
ROTOR_WORK_DTYPE = np.dtype([  # scratch of one allocation, N (no meaning between calls)
    ("f", "f8"),  # A w
    ("f_thrust", "f8"), ("f_att", "f8"), ("f_yaw", "f8"),  # A w's collective, roll/pitch, yaw parts
    ("before_yaw", "f8"),  # the thrusts before the yaw fraction is added
    ("g", "f8"), ("h", "f8"), ("ratio", "f8"),  # limits and roll/pitch part in units of A[:, 0]
], align=True)
ROTOR_DTYPE = np.dtype([
    ("alloc", "f8", (4,)),  # row i of A = pinv(B): wrench -> this rotor's thrust, N per [N, N m]
    ("effect", "f8", (4,)),  # column i of B: this rotor's thrust -> wrench, [N, N m] per N
    ("thrust_min_n", "f8"), ("thrust_max_n", "f8"),
    ("lo_slack_n", "f8"), ("hi_slack_n", "f8"),  # the limits widened by the feasibility slack
    ("thrust_n", "f8"),  # state: the thrust of the last allocation
    ("work", ROTOR_WORK_DTYPE),
], align=True)


@functools.cache
def mixer_dtype(n_rotors: int) -> np.dtype:
    """The record of a mixer of ``n_rotors`` rotors: the rotors, then the last allocation's
    result (the fields of :class:`MixerResult` but the thrusts, which are the rotors')."""
    return np.dtype([
        ("rotor", ROTOR_DTYPE, (n_rotors,)),
        ("wrench_cmd", "f8", (4,)),  # [thrust_z N, tau_x, tau_y, tau_z N m] requested
        ("wrench_achieved", "f8", (4,)),  # B thrust
        ("saturation", "i8", (4,)),  # per wrench axis (thrust, roll, pitch, yaw): +1, -1, 0
        ("yaw_fraction", "f8"), ("attitude_fraction", "f8"),
    ], align=True)


# -- the one implementation ----------------------------------------------------------------


@njit_cached(pymath)
def _fraction_interval(m):
    """The interval of ``s`` with ``lo <= base + s f_yaw <= hi`` for every rotor (limits
    widened by the slack), ``(s_lo, s_hi)``; empty: ``s_lo > s_hi``."""
    s_lo = -math.inf
    s_hi = math.inf
    for i in range(m.rotor.shape[0]):
        r = m.rotor[i]
        b_i = r.work.before_yaw
        d_i = r.work.f_yaw
        l_i = r.lo_slack_n
        h_i = r.hi_slack_n
        if d_i > 0.0:
            s_lo = py_max(s_lo, (l_i - b_i) / d_i)
            s_hi = py_min(s_hi, (h_i - b_i) / d_i)
        elif d_i < 0.0:
            s_lo = py_max(s_lo, (h_i - b_i) / d_i)
            s_hi = py_min(s_hi, (l_i - b_i) / d_i)
        elif not (l_i <= b_i and b_i <= h_i):
            return 1.0, 0.0
    return s_lo, s_hi


@njit_cached(pymath)
def mixer_allocate(m, w0, w1, w2, w3):
    """Allocate the wrench ``(w0, w1, w2, w3)`` = ``[thrust_z N, tau_x, tau_y, tau_z N m]``
    (body FLU, about the centre of mass; finite, checked by the caller): rotor thrusts
    within the limits, yaw given up first, then a collective shift, then roll/pitch scaled.

    Args:
        m: the mixer's record (:func:`mixer_dtype`): the allocation and limits, read; the
            thrusts, the result and the scratch, written.
    """
    n = m.rotor.shape[0]
    m.wrench_cmd[0] = w0
    m.wrench_cmd[1] = w1
    m.wrench_cmd[2] = w2
    m.wrench_cmd[3] = w3
    # Rotor limits widened by rounding slack, so that exactly feasible commands (a rotor
    # at 0 N) are not sent down the saturation path by a -1e-17.
    feasible = True
    for i in range(n):
        r = m.rotor[i]
        a = r.alloc
        f = a[0] * w0 + a[1] * w1 + a[2] * w2 + a[3] * w3  # A w
        r.work.f = f
        if not (r.lo_slack_n <= f and f <= r.hi_slack_n):
            feasible = False
    if feasible:
        for i in range(n):
            r = m.rotor[i]
            r.thrust_n = py_min(py_max(r.work.f, r.thrust_min_n), r.thrust_max_n)
        for a in range(4):
            m.wrench_achieved[a] = m.wrench_cmd[a]
            m.saturation[a] = 0
        m.yaw_fraction = 1.0
        m.attitude_fraction = 1.0
        return

    for i in range(n):
        r = m.rotor[i]
        a = r.alloc
        f_thrust = a[0] * w0  # u = A[:, 0], > 0 for every rotor (checked by Mixer)
        f_att = a[1] * w1 + a[2] * w2
        r.work.f_thrust = f_thrust
        r.work.f_att = f_att
        r.work.f_yaw = a[3] * w3
        r.work.before_yaw = f_thrust + f_att

    # 1. Thrust, roll and pitch exactly, with as much of the yaw as fits.
    kappa = 1.0
    lam_lo, lam_hi = _fraction_interval(m)
    if not (lam_lo <= lam_hi and lam_hi >= 0.0 and lam_lo <= 1.0):
        # 2. Not even with yaw given up: roll/pitch with a collective shift t,
        # lo <= f_thrust + t u + kappa f_att <= hi. In units of u: g_i <= t + kappa b_i
        # <= h_i for every rotor. A t exists iff g_i - kappa b_i <= h_j - kappa b_j for
        # all pairs: each pair with b_j > b_i bounds kappa by (h_j - g_i) / (b_j - b_i).
        for i in range(n):
            r = m.rotor[i]
            u_i = r.alloc[0]
            f_thrust = r.work.f_thrust
            r.work.g = (r.thrust_min_n - f_thrust) / u_i
            r.work.h = (r.thrust_max_n - f_thrust) / u_i
            r.work.ratio = r.work.f_att / u_i
        bound = math.inf  # the smallest bound of the pairs (NaN wins, as numpy's min)
        for i in range(n):
            for j in range(n):
                db = m.rotor[j].work.ratio - m.rotor[i].work.ratio
                if db > _PAIR_DB_MIN:
                    b = (m.rotor[j].work.h - m.rotor[i].work.g) / db
                    if b < bound or math.isnan(b):
                        bound = b
        kappa = np_clip(bound, 0.0, 1.0)
        t_low = -math.inf  # max(g - kappa b)
        t_high = math.inf  # min(h - kappa b)
        for i in range(n):
            wk = m.rotor[i].work
            lo_i = wk.g - kappa * wk.ratio
            hi_i = wk.h - kappa * wk.ratio
            if lo_i > t_low or math.isnan(lo_i):
                t_low = lo_i
            if hi_i < t_high or math.isnan(hi_i):
                t_high = hi_i
        # The smallest change of collective thrust that fits (0 if none is needed).
        if t_low <= t_high:
            t = py_min(py_max(0.0, t_low), t_high)
        else:
            t = 0.5 * (t_low + t_high)
        for i in range(n):
            r = m.rotor[i]
            r.work.before_yaw = r.work.f_thrust + t * r.alloc[0] + kappa * r.work.f_att
        lam_lo, lam_hi = _fraction_interval(m)
    # 3. The largest yaw fraction in [0, 1] that fits (the yaw never reverses).
    lam = py_min(py_max(lam_hi, 0.0), 1.0) if lam_lo <= lam_hi else 0.0

    for i in range(n):
        r = m.rotor[i]
        r.thrust_n = np_clip(r.work.before_yaw + lam * r.work.f_yaw, r.thrust_min_n, r.thrust_max_n)
    for a in range(4):
        achieved = m.rotor[0].effect[a] * m.rotor[0].thrust_n  # B thrust, left to right
        for i in range(1, n):
            achieved = achieved + m.rotor[i].effect[a] * m.rotor[i].thrust_n
        m.wrench_achieved[a] = achieved
        w_a = m.wrench_cmd[a]
        diff = w_a - achieved
        tol = _SATURATION_RTOL * abs(w_a) + _SATURATION_ATOL
        m.saturation[a] = 1 if diff > tol else (-1 if diff < -tol else 0)
    m.yaw_fraction = lam
    m.attitude_fraction = kappa


@njit_cached(pymath)
def check_wrench(w0, w1, w2, w3):
    """Raise unless the wrench is finite (what :meth:`Mixer.allocate` refuses)."""
    if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2) and math.isfinite(w3)):
        raise ValueError("Mixer.allocate: expected a finite wrench of shape (4,)")


# -- the readable API ------------------------------------------------------------------------


class Mixer:
    """Allocate a body wrench to the rotors of an airframe, yaw given up first.

    Args:
        airframe: geometry and limits of the vehicle.
        record: the record to hold the mixer in, a 1-element :func:`mixer_dtype` recarray
            (a view into a larger record, as :class:`controllers.cascade.CascadeController`
            passes); default a new one.

    Attributes:
        record: the mixer's record: the allocation, the limits and the last result.

    Raises:
        ValueError: the geometry cannot produce independent thrust, roll, pitch and yaw
            (rank of ``B`` below 4), or collective thrust does not raise every rotor.
    """

    def __init__(self, airframe: Airframe, *, record: np.recarray | None = None) -> None:
        self.airframe = airframe
        B = effectiveness_matrix(airframe)
        if np.linalg.matrix_rank(B) < 4:
            raise ValueError("Mixer: the rotor geometry cannot control thrust, roll, pitch and yaw independently")
        self._B = _readonly(B)
        self._A = _readonly(np.linalg.pinv(B))
        # Per unit of collective thrust, every rotor must push more: the thrust shift of
        # the desaturation relies on it.
        if np.any(self._A[:, 0] <= 0.0):
            raise ValueError("Mixer: collective thrust does not raise every rotor; unsupported geometry")
        n = airframe.n_rotors
        self.record = np.zeros(1, mixer_dtype(n)).view(np.recarray) if record is None else record
        rotor = self.record.rotor[0]
        rotor.alloc = self._A
        rotor.effect = self._B.T
        rotor.thrust_min_n = airframe.thrust_min_n
        rotor.thrust_max_n = airframe.thrust_max_n
        rotor.lo_slack_n = airframe.thrust_min_n - _FEASIBILITY_SLACK_N
        rotor.hi_slack_n = airframe.thrust_max_n + _FEASIBILITY_SLACK_N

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
        """Rotor thrusts for a wrench, within the rotor limits, yaw given up first
        (:func:`mixer_allocate`).

        Args:
            wrench_cmd: ``[thrust_z N, tau_x N m, tau_y N m, tau_z N m]`` about the centre
                of mass in body FLU axes, (4,).

        Returns:
            The thrusts, the wrench achieved, and the per-axis saturation.
        """
        w = np.asarray(wrench_cmd, dtype=float)
        if w.shape != (4,) or not np.all(np.isfinite(w)):
            raise ValueError(f"Mixer.allocate: expected a finite wrench of shape (4,), got {w}")
        mixer_allocate(self.record[0], *w.tolist())
        return self.result()

    def result(self) -> MixerResult:
        """The last allocation's result, copied out of the record."""
        m = self.record
        return MixerResult(m.rotor.thrust_n[0].copy(), m.wrench_cmd[0].copy(), m.wrench_achieved[0].copy(),
                           m.saturation[0].astype(int), float(m.yaw_fraction[0]), float(m.attitude_fraction[0]))
