"""Scenario loading: defaults, coordinates, and one clear error for each kind of bad input."""

import re
from pathlib import Path

import numpy as np
import pytest

from paper_data import TABLE_1_POINTS, TABLE_4_KAIFENG
from planner.geodesy import LocalENU
from planner.problem import Endpoints
import planner.scenario as scenario_module
from planner.scenario import ScenarioError, load_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


def write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


MINIMAL = """
targets:
  - {name: a, x: 0, y: 0}
  - {name: b, x: 3, y: 4}
"""


def test_a_file_with_only_targets_is_valid_with_documented_defaults(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL, "only_targets.yaml"))
    assert s.name == "only_targets"
    assert s.description == ""
    assert s.planner.algorithm == "improved_prim"
    assert s.planner.endpoints is Endpoints.FREE and s.planner.start is None
    assert s.targets.names == ("a", "b")
    assert s.targets.kind == "local" and s.frame is None
    assert np.allclose(s.targets.enu_m, [[0, 0, 0], [3, 4, 0]])
    assert np.allclose(s.home_enu_m, [0, 0, 0])


def test_kaifeng_targets_are_table_4_in_an_enu_frame_at_the_first_target():
    s = load_scenario(SCENARIOS / "kaifeng.yaml")
    assert s.targets.names == tuple(TABLE_4_KAIFENG)
    assert np.allclose(s.targets.geodetic[:, :2], list(TABLE_4_KAIFENG.values()))
    assert np.allclose(s.targets.geodetic[:, 2], 0.0)
    assert s.frame == LocalENU(114.3194, 34.8249, 0.0)
    assert np.allclose(s.targets.enu_m[0], 0.0, atol=1e-6)
    # B is 0.0003 deg west and 0.0004 deg north of A: about 27 m west, 44 m north.
    east, north, _ = s.targets.enu_m[1]
    assert east == pytest.approx(-0.0003 * np.pi / 180 * 6384e3 * np.cos(np.radians(34.825)), rel=2e-3)
    assert north == pytest.approx(0.0004 * np.pi / 180 * 6357.6e3, rel=2e-3)


def test_paper_example_is_table_1():
    s = load_scenario(SCENARIOS / "paper_example.yaml")
    assert s.targets.names == tuple(f"V{i}" for i in range(1, 11))
    assert np.array_equal(s.targets.enu_m[:, :2], TABLE_1_POINTS)


def test_home_sets_the_enu_origin(tmp_path):
    s = load_scenario(write(tmp_path, """
home: {lon: 114.3, lat: 34.8, h: 10}
targets:
  - {name: a, lon: 114.3, lat: 34.8, h: 10}
  - {name: b, lon: 114.31, lat: 34.8}
"""))
    assert np.allclose(s.targets.enu_m[0], 0.0, atol=1e-6)
    assert s.targets.enu_m[1, 2] < -9.9  # b is on the ellipsoid, 10 m below home


def test_planner_section(tmp_path):
    s = load_scenario(write(tmp_path, MINIMAL + "planner: {algorithm: best, endpoints: closed, start: b}\n"))
    assert (s.planner.algorithm, s.planner.endpoints, s.planner.start) == ("best", Endpoints.CLOSED, 1)
    s = load_scenario(write(tmp_path, MINIMAL + "planner: {endpoints: fixed_start}\n"))
    assert s.planner.start == 0


TARGETS_OK = "  - {name: a, lon: 114.3, lat: 34.8}\n  - {name: b, lon: 114.31, lat: 34.81}\n"

