"""The flight recording: one rerun ``.rrd`` per flight (the only module importing rerun).

Samples are buffered in numpy arrays and written with ``send_columns`` in chunks of
``CHUNK_ROWS`` rows on the ``sim_time`` timeline (seconds from power-on), so recording
costs little of the run (``rr.log`` per sample would cost more than the physics). The
file is complete after :meth:`FlightRecorder.close` (flush, then disconnect: the footer
is written), which ``python -m sim.run`` calls in a ``finally`` on normal exit, failure,
Ctrl-C and SIGTERM.

Layout (entity paths; world frame ENU, metres, origin at home on the ground)::

    world                       view coordinates: right-handed, z up (static)
    world/ground                the ground plane around the route (static)
    world/home                  the take-off point (static)
    world/targets               targets on the ground, labelled "k: name" in visiting order (static)
    world/targets/drop_lines    vertical lines from each target up to its waypoint (static)
    world/route                 the planned path: climb, waypoints in order, landing (static)
    world/vehicle               true pose: Transform3D(translation, quaternion xyzw)
    world/vehicle/body          hub, arms and rotor disks, drawn BODY_DRAW_SCALE x enlarged (static)
    world/trajectory            true position (the 3-D view shows all of it up to the cursor)
    world/estimate              the estimated position the controller flew on
    world/gps                   GPS fixes (the receiver's, ENU)
    plots/position/{east,north,up}      [true, setpoint, estimate], m
    plots/position/{east,north,up}/gps  GPS fix (antenna), m, at the fixes' times of validity
    plots/attitude/{roll,pitch,yaw}     [true, estimate], deg (ZYX Euler angles, ENU/FLU)
    plots/rotor_thrust          actual (lagged) thrust of rotors 0-3, N
    plots/cross_track           distance from the planned segment being flown, m
    plots/path_length           [planned so far (behind the setpoint), flown so far (true)], m
    plots/speed                 true [horizontal, vertical] speed, m/s
    plots/nav_error             estimate - truth, [horizontal, vertical], m
    plots/nav_error/filter      the filter's own 3 sigma, 3 sqrt(P_ee + P_nn) (3 x PX4's eph), m, 5 Hz
    plots/gate_rejections       the position filter's rejections so far, [GPS position horizontal,
                                vertical, GPS velocity, barometer], and resets to GPS, 5 Hz
    plots/gps_error             fix - true antenna position, [east, north, up], m
    plots/wind                  air velocity, [east, north, up], m/s
    events                      mission events (TextLog: take-off, targets reached, landing, ...)
    world/camera                the camera's true pose at each photo (Transform3D: the gimbal's optical
                                centre and orientation, x right, y down, z along the optical axis)
    world/camera/image          the photo (EncodedImage, JPEG) and its pinhole (Pinhole: K, resolution,
                                the image plane drawn on the ground), at each target's dwell start and
                                each video frame (issue 14; sim.plant.camera renders them after the flight)

Geodetic scenarios (targets in lon/lat) also get a map (``map/``: latitude, longitude in
degrees, CGCS2000, within centimetres of the WGS 84 that the map view expects), drawn
over OpenStreetMap by a map view beside the 3-D view::

    map/home                    the take-off point (GeoPoints, static)
    map/targets                 targets in visiting order (GeoPoints, static): class id k, and an
                                annotation context naming class k "k: name" (rerun 0.41's GeoPoints
                                have no labels: the viewer shows the class on hover)
    map/legend                  the same labels with their lat, lon (TextDocument, static), in a
                                text view under the map
    map/route                   the planned path (GeoLineStrings, static)
    map/vehicle                 the true position at each sample (GeoPoints): at the time cursor
    map/track/NNNN              the true track, one piece per chunk written (GeoLineStrings, static:
                                a map view has no visible time range, so the whole track flown
                                so far is drawn; each piece starts where the last one ended)
    map/gps/NNNN                the GPS fixes, one piece per chunk written (GeoPoints, static)

ENU becomes lon/lat with :meth:`planner.geodesy.LocalENU.to_geodetic` (pyproj), once per
chunk for the whole chunk at its flush: the flight loop does nothing more for the map.
Local (x/y) scenarios have no place on the Earth, and no map.

A blueprint is stored with the recording when the flight begins (:meth:`FlightRecorder.begin`):
the 3-D view (and the map beside it) and the events on the left, the time series in tabs
on the right.
"""

