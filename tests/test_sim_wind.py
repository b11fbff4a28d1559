"""Wind (sim/plant/wind.py): direction convention, the 1-cos gust, the MIL-F-8785C values, the rows
drawn ahead and the seed. The turbulence's spectra: tests/test_sim_turbulence.py."""

import math

import numpy as np
import pytest

from sim.plant.wind import (FT_TO_M, ROW_WIDTH, Gust, Turbulence, WindConfig, WindModel, horizontal_wind_enu,
                            mil_f_8785c_low_altitude)


def _at(model: WindModel, time_s: float) -> np.ndarray:
    """The model's air velocity during the one physics step from ``time_s`` for a vehicle at
    rest, ENU, m/s, (3,)."""
    return model.along(time_s, np.zeros((1, 3)))[0]


@pytest.mark.parametrize(
    "from_deg, expected",
    [(270.0, [8.0, 0.0, 0.0]), (0.0, [0.0, -8.0, 0.0]), (90.0, [-8.0, 0.0, 0.0]), (180.0, [0.0, 8.0, 0.0])],
)
def test_a_wind_blows_away_from_the_direction_it_comes_from(from_deg, expected):
    assert np.allclose(horizontal_wind_enu(8.0, from_deg), expected, atol=1e-12)


def test_the_1_cos_gust_rises_to_its_peak_at_mid_duration_and_back_to_zero():
    g = Gust(start_s=10.0, duration_s=4.0, peak_enu_m_s=[4.0, 0.0, -2.0])
    assert g.velocity(9.99) is None and g.velocity(14.01) is None
    assert np.allclose(g.velocity(10.0), 0.0) and np.allclose(g.velocity(14.0), 0.0, atol=1e-12)
    assert np.allclose(g.velocity(12.0), [4.0, 0.0, -2.0])
    assert np.allclose(g.velocity(11.0), [2.0, 0.0, -1.0])  # half way up: 1/2 (1 - cos(pi/2))


def test_still_air_is_flagged_so_the_vehicle_takes_its_fast_path_and_fills_zeros():
    model = WindModel(WindConfig(), np.random.default_rng(0), 0.002)
    block = np.ones((4, ROW_WIDTH))
    model.fill(5.0, 0.002, block)
    assert model.still and not block.any()


def test_mean_wind_plus_gust():
    cfg = WindConfig(mean_enu_m_s=[8.0, 0.0, 0.0], gusts=(Gust(1.0, 2.0, [0.0, 3.0, 0.0]),))
    model = WindModel(cfg, np.random.default_rng(0), 0.002)
    assert not model.still
    assert np.allclose(_at(model, 0.5), [8.0, 0.0, 0.0])
    assert np.allclose(_at(model, 2.0), [8.0, 3.0, 0.0])


def test_mil_f_8785c_low_altitude_values_at_30_m_for_an_8_m_s_wind():
    sigma_h, sigma_v, length_h, length_v = mil_f_8785c_low_altitude(30.0, 8.0)
    h_ft = 30.0 / FT_TO_M  # 98.4 ft
    k = 0.177 + 0.000823 * h_ft  # 0.258
    assert sigma_v == pytest.approx(0.8)  # 0.1 W20
    assert sigma_h == pytest.approx(0.8 / k**0.4) and sigma_h == pytest.approx(1.376, abs=0.002)
    assert length_h == pytest.approx(152.4, abs=0.3)  # 500 ft
    assert length_v == pytest.approx(30.0)


def test_the_same_seed_gives_the_same_wind():
    turb = Turbulence(1.0, 0.5, 100.0, 20.0)
    a = WindModel(WindConfig(turbulence=turb), np.random.default_rng(7), 0.002)
    b = WindModel(WindConfig(turbulence=turb), np.random.default_rng(7), 0.002)
    assert all(np.array_equal(_at(a, k * 0.002), _at(b, k * 0.002)) for k in range(5000))


def test_fill_draws_ahead_what_one_step_at_a_time_gives() -> None:
    """The flight loop draws the wind's rows ahead in blocks (WindModel.fill) and shapes the
    turbulence step by step at the airspeed of each step: blocks of any size give the same
    numbers, bit for bit, as one step at a time, through two overlapping gusts and an
    airspeed that changes every step: the filters' state and the generator's carry over
    from call to call."""
    config = WindConfig(mean_enu_m_s=horizontal_wind_enu(6.0, 200.0),
                        turbulence=Turbulence(sigma_h_m_s=1.0, sigma_v_m_s=0.5, length_h_m=200.0, length_v_m=50.0),
                        gusts=(Gust(0.3, 0.5, np.array([-4.0, 0.0, 1.0])), Gust(0.5, 0.2, np.array([1.0, 2.0, 0.0]))))
    dt = 0.002
    n = 10000
    vel = np.random.default_rng(5).normal(0.0, 6.0, (n, 3))
    stepped, ahead = (WindModel(config, np.random.default_rng(3), dt) for _ in range(2))
    expected, t = [], 0.0
    for k in range(n):
        expected.append(stepped.along(t, vel[k:k + 1])[0])
        t = t + dt
    got, t, k = [], 0.0, 0
    for m in (1, 255, 256, 3000, 4096, 2392):
        got.append(ahead.along(t, vel[k:k + m]))
        k += m
        for _ in range(m):
            t = t + dt
    np.testing.assert_array_equal(np.vstack(got), np.array(expected))
    assert not np.array_equal(np.vstack(got)[:, 2], np.zeros(n))  # the turbulence is in it
