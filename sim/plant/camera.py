"""The reconnaissance camera: a 1/2.3 in camera on an ideal two-axis gimbal, its pinhole
model, and its photos rendered with MuJoCo's offscreen renderer (issue 14).

Frames and units: world ENU, body FLU (``models/quad.xml``), metres, radians inside. The
camera frame is the pinhole's (OpenCV's, and rerun's default ``RDF``): x right and y down
in the image, z forward along the optical axis; ``R_world_cam`` has those axes as its
columns. A MuJoCo camera looks along its -z with its y up (:func:`mujoco_cam_xmat`).

The gimbal is ideal (kinematic, as the camera of ``models/quad.xml`` says): its roll is
held at 0 and its pitch at ``camera.gimbal_pitch_deg`` (-90: straight down, 0: level,
DJI's convention), its yaw follows the vehicle's heading (the body x axis projected on the
ground), and its optical centre is the mount point of the model's camera, carried by the
body. Nothing of it touches the physics: the photos are rendered after the flight from the
true poses taken at each dwell start (and, for the video, from the recording's samples).

The pinhole (square pixels, principal point at the image centre; pixel coordinates from
the top-left corner of the image, so the centre of pixel (i, j) is (i + 0.5, j + 0.5))::

    u = fx x / z + cx,  v = fy y / z + cy,  fx = fy = (W / 2) / tan(hfov / 2),  cx = W / 2,  cy = H / 2

and the ground sample distance of a point at depth z (metres per pixel on a plane facing
the camera; on the ground straight below a nadir camera at height h it is the textbook
2 h tan(hfov / 2) / W)::

    GSD = z / fx

The world the renderer sees (:func:`dress_world`) is a copy of ``models/quad.xml``,
built per scenario with ``mujoco.MjSpec``; every addition is visual only (contype 0,
conaffinity 0, on the world body: no mass on a moving body) and the flight's own model is
never touched: a plain ground; around each target and home a tile of ground, and along
the planned route (``Scene.path``) cells of ground covering the camera's nadir footprint,
whose textures are drawn here with Pillow (grid lines every 10 m on multiples of 10 m from
home, every 50 m bolder, each line labelled with its distance east or north of home beside
every 10 m segment; north arrows; the targets' names), a magenta disc of
``MARKER_RADIUS_M`` on each target and a cyan square frame around home. A tilted gimbal
sees past the corridor, onto the plain ground.

Rendering needs OpenGL. With no display, ``sim/__init__.py`` sets ``MUJOCO_GL=egl`` before
MuJoCo is imported (MuJoCo picks its backend then); where no GL works at all,
:func:`open_renderer` returns the reason in one line and the flight goes on without photos.
This module does not import rerun (``sim.recorder`` logs the photos).
"""

from __future__ import annotations

import functools
import gc
import io
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.rotations import quat_to_rotmat, yaw_of_quat

if TYPE_CHECKING:
    from sim.scenario import CameraConfig

