"""The reconnaissance camera (issue 14, sim/plant/camera.py): the lens against its datasheet,
the ideal gimbal against MuJoCo's own camera, the pinhole against its definition, and the
photos of a flight found where the recorded pinhole and pose say (read back from the
``.rrd``); the GSD of a rendered photo against 2 h tan(hfov / 2) / W; a machine without GL
flies on without photos.

The renders run in fresh interpreters with ``MUJOCO_GL`` and ``DISPLAY`` unset, as on a
headless machine, so that ``sim/__init__.py``'s choice of EGL is what they exercise.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from PIL import Image

from core.rotations import quat_from_yaw, quat_to_rotmat, rotmat_to_quat, xyzw_to_wxyz
from sim.plant import camera
from sim.plant.camera import (Capture, CaptureList, Intrinsics, PhotoFigure, Scene, develop, gimbal_pose,
                              ground_sample_distance_m, lens_hfov_deg, mount_body_m, mujoco_cam_xmat, project)
from sim.plant.vehicle import load_model, model_path
from sim.scenario import CameraConfig, load_sim_scenario
from tests.test_sim_recorder import read_rrd

REPO = Path(__file__).resolve().parents[1]

# DJI Phantom 3 Professional (DJI's specification): 1/2.3 in sensor, 6.17 x 4.55 mm; lens
# "FOV 94 deg, 20 mm (35 mm format equivalent)"; 35 mm film's diagonal is 43.27 mm.
SENSOR_W_MM, SENSOR_H_MM, EQUIVALENT_MM, FILM_DIAGONAL_MM, DATASHEET_DIAGONAL_FOV_DEG = 6.17, 4.55, 20.0, 43.27, 94.0


def _quat_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """w x y z of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    R = (np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
         @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]]))
    return rotmat_to_quat(R)


# -- the lens and the pinhole ---------------------------------------------------------------


def test_the_lens_is_the_datasheets_1_2_3_inch_camera():
    model = load_model()
    focal_mm = EQUIVALENT_MM * math.hypot(SENSOR_W_MM, SENSOR_H_MM) / FILM_DIAGONAL_MM  # 3.543 mm
    hfov = 2.0 * math.degrees(math.atan(SENSOR_W_MM / (2.0 * focal_mm)))
    # The XML gives the focal length to 1 um (3.543 mm): 0.01 deg of field.
    assert lens_hfov_deg(model) == pytest.approx(hfov, abs=0.01)
    assert 80.0 <= lens_hfov_deg(model) <= 84.0  # the DJI class
    # The diagonal field agrees with the datasheet's 94 deg (a whole degree as DJI prints it).
    focal_m = float(model.cam_intrinsic[camera.camera_id(model), 0])
    diagonal = 2.0 * math.degrees(math.atan(math.hypot(SENSOR_W_MM, SENSOR_H_MM) * 1e-3 / (2.0 * focal_m)))
    assert diagonal == pytest.approx(DATASHEET_DIAGONAL_FOV_DEG, abs=1.0)


def test_the_field_of_view_is_where_the_pinhole_reaches_the_image_edges():
    intr = Intrinsics(640, 480, math.radians(82.1))
    h = 30.0
    centre = np.array([5.0, -3.0, h])
    R = gimbal_pose(centre, quat_from_yaw(0.0), np.zeros(3), -math.pi / 2)[1]
    half_w = h * math.tan(0.5 * intr.hfov_rad)
    # Heading east, nadir: the image's right is south, its top east.
    uv, z = project([[5.0, -3.0, 0.0], [5.0, -3.0 - half_w, 0.0], [5.0 + 2.0, -3.0, 0.0]], centre, R, intr)
    assert np.allclose(z, h)
    assert np.allclose(uv[0], [320.0, 240.0])  # straight below: the principal point
    assert uv[1, 0] == pytest.approx(640.0)  # at the half field: the image's right edge
    assert uv[2, 1] < 240.0  # east (the heading) is up
    # GSD: the 2 h tan(hfov / 2) / W.
    assert ground_sample_distance_m(h, intr) == pytest.approx(2.0 * h * math.tan(0.5 * intr.hfov_rad) / 640.0,
                                                                rel=1e-12)