from __future__ import annotations

import math
import socket
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from core.rotations import euler_zyx_rad, rotmat_to_quat, wxyz_to_xyzw
from planner.geodesy import LocalENU
from sim.flight import FIX_ROW_DTYPE, SAMPLE_DTYPE, STATUS_ROW_DTYPE, log_buffer
from sim.navigation.mission import MissionEvent
from sim.navigation.plan import FlightPlan
from sim.plant.camera import Photo
from sim.scenario import SimScenario
from sim.summary import FlightSummary
from sim.plant.vehicle import VehicleParams
from sim.track import FlownTrack

APPLICATION_ID = "prim_uav_testbed"
TIMELINE = "sim_time"
# Rows per send_columns chunk: 4,096 samples are 82 s of flight at 50 Hz. A chunk costs
# about 4 ms to send whatever its rows (25 entities), and 2 ms more per 1,000 rows: 1,000-row
# chunks made the recording a third of a Kaifeng flight's Python side (issue 12).
CHUNK_ROWS = 4096
# The vehicle is 0.45 m across in a scene of a kilometre: its body is drawn enlarged so
# that its attitude can be seen (the pose is true; only the drawing is scaled).
BODY_DRAW_SCALE = 10.0
# The viewer's default gRPC port, and how long the end of a run waits for it, s.
VIEWER_PORT = 9876
STREAM_FLUSH_TIMEOUT_S = 5.0
# Margin of the ground plane around the route, m.
GROUND_MARGIN_M = 50.0
_LEVELS = {"info": "INFO", "warn": "WARN", "error": "ERROR"}
_RED, _GREEN, _BLUE, _GREY = [220, 60, 50], [60, 170, 70], [60, 110, 220], [150, 150, 150]
_ORANGE, _PURPLE = [240, 150, 30], [150, 80, 200]

# The camera's entities (issue 14), and where its image plane is drawn when the optical axis
# does not meet the ground steeply (the photo's plane otherwise lies on the ground), m.
CAMERA_ENTITY = "world/camera"
IMAGE_ENTITY = "world/camera/image"
IMAGE_PLANE_DEFAULT_M = 10.0


def blueprint(*, map_view: bool = False, camera: bool = False) -> rrb.Blueprint:
    """The default layout of a flight recording; ``map_view``: the map beside the 3-D view;
    ``camera``: the camera's photos beside the events."""
    trail = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative())

    def series(origin: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name)

    scene = [rrb.Spatial3DView(origin="world", name="flight (ENU, m)", time_ranges=[trail])]
    if map_view:
        scene.append(rrb.Vertical(
            rrb.MapView(origin="map", name="map (OpenStreetMap)", background=rrb.MapProvider.OpenStreetMap),
            rrb.TextDocumentView(origin="map/legend", name="targets in visiting order"), row_shares=[4, 1]))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(*scene) if map_view else scene[0],
                rrb.Horizontal(rrb.TextLogView(origin="events", name="mission events"),
                               rrb.Spatial2DView(origin=IMAGE_ENTITY, name="camera (photos)"))
                if camera else rrb.TextLogView(origin="events", name="mission events"),
                row_shares=[3, 2] if camera else [3, 1],
            ),
            rrb.Tabs(
                rrb.Vertical(series("plots/position/east", "east: true / setpoint / estimate / GPS, m"),
                             series("plots/position/north", "north, m"),
                             series("plots/position/up", "up, m"), name="position"),
                rrb.Vertical(series("plots/attitude/roll", "roll: true / estimate, deg"),
                             series("plots/attitude/pitch", "pitch, deg"),
                             series("plots/attitude/yaw", "yaw, deg"), name="attitude"),
                rrb.Vertical(series("plots/rotor_thrust", "rotor thrust, N"),
                             series("plots/cross_track", "cross-track error, m"),
                             series("plots/path_length", "path length: planned / flown so far, m"),
                             series("plots/speed", "speed, m/s"), name="flight"),
                rrb.Vertical(series("plots/gps_error", "GPS fix - truth, m"),
                             series("plots/nav_error", "estimate - truth, and the filter's 3 sigma, m"),
                             series("plots/gate_rejections", "gate rejections and resets to GPS"),
                             series("plots/wind", "wind, m/s"), name="navigation"),
            ),
            column_shares=[3, 2],
        ),
    )


