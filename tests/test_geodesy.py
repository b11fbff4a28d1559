"""CGCS2000 geodesy: pyproj transforms, the closed form, the paper's printed formula."""

import numpy as np
import pytest

from planner.geodesy import (
    CGCS2000_B_M,
    CGCS2000_E2,
    PAPER_B_M,
    PAPER_E,
    LocalENU,
    ecef_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_ecef_closed_form,
    geodetic_to_ecef_paper_eq1_as_printed,
)

MM = 1e-3  # metres

# Henan University, Kaifeng (the paper's target A).
KAIFENG = (114.3194, 34.8249, 0.0)


def _random_geodetic(rng, n, lon0=114.3194, lat0=34.8249, span_deg=0.05):
    lon = lon0 + rng.uniform(-span_deg, span_deg, n)
    lat = lat0 + rng.uniform(-span_deg, span_deg, n)
    h = rng.uniform(-50.0, 3000.0, n)
    return lon, lat, h


def test_ellipsoid_constants_match_the_paper():
    # The paper prints b = 6356.7523141 km and e = 0.081819191042811.
    assert CGCS2000_B_M == pytest.approx(PAPER_B_M, abs=1e-3)
    assert np.sqrt(CGCS2000_E2) == pytest.approx(PAPER_E, rel=1e-12)


def test_enu_to_geodetic_and_back_within_1_mm():
    rng = np.random.default_rng(4480)
    frame = LocalENU(*KAIFENG)
    enu = rng.uniform(-20_000.0, 20_000.0, (1000, 3))
    enu[:, 2] = rng.uniform(-100.0, 3000.0, 1000)
    geo = frame.to_geodetic(enu)
    back = frame.to_enu(geo[:, 0], geo[:, 1], geo[:, 2])
    assert np.max(np.abs(back - enu)) < MM


def test_geodetic_to_ecef_and_back_within_1_mm():
    rng = np.random.default_rng(4479)
    lon, lat, h = _random_geodetic(rng, 1000, span_deg=60.0)
    lat = np.clip(lat, -89.0, 89.0)
    ecef = geodetic_to_ecef(lon, lat, h)
    geo = ecef_to_geodetic(ecef)
    again = geodetic_to_ecef(geo[:, 0], geo[:, 1], geo[:, 2])
    assert np.max(np.abs(again - ecef)) < MM


def test_origin_maps_to_zero_and_up_is_height():
    frame = LocalENU(*KAIFENG)
    assert np.allclose(frame.to_enu(*KAIFENG), 0.0, atol=MM)
    # 100 m straight up the ellipsoid normal is (0, 0, 100) in ENU.
    assert np.allclose(frame.to_enu(KAIFENG[0], KAIFENG[1], 100.0), [0.0, 0.0, 100.0], atol=MM)
    # An origin given as numpy scalars (a row of a coordinate array) is the same frame.
    from_numpy = LocalENU(*np.array(KAIFENG))
    assert from_numpy == frame
    assert np.allclose(from_numpy.to_enu(*KAIFENG), 0.0, atol=MM)


def test_enu_is_a_rigid_transformation_of_ecef():
    # Distances, hence planned route lengths, are the same in ENU and in ECEF.
    rng = np.random.default_rng(1)
    lon, lat, h = _random_geodetic(rng, 200)
    frame = LocalENU(*KAIFENG)
    enu = frame.to_enu(lon, lat, h)
    ecef = geodetic_to_ecef(lon, lat, h)
    d_enu = np.linalg.norm(enu[:, None] - enu[None], axis=-1)
    d_ecef = np.linalg.norm(ecef[:, None] - ecef[None], axis=-1)
    assert np.max(np.abs(d_enu - d_ecef)) < MM
    assert np.max(np.abs(frame.ecef_to_enu(ecef) - enu)) < MM


def test_corrected_equation_1_agrees_with_pyproj_within_1_mm():
    rng = np.random.default_rng(2000)
    lon = rng.uniform(-180.0, 180.0, 2000)
    lat = rng.uniform(-90.0, 90.0, 2000)
    h = rng.uniform(-100.0, 10_000.0, 2000)
    closed = geodetic_to_ecef_closed_form(lon, lat, h)
    assert np.max(np.abs(closed - geodetic_to_ecef(lon, lat, h))) < MM


