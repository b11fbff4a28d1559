"""What the mission-file readers and writers share: the imported targets, the error, the
coordinate checks, JSON read strictly, and the meaning of MAVLink mission items.

Frames and units: geodetic longitude and latitude in degrees; heights in metres. MAVLink
files give altitudes above mean sea level (frames 0, 5), above home (3, 6) or above the
terrain (10, 11); all become one height per target (see :func:`item_height_m`). AMSL
altitudes are used as ellipsoidal heights: the two differ by the geoid undulation (tens
of metres), but uniformly over a mission's few kilometres, so the ENU frame (origin at
home, whose altitude is AMSL as well) keeps the targets' relative heights; and target
heights are drawn, not flown (every leg is flown at the cruise altitude).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import common as mavlink

from planner.scenario import COORDINATE_RANGES, ScenarioError, naming, number, unique_name

# The flight's mission.cruise_altitude_m, m above home: its default and range, which
# sim.scenario.MissionConfig takes from here (sim imports planner, not the other way;
# why 30 m: MissionConfig's docstring). A target without an altitude (QGroundControl's
# terrain mode, whose params[6] is null) is placed at the scenario's cruise altitude,
# else at the default.
DEFAULT_CRUISE_ALTITUDE_M = 30.0
CRUISE_ALTITUDE_RANGE_M = (1.0, 10_000.0)

# The range of each geodetic coordinate, the scenario's own: lon, lat deg; h m.
LON_RANGE, LAT_RANGE, HEIGHT_RANGE_M = COORDINATE_RANGES["geodetic"].values()

# MAVLink frames (MAV_FRAME) of a global position, by what their altitude is measured from.
FRAMES_AMSL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
FRAMES_RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
FRAMES_TERRAIN = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
GLOBAL_FRAMES = FRAMES_AMSL + FRAMES_RELATIVE + FRAMES_TERRAIN

# Commands whose position becomes a target. A loiter at a position (time, turns,
# unlimited, to altitude) is a place the vehicle goes to and holds over: for a
# reconnaissance cruise, a target (its own hold time gives way to mission.dwell_s).
TARGET_COMMANDS = (
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT,  # a waypoint flown on a spline; the testbed flies straight legs
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TURNS,
    mavlink.MAV_CMD_NAV_LOITER_TIME,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
)
# Why a command is not a target, for the notes; any other command is "skipped".
UNDERSTOOD = {
    mavlink.MAV_CMD_NAV_TAKEOFF: "the testbed takes off over home",
    mavlink.MAV_CMD_NAV_LAND: "the testbed lands at the last target, or at home with mission.return_home",
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: "set mission.return_home: true to fly home at the end",
}


class MissionFileError(ScenarioError):
    """A mission file that cannot be read: one line, ``file: item or field: problem``."""


@dataclass(frozen=True)
class ImportedTargets:
    """The targets of a mission file.

    Attributes:
        path: the file.
        names: target names, in file order.
        kind: ``"geodetic"`` (lon, lat, h) or ``"local"`` (x, y, z in metres, CSV only).
        coords: ``(n, 3)`` lon deg, lat deg, h m (geodetic) or east, north, up m (local).
        home: ``(3,)`` the file's home (lon, lat, h), or None when it has none.
        notes: what was skipped or interpreted, one line each (without the file's name).
    """

    path: Path
    names: tuple[str, ...]
    kind: str
    coords: NDArray
    home: NDArray | None = None
    notes: tuple[str, ...] = field(default=())


def fail(path: Path, where: str, problem: str) -> MissionFileError:
    return MissionFileError(path, where, problem)


def describe(value: Any) -> str:
    """A JSON value's kind, for error messages."""
    if value is None:
        return "null"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "an object"}.get(type(value), type(value).__name__)


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def read_text(path: Path, encoding: str = "utf-8") -> str:
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError:
        raise fail(path, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise fail(path, "", f"cannot read file ({err.__class__.__name__})") from None


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen = set()
        for key, _ in pairs:
            if key in seen:
                raise _DuplicateKey(key)
            seen.add(key)
    return obj


class _DuplicateKey(ValueError):
    pass


def read_json(path: Path) -> Any:
    """Parse a JSON file; malformed JSON and duplicate keys are refused with line and column."""
    text = read_text(path)
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as err:
        raise fail(path, "", f"malformed JSON at line {err.lineno}, column {err.colno}: {err.msg}") from None
    except _DuplicateKey as err:
        raise fail(path, "", f"malformed JSON: duplicate key {err.args[0]!r}") from None
    except RecursionError:
        raise fail(path, "", "malformed JSON: nested too deeply") from None


def check_number(path: Path, value: float, where: str, bounds: tuple[float, float]) -> float:
    """:func:`planner.scenario.number` (a finite number in ``bounds``), naming the mission file."""
    with naming(path, MissionFileError):
        return number(value, where, *bounds)


def check_coordinates(path: Path, kind: str, coords: NDArray, where) -> None:
    """Refuse the first non-finite or out-of-range coordinate of ``coords`` (n, 3), as a
    scenario's target would be refused (:data:`planner.scenario.COORDINATE_RANGES`).

    ``where(i, j)`` names target ``i``'s coordinate ``j`` (0 lon or x, 1 lat or y, 2 h or z).
    Found vectorised (100,000 targets in milliseconds), reported by :func:`check_number`.
    """
    bounds = list(COORDINATE_RANGES[kind].values())
    lo, hi = np.array(bounds).T
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(coords) | (coords < lo) | (coords > hi)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        check_number(path, float(coords[i, j]), where(i, j), bounds[j])


def unique_names(path: Path, names: list[str], where) -> None:
    """Refuse empty and duplicate names, as a scenario's (:func:`planner.scenario.unique_name`);
    ``where(i)`` names target ``i``."""
    seen: dict[str, str] = {}
    with naming(path, MissionFileError):
        for i, name in enumerate(names):
            unique_name(name, where(i), seen)


def command_name(command: int) -> str:
    """A MAVLink command's name without its prefix, e.g. ``DO_CHANGE_SPEED (178)``."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    name = entry.name.removeprefix("MAV_CMD_") if entry is not None else "unknown command"
    return f"{name} ({command})"


class ItemNotes:
    """Notes about mission items, one line per kind: ``3 x DO_CHANGE_SPEED (178): skipped (items 2, 4, 6)``."""

    def __init__(self) -> None:
        self._by_text: dict[str, list[str]] = {}

    def add(self, text: str, item: str) -> None:
        self._by_text.setdefault(text, []).append(item)

    def lines(self) -> tuple[str, ...]:
        out = []
        for text, items in self._by_text.items():
            shown = ", ".join(items[:8]) + (f", ... ({len(items)} in all)" if len(items) > 8 else "")
            out.append(f"{text} ({'item' if len(items) == 1 else 'items'} {shown})")
        return tuple(out)


def mission_item(command: int, frame: int, lat: float, lon: float, alt: float | None,
                 home: NDArray | None, cruise_altitude_m: float, notes: ItemNotes, item: str,
                 path: Path, where_frame: str) -> tuple[float, float, float] | None:
    """What one MAVLink mission item means for the targets: (lon, lat, h) or None.

    A target is an item of :data:`TARGET_COMMANDS` with a position; latitude 0 and
    longitude 0 is ArduPilot's "where the vehicle is" (no position). Everything else
    is noted: take-off, landing and return-to-launch as understood, any other command
    (DO_*, CONDITION_*, ...) as skipped.
    """
    if command not in TARGET_COMMANDS:
        why = UNDERSTOOD.get(command, "skipped")
        notes.add(f"{command_name(command)}: {'not a target, ' + why if command in UNDERSTOOD else why}", item)
        return None
    if lat == 0.0 and lon == 0.0:
        notes.add(f"{command_name(command)} at latitude 0, longitude 0 (ArduPilot: the vehicle's current "
                  "position): not a target", item)
        return None
    if frame not in GLOBAL_FRAMES:
        raise fail(path, where_frame, f"frame {frame} has no global position: expected one of "
                   f"{', '.join(str(f) for f in sorted(GLOBAL_FRAMES))}")
    if command != mavlink.MAV_CMD_NAV_WAYPOINT:
        notes.add(f"{command_name(command)}: taken as a target (its hold gives way to mission.dwell_s)", item)
    return lon, lat, item_height_m(frame, alt, home, cruise_altitude_m, notes, item)


def item_height_m(frame: int, alt: float | None, home: NDArray | None, cruise_altitude_m: float,
                  notes: ItemNotes, item: str) -> float:
    """A target's height from a MAVLink item's altitude, m.

    AMSL frames: the altitude itself. Relative frames: home's height plus it. Terrain
    frames: the testbed's ground is a plane at home's height, so above terrain is above
    home (noted). No altitude (null, QGroundControl's terrain mode): the cruise altitude
    above home (noted). A file without a home puts home's height at 0 m.
    """
    home_h = float(home[2]) if home is not None else 0.0
    if alt is None:
        notes.add(f"no altitude (terrain mode): placed at the cruise altitude, {cruise_altitude_m:g} m above home", item)
        return home_h + cruise_altitude_m
    if frame in FRAMES_AMSL:
        return float(alt)
    if frame in FRAMES_TERRAIN:
        notes.add("altitude above terrain: taken as above home (the simulated ground is flat)", item)
    return home_h + float(alt)
