"""QGC WPL 110 waypoint files (ArduPilot, Mission Planner, MAVProxy), read and written.

The layout: a header line ``QGC WPL 110``, then one item a line, 12 fields separated by
tabs: seq, current, frame, command, p1, p2, p3, p4, lat, lon, alt, autocontinue. Line 0
(seq 0) is home, its altitude AMSL. Read with pymavlink's ``mavwp.MAVWPLoader`` after a
pass that names the line and field of a malformed item (mavwp's own error names neither).
A waypoint at latitude 0, longitude 0 is ArduPilot's "where the vehicle is", never a target
(:func:`planner.missionfiles.common.mission_item`); targets are named ``WP<seq>``.

Written with 8 decimals of a degree (about 1 mm; pymavlink's own ``save`` writes 6, about
0.1 m, which would not give back the coordinates to 1e-7 deg) and NaN as ``NaN``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pymavlink import mavwp

from planner.missionfiles.common import (
    DEFAULT_CRUISE_ALTITUDE_M,
    HEIGHT_RANGE_M,
    LAT_RANGE,
    LON_RANGE,
    ImportedTargets,
    ItemNotes,
    check_number,
    fail,
    mission_item,
    read_text,
)
from planner.missionfiles.mission import ExportMission

HEADER = "QGC WPL 110"
FIELDS = ("seq", "current", "frame", "command", "p1", "p2", "p3", "p4", "lat", "lon", "alt", "autocontinue")
_INTEGER_FIELDS = (0, 1, 2, 3, 11)


def _check_lines(path: Path, text: str) -> None:
    """Name the first malformed line (1-based, as an editor counts) and its field."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        raise fail(path, "line 1", f"expected the header {HEADER!r}, got {first!r}")
    for number, line in enumerate(lines[1:], start=2):
        if line.startswith("#") or not line.strip():
            continue
        values = line.split()
        if len(values) != len(FIELDS):
            raise fail(path, f"line {number}", f"expected {len(FIELDS)} tab-separated fields "
                       f"({', '.join(FIELDS)}), got {len(values)}")
        for k, value in enumerate(values):
            try:
                int(value) if k in _INTEGER_FIELDS else float(value)
            except ValueError:
                kind = "an integer" if k in _INTEGER_FIELDS else "a number"
                raise fail(path, f"line {number}: {FIELDS[k]}", f"expected {kind}, got {value[:40]!r}") from None


def read(path: Path, cruise_altitude_m: float = DEFAULT_CRUISE_ALTITUDE_M) -> ImportedTargets:
    text = read_text(path)
    _check_lines(path, text)
    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(path))
    except (mavwp.MAVWPError, ValueError, OSError) as err:  # after the check above, not expected
        raise fail(path, "", f"pymavlink cannot read it ({err})") from None
    # The line of each item, for errors: items are the non-comment, non-empty lines after the header.
    numbers = [n for n, line in enumerate(text.splitlines()[1:], start=2) if line.strip() and not line.startswith("#")]
    notes = ItemNotes()
    names, coords, home = [], [], None
    for k, w in enumerate(loader.wpoints):
        line = f"line {numbers[k]}"
        lat, lon, alt = float(w.x), float(w.y), float(w.z)
        for value, name, bounds in ((lat, "lat", LAT_RANGE), (lon, "lon", LON_RANGE), (alt, "alt", HEIGHT_RANGE_M)):
            check_number(path, value, f"{line}: {name}", bounds)
        if k == 0:
            if lat == 0.0 and lon == 0.0:
                notes.add("home at latitude 0, longitude 0 (not set): the first target is home", "0")
            else:
                home = np.array([lon, lat, alt])
            continue
        target = mission_item(int(w.command), int(w.frame), lat, lon, alt, home, cruise_altitude_m, notes,
                              str(w.seq), path, f"{line}: frame")
        if target is not None:
            names.append(f"WP{w.seq}")
            coords.append(target)
    return ImportedTargets(path, tuple(names), "geodetic", np.array(coords, dtype=float).reshape(-1, 3), home,
                           notes.lines())


def _number(x: float, decimals: int) -> str:
    return "NaN" if math.isnan(x) else f"{x:.{decimals}f}"


def write(path: Path, mission: ExportMission) -> None:
    lon, lat, h = (float(x) for x in mission.home)
    rows = [(0, 1, 0, 16, (0.0, 0.0, 0.0, 0.0, lat, lon, h))]  # home: MAV_FRAME_GLOBAL (AMSL), NAV_WAYPOINT
    rows += [(k + 1, 0, item.frame, item.command, item.params) for k, item in enumerate(mission.items)]
    lines = [HEADER]
    for seq, current, frame, command, p in rows:
        fields = [str(seq), str(current), str(frame), str(command), *(_number(x, 8) for x in p[:6]), _number(p[6], 6), "1"]
        lines.append("\t".join(fields))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
