"""Trapezoidal straight legs: limits respected, ends reached, kinematics consistent."""

import numpy as np
import pytest

from sim.navigation.trajectory import LEG_DTYPE, REF_ACC, REF_POS, REF_VEL, leg_init, leg_sample


def _leg(start, end, speed_max_m_s, accel_max_m_s2):
    leg = np.zeros(1, LEG_DTYPE).view(np.recarray)[0]
    leg_init(leg, np.array(start, dtype=float), np.array(end, dtype=float), float(speed_max_m_s),
             float(accel_max_m_s2))
    return leg


def _sample(leg, t_s):
    ref = np.zeros((3, 3))
    leg_sample(leg, float(t_s), ref)
    return ref


def _samples(leg, dt=1e-3):
    t = np.arange(0.0, leg.duration_s + dt, dt)
    refs = np.array([_sample(leg, ti) for ti in t])
    return t, refs[:, REF_POS], refs[:, REF_VEL], refs[:, REF_ACC]


def test_long_leg_is_a_trapezoid_that_reaches_the_speed_limit():
    leg = _leg([0, 0, 20], [300, 400, 20], speed_max_m_s=10.0, accel_max_m_s2=2.0)
    # 500 m at 10 m/s plus the 5 s lost accelerating and braking at 2 m/s^2: L/v + v/a.
    assert leg.duration_s == pytest.approx(500 / 10 + 10 / 2, rel=1e-12)
    t, p, v, a = _samples(leg)
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() == pytest.approx(10.0, rel=1e-12)
    assert np.linalg.norm(a, axis=1).max() <= 2.0 + 1e-12
    assert np.allclose(p[0], [0, 0, 20]) and np.allclose(p[-1], [300, 400, 20])
    # Velocity integrates to position (trapezoidal rule, 1 ms steps): within 1 mm.
    integrated = p[0] + np.concatenate([[np.zeros(3)], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    assert np.max(np.abs(integrated - p)) < 1e-3


def test_short_leg_is_a_triangle():
    leg = _leg([0, 0, 0], [0, 0, 4], speed_max_m_s=10.0, accel_max_m_s2=2.0)
    assert leg.duration_s == pytest.approx(2 * np.sqrt(4 / 2), rel=1e-12)
    _, _, v, _ = _samples(leg)
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(np.sqrt(4 * 2), rel=1e-3)


def test_outside_the_leg_the_reference_holds_still():
    leg = _leg([1, 2, 3], [4, 6, 3], 5.0, 1.0)
    before, after = _sample(leg, -1.0), _sample(leg, leg.duration_s + 10.0)
    assert np.allclose(before[REF_POS], [1, 2, 3]) and np.allclose(before[REF_VEL], 0)
    assert np.allclose(after[REF_POS], [4, 6, 3]) and np.allclose(after[REF_VEL], 0)
    assert np.allclose(after[REF_ACC], 0)


def test_zero_length_leg_is_a_hold():
    leg = _leg([1, 1, 1], [1, 1, 1], 5.0, 1.0)
    assert leg.duration_s == 0.0
    ref = _sample(leg, 0.3)
    assert np.allclose(ref[REF_POS], 1.0) and np.allclose(ref[REF_VEL:], 0.0)
