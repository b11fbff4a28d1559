"""Wind: a constant mean wind, Dryden turbulence swept at the airspeed, discrete 1-cos gusts.

The wind is a velocity of the air in the world ENU frame, uniform in space (the vehicle
samples it where it is; no boundary layer: the same wind at 1 m and at 30 m). It enters
the physics through the body drag (:mod:`sim.plant.drag`), which acts on the velocity
relative to the air.

* Mean wind: constant, horizontal, given as a speed and the direction it blows FROM in
  degrees clockwise from north (the meteorological convention: ``from_deg: 270`` is a
  westerly, blowing towards the east).
* Turbulence: the Dryden form of MIL-F-8785C, section 3.7.2 (MIL-HDBK-1797 writes the
  lateral and vertical forms with ``2 L_v`` and ``2 L_w`` and gives low-altitude scale
  lengths half of 8785C's, the same spectra; this module keeps 8785C's ``L``). A frozen field of air velocities, swept past the vehicle at
  its true airspeed ``V``; with ``Omega = omega / V`` (rad/m) its one-sided spectra,
  each integrating to ``sigma^2`` over ``0 <= omega < inf`` (rad/s), are::

      Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
      Phi_v(omega) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v omega / V)^2) / (1 + (L_v omega / V)^2)^2

  and ``Phi_w`` as ``Phi_v`` with ``sigma_w, L_w``: white noise through the shaping
  filters ``sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)`` and
  ``sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) (L_v / V) s) / (1 + (L_v / V) s)^2``.
  Here ``sigma_u = sigma_v`` (``Turbulence.sigma_h_m_s``) and ``L_u = L_v``
  (``length_h_m``), as in the standard's low-altitude model (section 3.7.2.3,
  :func:`mil_f_8785c_low_altitude`), whose axes are also these: ``u`` along the
  horizontal velocity of the vehicle relative to the mean wind, ``v`` horizontal, to its
  left, ``w`` up (the standard's ``w`` is positive down; the spectra do not tell the
  signs apart). The angular-rate components (``p_g, q_g, r_g``) are not modelled: the
  drag acts at the body's centre, the rotors do not see the field's gradient.

  ``V`` is the vehicle's speed relative to the mean wind, ``|v_ground - w_mean|`` (the
  mean wind, not the turbulence, carries the field past a hovering vehicle), floored at
  the turbulence's own intensity ``max(sigma_h, sigma_v)``. The floor is this module's
  choice for a vehicle that hovers or flies with the wind, where ``V -> 0`` and the
  frozen field would freeze altogether (correlation time ``L / V -> inf``): Taylor's
  frozen-field hypothesis, on which the standard's ``omega = V Omega`` rests, holds
  only while the turbulence's intensity is small against ``V`` (MATLAB's Dryden
  blocks state the same limitation); below it the field's own velocities, of order
  ``sigma``, carry the eddies past the vehicle, and the correlation time stays at most
  ``L / sigma``, the large eddies' turnover time (Tennekes and Lumley, *A First Course
  in Turbulence*, 1972, chapter 1). For the 8 m/s Kaifeng wind at 30 m the floor is
  1.375 m/s: it applies only on tailwind legs flown at about the wind's speed.

  Since ``V`` changes along the flight, the filters are written in the distance flown
  through the air, ``s = integral V dt``, in which they do not depend on ``V``: per
  physics step the field advances ``h = V dt / L`` scale lengths. On that step the
  filters are discretised exactly (the state's transition ``exp(A h)`` and the exact
  covariance of the white noise integrated over the step, drawn as its Cholesky factor
  times unit normals), so the samples are the continuous process's, at any step and
  any airspeed, and the state's variance does not change when ``V`` does. In those
  normalised units (see :func:`dryden_step_factors`)::

      u:    dx = -x dxi + sqrt(2) dW                   u = sigma_u x
      v, w: dz1 = -z1 dxi + dW,  dz2 = (z1 - z2) dxi   v = sigma_v (sqrt(3) z1 + (1 - sqrt(3)) z2)

  (``xi = s / L``; ``z2`` is white noise through ``1 / (1 + p)^2``, ``z1`` through
  ``1 / (1 + p)``: ``v`` is ``(1 + sqrt(3) p) / (1 + p)^2`` of it, of unit variance;
  the stationary covariance of ``(z1, z2)`` is ``[[1/2, 1/4], [1/4, 1/4]]``, and ``v``'s
  autocorrelation ``(1 - xi / 2) exp(-xi)``, the standard's.)

  Five unit normals a step drive it (one for ``u``, two each for ``v`` and ``w``), drawn
  ahead from the generator, :meth:`WindModel.fill`; the filters run in the flight loop
  at each physics step with the airspeed of that step, :func:`wind_step`. The same seed
  gives the same normals, so the same flight.
* Gusts: the discrete "1 - cos" gust of MIL-F-8785C (section 3.7.4),
  ``v(t) = v_peak / 2 (1 - cos(2 pi (t - t0) / d))`` for ``t0 <= t <= t0 + d``.

All randomness comes from one ``numpy.random.Generator`` (the scenario's seed spawns it),
so the same seed gives the same wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.jit import njit_cached

FT_TO_M = 0.3048  # exact (international foot)

# Low-altitude turbulence of MIL-F-8785C (section 3.7.2.3, altitudes below 1000 ft),
# in the standard's units: h and L in feet. sigma_w = 0.1 W20 (W20: the wind at 20 ft),
# sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4, L_u = h / (0.177 + 0.000823 h)^1.2,
# L_w = h. Valid from 10 ft up; below it the 10 ft values are used.
_MIL_A = 0.177
_MIL_B_PER_FT = 0.000823
_MIL_SIGMA_W_PER_W20 = 0.1
_MIL_MIN_H_FT = 10.0

# A row of the wind buffer the flight loop consumes, one per physics step (WindModel.fill):
# the mean wind plus the gusts (ENU, m/s), then the step's unit normals of the turbulence
# (u; v's two; w's two).
ROW_MEAN = 0
ROW_NOISE = 3
N_NOISE = 5
ROW_WIDTH = ROW_NOISE + N_NOISE

# The turbulence's record (WindModel.record): its parameters and its filters' state.
TURBULENCE_DTYPE = np.dtype([
    ("on", "b1"),  # there is turbulence (else the rows' mean wind and gusts only)
    ("dt_s", "f8"),  # physics timestep, s
    ("sigma_m_s", "f8", (3,)),  # sigma_u, sigma_v, sigma_w, m/s
    ("length_m", "f8", (2,)),  # L_u = L_v, L_w, m
    ("floor_m_s", "f8"),  # the floor of the sweep speed V, m/s
    ("mean_enu_m_s", "f8", (3,)),  # the mean wind, ENU, m/s
    ("state", "f8", (N_NOISE,)),  # the normalised filters' state: x_u; z1, z2 of v; z1, z2 of w
    ("axis_en", "f8", (2,)),  # the u axis, a unit vector east, north
    ("airspeed_m_s", "f8"),  # V of the last step, m/s
], align=True)

# Below this horizontal speed relative to the mean wind the u axis keeps its last
# direction (the direction of a vanishing vector is noise), m/s.
_AXIS_MIN_SPEED_M_S = 1e-6
_SQRT2 = math.sqrt(2.0)
_SQRT3 = math.sqrt(3.0)
# The stationary covariance [[1/2, 1/4], [1/4, 1/4]] of the second-order filters' state
# (z1, z2), as its Cholesky factor (the state's first draw).
_P_L11, _P_L21, _P_L22 = math.sqrt(0.5), 0.25 / math.sqrt(0.5), math.sqrt(0.25 - 0.125)


def _check(obj: object, name: str, positive: bool) -> None:
    value = getattr(obj, name)
    if not (math.isfinite(value) and (value > 0.0 if positive else value >= 0.0)):
        bound = ">" if positive else ">="
        raise ValueError(f"{type(obj).__name__}.{name} must be a finite number {bound} 0, got {value!r}")


def _vector3(value: ArrayLike, name: str) -> NDArray:
    a = np.array(value, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {value!r}")
    a.flags.writeable = False
    return a


def horizontal_wind_enu(speed_m_s: float, from_deg: float) -> NDArray:
    """The ENU velocity of a horizontal wind given meteorologically.

    Args:
        speed_m_s: wind speed, m/s (>= 0).
        from_deg: direction the wind blows from, degrees clockwise from north.

    Returns:
        ``(3,)`` air velocity east, north, up in m/s (up is 0): a wind from 270 deg
        (west) blows towards +east.
    """
    a = math.radians(from_deg)
    # Blowing towards from_deg + 180: east component sin, north component cos of that.
    return np.array([-speed_m_s * math.sin(a), -speed_m_s * math.cos(a), 0.0])


def mil_f_8785c_low_altitude(altitude_m: float, wind_20ft_m_s: float) -> tuple[float, float, float, float]:
    """Turbulence intensities and scales of MIL-F-8785C's low-altitude model.

    Args:
        altitude_m: height above ground, m (values below 10 ft use 10 ft).
        wind_20ft_m_s: mean wind speed at 20 ft (6.1 m), m/s.

    Returns:
        ``(sigma_h_m_s, sigma_v_m_s, length_h_m, length_v_m)``: horizontal (u, v) and
        vertical (w) standard deviations, m/s, and scale lengths, m.
    """
    h_ft = max(altitude_m / FT_TO_M, _MIL_MIN_H_FT)
    k = _MIL_A + _MIL_B_PER_FT * h_ft
    sigma_v = _MIL_SIGMA_W_PER_W20 * wind_20ft_m_s
    return sigma_v / k**0.4, sigma_v, h_ft / k**1.2 * FT_TO_M, h_ft * FT_TO_M


@dataclass(frozen=True)
class Turbulence:
    """Dryden turbulence (see the module docstring).

    Attributes:
        sigma_h_m_s: standard deviation of each horizontal component, m/s (>= 0).
        sigma_v_m_s: standard deviation of the vertical component, m/s (>= 0).
        length_h_m: horizontal scale length L_u = L_v, m (> 0).
        length_v_m: vertical scale length L_w, m (> 0).
    """

    sigma_h_m_s: float
    sigma_v_m_s: float
    length_h_m: float
    length_v_m: float

    def __post_init__(self) -> None:
        for name in ("sigma_h_m_s", "sigma_v_m_s", "length_h_m", "length_v_m"):
            _check(self, name, positive=name.startswith("length"))


@dataclass(frozen=True)
class Gust:
    """A discrete 1-cos gust.

    Attributes:
        start_s: simulated time the gust begins, s.
        duration_s: its length d, s (> 0).
        peak_enu_m_s: peak air velocity added, ENU, m/s, (3,).
    """

    start_s: float
    duration_s: float
    peak_enu_m_s: NDArray

    def __post_init__(self) -> None:
        _check(self, "start_s", positive=False)
        _check(self, "duration_s", positive=True)
        object.__setattr__(self, "peak_enu_m_s", _vector3(self.peak_enu_m_s, "Gust.peak_enu_m_s"))

    def velocity(self, time_s: float) -> NDArray | None:
        """The gust's air velocity at ``time_s`` (ENU, m/s, (3,)), None outside it."""
        tau = (time_s - self.start_s) / self.duration_s
        if not 0.0 <= tau <= 1.0:
            return None
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * tau)) * self.peak_enu_m_s


