"""The flight recording (sim/recorder.py): layout, chunked writing, the map of geodetic
scenarios, the blueprint, read back with RrdReader.

``read_rrd``, ``read_blueprint`` and ``enu_of`` are shared with tests/test_sim_run.py and
tests/test_sim_track.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun.blueprint as rrb
from rerun.blueprint.components import ContainerKind
from rerun.chunk import RrdReader

from core.rotations import quat_from_yaw
from planner.geodesy import ecef_to_enu_rotation, geodetic_to_ecef_closed_form
from sim.navigation.mission import EventKind, MissionEvent
from sim.navigation.plan import plan_flight
from sim.recorder import CHUNK_ROWS, TIMELINE, FlightRecorder, euler_zyx_deg
from sim.scenario import load_sim_scenario
from sim.plant.state import VehicleState
from sim.plant.vehicle import VehicleParams, load_model


@dataclass
class Entity:
    """One entity's data read back: static components, and temporal rows sorted by time."""

    static: dict[str, list]
    time_s: np.ndarray
    columns: dict[str, list]

    def column(self, name: str) -> list:
        return self.columns[name]


def read_rrd(path: str | Path) -> dict[str, Entity]:
    """All entities of a recording (it must be complete: RrdReader.store needs the footer)."""
    store = RrdReader(str(path)).store()
    raw: dict[str, dict] = {}
    for chunk in store.stream():
        e = raw.setdefault(chunk.entity_path, {"static": {}, "rows": []})
        rb = chunk.to_record_batch()
        names = [k for k in rb.schema.names if ":" in k]  # Archetype:component columns
        batch = {k: rb.column(k).to_pylist() for k in names}
        if chunk.is_static:
            for k in names:
                e["static"][k] = batch[k][-1]
            continue
        # sim_time is a duration in ns; nanoseconds do not fit datetime.timedelta.
        times = rb.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9
        for i, t in enumerate(times):
            e["rows"].append((float(t), {k: batch[k][i] for k in names}))
    out = {}
    for path_, e in raw.items():
        rows = sorted(e["rows"], key=lambda r: r[0])
        cols: dict[str, list] = {}
        for _, row in rows:
            for k, v in row.items():
                cols.setdefault(k, []).append(v)
        out[path_] = Entity(e["static"], np.array([r[0] for r in rows]), cols)
    return out


def read_blueprint(path: str | Path) -> dict[str, dict[str, list]]:
    """The recording's (one) blueprint: entity path -> component -> value."""
    reader = RrdReader(str(path))
    (entry,) = reader.blueprints()
    out: dict[str, dict[str, list]] = {}
    for chunk in reader.store(store=entry).stream():
        rb = chunk.to_record_batch()
        row = out.setdefault(chunk.entity_path, {})
        row.update({k: rb.column(k).to_pylist()[-1] for k in rb.schema.names if ":" in k})
    return out


def views(bp: dict) -> dict[str, dict]:
    """The blueprint's views by class (``3D``, ``Map``, ...): entity path and components."""
    return {c["ViewBlueprint:class_identifier"][0]: {"path": p, **c} for p, c in bp.items()
            if "ViewBlueprint:class_identifier" in c}


def enu_of(home: tuple[float, float, float], lon_lat_h: np.ndarray) -> np.ndarray:
    """ENU (m) at ``home`` of geodetic points, by the textbook formula (ECEF by the closed
    form, then the ENU rotation), independent of the pyproj pipeline the code converts with."""
    d = geodetic_to_ecef_closed_form(*np.asarray(lon_lat_h).T) - geodetic_to_ecef_closed_form(*home)
    return d @ ecef_to_enu_rotation(home[0], home[1]).T


SCENARIO = """
mission: {cruise_altitude_m: 10}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 30}
"""
N = CHUNK_ROWS + 234  # across a chunk boundary
DT = 0.02


def _sample(rec: FlightRecorder, t, truth: VehicleState, estimate: VehicleState, setpoint, thrust, wind, cross_track,
            planned, flown) -> None:
    """One sample as the flight hands it over: the next row of the lent buffer, the full
    buffer flushed (sim.flight.FlightLog)."""
    buf, rows = rec.sample_buffer()
    if rows[0] == len(buf):
        rec.flush_samples()
    buf[rows[0]] = (t, truth.pos_enu_m, truth.quat_wxyz, truth.vel_enu_m_s, estimate.pos_enu_m, estimate.quat_wxyz,
                    setpoint, thrust, wind, cross_track, planned, flown)
    rows[0] += 1


