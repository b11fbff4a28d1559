"""KML targets (OGC KML 2.2), read and written with fastkml.

Read: every Placemark with a Point, wherever it stands (Document, Folder), is a target;
its name is ``<name>``, else its index among the Placemarks. The Point's third
coordinate is the height in metres (default 0). Placemarks with other geometries (the
route's LineString, polygons) are skipped with a note; a file without any Point is refused.

Written: a Document with one Placemark per target, named by the target, with its
visiting index (from 1; a closed tour's start once, at its first visit) as ExtendedData
``visit`` and the description "visit k of n",
and a Placemark ``route`` with the planned path as a LineString (altitudeMode absolute).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fastkml import KML, Document, Placemark, data
from fastkml.enums import AltitudeMode
from fastkml.geometry import LineString, Point
from fastkml.utils import find_all
from lxml import etree
from pygeoif import geometry as geo

from planner.missionfiles.common import ImportedTargets, ItemNotes, check_coordinates, fail, unique_names
from planner.missionfiles.mission import ExportMission


def read(path: Path, cruise_altitude_m: float | None = None) -> ImportedTargets:
    if not path.is_file():
        raise fail(path, "", "file not found")
    try:
        # First a strict, safe parse (no recovery, no entities, no network), which names a
        # syntax error's line; fastkml's own parse recovers from a truncated file silently.
        etree.parse(str(path), etree.XMLParser(recover=False, resolve_entities=False, no_network=True))
        doc = KML.parse(path, strict=False)
    except etree.XMLSyntaxError as err:
        raise fail(path, "", f"malformed XML at line {err.lineno}: {err.msg}") from None
    except (OSError, ValueError, TypeError, AttributeError) as err:
        raise fail(path, "", f"not readable as KML ({err.__class__.__name__}: {str(err)[:80]})") from None
    notes = ItemNotes()
    names, coords, wheres = [], [], []
    for i, placemark in enumerate(find_all(doc, of_type=Placemark)):
        where = f"Placemark {i}" + (f" ({placemark.name})" if placemark.name else "")
        geometry = placemark.geometry
        if not isinstance(geometry, geo.Point):
            kind = type(geometry).__name__ if geometry is not None else "no geometry"
            notes.add(f"a Placemark with {kind}: skipped (targets are Points)", str(i))
            continue
        c = geometry.coords[0]
        names.append(placemark.name.strip() if placemark.name else str(i))
        coords.append((c[0], c[1], c[2] if len(c) > 2 else 0.0))
        wheres.append(where)
    if not names:
        raise fail(path, "", "no Placemark with a Point: expected at least 2 targets")
    array = np.array(coords, dtype=float)
    check_coordinates(path, "geodetic", array, lambda i, j: f"{wheres[i]}: {('lon', 'lat', 'h')[j]}")
    unique_names(path, names, lambda i: f"{wheres[i]}: name")
    return ImportedTargets(path, tuple(names), "geodetic", array, None, notes.lines())


def write(path: Path, mission: ExportMission) -> None:
    n = len(mission.names)
    placemarks = [
        Placemark(name=name, description=f"visit {k} of {n}",
                  extended_data=data.ExtendedData(elements=[data.Data(name="visit", value=str(k))]),
                  kml_geometry=Point(geometry=geo.Point(float(lon), float(lat), float(h)),
                                     altitude_mode=AltitudeMode.absolute))
        for k, name, (lon, lat, h) in mission.first_visits()
    ]
    placemarks.append(Placemark(name="route", description="the planned route: home, the waypoints at the cruise altitude",
                                kml_geometry=LineString(geometry=geo.LineString([tuple(p) for p in mission.route.tolist()]),
                                                        altitude_mode=AltitudeMode.absolute)))
    write_document(path, mission.name, placemarks)


def write_document(path: Path, name: str, features: list) -> None:
    """Write one KML Document named ``name`` holding ``features`` (Placemarks, Folders)."""
    path.write_text(KML(features=[Document(name=name, features=features)]).to_string(prettyprint=True) + "\n",
                    encoding="utf-8")
