"""The flown track as GeoJSON and KML (sim/track.py, ``python -m sim.run --track``), read back
with json and fastkml."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from fastkml import KML

from planner.geodesy import LocalENU
from sim.run import main
from sim.track import ESTIMATED_TRACK, TRUE_TRACK, FlownTrack, write_track
from test_sim_recorder import GEO_TOL_DEG, GEO_TRACK, HOME, enu_of, read_rrd

# The issue's tolerance on coordinates read back, deg (about 1 cm).
ISSUE_TOL_DEG = 1e-7


def read_geojson(path: Path) -> tuple[list[dict], dict[str, np.ndarray]]:
    """The point features, and the line strings by name, of a track file."""
    features = json.loads(path.read_text())["features"]
    points = [f for f in features if f["geometry"]["type"] == "Point"]
    lines = {f["properties"]["name"]: np.array(f["geometry"]["coordinates"]) for f in features
             if f["geometry"]["type"] == "LineString"}
    return points, lines


def read_kml(path: Path) -> tuple[list[tuple[str, np.ndarray]], dict[str, np.ndarray]]:
    """(name, coordinates) of the target placemarks, and the line strings by name.

    The coordinates as written (``kml_coordinates``): the shapely-like ``geometry`` drops
    repeated vertices (the vehicle on the ground before take-off)."""
    (doc,) = KML.parse(path).features
    (folder, *tracks) = doc.features

    def coords(placemark) -> np.ndarray:
        return np.array(placemark.kml_geometry.kml_coordinates.coords)

    return [(p.name, coords(p)) for p in folder.features], {p.name: coords(p) for p in tracks}


@pytest.fixture
def track() -> FlownTrack:
    enu = enu_of(HOME, GEO_TRACK)
    targets = enu_of(HOME, np.array([[114.3200, 34.8249, HOME[2]], [114.3294, 34.8349, HOME[2]]]))
    n = len(enu)
    return FlownTrack(LocalENU(*HOME), np.arange(n) * 0.02, enu, enu + [1.0, 0.0, 0.0], ("near", "far"), targets, 50.0)


def test_geojson_holds_the_targets_in_order_and_both_tracks_in_lon_lat_h(tmp_path, track):
    write_track(tmp_path / "t.geojson", track)
    points, lines = read_geojson(tmp_path / "t.geojson")
    assert [p["properties"]["name"] for p in points] == ["1: near", "2: far"]
    assert [p["properties"]["order"] for p in points] == [1, 2]
    assert np.abs(np.array([p["geometry"]["coordinates"][:2] for p in points])
                  - [[114.3200, 34.8249], [114.3294, 34.8349]]).max() < GEO_TOL_DEG
    assert set(lines) == {TRUE_TRACK, ESTIMATED_TRACK}
    true = lines[TRUE_TRACK]
    assert true.shape == GEO_TRACK.shape  # every sample, not decimated
    assert np.abs(true[:, :2] - GEO_TRACK[:, :2]).max() < GEO_TOL_DEG  # tighter than the issue's 1e-7 deg
    # The ellipsoidal height (RFC 7946): pyproj's inverse and the closed form agree to ~1e-9 m.
    assert np.abs(true[:, 2] - GEO_TRACK[:, 2]).max() < 1e-6
    # The estimate is 1 m east of the truth: 1 m / ((N + h) cos(lat)) = 1.09e-5 deg of longitude
    # (N = 6384.6 km at 34.8 deg); the product's small terms are below 1e-9 of it.
    lat = np.radians(GEO_TRACK[:, 1])
    n_rad = 6378137.0 / np.sqrt(1 - 0.00669438002290 * np.sin(lat) ** 2)
    east = np.degrees(1.0 / ((n_rad + GEO_TRACK[:, 2]) * np.cos(lat)))
    assert np.abs(lines[ESTIMATED_TRACK][:, 0] - GEO_TRACK[:, 0] - east).max() < 1e-10


def test_kml_holds_the_same_with_heights_above_the_take_off_ground(tmp_path, track):
    write_track(tmp_path / "t.kml", track)
    points, lines = read_kml(tmp_path / "t.kml")
    assert [name for name, _ in points] == ["1: near", "2: far"]
    assert np.abs(np.array([c[0] for _, c in points]) - [[114.3200, 34.8249], [114.3294, 34.8349]]).max() < GEO_TOL_DEG
    true = lines[TRUE_TRACK]
    assert true.shape == GEO_TRACK.shape
    assert np.abs(true[:, :2] - GEO_TRACK[:, :2]).max() < GEO_TOL_DEG
    assert np.array_equal(true[:, 2], track.true_enu_m[:, 2])  # the ENU up, written as repr(float)
    assert ESTIMATED_TRACK in lines


def test_a_flight_stopped_at_its_start_has_the_targets_and_no_track(tmp_path, track):
    one = FlownTrack(track.frame, track.time_s[:1], track.true_enu_m[:1], track.estimate_enu_m[:1],
                     track.target_names, track.targets_enu_m, 50.0)
    write_track(tmp_path / "t.geojson", one)
    write_track(tmp_path / "t.kml", one)
    assert [len(p) for p in read_geojson(tmp_path / "t.geojson")] == [2, 0]
    assert [len(p) for p in read_kml(tmp_path / "t.kml")] == [2, 0]
    with pytest.raises(ValueError, match="expected a .geojson or .kml file"):
        write_track(tmp_path / "t.gpx", one)


def test_samples_that_are_not_finite_are_left_out_and_the_json_stays_strict(tmp_path, track):
    est = track.estimate_enu_m.copy()
    est[-3:] = np.nan  # a diverged estimate's last samples
    est[-5, 2] = np.inf
    diverged = FlownTrack(track.frame, track.time_s, track.true_enu_m, est, track.target_names,
                          track.targets_enu_m, 50.0)
    write_track(tmp_path / "t.geojson", diverged)
    write_track(tmp_path / "t.kml", diverged)

    def refuse(constant: str):
        raise AssertionError(f"{constant} in the JSON")

    json.loads((tmp_path / "t.geojson").read_text(), parse_constant=refuse)
    n = len(track.time_s)
    for lines in (read_geojson(tmp_path / "t.geojson")[1], read_kml(tmp_path / "t.kml")[1]):
        assert len(lines[TRUE_TRACK]) == n and len(lines[ESTIMATED_TRACK]) == n - 4
        assert np.isfinite(lines[ESTIMATED_TRACK]).all()


# -- python -m sim.run --track ------------------------------------------------------------------

# Two targets ~20 m apart near Kaifeng at 5 m: ~22 s of simulated flight, under a second here.
GEO_SHORT = """
mission: {cruise_altitude_m: 5, dwell_s: 0.5}
home: {lon: 114.3194, lat: 34.8249, h: 72}
targets:
  - {name: a, lon: 114.31962, lat: 34.8249, h: 72}
  - {name: b, lon: 114.31962, lat: 34.82508, h: 72}