def test_a_target_behind_the_camera_is_not_in_frame():
    intr = Intrinsics(640, 480, math.radians(80.0))
    centre, R = gimbal_pose([0.0, 0.0, 30.0], quat_from_yaw(0.0), np.zeros(3), 0.0)  # level, facing east
    assert PhotoFigure.of([-50.0, 0.0, 0.0], centre, R, intr) == PhotoFigure(False, None, None)
    far_left = PhotoFigure.of([50.0, 200.0, 30.0], centre, R, intr)  # ahead, far outside the field
    assert not far_left.in_frame and far_left.offset_px[0] < -320.0


# -- the gimbal -------------------------------------------------------------------------------


@pytest.mark.parametrize("yaw_deg", [0.0, 37.0, -120.0])
def test_the_gimbal_looking_down_from_a_level_body_is_the_models_camera(yaw_deg):
    """MuJoCo's kinematics of the body-fixed camera of models/quad.xml (its reference pose,
    pitch -90 deg) against the gimbal's pose, on a level body."""
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[0:3] = [3.0, -4.0, 25.0]
    data.qpos[3:7] = quat_from_yaw(math.radians(yaw_deg))
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    cam = camera.camera_id(model)
    centre, R = gimbal_pose(data.qpos[0:3], data.qpos[3:7], mount_body_m(model), -math.pi / 2)
    assert np.allclose(centre, data.cam_xpos[cam], atol=1e-12)
    assert np.allclose(mujoco_cam_xmat(R), data.cam_xmat[cam], atol=1e-12)


def test_the_gimbal_holds_pitch_and_roll_and_follows_the_heading():
    model = load_model()
    data = mujoco.MjData(model)
    data.qpos[3:7] = _quat_rpy(math.radians(20.0), math.radians(-10.0), math.radians(50.0))
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    body_x = data.xmat[1].reshape(3, 3)[:, 0]
    heading = body_x[:2] / np.linalg.norm(body_x[:2])
    for pitch_deg in (-90.0, -45.0, 0.0, 20.0):
        p = math.radians(pitch_deg)
        _, R = gimbal_pose(data.qpos[0:3], data.qpos[3:7], mount_body_m(model), p)
        right, down, forward = R.T
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        assert right[2] == pytest.approx(0.0, abs=1e-12)  # roll held: the image's x axis level
        assert forward[2] == pytest.approx(math.sin(p), abs=1e-12)  # pitch held, whatever the body's
        # Yaw follows the body: the optical axis (or, straight down, the image's top) along the heading.
        along = forward[:2] if pitch_deg > -90.0 else -down[:2]
        assert np.allclose(along / np.linalg.norm(along), heading, atol=1e-9)
    # The optical centre is the mount point carried by the tilted body (not held level).
    centre, _ = gimbal_pose(data.qpos[0:3], data.qpos[3:7], mount_body_m(model), -math.pi / 2)
    assert np.allclose(centre, data.cam_xpos[camera.camera_id(model)], atol=1e-12)


def test_video_frames_are_the_first_samples_at_or_after_each_frame_time():
    cl = CaptureList(video_rate_hz=2.0)
    t = np.arange(0.0, 3.0, 0.02)  # 50 Hz samples
    pos, quat = np.zeros((len(t), 3)), np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    cl.video(t[:60], pos[:60], quat[:60])  # two chunks, as the recorder's buffer flushes
    cl.video(t[60:], pos[60:], quat[60:])
    assert [c.time_s for c in cl.captures] == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5], abs=1e-9)
    assert all(c.target == -1 for c in cl.captures)


def test_no_gl_means_no_photos_and_the_reason():
    model = load_model()
    scene = Scene(("a",), np.zeros((1, 3)), np.zeros(3), 30.0)
    caps = [Capture(1.0, 0, np.array([0.0, 0.0, 30.0]), quat_from_yaw(0.0))]
    photos, why = develop(caps, model, str(model_path()), scene, CameraConfig(),
                          renderer_factory=lambda *args: (None, "cannot render (GLError: none)"))
    assert photos == [] and why == "cannot render (GLError: none)"


