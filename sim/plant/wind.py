"""Wind: a constant mean wind, Dryden-like turbulence and discrete 1-cos gusts.

The wind is a velocity of the air in the world ENU frame, uniform in space (the vehicle
samples it where it is; no boundary layer: the same wind at 1 m and at 30 m). It enters
the physics through the body drag of :meth:`sim.plant.vehicle.Vehicle.step`, which acts on the
velocity relative to the air.

* Mean wind: constant, horizontal, given as a speed and the direction it blows FROM in
  degrees clockwise from north (the meteorological convention: ``from_deg: 270`` is a
  westerly, blowing towards the east).
* Turbulence: per axis a first-order Gauss-Markov process with standard deviation
  ``sigma`` and correlation time ``L / V``. This is the Dryden longitudinal spectrum
  ``Phi(w) = sigma^2 (2 L / pi V) / (1 + (L w / V)^2)`` (MIL-F-8785C, section 3.7.2),
  used for all three axes: a Dryden-*like* model (the lateral and vertical Dryden
  spectra are second order; at the vehicle's scale the difference is in the
  high-frequency tail, which the drag filters anyway). ``V`` is the mission's cruise
  speed (frozen turbulence swept past the vehicle at its airspeed). Exactly
  discretised on the physics step, so the statistics do not depend on the rate.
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
from scipy.signal import lfilter

FT_TO_M = 0.3048  # exact (international foot)

# Low-altitude turbulence of MIL-F-8785C (section 3.7.2.3, altitudes below 1000 ft),
# in the standard's units: h and L in feet. sigma_w = 0.1 W20 (W20: the wind at 20 ft),
# sigma_u / sigma_w = 1 / (0.177 + 0.000823 h)^0.4, L_u = h / (0.177 + 0.000823 h)^1.2,
# L_w = h. Valid from 10 ft up; below it the 10 ft values are used.
_MIL_A = 0.177
_MIL_B_PER_FT = 0.000823
_MIL_SIGMA_W_PER_W20 = 0.1
_MIL_MIN_H_FT = 10.0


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
    """Dryden-like turbulence (see the module docstring).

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


@dataclass(frozen=True)
class WindConfig:
    """The wind of a scenario.

    Attributes:
        mean_enu_m_s: constant mean wind, ENU, m/s, (3,); default still air.
        turbulence: Dryden-like turbulence, or None for none.
        gusts: discrete gusts.
        airspeed_ref_m_s: the speed V that sweeps the turbulence past the vehicle
            (correlation time L / V), m/s; the mission's cruise speed.
    """

    mean_enu_m_s: NDArray = field(default_factory=lambda: np.zeros(3))
    turbulence: Turbulence | None = None
    gusts: tuple[Gust, ...] = ()
    airspeed_ref_m_s: float = 5.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean_enu_m_s", _vector3(self.mean_enu_m_s, "WindConfig.mean_enu_m_s"))
        object.__setattr__(self, "gusts", tuple(self.gusts))
        _check(self, "airspeed_ref_m_s", positive=True)

    @property
    def turbulent(self) -> bool:
        """Whether there is turbulence (of a deviation above 0)."""
        t = self.turbulence
        return t is not None and (t.sigma_h_m_s > 0.0 or t.sigma_v_m_s > 0.0)

    @property
    def still(self) -> bool:
        """Whether there is no wind at all (the vehicle is then stepped in still air)."""
        return not (np.any(self.mean_enu_m_s != 0.0) or self.turbulent or self.gusts)


class WindModel:
    """The wind along the simulated time, one sample per physics step (:meth:`fill`).

    Args:
        config: the wind.
        rng: the generator of the turbulence.
        timestep_s: physics timestep, s.
    """

    def __init__(self, config: WindConfig, rng: np.random.Generator, timestep_s: float) -> None:
        self.config = config
        self._rng = rng
        self._turbulent = config.turbulent
        if self._turbulent:
            t = config.turbulence
            sigma = np.array([t.sigma_h_m_s, t.sigma_h_m_s, t.sigma_v_m_s])
            tau = np.array([t.length_h_m, t.length_h_m, t.length_v_m]) / config.airspeed_ref_m_s
            self._phi = np.exp(-timestep_s / tau)
            self._drive = sigma * np.sqrt(1.0 - self._phi**2)
            # Stationary from the start, as the GPS error of sim.plant.sensors is.
            self._gust_state = sigma * rng.standard_normal(3)
        self.still = config.still

    def fill(self, time_s: float, timestep_s: float, out: NDArray) -> None:
        """The air velocity during each of the ``len(out)`` physics steps from ``time_s``
        (the clock advanced by ``timestep_s`` per step, as MuJoCo advances it), into the
        rows of ``out`` (ENU, m/s, (n, 3); zeros in still air): the mean wind, the
        turbulence's recursion ``x_k = phi x_(k-1) + drive w_k`` run per axis by
        ``scipy.signal.lfilter`` (whose direct form computes exactly that sum) on the
        generator's next ``n x 3`` draws, and the gusts. The flight loop draws the wind
        ahead this way, a block of steps per call; blocks of any size give the same
        numbers as steps one by one (the generator's stream does not depend on how it is
        split)."""
        n = out.shape[0]
        if self.still:
            out[:] = 0.0
            return
        out[:] = self.config.mean_enu_m_s
        if self._turbulent:
            drive = self._drive * self._rng.standard_normal((n, 3))
            gust = np.empty((n, 3))
            for axis in range(3):
                phi = self._phi[axis]
                gust[:, axis], _ = lfilter([1.0], [1.0, -phi], drive[:, axis], zi=[phi * self._gust_state[axis]])
            self._gust_state = gust[-1].copy()
            out += gust
        if self.config.gusts:
            t = time_s
            for k in range(n):
                for g in self.config.gusts:
                    v = g.velocity(t)
                    if v is not None:
                        out[k] += v
                t = t + timestep_s
