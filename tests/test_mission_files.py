"""Mission files in and out (issue 13): real QGroundControl and ArduPilot files read,
exported missions laid out as the ground stations expect, read back by pymavlink, and
round trips.

Expected coordinates of the real files are read off the files by eye (their latitude and
longitude columns; tests/data/missions/README.md names each file's source). Heights
follow the frames' definitions: AMSL as written, relative = home + altitude. Angles: a
scenario's heading is ENU (deg counter-clockwise from east), MAVLink's yaw is deg
clockwise from north. Coordinates compare to 1e-7 deg (about 1 cm), the issue's
tolerance for a round trip; the files carry 8 decimals or more, so the margin is 20x.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavwp

from planner import missionfiles
from planner.cli import main as planner_main
from planner.missionfiles import read_mission_file
from planner.missionfiles.mission import mavlink_yaw_deg
from planner.scenario import load_scenario
from sim.navigation.plan import plan_flight
from sim.scenario import MissionConfig, load_sim_scenario

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "missions"
DEG = 1e-7  # the issue's round-trip tolerance, deg
HEIGHT_M = 1e-9  # heights are sums of the file's decimals: exact to rounding


def _assert_targets(imported, expected: dict[str, tuple[float, float, float]]) -> None:
    assert imported.names == tuple(expected)
    got = np.asarray(imported.coords)
    want = np.array(list(expected.values()))
    np.testing.assert_allclose(got[:, :2], want[:, :2], rtol=0, atol=DEG)
    np.testing.assert_allclose(got[:, 2], want[:, 2], rtol=0, atol=HEIGHT_M)


# -- real files ----------------------------------------------------------------------


def test_qgroundcontrol_px4_plan_frames_terrain_mode_loiter_and_skipped_commands(tmp_path):
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"targets: {{file: {DATA / 'qgc_PX4SITL-PX4-MultiRotor.plan'}}}\n"
                        "mission: {cruise_altitude_m: 50}\n", encoding="utf-8")
    imported = missionfiles.scenario_targets(scenario, {"targets": {"file": str(DATA / "qgc_PX4SITL-PX4-MultiRotor.plan")},
                                                        "mission": {"cruise_altitude_m": 50}})
    home_h = 488.056
    np.testing.assert_allclose(imported.home, [8.5455, 47.397, home_h], rtol=0, atol=1e-12)
    _assert_targets(imported, {
        "WP2": (8.565406, 47.4104747, home_h + 60),    # frame 3: relative to home
        "WP4": (8.585312, 47.397, 638.056),            # frame 0: AMSL
        "WP6": (8.585312, 47.3700507, home_h + 50),    # params[6] null: the cruise altitude
        "WP7": (8.5455, 47.3700507, home_h + 100),     # LOITER_TIME with a position: a target
        "WP8": (8.505688, 47.3700507, home_h + 50),
        "WP9": (8.505688, 47.397, home_h + 70),
        "WP10": (8.5189587, 47.4194578, home_h + 15),
    })
    notes = "\n".join(imported.notes)
    for text in ("NAV_TAKEOFF (22): not a target", "DO_CHANGE_SPEED (178): skipped", "(195): skipped",
                 "NAV_LAND (21): not a target", "terrain mode", "NAV_LOITER_TIME (19): taken as a target"):
        assert text in notes, notes
    # The scenario's home is the file's: the ENU origin, so home is at (0, 0, 0).
    loaded = load_scenario(scenario)
    assert loaded.frame.lon0_deg == 8.5455 and loaded.frame.lat0_deg == 47.397 and loaded.frame.h0_m == home_h
    assert all(note.startswith(str(DATA / "qgc_PX4SITL-PX4-MultiRotor.plan") + ": ") for note in loaded.notes)


def test_qgroundcontrol_older_item_layout_coordinate_and_four_params():
    imported = read_mission_file(DATA / "qgc_SectionTest.plan")
    np.testing.assert_allclose(imported.home, [-122.09076300000001, 47.633389756176875, 20], rtol=0, atol=1e-12)
    _assert_targets(imported, {
        "WP2": (-122.08925023, 47.63369112, 40.0),
        "WP3": (-122.08725467, 47.63345253, 40.0),
        "WP5": (-122.08661094, 47.63261386, 40.0),
    })
    assert any("DO_MOUNT_CONTROL (205): skipped" in n for n in imported.notes)


def test_ardupilot_here_waypoint_and_positionless_loiter_are_never_targets():
    imported = read_mission_file(DATA / "ardupilot_GCSFailsafeOptions_copter_mission.txt")
    h = 582.0
    np.testing.assert_allclose(imported.home, [149.165222, -35.362881, h], rtol=0, atol=1e-12)
    _assert_targets(imported, {
        "WP2": (149.163501, -35.364652, h), "WP5": (149.163501, -35.365361, h),
        "WP6": (149.163995, -35.365361, h + 40), "WP7": (149.164563, -35.365361, h + 20),
        "WP8": (149.164531, -35.364652, h + 20), "WP9": (149.163995, -35.364652, h + 20),
    })
    assert not np.any((imported.coords[:, 0] == 0) & (imported.coords[:, 1] == 0))
    notes = "\n".join(imported.notes)
    assert "NAV_WAYPOINT (16) at latitude 0, longitude 0" in notes and "item 11" in notes
    assert "NAV_LOITER_TIME (19) at latitude 0, longitude 0" in notes and "item 4" in notes
    for text in ("DO_JUMP (177): skipped", "CONDITION_YAW (115): skipped", "NAV_RETURN_TO_LAUNCH (20): not a target"):
        assert text in notes, notes


def test_ardupilot_crlf_file_with_speed_changes():
    imported = read_mission_file(DATA / "ardupilot_DO_CHANGE_SPEED_mission.txt")
    assert b"\r\n" in (DATA / "ardupilot_DO_CHANGE_SPEED_mission.txt").read_bytes()
    h = 584.09
    _assert_targets(imported, {
        "WP3": (149.165072, -35.362656, h + 20), "WP5": (149.167908, -35.360174, h + 14),
        "WP7": (149.169244, -35.363296, h + 18), "WP9": (149.165747, -35.364115, h + 20),
    })
    assert any("DO_CHANGE_SPEED (178): skipped (items 2, 4, 6, 8)" in n for n in imported.notes)


def test_ardupilot_loiter_to_altitude_and_terrain_frames():
    loiter = read_mission_file(DATA / "ardupilot_LoiterToAlt_copter_loiter_to_alt.txt")
    _assert_targets(loiter, {"WP2": (149.165061, -35.362989, 584.0 + 30)})  # item 3 is at (0, 0): "here"
    terrain = read_mission_file(DATA / "ardupilot_TerrainDBPreArm_terrain_wp.txt")
    h = 585.05
    _assert_targets(terrain, {"WP1": (149.1584802, -35.362806, h + 100), "WP2": (149.1695094, -35.3600762, h + 100),
                              "WP3": (149.1692948, -35.3665332, h + 100)})
    assert any("above terrain" in n for n in terrain.notes)


def test_the_planner_and_the_sim_take_a_real_file_directly(capsys):
    path = DATA / "ardupilot_GCSFailsafeOptions_copter_mission.txt"
    assert planner_main([str(path), "-a", "exact"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("ardupilot_GCSFailsafeOptions_copter_mission: 6 targets")
    assert f"python -m planner: note: {path}: " in err
    sim = load_sim_scenario(path)
    assert sim.mission == MissionConfig()  # every flight key at its default
    plan = plan_flight(sim)
    assert sorted(plan.names) == ["WP2", "WP5", "WP6", "WP7", "WP8", "WP9"]


# -- export --------------------------------------------------------------------------

KAIFENG = REPO / "scenarios" / "kaifeng.yaml"
KINDS = (".plan", ".waypoints", ".geojson", ".kml")


def _export(tmp_path: Path, scenario: Path, *extra: str) -> dict[str, Path]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    paths = {kind: tmp_path / f"mission{kind}" for kind in KINDS}
    args = [str(scenario), "-a", "improved_prim", *extra]
    for p in paths.values():
        args += ["--export", str(p)]
    assert planner_main(args) == 0
    return paths


def test_firmware_ardupilot_names_ardupilot_in_the_plan_and_changes_no_item(tmp_path):
    # MAVLink's MAV_AUTOPILOT enum (common.xml): 3 ARDUPILOTMEGA, 12 PX4; QGroundControl
    # keys its firmware plugin on the .plan's firmwareType.
    px4 = json.loads(_export(tmp_path / "px4", KAIFENG)[".plan"].read_text())
    ardupilot = json.loads(_export(tmp_path / "ap", KAIFENG, "--firmware", "ardupilot")[".plan"].read_text())
    assert (px4["mission"]["firmwareType"], ardupilot["mission"]["firmwareType"]) == (12, 3)
    assert ardupilot["mission"]["items"] == px4["mission"]["items"]


@pytest.mark.parametrize("scenario", ["kaifeng.yaml", "kaifeng_return_home.yaml"])
def test_the_plan_keeps_qgroundcontrols_loader_rules_and_the_issues_mission_layout(scenario, tmp_path, capsys):
    path = REPO / "scenarios" / scenario
    sim = load_sim_scenario(path)
    m = sim.mission
    flight = plan_flight(sim)
    doc = json.loads(_export(tmp_path, path)[".plan"].read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1 and isinstance(doc["groundStation"], str)
    mission = doc["mission"]
    assert mission["version"] == 2 and mission["firmwareType"] == 12 and mission["vehicleType"] == 2
    assert mission["cruiseSpeed"] == m.speed_m_s and mission["hoverSpeed"] == m.speed_m_s
    frame = sim.scenario.frame
    assert mission["plannedHomePosition"] == [frame.lat0_deg, frame.lon0_deg, frame.h0_m]
    assert doc["geoFence"] == {"version": 2, "circles": [], "polygons": []}
    assert doc["rallyPoints"] == {"version": 2, "points": []}
    items = mission["items"]
    for item in items:
        assert item["type"] == "SimpleItem" and len(item["params"]) == 7 and item["autoContinue"] is True
    assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
    takeoff, waypoints, last = items[0], items[1:-1], items[-1]
    assert takeoff["command"] == 22 and takeoff["frame"] == 3 and takeoff["params"][6] == m.cruise_altitude_m
    assert len(waypoints) == len(flight.names)
    geo = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))
    for item, name in zip(waypoints, flight.names):  # the flight's order
        assert item["command"] == 16 and item["frame"] == 3
        hold, radius, _, yaw, lat, lon, alt = item["params"]
        assert hold == m.dwell_s and radius == m.acceptance_radius_m and yaw is None  # NaN is written as null
        assert abs(lat - geo[name][1]) <= DEG and abs(lon - geo[name][0]) <= DEG and alt == m.cruise_altitude_m
    if m.return_home:
        assert last["command"] == 20
    else:
        assert last["command"] == 21 and last["params"][4:6] == waypoints[-1]["params"][4:6] and last["params"][6] == 0


@pytest.mark.parametrize("heading_deg, yaw_deg", [(0, 90), (90, 0), (180, 270), (-90, 180), (45, 45), (30, 60)])
def test_a_fixed_heading_becomes_mavlinks_yaw_clockwise_from_north(heading_deg, yaw_deg, tmp_path, capsys):
    # ENU heading h (counter-clockwise from east) points along (cos h, sin h); MAVLink's
    # yaw y (clockwise from north) along (sin y, cos y): y = 90 - h, mod 360.
    assert mavlink_yaw_deg(heading_deg) == pytest.approx(yaw_deg, abs=1e-12)
    h, y = math.radians(heading_deg), math.radians(yaw_deg)
    assert (math.cos(h), math.sin(h)) == pytest.approx((math.sin(y), math.cos(y)), abs=1e-12)
    scenario = tmp_path / "s.yaml"
    text = KAIFENG.read_text().replace("mission:\n", f"mission:\n  heading_deg: {heading_deg}\n", 1)
    scenario.write_text(text, encoding="utf-8")
    doc = json.loads(_export(tmp_path, scenario)[".plan"].read_text())
    yaws = [i["params"][3] for i in doc["mission"]["items"] if i["command"] == 16]
    assert yaws == pytest.approx([yaw_deg] * len(yaws), abs=1e-12)
    assert math.isnan(mavlink_yaw_deg(None))


def test_the_exported_waypoints_load_with_pymavlinks_mavwp_and_give_back_the_coordinates(tmp_path, capsys):
    sim = load_sim_scenario(KAIFENG)
    flight = plan_flight(sim)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(_export(tmp_path, KAIFENG)[".waypoints"]))
    assert n == 1 + 1 + len(flight.names) + 1  # home, take-off, the waypoints, LAND
    home = loader.wpoints[0]
    frame = sim.scenario.frame
    assert (home.seq, home.frame, home.command) == (0, 0, 16)
    assert abs(home.x - frame.lat0_deg) <= DEG and abs(home.y - frame.lon0_deg) <= DEG and home.z == frame.h0_m
    assert (loader.wpoints[1].command, loader.wpoints[1].z) == (22, sim.mission.cruise_altitude_m)
    geo = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))
    for w, name in zip(loader.wpoints[2:-1], flight.names):
        assert (w.command, w.frame) == (16, 3)
        assert abs(w.x - geo[name][1]) <= DEG and abs(w.y - geo[name][0]) <= DEG
        assert w.z == sim.mission.cruise_altitude_m and w.param1 == sim.mission.dwell_s
        assert w.param2 == sim.mission.acceptance_radius_m and math.isnan(w.param4)
    assert loader.wpoints[-1].command == 21


@pytest.mark.parametrize("scenario", ["kaifeng.yaml", "kaifeng_return_home.yaml"])
@pytest.mark.parametrize("kind", KINDS)
def test_export_then_import_gives_the_same_targets_in_the_planned_order(scenario, kind, tmp_path, capsys):
    path = REPO / "scenarios" / scenario
    sim = load_sim_scenario(path)
    flight = plan_flight(sim)
    back = read_mission_file(_export(tmp_path, path)[kind])
    geo = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))
    want = np.array([geo[name][:2] for name in flight.names])
    if kind in (".geojson", ".kml"):  # each target once: a closed tour's start at its first visit
        want = np.array([geo[name][:2] for name in dict.fromkeys(flight.names)])
    np.testing.assert_allclose(back.coords[:, :2], want, rtol=0, atol=DEG)
    if kind in (".geojson", ".kml"):  # these carry the names (and the route, skipped on import)
        assert back.names == tuple(dict.fromkeys(flight.names))
        assert any("LineString" in n for n in back.notes)


def test_the_geojson_and_kml_carry_the_visiting_index_and_the_route(tmp_path, capsys):
    sim = load_sim_scenario(KAIFENG)
    flight = plan_flight(sim)
    paths = _export(tmp_path, KAIFENG)
    doc = json.loads(paths[".geojson"].read_text())
    points = [f for f in doc["features"] if f["geometry"]["type"] == "Point"]
    assert [(f["properties"]["visit"], f["properties"]["name"]) for f in points] == list(enumerate(flight.names, 1))
    (route,) = [f for f in doc["features"] if f["geometry"]["type"] == "LineString"]
    coords = np.array(route["geometry"]["coordinates"])
    frame = sim.scenario.frame
    assert len(coords) == len(flight.names) + 1
    np.testing.assert_allclose(coords[0], [frame.lon0_deg, frame.lat0_deg, frame.h0_m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(coords[1:, 2], frame.h0_m + sim.mission.cruise_altitude_m, rtol=0, atol=1e-9)
    kml = paths[".kml"].read_text()
    assert kml.count("<Placemark>") == len(flight.names) + 1 and "<LineString>" in kml
    assert f"visit 1 of {len(flight.names)}" in kml


def test_export_refuses_local_targets_and_unknown_kinds_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    assert planner_main([str(REPO / "scenarios" / "paper_example.yaml"), "--export", str(out / "m.plan")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "targets: local x/y targets have no longitude and latitude" in err
    assert planner_main([str(KAIFENG), "--export", str(out / "m.plan"), "--export", str(out / "m.gpx")]) == 2
    err = capsys.readouterr().err
    assert err == f"python -m planner: error: --export {out / 'm.gpx'}: expected a file ending in .plan, .waypoints, .geojson, .kml\n"
    assert planner_main([str(KAIFENG), "--export", str(out / "no" / "m.plan")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert list(out.iterdir()) == []


def test_an_unwritable_export_is_refused_before_the_scenario_is_read(tmp_path, capsys):
    # /proc exists but takes no files: only creating one finds that (planner.cli_support.unwritable).
    # The scenario does not exist: the export's problem is the one reported, so it was checked first.
    missing = tmp_path / "missing.yaml"
    assert planner_main([str(missing), "--export", "/proc/m.plan"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m planner: error: --export /proc/m.plan: cannot write (") and err.count("\n") == 1
    assert planner_main([str(missing), "--export", str(tmp_path / "m.plan")]) == 2  # then the scenario's
    assert capsys.readouterr().err == f"python -m planner: error: {missing}: file not found\n"
    assert list(tmp_path.iterdir()) == []


def test_an_export_with_a_closed_stdout_writes_its_files_and_ends_quietly(tmp_path):
    read, write = os.pipe()
    os.close(read)  # the reader of stdout has gone before anything is written (as with "| true")
    out = tmp_path / "m.plan"
    try:
        done = subprocess.run([sys.executable, "-m", "planner", str(KAIFENG), "-a", "improved_prim", "--export", str(out)],
                              stdout=write, stderr=subprocess.PIPE, text=True, cwd=REPO, timeout=120)
    finally:
        os.close(write)
    sim = load_sim_scenario(KAIFENG)
    flight = plan_flight(sim, "improved_prim")
    assert done.returncode == 141  # 128 + SIGPIPE
    assert done.stderr == f"python -m planner: wrote {out}: take-off, {len(flight.names)} waypoints, LAND\n"
    geo = dict(zip(sim.scenario.targets.names, sim.scenario.targets.geodetic))  # the whole mission, in the flight's order
    np.testing.assert_allclose(read_mission_file(out).coords[:, :2], [geo[name][:2] for name in flight.names],
                               rtol=0, atol=DEG)


def test_export_follows_the_command_lines_endpoints(tmp_path, capsys):
    paths = _export(tmp_path, KAIFENG, "--endpoints", "closed", "--start", "E")
    sim = load_sim_scenario(KAIFENG)
    flight = plan_flight(sim, "improved_prim")
    assert flight.names[0] != "E"  # the scenario's own plan starts elsewhere
    plan = read_mission_file(paths[".plan"])  # a closed tour from E, flown back to it
    e = sim.scenario.targets.geodetic[sim.scenario.targets.names.index("E")]
    np.testing.assert_allclose(plan.coords[[0, -1], :2], [e[:2], e[:2]], rtol=0, atol=DEG)
    assert len(plan.names) == len(sim.scenario.targets) + 1
    back = read_mission_file(paths[".geojson"])  # each target once, E at its first visit
    assert back.names[0] == "E" and sorted(back.names) == sorted(sim.scenario.targets.names)


# -- CSV, GeoJSON shapes, scenario keys ------------------------------------------------


def test_csv_geodetic_and_local_and_geojson_shapes_agree(tmp_path):
    rng = np.random.default_rng(13)
    n = 500
    lon, lat, h = (list(map(float, a)) for a in (114.3 + 0.01 * rng.random(n), 34.8 + 0.01 * rng.random(n),
                                                  10 * rng.random(n)))
    csv_path = tmp_path / "t.csv"
    csv_path.write_text("\ufeffName, LAT ,lon,h\n" + "".join(f"p{i},{lat[i]!r},{lon[i]!r},{h[i]!r}\n" for i in range(n)),
                        encoding="utf-8")
    a = read_mission_file(csv_path)
    gj = tmp_path / "t.geojson"
    gj.write_text(json.dumps({"type": "MultiPoint", "coordinates": [[lon[i], lat[i], h[i]] for i in range(n)]}))
    b = read_mission_file(gj)
    assert a.kind == b.kind == "geodetic" and len(a.names) == len(b.names) == n
    assert a.names[:2] == ("p0", "p1") and b.names[:2] == ("0-0", "0-1")
    np.testing.assert_array_equal(a.coords, np.column_stack([lon, lat, h]))  # repr round-trips a float exactly
    np.testing.assert_array_equal(b.coords, a.coords)
    local = tmp_path / "l.csv"
    local.write_text("x,y\n0,0\n30,40\n", encoding="utf-8")
    s = load_scenario(local)
    assert s.targets.kind == "local" and s.targets.names == ("0", "1")
    np.testing.assert_array_equal(s.targets.enu_m, [[0, 0, 0], [30, 40, 0]])


def test_geojson_feature_names_default_to_the_index_and_other_geometries_are_noted(tmp_path):
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "A"}, "geometry": {"type": "Point", "coordinates": [114.3, 34.8]}},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [114.31, 34.81, 7.5]}},
        {"type": "Feature", "properties": None, "geometry": {"type": "Polygon", "coordinates": []}},
        {"type": "Feature", "properties": {"name": 7}, "geometry": {"type": "MultiPoint",
                                                                     "coordinates": [[114.32, 34.82], [114.33, 34.83]]}},
    ]}
    path = tmp_path / "t.json"  # .json: GeoJSON unless it says fileType Plan
    path.write_text(json.dumps(doc))
    got = read_mission_file(path)
    assert got.names == ("A", "1", "7-0", "7-1")
    np.testing.assert_array_equal(got.coords[:2], [[114.3, 34.8, 0.0], [114.31, 34.81, 7.5]])
    assert any("Polygon geometry: skipped" in n for n in got.notes)


def test_a_scenario_takes_its_targets_from_a_file_with_flight_sections_and_its_own_home(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "survey.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": n}, "geometry": {"type": "Point", "coordinates": c}}
        for n, c in (("A", [114.3194, 34.8249]), ("B", [114.3191, 34.8253]), ("C", [114.3191, 34.8257]))]}))
    scenario = tmp_path / "s.yaml"
    scenario.write_text("home: {lon: 114.3190, lat: 34.8250}\ntargets: {file: data/survey.geojson}\n"
                        "planner: {algorithm: exact}\nmission: {cruise_altitude_m: 40, return_home: true}\n")
    sim = load_sim_scenario(scenario)
    assert sim.scenario.targets.names == ("A", "B", "C") and sim.mission.cruise_altitude_m == 40
    assert (sim.scenario.frame.lon0_deg, sim.scenario.frame.lat0_deg) == (114.3190, 34.8250)
    plan = plan_flight(sim)
    assert sorted(plan.names) == ["A", "B", "C"] and plan.return_home


def test_as_python_m_sim_run_flies_a_geojson_file(tmp_path):
    """One short flight from a mission file, end to end (two targets 20 m apart)."""
    path = tmp_path / "hop.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": n}, "geometry": {"type": "Point", "coordinates": c}}
        for n, c in (("A", [114.3194, 34.8249]), ("B", [114.31962, 34.8249]))]}))
    p = subprocess.run([sys.executable, "-m", "sim.run", str(path), "--out", str(tmp_path / "hop.rrd"),
                        "--summary", str(tmp_path / "hop.json")], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    summary = json.loads((tmp_path / "hop.json").read_text())
    assert summary["targets_reached"] == summary["targets_total"] == 2