@njit_cached()
def dryden_step_factors(h):
    """The exact discretisation of the normalised Dryden filters (module docstring) over a
    step of ``h`` scale lengths of air flown (``V dt / L``, > 0).

    The second-order filter's transition is ``exp(-h) [[1, 0], [h, 1]]``; the white noise
    integrated over the step has the covariance ``Q = int_0^h exp(-2 r) [[1, r], [r, r^2]] dr``,
    that is, with ``x = 2 h`` and ``T_m = sum_{k >= m} x^k / k!``,
    ``Q11 = exp(-x) T_1 / 2``, ``Q12 = exp(-x) T_2 / 4``, ``Q22 = exp(-x) T_3 / 4``. The
    tails are summed as series for ``x <= 1`` (all terms positive: no cancellation, where
    the closed forms ``1 - exp(-x) (1 + x + ...)`` would lose all their digits at the
    physics step's ``h ~ 1e-5``) and in closed form above. The first-order filter of
    ``u`` has the same ``exp(-h)`` and its noise ``sqrt(1 - exp(-2 h)) = sqrt(2 Q11)``.

    Returns:
        ``(a, l11, l21, l22)``: ``a = exp(-h)`` and the lower Cholesky factor of ``Q``.
    """
    x = 2.0 * h
    e = math.exp(-x)
    if x <= 1.0:
        term = x * x * x / 6.0
        t3 = 0.0
        k = 3.0
        while term > 1e-17 * t3:
            t3 += term
            k += 1.0
            term *= x / k
        t2 = t3 + 0.5 * x * x
        t1 = t2 + x
        q11, q12, q22 = 0.5 * e * t1, 0.25 * e * t2, 0.25 * e * t3
    else:
        q11 = 0.5 * (1.0 - e)
        q12 = 0.25 * (1.0 - e * (1.0 + x))
        q22 = 0.25 * (1.0 - e * (1.0 + x + 0.5 * x * x))
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    det = q11 * q22 - q12 * q12
    l22 = math.sqrt(det / q11) if det > 0.0 else 0.0
    return math.exp(-h), l11, l21, l22


