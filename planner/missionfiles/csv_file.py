"""CSV targets: a header, then one target a row.

Columns, in any order, named in the header (case and surrounding spaces ignored):
``name,lon,lat[,h]`` for geodetic targets (degrees, metres) or ``name,x,y[,z]`` for local
metres east, north, up. ``name`` is optional (default: the row's index from 0); any
other column is refused, as an unknown key of a scenario is. Read with the standard
library's reader and converted column-wise with numpy: 100,000 rows in a fraction of a second.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from planner.missionfiles.common import ImportedTargets, check_coordinates, fail, read_text, unique_names

GEODETIC = ("lon", "lat", "h")
LOCAL = ("x", "y", "z")


def read(path: Path, cruise_altitude_m: float | None = None) -> ImportedTargets:
    text = read_text(path, encoding="utf-8-sig")  # a spreadsheet's byte-order mark is not part of the header
    rows = [(number, row) for number, row in enumerate(csv.reader(text.splitlines()), start=1) if row]
    if not rows:
        raise fail(path, "", "empty: expected a header name,lon,lat[,h] or name,x,y[,z]")
    _, header = rows[0]
    columns = [c.strip().lower() for c in header]
    if "lon" in columns or "lat" in columns:
        kind, keys = "geodetic", GEODETIC
    elif "x" in columns or "y" in columns:
        kind, keys = "local", LOCAL
    else:
        raise fail(path, "line 1", "no coordinate columns: expected a header name,lon,lat[,h] or name,x,y[,z], "
                   f"got {','.join(header)[:60]}")
    allowed = ("name",) + keys
    for c in columns:
        if c not in allowed:
            raise fail(path, f"line 1: {c}", f"unknown column; expected {', '.join(allowed)}")
        if columns.count(c) > 1:
            raise fail(path, f"line 1: {c}", "duplicate column")
    for c in keys[:2]:
        if c not in columns:
            raise fail(path, "line 1", f"missing column {c!r}: expected {','.join(allowed)}")
    body = rows[1:]
    for number, row in body:
        if len(row) != len(columns):
            raise fail(path, f"line {number}", f"expected {len(columns)} fields ({','.join(columns)}), got {len(row)}")
    numbers = [number for number, _ in body]
    coords = np.zeros((len(body), 3))
    for j, key in enumerate(keys):
        if key not in columns:
            continue
        k = columns.index(key)
        values = [row[k] for _, row in body]
        try:
            coords[:, j] = np.array(values, dtype=float)
        except ValueError:
            for i, value in enumerate(values):
                try:
                    float(value)
                except ValueError:
                    raise fail(path, f"line {numbers[i]}: {key}", f"expected a number, got {value.strip()[:40]!r}") from None
    check_coordinates(path, kind, coords, lambda i, j: f"line {numbers[i]}: {keys[j]}")
    if "name" in columns:
        k = columns.index("name")
        names = [row[k].strip() for _, row in body]
        unique_names(path, names, lambda i: f"line {numbers[i]}: name")
    else:
        names = [str(i) for i in range(len(body))]
    return ImportedTargets(path, tuple(names), kind, coords, None, ())