def _port_open(port: int) -> bool:
    """Whether something accepts TCP connections on localhost:port."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def euler_zyx_deg(quat_wxyz: NDArray) -> NDArray:
    """Roll, pitch, yaw (ZYX Euler angles) of quaternions world <- body, deg, (n, 3)."""
    return np.degrees(euler_zyx_rad(quat_wxyz))


class FlightRecorder:
    """Writes a flight to a ``.rrd`` file (and to a viewer with ``spawn``).

    Implements :class:`sim.flight.FlightLog`. Use as a context manager, or call
    :meth:`close` in a ``finally``.

    Args:
        path: the ``.rrd`` file to write.
        spawn: also stream to a rerun viewer started now (best effort: a machine that
            cannot run one records to the file only, see :attr:`spawn_error`).
        recording_name: shown by the viewer.
    """

    def __init__(self, path: str | Path, *, spawn: bool = False, recording_name: str | None = None) -> None:
        self.path = Path(path)
        self.rec = rr.RecordingStream(APPLICATION_ID)
        self.spawn_error: str | None = None
        self._streaming = False
        if spawn:
            try:
                self.rec.spawn(port=VIEWER_PORT, connect=False)
                if not _port_open(VIEWER_PORT):
                    raise RuntimeError(f"the viewer did not open port {VIEWER_PORT} (no display?)")
                self.rec.set_sinks(rr.FileSink(str(self.path)), rr.GrpcSink(f"rerun+http://127.0.0.1:{VIEWER_PORT}/proxy"))
                self._streaming = True
            except Exception as err:  # no viewer here: record to the file only
                first_line = (str(err).strip().splitlines() or [""])[0]
                self.spawn_error = f"{type(err).__name__}: {first_line}"
        if not self._streaming:
            self.rec.save(str(self.path))
        if recording_name:
            self.rec.send_recording_name(recording_name)
        # The sample buffer the flight fills (sim.flight.FlightLog), and its rows filled.
        self._buf, self._rows = log_buffer(SAMPLE_DTYPE, CHUNK_ROWS)
        # The GPS fixes' and the estimator status's buffers (sim.flight.FlightLog), and theirs.
        self._gps, self._gps_rows = log_buffer(FIX_ROW_DTYPE, CHUNK_ROWS)
        self._status, self._status_rows = log_buffer(STATUS_ROW_DTYPE, CHUNK_ROWS)
        self._events: list[MissionEvent] = []
        self.samples = 0
        self._closed = False
        # The map and the flown track (geodetic scenarios, from begin()): the world's
        # anchor, chunks of [t, true ENU, estimated ENU] kept for flown_track(), the last
        # true position drawn (lat, lon: the next track piece starts there), pieces sent.
        self._frame: LocalENU | None = None
        self._track_chunks: list[NDArray] = []
        self._track_end: NDArray | None = None
        self._map_pieces = {"track": 0, "gps": 0}
        self._plan: FlightPlan | None = None
        self._rate_hz = math.nan

    # -- FlightLog -----------------------------------------------------------------------

    def begin(self, sim: SimScenario, plan: FlightPlan, params: VehicleParams) -> None:
        """Send the blueprint (with the map for a geodetic scenario) and log the static scene:
        ground, home, targets, route, vehicle body, series styles, the map's static part."""
        rec = self.rec
        self._frame, self._plan, self._rate_hz = sim.scenario.frame, plan, sim.recording.rate_hz
        # make_default (not active): the layout a viewer opens with, as save(default_blueprint=...) sends it.
        rec.send_blueprint(blueprint(map_view=self._frame is not None, camera=sim.camera.enabled), make_active=False,
                           make_default=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        path = plan.full_path_enu_m
        pts = np.vstack([path, plan.targets_enu_m])
        lo, hi = pts[:, :2].min(axis=0) - GROUND_MARGIN_M, pts[:, :2].max(axis=0) + GROUND_MARGIN_M
        rec.log("world/ground", rr.Boxes3D(centers=[[*(lo + hi) / 2.0, -0.05]], half_sizes=[[*(hi - lo) / 2.0, 0.05]],
                                           colors=[[90, 120, 80, 255]], fill_mode="solid"), static=True)
        rec.log("world/home", rr.Points3D([plan.home_enu_m], labels=["home"], radii=1.5, colors=[_GREY]),
                static=True)
        labels = [f"{k}: {name}" for k, name in enumerate(plan.names, start=1)]
        rec.log("world/targets", rr.Points3D(plan.targets_enu_m, labels=labels, radii=2.0, colors=[_ORANGE]),
                static=True)
        drops = [[t, w] for t, w in zip(plan.targets_enu_m, plan.waypoints_enu_m)]
        rec.log("world/targets/drop_lines", rr.LineStrips3D(drops, radii=0.15, colors=[_GREY]), static=True)
        rec.log("world/route", rr.LineStrips3D([path], radii=0.4, colors=[_ORANGE], labels=["planned route"]),
                static=True)
        self._log_body(params)
        enu3 = [_RED, _GREEN, _BLUE]
        styles = {
            "world/trajectory": rr.Points3D.from_fields(radii=0.3, colors=[_BLUE]),
            "world/estimate": rr.Points3D.from_fields(radii=0.2, colors=[_PURPLE]),
            "world/gps": rr.Points3D.from_fields(radii=0.4, colors=[_RED]),
            "plots/gps_error": rr.SeriesPoints(names=["east", "north", "up"], colors=enu3, marker_sizes=2.0),
        }
        for axis in ("east", "north", "up"):
            styles[f"plots/position/{axis}/gps"] = rr.SeriesPoints(names=["GPS fix"], colors=[_RED], marker_sizes=2.0)
        lines = {  # the time series drawn as lines: their names and colours
            **{f"plots/position/{axis}": (["true", "setpoint", "estimate"], [_BLUE, _ORANGE, _PURPLE])
               for axis in ("east", "north", "up")},
            **{f"plots/attitude/{axis}": (["true", "estimate"], [_BLUE, _PURPLE]) for axis in ("roll", "pitch", "yaw")},
            "plots/rotor_thrust": ([f"rotor {i}" for i in range(4)], [_RED, _GREEN, _BLUE, _ORANGE]),
            "plots/cross_track": (["cross-track"], [_RED]),
            "plots/path_length": (["planned so far", "flown so far"], [_ORANGE, _BLUE]),
            "plots/speed": (["horizontal", "vertical"], [_BLUE, _GREEN]),
            "plots/nav_error": (["horizontal", "vertical"], [_PURPLE, _GREEN]),
            "plots/wind": (["east", "north", "up"], enu3),
            "plots/nav_error/filter": (["filter's horizontal 3 sigma"], [_GREY]),
            "plots/gate_rejections": (["GPS position (horizontal)", "GPS position (vertical)", "GPS velocity",
                                       "barometer", "resets to GPS"], [_RED, _ORANGE, _BLUE, _GREEN, _PURPLE]),
        }
        styles.update({entity: rr.SeriesLines(names=names, colors=colors) for entity, (names, colors) in lines.items()})
        for entity, style in styles.items():
            rec.log(entity, style, static=True)
        if self._frame is not None:
            self._log_map(plan, labels)

    def _lat_lon(self, enu_m: NDArray) -> NDArray:
        """World ENU (m, (n, 3)) to (latitude, longitude), deg, (n, 2): the order rerun's Geo* take."""
        geo = self._frame.to_geodetic(enu_m)
        return np.column_stack([geo[:, 1], geo[:, 0]])

    def _log_map(self, plan: FlightPlan, labels: list[str]) -> None:
        rec = self.rec
        rec.log("map/home", rr.GeoPoints(lat_lon=self._lat_lon(plan.home_enu_m[None, :]), radii=rr.Radius.ui_points(6.0),
                                         colors=[_GREY]), static=True)
        order = np.arange(1, len(labels) + 1)
        rec.log("map/targets", rr.AnnotationContext([(int(k), label) for k, label in zip(order, labels)]), static=True)
        rec.log("map/targets", rr.GeoPoints(lat_lon=self._lat_lon(plan.targets_enu_m), class_ids=order,
                                            radii=rr.Radius.ui_points(7.0), colors=[_ORANGE]), static=True)
        geo = self._lat_lon(plan.targets_enu_m)
        rows = "\n".join(f"| {label} | {lat:.7f} | {lon:.7f} |" for label, (lat, lon) in zip(labels, geo))
        rec.log("map/legend", rr.TextDocument(f"| visit: target | lat, deg | lon, deg |\n|---|---|---|\n{rows}\n",
                                              media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("map/route", rr.GeoLineStrings(lat_lon=[self._lat_lon(plan.full_path_enu_m)],
                                               radii=rr.Radius.ui_points(2.0), colors=[_ORANGE]), static=True)
        rec.log("map/vehicle", rr.GeoPoints.from_fields(radii=rr.Radius.ui_points(6.0), colors=[_BLUE]), static=True)

    def _map_piece(self, kind: str) -> str:
        """The entity of the next static piece of the track or the fixes."""
        k = self._map_pieces[kind]
        self._map_pieces[kind] = k + 1
        return f"map/{kind}/{k:04d}"

    def flown_track(self) -> FlownTrack | None:
        """What was flown (every sample written so far: call after :meth:`close` for all of
        it), for ``--track``; None for a local (x/y) scenario or before :meth:`begin`."""
        if self._frame is None:
            return None
        rows = np.vstack(self._track_chunks) if self._track_chunks else np.empty((0, 7))
        plan = self._plan
        return FlownTrack(self._frame, rows[:, 0], rows[:, 1:4], rows[:, 4:7], plan.names, plan.targets_enu_m,
                          self._rate_hz)

    def _log_body(self, params: VehicleParams) -> None:
        rec = self.rec
        rec.log("world/vehicle/body", rr.Transform3D(scale=BODY_DRAW_SCALE), static=True)
        rotors = params.rotor_pos_body_m
        rec.log("world/vehicle/body/arms", rr.LineStrips3D([[[0.0, 0.0, 0.0], r] for r in rotors], radii=0.012,
                                                           colors=[[40, 40, 40]]), static=True)
        # Rotor disks: radius from the arm length, front rotors red (PX4 colours the front).
        arm = float(np.linalg.norm(rotors[0, :2]))
        radius = 0.55 * arm
        a = np.linspace(0.0, 2.0 * math.pi, 25)
        circle = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)])
        disks = [circle + r for r in rotors]
        colors = [_RED if r[0] > 0 else _GREY for r in rotors]
        rec.log("world/vehicle/body/rotors", rr.LineStrips3D(disks, radii=0.008, colors=colors), static=True)
        rec.log("world/vehicle/body/hub", rr.Boxes3D(half_sizes=[[0.07, 0.07, 0.02]], colors=[[50, 50, 60]],
                                                     fill_mode="solid"), static=True)

    def sample_buffer(self) -> tuple[NDArray, NDArray]:
        """The sample buffer and its rows filled (:meth:`sim.flight.FlightLog.sample_buffer`):
        written when it is full (:meth:`flush_samples`), or at :meth:`close`."""
        return self._buf, self._rows

    def fix_buffer(self) -> tuple[NDArray, NDArray]:
        """The GPS fixes' buffer and its rows filled (:meth:`sim.flight.FlightLog.fix_buffer`)."""
        return self._gps, self._gps_rows

    def status_buffer(self) -> tuple[NDArray, NDArray]:
        """The estimator status's buffer and its rows filled (:meth:`sim.flight.FlightLog.status_buffer`)."""
        return self._status, self._status_rows

    def event(self, event: MissionEvent) -> None:
        """Buffer one mission event, sent with the samples' chunk (one send per chunk, not
        per event); at once when streaming to a viewer, which shows it as it happens."""
        self._events.append(event)
        if self._streaming:
            self._flush_events()

    def photos(self, photos: list[Photo]) -> None:
        """Log the camera's photos (rendered after the flight): each one's pose, pinhole and
        JPEG image at its time, so that the 3-D view draws the frustum with the photo."""
        if not photos:
            return
        times = rr.TimeColumn(TIMELINE, duration=[p.time_s for p in photos])
        quats = np.array([wxyz_to_xyzw(rotmat_to_quat(p.R_world_cam)) for p in photos])
        self._send(CAMERA_ENTITY, times, rr.Transform3D.columns(translation=np.array([p.centre_enu_m for p in photos]),
                                                                quaternion=quats))
        self._send(IMAGE_ENTITY, times, rr.Pinhole.columns(
            image_from_camera=[p.intrinsics.matrix for p in photos],
            resolution=[[p.intrinsics.width_px, p.intrinsics.height_px] for p in photos],
            camera_xyz=[rr.ViewCoordinates.RDF] * len(photos),
            image_plane_distance=[_image_plane_m(p) for p in photos]))
        self._send(IMAGE_ENTITY, times, rr.EncodedImage.columns(blob=[p.jpeg for p in photos],
                                                                media_type=["image/jpeg"] * len(photos)))

    def end(self, summary: FlightSummary) -> None:
        """Write what is buffered (the file is finished by :meth:`close`)."""
        self.flush()

    # -- writing -----------------------------------------------------------------------

    def flush(self) -> None:
        """Send every buffered sample, fix, estimator status and event."""
        self.flush_samples()

    def close(self) -> None:
        """Flush and disconnect: the file is complete. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.flush()
        finally:
            try:
                # A viewer that went away must not hang the run: the gRPC sink's flush
                # would wait for it forever. The file sink is flushed by the disconnect.
                self.rec.flush(timeout_sec=STREAM_FLUSH_TIMEOUT_S if self._streaming else math.inf)
            except RuntimeError:
                pass
            self.rec.disconnect()

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, entity: str, times: rr.TimeColumn, columns) -> None:
        self.rec.send_columns(entity, indexes=[times], columns=columns)

    def flush_samples(self) -> None:
        """Send the samples, fixes, estimator status and events buffered; the buffers are empty again."""
        self._flush_rows()
        self._flush_gps()  # the fixes of the same stretch of flight (a viewer draws them with the track)
        self._flush_status()
        self._flush_events()

    def _flush_events(self) -> None:
        events, self._events = self._events, []
        if events:
            self._send("events", rr.TimeColumn(TIMELINE, duration=[e.time_s for e in events]),
                       rr.TextLog.columns(text=[f"{e.kind}: {e.message}" for e in events],
                                          level=[_LEVELS[e.level] for e in events]))

    def _flush_rows(self) -> None:
        n = int(self._rows[0])
        if n == 0:
            return
        b = self._buf[:n]
        self._rows[0] = 0
        self.samples += n
        times = rr.TimeColumn(TIMELINE, duration=b.t)
        pos, est, sp = b.pos, b.est_pos, b.setpoint
        self._send("world/vehicle", times, rr.Transform3D.columns(translation=pos, quaternion=wxyz_to_xyzw(b.quat)))
        self._send("world/trajectory", times, rr.Points3D.columns(positions=pos))
        self._send("world/estimate", times, rr.Points3D.columns(positions=est))
        if self._frame is not None:
            self._map_samples(b.t, pos, est, times)
        true_deg, est_deg = euler_zyx_deg(b.quat), euler_zyx_deg(b.est_quat)
        vel, err = b.vel, est - pos
        scalars = {
            **{f"plots/position/{axis}": np.column_stack([pos[:, i], sp[:, i], est[:, i]])
               for i, axis in enumerate(("east", "north", "up"))},
            **{f"plots/attitude/{axis}": np.column_stack([true_deg[:, i], est_deg[:, i]])
               for i, axis in enumerate(("roll", "pitch", "yaw"))},
            "plots/rotor_thrust": b.thrust,
            "plots/cross_track": b.cross_track,
            "plots/path_length": np.column_stack([b.planned, b.flown]),
            "plots/speed": np.column_stack([np.hypot(vel[:, 0], vel[:, 1]), vel[:, 2]]),
            "plots/nav_error": np.column_stack([np.hypot(err[:, 0], err[:, 1]), err[:, 2]]),
            "plots/wind": b.wind,
        }
        for entity, values in scalars.items():
            self._send(entity, times, rr.Scalars.columns(scalars=values))

    def _map_samples(self, t: NDArray, pos: NDArray, est: NDArray, times: rr.TimeColumn) -> None:
        """The chunk's true positions on the map (one vectorised conversion), kept for the track."""
        self._track_chunks.append(np.column_stack([t, pos, est]))
        lat_lon = self._lat_lon(pos)
        self._send("map/vehicle", times, rr.GeoPoints.columns(positions=lat_lon))
        line = lat_lon if self._track_end is None else np.vstack([self._track_end, lat_lon])
        self._track_end = lat_lon[-1:]
        if len(line) >= 2:
            self.rec.log(self._map_piece("track"), rr.GeoLineStrings(lat_lon=[line], radii=rr.Radius.ui_points(1.5),
                                                                     colors=[_BLUE]), static=True)

    def _flush_gps(self) -> None:
        n = int(self._gps_rows[0])
        if n == 0:
            return
        g = self._gps[:n]
        self._gps_rows[0] = 0
        times = rr.TimeColumn(TIMELINE, duration=g.t)
        fix, truth = g.fix, g.truth
        self._send("world/gps", times, rr.Points3D.columns(positions=fix))
        for i, axis in enumerate(("east", "north", "up")):
            self._send(f"plots/position/{axis}/gps", times, rr.Scalars.columns(scalars=fix[:, i]))
        self._send("plots/gps_error", times, rr.Scalars.columns(scalars=fix - truth))
        if self._frame is not None:
            self.rec.log(self._map_piece("gps"), rr.GeoPoints(lat_lon=self._lat_lon(fix), radii=rr.Radius.ui_points(2.5),
                                                              colors=[_RED]), static=True)

    def _flush_status(self) -> None:
        n = int(self._status_rows[0])
        if n == 0:
            return
        st = self._status[:n]
        self._status_rows[0] = 0
        times = rr.TimeColumn(TIMELINE, duration=st.t)
        self._send("plots/nav_error/filter", times, rr.Scalars.columns(scalars=3.0 * st.eph_m))
        counts = np.column_stack([st.rejected_gps_pos_h, st.rejected_gps_pos_v, st.rejected_gps_vel, st.rejected_baro,
                                  st.gps_resets]).astype(float)
        self._send("plots/gate_rejections", times, rr.Scalars.columns(scalars=counts))