def _fix(rec: FlightRecorder, t, fix_enu_m, truth_enu_m) -> None:
    """One GPS fix as the flight hands it over: the next row of the lent fix buffer."""
    buf, rows = rec.fix_buffer()
    if rows[0] == len(buf):
        rec.flush_samples()
    buf[rows[0]] = (t, fix_enu_m, truth_enu_m)
    rows[0] += 1


def _status(rec: FlightRecorder, t, eph_m, counts) -> None:
    """One status row as the flight hands it over: the next row of the lent status buffer."""
    buf, rows = rec.status_buffer()
    if rows[0] == len(buf):
        rec.flush_samples()
    buf[rows[0]] = (t, eph_m, (0.0, 0.0), np.eye(2), *counts)
    rows[0] += 1


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    (tmp / "s.yaml").write_text(SCENARIO)
    sim = load_sim_scenario(tmp / "s.yaml")
    plan = plan_flight(sim)
    params = VehicleParams.from_model(load_model())
    path = tmp / "flight.rrd"
    with FlightRecorder(path, recording_name="test") as rec:
        rec.begin(sim, plan, params)
        for k in range(N):
            t = k * DT
            yaw = 0.5 * math.pi * k / (N - 1)  # a slow quarter turn
            truth = VehicleState(t, [t, 2.0 * t, 3.0], [1.0, 2.0, 0.5], quat_from_yaw(yaw), [0.0, 0.0, 0.1])
            est = VehicleState(t, [t + 0.5, 2.0 * t, 3.0], [1.0, 2.0, 0.5], quat_from_yaw(yaw), [0.0, 0.0, 0.1])
            _sample(rec, t, truth, est, np.array([t, 2.0 * t, 3.2]), np.full(4, 3.7), np.array([8.0, 0.0, 0.0]),
                    0.1, 1.5 * t, 2.0 * t)
            if k % 10 == 0:
                _fix(rec, t, np.array([t + 1.0, 2.0 * t, 3.0]), np.array([t, 2.0 * t, 3.1]))
                _status(rec, t, 0.5 + 0.001 * k, (k // 10, 0, k // 100, 1, k // 500))
        for t, kind, text in ((1.0, EventKind.ARMED, "armed: take-off"), (5.0, EventKind.REACHED, "reached a")):
            rec.event(MissionEvent(t, kind, text))
        rec.event(MissionEvent(9.0, EventKind.END, "crashed: ground contact", "error"))
    return path, plan, read_rrd(path)


def test_every_sample_is_written_across_the_chunks(recording):
    path, _, data = recording
    pose = data["/world/vehicle"]
    assert len(pose.time_s) == N
    assert np.allclose(pose.time_s, np.arange(N) * DT)
    trans = np.array(pose.column("Transform3D:translation"))[:, 0]  # one transform per row
    assert np.allclose(trans[:, 0], pose.time_s, atol=1e-4)  # positions are float32
    assert np.allclose(trans[:, 1], 2.0 * pose.time_s, atol=1e-4)
    # rerun's quaternions are x y z w: the last sample's quarter turn about z.
    q = np.array(pose.column("Transform3D:quaternion"))[-1, 0]
    assert np.allclose(q, [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-6)
    assert len(data["/world/trajectory"].time_s) == N


def test_the_static_scene_has_the_route_in_planned_order_and_labelled_targets(recording):
    _, plan, data = recording
    (strip,) = data["/world/route"].static["LineStrips3D:strips"]
    assert np.allclose(strip, plan.full_path_enu_m, atol=1e-4)
    labels = data["/world/targets"].static["Points3D:labels"]
    assert labels == [f"{k}: {n}" for k, n in enumerate(plan.names, start=1)]
    assert "/world/ground" in data and "/world/vehicle/body/arms" in data
    assert data["/world"].static["ViewCoordinates:xyz"]  # z up


def test_time_series_hold_what_was_sampled(recording):
    _, _, data = recording
    east = np.array(data["/plots/position/east"].column("Scalars:scalars"))
    assert east.shape == (N, 3)  # true, setpoint, estimate
    assert np.allclose(east[:, 2] - east[:, 0], 0.5)
    up = np.array(data["/plots/position/up"].column("Scalars:scalars"))
    assert np.allclose(up[:, 1], 3.2)
    length = np.array(data["/plots/path_length"].column("Scalars:scalars"))
    assert np.allclose(length[-1], [1.5 * (N - 1) * DT, 2.0 * (N - 1) * DT])
    yaw = np.array(data["/plots/attitude/yaw"].column("Scalars:scalars"))
    assert np.allclose(yaw[-1], [90.0, 90.0])
    assert np.allclose(np.array(data["/plots/rotor_thrust"].column("Scalars:scalars")), 3.7)
    assert data["/plots/position/east"].static["SeriesLines:names"] == ["true", "setpoint", "estimate"]


def test_gps_fixes_and_their_errors(recording):
    _, _, data = recording
    err = np.array(data["/plots/gps_error"].column("Scalars:scalars"))
    assert err.shape == (math.ceil(N / 10), 3)
    assert np.allclose(err, [1.0, 0.0, -0.1], atol=1e-6)
    assert len(data["/world/gps"].time_s) == math.ceil(N / 10)


def test_the_filter_status_is_its_3_sigma_and_its_counters(recording):
    """Each status row (every 10th sample here): plots/nav_error/filter is 3 eph, and
    plots/gate_rejections the four rejection counts and the resets, across the chunks."""
    _, _, data = recording
    k = np.arange(0, N, 10)
    sigma3 = np.array(data["/plots/nav_error/filter"].column("Scalars:scalars"))[:, 0]
    np.testing.assert_allclose(sigma3, 3.0 * (0.5 + 0.001 * k), rtol=1e-6)  # float32 in the file
    counts = np.array(data["/plots/gate_rejections"].column("Scalars:scalars"))
    np.testing.assert_array_equal(counts, np.column_stack([k // 10, 0 * k, k // 100, 1 + 0 * k, k // 500]))
    assert np.allclose(data["/plots/gate_rejections"].time_s, k * DT)


def test_events_are_a_text_log_with_levels(recording):
    _, _, data = recording
    ev = data["/events"]
    assert list(ev.time_s) == [1.0, 5.0, 9.0]
    assert [t[0] for t in ev.column("TextLog:text")] == ["armed: armed: take-off", "reached: reached a",
                                                        "end: crashed: ground contact"]
    assert [lv[0] for lv in ev.column("TextLog:level")] == ["INFO", "INFO", "ERROR"]


def test_the_file_is_complete_when_the_writer_fails_half_way(tmp_path):
    path = tmp_path / "broken.rrd"
    state = VehicleState(0.0, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0])
    with pytest.raises(RuntimeError):
        with FlightRecorder(path) as rec:
            for k in range(10):
                _sample(rec, k * 0.1, state, state, np.zeros(3), np.zeros(4), np.zeros(3), 0.0, 0.0, 0.0)
            raise RuntimeError("the flight broke")
    assert len(read_rrd(path)["/world/vehicle"].time_s) == 10


def test_euler_angles():
    q = np.array([quat_from_yaw(math.radians(30.0))])
    assert np.allclose(euler_zyx_deg(q), [[0.0, 0.0, 30.0]])
    # 10 deg about body x (roll) then nothing else: w = cos 5, x = sin 5.
    r = np.array([[math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0, 0.0]])
    assert np.allclose(euler_zyx_deg(r), [[10.0, 0.0, 0.0]])


def test_the_samples_are_counted_and_flushed_with_the_buffer_full(tmp_path):
    """The flight's path: rows written into sample_buffer() by field, flush_samples when
    it is full, the rest at close."""
    with FlightRecorder(tmp_path / "b.rrd") as rec:
        buf, rows = rec.sample_buffer()
        n = CHUNK_ROWS + 10
        for k in range(n):
            if rows[0] == len(buf):
                rec.flush_samples()
                assert rows[0] == 0 and rec.samples == CHUNK_ROWS
            row = buf[rows[0]]
            row.quat = (1.0, 0.0, 0.0, 0.0)  # a unit quaternion (w x y z)
            row.t, row.pos, row.flown = k * DT, (k, 0.0, 1.0), 2.0 * k
            rows[0] += 1
        assert rec.samples == CHUNK_ROWS and rows[0] == 10
    assert rec.samples == n
    data = read_rrd(tmp_path / "b.rrd")
    pose = data["/world/vehicle"]
    assert len(pose.time_s) == n and np.allclose(pose.time_s, np.arange(n) * DT)
    assert np.allclose(np.array(pose.column("Transform3D:translation"))[:, 0, 0], np.arange(n))
    flown = np.array(data["/plots/path_length"].column("Scalars:scalars"))[:, 1]
    assert np.allclose(flown, 2.0 * np.arange(n))


def test_a_local_scenario_has_the_3d_view_and_no_map(recording):
    path, _, data = recording
    kinds = views(read_blueprint(path))
    assert "3D" in kinds and "TimeSeries" in kinds and "Map" not in kinds
    assert not [entity for entity in data if entity.startswith("/map")]


# -- the map of a geodetic scenario ------------------------------------------------------------------

HOME = (114.3194, 34.8249, 72.0)  # Kaifeng, lon deg, lat deg, ellipsoidal h m
GEO_SCENARIO = f"""
home: {{lon: {HOME[0]}, lat: {HOME[1]}, h: {HOME[2]}}}
mission: {{cruise_altitude_m: 10}}
targets:
  - {{name: far, lon: 114.3294, lat: 34.8349, h: 72}}
  - {{name: near, lon: 114.3200, lat: 34.8249, h: 72}}
"""
# The samples: a 1.3 km diagonal climbing from 72 m to 92 m, then GPS fixes 3 m east and 4 m
# north of it, chosen in lon/lat/h and turned into ENU by the textbook formula.
GEO_TRACK = np.column_stack([np.linspace(HOME[0], HOME[0] + 0.01, N), np.linspace(HOME[1], HOME[1] + 0.008, N),
                             np.linspace(HOME[2], HOME[2] + 20.0, N)])
# Tolerance on lon/lat read back, deg: the two conversions agree to ~1e-9 m in ECEF (float64
# at 6.4e6 m), ~1e-14 deg; 1e-10 deg (11 um) is 4 orders of margin.
GEO_TOL_DEG = 1e-10


@pytest.fixture(scope="module")
def geo_recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("geo")
    (tmp / "g.yaml").write_text(GEO_SCENARIO)
    sim = load_sim_scenario(tmp / "g.yaml")
    plan = plan_flight(sim)
    path = tmp / "geo.rrd"
    enu = enu_of(HOME, GEO_TRACK)
    est = enu + [0.0, 0.0, 1.0]
    state = lambda t, p: VehicleState(t, p, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # noqa: E731
    with FlightRecorder(path) as rec:
        rec.begin(sim, plan, VehicleParams.from_model(load_model()))
        for k in range(N):
            t = k * DT
            _sample(rec, t, state(t, enu[k]), state(t, est[k]), enu[k], np.zeros(4), np.zeros(3), 0.0, 0.0, 0.0)
            if k % 10 == 0:
                _fix(rec, t, enu[k] + [3.0, 4.0, 0.0], enu[k])
    return path, sim, plan, rec, read_rrd(path)


def _lon_lat(lat_lon) -> np.ndarray:
    return np.asarray(lat_lon)[..., ::-1]


def test_the_vehicle_on_the_map_is_every_sample_in_lat_lon(geo_recording):
    _, _, _, _, data = geo_recording
    vehicle = data["/map/vehicle"]
    assert len(vehicle.time_s) == N and np.allclose(vehicle.time_s, np.arange(N) * DT)
    got = _lon_lat(vehicle.column("GeoPoints:positions"))[:, 0]  # one point per row, stored as float64
    assert np.abs(got - GEO_TRACK[:, :2]).max() < GEO_TOL_DEG


def test_the_track_is_drawn_whole_in_static_pieces_that_join(geo_recording):
    _, _, _, _, data = geo_recording
    pieces = sorted(k for k in data if k.startswith("/map/track/"))
    assert len(pieces) == math.ceil(N / CHUNK_ROWS)  # one per chunk written
    lines = [_lon_lat(data[k].static["GeoLineStrings:line_strings"][0]) for k in pieces]
    for before, after in zip(lines, lines[1:]):
        assert np.array_equal(before[-1], after[0])  # each piece starts where the last one ended
    track = np.vstack([lines[0], *(line[1:] for line in lines[1:])])
    assert track.shape == (N, 2) and np.abs(track - GEO_TRACK[:, :2]).max() < GEO_TOL_DEG


def test_the_gps_fixes_are_on_the_map(geo_recording):
    _, _, _, _, data = geo_recording
    fixes = np.vstack([_lon_lat(data[k].static["GeoPoints:positions"])
                       for k in sorted(k for k in data if k.startswith("/map/gps/"))])
    # Expected: 3 m east, 4 m north of the track, by the spherical small-offset formula on
    # the ellipsoid's radii of curvature (M, N at the fix's latitude): exact to (5 m / R)^2 ~ 1e-12.
    a, e2 = 6378137.0, 0.00669438002290  # GRS80 (CGCS2000)
    truth = GEO_TRACK[::10]
    lat = np.radians(truth[:, 1])
    n_rad = a / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    m_rad = n_rad * (1 - e2) / (1 - e2 * np.sin(lat) ** 2)
    expected = truth[:, :2] + np.degrees(np.column_stack([3.0 / ((n_rad + truth[:, 2]) * np.cos(lat)),
                                                          4.0 / (m_rad + truth[:, 2])]))
    assert fixes.shape == (math.ceil(N / 10), 2)
    # ENU east/north at the home point are tilted against the fix's own by up to 1.3 km / R
    # (2e-4 rad): 5 m x 2e-4 = 1 mm, 1e-8 deg; the tolerance 3e-8 deg (3 mm) covers it.
    assert np.abs(fixes - expected).max() < 3e-8


def test_the_targets_route_and_home_are_on_the_map_in_visiting_order(geo_recording):
    _, sim, plan, _, data = geo_recording
    given = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))
    targets = data["/map/targets"].static
    order = np.array([given[name][:2] for name in plan.names])
    assert np.abs(_lon_lat(targets["GeoPoints:positions"]) - order).max() < GEO_TOL_DEG
    assert targets["GeoPoints:class_ids"] == list(range(1, len(plan.names) + 1))
    labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in targets["AnnotationContext:context"][0]}
    assert labels == {k: f"{k}: {name}" for k, name in enumerate(plan.names, start=1)}
    assert plan.names[0] == "near"  # from home, the near target first
    (route,) = data["/map/route"].static["GeoLineStrings:line_strings"]
    route = _lon_lat(route)
    assert np.abs(route[0] - HOME[:2]).max() < GEO_TOL_DEG  # home on the ground
    # The waypoints are 10 m above each target along home's up, tilted from the target's
    # own up by at most 1.3 km / R = 2e-4 rad: 2 mm, 2e-8 deg.
    assert np.abs(route[2:2 + len(order)] - order).max() < 3e-8  # home, top of climb, the waypoints, landing
    assert np.abs(_lon_lat(data["/map/home"].static["GeoPoints:positions"]) - HOME[:2]).max() < GEO_TOL_DEG


def test_the_blueprint_puts_the_map_beside_the_3d_view_over_openstreetmap(geo_recording):
    path = geo_recording[0]
    bp = read_blueprint(path)
    kinds = views(bp)
    assert kinds["Map"]["ViewBlueprint:space_origin"] == ["map"]
    background = bp[f"{kinds['Map']['path']}/MapBackground"]["MapBackground:provider"]
    assert background == [rrb.MapProvider.OpenStreetMap.value]
    def holder(child: str) -> tuple[str, dict]:  # the container whose contents hold ``child``
        (found,) = [(p, c) for p, c in bp.items() if child.lstrip("/") in (c.get("ContainerBlueprint:contents") or [])]
        return found

    # The map over its legend (a text view of the labels), the two beside the 3-D view.
    column_path, column = holder(kinds["Map"]["path"])
    assert column["ContainerBlueprint:container_kind"] == [ContainerKind.Vertical.value]
    assert kinds["TextDocument"]["path"].lstrip("/") in column["ContainerBlueprint:contents"]
    assert kinds["TextDocument"]["ViewBlueprint:space_origin"] == ["map/legend"]
    row_path, row = holder(column_path)
    assert row["ContainerBlueprint:container_kind"] == [ContainerKind.Horizontal.value]
    assert kinds["3D"]["path"].lstrip("/") in row["ContainerBlueprint:contents"]


def test_the_legend_lists_the_targets_labels_and_positions_in_visiting_order(geo_recording):
    _, sim, plan, _, data = geo_recording
    given = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))
    text = data["/map/legend"].static["TextDocument:text"][0]
    rows = [line.strip("|").split("|") for line in text.splitlines()[2:]]
    assert [r[0].strip() for r in rows] == [f"{k}: {name}" for k, name in enumerate(plan.names, start=1)]
    lat_lon = np.array([[float(r[1]), float(r[2])] for r in rows])
    # Written with 7 decimals: within 5e-8 deg (5 mm) of the given lon/lat.
    assert np.abs(lat_lon - [given[name][1::-1] for name in plan.names]).max() <= 5e-8 + GEO_TOL_DEG


def test_the_flown_track_keeps_every_sample_in_enu(geo_recording):
    _, _, plan, rec, _ = geo_recording
    track = rec.flown_track()
    assert np.allclose(track.time_s, np.arange(N) * DT)
    enu = enu_of(HOME, GEO_TRACK)
    assert np.abs(track.true_enu_m - enu).max() < 1e-9 and np.abs(track.estimate_enu_m - enu - [0, 0, 1]).max() < 1e-9
    assert track.target_names == plan.names and track.sample_rate_hz == 50.0