CAMERA_NAME = "gimbal"  # the camera of models/quad.xml
GROUND_GEOM = "ground"
# The markers (visual only), m: a disc on each target, 2 m across (24 px at the default
# 30 m over the default lens: 2 m / 0.082 m per px), and a square frame around home.
MARKER_RADIUS_M = 1.0
MARKER_HALF_THICKNESS_M = 0.01
HOME_FRAME_HALF_SIDE_M = 3.0
HOME_FRAME_HALF_WIDTH_M = 0.15
# The markers' colours (RGBA, 0-1): magenta and cyan, far from the ground's greens and
# the lines' white, so that a test finds them by their hue.
MARKER_RGBA = (1.0, 0.0, 1.0, 1.0)
HOME_RGBA = (0.0, 0.9, 1.0, 1.0)
# The ground (RGB, 0-255): a grass green; the grid lines and labels in off-white.
GROUND_RGB = (96, 112, 84)
LINE_RGB = (235, 235, 225)
# The grid: lines every GRID_M metres on multiples of it from home, every GRID_MAJOR_M
# bolder; labels (metres east and north of home) every GRID_LABEL_M metres.
GRID_M = 10.0
GRID_MAJOR_M = 50.0
LINE_HALF_WIDTH_M = 0.1
# Every grid line is labelled with its distance from home ("E40" east of home, "N20" north),
# beside the middle of each of its 10 m segments, upright (north up). The labels' capital
# height, m: 1.2 m is 15 px at the default GSD (0.082 m/px), 10 texels of TILE_TEXEL_M;
# on tiles too coarse to draw it in LABEL_MIN_TEXELS texels (a long cruise's corridor) the
# labels are left out rather than smudged. Pillow's default font (FreeType) has a capital
# height of 0.8 of its size.
LABEL_CAP_M = 1.2
LABEL_MIN_TEXELS = 6
FONT_CAP_PER_SIZE = 0.8
# The tiles: texels of at most this size, m (the default GSD is 0.08 m: 1.5 px a texel), at most
# MAX_TILE_TEXELS on a side, and all tiles together at most MAX_TEXELS texels (a scenario
# of many targets gets coarser tiles instead of gigabytes of textures).
TILE_TEXEL_M = 0.125
MAX_TILE_TEXELS = 1024
MAX_TEXELS = 16_000_000
# The route's corridor (the footprint around every leg) is paved with square cells of
# CORRIDOR_CELL_M (on multiples of GRID_M from home: their edges lie on grid lines), side by
# side at one height, none overlapping. The target and home tiles lie above them and get
# at most TILE_SHARE of MAX_TEXELS; the corridor has the rest, its texels as fine as
# TILE_TEXEL_M where that fits and coarser where not. A corridor of more than
# MAX_CORRIDOR_CELLS cells gets cells twice (four times, ...) as wide instead, so that a
# long cruise costs a bounded number of geoms and textures.
CORRIDOR_CELL_M = 20.0
MAX_CORRIDOR_CELLS = 1500
TILE_SHARE = 0.5
# The tiles lie this far apart in height (the corridor's cells at 1 step, the i-th target or
# home tile at (2 + i mod (TILE_LEVELS - 1)) steps), so that overlapping tiles do not fight
# in the depth buffer, m; the markers above them all.
TILE_STEP_M = 0.003
TILE_LEVELS = 8
# Clipping planes of the render, m (MuJoCo scales vis.map.znear/zfar by the model's
# extent, set to 1 m in the dressed copy): near 0.2 m clears the gimbal's own housing
# (0.005 m above the optical centre) and, with a 24-bit depth buffer, resolves 0.3 mm at
# 30 m (z^2 / (near 2^24)), a tenth of TILE_STEP_M.
Z_NEAR_M = 0.2
Z_FAR_M = 20_000.0
# MuJoCo's render flags switched off: shadows, reflections, skybox and haze cost most of
# a frame on a software GL (Mesa llvmpipe) and add nothing to a survey photo.
_FLAGS_OFF = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX,
              mujoco.mjtRndFlag.mjRND_HAZE)


# -- the pinhole --------------------------------------------------------------------------


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with square pixels and its principal point at the image centre.

    Attributes:
        width_px, height_px: the image, px.
        hfov_rad: horizontal field of view, rad.
    """

    width_px: int
    height_px: int
    hfov_rad: float

    def __post_init__(self) -> None:
        if not (self.width_px > 0 and self.height_px > 0 and 0.0 < self.hfov_rad < math.pi):
            raise ValueError(f"Intrinsics: expected a positive size and 0 < hfov < pi, got {self}")

    @property
    def focal_px(self) -> float:
        """fx = fy, px."""
        return 0.5 * self.width_px / math.tan(0.5 * self.hfov_rad)

    @property
    def principal_px(self) -> tuple[float, float]:
        """(cx, cy), px."""
        return 0.5 * self.width_px, 0.5 * self.height_px

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view, rad (square pixels)."""
        return 2.0 * math.atan(0.5 * self.height_px / self.focal_px)

    @property
    def matrix(self) -> NDArray:
        """K, (3, 3): image_from_camera."""
        f, (cx, cy) = self.focal_px, self.principal_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def camera_id(model: mujoco.MjModel) -> int:
    """The id of the gimbal camera of ``models/quad.xml``."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
    if cam < 0:
        raise ValueError(f"the model has no camera named {CAMERA_NAME!r}")
    return cam


def lens_hfov_deg(model: mujoco.MjModel) -> float:
    """The horizontal field of view of the model's camera, deg: 2 atan(sensor width / 2 f)
    from its ``sensorsize`` and ``focal`` (the datasheet figures of ``models/quad.xml``)."""
    cam = camera_id(model)
    width_m, focal_m = float(model.cam_sensorsize[cam, 0]), float(model.cam_intrinsic[cam, 0])
    if not (width_m > 0.0 and focal_m > 0.0):
        raise ValueError(f"camera {CAMERA_NAME!r} has no sensorsize and focal length")
    return math.degrees(2.0 * math.atan(0.5 * width_m / focal_m))


def intrinsics(model: mujoco.MjModel, config: CameraConfig) -> Intrinsics:
    """The rendered image's pinhole: the scenario's size and field of view (default: the lens's)."""
    fov_deg = config.fov_deg if config.fov_deg is not None else lens_hfov_deg(model)
    return Intrinsics(config.width, config.height, math.radians(fov_deg))


def mount_body_m(model: mujoco.MjModel) -> NDArray:
    """The gimbal's mount point (the optical centre) in the body frame, m, (3,)."""
    return model.cam_pos[camera_id(model)].copy()


def gimbal_rotation(body_quat_wxyz: ArrayLike, pitch_rad: float) -> NDArray:
    """``R_world_cam`` (3, 3) of the ideal gimbal: yaw the body's heading, pitch
    ``pitch_rad`` (negative down), roll 0; columns: image right, image down, optical axis."""
    yaw = yaw_of_quat(body_quat_wxyz)
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch_rad), math.sin(pitch_rad)
    forward = np.array([cp * cy, cp * sy, sp])
    right = np.array([sy, -cy, 0.0])  # the heading's right (body -y when level), horizontal
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])