def test_the_dressed_world_touches_no_physics():
    """Everything the camera's copy of the model adds is visual: no contact, on the world
    body; the flight's model is not that copy."""
    flight = load_model()
    scene = Scene(("a", "b"), np.array([[0.0, 0.0, 0.0], [40.0, 30.0, 0.0]]), np.zeros(3), 30.0)
    dressed = camera.dress_world(str(model_path()), scene, Intrinsics(640, 480, math.radians(82.1)))
    names = {flight.geom(g).name for g in range(flight.ngeom)}
    added = [g for g in range(dressed.ngeom) if dressed.geom(g).name not in names]
    assert len(added) == dressed.ngeom - flight.ngeom > 0
    assert all(dressed.geom_contype[g] == 0 and dressed.geom_conaffinity[g] == 0 and dressed.geom_bodyid[g] == 0
               for g in added)
    assert dressed.nbody == flight.nbody and mujoco.mj_getTotalmass(dressed) == mujoco.mj_getTotalmass(flight)


# -- rendered: a flight's photos read back from its recording ----------------------------------

_SCENARIO = """name: camera_hop
mission: {cruise_altitude_m: 12, dwell_s: 0.5}
camera: {gimbal_pitch_deg: -70, width: 320, height: 240}
targets:
  - {name: a, x: 0, y: 0}
  - {name: b, x: 24, y: 10}
"""
# A nadir photo from 20 m over a target, the body rolled 10 deg and pitched 5 deg (the
# gimbal holds the camera level), for the GSD.
_NADIR = """
import json, math, sys
import numpy as np
from core.rotations import rotmat_to_quat
from sim.plant import camera
from sim.plant.vehicle import load_model, model_path
from sim.scenario import CameraConfig
cr, sr, cp, sp = math.cos(0.17453), math.sin(0.17453), math.cos(0.08727), math.sin(0.08727)
R = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
q = rotmat_to_quat(R)
scene = camera.Scene(("t",), np.array([[7.0, -4.0, 0.0]]), np.array([-40.0, -40.0, 0.0]), 20.0)
cap = camera.Capture(0.0, 0, np.array([7.0, -4.0, 20.0]), q)
photos, why = camera.develop([cap], load_model(), str(model_path()), scene, CameraConfig(jpeg_quality=95))
assert why is None, why
p = photos[0]
open(sys.argv[1], "wb").write(p.jpeg)
json.dump({"centre": p.centre_enu_m.tolist(), "R": p.R_world_cam.tolist(), "hfov": p.intrinsics.hfov_rad}, open(sys.argv[2], "w"))
"""


def _headless_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY",
                                                              "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = str(REPO)
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The test scenario flown on truth by ``python -m sim.run`` (headless), its recording
    and summary, and the nadir photo."""
    tmp = tmp_path_factory.mktemp("camera")
    scenario = tmp / "camera_hop.yaml"
    scenario.write_text(_SCENARIO, encoding="utf-8")
    rrd, summary = tmp / "hop.rrd", tmp / "hop.json"
    done = subprocess.run([sys.executable, "-m", "sim.run", str(scenario), "--truth", "--out", str(rrd),
                           "--summary", str(summary)], cwd=REPO, env=_headless_env(), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "warning" not in done.stderr, done.stderr
    jpeg, pose = tmp / "nadir.jpg", tmp / "nadir.json"
    nadir = subprocess.run([sys.executable, "-c", _NADIR, str(jpeg), str(pose)], cwd=REPO, env=_headless_env(),
                           capture_output=True, text=True, timeout=300)
    assert nadir.returncode == 0, nadir.stderr
    return {"scenario": scenario, "rrd": read_rrd(rrd), "summary": json.loads(summary.read_text()),
            "nadir": np.asarray(Image.open(jpeg).convert("RGB")), "nadir_pose": json.loads(pose.read_text()),
            "stdout": done.stdout}


def _magenta(rgb: np.ndarray) -> np.ndarray:
    """The marker's pixels: red and blue both well above green (the ground is green, the
    lines off-white, home's frame cyan)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r - g > 80) & (b - g > 80)


