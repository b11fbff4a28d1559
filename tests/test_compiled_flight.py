"""The compiled flight engine against the Python engine (sim.flight.fly, FlightOptions.engine).

The compiled engine hands the per-step work to sim.compiled after the estimator's
alignment, with the navigator's quiet ticks and the recorder's samples; the rest stays in
the same Python code. Every kernel repeats its reference's floating-point operations in
the same order (no BLAS or LAPACK on either side; libm's functions are the same), so the
two engines fly the same flight to the last bit: the summaries, the events and every
recorded value are compared for equality. A difference means that a kernel and its
reference have drifted apart (as the tilt aiding's window length once did).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim.faults import FaultConfig, GpsJump, ImuBiasStep, MotorLoss
from sim.flight import FlightOptions, fly
from sim.plan import plan_flight
from sim.scenario import load_sim_scenario
from sim.wind import Gust, Turbulence, WindConfig, horizontal_wind_enu

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


class _Log:
    """A FlightLog that keeps what it is given (to compare the engines' recordings)."""

    def __init__(self) -> None:
        self.samples: list[tuple] = []
        self.fixes: list[tuple] = []
        self.events: list = []

    def begin(self, sim, plan, params) -> None:
        pass

    def sample(self, time_s, truth, estimate, setpoint_enu_m, thrust_n, wind_enu_m_s, cross_track_m,
               planned_so_far_m, flown_so_far_m) -> None:
        self.samples.append((time_s, truth.pos_enu_m.copy(), truth.quat_wxyz.copy(), truth.vel_enu_m_s.copy(),
                             estimate.pos_enu_m.copy(), estimate.quat_wxyz.copy(), np.array(setpoint_enu_m),
                             np.array(thrust_n), np.array(wind_enu_m_s), cross_track_m, planned_so_far_m,
                             flown_so_far_m))

    def gps_fix(self, time_s, fix_enu_m, truth_enu_m) -> None:
        self.fixes.append((time_s, np.array(fix_enu_m), np.array(truth_enu_m)))

    def event(self, event) -> None:
        self.events.append(event)

    def end(self, summary) -> None:
        pass


class _ArrayLog(_Log):
    """A FlightLog with the recorder's array path (FlightRecorder.sample_arrays), which
    the compiled engine uses instead of sample()."""

    def __init__(self) -> None:
        super().__init__()
        self.by_arrays = 0

    def sample_arrays(self, time_s, pos_enu_m, quat_wxyz, vel_enu_m_s, est_pos_enu_m, est_quat_wxyz, setpoint_enu_m,
                      thrust_n, wind_enu_m_s, cross_track_m, planned_so_far_m, flown_so_far_m) -> None:
        self.by_arrays += 1
        self.samples.append((time_s, np.array(pos_enu_m), np.array(quat_wxyz), np.array(vel_enu_m_s),
                             np.array(est_pos_enu_m), np.array(est_quat_wxyz), np.array(setpoint_enu_m),
                             np.array(thrust_n), np.array(wind_enu_m_s), cross_track_m, planned_so_far_m,
                             flown_so_far_m))


class _BufferLog(_ArrayLog):
    """A FlightLog that also lends its sample buffer (FlightRecorder.sample_buffer), which
    the compiled engine's loop fills itself; a small buffer in its own column order, so
    that flushes and the layout are exercised."""

    ROWS = 64
    # Column starts of time, position, attitude, velocity, estimated position and
    # attitude, setpoint, thrusts, wind, cross-track, planned and flown lengths.
    WIDTHS = (1, 3, 4, 3, 3, 4, 3, 4, 3, 1, 1, 1)
    ORDER = (11, 0, 5, 1, 9, 2, 10, 3, 6, 4, 7, 8)  # fields as laid out in the buffer

    def __init__(self) -> None:
        super().__init__()
        starts, col = [0] * 12, 0
        for field in self.ORDER:
            starts[field] = col
            col += self.WIDTHS[field]
        self.starts = tuple(starts)
        self.buf = np.full((self.ROWS, col), np.nan)
        self.n = 0
        self.by_buffer = 0

    def sample_arrays(self, *args) -> None:
        self._take()  # the rows buffered come first
        super().sample_arrays(*args)

    def sample_buffer(self):
        return self.buf, self.starts

    @property
    def buffered_samples(self) -> int:
        return self.n

    def samples_written(self, n_rows: int) -> None:
        assert 0 <= n_rows <= self.ROWS - self.n
        self.n += n_rows
        self.by_buffer += n_rows
        if self.n == self.ROWS:
            self._take()

    def _take(self) -> None:
        for row in self.buf[:self.n]:
            f = [row[a:a + w] for a, w in zip(self.starts, self.WIDTHS)]
            self.samples.append((float(f[0][0]), *(x.copy() for x in f[1:9]), float(f[9][0]), float(f[10][0]),
                                 float(f[11][0])))
        self.buf[:] = np.nan
        self.n = 0

    def end(self, summary) -> None:
        self._take()


def _both(sim, log=_BufferLog, **options):
    plan = plan_flight(sim)
    logs = {"python": _Log(), "compiled": log()}
    summaries = {engine: fly(sim, plan, FlightOptions(engine=engine, **options), log=logs[engine])
                 for engine in logs}
    return summaries["python"], summaries["compiled"], logs["python"], logs["compiled"]


def _assert_same_flight(a, b) -> None:
    assert b.status == a.status and b.message == a.message
    assert [(v.name, v.t_s) for v in b.visits] == [(v.name, v.t_s) for v in a.visits]
    assert [(e.kind, e.time_s) for e in b.events] == [(e.kind, e.time_s) for e in a.events]
    assert b.sim_time_s == a.sim_time_s and b.mission_time_s == a.mission_time_s
    for field in ("flown_length_m", "max_cross_track_m", "rms_cross_track_m", "energy_j", "nav_error_max_h_m",
                  "nav_error_rms_h_m", "touchdown_speed_m_s"):
        assert getattr(b, field) == getattr(a, field), field


def _assert_same_log(a: _Log, b: _Log) -> None:
    assert len(b.samples) == len(a.samples) > 0
    for x, y in zip(a.samples, b.samples):
        assert y[0] == x[0]
        for u, v in zip(x[1:], y[1:]):
            np.testing.assert_array_equal(v, u)
    assert [f[0] for f in b.fixes] == [f[0] for f in a.fixes] and a.fixes
    for x, y in zip(a.fixes, b.fixes):
        np.testing.assert_array_equal(y[1], x[1])
        np.testing.assert_array_equal(y[2], x[2])


@pytest.mark.parametrize("log", [_BufferLog, _ArrayLog])
def test_short_hop_flies_the_same_on_both_engines(log) -> None:
    """With a log that lends its buffer, the compiled loop records; with one that takes
    arrays, the Python side does (and the compiled loop only takes navigator ticks)."""
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    a, b, la, lb = _both(sim, log)
    assert a.status.succeeded
    _assert_same_flight(a, b)
    _assert_same_log(la, lb)
    n = len(lb.samples)
    if log is _BufferLog:
        # Mostly by the loop: not the alignment (the first second, on the Python engine),
        # the steps of the GPS fixes (1 in 10), lift-off and landing (near the ground).
        assert lb.by_buffer >= 0.6 * n and lb.by_buffer + lb.by_arrays >= n - int(1.5 * sim.recording.rate_hz)
    else:
        assert lb.by_arrays >= n - int(1.5 * sim.recording.rate_hz)


@pytest.mark.parametrize("name", ["fault_gps_jump", "fault_imu_bias", "fault_motor_loss", "fault_gust"])
def test_fault_scenarios_fly_the_same_on_both_engines(name: str) -> None:
    sim = load_sim_scenario(SCENARIOS / f"{name}.yaml")
    a, b, _, _ = _both(sim)
    _assert_same_flight(a, b)


def test_turbulence_outage_and_every_fault_together_fly_the_same() -> None:
    """Wind drawn ahead in blocks, a GPS outage (no fixes, the tilt aiding restarting),
    a jump, a bias step and a motor loss in one short flight."""
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    wind = WindConfig(mean_enu_m_s=horizontal_wind_enu(6.0, 200.0),
                      turbulence=Turbulence(sigma_h_m_s=1.0, sigma_v_m_s=0.5, length_h_m=200.0, length_v_m=50.0),
                      gusts=(Gust(start_s=6.0, duration_s=2.0, peak_enu_m_s=np.array([-4.0, 0.0, 1.0])),))
    faults = FaultConfig(gps_jumps=(GpsJump(9.0, 10.5, (3.0, -2.0, 0.0)),),
                         imu_bias_steps=(ImuBiasStep(4.0, (0.05, 0.0, 0.02), (0.0, 0.002, 0.0)),),
                         motor_losses=(MotorLoss(7.0, 2, 0.8),))
    sim = replace(sim, wind=wind, faults=faults, sensors=sim.sensors.with_gps_outage(3.0, 6.5))
    a, b, la, lb = _both(sim)
    _assert_same_flight(a, b)
    _assert_same_log(la, lb)
    assert {e.kind for e in a.events} >= {"fault", "sensor"}


def test_the_compiled_engine_repeats_itself_and_truth_flies_on_python() -> None:
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    plan = plan_flight(sim)
    first, second = (fly(sim, plan, FlightOptions()) for _ in range(2))
    assert first.to_json() | {"wall_time_s": 0, "real_time_factor": 0} == \
        second.to_json() | {"wall_time_s": 0, "real_time_factor": 0}
    truth = fly(sim, plan, FlightOptions(truth=True))  # the Python engine (no estimator to compile)
    assert truth.status.succeeded and truth.truth
    with pytest.raises(ValueError, match="engine"):
        fly(sim, plan, FlightOptions(engine="fortran"))


def test_return_home_fixed_heading_and_a_progress_report_fly_the_same(tmp_path) -> None:
    """The way home (a leg with no target name), a fixed heading, and the progress
    callback's ticks (the Python side's, every PROGRESS_PERIOD_S) on both engines."""
    path = tmp_path / "home.yaml"
    path.write_text((SCENARIOS / "short_hop.yaml").read_text().replace(
        "mission: {cruise_altitude_m: 5, dwell_s: 0.5}",
        "mission: {cruise_altitude_m: 5, dwell_s: 0.5, return_home: true, heading_deg: 30}"))
    sim = load_sim_scenario(path)
    plan = plan_flight(sim)
    assert plan.return_home
    reports = {"python": [], "compiled": []}
    logs = {"python": _Log(), "compiled": _BufferLog()}
    a, b = (fly(sim, plan, FlightOptions(engine=e), log=logs[e], progress=lambda t, est, e=e: reports[e].append(t))
            for e in ("python", "compiled"))
    assert a.status.succeeded and {e.kind for e in a.events} >= {"home"}
    _assert_same_flight(a, b)
    _assert_same_log(logs["python"], logs["compiled"])
    assert reports["compiled"] == reports["python"] and len(reports["python"]) >= 2 * a.sim_time_s - 2


def test_a_late_receiver_flies_the_same(tmp_path) -> None:
    """A GPS 0.8 s late: longer history and tilt-impulse horizons (sim.flight.estimator_config),
    the same on both engines."""
    path = tmp_path / "late.yaml"
    path.write_text((SCENARIOS / "short_hop.yaml").read_text() + "sensors: {gps: {latency_s: 0.8}}\n")
    sim = load_sim_scenario(path)
    assert sim.sensors.gps.latency_s == 0.8
    a, b, la, lb = _both(sim)
    assert a.status.succeeded
    _assert_same_flight(a, b)
    _assert_same_log(la, lb)
