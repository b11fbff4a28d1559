"""Trapezoidal straight legs: limits respected, ends reached, kinematics consistent."""

import numpy as np
import pytest

from sim.navigation.trajectory import Reference, TrapezoidalLeg


def _samples(leg, dt=1e-3):
    t = np.arange(0.0, leg.duration_s + dt, dt)
    refs = [leg.sample(ti) for ti in t]
    return t, np.array([r.pos_enu_m for r in refs]), np.array([r.vel_enu_m_s for r in refs]), np.array(
        [r.acc_enu_m_s2 for r in refs]
    )


def test_long_leg_is_a_trapezoid_that_reaches_the_speed_limit():
    leg = TrapezoidalLeg([0, 0, 20], [300, 400, 20], speed_max_m_s=10.0, accel_max_m_s2=2.0)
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
    leg = TrapezoidalLeg([0, 0, 0], [0, 0, 4], speed_max_m_s=10.0, accel_max_m_s2=2.0)
    assert leg.duration_s == pytest.approx(2 * np.sqrt(4 / 2), rel=1e-12)
    _, _, v, _ = _samples(leg)
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(np.sqrt(4 * 2), rel=1e-3)


def test_outside_the_leg_the_reference_holds_still():
    leg = TrapezoidalLeg([1, 2, 3], [4, 6, 3], 5.0, 1.0)
    before, after = leg.sample(-1.0), leg.sample(leg.duration_s + 10.0)
    assert np.allclose(before.pos_enu_m, [1, 2, 3]) and np.allclose(before.vel_enu_m_s, 0)
    assert np.allclose(after.pos_enu_m, [4, 6, 3]) and np.allclose(after.vel_enu_m_s, 0)
    assert np.allclose(after.acc_enu_m_s2, 0)


def test_zero_length_leg_is_a_hold():
    leg = TrapezoidalLeg([1, 1, 1], [1, 1, 1], 5.0, 1.0)
    assert leg.duration_s == 0.0
    ref = leg.sample(0.3)
    assert isinstance(ref, Reference) and np.allclose(ref.pos_enu_m, 1.0)


def test_limits_must_be_positive():
    with pytest.raises(ValueError):
        TrapezoidalLeg([0, 0, 0], [1, 0, 0], 0.0, 1.0)
