"""Geodetic coordinates in CGCS2000: Earth-centred Cartesian and local East-North-Up.

Frames and units
----------------
* Geodetic: longitude and latitude in degrees, ellipsoidal height in metres, on the
  CGCS2000 ellipsoid (EPSG:4480, the 3-D geographic CRS). CGCS2000 and WGS 84 agree to
  centimetres, so GPS fixes may be used directly.
* ECEF: Earth-centred, Earth-fixed Cartesian X, Y, Z in metres (EPSG:4479).
* ENU: a local tangent frame at a reference point, x east, y north, z up, metres.

Everything here is vectorised: scalars, arrays or broadcastable mixtures go in, arrays
of the broadcast shape come out. The pyproj transformers are built once per process
(module level) or once per :class:`LocalENU` instance.

The paper's equation (1) is also provided twice: corrected
(:func:`geodetic_to_ecef_closed_form`, which agrees with pyproj) and exactly as printed
(:func:`geodetic_to_ecef_paper_eq1_as_printed`, with the paper's ``e`` where ``e^2`` is
meant), for reproducing the paper's coordinate table.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np
import pyproj
from numpy.typing import ArrayLike, NDArray

# CGCS2000 ellipsoid (China Geodetic Coordinate System 2000). Source: the CGCS2000
# definition (State Bureau of Surveying and Mapping announcement, 2008), as carried
# by the EPSG registry for ellipsoid EPSG:1024: a = 6378137 m, 1/f = 298.257222101.
CGCS2000_A_M = 6378137.0
CGCS2000_INV_F = 298.257222101
CGCS2000_F = 1.0 / CGCS2000_INV_F
CGCS2000_B_M = CGCS2000_A_M * (1.0 - CGCS2000_F)  # 6356752.314140356 m
CGCS2000_E2 = CGCS2000_F * (2.0 - CGCS2000_F)  # first eccentricity squared, 0.00669438...

# The paper's printed constants: a = 6378.137 km, b = 6356.7523141 km, and the first
# eccentricity e = 0.081819191042811 (dimensionless).
PAPER_A_M = 6378137.0
PAPER_B_M = 6356752.3141
PAPER_E = 0.081819191042811

EPSG_CGCS2000_GEOGRAPHIC_3D = "EPSG:4480"
EPSG_CGCS2000_GEOCENTRIC = "EPSG:4479"


@cache
def _geodetic_ecef_transformer() -> pyproj.Transformer:
    # always_xy: longitude first. Without it EPSG:4480 is latitude-first and a
    # longitude-first call silently returns inf.
    return pyproj.Transformer.from_crs(
        EPSG_CGCS2000_GEOGRAPHIC_3D, EPSG_CGCS2000_GEOCENTRIC, always_xy=True
    )


def _transform(transformer: pyproj.Transformer, a: ArrayLike, b: ArrayLike, c: ArrayLike,
               inverse: bool = False) -> NDArray:
    """``transformer`` over the broadcast inputs; its three outputs stacked on a last axis."""
    direction = pyproj.enums.TransformDirection.INVERSE if inverse else pyproj.enums.TransformDirection.FORWARD
    if np.ndim(a) == np.ndim(b) == np.ndim(c) == 0:
        # One point (a GPS fix, 5 times a second in a flight): pyproj on floats, without
        # the broadcasting's cost, which is several times the transformation's.
        return np.array(transformer.transform(float(a), float(b), float(c), direction=direction))
    a, b, c = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (a, b, c)))
    return np.stack(np.broadcast_arrays(*transformer.transform(a, b, c, direction=direction)), axis=-1)


def geodetic_to_ecef(lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike = 0.0) -> NDArray:
    """CGCS2000 longitude, latitude, height to ECEF, through pyproj.

    Args:
        lon_deg, lat_deg: geodetic longitude and latitude, degrees, any broadcastable shape.
        h_m: ellipsoidal height, metres.

    Returns:
        Array of shape ``broadcast_shape + (3,)``: X, Y, Z in metres.
    """
    return _transform(_geodetic_ecef_transformer(), lon_deg, lat_deg, h_m)


def ecef_to_geodetic(ecef_m: ArrayLike) -> NDArray:
    """ECEF X, Y, Z (metres, last axis of size 3) to CGCS2000 lon (deg), lat (deg), h (m).

    Returns:
        Array of the input's shape: longitude, latitude, height along the last axis.
    """
    p = np.asarray(ecef_m, dtype=float)
    return _transform(_geodetic_ecef_transformer(), p[..., 0], p[..., 1], p[..., 2], inverse=True)


def geodetic_to_ecef_closed_form(
    lon_deg: ArrayLike,
    lat_deg: ArrayLike,
    h_m: ArrayLike = 0.0,
    *,
    a_m: float = CGCS2000_A_M,
    e2: float = CGCS2000_E2,
) -> NDArray:
    """The paper's equation (1), corrected: the textbook geodetic-to-Cartesian formula.

    ``N = a / sqrt(1 - e^2 sin^2 B)``, ``X = (N + H) cos B cos L``,
    ``Y = (N + H) cos B sin L``, ``Z = (N (1 - e^2) + H) sin B``.

    Args:
        lon_deg, lat_deg, h_m: as :func:`geodetic_to_ecef`.
        a_m: semi-major axis, metres (default CGCS2000).
        e2: first eccentricity squared (default CGCS2000).

    Returns:
        Array ``(..., 3)`` of X, Y, Z in metres.
    """
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    sin_b = np.sin(lat)
    n = a_m / np.sqrt(1.0 - e2 * sin_b**2)
    return _ecef_from_prime_vertical(n, lon, lat, h, e2)


def geodetic_to_ecef_paper_eq1_as_printed(
    lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike = 0.0
) -> NDArray:
    """The paper's equation (1) exactly as printed, typo included: use only to reproduce it.

    The paper prints ``N = a / sqrt(1 - e sin^2 B)`` with the first eccentricity ``e``
    where ``e^2`` is meant, and computed its coordinate table that way. This puts points
    tens of kilometres from their true position and scales local distances up by about
    1.25 % at Kaifeng's latitude. The Z term keeps ``(1 - e^2)`` as printed.

    Returns:
        Array ``(..., 3)`` of X, Y, Z in metres (wrong by design).
    """
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    h = np.asarray(h_m, dtype=float)
    n_as_printed = PAPER_A_M / np.sqrt(1.0 - PAPER_E * np.sin(lat) ** 2)
    return _ecef_from_prime_vertical(n_as_printed, lon, lat, h, PAPER_E**2)


def _ecef_from_prime_vertical(n, lon, lat, h, e2) -> NDArray:
    cos_b = np.cos(lat)
    x = (n + h) * cos_b * np.cos(lon)
    y = (n + h) * cos_b * np.sin(lon)
    z = (n * (1.0 - e2) + h) * np.sin(lat)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def ecef_to_enu_rotation(lon0_deg: float, lat0_deg: float) -> NDArray:
    """Rotation ``R_enu_ecef`` (3x3) taking ECEF vectors into the ENU frame at (lon0, lat0)."""
    lon, lat = np.radians(lon0_deg), np.radians(lat0_deg)
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    return np.array(
        [
            [-sl, cl, 0.0],
            [-sp * cl, -sp * sl, cp],
            [cp * cl, cp * sl, sp],
        ]
    )


@dataclass(frozen=True)
class LocalENU:
    """A local East-North-Up frame with its origin at a geodetic reference point.

    Attributes:
        lon0_deg, lat0_deg: origin longitude and latitude, degrees (CGCS2000).
        h0_m: origin ellipsoidal height, metres.
    """

    lon0_deg: float
    lat0_deg: float
    h0_m: float = 0.0
    _transformer: pyproj.Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Plain floats: the pipeline string below needs repr(float), not numpy's repr.
        for name in ("lon0_deg", "lat0_deg", "h0_m"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if not (-180.0 <= self.lon0_deg <= 180.0 and -90.0 <= self.lat0_deg <= 90.0):
            raise ValueError(
                f"ENU origin out of range: lon {self.lon0_deg} (expected -180..180), "
                f"lat {self.lat0_deg} (expected -90..90)"
            )
        # +proj=cart takes lon, lat, h (degrees, metres) to ECEF on GRS80, the ellipsoid
        # CGCS2000 shares; +proj=topocentric rotates ECEF into ENU at the origin.
        pipeline = (
            "+proj=pipeline "
            "+step +proj=unitconvert +xy_in=deg +xy_out=rad "
            "+step +proj=cart +ellps=GRS80 "
            f"+step +proj=topocentric +ellps=GRS80 +lon_0={self.lon0_deg!r} "
            f"+lat_0={self.lat0_deg!r} +h_0={self.h0_m!r}"
        )
        object.__setattr__(self, "_transformer", pyproj.Transformer.from_pipeline(pipeline))

    @property
    def origin_ecef_m(self) -> NDArray:
        """The origin in ECEF, metres, shape (3,)."""
        return geodetic_to_ecef(self.lon0_deg, self.lat0_deg, self.h0_m)

    def to_enu(self, lon_deg: ArrayLike, lat_deg: ArrayLike, h_m: ArrayLike = 0.0) -> NDArray:
        """Geodetic (deg, deg, m) to ENU metres, shape ``broadcast_shape + (3,)``."""
        return _transform(self._transformer, lon_deg, lat_deg, h_m)

    def to_geodetic(self, enu_m: ArrayLike) -> NDArray:
        """ENU metres (last axis 3) to geodetic lon (deg), lat (deg), h (m) on the last axis."""
        p = np.asarray(enu_m, dtype=float)
        return _transform(self._transformer, p[..., 0], p[..., 1], p[..., 2], inverse=True)

    def ecef_to_enu(self, ecef_m: ArrayLike) -> NDArray:
        """ECEF points (metres, last axis 3) to ENU metres: a rotation about the origin."""
        d = np.asarray(ecef_m, dtype=float) - self.origin_ecef_m
        return d @ ecef_to_enu_rotation(self.lon0_deg, self.lat0_deg).T