def _image_plane_m(photo: Photo) -> float:
    """Where the 3-D view draws a photo's image plane: on the ground (its depth there along
    the optical axis) when the camera looks down by more than about 6 deg, else
    IMAGE_PLANE_DEFAULT_M, m."""
    down = -float(photo.R_world_cam[2, 2])
    height = float(photo.centre_enu_m[2])
    return height / down if down > 0.1 and height > 0.0 else IMAGE_PLANE_DEFAULT_M


# -- python -m sim.tune --out: predicted and flown step responses (issue 6) ----------------
# Appended for sim/tune.py (sim/tuning/report.py's TuningReport, read by duck typing so that this
# module imports nothing of the tuning code); nothing above uses it.
#
# Layout, on the TUNE_TIMELINE timeline (seconds from the step), in each loop's unit:
#     tune/<loop>/linear      the linear model's step response, at the loop's sample instants
#     tune/<loop>/mujoco      the same step flown in MuJoCo, every physics step
#     tune/<loop>/setpoint    the step
#     tune/summary            the table of python -m sim.tune (TextDocument, static)

TUNE_TIMELINE = "step_time"


def tuning_blueprint(loops: list[tuple[str, str]]) -> rrb.Blueprint:
    """One time-series view per loop (``(name, unit)`` pairs) beside the summary table."""
    views = [rrb.TimeSeriesView(origin=f"tune/{name}", name=f"{name}: linear / MuJoCo / step, {unit}")
             for name, unit in loops]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Grid(*views), rrb.TextDocumentView(origin="tune/summary", name="margins"),
                       column_shares=[3, 1]),
    )


