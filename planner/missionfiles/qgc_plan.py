"""QGroundControl ``.plan`` files (JSON, ``fileType`` "Plan"), read and written.

Read: every ``SimpleItem`` of ``mission.items`` that is a target command with a
position (:func:`planner.missionfiles.common.mission_item`) becomes a target named
``WP<n>``, ``n`` its mission sequence number (``doJumpId``; home is 0). Items of the
current layout carry ``params`` [p1, p2, p3, p4, lat, lon, alt]; items of QGroundControl's
older layout carry ``coordinate`` [lat, lon, alt] and four params: both are read.
``mission.plannedHomePosition`` [lat, lon, AMSL alt] is the home. A ``ComplexItem``
(survey, corridor scan, structure scan) is refused: its waypoints exist only once
QGroundControl has generated them.

Written: the layout QGroundControl's loader checks (``fileType``, ``version`` 1,
``groundStation``; ``mission`` version 2 with ``firmwareType``, ``vehicleType``,
``cruiseSpeed``, ``hoverSpeed``, ``plannedHomePosition``; every SimpleItem with 7 params
and a boolean ``autoContinue``; ``geoFence`` and ``rallyPoints``), NaN written as null
as QGroundControl writes it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from planner.missionfiles.common import (
    DEFAULT_CRUISE_ALTITUDE_M,
    HEIGHT_RANGE_M,
    LAT_RANGE,
    LON_RANGE,
    ImportedTargets,
    ItemNotes,
    check_number,
    describe,
    fail,
    is_number,
    mission_item,
    read_json,
)
from planner.missionfiles.mission import ExportMission, MissionItem

GROUND_STATION = "prim-uav-testbed"


def read(path: Path, cruise_altitude_m: float = DEFAULT_CRUISE_ALTITUDE_M) -> ImportedTargets:
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise fail(path, "", f"expected a JSON object with fileType \"Plan\", got {describe(doc)}")
    if doc.get("fileType") != "Plan":
        raise fail(path, "fileType", f"expected \"Plan\", got {json.dumps(doc.get('fileType'))[:40]}")
    if doc.get("version") != 1:
        raise fail(path, "version", f"expected 1, got {json.dumps(doc.get('version'))[:40]}")
    mission = doc.get("mission")
    if not isinstance(mission, dict):
        raise fail(path, "mission", f"expected an object, got {describe(mission)}")
    home = None
    if "plannedHomePosition" in mission:
        lat, lon, alt = _numbers(path, mission["plannedHomePosition"], "mission.plannedHomePosition", 3)
        _check_position(path, lat, lon, alt, "mission.plannedHomePosition", 0, 2)
        home = np.array([lon, lat, alt])
    items = mission.get("items")
    if not isinstance(items, list):
        raise fail(path, "mission.items", f"expected a list, got {describe(items)}")
    notes = ItemNotes()
    names, coords = [], []
    for i, item in enumerate(items):
        where = f"mission.items[{i}]"
        if not isinstance(item, dict):
            raise fail(path, where, f"expected an object, got {describe(item)}")
        kind = item.get("type")
        if kind == "ComplexItem":
            raise fail(path, where, f"a ComplexItem ({item.get('complexItemType', 'unknown type')}) is not supported: "
                       "only SimpleItems are read")
        if kind != "SimpleItem":
            raise fail(path, f"{where}.type", f"expected \"SimpleItem\" or \"ComplexItem\", got {json.dumps(kind)[:40]}")
        command = _integer(path, item.get("command"), f"{where}.command")
        frame = _integer(path, item.get("frame"), f"{where}.frame")
        seq = item.get("doJumpId", i + 1)
        label = str(seq) if is_number(seq) else str(i + 1)
        pos_where, k_lat = f"{where}.params", 4
        if "coordinate" in item:  # the older layout
            lat, lon, alt = _numbers(path, item["coordinate"], f"{where}.coordinate", 3, null_last=True)
            pos_where, k_lat = f"{where}.coordinate", 0
        else:
            params = item.get("params")
            if not isinstance(params, list) or len(params) != 7:
                raise fail(path, f"{where}.params", f"expected a list of 7 params, got "
                           f"{describe(params) if not isinstance(params, list) else f'{len(params)}'}")
            lat, lon, alt = _position_params(path, params, where)
        target = mission_item(command, frame, lat, lon, alt, home, cruise_altitude_m, notes, label, path,
                              f"{where}.frame")
        if target is not None:
            _check_position(path, target[1], target[0], target[2], pos_where, k_lat, k_lat + 2)
            names.append(f"WP{label}")
            coords.append(target)
    return ImportedTargets(path, tuple(names), "geodetic", np.array(coords, dtype=float).reshape(-1, 3), home,
                           notes.lines())


def _integer(path: Path, value: Any, where: str) -> int:
    if not is_number(value) or value != int(value):
        raise fail(path, where, f"expected an integer, got {describe(value)}")
    return int(value)


def _numbers(path: Path, value: Any, where: str, n: int, null_last: bool = False) -> list:
    if not isinstance(value, list) or len(value) != n:
        raise fail(path, where, f"expected a list of {n} numbers, got {describe(value)}"
                   + (f" of {len(value)}" if isinstance(value, list) else ""))
    for k, x in enumerate(value):
        if not is_number(x) and not (null_last and k == n - 1 and x is None):
            raise fail(path, f"{where}[{k}]", f"expected a number, got {describe(x)}")
    return [None if x is None else float(x) for x in value]


def _position_params(path: Path, params: list, where: str) -> tuple[float, float, float | None]:
    """params[4], [5], [6] as lat, lon, alt; a null position (a command without one) reads as 0, 0."""
    lat, lon, alt = params[4], params[5], params[6]
    for k, x in ((4, lat), (5, lon), (6, alt)):
        if x is not None and not is_number(x):
            raise fail(path, f"{where}.params[{k}]", f"expected a number or null, got {describe(x)}")
    return (0.0 if lat is None else float(lat)), (0.0 if lon is None else float(lon)), (None if alt is None else float(alt))


def _check_position(path: Path, lat: float, lon: float, h: float, where: str, k_lat: int, k_alt: int) -> None:
    """Refuse a non-finite or out-of-range position; ``where`` the list holding lat at ``k_lat``, lon after it."""
    for value, k, bounds in ((lat, k_lat, LAT_RANGE), (lon, k_lat + 1, LON_RANGE), (h, k_alt, HEIGHT_RANGE_M)):
        check_number(path, value, f"{where}[{k}]", bounds)


# -- writing -------------------------------------------------------------------------


def _simple_item(seq: int, item: MissionItem) -> dict:
    params = [None if isinstance(p, float) and math.isnan(p) else p for p in item.params]
    out = {
        "type": "SimpleItem",
        "autoContinue": True,
        "command": item.command,
        "doJumpId": seq,
        "frame": item.frame,
        "params": params,
    }
    if item.has_position:
        # QGroundControl's own altitude fields: mode 1 is relative to home.
        out.update({"AltitudeMode": 1, "Altitude": item.params[6], "AMSLAltAboveTerrain": None})
    return out


def write(path: Path, mission: ExportMission) -> None:
    lon, lat, h = (float(x) for x in mission.home)
    doc = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": GROUND_STATION,
        "mission": {
            "version": 2,
            "firmwareType": mission.firmware_type,
            "vehicleType": mission.vehicle_type,
            "cruiseSpeed": mission.speed_m_s,
            "hoverSpeed": mission.speed_m_s,
            "plannedHomePosition": [lat, lon, h],
            "items": [_simple_item(k + 1, item) for k, item in enumerate(mission.items)],
        },
        "geoFence": {"version": 2, "circles": [], "polygons": []},
        "rallyPoints": {"version": 2, "points": []},
    }
    path.write_text(json.dumps(doc, indent=4, allow_nan=False) + "\n", encoding="utf-8")