def gimbal_pose(body_pos_enu_m: ArrayLike, body_quat_wxyz: ArrayLike, mount_m: ArrayLike,
                pitch_rad: float) -> tuple[NDArray, NDArray]:
    """The camera's optical centre (ENU, m, (3,)) and ``R_world_cam`` of a body pose: the
    mount carried by the body, the orientation the gimbal's (:func:`gimbal_rotation`)."""
    centre = np.asarray(body_pos_enu_m, dtype=float) + quat_to_rotmat(body_quat_wxyz) @ np.asarray(mount_m, dtype=float)
    return centre, gimbal_rotation(body_quat_wxyz, pitch_rad)


def mujoco_cam_xmat(R_world_cam: NDArray) -> NDArray:
    """MuJoCo's camera frame (x right, y up, looking along -z) of a pinhole's ``R_world_cam``, (9,)."""
    return (R_world_cam * np.array([1.0, -1.0, -1.0])).reshape(9)


def project(points_enu_m: ArrayLike, centre_enu_m: NDArray, R_world_cam: NDArray,
            intr: Intrinsics) -> tuple[NDArray, NDArray]:
    """Pixel coordinates (u right, v down, px, (n, 2)) and depths along the optical axis
    (m, (n,); <= 0: behind the camera, the pixels then meaningless) of world points (n, 3)."""
    p_cam = (np.atleast_2d(np.asarray(points_enu_m, dtype=float)) - centre_enu_m) @ R_world_cam
    z = p_cam[:, 2]
    f, (cx, cy) = intr.focal_px, intr.principal_px
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.column_stack([f * p_cam[:, 0] / z + cx, f * p_cam[:, 1] / z + cy])
    return uv, z


def ground_sample_distance_m(depth_m: float, intr: Intrinsics) -> float:
    """Metres per pixel at depth ``depth_m`` along the optical axis: depth / f."""
    return depth_m / intr.focal_px


@dataclass(frozen=True)
class PhotoFigure:
    """Where a target lies in its photo (the summary's ``photo`` of a visit).

    Attributes:
        in_frame: the target's true position projects inside the image, in front of the camera.
        offset_px: (u, v) of that projection from the image centre, px (u right, v down);
            None when it lies behind the camera.
        ground_sample_distance_m: metres per pixel at the target's depth (:func:`ground_sample_distance_m`);
            None when it lies behind the camera.
    """

    in_frame: bool
    offset_px: tuple[float, float] | None
    ground_sample_distance_m: float | None

    @classmethod
    def of(cls, target_enu_m: ArrayLike, centre_enu_m: NDArray, R_world_cam: NDArray, intr: Intrinsics) -> PhotoFigure:
        """The figure of a target (true position, m, (3,)) in a photo taken from a true camera pose."""
        uv, z = project(target_enu_m, centre_enu_m, R_world_cam, intr)
        if not z[0] > 0.0:
            return cls(False, None, None)
        u, v = float(uv[0, 0]), float(uv[0, 1])
        cx, cy = intr.principal_px
        inside = 0.0 <= u < intr.width_px and 0.0 <= v < intr.height_px
        return cls(inside, (u - cx, v - cy), ground_sample_distance_m(float(z[0]), intr))

    def to_json(self) -> dict:
        return {"in_frame": self.in_frame, "offset_px": None if self.offset_px is None else list(self.offset_px),
                "ground_sample_distance_m": self.ground_sample_distance_m}


# -- what is photographed -------------------------------------------------------------------


@dataclass(frozen=True)
class Capture:
    """A true body pose to photograph: at a target's dwell start (``target`` its index in
    the plan's visiting order) or a video frame (``target`` -1)."""

    time_s: float
    target: int
    body_pos_enu_m: NDArray
    body_quat_wxyz: NDArray


@dataclass(frozen=True)
class Photo:
    """A rendered photo.

    Attributes:
        time_s: when it was taken (simulated), s.
        target: the target's name, or None for a video frame.
        centre_enu_m: the optical centre, m, (3,); ``R_world_cam`` the orientation (3, 3).
        intrinsics: its pinhole.
        jpeg: the image, JPEG.
        figure: the target's place in it (targets only).
    """

    time_s: float
    target: str | None
    centre_enu_m: NDArray
    R_world_cam: NDArray
    intrinsics: Intrinsics
    jpeg: bytes
    figure: PhotoFigure | None = None


