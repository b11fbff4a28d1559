"""Mission files in and out: QGroundControl ``.plan``, QGC WPL 110, GeoJSON, KML, CSV.

Import (chosen by extension, or content for ``.json`` and ``.txt``)::

    from planner.missionfiles import read_mission_file
    imported = read_mission_file("survey.geojson")   # ImportedTargets: names, coords, home, notes

``python -m planner FILE`` and ``python -m sim.run FILE`` take such a file as a scenario
of its targets alone (every other key at its default), and a scenario YAML takes its
targets from one with ``targets: {file: survey.geojson}`` (the path relative to the
scenario; ``format`` overrides the extension). Export (by extension: ``.plan``,
``.waypoints``, ``.geojson``, ``.kml``)::

    python -m planner SCENARIO.yaml --export mission.plan --export mission.kml

writes the flight's mission (:mod:`planner.missionfiles.mission`). Every problem raises
:class:`MissionFileError` (a :class:`planner.scenario.ScenarioError`): one line naming the
file and the item or field. The format modules load on first use (pymavlink, fastkml).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import planner.scenario as _scenario  # MAX_TARGETS read at call time (tests lower it)
from planner.missionfiles.common import DEFAULT_CRUISE_ALTITUDE_M, ImportedTargets, MissionFileError
from planner.scenario import ScenarioError, describe

# Format name -> module of planner.missionfiles with read(path, cruise_altitude_m) (and write(path, mission)).
FORMATS = {"plan": "qgc_plan", "wpl": "qgc_wpl", "geojson": "geojson_file", "kml": "kml_file", "csv": "csv_file"}
READ_EXTENSIONS = {".plan": "plan", ".waypoints": "wpl", ".wpl": "wpl", ".geojson": "geojson", ".kml": "kml",
                   ".csv": "csv"}
WRITE_EXTENSIONS = {".plan": "plan", ".waypoints": "wpl", ".geojson": "geojson", ".kml": "kml"}
TARGETS_FILE_KEYS = ("file", "format")

__all__ = ["DEFAULT_CRUISE_ALTITUDE_M", "FORMATS", "ImportedTargets", "MissionFileError", "file_format",
           "is_mission_file", "read_mission_file", "targets_from_key", "write_mission_file"]


def file_format(path: str | Path) -> str | None:
    """The mission-file format of ``path`` (a key of :data:`FORMATS`), or None for a scenario YAML.

    By extension; ``.json`` is a ``.plan`` when its text says ``"fileType": "Plan"``, else
    GeoJSON; ``.txt`` is WPL when its first line is ``QGC WPL ...`` (ArduPilot's autotest
    missions), else not a mission file.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext in READ_EXTENSIONS:
        return READ_EXTENSIONS[ext]
    if ext in (".json", ".txt"):
        try:
            with path.open("r", encoding="utf-8", errors="replace") as f:
                head = f.read(4096)
        except OSError:
            return "geojson" if ext == ".json" else None
        if ext == ".txt":
            return "wpl" if head.lstrip("\ufeff").startswith("QGC WPL") else None
        return "plan" if '"fileType"' in head and '"Plan"' in head else "geojson"
    return None


def is_mission_file(path: str | Path) -> bool:
    return file_format(path) is not None


def _module(fmt: str):
    return importlib.import_module(f"planner.missionfiles.{FORMATS[fmt]}")


def read_mission_file(path: str | Path, fmt: str | None = None,
                      cruise_altitude_m: float = DEFAULT_CRUISE_ALTITUDE_M) -> ImportedTargets:
    """Read a mission file's targets.

    Args:
        path: the file.
        fmt: a key of :data:`FORMATS`; default: :func:`file_format`.
        cruise_altitude_m: where a target without an altitude goes, m above home.

    Raises:
        MissionFileError: any problem, naming the file and the item or field.
    """
    path = Path(path)
    fmt = fmt or file_format(path)
    if fmt not in FORMATS:
        raise MissionFileError(path, "", f"not a mission file: expected one of {', '.join(READ_EXTENSIONS)}")
    return _module(fmt).read(path, cruise_altitude_m)


def targets_from_key(scenario_path: Path, doc: dict) -> ImportedTargets:
    """The targets of a scenario whose ``targets`` is ``{file: PATH[, format: NAME]}``.

    The path is relative to the scenario's directory. A target without an altitude goes
    to the scenario's ``mission.cruise_altitude_m`` when that is a number (the flight
    validates it), else to the default.

    Raises:
        ScenarioError: a bad ``targets`` mapping (naming the scenario), or
        MissionFileError: a bad file (naming that file).
    """
    value = doc["targets"]
    if "file" not in value:
        raise ScenarioError(scenario_path, "targets", "expected a list of targets, got a mapping without "
                            "file (a mapping {file: PATH} reads them from a mission file)")
    for key in value:
        if key not in TARGETS_FILE_KEYS:
            raise ScenarioError(scenario_path, f"targets.{key}",
                                f"unknown key; expected a list of targets, or a mapping of {', '.join(TARGETS_FILE_KEYS)}")
    name = value.get("file")
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(scenario_path, "targets.file", f"expected a file name, got {describe(name)}")
    fmt = value.get("format")
    if fmt is not None and fmt not in FORMATS:
        raise ScenarioError(scenario_path, "targets.format", f"expected one of {', '.join(FORMATS)}, got {fmt!r}"[:120])
    path = scenario_path.parent / name
    fmt = fmt or file_format(path)
    if fmt is None:
        raise ScenarioError(scenario_path, "targets.file", f"{name!r}: not a mission file; expected one of "
                            f"{', '.join(READ_EXTENSIONS)} (or format)")
    return read_mission_file(path, fmt, _cruise_altitude(doc.get("mission")))