BAD = {
    "unknown top-level key": ("tragets: []\n" + "targets:\n" + TARGETS_OK, "tragets"),
    "unknown target key": ("targets:\n  - {name: a, lon: 1, lat: 2, alt: 3}\n  - {name: b, lon: 1, lat: 3}\n", "targets[0].alt"),
    "missing targets": ("name: x\n", "targets"),
    "targets not a list": ("targets: {a: 1}\n", "targets"),
    "one target": ("targets:\n  - {name: a, x: 0, y: 0}\n", "targets"),
    "no targets": ("targets: []\n", "targets"),
    "missing latitude": ("targets:\n  - {name: a, lon: 114.3}\n  - {name: b, lon: 114.3, lat: 34.8}\n", "targets[0].lat"),
    "missing y": ("targets:\n  - {name: a, x: 1}\n  - {name: b, x: 2, y: 0}\n", "targets[0].y"),
    "no coordinates": ("targets:\n  - {name: a}\n  - {name: b, x: 2, y: 0}\n", "targets[0]"),
    "non-numeric longitude": ("targets:\n  - {name: a, lon: east, lat: 34.8}\n" + TARGETS_OK, "targets[0].lon"),
    "boolean coordinate": ("targets:\n  - {name: a, x: yes, y: 0}\n  - {name: b, x: 2, y: 0}\n", "targets[0].x"),
    "NaN": ("targets:\n  - {name: a, x: .nan, y: 0}\n  - {name: b, x: 2, y: 0}\n", "targets[0].x"),
    "infinity": ("targets:\n  - {name: a, x: 0, y: -.inf}\n  - {name: b, x: 2, y: 0}\n", "targets[0].y"),
    "latitude out of range": ("targets:\n  - {name: a, lon: 114.3, lat: 91}\n" + TARGETS_OK, "targets[0].lat"),
    "longitude out of range": ("targets:\n  - {name: a, lon: 181, lat: 34}\n" + TARGETS_OK, "targets[0].lon"),
    "duplicate names": ("targets:\n" + TARGETS_OK + "  - {name: a, lon: 114.32, lat: 34.8}\n", "targets[2].name"),
    "missing name": ("targets:\n  - {lon: 114.3, lat: 34.8}\n" + TARGETS_OK, "targets[0].name"),
    "doubled coordinate kinds": ("targets:\n  - {name: a, lon: 114.3, lat: 34.8, x: 0}\n" + TARGETS_OK, "targets[0]"),
    "mixed coordinate kinds": ("targets:\n" + TARGETS_OK + "  - {name: c, x: 0, y: 0}\n", "targets[2]"),
    "target not a mapping": ("targets:\n  - [114.3, 34.8]\n" + TARGETS_OK, "targets[0]"),
    "bad algorithm": ("planner: {algorithm: dijkstra}\ntargets:\n" + TARGETS_OK, "planner.algorithm"),
    "bad endpoints": ("planner: {endpoints: loop}\ntargets:\n" + TARGETS_OK, "planner.endpoints"),
    "unknown start": ("planner: {endpoints: closed, start: z}\ntargets:\n" + TARGETS_OK, "planner.start"),
    "start on a free path": ("planner: {start: a}\ntargets:\n" + TARGETS_OK, "planner.start"),
    "home of the other kind": ("home: {x: 0, y: 0}\ntargets:\n" + TARGETS_OK, "home"),
    "name not a string": ("name: [1]\ntargets:\n" + TARGETS_OK, "name"),
    "not a mapping": ("- 1\n- 2\n", ""),
    "empty file": ("", ""),
    "malformed YAML": ("targets: [\n", ""),
    "duplicate YAML key": ("targets: []\ntargets:\n" + TARGETS_OK, ""),
    "object-constructing tag": ("targets: !!python/object/apply:os.system ['echo pwned']\n", ""),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_names_the_file_and_the_field(tmp_path, case):
    text, field = BAD[case]
    path = write(tmp_path, text, "bad.yaml")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    err = info.value
    message = str(err)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert err.field == field
    if field:
        assert f": {field}: " in message


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="file not found"):
        load_scenario(tmp_path / "absent.yaml")


# -- the column-at-a-time validation of many targets (issue 15) --------------------------

_GOOD = [{"name": "A", "lon": 114.0, "lat": 34.0}, {"name": 7, "lon": 114.1, "lat": 34.1, "h": 5}]
_LOCAL = {"name": "L", "x": 0.0, "y": 0.0}
_FAULTS = {  # a third target after _GOOD: what the item-by-item loop refuses, in its words
    "targets[2].lon: expected a finite number, got an integer too large": {"name": "A", "lon": 10**400, "lat": 34.0},
    "targets[2].lon: expected a finite number, got nan": {"name": "A", "lon": float("nan"), "lat": 34.0},
    "targets[2].lon: expected a number, got a boolean": {"name": "A", "lon": True, "lat": 34.0},
    "targets[2].name: expected a string, got a boolean": {"name": True, "lon": 114.0, "lat": 34.0},
    "targets[2].name: duplicate name '7'": {"name": "7", "lon": 114.0, "lat": 34.0},
    "targets[2]: local coordinates, but the targets are geodetic": _LOCAL,
    "targets[2].lat: expected a number in [-90, 90], got 95": {"name": "A", "lon": 114.0, "lat": 95},
    "targets[2].name: expected a non-empty name": {"name": " ", "lon": 114.0, "lat": 34.0},
    "targets[2].name: missing": {"lon": 114.0, "lat": 34.0},
    "targets[2].alt: unknown key": {"name": "A", "lon": 114.0, "lat": 34.0, "alt": 3},
}


def _item_by_item(items):
    """The targets as the loop reads them, the column path switched off."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scenario_module, "_valid_targets", lambda items: None)
        return scenario_module.targets(items)


def test_many_valid_targets_are_read_by_columns_exactly_as_item_by_item():
    rng = np.random.default_rng(15)
    geodetic = [{"name": f"T{i}", "lon": float(lon), "lat": float(lat), **({"h": int(h)} if i % 2 else {})}
                for i, (lon, lat, h) in enumerate(zip(rng.uniform(-180, 180, 5000), rng.uniform(-90, 90, 5000),
                                                      rng.integers(-10, 500, 5000)))]
    local = [{"name": i, "x": float(x), "y": -1e9 * float(x)} for i, x in enumerate(rng.normal(size=300))]
    for items in (_GOOD, geodetic, local):
        columns = scenario_module._valid_targets(items)
        assert columns is not None
        names, kind, coords = columns
        loop_names, loop_kind, loop_coords = _item_by_item(items)
        assert (names, kind) == (loop_names, loop_kind) and np.array_equal(coords, loop_coords)


@pytest.mark.parametrize("words", list(_FAULTS))
def test_a_fault_leaves_the_columns_to_the_loop_which_names_it(words):
    items = [*_GOOD, _FAULTS[words]]
    assert scenario_module._valid_targets(items) is None
    with pytest.raises(ScenarioError, match=re.escape(words)):
        scenario_module.targets(items)