@dataclass
class CaptureList:
    """The poses a flight asks to photograph (``sim.flight`` fills it), in time order.

    Args:
        video_rate_hz: frames of the video per second of simulated time (0: none).
    """

    video_rate_hz: float = 0.0
    captures: list[Capture] = field(default_factory=list)
    _next_frame_s: float = 0.0

    def target(self, time_s: float, k: int, qpos: NDArray) -> None:
        """A target's dwell start: the free joint's true pose (``qpos[0:7]``)."""
        self.captures.append(Capture(float(time_s), int(k), np.array(qpos[0:3]), np.array(qpos[3:7])))

    def video(self, t: NDArray, pos: NDArray, quat_wxyz: NDArray) -> None:
        """Samples of the recording (times (n,), true positions (n, 3), attitudes (n, 4)):
        the first at or after each frame time (k / video_rate_hz) is a frame."""
        if not self.video_rate_hz > 0.0:
            return
        period = 1.0 / self.video_rate_hz
        for i in range(len(t)):
            if t[i] >= self._next_frame_s - 1e-9 * period:
                self.captures.append(Capture(float(t[i]), -1, np.array(pos[i]), np.array(quat_wxyz[i])))
                self._next_frame_s += period * max(1.0, math.floor((t[i] - self._next_frame_s) / period) + 1.0)


# -- the world, dressed for the camera ---------------------------------------------------------


@dataclass(frozen=True)
class Scene:
    """What the photos show: the targets (visiting order) and home, ENU m; the path flown
    at cruise altitude (``FlightPlan.cruise_path_enu_m``, (k, 3)), whose corridor is
    textured too; None: over home, then the targets in order."""

    names: tuple[str, ...]
    targets_enu_m: NDArray
    home_enu_m: NDArray
    cruise_altitude_m: float
    path_enu_m: NDArray | None = None

    def path(self) -> NDArray:
        """The cruise path's horizontal vertices, ENU m, (k, 2)."""
        if self.path_enu_m is not None:
            return np.asarray(self.path_enu_m, dtype=float)[:, :2]
        return np.vstack([np.asarray(self.home_enu_m, dtype=float)[None, :2],
                          np.asarray(self.targets_enu_m, dtype=float).reshape(-1, 3)[:, :2]])


def _footprint_reach_m(intr: Intrinsics, altitude_m: float) -> float:
    """How far from the point below it a nadir camera at the cruise altitude sees the
    ground: the footprint's half-diagonal with a fifth more (tilt, height error), at least 20 m."""
    half_w = altitude_m * math.tan(0.5 * intr.hfov_rad)
    half_h = altitude_m * math.tan(0.5 * intr.vfov_rad)
    return max(1.2 * math.hypot(half_w, half_h), 20.0)


def _tile_half_side_m(intr: Intrinsics, altitude_m: float) -> float:
    """Half the side of a target's tile: the footprint's reach up to a whole multiple of the grid."""
    return GRID_M * math.ceil(_footprint_reach_m(intr, altitude_m) / GRID_M)


