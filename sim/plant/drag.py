"""The body's aerodynamic drag: quadratic on the air-relative velocity, per body axis.

``F_body_i = -1/2 rho CdA_i |v_air| v_air_body_i``: per-axis areas (``CdA`` from the
model, :attr:`sim.plant.vehicle.VehicleParams.drag_cda_body_m2`), a common speed. One numba
function, which :meth:`sim.plant.vehicle.Vehicle.step` and the flight loop call alike.
"""

from __future__ import annotations

import math

from core.jit import njit_cached


@njit_cached()
def drag_force_enu(vx, vy, vz, xmat, cda_x, cda_y, cda_z, rho_kg_m3, out):
    """Drag of the air velocity ``(vx, vy, vz)`` (ENU, m/s: ground velocity minus wind)
    into ``out`` (ENU, N, (3,)), for the attitude ``xmat`` (``R_world_body`` row by row,
    MuJoCo's ``xmat``, (9,)), the drag areas along body x, y, z (m^2) and the air density
    (kg/m^3). Each sum left to right."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = (xmat[0], xmat[1], xmat[2], xmat[3], xmat[4], xmat[5], xmat[6],
                                                    xmat[7], xmat[8])
    bx = r00 * vx + r10 * vy + r20 * vz  # v_body = R^T v_air
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    k = -0.5 * rho_kg_m3 * math.sqrt(bx * bx + by * by + bz * bz)
    fx, fy, fz = k * cda_x * bx, k * cda_y * by, k * cda_z * bz
    out[0] = r00 * fx + r01 * fy + r02 * fz
    out[1] = r10 * fx + r11 * fy + r12 * fz
    out[2] = r20 * fx + r21 * fy + r22 * fz
