"""Scenario files: the targets of a cruise and how to plan it, loaded from YAML.

A scenario is a YAML mapping. Only ``targets`` is required::

    name: kaifeng                # default: the file name without extension
    description: free text       # default: ""
    home: {lon: 114.3194, lat: 34.8249, h: 0}
                                 # take-off point and origin of the local ENU frame;
                                 # default: the first target
    planner:
      algorithm: improved_prim   # improved_prim | prim | exact | best
      endpoints: free            # free | fixed_start | closed
      start: A                   # target the route starts from (fixed_start, closed);
                                 # default: the first target
    targets:                     # at least 2, names unique
      - {name: A, lon: 114.3194, lat: 34.8249}      # geodetic: degrees, optional h in m
      - {name: B, lon: 114.3191, lat: 34.8253, h: 5}
    # or, for planar cases such as the paper's example, local metres east/north/up:
    #   - {name: V1, x: 42, y: 83}                 # optional z in m, default 0
    # or read from a mission file (planner.missionfiles): targets: {file: survey.plan}

A mission file given in place of the scenario (:func:`read_scenario_doc`) stands for a
scenario of its targets alone.

All targets use one coordinate kind, geodetic (CGCS2000 ``lon``/``lat``/``h``) or local
(``x``/``y``/``z`` in the ENU frame), and ``home`` uses the same kind. Any error raises
:class:`ScenarioError` whose message names the file and the field.

The flight's sections (``SIM_SECTIONS``) are left unread here: :mod:`sim.scenario`
validates them with the field checks below, for every command line (``python -m planner`` too).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core import yamlfile
from planner.geodesy import LocalENU, geodetic_to_ecef, geodetic_to_ecef_paper_eq1_as_printed
from planner.problem import Endpoints

ALGORITHM_NAMES = ("improved_prim", "prim", "exact", "best")
MAX_TARGETS = 100_000

# Top-level keys of the flight simulation (``python -m sim.run``), validated by sim.scenario.
SIM_SECTIONS = ("mission", "controller", "physics", "sensors", "wind", "recording", "seed", "faults", "estimator",
                "failsafe", "camera")
TOP_LEVEL_KEYS = ("name", "description", "home", "planner", "targets") + SIM_SECTIONS
PLANNER_KEYS = ("algorithm", "endpoints", "start")
GEODETIC_KEYS = ("lon", "lat", "h")
LOCAL_KEYS = ("x", "y", "z")
# Each coordinate's range: lon, lat in degrees; h in metres, from below the deepest ocean floor
# (-11 km) to the Karman line (100 km); local metres unbounded. The mission-file readers check theirs by it.
COORDINATE_RANGES = {"geodetic": {"lon": (-180.0, 180.0), "lat": (-90.0, 90.0), "h": (-11_000.0, 100_000.0)},
                     "local": dict.fromkeys(LOCAL_KEYS, (-math.inf, math.inf))}


class ScenarioError(ValueError):
    """A scenario that cannot be used. ``str(err)`` is one line: ``file: field: problem``.

    The field checks below raise it with no file (``path`` None, see :func:`fail`); the
    loader that runs them names its file with :func:`naming`.
    """

    def __init__(self, path: str | Path | None, field: str, problem: str) -> None:
        # One line whatever the file holds: a key or a value may contain a line break.
        self.path, self.field, self.problem = None if path is None else str(path), _one_line(field), _one_line(problem)
        super().__init__(f"{self.path}: {self.field}: {self.problem}" if field else f"{self.path}: {self.problem}")


def fail(field: str, problem: str) -> ScenarioError:
    """The error of a field of the file being read (which :func:`naming` names)."""
    return ScenarioError(None, field, problem)


@contextmanager
def naming(path: str | Path, error: type[ScenarioError] = ScenarioError) -> Iterator[None]:
    """Name ``path`` in the errors raised inside that name no file yet (raised again as ``error``)."""
    try:
        yield
    except ScenarioError as err:
        if err.path is not None:
            raise
        raise error(path, err.field, err.problem) from None


@dataclass(frozen=True)
class PlannerConfig:
    """How to plan: algorithm name, endpoint mode, start target index (or None)."""

    algorithm: str = "improved_prim"
    endpoints: Endpoints = Endpoints.FREE
    start: int | None = None


@dataclass(frozen=True)
class Targets:
    """Named target points.

    Attributes:
        names: target names, in file order.
        kind: ``"geodetic"`` or ``"local"``.
        geodetic: ``(n, 3)`` lon (deg), lat (deg), h (m), or None for local targets.
        enu_m: ``(n, 3)`` east, north, up in metres in the scenario's ENU frame.
    """

    names: tuple[str, ...]
    kind: str
    geodetic: NDArray | None
    enu_m: NDArray

    def __len__(self) -> int:
        return len(self.names)

    def ecef_m(self, geodesy: str = "pyproj") -> NDArray:
        """ECEF coordinates ``(n, 3)`` in metres (geodetic targets only).

        Args:
            geodesy: ``"pyproj"`` (correct) or ``"paper-eq1"`` (the paper's equation (1)
                as printed, typo included).
        """
        if self.geodetic is None:
            raise ValueError("local targets have no ECEF coordinates")
        lon, lat, h = self.geodetic.T
        if geodesy == "pyproj":
            return geodetic_to_ecef(lon, lat, h)
        if geodesy == "paper-eq1":
            return geodetic_to_ecef_paper_eq1_as_printed(lon, lat, h)
        raise ValueError(f"geodesy must be 'pyproj' or 'paper-eq1', got {geodesy!r}")


@dataclass(frozen=True)
class Scenario:
    """A loaded, validated scenario.

    Attributes:
        path: the file it came from.
        name, description: labels.
        frame: the local ENU frame (geodetic scenarios), origin at ``home``; None for
            local scenarios, whose coordinates already are ENU.
        home_enu_m: ``(3,)`` take-off point in ENU metres.
        planner: planning configuration.
        targets: the targets.
        notes: what reading a mission file skipped or interpreted (planner.missionfiles), one line each.
    """

    path: Path
    name: str
    description: str
    frame: LocalENU | None
    home_enu_m: NDArray
    planner: PlannerConfig
    targets: Targets
    notes: tuple[str, ...] = ()


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file safely (no object-constructing tags, no duplicate keys).

    Raises:
        ScenarioError: a missing or unreadable file, malformed YAML.
    """
    try:
        return yamlfile.read_yaml(path)
    except yamlfile.YamlFileError as err:
        raise ScenarioError(path, "", err.problem) from None


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file (the flight's sections are not read here).

    Raises:
        ScenarioError: any problem, with the file and the field named.
    """
    path = Path(path)
    return scenario_from_doc(path, read_scenario_doc(path))


def read_scenario_doc(path: Path) -> Any:
    """A scenario file's YAML; for a mission file (planner.missionfiles), the scenario it
    stands for: its targets, every other key at its default."""
    from planner import missionfiles  # here: it imports this module
    return missionfiles.scenario_doc(path) or read_yaml(path)


def scenario_from_doc(path: Path, doc: Any) -> Scenario:
    """:func:`load_scenario` of a file already read: ``doc`` is what :func:`read_scenario_doc` gave."""
    from planner import missionfiles  # here: it imports this module
    with naming(path):
        if not isinstance(doc, dict):
            raise fail("", f"expected a mapping with a 'targets' list, got {describe(doc)}")
        known_keys(doc, TOP_LEVEL_KEYS, "")
        name = string(doc.get("name", path.stem), "name")
        description = string(doc.get("description", ""), "description")
        if "targets" not in doc:
            raise fail("targets", "missing: expected a list of at least 2 targets")
        imported = missionfiles.scenario_targets(path, doc)  # targets: {file: ...}, else None
        if imported is None:
            names, kind, coords = targets(doc["targets"])
        else:
            names, kind, coords = list(imported.names), imported.kind, imported.coords
        if "home" in doc:
            home = point(doc["home"], "home", kind)
        else:  # the mission file's home, else the first target
            home = imported.home if imported is not None and imported.home is not None else coords[0]
        planner = planner_config(doc.get("planner"), names)
    if kind == "geodetic":
        frame = LocalENU(*home)
        enu = frame.to_enu(coords[:, 0], coords[:, 1], coords[:, 2])
        home_enu = np.zeros(3)
        geodetic = coords
    else:
        frame, enu, home_enu, geodetic = None, coords, np.asarray(home, dtype=float), None
    return Scenario(path, name, description, frame, home_enu, planner, Targets(tuple(names), kind, geodetic, enu),
                    imported.notes if imported is not None else ())


# -- field checks: each raises fail(field, problem) ------------------------------------


def known_keys(mapping: dict, allowed: tuple[str, ...], where: str) -> None:
    for key in mapping:
        if key not in allowed:
            field = f"{where}.{key}" if where else str(key)
            raise fail(field, f"unknown key; expected one of: {', '.join(allowed)}")


def require(mapping: dict, keys: tuple[str, ...], where: str) -> None:
    """Raise ``where.key: missing`` for the first of ``keys`` that ``mapping`` lacks."""
    for key in keys:
        if key not in mapping:
            raise fail(f"{where}.{key}", "missing")


def mapping(value: Any, field: str, allowed: tuple[str, ...] | None = None) -> dict:
    """A mapping (null reads as an empty one), of the ``allowed`` keys only where given."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise fail(field, f"expected a mapping, got {describe(value)}")
    if allowed is not None:
        known_keys(value, allowed, field)
    return value


def string(value: Any, field: str) -> str:
    if not isinstance(value, str):
        raise fail(field, f"expected a string, got {describe(value)}")
    return value


def file_name(value: Any, field: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise fail(field, f"expected a file name, got {describe(value)}")
    return value


def choice(value: Any, field: str, choices: tuple[str, ...]) -> str:
    """One of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise fail(field, f"expected one of {', '.join(choices)}, got {_show(value)}")
    return value


def real(value: Any, field: str) -> float:
    """A YAML number as a float (infinite and NaN ones too)."""
    # bool is an int in Python, and YAML turns 'yes' into True: neither is a number.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(field, f"expected a number, got {describe(value)}")
    try:
        return float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise fail(field, "expected a finite number, got an integer too large for a float") from None


def number(value: Any, field: str, lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> float:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    x = real(value, field)
    if not math.isfinite(x):
        raise fail(field, f"expected a finite number, got {value}")
    if (x <= lo if lo_open else x < lo) or x > hi:
        if hi == math.inf:
            wanted = f"> {lo:g}" if lo_open else f">= {lo:g}"
        else:
            wanted = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"
        raise fail(field, f"expected a number {wanted}, got {value}")
    return x


def point(item: Any, field: str, kind: str | None = None) -> tuple[float, float, float]:
    """A geodetic or local point mapping (its ``name`` not checked here)."""
    if not isinstance(item, dict):
        raise fail(field, f"expected a mapping with lon/lat or x/y, got {describe(item)}")
    known_keys(item, ("name",) + GEODETIC_KEYS + LOCAL_KEYS, field)
    has_geo = any(k in item for k in GEODETIC_KEYS)
    has_loc = any(k in item for k in LOCAL_KEYS)
    if has_geo and has_loc:
        raise fail(field, "both lon/lat/h and x/y/z given; expected one coordinate kind")
    if not has_geo and not has_loc:
        raise fail(field, "no coordinates; expected lon and lat, or x and y")
    this = "geodetic" if has_geo else "local"
    if kind is not None and this != kind:
        raise fail(field, f"{this} coordinates, but the targets are {kind}: expected one kind")
    keys = COORDINATE_RANGES[this]
    require(item, tuple(keys)[:2], field)  # the third (height) defaults to 0
    return tuple(number(item.get(k, 0.0), f"{field}.{k}", lo, hi) for k, (lo, hi) in keys.items())


def target_count(n: int, field: str, what: str = "targets") -> None:
    """Refuse fewer than 2 or more than ``MAX_TARGETS`` targets."""
    if not 2 <= n <= MAX_TARGETS:
        wanted = "at least 2" if n < 2 else f"at most {MAX_TARGETS}"
        raise fail(field, f"expected {wanted} {what}, got {n}")


def unique_name(name: str, field: str, seen: dict[str, str], label: str | None = None) -> None:
    """Refuse an empty name, or one of ``seen`` (name -> where it was given); else add it
    there, as given at ``label`` (default: ``field``)."""
    if not name.strip():
        raise fail(field, "expected a non-empty name")
    if name in seen:
        raise fail(field, f"duplicate name {name!r} (also {seen[name]})")
    seen[name] = field if label is None else label


def targets(value: Any) -> tuple[list[str], str, NDArray]:
    """The targets' names, coordinate kind and coordinates ``(n, 3)``.

    A list that passes every check is validated column by column (:func:`_valid_targets`:
    100,000 targets in about 0.1 s); otherwise the targets are read one by one, and the
    first that fails says why in one line.
    """
    if not isinstance(value, list):
        raise fail("targets", f"expected a list of targets, got {describe(value)}")
    target_count(len(value), "targets")
    if (valid := _valid_targets(value)) is not None:
        return valid
    seen: dict[str, str] = {}
    kind: str | None = None
    coords = []
    for i, item in enumerate(value):
        field = f"targets[{i}]"
        if isinstance(item, dict) and "name" not in item:
            raise fail(f"{field}.name", "missing: every target needs a name")
        coords.append(point(item, field, kind))
        kind = kind or ("geodetic" if any(k in item for k in GEODETIC_KEYS) else "local")
        name = item["name"]
        if isinstance(name, bool) or not isinstance(name, (str, int)):
            raise fail(f"{field}.name", f"expected a string, got {describe(name)}")
        unique_name(str(name), f"{field}.name", seen, field)
    return list(seen), kind, np.array(coords, dtype=float)


def _valid_targets(items: list) -> tuple[list[str], str, NDArray] | None:
    """The targets of :func:`targets`, if every one passes the checks of its loop (the same
    checks, a column at a time, with numpy for the ranges); None at the first doubt, for
    the loop to find and name the fault."""
    first = items[0]
    if type(first) is not dict:
        return None
    kind = "geodetic" if any(k in first for k in GEODETIC_KEYS) else "local"
    ranges = COORDINATE_RANGES[kind]
    keys = tuple(ranges)
    allowed = {"name", *keys}
    required = {"name", *keys[:2]}  # the third (height) defaults to 0
    if not all(type(item) is dict and required <= item.keys() <= allowed for item in items):
        return None
    names = [item["name"] for item in items]
    if not all(type(name) is str or type(name) is int for name in names):  # bool is not int here
        return None
    names = [str(name) for name in names]
    if not all(name.strip() for name in names) or len(set(names)) != len(names):
        return None
    columns = []
    for k, (lo, hi) in ranges.items():
        column = [item.get(k, 0.0) for item in items]
        if not all(type(x) is float or type(x) is int for x in column):
            return None
        try:
            x = np.array(column, dtype=float)
        except OverflowError:  # an integer of hundreds of digits
            return None
        if not (np.isfinite(x) & (x >= lo) & (x <= hi)).all():
            return None
        columns.append(x)
    return names, kind, np.column_stack(columns)


def planner_config(value: Any, names: list[str]) -> PlannerConfig:
    """The ``planner`` section."""
    d = mapping(value, "planner", PLANNER_KEYS)
    algorithm = choice(d.get("algorithm", PlannerConfig.algorithm), "planner.algorithm", ALGORITHM_NAMES)
    endpoints = Endpoints(choice(d.get("endpoints", PlannerConfig.endpoints.value), "planner.endpoints",
                                 tuple(e.value for e in Endpoints)))
    start = None
    if "start" in d:
        if endpoints is Endpoints.FREE:
            raise fail("planner.start", "a start needs endpoints fixed_start or closed")
        raw_start = d["start"]
        label = str(raw_start) if isinstance(raw_start, (str, int)) and not isinstance(raw_start, bool) else None
        if label not in names:
            raise fail("planner.start", f"expected a target name, got {_show(raw_start)}")
        start = names.index(label)
    elif endpoints is not Endpoints.FREE:
        start = 0
    return PlannerConfig(algorithm, endpoints, start)


def describe(value: Any) -> str:
    """A short description of a YAML value's type, for error messages."""
    if value is None:
        return "nothing (null)"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a mapping"}.get(type(value), type(value).__name__)


def _show(value: Any) -> str:
    """A scalar as written (repr), anything else by its kind: a list may be an alias bomb
    of a billion items, which repr would try to spell out."""
    if value is None or isinstance(value, (str, int, float)):
        text = repr(value)
        return text if len(text) <= 80 else text[:77] + "..."
    return describe(value)


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")