def corridor_cells(path_xy_m: NDArray, reach_m: float, cell_m: float) -> NDArray:
    """The south-west corners (ENU m, (n, 2), on multiples of ``cell_m``) of the square cells
    of side ``cell_m`` that come within ``reach_m`` of the polyline ``path_xy_m`` ((k, 2), m):
    a cell is in when its centre lies within reach + half its diagonal of a leg."""
    path = np.atleast_2d(np.asarray(path_xy_m, dtype=float))
    if len(path) == 1:
        path = np.vstack([path, path])
    grow = reach_m + cell_m / math.sqrt(2.0)
    found: list[NDArray] = []
    for a, b in zip(path[:-1], path[1:]):
        lo = np.floor((np.minimum(a, b) - grow) / cell_m).astype(np.int64)
        hi = np.floor((np.maximum(a, b) + grow) / cell_m).astype(np.int64)
        ij = np.stack(np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij"),
                      axis=-1).reshape(-1, 2)
        centre = (ij + 0.5) * cell_m
        ab = b - a
        s = np.clip(((centre - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        dist = np.linalg.norm(centre - (a + s[:, None] * ab), axis=1)
        found.append(ij[dist <= grow])
    cells = np.unique(np.vstack(found), axis=0)
    return cells * cell_m


@functools.lru_cache(maxsize=16)
def _font(size_px: int):
    from PIL import ImageFont
    return ImageFont.load_default(size=max(8, int(size_px)))


@functools.lru_cache(maxsize=4096)
def _label_mask(text: str, size_px: int, anchor: str):
    """A label drawn once (Pillow's default font): its mask ("L" image) and the offset of
    its top-left corner from the anchor point, texels."""
    from PIL import Image, ImageDraw
    font = _font(size_px)
    left, top, right, bottom = font.getbbox(text, anchor=anchor)
    mask = Image.new("L", (max(1, right - left), max(1, bottom - top)), 0)
    ImageDraw.Draw(mask).text((-left, -top), text, fill=255, font=font, anchor=anchor)
    return mask, (left, top)


def _label(draw, xy: tuple[float, float], text: str, size_px: float, anchor: str) -> None:
    """``draw.text`` of a grid label, from the cache (the same few strings on every tile)."""
    mask, (dx, dy) = _label_mask(text, max(8, int(size_px)), anchor)
    draw.bitmap((round(xy[0] + dx), round(xy[1] + dy)), mask, fill=LINE_RGB)


def grid_label(v_m: float, east: bool) -> str:
    """The label of the grid line ``v_m`` metres east (``east``) or north of home: "E40",
    "W30", "N20", "S10"; the lines through home "E0" and "N0"."""
    pos, neg = ("E", "W") if east else ("N", "S")
    return f"{pos if v_m >= -0.5 else neg}{abs(v_m):.0f}"


def _north_arrow(draw, x_px: float, y_px: float, half_px: float, tau: float, font) -> None:
    """A north arrow (shaft, head, "N" over it) centred at texel (x_px, y_px), 2 half_px long."""
    base, tip = y_px + half_px, y_px - half_px
    draw.line([x_px, base, x_px, tip], fill=LINE_RGB, width=max(1, int(0.3 / tau)))
    draw.polygon([(x_px, tip - 1.0 / tau), (x_px - 0.8 / tau, tip + 0.6 / tau), (x_px + 0.8 / tau, tip + 0.6 / tau)],
                 fill=LINE_RGB)
    draw.text((x_px, tip - 1.3 / tau), "N", fill=LINE_RGB, font=font, anchor="mb")


def tile_texture(x0_m: float, y0_m: float, side_m: float, texels: int, marks: Sequence[tuple[NDArray, str]],
                 home_enu_m: NDArray | None) -> NDArray:
    """The texture (texels x texels x 3, uint8; row 0 north, column 0 west) of the square
    of ground from (x0_m, y0_m) (its south-west corner, ENU m, on multiples of GRID_M) of
    side ``side_m``: the grid, its labels and north arrows (where legible), a north arrow by
    and the name of each target of ``marks`` ((position, name)), and HOME."""
    from PIL import Image, ImageDraw

    tau = side_m / texels  # m per texel
    img = Image.new("RGB", (texels, texels), GROUND_RGB)
    draw = ImageDraw.Draw(img)

    def col(x: float) -> float:
        return (x - x0_m) / tau

    def row(y: float) -> float:
        return (y0_m + side_m - y) / tau

    x_lines = np.arange(math.ceil(x0_m / GRID_M), math.floor((x0_m + side_m) / GRID_M) + 1) * GRID_M
    y_lines = np.arange(math.ceil(y0_m / GRID_M), math.floor((y0_m + side_m) / GRID_M) + 1) * GRID_M
    for lines, vertical in ((x_lines, True), (y_lines, False)):
        for v in lines:
            half = LINE_HALF_WIDTH_M * (2.0 if abs(math.remainder(v, GRID_MAJOR_M)) < 1e-6 else 1.0) / tau
            c = col(v) if vertical else row(v)
            box = [c - half, 0, c + half, texels] if vertical else [0, c - half, texels, c + half]
            draw.rectangle(box, fill=LINE_RGB)
    if LABEL_CAP_M / tau >= LABEL_MIN_TEXELS:
        # Each line labelled beside the middle of each of its segments: a north-south line's
        # label just east of it, an east-west line's just north of it, centred on the segment.
        # The tiles' edges lie on grid lines, so the labels of the segments starting on the tile
        # lie on it (a label is under half a segment long).
        size = LABEL_CAP_M / FONT_CAP_PER_SIZE / tau
        small = _font(int(size))
        gap = 2.0 * LINE_HALF_WIDTH_M + 0.2  # m between a label and its line (a major line's width)
        xs = np.arange(math.floor(x0_m / GRID_M), math.ceil((x0_m + side_m) / GRID_M)) * GRID_M
        ys = np.arange(math.floor(y0_m / GRID_M), math.ceil((y0_m + side_m) / GRID_M)) * GRID_M
        for x in xs:
            for y in ys:
                _label(draw, (col(x + gap), row(y + 0.5 * GRID_M)), grid_label(x, True), size, "lm")
                _label(draw, (col(x + 0.5 * GRID_M), row(y + gap)), grid_label(y, False), size, "ms")
        # North arrows at the middle of the cell north-east of each major intersection.
        for x in xs[np.abs(np.remainder(xs + 0.5 * GRID_MAJOR_M, GRID_MAJOR_M) - 0.5 * GRID_MAJOR_M) < 1e-6]:
            for y in ys[np.abs(np.remainder(ys + 0.5 * GRID_MAJOR_M, GRID_MAJOR_M) - 0.5 * GRID_MAJOR_M) < 1e-6]:
                _north_arrow(draw, col(x + 0.5 * GRID_M), row(y + 0.5 * GRID_M) + 1.0 / tau, 1.6 / tau, tau, small)
    big = _font(int(2.5 / tau))  # names 2.5 m tall
    for pos, name in marks:
        cx, cy = col(pos[0]), row(pos[1])
        r = 2.5 * MARKER_RADIUS_M / tau
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=LINE_RGB, width=max(1, int(0.2 / tau)))
        draw.text((cx + r + 0.5 / tau, cy - r), name, fill=LINE_RGB, font=big, anchor="lt")
        # The north arrow, 6 m east of the target.
        _north_arrow(draw, cx + (r + 6.0 / tau), cy, 3.0 / tau, tau, big)
    if home_enu_m is not None:
        hx, hy = col(home_enu_m[0]), row(home_enu_m[1])
        s = (HOME_FRAME_HALF_SIDE_M + 0.6) / tau
        draw.text((hx - s, hy + s), "HOME", fill=LINE_RGB, font=big, anchor="lt")
    return np.asarray(img)


def dress_world(model_path: str, scene: Scene, intr: Intrinsics) -> mujoco.MjModel:
    """The model the camera renders: ``models/quad.xml`` with a plain ground, a labelled
    tile around each target and home, the route's corridor paved with labelled cells, the markers; clipping planes for a survey camera
    and an offscreen buffer of the image's size; the camera's pinhole set to ``intr``."""
    spec = mujoco.MjSpec.from_file(model_path)
    spec.stat.extent = 1.0  # so that vis.map.znear / zfar are in metres
    spec.visual.map.znear, spec.visual.map.zfar = Z_NEAR_M, Z_FAR_M
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, intr.width_px)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, intr.height_px)
    spec.visual.quality.shadowsize = 0  # no shadow map: shadows are off (_FLAGS_OFF), its 4096^2 buffer costs the start
    spec.visual.headlight.ambient = [0.45, 0.45, 0.45]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    # The plain ground: a flat texture of the tiles' background under the same matte material
    # (MuJoCo lights a textured and an untextured material differently), so that the two meet
    # without a seam.
    flat = spec.add_texture()
    flat.name, flat.type, flat.width, flat.height, flat.nchannel = "camera_ground", mujoco.mjtTexture.mjTEXTURE_2D, \
        8, 8, 3
    flat.data = np.full((8, 8, 3), GROUND_RGB, dtype=np.uint8).tobytes()
    flat.colorspace = mujoco.mjtColorSpace.mjCOLORSPACE_LINEAR
    ground = spec.add_material()
    ground.name, ground.specular, ground.shininess, ground.reflectance = "camera_ground", 0.0, 0.0, 0.0
    ground.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "camera_ground"
    for geom in spec.geoms:
        if geom.name == GROUND_GEOM:
            geom.material = ground.name
    world = spec.worldbody

    def visual(geom) -> None:
        geom.contype, geom.conaffinity, geom.group = 0, 0, 1

    # The tiles: one per distinct target and one at home, on the grid.
    places: list[tuple[NDArray, list[tuple[NDArray, str]], bool]] = []
    seen: set[str] = set()
    for name, pos in zip(scene.names, scene.targets_enu_m):
        if name not in seen:
            seen.add(name)
            places.append((np.asarray(pos, dtype=float), [(np.asarray(pos, dtype=float), name)], False))
    places.append((np.asarray(scene.home_enu_m, dtype=float), [], True))
    half = _tile_half_side_m(intr, scene.cruise_altitude_m)
    side = 2.0 * half
    texels = min(MAX_TILE_TEXELS, int(math.ceil(side / TILE_TEXEL_M)),
                 int(math.sqrt(TILE_SHARE * MAX_TEXELS / len(places))))
    texels = max(texels, 64)

    def add_tile(name: str, x0: float, y0: float, tile_side: float, pixels: NDArray, level: int) -> None:
        tex = spec.add_texture()
        tex.name, tex.type, tex.width, tex.height, tex.nchannel = name, mujoco.mjtTexture.mjTEXTURE_2D, \
            pixels.shape[1], pixels.shape[0], 3
        tex.data = pixels.tobytes()
        tex.colorspace = mujoco.mjtColorSpace.mjCOLORSPACE_LINEAR  # as the plain ground's rgba
        mat = spec.add_material()
        mat.name, mat.specular, mat.shininess, mat.reflectance = name, 0.0, 0.0, 0.0
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = name
        g = world.add_geom()
        g.name, g.type, g.material = name, mujoco.mjtGeom.mjGEOM_PLANE, name
        # One rendering quad: the headlight is directional and nothing is specular, so a
        # finer plane would light the same; fewer quads render faster.
        g.size = [0.5 * tile_side, 0.5 * tile_side, 0.5 * tile_side]
        g.pos = [x0 + 0.5 * tile_side, y0 + 0.5 * tile_side, TILE_STEP_M * level]
        visual(g)

    tile_corners = [(GRID_M * math.floor((c[0] - half) / GRID_M), GRID_M * math.floor((c[1] - half) / GRID_M))
                    for c, _, _ in places]
    # The corridor: cells side by side at the lowest level, with what the target tiles leave
    # of the texel budget.
    reach = _footprint_reach_m(intr, scene.cruise_altitude_m)
    cell = CORRIDOR_CELL_M
    corners = corridor_cells(scene.path(), reach, cell)
    while len(corners) > MAX_CORRIDOR_CELLS:
        cell *= 2.0
        corners = corridor_cells(scene.path(), reach, cell)
    t0 = np.array(tile_corners)
    under_tile = np.any((t0[None, :, 0] <= corners[:, None, 0]) & (corners[:, None, 0] + cell <= t0[None, :, 0] + side)
                        & (t0[None, :, 1] <= corners[:, None, 1]) & (corners[:, None, 1] + cell <= t0[None, :, 1] + side),
                        axis=1)
    corners = corners[~under_tile]  # the cells wholly under a target's or home's tile are not drawn
    # The budget's rest (at least (1 - TILE_SHARE) MAX_TEXELS) over at most MAX_CORRIDOR_CELLS
    # cells: at least 73 texels a side.
    budget = max(MAX_TEXELS - len(places) * texels ** 2, 0)  # < 0 only past 1953 targets (their 64-texel floor)
    cell_texels = max(8, min(MAX_TILE_TEXELS, int(math.ceil(cell / TILE_TEXEL_M)),
                             int(math.sqrt(budget / max(len(corners), 1)))))
    for j, (x0, y0) in enumerate(corners):
        add_tile(f"corridor{j}", float(x0), float(y0), cell, tile_texture(x0, y0, cell, cell_texels, [], None), 1)

    for i, (x0, y0) in enumerate(tile_corners):
        # The tile's texture names every mark that lies on it (a neighbour's name too).
        on_tile = [(p, n) for _, ms, _ in places for (p, n) in ms if x0 <= p[0] < x0 + side and y0 <= p[1] < y0 + side]
        home_here = scene.home_enu_m if (x0 <= scene.home_enu_m[0] < x0 + side
                                         and y0 <= scene.home_enu_m[1] < y0 + side) else None
        add_tile(f"tile{i}", x0, y0, side, tile_texture(x0, y0, side, texels, on_tile, home_here),
                 2 + i % (TILE_LEVELS - 1))
    for k, (_, marks, _) in enumerate(places):
        for pos, name in marks:
            g = world.add_geom()
            g.name, g.type = f"marker_{k}", mujoco.mjtGeom.mjGEOM_CYLINDER
            g.size = [MARKER_RADIUS_M, MARKER_HALF_THICKNESS_M, 0.0]
            g.pos = [pos[0], pos[1], max(pos[2], 0.0) + TILE_STEP_M * (TILE_LEVELS + 2) + MARKER_HALF_THICKNESS_M]
            g.rgba = list(MARKER_RGBA)
            visual(g)
    hx, hy = float(scene.home_enu_m[0]), float(scene.home_enu_m[1])
    hz = TILE_STEP_M * (TILE_LEVELS + 1) + MARKER_HALF_THICKNESS_M
    s, w = HOME_FRAME_HALF_SIDE_M, HOME_FRAME_HALF_WIDTH_M
    for j, (dx, dy, sx, sy) in enumerate(((0, s, s + w, w), (0, -s, s + w, w), (s, 0, w, s + w), (-s, 0, w, s + w))):
        g = world.add_geom()
        g.name, g.type = f"home_frame{j}", mujoco.mjtGeom.mjGEOM_BOX
        g.size, g.pos, g.rgba = [sx, sy, MARKER_HALF_THICKNESS_M], [hx + dx, hy + dy, hz], list(HOME_RGBA)
        visual(g)
    model = spec.compile()
    # The pinhole of intr (square pixels): MuJoCo renders a camera with a sensorsize from its
    # intrinsics over the sensor's aspect ratio, so the copy renders with the vertical fov.
    cam = camera_id(model)
    model.cam_sensorsize[cam] = 0.0
    model.cam_fovy[cam] = math.degrees(intr.vfov_rad)
    return model