@njit_cached()
def turbulence_step(turb, noise, vel_enu, out):
    """Advance the turbulence by one physics step and add its air velocity to ``out``.

    Args:
        turb: the turbulence's record array (``TURBULENCE_DTYPE``, (1,)), advanced.
        noise: the step's five unit normals.
        vel_enu: the vehicle's ground velocity now (the body origin's, world ENU), m/s:
            with the mean wind it gives the sweep speed ``V`` and the ``u`` axis.
        out: the air velocity, ENU, m/s, (3,): the turbulence is added.
    """
    t = turb[0]
    mean = t.mean_enu_m_s
    rx, ry, rz = vel_enu[0] - mean[0], vel_enu[1] - mean[1], vel_enu[2] - mean[2]
    rh = math.sqrt(rx * rx + ry * ry)
    axis = t.axis_en
    if rh > _AXIS_MIN_SPEED_M_S:
        axis[0], axis[1] = rx / rh, ry / rh
    airspeed = max(math.sqrt(rh * rh + rz * rz), t.floor_m_s)
    t.airspeed_m_s = airspeed
    s, sigma, dt = t.state, t.sigma_m_s, t.dt_s
    # Horizontal: u (first order) and v (second order), over L_u = L_v.
    h = airspeed * dt / t.length_m[0]
    a, l11, l21, l22 = dryden_step_factors(h)
    s[0] = a * s[0] + _SQRT2 * l11 * noise[0]
    z1 = s[1]
    s[1] = a * z1 + l11 * noise[1]
    s[2] = a * (h * z1 + s[2]) + l21 * noise[1] + l22 * noise[2]
    # Vertical: w (second order), over L_w.
    h = airspeed * dt / t.length_m[1]
    a, l11, l21, l22 = dryden_step_factors(h)
    z1 = s[3]
    s[3] = a * z1 + l11 * noise[3]
    s[4] = a * (h * z1 + s[4]) + l21 * noise[3] + l22 * noise[4]
    u = sigma[0] * s[0]
    v = sigma[1] * (_SQRT3 * s[1] + (1.0 - _SQRT3) * s[2])
    w = sigma[2] * (_SQRT3 * s[3] + (1.0 - _SQRT3) * s[4])
    out[0] += axis[0] * u - axis[1] * v
    out[1] += axis[1] * u + axis[0] * v
    out[2] += w