def record_tuning(path: str | Path, report) -> None:
    """Write each loop's predicted and simulated step responses to a ``.rrd`` file.

    Args:
        path: the file (complete on return).
        report: a ``sim.tuning.report.TuningReport``: ``loops`` rows with ``name``, ``unit``,
            ``plan.amplitude``, ``analysis.step`` (``time_s``, unit ``response``) and
            ``simulated`` (``time_s``, ``response``), and ``table()``.
    """
    rows = [r for r in report.loops if r.plan is not None]
    rec = rr.RecordingStream(f"{APPLICATION_ID}_tune")
    rec.save(str(path), default_blueprint=tuning_blueprint([(r.name, r.unit) for r in rows]))
    try:
        rec.log("tune/summary", rr.TextDocument(report.table(), media_type="text/plain"), static=True)
        for r in rows:
            base = f"tune/{r.name}"
            rec.log(f"{base}/linear", rr.SeriesLines(names=["linear model"], colors=[_ORANGE]), static=True)
            rec.log(f"{base}/mujoco", rr.SeriesLines(names=["MuJoCo"], colors=[_BLUE]), static=True)
            rec.log(f"{base}/setpoint", rr.SeriesLines(names=["step"], colors=[_GREY]), static=True)
            step, sim, a = r.analysis.step, r.simulated, r.plan.amplitude
            # The prediction runs to the slowest pole's horizon: cut it where the flight ends.
            end = float(sim.time_s[-1]) if sim is not None else float(step.time_s[-1])
            keep = step.time_s <= end + 1e-9
            rec.send_columns(f"{base}/linear", indexes=[rr.TimeColumn(TUNE_TIMELINE, duration=step.time_s[keep])],
                             columns=rr.Scalars.columns(scalars=a * step.response[keep]))
            if sim is not None:
                rec.send_columns(f"{base}/mujoco", indexes=[rr.TimeColumn(TUNE_TIMELINE, duration=sim.time_s)],
                                 columns=rr.Scalars.columns(scalars=sim.response))
            rec.send_columns(f"{base}/setpoint", indexes=[rr.TimeColumn(TUNE_TIMELINE, duration=[0.0, end])],
                             columns=rr.Scalars.columns(scalars=[a, a]))
    finally:
        rec.flush()
        rec.disconnect()