def _cruise_altitude(mission: Any) -> float:
    value = mission.get("cruise_altitude_m") if isinstance(mission, dict) else None
    if isinstance(value, (int, float)) and not isinstance(value, bool) and 1.0 <= value <= 10_000.0:
        return float(value)
    return DEFAULT_CRUISE_ALTITUDE_M


def export_format(path: str | Path) -> str | None:
    """The format an export to ``path`` writes (by extension), or None."""
    return WRITE_EXTENSIONS.get(Path(path).suffix.lower())


def write_mission_file(path: str | Path, mission) -> None:
    """Write an :class:`planner.missionfiles.mission.ExportMission` in the format of ``path``'s extension."""
    path = Path(path)
    fmt = export_format(path)
    if fmt is None:
        raise ValueError(f"{path}: expected one of {', '.join(WRITE_EXTENSIONS)}")
    _module(fmt).write(path, mission)


# -- the hooks of planner.scenario and the command lines -------------------------------


def scenario_doc(path: Path) -> dict | None:
    """The scenario a mission file stands for (its targets, every other key at its
    default), or None when ``path`` is a scenario YAML."""
    return {"targets": {"file": path.name}} if is_mission_file(path) else None


def scenario_targets(scenario_path: Path, doc: dict) -> ImportedTargets | None:
    """A scenario's targets read from the file its ``targets: {file: ...}`` names, their
    count checked and each note prefixed with the file's name; None for a targets list."""
    if not isinstance(doc.get("targets"), dict):
        return None
    imported = targets_from_key(scenario_path, doc)
    n = len(imported.names)
    what = "targets (waypoints with a position)" if imported.kind == "geodetic" else "targets"
    if n < 2:
        raise MissionFileError(imported.path, "", f"expected at least 2 {what}, got {n}")
    if n > _scenario.MAX_TARGETS:
        raise MissionFileError(imported.path, "", f"expected at most {_scenario.MAX_TARGETS} targets, got {n}")
    notes = tuple(f"{imported.path}: {note}" for note in imported.notes)
    return ImportedTargets(imported.path, imported.names, imported.kind, imported.coords, imported.home, notes)


def export_mission_files(scenario, paths: list[str], *, settings=None, endpoints_given: bool | None = None,
                         algorithm: str | None = None, seed: int = 0, planner=None) -> list[str]:
    """Write the flight's mission to every path (kind by extension); one line per file written.

    Everything is checked before anything is written: the extensions, the directories,
    that the targets are geodetic, that the planner agrees.

    Args:
        scenario: a loaded :class:`planner.scenario.Scenario`.
        paths: the files to write.
        settings, endpoints_given: the mission settings and whether ``planner.endpoints``
            is given; default: read from the scenario's file (defaults for a mission file).
        algorithm, seed: the planner algorithm (default: the scenario's) and best's seed.
        planner: a :class:`planner.scenario.PlannerConfig` overriding the scenario's
            endpoints (the command line's ``--endpoints``/``--start``); it counts as given.

    Raises:
        ScenarioError, PlannerError: nothing written.
    """
    from dataclasses import replace

    from planner.cli_support import writable_problem
    from planner.missionfiles.mission import build_mission, settings_from_doc
    from planner.problem import PlannerError

    for p in paths:
        if export_format(p) is None:
            raise PlannerError(f"--export {p}: expected a file ending in {', '.join(WRITE_EXTENSIONS)}")
        problem = writable_problem(Path(p), "--export")
        if problem:
            raise PlannerError(problem)
    if settings is None:
        doc = scenario_doc(scenario.path) or _scenario.read_yaml(scenario.path)
        settings, given = settings_from_doc(scenario.path, doc)
        endpoints_given = given if endpoints_given is None else endpoints_given
    if planner is not None:
        scenario, endpoints_given = replace(scenario, planner=planner), True
    mission = build_mission(scenario, settings, bool(endpoints_given), algorithm, seed)
    done = []
    for p in paths:
        try:
            write_mission_file(p, mission)
        except OSError as err:
            raise PlannerError(f"--export {p}: cannot write ({err.__class__.__name__}: {err.strerror})") from None
        end = "RTL" if settings.return_home else "LAND"
        done.append(f"wrote {p}: take-off, {len(mission.names)} waypoints, {end}")
    return done

