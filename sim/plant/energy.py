"""The flight's energy figure: ideal induced power of the rotors (momentum theory).

A rotor of disk area ``A`` producing thrust ``T`` in air of density ``rho`` needs at
least the induced power of actuator-disk momentum theory in hover (Leishman,
*Principles of Helicopter Aerodynamics*, chapter 2):

    P_i = T^(3/2) / sqrt(2 rho A)

The figure reported is ``E = integral of sum_i P_i dt`` over the mission (arming to
landing), from the rotors' actual (lagged) thrusts. It is a lower bound of the shaft
energy: profile power, the figure of merit (0.6-0.75 for small propellers: shaft power
1.3-1.7x this), climb and forward-flight corrections are left out, as are motor, ESC
and battery losses. It compares flights of the same vehicle (routes, wind, gains), which
is what it is for. The disk area comes from the model's propeller geoms.
"""

from __future__ import annotations

import math

from core.jit import njit_cached

PROPELLER_GEOM = "prop0"  # a rotor disk of models/quad.xml; all four are alike


def rotor_disk_area_m2(model) -> float:
    """Disk area of one rotor, m^2, from the radius of the model's propeller cylinder
    (``model``: a ``mujoco.MjModel``)."""
    try:
        radius = float(model.geom(PROPELLER_GEOM).size[0])
    except KeyError:
        raise ValueError(f"the model has no geom named {PROPELLER_GEOM!r}") from None
    return math.pi * radius * radius


@njit_cached()
def induced_power_sum(thrust_n, air_density_kg_m3, disk_area_m2):
    """Ideal induced power of all rotors, W (``thrust_n``: float64 (n,), N; negative
    thrusts count as 0; air density kg/m^3; one rotor's disk area m^2)."""
    total = 0.0
    for i in range(thrust_n.shape[0]):
        t = thrust_n[i]
        t = t if t > 0.0 else 0.0
        total += t * math.sqrt(t)
    return total / math.sqrt(2.0 * air_density_kg_m3 * disk_area_m2)
