"""Issue 16, part 3: a position filter honest about GPS, in flight (sim.flight.fly, compiled).

* In hover and in cruise, seeds 1-20, the true horizontal error lies within the filter's
  own 3-sigma ellipse at least 95 % of the time, and the filter is not pessimistic either.
* A 30 m GPS jump lasting 15 s is rejected by the gate: the mission completes, the true
  cross-track error stays within 10 m.
* A jump longer than twice the reset timeout ends in a reset to GPS, noted as an event.
* The Kaifeng flight completes on seeds 1-10.
* The filter's GPS model comes from the receiver flown; the gates and the timeout from the
  scenario's ``estimator`` section.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planner.scenario import ScenarioError
from sim.flight import FIX_ROW_DTYPE, SAMPLE_DTYPE, STATUS_ROW_DTYPE, estimator_config, fly, log_buffer
from sim.navigation.mission import EventKind, Status
from sim.navigation.plan import plan_flight
from sim.plant.sensors import GpsConfig, SensorConfig
from sim.estimation.output_predictor import OutputPredictorConfig
from sim.estimation.position_filter import PositionFilterConfig
from sim.scenario import EstimatorKeys, load_sim_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SEEDS = range(1, 21)

# 40 s over a target at 10 m (hover); legs of 150 m at 5 m/s (cruise).
HOVER = """
name: hover
mission: {cruise_altitude_m: 10, dwell_s: 40}
targets:
  - {name: a, x: 5, y: 0}
  - {name: b, x: 10, y: 0}
"""
CRUISE = """
name: cruise
mission: {cruise_altitude_m: 20, dwell_s: 1}
targets:
  - {name: a, x: 0, y: 150}
  - {name: b, x: 150, y: 150}
  - {name: c, x: 150, y: 0}