# -- rendering --------------------------------------------------------------------------------


class Renderer:
    """MuJoCo's offscreen renderer on the dressed world, made once for all the photos.

    MuJoCo's own ``mujoco.Renderer`` takes its GL context from the backend MuJoCo chose when
    it was first imported, which is glfw when a script imported mujoco before ``sim`` set
    ``MUJOCO_GL``: with no display that context is empty and ``mjr_makeContext`` aborts the
    process. So the context is made here from ``MUJOCO_GL`` as it is now
    (:func:`gl_context_class`), and the few calls of a render are MuJoCo's own: a scene of
    the fixed camera, ``mjr_render``, ``mjr_readPixels``.

    Raises (on creation): what the GL backend raises where it cannot render.
    """

    def __init__(self, model: mujoco.MjModel, intr: Intrinsics) -> None:
        self.model, self.intr = model, intr
        self.data = mujoco.MjData(model)
        self.cam = camera_id(model)
        w, h = intr.width_px, intr.height_px
        self._gl = gl_context_class()(w, h)
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 100)
        for flag in _FLAGS_OFF:
            self._scene.flags[flag] = 0
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type, self._camera.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, self.cam
        self._rect = mujoco.MjrRect(0, 0, w, h)
        self._pixels = np.empty((h, w, 3), dtype=np.uint8)

    def render(self, body_pos_enu_m: NDArray, body_quat_wxyz: NDArray, centre_enu_m: NDArray,
               R_world_cam: NDArray) -> NDArray:
        """The image (H, W, 3, uint8, row 0 at the top) with the vehicle at its pose and the
        camera at the gimbal's."""
        m, d = self.model, self.data
        d.qpos[0:3], d.qpos[3:7] = body_pos_enu_m, body_quat_wxyz
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)  # the lights (and the body-fixed camera, replaced below)
        d.cam_xpos[self.cam] = centre_enu_m
        d.cam_xmat[self.cam] = mujoco_cam_xmat(R_world_cam)
        self._gl.make_current()
        mujoco.mjv_updateScene(m, d, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._con)
        return np.flipud(self._pixels).copy()  # OpenGL's rows run from the bottom

    def close(self) -> None:
        self._gl.make_current()
        self._con.free()
        self._gl.free()


