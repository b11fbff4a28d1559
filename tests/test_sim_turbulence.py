"""The turbulence of sim/plant/wind.py against MIL-F-8785C's Dryden forms (section 3.7.2).

Long sequences sampled at a fixed airspeed are compared with the standard's formulas:
their Welch spectra with the Dryden spectra (folded at the sampling rate, as a sampled
continuous process's are), their deviations with the sigmas, their autocorrelations at
one correlation time ``L / V`` with the Dryden correlation functions. At two airspeeds,
8 and 16 m/s (the Kaifeng cruise's ground speed in still air, and its airspeed into the
8 m/s wind: the vehicle then flies north, into a wind from the north, so ``u`` is the
north component); and at the floor, for a vehicle drifting with the mean wind.

Every tolerance is a number of standard errors of its estimator, computed from the
standard's own correlation functions (Bartlett's formulas; the Welch average's
variance from the window), never from the sampled values. The filters are discretised
exactly, so a coarse sampling step (1 s, 10 s at the floor) gives the continuous
process's samples and keeps the test fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import get_window, welch

from sim.plant.wind import Turbulence, WindConfig, WindModel, horizontal_wind_enu, mil_f_8785c_low_altitude

# MIL-F-8785C's low-altitude values at 30 m for an 8 m/s wind at 20 ft (the Kaifeng
# scenario's): sigma_u = sigma_v 1.375 m/s, sigma_w 0.8 m/s, L_u = L_v 152 m, L_w 30 m.
SIGMA_H, SIGMA_V, LENGTH_H, LENGTH_V = mil_f_8785c_low_altitude(30.0, 8.0)
TURBULENCE = Turbulence(SIGMA_H, SIGMA_V, LENGTH_H, LENGTH_V)
DT_S = 1.0
N_STEPS = 2**17
NPERSEG = 512
# Standard errors allowed. At 4, each check fails by chance with probability 6e-5; the
# ~180 checks of this file together about 1 % (the seeds are fixed: the test is
# deterministic, this is the chance that a correct model's seeds had failed it).
N_SE = 4.0


def dryden_psd(kind: str, omega, sigma: float, length: float, airspeed: float):
    """MIL-F-8785C's Dryden spectra, one-sided in rad/s (each integrates to sigma^2 over
    0 <= omega < inf): ``kind`` "u" the longitudinal, "v" the lateral and vertical form."""
    x = length * np.asarray(omega) / airspeed
    if kind == "u":
        return sigma**2 * 2.0 * length / (math.pi * airspeed) / (1.0 + x * x)
    return sigma**2 * length / (math.pi * airspeed) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def dryden_correlation(kind: str, tau, length: float, airspeed: float):
    """The correlation functions of the same spectra (their Fourier cosine transforms,
    as tabulated with the Dryden forms): u ``exp(-tau V / L)``, v and w
    ``(1 - tau V / (2 L)) exp(-tau V / L)``."""
    xi = np.abs(np.asarray(tau, dtype=float)) * airspeed / length
    return np.exp(-xi) if kind == "u" else (1.0 - 0.5 * xi) * np.exp(-xi)


def sampled_psd_hz(kind, f_hz, sigma, length, airspeed, dt_s, folds=2000):
    """The one-sided spectrum in Hz of the continuous process sampled every ``dt_s``: the
    Dryden spectrum folded at the sampling rate, ``2 pi sum_|k|<=folds Phi(|omega + 2 pi k / dt|)``
    (the terms fall as 1 / k^2: the tail left off is under 1e-4 of the value here, against
    20,000 folds)."""
    k = np.arange(-folds, folds + 1)[:, None]
    omega = np.abs(2.0 * math.pi * (np.asarray(f_hz)[None, :] + k / dt_s))
    return 2.0 * math.pi * dryden_psd(kind, omega, sigma, length, airspeed).sum(axis=0)


def _sample(vel_enu, mean_enu=(0.0, 0.0, 0.0), dt_s=DT_S, n=N_STEPS, seed=11):
    model = WindModel(WindConfig(mean_enu_m_s=mean_enu, turbulence=TURBULENCE), np.random.default_rng(seed), dt_s)
    wind = model.along(0.0, np.tile(np.asarray(vel_enu, dtype=float), (n, 1)))
    return wind - np.asarray(mean_enu), model


# (airspeed, ground velocity, mean wind, which ENU axis is u, which v, seed).
CASES = {
    "8 m/s east in still air": (8.0, (8.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0, 1, 11),
    "8 m/s north into an 8 m/s northerly": (16.0, (0.0, 8.0, 0.0), tuple(horizontal_wind_enu(8.0, 0.0)), 1, 0, 12),
}


@pytest.fixture(scope="module", params=list(CASES))
def flown(request):
    airspeed, vel, mean, iu, iv, seed = CASES[request.param]
    turbulence, model = _sample(vel, mean, seed=seed)
    components = {"u": (turbulence[:, iu], SIGMA_H, LENGTH_H, "u"), "v": (turbulence[:, iv], SIGMA_H, LENGTH_H, "v"),
                  "w": (turbulence[:, 2], SIGMA_V, LENGTH_V, "v")}
    return airspeed, components, model


def _band_se(n_segments: int, bins: int) -> float:
    """Relative standard error of the mean of ``bins`` adjacent bins of a Welch average
    of ``n_segments`` non-overlapping Hann-windowed periodograms: each bin of a segment's
    periodogram is exponentially distributed (relative variance 1); two bins ``m`` apart
    correlate as ``|sum w^2 exp(-2 pi i m n / N)|^2 / (sum w^2)^2`` (4/9 and 1/36 for
    Hann); segments are independent."""
    w2 = get_window("hann", NPERSEG) ** 2
    rho = np.abs(np.fft.fft(w2)) ** 2 / w2.sum() ** 2
    var = sum((bins - abs(m)) * rho[abs(m)] for m in range(-bins + 1, bins))
    return math.sqrt(var / n_segments) / bins


def test_the_welch_spectra_are_dryden_s_at_the_airspeed(flown):
    """Bands of 8 bins from 2 f_bin to 0.9 Nyquist (28 bands), each band's mean against
    the folded Dryden spectrum's mean at the same bins, within 4 standard errors (4 x
    3.0 % = 12 %). Measured: at most 2.8 standard errors off (|ratio - 1| <= 8.4 %).
    Mutations fail it: a first-order lateral form (2x Dryden's power below the corner,
    0.68x above) is 12 standard errors off, the sweep at the 8 m/s ground speed instead
    of the 16 m/s airspeed (the corner 2x too low) 18."""
    airspeed, components, _ = flown
    n_segments = N_STEPS // NPERSEG
    se = _band_se(n_segments, 8)
    for name, (series, sigma, length, kind) in components.items():
        # No detrending: the turbulence has a zero mean by construction (the mean wind is taken off).
        f, p = welch(series, fs=1.0 / DT_S, window="hann", nperseg=NPERSEG, noverlap=0, detrend=False)
        expected = sampled_psd_hz(kind, f, sigma, length, airspeed, DT_S)
        for start in range(2, int(0.9 * len(f)) - 8, 8):
            band = slice(start, start + 8)
            ratio = p[band].mean() / expected[band].mean()
            assert ratio == pytest.approx(1.0, abs=N_SE * se), (name, f[start], ratio, se)


def _sample_variance_se(rho) -> float:
    """Relative standard error of a sample standard deviation of ``n`` samples of a
    Gaussian process of autocorrelation ``rho`` (lags 0 to many correlation times):
    ``Var(s^2) / sigma^4 = 2 / n sum_k rho_k^2``, and ``s`` has half its relative error."""
    return 0.5 * math.sqrt(2.0 / N_STEPS * (1.0 + 2.0 * np.sum(rho[1:] ** 2)))


def _autocorrelation_se(rho, lag: int) -> float:
    """Bartlett's standard error of the sample autocorrelation at ``lag`` of ``N_STEPS``
    samples, ``Var r_k = 1/n sum_j (rho_(j+k) + rho_(j-k) - 2 rho_j rho_k)^2``."""
    j = np.arange(-(len(rho) - 1), len(rho))
    r = rho[np.abs(j)]
    shifted_up = np.where(np.abs(j + lag) < len(rho), rho[np.minimum(np.abs(j + lag), len(rho) - 1)], 0.0)
    shifted_down = np.where(np.abs(j - lag) < len(rho), rho[np.minimum(np.abs(j - lag), len(rho) - 1)], 0.0)
    return math.sqrt(np.sum((shifted_up + shifted_down - 2.0 * r * rho[lag]) ** 2) / N_STEPS)


def _autocorrelation(x, lag: int) -> float:
    return float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))  # zero mean by construction


def test_the_deviations_are_the_sigmas_and_the_correlation_time_is_l_over_v(flown):
    """Each component's deviation against its sigma, and its autocorrelation at the lag
    nearest one correlation time ``L / V`` against the Dryden correlation there, within
    4 standard errors (0.9-3.4 % of sigma; 0.017-0.052 of the correlation). Measured:
    the deviations 0.3-1.1 % off (at most 1.9 standard errors), the correlations within
    0.8 standard errors."""
    airspeed, components, _ = flown
    for name, (series, sigma, length, kind) in components.items():
        rho = dryden_correlation(kind, np.arange(int(60 * length / airspeed / DT_S)) * DT_S, length, airspeed)
        assert series.std() == pytest.approx(sigma, rel=N_SE * _sample_variance_se(rho)), name
        lag = round(length / airspeed / DT_S)
        assert _autocorrelation(series, lag) == pytest.approx(rho[lag], abs=N_SE * _autocorrelation_se(rho, lag)), name


def test_the_sweep_speed_is_the_airspeed(flown):
    """The record's sweep speed is the speed relative to the mean wind (16 m/s into the
    wind at 8 m/s over the ground), above the floor."""
    airspeed, _, model = flown
    assert model.record[0].airspeed_m_s == pytest.approx(airspeed, rel=1e-12)


def test_a_vehicle_drifting_with_the_wind_sees_it_swept_at_the_floor():
    """Drifting with the mean wind (zero airspeed), the field is swept at the floor, the
    largest intensity (sigma_u = 1.375 m/s): correlation times of 111 s (u, v) and 22 s
    (w), checked as above on 20,000 samples 10 s apart (within 4 standard errors of the
    correlation, 0.04-0.10; measured within 2.2)."""
    n, dt = 20_000, 10.0
    mean = horizontal_wind_enu(8.0, 270.0)
    turbulence, model = _sample(mean, mean, dt_s=dt, n=n, seed=4)
    floor = max(SIGMA_H, SIGMA_V)
    assert model.record[0].airspeed_m_s == floor
    # With no airspeed the u axis stays where it started, along the mean wind (east).
    for series, length, kind in ((turbulence[:, 0], LENGTH_H, "u"), (turbulence[:, 1], LENGTH_H, "v"),
                                 (turbulence[:, 2], LENGTH_V, "v")):
        rho = dryden_correlation(kind, np.arange(int(60 * length / floor / dt)) * dt, length, floor)
        lag = round(length / floor / dt)
        se = math.sqrt(N_STEPS / n) * _autocorrelation_se(rho, lag)  # Bartlett's 1 / n, with this n
        assert _autocorrelation(series, lag) == pytest.approx(rho[lag], abs=N_SE * se)


def test_the_deviation_holds_when_the_airspeed_changes():
    """Written in the distance flown through the air, the filters keep their variance
    when the airspeed changes: blocks of 500 s alternately at 8 and 16 m/s (and a step
    from one to the other every block) keep the sigmas, within 4 standard errors of the
    slower case's (the larger: conservative)."""
    n, block = N_STEPS, 500
    speeds = np.where((np.arange(n) // block) % 2 == 0, 8.0, 16.0)
    vel = np.zeros((n, 3))
    vel[:, 0] = speeds
    model = WindModel(WindConfig(turbulence=TURBULENCE), np.random.default_rng(8), DT_S)
    turbulence = model.along(0.0, vel)
    for series, sigma, length, kind in ((turbulence[:, 0], SIGMA_H, LENGTH_H, "u"),
                                        (turbulence[:, 1], SIGMA_H, LENGTH_H, "v"),
                                        (turbulence[:, 2], SIGMA_V, LENGTH_V, "v")):
        rho = dryden_correlation(kind, np.arange(int(60 * length / 8.0 / DT_S)) * DT_S, length, 8.0)
        assert series.std() == pytest.approx(sigma, rel=N_SE * _sample_variance_se(rho))