"""


class _Log:
    """A FlightLog that keeps the samples (truth, 50 Hz) and the position filter's own
    horizontal state and covariance at each GPS fix's step (5 Hz): the filter's, not the
    published estimate (the output predictor's, which lags the filter's corrections)."""

    def __init__(self) -> None:
        self.buf, self.rows = log_buffer(SAMPLE_DTYPE, 4096)
        self.chunks: list[np.ndarray] = []
        self.status: list[tuple[float, np.ndarray]] = []
        self.fixes, self.fix_rows = log_buffer(FIX_ROW_DTYPE, 64)
        self.status_buf, self.status_rows = log_buffer(STATUS_ROW_DTYPE, 64)

    def begin(self, sim, plan, params) -> None:
        pass

    def sample_buffer(self):
        return self.buf, self.rows

    def flush_samples(self) -> None:
        self.chunks.append(self.buf[:self.rows[0]].copy())
        self.rows[0] = 0
        self.status += [(float(r.t), r.pos_h_m.copy(), r.cov_h_m2.copy()) for r in self.status_buf[:self.status_rows[0]]]
        self.fix_rows[0] = self.status_rows[0] = 0

    def fix_buffer(self):
        return self.fixes, self.fix_rows

    def status_buffer(self):
        return self.status_buf, self.status_rows

    def event(self, event) -> None:
        pass

    def end(self, summary) -> None:
        self.flush_samples()

    def errors(self, hover: bool) -> tuple[np.ndarray, np.ndarray]:
        """The true horizontal error of the filter's state (filter - truth, m) and its
        horizontal covariance at the status times, airborne (above 2 m), in hover (true speed below
        0.3 m/s) or in cruise (above 3 m/s)."""
        s = np.concatenate(self.chunks).view(np.recarray)
        t = np.array([x[0] for x in self.status])
        x = np.array([x[1] for x in self.status])
        P = np.array([x[2] for x in self.status])
        i = np.searchsorted(s.t, t - 1e-9)
        keep = i < len(s)
        row, t, x, P = s[i[keep]], t[keep], x[keep], P[keep]
        assert np.allclose(row.t, t, atol=1e-9)  # the sample of the same step
        speed = np.hypot(row.vel[:, 0], row.vel[:, 1])
        sel = (row.pos[:, 2] > 2.0) & ((speed < 0.3) if hover else (speed > 3.0))
        return (x - row.pos[:, :2])[sel], P[sel]


def _scenario(tmp_path: Path, text: str, name: str):
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return load_sim_scenario(path)


@pytest.mark.parametrize("case", ["hover", "cruise"])
def test_the_true_error_is_within_the_filters_own_3_sigma(tmp_path, case):
    """Seeds 1-20: the squared Mahalanobis distance of the true horizontal error under the
    filter's horizontal covariance, e' P^-1 e, is chi-square with 2 degrees of freedom for
    an honest filter: at most 9 (the 3-sigma ellipse) 98.9 % of the time, mean 2.

    Goal (issue 16): within 3 sigma at least 95 % of the time, pooled over the seeds
    (measured: 100 % in hover and in cruise, every seed). And not bought by pessimism:
    the mean of e' P^-1 e within a factor 2 of 2, that is sigma within sqrt(2) of the
    error (measured 1.82 hover, 1.79 cruise). The filter claims about 1.7 m per axis; the
    white-noise filter it replaces claimed 0.24 m against 2-3 m of error.
    """
    sim0 = _scenario(tmp_path, HOVER if case == "hover" else CRUISE, case)
    plan = plan_flight(sim0)
    nees = []
    for seed in SEEDS:
        log = _Log()
        summary = fly(sim0.with_seed(seed), plan, log=log)
        assert summary.status is Status.COMPLETED, (seed, summary.message)
        e, P = log.errors(case == "hover")
        assert len(e) >= (150 if case == "hover" else 200), seed  # 30 s / 40 s of 5 Hz statuses, at least
        nees.append(np.einsum("ni,nij,nj->n", e, np.linalg.inv(P), e))
    nees = np.concatenate(nees)
    assert np.mean(nees <= 9.0) >= 0.95
    assert 1.0 <= np.mean(nees) <= 4.0


def _jump(offset_m: float, duration_s: float) -> str:
    """scenarios/fault_gps_jump.yaml with its jump (8, 6, 0) m over [12, 22) s made
    ``offset_m`` in the same direction, lasting ``duration_s``."""
    text = (SCENARIOS / "fault_gps_jump.yaml").read_text()
    assert "start_s: 12, end_s: 22, offset_m: [8, 6, 0]" in text
    e, n = 0.8 * offset_m, 0.6 * offset_m
    return text.replace("start_s: 12, end_s: 22, offset_m: [8, 6, 0]",
                        f"start_s: 12, end_s: {12 + duration_s:g}, offset_m: [{e:g}, {n:g}, 0]")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_30_m_jump_of_15_s_is_rejected_and_the_mission_completes(tmp_path, seed):
    """The issue's case: every fix of the jump (75: 15 s at 5 Hz) rejected, no reset (the
    position alone fails for 15 s, less than 2 x 10 s), the mission completed with the
    true cross-track error at most 10 m (measured 3.5, 4.1, 3.8 m: as without the jump)."""
    sim = _scenario(tmp_path, _jump(30.0, 15.0), "jump").with_seed(seed)
    s = fly(sim, plan_flight(sim))
    assert s.status is Status.COMPLETED, s.message
    assert s.max_cross_track_m <= 10.0
    assert s.rejected_gps_pos_h >= 75
    assert s.gps_resets == 0


def test_a_jump_longer_than_twice_the_reset_timeout_ends_in_a_reset_to_gps(tmp_path):
    """A 30 m jump to the end of the flight with the reset timeout at 5 s: the horizontal
    position alone rejected for 2 x 5 s, then the filter resets to the (jumped) fixes,
    which it then follows (as PX4 would: it cannot tell): one reset, in the summary and as
    a sensor event within a fix period after 12 + 10 s; the 50 fixes of those 10 s rejected."""
    text = _jump(30.0, 1000.0) + "estimator: {reset_timeout_s: 5}\n"
    sim = _scenario(tmp_path, text, "long_jump")
    s = fly(sim, plan_flight(sim))
    assert s.gps_resets == 1
    resets = [e for e in s.events if e.kind is EventKind.SENSOR and "reset to GPS" in e.message]
    assert len(resets) == 1 and 22.0 - 0.2 <= resets[0].time_s <= 22.0 + 0.4
    assert 50 <= s.rejected_gps_pos_h <= 52


def test_kaifeng_completes_on_seeds_1_to_10():
    """sim.run scenarios/kaifeng.yaml --seed N, N = 1..10: every flight completes; no reset
    to GPS; GPS positions are never rejected in these nominal flights (the gates wait for
    a fault), velocities and barometer samples only rarely (measured at most 3 and 0 per
    flight: fixes at the leg starts' hard manoeuvres)."""
    sim0 = load_sim_scenario(SCENARIOS / "kaifeng.yaml")
    plan = plan_flight(sim0)
    for seed in range(1, 11):
        s = fly(sim0.with_seed(seed), plan)
        assert s.status is Status.COMPLETED, (seed, s.message)
        assert s.gps_resets == 0 and s.rejected_gps_pos_h == 0, seed
        assert s.rejected_gps_vel <= 10 and s.rejected_baro <= 10, seed


def test_the_filter_is_configured_from_the_receiver_and_the_scenario():
    """Another receiver (4 m of correlated error over 20 s, 1 m of jitter) gives the filter
    those figures; the gates and the timeout come from the scenario's keys (PX4's defaults
    when absent)."""
    gps = replace(GpsConfig(), pos_gm_std_h_m=4.0, pos_gm_std_v_m=6.0, pos_gm_tau_s=20.0, pos_white_std_h_m=1.0,
                  pos_white_std_v_m=1.5)
    keys = EstimatorKeys(gps_pos_gate_sd=3.0, gps_vel_gate_sd=4.0, baro_gate_sd=6.0, reset_timeout_s=7.0, tau_pos_s=0.1,
                         tau_vel_s=0.4)
    config = estimator_config(replace(SensorConfig(), gps=gps), keys)
    p = config.position
    assert (config.output.tau_pos_s, config.output.tau_vel_s) == (0.1, 0.4)
    assert (p.gps_bias_std_h_m, p.gps_bias_std_v_m, p.gps_bias_tau_s) == (4.0, 6.0, 20.0)
    assert (p.gps_white_std_h_m, p.gps_white_std_v_m) == (1.0, 1.5)
    assert (p.gps_pos_gate_sd, p.gps_vel_gate_sd, p.baro_gate_sd, p.reset_timeout_s) == (3.0, 4.0, 6.0, 7.0)
    default = estimator_config(SensorConfig()).position
    assert (default.gps_pos_gate_sd, default.gps_vel_gate_sd, default.baro_gate_sd) == (5.0, 10.0, 5.0)
    # The scenario's defaults and the filter's own are written twice (sim.scenario must not
    # import the compiled filter, for the planner's validation): they must agree.
    names = ("gps_pos_gate_sd", "gps_vel_gate_sd", "baro_gate_sd", "reset_timeout_s")
    assert [getattr(EstimatorKeys(), n) for n in names] == [getattr(PositionFilterConfig(), n) for n in names]
    names = ("tau_pos_s", "tau_vel_s")  # and the output predictor's: EKF2_TAU_POS, EKF2_TAU_VEL, 0.25 s
    assert [getattr(EstimatorKeys(), n) for n in names] == [getattr(OutputPredictorConfig(), n) for n in names]
    assert OutputPredictorConfig() == OutputPredictorConfig(0.25, 0.25)
    g = GpsConfig()
    assert default.gps_bias_std_h_m == g.pos_gm_std_h_m and default.gps_white_std_h_m == g.pos_white_std_h_m
    ideal = estimator_config(SensorConfig.ideal()).position  # floors: a Kalman filter needs some noise
    assert ideal.gps_bias_std_h_m == ideal.gps_white_std_h_m == 0.1


def test_the_estimator_keys_are_read_and_checked(tmp_path):
    base = (SCENARIOS / "short_hop.yaml").read_text()
    sim = _scenario(tmp_path, base + "estimator: {gps_pos_gate_sd: 3, reset_timeout_s: 7}\n", "keys")
    assert sim.estimator == EstimatorKeys(gps_pos_gate_sd=3.0, reset_timeout_s=7.0)
    assert load_sim_scenario(SCENARIOS / "short_hop.yaml").estimator == EstimatorKeys()
    for bad, field in (("{gps_pos_gate_sd: 0.5}", "estimator.gps_pos_gate_sd"),
                       ("{baro_gate_sd: x}", "estimator.baro_gate_sd"),
                       ("{reset_timeout_s: -1}", "estimator.reset_timeout_s"),
                       ("{tau_pos_s: 0}", "estimator.tau_pos_s"),
                       ("{tau_vel_s: 20}", "estimator.tau_vel_s"),
                       ("{gate: 5}", "estimator")):
        with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
            _scenario(tmp_path, base + f"estimator: {bad}\n", "bad")