"""
# A 40 m/s downburst 6 s after power-on slams the vehicle into the ground (as in test_sim_run).
GEO_DOWNBURST = GEO_SHORT + "wind: {gusts: [{start_s: 6, duration_s: 3, speed_m_s: 0, up_m_s: -40}]}\n"


def _fly(tmp_path: Path, text: str, *extra: str) -> tuple[int, dict]:
    (tmp_path / "g.yaml").write_text(text)
    code = main([str(tmp_path / "g.yaml"), "--out", str(tmp_path / "g.rrd"), "--summary", str(tmp_path / "g.json"),
                 "--track", str(tmp_path / "t.geojson"), "--track", str(tmp_path / "t.kml"), *extra])
    return code, json.loads((tmp_path / "g.json").read_text())


def _check_tracks_match_the_recording(tmp_path: Path, summary: dict) -> np.ndarray:
    """Both files hold every recorded sample, at the recording's lon/lat; returns the true track."""
    vehicle = read_rrd(tmp_path / "g.rrd")["/map/vehicle"]
    recorded = np.array(vehicle.column("GeoPoints:positions"))[:, 0, ::-1]  # lat, lon -> lon, lat
    assert len(recorded) == summary["pose_samples"] > 10
    geojson, kml = read_geojson(tmp_path / "t.geojson")[1], read_kml(tmp_path / "t.kml")[1]
    for lines in (geojson, kml):
        assert lines[TRUE_TRACK].shape == (len(recorded), 3)
        assert np.abs(lines[TRUE_TRACK][:, :2] - recorded).max() < ISSUE_TOL_DEG
        assert lines[ESTIMATED_TRACK].shape == (len(recorded), 3)
    features = json.loads((tmp_path / "t.geojson").read_text())["features"]
    (props,) = [f["properties"] for f in features if f["properties"]["name"] == TRUE_TRACK]
    assert props["end_time_s"] == pytest.approx(summary["sim_time_s"]) and props["sample_rate_hz"] == 50.0
    return geojson[TRUE_TRACK]


def test_a_flight_writes_both_track_files_with_the_recorded_positions(tmp_path):
    code, s = _fly(tmp_path, GEO_SHORT)
    assert code == 0 and s["status"] == "completed"
    true = _check_tracks_match_the_recording(tmp_path, s)
    # It flew to b, 20 m north of a: the track ends within the acceptance radius of b (5 m, 4.5e-5 deg).
    assert np.abs(true[-1, :2] - [114.31962, 34.82508]).max() < 5e-5
    points = read_geojson(tmp_path / "t.geojson")[0]
    assert [p["properties"]["name"] for p in points] == ["1: a", "2: b"]


def test_a_crashed_flight_writes_what_was_flown(tmp_path):
    code, s = _fly(tmp_path, GEO_DOWNBURST)
    assert code == 1 and s["status"] == "crashed"
    _check_tracks_match_the_recording(tmp_path, s)


def test_track_files_are_refused_before_the_flight(tmp_path, capsys):
    (tmp_path / "g.yaml").write_text(GEO_SHORT)
    (tmp_path / "local.yaml").write_text("targets:\n  - {name: a, x: 20, y: 0}\n  - {name: b, x: 20, y: 20}\n")
    cases = [  # scenario, --track, the error's start, and what else it says
        ("g.yaml", str(tmp_path / "t.gpx"), "--track {}: expected a .geojson or .kml file", ""),
        ("g.yaml", str(tmp_path / "no" / "t.kml"), "--track {}: directory", "does not exist"),
        ("g.yaml", "/proc/t.geojson", "--track {}: cannot write (", ""),
        ("local.yaml", str(tmp_path / "t.kml"), "--track {}: ", "a track needs a geodetic scenario"),
    ]
    for scenario, track, expected, also in cases:
        assert main([str(tmp_path / scenario), "--out", str(tmp_path / "x.rrd"), "--track", track]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"python -m sim.run: error: {expected.format(track)}")
        assert also in err
        assert not (tmp_path / "x.rrd").exists() and not Path(track).exists()  # nothing flown, nothing written
