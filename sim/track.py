"""The flown track as a GeoJSON or KML file (``python -m sim.run ... --track FILE``).

One file holds, in this order: the targets as points in visiting order, each named
"k: name" (k from 1, as in the recording), the true track and the estimated track (what
the controller flew on) as line strings, one vertex per sample of the recording (at
``recording.rate_hz``, 50 Hz by default, and the final state: not decimated; samples that
are not finite, as a diverged flight's last ones may be, are left out). A track of fewer
than two samples (a flight stopped at its start) is left out; the targets are always
written.

Coordinates are CGCS2000 longitude and latitude in degrees (within centimetres of WGS 84,
which both formats assume), converted from the world's ENU frame by
:meth:`planner.geodesy.LocalENU.to_geodetic` in one vectorised call per track. Heights:

* GeoJSON (RFC 7946, written with ``json``): ``[lon, lat, h]``, h the ellipsoidal height
  in metres, as RFC 7946 section 4 defines the third position element.
* KML (OGC KML 2.2, written with fastkml): the tracks in altitude mode ``relativeToGround``
  with the height above the take-off point's ground (the sim's ENU up, m), the targets
  ``clampToGround`` (lon, lat): KML's ``absolute`` mode is above mean sea level, a geoid
  the testbed does not model.

Only geodetic scenarios have a track file: a local x/y scenario has no place on the Earth
(``python -m sim.run`` refuses ``--track`` for it before the flight). The files are
written by the mission-file export's writers (:mod:`planner.missionfiles`), which write
the planned route in these formats.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fastkml import Coordinates, Folder, Placemark
from fastkml.enums import AltitudeMode
from fastkml.geometry import LineString, Point
from numpy.typing import NDArray

from planner.geodesy import LocalENU
from planner.missionfiles.geojson_file import feature, write_features
from planner.missionfiles.kml_file import write_document

# File kinds by extension (lower case).
TRACK_FORMATS = {".geojson": "GeoJSON", ".kml": "KML"}
TRUE_TRACK, ESTIMATED_TRACK = "true track", "estimated track"


@dataclass(frozen=True)
class FlownTrack:
    """What was flown, in the world frame (ENU, metres, origin at home on the ground).

    Attributes:
        frame: the world's geodetic anchor (the scenario's frame, origin at home).
        time_s: sample times, s, (n,).
        true_enu_m: true positions, m, (n, 3).
        estimate_enu_m: estimated positions (what the controller flew on), m, (n, 3).
        target_names: target names in visiting order.
        targets_enu_m: the targets on the ground in visiting order, m, (k, 3).
        sample_rate_hz: the recording's sample rate, Hz.
    """

    frame: LocalENU
    time_s: NDArray
    true_enu_m: NDArray
    estimate_enu_m: NDArray
    target_names: tuple[str, ...]
    targets_enu_m: NDArray
    sample_rate_hz: float


def track_format(path: str | Path) -> str | None:
    """The format a ``--track`` path asks for (by extension), or None if unsupported."""
    return TRACK_FORMATS.get(Path(path).suffix.lower())


def write_track(path: str | Path, track: FlownTrack) -> None:
    """Write ``track`` to ``path``, GeoJSON or KML by its extension.

    Raises:
        ValueError: an extension other than ``.geojson`` or ``.kml``.
        OSError: the file cannot be written.
    """
    path = Path(path)
    kind = track_format(path)
    if kind is None:
        raise ValueError(f"{path}: expected a .geojson or .kml file")
    (_write_geojson if kind == "GeoJSON" else _write_kml)(path, track)


def _labels(track: FlownTrack) -> list[str]:
    return [f"{k}: {name}" for k, name in enumerate(track.target_names, start=1)]


def _lines(track: FlownTrack) -> list[tuple[str, NDArray]]:
    """The tracks written, ENU: their finite samples (a diverged flight's last ones may not
    be), two at least."""
    lines = []
    for name, enu in ((TRUE_TRACK, track.true_enu_m), (ESTIMATED_TRACK, track.estimate_enu_m)):
        enu = np.asarray(enu)[np.isfinite(enu).all(axis=1)]
        if len(enu) >= 2:
            lines.append((name, enu))
    return lines


def _line_properties(track: FlownTrack, name: str, enu: NDArray) -> dict:
    t = track.time_s
    return {"name": name, "samples": int(len(enu)), "start_time_s": float(t[0]), "end_time_s": float(t[-1]),
            "sample_rate_hz": float(track.sample_rate_hz)}


def _write_geojson(path: Path, track: FlownTrack) -> None:
    features = [feature("Point", geo.tolist(), {"name": label, "target": name, "order": k})
                for k, (label, name, geo) in enumerate(zip(_labels(track), track.target_names,
                                                           track.frame.to_geodetic(track.targets_enu_m)), start=1)]
    features += [feature("LineString", track.frame.to_geodetic(enu).tolist(), _line_properties(track, name, enu))
                 for name, enu in _lines(track)]
    write_features(path, features)


def _kml_coords(track: FlownTrack, enu: NDArray) -> list[tuple[float, float, float]]:
    """(lon, lat, height above the take-off point's ground) tuples."""
    geo = track.frame.to_geodetic(enu)
    return list(zip(geo[:, 0].tolist(), geo[:, 1].tolist(), np.asarray(enu)[:, 2].tolist()))


def _write_kml(path: Path, track: FlownTrack) -> None:
    ground = AltitudeMode.relative_to_ground
    targets = [Placemark(name=label, description=f"target {name}, visited {k}",
                         kml_geometry=Point(kml_coordinates=Coordinates(coords=[(lon, lat)]),
                                            altitude_mode=AltitudeMode.clamp_to_ground))
               for k, (label, name, (lon, lat, _)) in enumerate(zip(_labels(track), track.target_names,
                                                                    track.frame.to_geodetic(track.targets_enu_m)),
                                                                start=1)]
    lines = []
    for name, enu in _lines(track):
        p = _line_properties(track, name, enu)
        lines.append(Placemark(
            name=name,
            description=(f"{p['samples']} samples at {p['sample_rate_hz']:g} Hz, t = {p['start_time_s']:.3f} to "
                         f"{p['end_time_s']:.3f} s; height above the take-off point's ground, m"),
            kml_geometry=LineString(kml_coordinates=Coordinates(coords=_kml_coords(track, enu)),
                                    altitude_mode=ground)))
    write_document(path, "flown track", [Folder(name="targets (visiting order)", features=targets), *lines])
