"""GeoJSON (RFC 7946) targets, read and written.

Read: a FeatureCollection, a Feature, or a bare Point or MultiPoint geometry. Every Point
is a target, every point of a MultiPoint one too; its position is [lon, lat] or
[lon, lat, h] (h in metres above the ellipsoid, RFC 7946 section 3.1.1; default 0). The
name comes from ``properties.name``, else the feature's index (a MultiPoint's points
add ``-<k>``). Other geometries (the route's LineString, polygons) are skipped with a note.

Written: the targets as Point features labelled with their visiting index
(``properties``: ``name``, ``visit`` from 1; a closed tour's start once, at its first
visit), and the planned route, from home over the
waypoints at the cruise altitude, as a LineString feature named ``route``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from planner.missionfiles.common import (
    ImportedTargets,
    ItemNotes,
    check_coordinates,
    describe,
    fail,
    is_number,
    read_json,
    unique_names,
)
from planner.missionfiles.mission import ExportMission

_POINT_KINDS = ("Point", "MultiPoint")


def read(path: Path, cruise_altitude_m: float | None = None) -> ImportedTargets:
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise fail(path, "", f"expected a GeoJSON object, got {describe(doc)}")
    kind = doc.get("type")
    if kind == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list):
            raise fail(path, "features", f"expected a list, got {describe(features)}")
        prefix = "features"
    elif kind == "Feature":
        features, prefix = [doc], None
    elif kind in _POINT_KINDS:
        features, prefix = [{"type": "Feature", "geometry": doc, "properties": None}], None
    else:
        raise fail(path, "type", "expected \"FeatureCollection\", \"Feature\", \"Point\" or \"MultiPoint\", "
                   f"got {json.dumps(kind)[:40]}")
    notes = ItemNotes()
    names: list[str] = []
    fields: list[str] = []  # where each target's position is, for errors
    owners: list[str] = []  # and its name
    coords: list[list] = []
    for i, feature in enumerate(features):
        where = f"{prefix}[{i}]" if prefix else ""
        dot = "." if where else ""
        if not isinstance(feature, dict) or feature.get("type") != "Feature":
            raise fail(path, where or "type", f"expected a Feature, got {describe(feature)}")
        geometry = feature.get("geometry")
        if geometry is None:
            notes.add("a Feature without geometry: skipped", str(i))
            continue
        if not isinstance(geometry, dict):
            raise fail(path, f"{where}{dot}geometry", f"expected an object or null, got {describe(geometry)}")
        gkind = geometry.get("type")
        if gkind not in _POINT_KINDS:
            notes.add(f"a {str(gkind)[:20]} geometry: skipped (targets are Points)", str(i))
            continue
        name = _name(path, feature.get("properties"), i, f"{where}{dot}properties")
        positions = geometry.get("coordinates")
        gwhere = f"{where}{dot}geometry.coordinates"
        if gkind == "Point":
            names.append(name)
            owners.append(f"{where}{dot}properties.name")
            fields.append(gwhere)
            coords.append(_position(path, positions, gwhere))
        else:
            if not isinstance(positions, list):
                raise fail(path, gwhere, f"expected a list of positions, got {describe(positions)}")
            for k, position in enumerate(positions):
                names.append(f"{name}-{k}")
                owners.append(f"{where}{dot}properties.name")
                fields.append(f"{gwhere}[{k}]")
                coords.append(_position(path, position, f"{gwhere}[{k}]"))
    array = np.array(coords, dtype=float).reshape(-1, 3)
    check_coordinates(path, "geodetic", array, lambda i, j: f"{fields[i]}[{j}]")
    unique_names(path, names, lambda i: owners[i])
    return ImportedTargets(path, tuple(names), "geodetic", array, None, notes.lines())


def _name(path: Path, properties: Any, index: int, where: str) -> str:
    if isinstance(properties, dict) and properties.get("name") is not None:
        name = properties["name"]
        if isinstance(name, bool) or not isinstance(name, (str, int)):
            raise fail(path, f"{where}.name", f"expected a string, got {describe(name)}")
        return str(name)
    return str(index)


def _position(path: Path, value: Any, where: str) -> list:
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise fail(path, where, f"expected [lon, lat] or [lon, lat, h], got {describe(value)}"
                   + (f" of {len(value)}" if isinstance(value, list) else ""))
    for j, x in enumerate(value):
        if not is_number(x):
            raise fail(path, f"{where}[{j}]", f"expected a number, got {describe(x)}")
    return value if len(value) == 3 else [value[0], value[1], 0.0]


def feature(kind: str, coordinates: list, properties: dict) -> dict:
    """A GeoJSON Feature with a ``kind`` geometry ("Point", "LineString")."""
    return {"type": "Feature", "geometry": {"type": kind, "coordinates": coordinates}, "properties": properties}


def write_features(path: Path, features: list[dict]) -> None:
    """Write a FeatureCollection as strict JSON (RFC 8259 has no NaN: every number must be finite)."""
    doc = {"type": "FeatureCollection", "features": features}
    path.write_text(json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n", encoding="utf-8")


def write(path: Path, mission: ExportMission) -> None:
    features = [feature("Point", [float(lon), float(lat), float(h)], {"name": name, "visit": k})
                for k, name, (lon, lat, h) in mission.first_visits()]
    features.append(feature("LineString", mission.route.tolist(), {"name": "route", "mission": mission.name}))
    write_features(path, features)