_HEADLESS_HINT = "MUJOCO_GL=egl renders without a display"


def gl_context_class() -> type:
    """MuJoCo's GL context class of the backend ``MUJOCO_GL`` names now (``sim/__init__.py``
    sets egl on a Linux machine with no display); unset: egl without a display, else glfw.

    Raises:
        RuntimeError: glfw with no display (it would abort the process), or an unknown backend.
        ImportError: the backend's libraries are missing.
    """
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if backend in ("", "enable", "enabled", "on", "true", "1"):
        backend = "egl" if headless else "glfw"
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        if headless:
            raise RuntimeError(f"MUJOCO_GL=glfw needs a display and DISPLAY is not set; {_HEADLESS_HINT}")
        from mujoco.glfw import GLContext
    elif backend == "cgl":
        from mujoco.cgl import GLContext
    else:
        raise RuntimeError(f"MUJOCO_GL={backend!r} names no backend of MuJoCo (egl, osmesa, glfw, cgl)")
    return GLContext


def encode_jpeg(rgb: NDArray, quality: int) -> bytes:
    """JPEG bytes of an RGB image (Pillow's encoder, libjpeg)."""
    from PIL import Image
    out = io.BytesIO()
    Image.fromarray(rgb).save(out, format="JPEG", quality=int(quality))
    return out.getvalue()


