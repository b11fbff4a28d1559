"""The flight loop (sim.flight.fly on sim.compiled.loop): compiled and interpreted alike.

Every component's per-step algorithm is written once, as numba functions; the loop runs
them compiled, and with ``NUMBA_DISABLE_JIT=1`` the very same functions run in the
interpreter (for debugging). Both must fly the same flight to the last bit: the
summaries, the events and every recorded value are compared for equality, on short
flights that pass through the alignment, the take-off, wind drawn ahead, a GPS outage,
a jump, a bias step, a motor loss and flying on truth. The interpreted flights run in a
subprocess (the switch is read when numba is imported): this file, run as a script.
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.rotations import rotate_vector
from sim.plant.faults import FaultConfig, GpsJump, ImuBiasStep, MotorLoss
from sim.flight import FIX_ROW_DTYPE, SAMPLE_DTYPE, STATUS_ROW_DTYPE, FlightOptions, fly, log_buffer
from sim.navigation.plan import plan_flight
from sim.plant.vehicle import VehicleParams, load_model
from sim.scenario import load_sim_scenario
from sim.plant.wind import Gust, Turbulence, WindConfig, horizontal_wind_enu

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"


class _Log:
    """A FlightLog that keeps what it is given (to compare the engines' recordings), with
    a small sample buffer, so that the flight empties it many times."""

    ROWS = 64
    FIX_ROWS = 8

    def __init__(self) -> None:
        self.buf = np.full(self.ROWS, np.nan, SAMPLE_DTYPE).view(np.recarray)
        self.rows = np.zeros(1, dtype=np.int64)
        self.fix_buf, self.fix_rows = log_buffer(FIX_ROW_DTYPE, self.FIX_ROWS)
        self.status_buf, self.status_rows = log_buffer(STATUS_ROW_DTYPE, self.FIX_ROWS)
        self.samples: list[tuple] = []
        self.fixes: list[tuple] = []
        self.status: list[tuple] = []
        self.events: list = []
        self.flushes = 0

    def begin(self, sim, plan, params) -> None:
        pass

    def sample_buffer(self):
        return self.buf, self.rows

    def fix_buffer(self):
        return self.fix_buf, self.fix_rows

    def status_buffer(self):
        return self.status_buf, self.status_rows

    def flush_samples(self) -> None:
        for rows, buf, kept in ((self.rows, self.buf, self.samples), (self.fix_rows, self.fix_buf, self.fixes),
                                (self.status_rows, self.status_buf, self.status)):
            kept += [tuple(np.array(row[name]) for name in buf.dtype.names) for row in buf[:rows[0]]]
            buf[:] = np.zeros(1, buf.dtype)
            rows[0] = 0
        self.flushes += 1

    def event(self, event) -> None:
        self.events.append(event)

    def end(self, summary) -> None:
        self.flush_samples()


def _mixed_hop():
    """short_hop with turbulence and a gust (wind drawn ahead in blocks), a GPS outage (no
    fixes, the tilt aiding restarting), a jump, a bias step and a motor loss, all within
    the first seconds."""
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    wind = WindConfig(mean_enu_m_s=horizontal_wind_enu(6.0, 200.0),
                      turbulence=Turbulence(sigma_h_m_s=1.0, sigma_v_m_s=0.5, length_h_m=200.0, length_v_m=50.0),
                      gusts=(Gust(start_s=2.0, duration_s=1.0, peak_enu_m_s=np.array([-4.0, 0.0, 1.0])),))
    faults = FaultConfig(gps_jumps=(GpsJump(3.0, 4.0, (3.0, -2.0, 0.0)),),
                         imu_bias_steps=(ImuBiasStep(2.5, (0.05, 0.0, 0.02), (0.0, 0.002, 0.0)),),
                         motor_losses=(MotorLoss(3.5, 2, 0.8),))
    return replace(sim, wind=wind, faults=faults, sensors=sim.sensors.with_gps_outage(1.5, 2.5))


def _tiny_hop():
    """A hop of 1 m at 2 m that lands (the land detector) within 10 s."""
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    targets = replace(sim.scenario.targets, enu_m=np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]))
    mission = replace(sim.mission, cruise_altitude_m=2.0, land_height_m=1.0, dwell_s=0.0)
    return replace(sim, scenario=replace(sim.scenario, targets=targets), mission=mission)


# The flights compared, short (the interpreter flies about one simulated second per wall
# second): (name, scenario, options). Armed at 3 s (the alignment and the preflight
# settling).
CASES = {
    "plain": (lambda: load_sim_scenario(SCENARIOS / "short_hop.yaml"), {"time_limit_s": 6.0}),
    "mixed": (_mixed_hop, {"time_limit_s": 6.5}),
    "truth": (lambda: load_sim_scenario(SCENARIOS / "short_hop.yaml"), {"time_limit_s": 5.0, "truth": True}),
    "landing": (_tiny_hop, {"time_limit_s": 20.0}),
}


def _fly_case(name: str):
    make, options = CASES[name]
    sim = make()
    log = _Log()
    summary = fly(sim, plan_flight(sim), FlightOptions(**options), log=log)
    return summary, log


def _interpreted(tmp_path) -> dict:
    """Every case flown with NUMBA_DISABLE_JIT=1, in a subprocess."""
    out = tmp_path / "interpreted.pickle"
    # The repository first on the path: the same sources as this process, installed or not.
    env = dict(os.environ, NUMBA_DISABLE_JIT="1",
               PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])]))
    subprocess.run([sys.executable, __file__, str(out)], cwd=REPO, env=env, check=True, timeout=600)
    with open(out, "rb") as f:
        return pickle.load(f)


def _as_plain(summary, log) -> tuple:
    """What the comparison reads, picklable."""
    return summary, log.samples, log.fixes, log.status, [(e.kind, e.time_s, e.message) for e in log.events]


def _assert_same_flight(a, b) -> None:
    assert b.status == a.status and b.message == a.message
    assert [(v.name, v.t_s) for v in b.visits] == [(v.name, v.t_s) for v in a.visits]
    assert [(e.kind, e.time_s) for e in b.events] == [(e.kind, e.time_s) for e in a.events]
    assert b.sim_time_s == a.sim_time_s and b.mission_time_s == a.mission_time_s
    for field in ("flown_length_m", "max_cross_track_m", "rms_cross_track_m", "energy_j", "nav_error_max_h_m",
                  "nav_error_rms_h_m", "touchdown_speed_m_s", "max_tilt_deg", "max_altitude_deficit_m",
                  "max_altitude_deficit_est_m", "true_miss_m"):
        assert getattr(b, field) == getattr(a, field), field


def _assert_same_log(a: _Log, b: _Log) -> None:
    """Every row of the three buffers alike, to the bit."""
    assert len(b.samples) == len(a.samples) > 0 and len(b.fixes) == len(a.fixes) > 0
    assert len(b.status) == len(a.status)
    for x, y in zip(a.samples + a.fixes + a.status, b.samples + b.fixes + b.status):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(v, u)


def test_the_interpreted_loop_flies_the_compiled_flights_to_the_last_bit(tmp_path) -> None:
    interpreted = _interpreted(tmp_path)
    for name in CASES:
        a, samples, fixes, status, events = interpreted[name]
        b, log = _fly_case(name)
        assert a.sim_time_s >= CASES[name][1]["time_limit_s"] or a.status.value == "completed", name
        _assert_same_flight(a, b)
        plain = _Log()
        plain.samples, plain.fixes, plain.status = samples, fixes, status
        _assert_same_log(plain, log)
        assert [(e.kind, e.time_s, e.message) for e in log.events] == events
    kinds = {e.kind for e in interpreted["mixed"][0].events}
    assert kinds >= {"fault", "sensor", "armed", "liftoff"}, kinds
    kinds = {e.kind for e in interpreted["landing"][0].events}
    assert kinds >= {"touchdown", "ground_contact", "landed"}, kinds  # the land detector, compiled and not


def test_the_samples_come_at_the_recording_rate_through_the_buffers_flushes() -> None:
    """Every sample is handed over, through many flushes of the log's buffer: one every
    1 / rate_hz of simulated time (50 Hz: every 10th physics step, the schedule's clock a
    sum of 0.02 s steps, so equal to 1e-12 s), then the final state."""
    summary, log = _fly_case("plain")
    rate_hz = load_sim_scenario(SCENARIOS / "short_hop.yaml").recording.rate_hz
    times = np.array([s[0] for s in log.samples], dtype=float)
    assert len(times) == summary.pose_samples and log.flushes > len(times) // _Log.ROWS
    assert times[0] == 0.0 and times[-1] == summary.sim_time_s
    np.testing.assert_allclose(np.diff(times[:-1]), 1.0 / rate_hz, atol=1e-12)
    # The truth recorded is the flight's: a take-off within the first 6 s, the quaternions unit.
    assert max(s[1][2] for s in log.samples) > 1.0
    np.testing.assert_allclose([np.linalg.norm(s[2]) for s in log.samples], 1.0, atol=1e-12)


@pytest.mark.parametrize("name", ["fault_gps_jump", "fault_imu_bias", "fault_motor_loss", "fault_gust"])
def test_fault_scenarios_fly_to_their_end(name: str) -> None:
    """Each fault scenario flies until its mission ends (what each fault does to the
    flight is tests/test_faults.py's): landed, or failed, never cut short by the clock."""
    sim = load_sim_scenario(SCENARIOS / f"{name}.yaml")
    summary = fly(sim, plan_flight(sim))
    assert summary.status.value in ("completed", "incomplete", "crashed", "diverged"), summary.message
    assert summary.sim_time_s > 10.0


def test_the_same_seed_flies_the_same_flight_and_truth_flies_the_loop() -> None:
    sim = load_sim_scenario(SCENARIOS / "short_hop.yaml")
    plan = plan_flight(sim)
    first, second = (fly(sim, plan, FlightOptions()) for _ in range(2))
    assert first.to_json() | {"wall_time_s": 0, "real_time_factor": 0} == \
        second.to_json() | {"wall_time_s": 0, "real_time_factor": 0}
    truth = fly(sim, plan, FlightOptions(truth=True))
    assert truth.status.succeeded and truth.truth
    assert truth.nav_error_max_h_m == 0.0  # the estimate is the truth


def test_return_home_fixed_heading_and_a_progress_report(tmp_path) -> None:
    """The way home (a leg with no target name), a fixed heading, and the progress
    callback (the Python side's, every PROGRESS_PERIOD_S of simulated time)."""
    path = tmp_path / "home.yaml"
    path.write_text((SCENARIOS / "short_hop.yaml").read_text().replace(
        "mission: {cruise_altitude_m: 5, dwell_s: 0.5}",
        "mission: {cruise_altitude_m: 5, dwell_s: 0.5, return_home: true, heading_deg: 30}"))
    sim = load_sim_scenario(path)
    plan = plan_flight(sim)
    assert plan.return_home
    reports = []
    summary = fly(sim, plan, log=_Log(), progress=lambda t, est: reports.append(t))
    assert summary.status.succeeded and {e.kind for e in summary.events} >= {"home"}
    # Every 0.5 s of simulated time, at the navigator's ticks: 2 a second, none missed.
    assert len(reports) == pytest.approx(2 * summary.sim_time_s, abs=2)
    assert np.all(np.diff(reports) >= 0.5 - 1e-9)


@pytest.mark.parametrize("latency_s", [0.8, 0.0])
def test_a_late_receiver_and_one_without_latency_fly(tmp_path, latency_s) -> None:
    """A GPS 0.8 s late: longer history and tilt-impulse horizons (sim.flight.estimator_config).
    One without latency: each fix delivered at the step it is taken (the loop's gps_step),
    one fix recorded per fix taken, at 1 / rate_hz."""
    path = tmp_path / "late.yaml"
    path.write_text((SCENARIOS / "short_hop.yaml").read_text() + f"sensors: {{gps: {{latency_s: {latency_s}}}}}\n")
    sim = load_sim_scenario(path)
    assert sim.sensors.gps.latency_s == latency_s
    log = _Log()
    summary = fly(sim, plan_flight(sim), log=log)
    assert summary.status.succeeded
    valid = np.array([f[0] for f in log.fixes], dtype=float)
    # From the first step (t = 0) to the last fix delivered by the end (latency_s before it).
    assert len(valid) == math.floor((summary.sim_time_s - latency_s) * sim.sensors.gps.rate_hz + 1e-6) + 1
    np.testing.assert_allclose(np.diff(valid), 1.0 / sim.sensors.gps.rate_hz, atol=1e-9)
    # The true antenna position recorded with each fix is the gps site of quad.xml on the
    # recorded pose, p + R(q) r (every fix is valid at a 50 Hz sample's time).
    lever = VehicleParams.from_model(load_model()).gps_pos_body_m
    pose = {round(float(row[0]), 6): (row[1], row[2]) for row in log.samples}
    for t, _, truth in log.fixes:
        pos, quat = pose[round(float(t), 6)]
        np.testing.assert_allclose(truth, pos + rotate_vector(quat, lever), rtol=0, atol=1e-9)


if __name__ == "__main__":
    # Run by the test above with NUMBA_DISABLE_JIT=1: fly every case, pickle what is compared.
    results = {name: _as_plain(*_fly_case(name)) for name in CASES}
    with open(sys.argv[1], "wb") as f:
        pickle.dump(results, f)
