"""The energy figure (sim/plant/energy.py) against momentum theory, computed here from the model.

Actuator-disk momentum theory (Leishman, *Principles of Helicopter Aerodynamics*, ch. 2):
a rotor of disk area ``A`` in air of density ``rho`` producing thrust ``T`` in hover
accelerates the air through it to the induced velocity ``v_i = sqrt(T / (2 rho A))``
and needs the induced power ``P_i = T v_i``.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sim.plant.energy import induced_power_sum, rotor_disk_area_m2
from sim.flight import FlightOptions, fly
from sim.navigation.plan import plan_flight
from sim.scenario import load_sim_scenario
from sim.plant.vehicle import Vehicle, load_model

REPO_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
INCH_M = 0.0254  # exact by definition
PROPELLER_DIAMETER_IN = 10.0  # the model's 10 x 4.5 in propellers (models/quad.xml)


def _propeller_radii_m(model: mujoco.MjModel) -> list[float]:
    """The radius of each rotor disk, the model's propeller cylinders prop0..prop3, m."""
    radii = []
    for i in range(4):
        geom = model.geom(f"prop{i}")
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_CYLINDER
        radii.append(float(geom.size[0]))
    return radii


def _momentum_theory_power_w(thrusts_n, rho: float, area_m2: float) -> float:
    """Sum over rotors of T v_i with v_i = sqrt(T / (2 rho A)); a rotor's negative thrust
    (not producible: the motors do not reverse) counts as none."""
    total = 0.0
    for t in thrusts_n:
        t = max(float(t), 0.0)
        total += t * math.sqrt(t / (2.0 * rho * area_m2))
    return total


def test_the_rotor_disk_is_the_models_10_inch_propeller():
    model = load_model()
    radii = _propeller_radii_m(model)
    assert radii == [radii[0]] * 4  # four alike
    assert radii[0] == pytest.approx(PROPELLER_DIAMETER_IN * INCH_M / 2.0, rel=1e-12)  # 0.127 m
    assert rotor_disk_area_m2(model) == pytest.approx(math.pi * radii[0] ** 2, rel=1e-15)  # 0.0507 m^2


def _induced_power_w(thrust_n, rho: float, area_m2: float) -> float:
    """The module's kernel (float64 arrays only) on any sequence of thrusts, N."""
    return induced_power_sum(np.asarray(thrust_n, dtype=float), rho, area_m2)


def test_the_induced_power_is_momentum_theorys():
    model = load_model()
    params = Vehicle(model).params
    rho = params.air_density_kg_m3
    area = math.pi * _propeller_radii_m(model)[0] ** 2
    # Hover: each rotor carries a quarter of the weight; 80.1 W for this 1.5 kg vehicle.
    hover = params.mass_kg * params.gravity_m_s2 / 4.0
    v_i = math.sqrt(hover / (2.0 * rho * area))  # 5.44 m/s
    assert _induced_power_w(np.full(4, hover), rho, area) == pytest.approx(4.0 * hover * v_i, rel=1e-14)
    # Unequal thrusts, one of them negative.
    rng = np.random.default_rng(5)
    for thrusts in ([3.0, 0.0, -1.0, 7.5], *rng.uniform(-2.0, 8.0, (20, 4))):
        expected = _momentum_theory_power_w(thrusts, rho, area)
        assert _induced_power_w(thrusts, rho, area) == pytest.approx(expected, rel=1e-14)
    # The T^1.5 law: doubling every thrust multiplies the power by 2^1.5.
    assert _induced_power_w(np.full(4, 2.0 * hover), rho, area) == pytest.approx(
        2.0**1.5 * _induced_power_w(np.full(4, hover), rho, area), rel=1e-14)
    # And the density and the area enter as 1 / sqrt(rho A).
    assert _induced_power_w(np.full(4, hover), 4.0 * rho, area) == pytest.approx(
        0.5 * _induced_power_w(np.full(4, hover), rho, area), rel=1e-14)


def test_a_short_flights_energy_is_about_hover_power_times_its_duration():
    """A 20 m hop at 5 m flies at about the weight's thrust: its mean induced power
    (energy over mission time) is the hover figure of momentum theory within 2 % below
    (the spool-up and the landing's descent, under the weight) and 5 % above (climbs,
    accelerations, the tilt against drag). Measured on truth: 1.1 % above."""
    sim = load_sim_scenario(REPO_SCENARIOS / "short_hop.yaml")
    summary = fly(sim, plan_flight(sim), FlightOptions(truth=True))
    assert summary.status.value == "completed"
    model = load_model()
    params = Vehicle(model).params
    hover = params.mass_kg * params.gravity_m_s2 / 4.0
    area = math.pi * _propeller_radii_m(model)[0] ** 2
    hover_power_w = _momentum_theory_power_w([hover] * 4, params.air_density_kg_m3, area)
    assert summary.mean_power_w == pytest.approx(summary.energy_j / summary.mission_time_s, rel=1e-12)
    assert 0.98 * hover_power_w < summary.mean_power_w < 1.05 * hover_power_w
