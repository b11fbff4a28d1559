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

import mujoco
import numpy as np
from numpy.typing import NDArray

PROPELLER_GEOM = "prop0"  # a rotor disk of models/quad.xml; all four are alike


def rotor_disk_area_m2(model: mujoco.MjModel) -> float:
    """Disk area of one rotor, m^2, from the radius of the model's propeller cylinder."""
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, PROPELLER_GEOM)
    if g < 0:
        raise ValueError(f"the model has no geom named {PROPELLER_GEOM!r}")
    radius = float(model.geom_size[g, 0])
    return math.pi * radius * radius


def induced_power_w(thrust_n: NDArray, air_density_kg_m3: float, disk_area_m2: float) -> float:
    """Ideal induced power of all rotors, W.

    Args:
        thrust_n: rotor thrusts, N, (n,); negative values count as 0.
        air_density_kg_m3: air density, kg/m^3.
        disk_area_m2: disk area of one rotor, m^2.
    """
    # On Python floats (called at the navigator's rate; numpy's calls on four numbers cost
    # ten times the arithmetic): the same sum, left to right, as numpy's on this size.
    total = 0.0
    for thrust in np.asarray(thrust_n, dtype=float).tolist():
        t = thrust if thrust > 0.0 else 0.0
        total += t * math.sqrt(t)
    return total / math.sqrt(2.0 * air_density_kg_m3 * disk_area_m2)