def test_published_reference_point_epsg_guidance_note_7_2():
    # IOGP Guidance Note 7-2, EPSG method 9602 example (WGS 84): 53°48'33.820"N,
    # 2°07'46.380"E, h = 73.0 m is X = 3771793.968, Y = 140253.342, Z = 5124304.349 m.
    lat = 53 + 48 / 60 + 33.820 / 3600
    lon = 2 + 7 / 60 + 46.380 / 3600
    wgs84_f = 1 / 298.257223563
    xyz = geodetic_to_ecef_closed_form(lon, lat, 73.0, e2=wgs84_f * (2 - wgs84_f))
    assert np.allclose(xyz, [3771793.968, 140253.342, 5124304.349], atol=MM)
    # The CGCS2000 flattening differs from WGS 84's in the 10th digit: 0.1 mm here.
    assert np.allclose(geodetic_to_ecef(lon, lat, 73.0), [3771793.968, 140253.342, 5124304.349], atol=MM)


def test_published_topocentric_example_epsg_guidance_note_7_2():
    # EPSG method 9837 example: origin 55°N 5°E h0 = 200 m; the point above is
    # U (east) = -189013.869, V (north) = -128642.040, W (up) = -4220.171 m.
    lat = 53 + 48 / 60 + 33.820 / 3600
    lon = 2 + 7 / 60 + 46.380 / 3600
    enu = LocalENU(5.0, 55.0, 200.0).to_enu(lon, lat, 73.0)
    assert np.allclose(enu, [-189013.869, -128642.040, -4220.171], atol=MM)


def test_paper_equation_as_printed_scales_distances_by_about_1_25_percent():
    lon0, lat0, _ = KAIFENG
    b = np.radians(lat0)
    # N as printed over the true N: the east-west scale of the printed formula.
    n_ratio = np.sqrt((1 - CGCS2000_E2 * np.sin(b) ** 2) / (1 - PAPER_E * np.sin(b) ** 2))
    assert n_ratio == pytest.approx(1.0125, abs=0.0005)

    east = np.array([[lon0, lat0, 0.0], [lon0 + 0.01, lat0, 0.0]])
    printed = geodetic_to_ecef_paper_eq1_as_printed(east[:, 0], east[:, 1], east[:, 2])
    true = geodetic_to_ecef(east[:, 0], east[:, 1], east[:, 2])
    ratio_ew = np.linalg.norm(printed[1] - printed[0]) / np.linalg.norm(true[1] - true[0])
    assert ratio_ew == pytest.approx(n_ratio, rel=1e-6)

    # Over the Kaifeng campus, every pairwise distance is ~1.25 % long.
    rng = np.random.default_rng(7)
    lon, lat, h = _random_geodetic(rng, 50, span_deg=0.005)
    p = geodetic_to_ecef_paper_eq1_as_printed(lon, lat, h * 0)
    t = geodetic_to_ecef(lon, lat, h * 0)
    iu = np.triu_indices(50, 1)
    ratios = np.linalg.norm(p[:, None] - p[None], axis=-1)[iu] / np.linalg.norm(t[:, None] - t[None], axis=-1)[iu]
    assert np.all((ratios > 1.010) & (ratios < 1.015))
    # And the printed formula misplaces the points by tens of kilometres.
    assert 30_000 < np.linalg.norm(p[0] - t[0]) < 120_000


def test_vectorised_shapes():
    frame = LocalENU(*KAIFENG)
    assert frame.to_enu(114.3, 34.8, 0.0).shape == (3,)
    assert frame.to_enu(np.full((4, 5), 114.3), np.full((4, 5), 34.8)).shape == (4, 5, 3)
    assert geodetic_to_ecef([114.3, 114.4], 34.8).shape == (2, 3)


def test_bad_origin_is_refused():
    with pytest.raises(ValueError, match="lat"):
        LocalENU(114.0, 95.0)