def _marker_tops(scenario: Path) -> dict[str, np.ndarray]:
    """The markers' top faces' centres, ENU m, as MuJoCo compiles the camera's world."""
    sim = load_sim_scenario(scenario)
    from sim.navigation.plan import plan_flight
    plan = plan_flight(sim)
    scene = Scene(plan.names, plan.targets_enu_m, plan.home_enu_m, plan.cruise_altitude_m)
    m = camera.dress_world(str(model_path()), scene, Intrinsics(320, 240, math.radians(82.1)))
    tops = {}
    for k, name in enumerate(plan.names):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"marker_{k}")
        tops[name] = m.geom_pos[g] + [0.0, 0.0, m.geom_size[g, 1]]
    return tops


def test_each_target_is_found_in_its_photo_where_the_recorded_pinhole_and_pose_project_it(flown):
    data, summary = flown["rrd"], flown["summary"]
    pose, image = data["/world/camera"], data["/world/camera/image"]
    K = np.array(image.column("Pinhole:image_from_camera"))
    res = np.array(image.column("Pinhole:resolution"))
    blobs = image.column("EncodedImage:blob")
    assert len(blobs) == len(summary["visits"]) == 2
    tops = _marker_tops(flown["scenario"])
    for i, visit in enumerate(summary["visits"]):
        # What the recording holds: rerun's Mat3x3 is column-major, its quaternion x y z w.
        Ki = K[i].reshape(3, 3).T
        t = np.array(pose.column("Transform3D:translation")[i]).reshape(3)
        R = quat_to_rotmat(xyzw_to_wxyz(np.array(pose.column("Transform3D:quaternion")[i]).reshape(4)))
        rgb = np.asarray(Image.open(io.BytesIO(bytes(np.array(blobs[i], dtype=np.uint8)))).convert("RGB"))
        assert rgb.shape == (240, 320, 3) and list(res[i].reshape(2)) == [320, 240]
        p = (tops[visit["name"]] - t) @ R  # RDF camera frame
        uv = (Ki @ (p / p[2]))[:2]
        mask = _magenta(rgb)
        rows, cols = np.nonzero(mask)
        assert len(rows) > 50, "no marker in the photo"
        centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
        # The disc is seen 20 deg off the optical axis (pitch -70 over the target): the
        # centroid of its image, an ellipse with the disc's rim showing, lies 0.5 px from its
        # centre's projection here (measured); JPEG and MuJoCo's multisampled edges move it
        # by less than a pixel more: 1.5 px.
        assert np.linalg.norm(centroid - uv) < 1.5, (visit["name"], centroid, uv)
        assert mask[int(uv[1]), int(uv[0])]  # the colour at the predicted pixel
        # The summary's figure is the true target's (on the ground, under the marker).
        photo = visit["photo"]
        assert photo["in_frame"]
        offset = np.array(photo["offset_px"]) + [160.0, 120.0]
        assert np.linalg.norm(offset - uv) < 2.0  # the marker's top is 0.05 m above the target
    assert summary["targets_photographed"] == 2


def test_photos_are_taken_at_the_start_of_each_dwell(flown):
    summary, image = flown["summary"], flown["rrd"]["/world/camera/image"]
    dwell_s, period_s = 0.5, 1.0 / summary["rates_hz"]["navigator"]
    done = [e["t_s"] for e in summary["events"] if e["kind"] == "dwell_done"]
    shot = sorted(set(image.time_s.tolist()))
    assert len(shot) == len(done) == 2
    for t_shot, t_done in zip(shot, done):
        # The dwell ends at the first navigator tick dwell_s after it began (ns time column: 1e-9 s).
        assert t_done - dwell_s - period_s - 1e-6 <= t_shot <= t_done - dwell_s + 1e-6
    assert "photos" in flown["stdout"] and "2 of 2 targets in frame" in flown["stdout"]


