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
file and the item or field. The format modules load on first use (fastkml with the KML
one); MAVLink's numbers and names (pymavlink's dialect) load with the package.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

from planner.missionfiles.common import (CRUISE_ALTITUDE_RANGE_M, DEFAULT_CRUISE_ALTITUDE_M, ImportedTargets,
                                         MissionFileError)
from planner.scenario import ScenarioError, choice, fail, file_name, known_keys, naming, number, target_count

# Format name -> module of planner.missionfiles with read(path, cruise_altitude_m) (and write(path, mission)).
FORMATS = {"plan": "qgc_plan", "wpl": "qgc_wpl", "geojson": "geojson_file", "kml": "kml_file", "csv": "csv_file"}
READ_EXTENSIONS = {".plan": "plan", ".waypoints": "wpl", ".wpl": "wpl", ".geojson": "geojson", ".kml": "kml",
                   ".csv": "csv"}
WRITE_EXTENSIONS = {".plan": "plan", ".waypoints": "wpl", ".geojson": "geojson", ".kml": "kml"}
TARGETS_FILE_KEYS = ("file", "format")

__all__ = ["CRUISE_ALTITUDE_RANGE_M", "DEFAULT_CRUISE_ALTITUDE_M", "FORMATS", "ImportedTargets", "MissionFileError",
           "export_format", "export_mission_files", "file_format", "is_mission_file", "read_mission_file",
           "targets_from_key", "write_mission_file"]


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
    with naming(scenario_path):
        value = doc["targets"]  # a mapping (a list is the scenario's own targets)
        if "file" not in value:
            raise fail("targets", "expected a list of targets, got a mapping without file "
                       "(a mapping {file: PATH} reads them from a mission file)")
        known_keys(value, TARGETS_FILE_KEYS, "targets")
        name = file_name(value["file"], "targets.file")
        fmt = choice(value["format"], "targets.format", tuple(FORMATS)) if "format" in value else None
        path = scenario_path.parent / name
        fmt = fmt or file_format(path)
        if fmt is None:
            raise fail("targets.file", f"{name!r}: not a mission file; expected one of {', '.join(READ_EXTENSIONS)} "
                       "(or format)")
    return read_mission_file(path, fmt, _cruise_altitude(doc.get("mission")))


def _cruise_altitude(mission: Any) -> float:
    """The scenario's ``mission.cruise_altitude_m`` where it is a valid one (sim.scenario
    reports a bad one, naming the field), else the default."""
    value = mission.get("cruise_altitude_m", DEFAULT_CRUISE_ALTITUDE_M) if isinstance(mission, dict) else None
    try:
        return number(value, "mission.cruise_altitude_m", *CRUISE_ALTITUDE_RANGE_M)
    except ScenarioError:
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
    with naming(imported.path, MissionFileError):
        what = "targets (waypoints with a position)" if imported.kind == "geodetic" else "targets"
        target_count(len(imported.names), "", what)
    notes = tuple(f"{imported.path}: {note}" for note in imported.notes)
    return ImportedTargets(imported.path, imported.names, imported.kind, imported.coords, imported.home, notes)


def export_mission_files(scenario, paths: list[str], settings, endpoints_given: bool, *,
                         algorithm: str | None = None, seed: int = 0, firmware: str = "px4") -> list[str]:
    """Write the flight's mission to every path (kind by extension); one line per file written.

    The mission is laid out before any file is written: local targets and a planner that
    refuses write nothing. The command line checks the paths before any work
    (:func:`export_format`, :func:`planner.cli_support.unwritable`).

    Args:
        scenario: a loaded :class:`planner.scenario.Scenario`.
        paths: the files to write.
        settings: the flight's mission section (:class:`planner.missionfiles.mission.MissionSettings`:
            ``sim.scenario.MissionConfig``, which validated it).
        endpoints_given: whether ``planner.endpoints`` is given (the command line's
            ``--endpoints``/``--start`` count as given).
        algorithm, seed: the planner algorithm (default: the scenario's) and best's seed.
        firmware: the autopilot a ``.plan`` names, "px4" or "ardupilot"
            (:data:`planner.missionfiles.mission.FIRMWARE_TYPES`).

    Raises:
        ScenarioError, PlannerError: nothing written (an OSError while writing: what was
        written before stays).
    """
    from planner.missionfiles.mission import build_mission
    from planner.problem import PlannerError

    mission = build_mission(scenario, settings, endpoints_given, algorithm, seed, firmware)
    done = []
    for p in paths:
        try:
            write_mission_file(p, mission)
        except OSError as err:
            raise PlannerError(f"--export {p}: cannot write ({err.__class__.__name__}: {err.strerror})") from None
        end = "RTL" if settings.return_home else "LAND"
        done.append(f"wrote {p}: take-off, {len(mission.names)} waypoints, {end}")
    return done