def open_renderer(model_path: str, scene: Scene, intr: Intrinsics) -> tuple[Renderer | None, str | None]:
    """The renderer of the dressed world, or None and why not, in one line (no GL here)."""
    model = dress_world(model_path, scene, intr)
    hook = sys.unraisablehook
    # A backend's half-made context raises again in its __del__ when it is dropped (OSMesa's
    # without its library): that is the failure already reported, not a second one.
    sys.unraisablehook = lambda unraisable: None
    try:
        try:
            return Renderer(model, intr), None
        except Exception as err:  # the GL backends raise ImportError, RuntimeError, their own errors
            first = (str(err).strip().splitlines() or [""])[0]
            why = f"cannot render ({type(err).__name__}: {first}; MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r})"
        gc.collect()  # the context, held by the traceback's frames, goes now
        return None, why
    finally:
        sys.unraisablehook = hook


def develop(captures: Sequence[Capture], model: mujoco.MjModel, model_path: str, scene: Scene, config: CameraConfig,
            renderer_factory=open_renderer) -> tuple[list[Photo], str | None]:
    """Render every capture (after the flight), with each target's figure: ``model`` is
    the flight's (its camera's lens and mount), ``model_path`` its file (dressed anew).

    Returns:
        The photos in capture order, and None; or no photos and why (one line), where no
        GL renders.
    """
    if not captures:
        return [], None
    intr = intrinsics(model, config)
    mount, pitch = mount_body_m(model), math.radians(config.gimbal_pitch_deg)
    renderer, why = renderer_factory(model_path, scene, intr)
    if renderer is None:
        return [], why
    photos = []
    try:
        for c in captures:
            centre, R = gimbal_pose(c.body_pos_enu_m, c.body_quat_wxyz, mount, pitch)
            rgb = renderer.render(c.body_pos_enu_m, c.body_quat_wxyz, centre, R)
            if c.target >= 0:
                name = scene.names[c.target]
                figure = PhotoFigure.of(scene.targets_enu_m[c.target], centre, R, intr)
            else:
                name, figure = None, None
            photos.append(Photo(c.time_s, name, centre, R, intr, encode_jpeg(rgb, config.jpeg_quality), figure))
    finally:
        renderer.close()
    return photos, None
