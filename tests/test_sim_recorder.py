"""The flight recording (sim/recorder.py): layout, chunked writing, read back with RrdReader.

``read_rrd`` is shared with tests/test_sim_run.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from core.rotations import quat_from_yaw
from sim.navigation.mission import EventKind, MissionEvent
from sim.navigation.plan import plan_flight
from sim.recorder import CHUNK_ROWS, TIMELINE, FlightRecorder, euler_zyx_deg
from sim.scenario import load_sim_scenario
from sim.plant.state import VehicleState
from sim.plant.vehicle import VehicleParams, load_model


@dataclass
class Entity:
    """One entity's data read back: static components, and temporal rows sorted by time."""

    static: dict[str, list]
    time_s: np.ndarray
    columns: dict[str, list]

    def column(self, name: str) -> list:
        return self.columns[name]


def read_rrd(path: str | Path) -> dict[str, Entity]:
    """All entities of a recording (it must be complete: RrdReader.store needs the footer)."""
    store = RrdReader(str(path)).store()
    raw: dict[str, dict] = {}
    for chunk in store.stream():
        e = raw.setdefault(chunk.entity_path, {"static": {}, "rows": []})
        rb = chunk.to_record_batch()
        names = [k for k in rb.schema.names if ":" in k]  # Archetype:component columns
        batch = {k: rb.column(k).to_pylist() for k in names}
        if chunk.is_static:
            for k in names:
                e["static"][k] = batch[k][-1]
            continue
        # sim_time is a duration in ns; nanoseconds do not fit datetime.timedelta.
        times = rb.column(TIMELINE).cast(pa.int64()).to_numpy() * 1e-9
        for i, t in enumerate(times):
            e["rows"].append((float(t), {k: batch[k][i] for k in names}))
    out = {}
    for path_, e in raw.items():
        rows = sorted(e["rows"], key=lambda r: r[0])
        cols: dict[str, list] = {}
        for _, row in rows:
            for k, v in row.items():
                cols.setdefault(k, []).append(v)
        out[path_] = Entity(e["static"], np.array([r[0] for r in rows]), cols)
    return out


SCENARIO = """
mission: {cruise_altitude_m: 10}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 30}
"""
N = CHUNK_ROWS + 234  # across a chunk boundary
DT = 0.02


def _sample(rec: FlightRecorder, t, truth: VehicleState, estimate: VehicleState, setpoint, thrust, wind, cross_track,
            planned, flown) -> None:
    """One sample as the flight hands it over: the next row of the lent buffer, the full
    buffer flushed (sim.flight.FlightLog)."""
    buf, rows = rec.sample_buffer()
    if rows[0] == len(buf):
        rec.flush_samples()
    buf[rows[0]] = (t, truth.pos_enu_m, truth.quat_wxyz, truth.vel_enu_m_s, estimate.pos_enu_m, estimate.quat_wxyz,
                    setpoint, thrust, wind, cross_track, planned, flown)
    rows[0] += 1


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    (tmp / "s.yaml").write_text(SCENARIO)
    sim = load_sim_scenario(tmp / "s.yaml")
    plan = plan_flight(sim)
    params = VehicleParams.from_model(load_model())
    path = tmp / "flight.rrd"
    with FlightRecorder(path, recording_name="test") as rec:
        rec.begin(sim, plan, params)
        for k in range(N):
            t = k * DT
            yaw = 0.5 * math.pi * k / (N - 1)  # a slow quarter turn
            truth = VehicleState(t, [t, 2.0 * t, 3.0], [1.0, 2.0, 0.5], quat_from_yaw(yaw), [0.0, 0.0, 0.1])
            est = VehicleState(t, [t + 0.5, 2.0 * t, 3.0], [1.0, 2.0, 0.5], quat_from_yaw(yaw), [0.0, 0.0, 0.1])
            _sample(rec, t, truth, est, np.array([t, 2.0 * t, 3.2]), np.full(4, 3.7), np.array([8.0, 0.0, 0.0]),
                    0.1, 1.5 * t, 2.0 * t)
            if k % 10 == 0:
                rec.gps_fix(t, np.array([t + 1.0, 2.0 * t, 3.0]), np.array([t, 2.0 * t, 3.1]))
        for t, kind, text in ((1.0, EventKind.ARMED, "armed: take-off"), (5.0, EventKind.REACHED, "reached a")):
            rec.event(MissionEvent(t, kind, text))
        rec.event(MissionEvent(9.0, EventKind.END, "crashed: ground contact", "error"))
    return path, plan, read_rrd(path)


def test_every_sample_is_written_across_the_chunks(recording):
    path, _, data = recording
    pose = data["/world/vehicle"]
    assert len(pose.time_s) == N
    assert np.allclose(pose.time_s, np.arange(N) * DT)
    trans = np.array(pose.column("Transform3D:translation"))[:, 0]  # one transform per row
    assert np.allclose(trans[:, 0], pose.time_s, atol=1e-4)  # positions are float32
    assert np.allclose(trans[:, 1], 2.0 * pose.time_s, atol=1e-4)
    # rerun's quaternions are x y z w: the last sample's quarter turn about z.
    q = np.array(pose.column("Transform3D:quaternion"))[-1, 0]
    assert np.allclose(q, [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)], atol=1e-6)
    assert len(data["/world/trajectory"].time_s) == N