@njit_cached()
def wind_step(turb, row, vel_enu, out):
    """The air velocity of one physics step into ``out`` (ENU, m/s, (3,)): the row's mean
    wind and gusts (:meth:`WindModel.fill`), plus the turbulence advanced with the
    row's normals at the airspeed of ``vel_enu`` (:func:`turbulence_step`). The flight
    loop calls it at each step, before the physics."""
    for i in range(3):
        out[i] = row[ROW_MEAN + i]
    if turb[0].on:
        turbulence_step(turb, row[ROW_NOISE:ROW_NOISE + N_NOISE], vel_enu, out)


@njit_cached()
def wind_series(turb, rows, vel_enu, out):
    """:func:`wind_step` over the rows of ``rows``, the vehicle's ground velocity of each
    step in the rows of ``vel_enu`` (m/s, (n, 3)), into the rows of ``out``."""
    for k in range(rows.shape[0]):
        wind_step(turb, rows[k], vel_enu[k], out[k])


@dataclass(frozen=True)
class WindConfig:
    """The wind of a scenario.

    Attributes:
        mean_enu_m_s: constant mean wind, ENU, m/s, (3,); default still air.
        turbulence: Dryden turbulence, or None for none (swept at the airspeed of each
            step, see the module docstring).
        gusts: discrete gusts.
    """

    mean_enu_m_s: NDArray = field(default_factory=lambda: np.zeros(3))
    turbulence: Turbulence | None = None
    gusts: tuple[Gust, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean_enu_m_s", _vector3(self.mean_enu_m_s, "WindConfig.mean_enu_m_s"))
        object.__setattr__(self, "gusts", tuple(self.gusts))

    @property
    def turbulent(self) -> bool:
        """Whether there is turbulence (of a deviation above 0)."""
        t = self.turbulence
        return t is not None and (t.sigma_h_m_s > 0.0 or t.sigma_v_m_s > 0.0)

    @property
    def still(self) -> bool:
        """Whether there is no wind at all (the vehicle is then stepped in still air)."""
        return not (np.any(self.mean_enu_m_s != 0.0) or self.turbulent or self.gusts)

    @property
    def airspeed_floor_m_s(self) -> float:
        """The floor of the speed that sweeps the turbulence past the vehicle, m/s: the
        turbulence's largest intensity, ``max(sigma_h, sigma_v)`` (module docstring); 0
        without turbulence."""
        t = self.turbulence
        return max(t.sigma_h_m_s, t.sigma_v_m_s) if self.turbulent else 0.0


class WindModel:
    """The wind along the simulated time: the rows the flight loop consumes, one per
    physics step (:meth:`fill`), and the turbulence's record its kernel advances
    (:attr:`record`, :func:`wind_step`).

    Args:
        config: the wind.
        rng: the generator of the turbulence.
        timestep_s: physics timestep, s.

    Attributes:
        record: the turbulence's record array (``TURBULENCE_DTYPE``, (1,)): its
            parameters, its filters' state (drawn from their stationary distribution,
            so the turbulence is stationary from the start, as the GPS error of
            :mod:`sim.plant.sensors` is), its ``u`` axis (first along the mean wind,
            east in still air) and the last sweep speed.
        still: whether there is no wind at all.
    """

    def __init__(self, config: WindConfig, rng: np.random.Generator, timestep_s: float) -> None:
        self.config = config
        self._rng = rng
        self._turbulent = config.turbulent
        self.still = config.still
        self.record = record = np.zeros(1, TURBULENCE_DTYPE).view(np.recarray)
        r = record[0]
        r.dt_s = timestep_s
        r.mean_enu_m_s[:] = config.mean_enu_m_s
        mean_h = math.hypot(config.mean_enu_m_s[0], config.mean_enu_m_s[1])
        # At rest, the vehicle moves at -mean relative to the mean wind: the u axis of the first step.
        r.axis_en[:] = -config.mean_enu_m_s[:2] / mean_h if mean_h > _AXIS_MIN_SPEED_M_S else (1.0, 0.0)
        if self._turbulent:
            t = config.turbulence
            r.on = True
            r.sigma_m_s[:] = (t.sigma_h_m_s, t.sigma_h_m_s, t.sigma_v_m_s)
            r.length_m[:] = (t.length_h_m, t.length_v_m)
            r.floor_m_s = r.airspeed_m_s = config.airspeed_floor_m_s
            n = rng.standard_normal(N_NOISE)
            r.state[:] = (n[0], _P_L11 * n[1], _P_L21 * n[1] + _P_L22 * n[2], _P_L11 * n[3],
                          _P_L21 * n[3] + _P_L22 * n[4])

    def fill(self, time_s: float, timestep_s: float, out: NDArray) -> None:
        """The rows of the ``len(out)`` physics steps from ``time_s`` (the clock advanced
        by ``timestep_s`` per step, as MuJoCo advances it), into ``out`` ((n, ``ROW_WIDTH``);
        zeros in still air): in columns ``ROW_MEAN`` to ``ROW_MEAN + 3`` the mean wind
        plus the gusts (ENU, m/s), in the ``N_NOISE`` columns from ``ROW_NOISE`` the
        turbulence's unit normals of the step, the generator's next ``n x 5`` draws. The
        flight loop draws these ahead, a block of steps per call, and runs the filters
        itself (:func:`wind_step`); blocks of any size give the same numbers as steps one
        by one (the generator's stream does not depend on how it is split)."""
        n = out.shape[0]
        if self.still:
            out[:] = 0.0
            return
        out[:, ROW_MEAN:ROW_MEAN + 3] = self.config.mean_enu_m_s
        out[:, ROW_NOISE:] = self._rng.standard_normal((n, N_NOISE)) if self._turbulent else 0.0
        if self.config.gusts:
            t = time_s
            for k in range(n):
                for g in self.config.gusts:
                    v = g.velocity(t)
                    if v is not None:
                        out[k, ROW_MEAN:ROW_MEAN + 3] += v
                t = t + timestep_s

    def along(self, time_s: float, vel_enu_m_s: ArrayLike) -> NDArray:
        """The air velocity during each of the physics steps from ``time_s`` for a vehicle
        flying at the ground velocities ``vel_enu_m_s`` (ENU, m/s, (n, 3), one per step):
        :meth:`fill` then :func:`wind_step` per step, as the flight loop does. ENU, m/s, (n, 3)."""
        vel = np.ascontiguousarray(vel_enu_m_s, dtype=float)
        if vel.ndim != 2 or vel.shape[1] != 3:
            raise ValueError(f"vel_enu_m_s: expected an (n, 3) array, got the shape {vel.shape}")
        rows = np.empty((vel.shape[0], ROW_WIDTH))
        self.fill(time_s, float(self.record[0].dt_s), rows)
        out = np.empty((vel.shape[0], 3))
        wind_series(self.record, rows, vel, out)
        return out