def test_the_ground_sample_distance_of_a_nadir_photo_is_the_formulas(flown):
    rgb, pose = flown["nadir"], flown["nadir_pose"]
    centre, R = np.array(pose["centre"]), np.array(pose["R"])
    assert R[:, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)  # straight down despite the roll
    marker_top = camera.TILE_STEP_M * (camera.TILE_LEVELS + 2) + 2.0 * camera.MARKER_HALF_THICKNESS_M
    h = centre[2] - marker_top
    gsd = 2.0 * h * math.tan(0.5 * pose["hfov"]) / 640.0  # the formula
    area_px = _magenta(rgb).sum()
    diameter_px = 2.0 * math.sqrt(area_px / math.pi)
    # A 2 m disc at 19.9 m: 37 px across (measured 2.005 m). Its edge pixels are blended by
    # multisampling and JPEG: the thresholded area may move by half a pixel of diameter,
    # 1.4 %; 2 %.
    assert diameter_px * gsd == pytest.approx(2.0 * camera.MARKER_RADIUS_M, rel=0.02)


def test_without_gl_the_flight_goes_on_with_one_warning_and_no_photos(flown, tmp_path):
    """MUJOCO_GL=osmesa: a backend this machine lacks (no OSMesa, no PyOpenGL)."""
    rrd, summary = tmp_path / "hop.rrd", tmp_path / "hop.json"
    done = subprocess.run([sys.executable, "-m", "sim.run", str(flown["scenario"]), "--truth", "--out", str(rrd),
                           "--summary", str(summary)], cwd=REPO, env=_headless_env(MUJOCO_GL="osmesa"),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m sim.run: warning: no photos: cannot render"), lines
    s = json.loads(summary.read_text())
    assert s["targets_photographed"] is None
    assert [v["photo"] for v in s["visits"]] == [None, None]
    # The same flight as with photos (the same seed, on truth).
    assert s["flown_length_m"] == flown["summary"]["flown_length_m"]
    assert "/world/camera/image" not in read_rrd(rrd)


def test_the_video_has_a_frame_each_period_and_a_batch_renders_only_when_asked(flown, tmp_path):
    scenario = tmp_path / "video.yaml"
    scenario.write_text(_SCENARIO.replace("width: 320", "rate_hz: 1, width: 320"), encoding="utf-8")
    rrd, summary = tmp_path / "video.rrd", tmp_path / "video.json"
    done = subprocess.run([sys.executable, "-m", "sim.run", str(scenario), "--truth", "--out", str(rrd),
                           "--summary", str(summary)], cwd=REPO, env=_headless_env(), capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    sim_time = json.loads(summary.read_text())["sim_time_s"]
    times = read_rrd(rrd)["/world/camera/image"].time_s
    photos = flown["rrd"]["/world/camera/image"].time_s  # the same flight's target photos
    video = np.array(sorted(set(times.tolist()) - set(photos.tolist())))
    # One frame at the first recorded sample (50 Hz) at or after each whole second.
    k = np.arange(math.floor(sim_time) + 1)
    assert len(video) == len(k)
    assert np.all((video - k >= -1e-6) & (video - k < 0.02 + 1e-6))
    # A batch flies on the estimate: straight down, the footprint at 12 m (+-10 m by +-8 m)
    # holds the targets whatever the GPS error (a few metres).
    nadir = tmp_path / "nadir.yaml"
    nadir.write_text(_SCENARIO.replace("gimbal_pitch_deg: -70", "gimbal_pitch_deg: -90"), encoding="utf-8")
    for camera_flag, expected in ((["--camera"], "2"), ([], "")):
        csv_path = tmp_path / f"batch{len(camera_flag)}.csv"
        done = subprocess.run([sys.executable, "-m", "sim.batch", str(nadir), "--runs", "1", "--jobs",
                               "1", "--out", str(csv_path), *camera_flag], cwd=REPO, env=_headless_env(),
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        (row,) = list(csv.DictReader(csv_path.open()))
        assert row["targets_photographed"] == expected


def test_the_gl_backend_is_chosen_from_mujoco_gl_as_it_is_now(monkeypatch):
    """MuJoCo's own choice is made at its import; the camera's when it renders: glfw with no
    display is refused with a reason (its empty context would abort MuJoCo's mjr_makeContext)."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "glfw")
    with pytest.raises(RuntimeError, match="needs a display"):
        camera.gl_context_class()
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(RuntimeError, match="names no backend"):
        camera.gl_context_class()
    if sys.platform.startswith("linux"):
        monkeypatch.delenv("MUJOCO_GL")
        assert camera.gl_context_class().__module__ == "mujoco.egl"


# -- the ground between the targets (the route's corridor) -------------------------------------

# Two targets 323 m apart and a nadir photo (640 x 480, the lens's field) from 30 m over the
# middle of the leg, heading along it: 161 m from either target, four times the targets' tiles'
# reach (40 m), so what it shows is the corridor's.
_LEG = """
import json, math, sys
import numpy as np
from core.rotations import quat_from_yaw
from sim.plant import camera
from sim.plant.vehicle import load_model, model_path
from sim.scenario import CameraConfig
scene = camera.Scene(("a", "b"), np.array([[0.0, 0.0, 0.0], [300.0, 120.0, 0.0]]), np.zeros(3), 30.0)
q = quat_from_yaw(math.atan2(120.0, 300.0))
cap = camera.Capture(0.0, -1, np.array([150.0, 60.0, 30.0]), q)
photos, why = camera.develop([cap], load_model(), str(model_path()), scene, CameraConfig(jpeg_quality=95))
assert why is None, why
p = photos[0]
open(sys.argv[1], "wb").write(p.jpeg)
json.dump({"centre": p.centre_enu_m.tolist(), "R": p.R_world_cam.tolist(), "hfov": p.intrinsics.hfov_rad}, open(sys.argv[2], "w"))
"""


def _bright(rgb: np.ndarray) -> np.ndarray:
    """The lines' and labels' off-white (235, 235, 225): every channel above 170; the ground
    (96, 112, 84) is below 120 in every channel, the markers far from both."""
    return np.all(rgb > 170, axis=-1)


def test_between_the_targets_the_ground_shows_the_grid_and_its_labels_where_the_pinhole_puts_them(tmp_path):
    jpeg, pose_path = tmp_path / "leg.jpg", tmp_path / "leg.json"
    done = subprocess.run([sys.executable, "-c", _LEG, str(jpeg), str(pose_path)], cwd=REPO, env=_headless_env(),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rgb = np.asarray(Image.open(jpeg).convert("RGB"))
    pose = json.loads(pose_path.read_text())
    centre, R = np.array(pose["centre"]), np.array(pose["R"])
    intr = Intrinsics(640, 480, pose["hfov"])
    z_tile = camera.TILE_STEP_M  # the corridor's cells lie one step above the ground

    def uv_of(points_xy: np.ndarray) -> np.ndarray:
        pts = np.column_stack([points_xy, np.full(len(points_xy), z_tile)])
        return project(pts, centre, R, intr)[0]

    def inside(uv: np.ndarray, margin: float = 4.0) -> np.ndarray:
        return (uv[:, 0] > margin) & (uv[:, 0] < 640 - margin) & (uv[:, 1] > margin) & (uv[:, 1] < 480 - margin)

    def any_bright_near(uv: np.ndarray, r: int) -> np.ndarray:
        bright = _bright(rgb)
        return np.array([bright[int(v) - r:int(v) + r + 1, int(u) - r:int(u) + r + 1].any() for u, v in uv])

    # The grid cells in view: (X, Y) the south-west corner of each, on multiples of 10 m.
    X, Y = np.meshgrid(np.arange(100.0, 210.0, 10.0), np.arange(20.0, 110.0, 10.0), indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    # On the lines, a quarter segment from a crossing (clear of the labels at the segments'
    # middles): the off-white within 2 px of the predicted pixel (a line is 0.2 m, 2.4 px at
    # this GSD of 0.082 m/px; JPEG and multisampling blur it by about a pixel).
    on_lines = np.vstack([np.column_stack([X, Y + 2.5]), np.column_stack([X + 2.5, Y])])
    uv = uv_of(on_lines)
    keep = inside(uv)
    assert keep.sum() >= 30  # the 52 x 39 m footprint crosses about 40 segments
    assert any_bright_near(uv[keep], 2).all(), on_lines[keep][~any_bright_near(uv[keep], 2)]
    # The middle of the cells' north-east quarters (no line, label or arrow within 1.7 m,
    # 20 px): ground.
    uv = uv_of(np.column_stack([X + 7.5, Y + 7.5]))
    keep = inside(uv, 8.0)
    assert keep.sum() >= 12 and not any_bright_near(uv[keep], 6).any()
    # The labels: just east of each north-south segment's middle ("E150", 1.2 m tall, from
    # 0.4 m east of the line) there is text; 5.8 m further east, at the same height (clear of
    # the north arrows at x + 5 +- 0.8 m), none.
    for dx, expect in ((1.2, True), (7.0, False)):
        uv = uv_of(np.column_stack([X + dx, Y + 5.0]))
        keep = inside(uv, 8.0)
        assert keep.sum() >= 12  # about 20 cells in view
        assert (any_bright_near(uv[keep], 5) == expect).all(), dx


def test_a_long_cruise_is_textured_along_its_route_within_the_texel_budget():
    """A 60 km zigzag of 7 targets: the corridor's cells grow coarser (and wider) so that all
    the textures stay within MAX_TEXELS and MAX_CORRIDOR_CELLS; every point of the route and
    of the footprint's reach around it still lies on a textured tile."""
    targets = np.array([[0.0, 0.0, 0.0], [10_000.0, 2_000.0, 0.0], [0.0, 4_000.0, 0.0], [10_000.0, 6_000.0, 0.0],
                        [0.0, 8_000.0, 0.0], [10_000.0, 10_000.0, 0.0], [0.0, 12_000.0, 0.0]])
    scene = Scene(tuple("abcdefg"), targets, np.zeros(3), 30.0)
    intr = Intrinsics(640, 480, math.radians(82.1))
    m = camera.dress_world(str(model_path()), scene, intr)
    tiles = [g for g in range(m.ngeom) if m.geom(g).name.startswith(("corridor", "tile"))]
    tex = [t for t in range(m.ntex) if m.texture(t).name.startswith(("corridor", "tile"))]
    assert len(tex) == len(tiles)
    texels = int(np.sum(m.tex_width[tex].astype(np.int64) * m.tex_height[tex]))
    assert camera.MAX_TEXELS / 2 < texels <= camera.MAX_TEXELS  # the budget, and used
    assert len(tiles) <= camera.MAX_CORRIDOR_CELLS + len(targets) + 1
    # The footprint's reach around the route (the nadir footprint's half-diagonal at 30 m,
    # 32.2 m): sampled every 25 m along the legs, at 32 m to either side.
    lo = m.geom_pos[tiles, :2] - m.geom_size[tiles, :2]
    hi = m.geom_pos[tiles, :2] + m.geom_size[tiles, :2]
    pts = []
    for a, b in zip(targets[:-1, :2], targets[1:, :2]):
        n = int(np.linalg.norm(b - a) / 25.0) + 1
        along = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        side = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
        pts += [along, along + 32.0 * side, along - 32.0 * side]
    pts = np.vstack(pts)
    covered = np.any(np.all((lo[None] <= pts[:, None]) & (pts[:, None] <= hi[None]), axis=2), axis=1)
    assert covered.all(), pts[~covered][:5]
    # No two of the corridor's cells overlap (they share one height: they would fight).
    cells = [g for g in tiles if m.geom(g).name.startswith("corridor")]
    c_lo, c_hi = m.geom_pos[cells, :2] - m.geom_size[cells, :2], m.geom_pos[cells, :2] + m.geom_size[cells, :2]
    overlap = np.all((c_lo[:, None] < c_hi[None] - 1e-6) & (c_lo[None] < c_hi[:, None] - 1e-6), axis=2)
    assert overlap.sum() == len(cells)  # each with itself only