def test_the_static_scene_has_the_route_in_planned_order_and_labelled_targets(recording):
    _, plan, data = recording
    (strip,) = data["/world/route"].static["LineStrips3D:strips"]
    assert np.allclose(strip, plan.full_path_enu_m, atol=1e-4)
    labels = data["/world/targets"].static["Points3D:labels"]
    assert labels == [f"{k}: {n}" for k, n in enumerate(plan.names, start=1)]
    assert "/world/ground" in data and "/world/vehicle/body/arms" in data
    assert data["/world"].static["ViewCoordinates:xyz"]  # z up


def test_time_series_hold_what_was_sampled(recording):
    _, _, data = recording
    east = np.array(data["/plots/position/east"].column("Scalars:scalars"))
    assert east.shape == (N, 3)  # true, setpoint, estimate
    assert np.allclose(east[:, 2] - east[:, 0], 0.5)
    up = np.array(data["/plots/position/up"].column("Scalars:scalars"))
    assert np.allclose(up[:, 1], 3.2)
    length = np.array(data["/plots/path_length"].column("Scalars:scalars"))
    assert np.allclose(length[-1], [1.5 * (N - 1) * DT, 2.0 * (N - 1) * DT])
    yaw = np.array(data["/plots/attitude/yaw"].column("Scalars:scalars"))
    assert np.allclose(yaw[-1], [90.0, 90.0])
    assert np.allclose(np.array(data["/plots/rotor_thrust"].column("Scalars:scalars")), 3.7)
    assert data["/plots/position/east"].static["SeriesLines:names"] == ["true", "setpoint", "estimate"]


def test_gps_fixes_and_their_errors(recording):
    _, _, data = recording
    err = np.array(data["/plots/gps_error"].column("Scalars:scalars"))
    assert err.shape == (math.ceil(N / 10), 3)
    assert np.allclose(err, [1.0, 0.0, -0.1], atol=1e-6)
    assert len(data["/world/gps"].time_s) == math.ceil(N / 10)


def test_events_are_a_text_log_with_levels(recording):
    _, _, data = recording
    ev = data["/events"]
    assert list(ev.time_s) == [1.0, 5.0, 9.0]
    assert [t[0] for t in ev.column("TextLog:text")] == ["armed: armed: take-off", "reached: reached a",
                                                        "end: crashed: ground contact"]
    assert [lv[0] for lv in ev.column("TextLog:level")] == ["INFO", "INFO", "ERROR"]


def test_the_file_is_complete_when_the_writer_fails_half_way(tmp_path):
    path = tmp_path / "broken.rrd"
    state = VehicleState(0.0, [0, 0, 0], [0, 0, 0], [1, 0, 0, 0], [0, 0, 0])
    with pytest.raises(RuntimeError):
        with FlightRecorder(path) as rec:
            for k in range(10):
                _sample(rec, k * 0.1, state, state, np.zeros(3), np.zeros(4), np.zeros(3), 0.0, 0.0, 0.0)
            raise RuntimeError("the flight broke")
    assert len(read_rrd(path)["/world/vehicle"].time_s) == 10


def test_euler_angles():
    q = np.array([quat_from_yaw(math.radians(30.0))])
    assert np.allclose(euler_zyx_deg(q), [[0.0, 0.0, 30.0]])
    # 10 deg about body x (roll) then nothing else: w = cos 5, x = sin 5.
    r = np.array([[math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0, 0.0]])
    assert np.allclose(euler_zyx_deg(r), [[10.0, 0.0, 0.0]])


def test_the_samples_are_counted_and_flushed_with_the_buffer_full(tmp_path):
    """The flight's path: rows written into sample_buffer() by field, flush_samples when
    it is full, the rest at close."""
    with FlightRecorder(tmp_path / "b.rrd") as rec:
        buf, rows = rec.sample_buffer()
        n = CHUNK_ROWS + 10
        for k in range(n):
            if rows[0] == len(buf):
                rec.flush_samples()
                assert rows[0] == 0 and rec.samples == CHUNK_ROWS
            row = buf[rows[0]]
            row.quat = (1.0, 0.0, 0.0, 0.0)  # a unit quaternion (w x y z)
            row.t, row.pos, row.flown = k * DT, (k, 0.0, 1.0), 2.0 * k
            rows[0] += 1
        assert rec.samples == CHUNK_ROWS and rows[0] == 10
    assert rec.samples == n
    data = read_rrd(tmp_path / "b.rrd")
    pose = data["/world/vehicle"]
    assert len(pose.time_s) == n and np.allclose(pose.time_s, np.arange(n) * DT)
    assert np.allclose(np.array(pose.column("Transform3D:translation"))[:, 0, 0], np.arange(n))
    flown = np.array(data["/plots/path_length"].column("Scalars:scalars"))[:, 1]
    assert np.allclose(flown, 2.0 * np.arange(n))
