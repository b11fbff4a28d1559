"""Issue 16's goals flown in MuJoCo: the take-off from the estimate, sequencing on the
estimate and scoring on the truth, the tilt limit and the altitude in the cruise.

Many flights (seeds 1-20 of the take-off, seeds 1-10 of every shipped scenario), flown
once per module on two worker processes. Tilt from the TRUE attitude quaternion w x y z:
cos(tilt) = 1 - 2 (x^2 + y^2) (the world-up component of the body z axis).
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import pytest

from sim.flight import FIX_ROW_DTYPE, SAMPLE_DTYPE, STATUS_ROW_DTYPE, FlightOptions, fly, log_buffer
from sim.navigation.plan import plan_flight
from sim.scenario import load_sim_scenario

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((REPO / "scenarios").glob("*.yaml"))
KAIFENG = REPO / "scenarios" / "kaifeng.yaml"
# The goals: deg, deg, m.
TAKEOFF_TILT_MAX_DEG = 10.0
TILT_OVER_LIMIT_DEG = 3.0
ALTITUDE_DEFICIT_MAX_M = 0.5
TAKEOFF_BELOW_M = 2.0


class _Poses:
    """A FlightLog that keeps the true height and tilt of each sample (from the sample
    buffer it lends the flight, ``sim.flight.SAMPLE_DTYPE``)."""

    ROWS = 256

    def __init__(self) -> None:
        self.buf, self.n = log_buffer(SAMPLE_DTYPE, self.ROWS)
        self.fixes, self.status = log_buffer(FIX_ROW_DTYPE, 64), log_buffer(STATUS_ROW_DTYPE, 64)
        self.rows: list[tuple[float, float, float]] = []

    def begin(self, sim, plan, params) -> None:
        pass

    def sample_buffer(self):
        return self.buf, self.n

    def flush_samples(self) -> None:
        for row in self.buf[:self.n[0]]:
            w, x, y, z = row.quat
            tilt = math.degrees(math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x * x + y * y)))))
            self.rows.append((float(row.t), float(row.pos[2]), tilt))
        self.n[0] = 0
        self.fixes[1][0] = self.status[1][0] = 0

    def fix_buffer(self):
        return self.fixes

    def status_buffer(self):
        return self.status

    def event(self, event) -> None:
        pass

    def end(self, summary) -> None:
        self.flush_samples()


def _takeoff_tilt(seed: int) -> tuple[float, float]:
    """The largest true tilt below TAKEOFF_BELOW_M in Kaifeng's take-off (deg), and the
    horizontal error of the estimate at arming (m): the flight cut 4 s after arming."""
    sim = replace(load_sim_scenario(KAIFENG), seed=seed)
    log = _Poses()
    summary = fly(sim, plan_flight(sim), FlightOptions(time_limit_s=7.0), log=log)
    armed = next(e.time_s for e in summary.events if str(e.kind) == "armed")
    tilts = [tilt for t, z, tilt in log.rows if t >= armed and z < TAKEOFF_BELOW_M]
    assert len(tilts) > 20  # the take-off through 2 m was flown (50 Hz samples)
    return max(tilts), summary.nav_error_max_h_m


def _summary(args):
    path, seed = args
    sim = replace(load_sim_scenario(path), seed=seed)
    s = fly(sim, plan_flight(sim))
    return (path.name, seed, s.status.value, s.targets_reached, s.targets_total, s.max_tilt_deg,
            s.max_altitude_deficit_m, s.max_altitude_deficit_est_m, tuple(s.true_miss_m),
            sim.gains.limits.max_tilt_deg, sim.mission.acceptance_radius_m, s.message)


@pytest.fixture(scope="module")
def flights() -> dict:
    """Every shipped scenario, seeds 1-10: (scenario file name, seed) -> figures."""
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(_summary, [(p, s) for p in SCENARIOS for s in range(1, 11)]))
    return {(r[0], r[1]): r[2:] for r in rows}


def test_the_take_off_from_the_estimate_stays_within_10_deg_of_tilt_below_2_m():
    with ProcessPoolExecutor(2) as pool:
        results = list(pool.map(_takeoff_tilt, range(1, 21)))
    worst = max(tilt for tilt, _ in results)
    # Measured with the output predictor (EKF2_TAU_POS, EKF2_TAU_VEL 0.25 s): 8.2 deg at
    # worst (seed 16), 7.1 at seed 19, the other seeds 1.4-5.8 deg, against 10. The
    # controller was given the position filter's state before, which steps at every
    # replayed fix (0.15-0.33 m RMS per fix standing still, up to 0.7 m): 11.3 deg at seed
    # 16, 11.1 and 11.2 at seeds 17 and 19 (the cascade's 7.5 1/s^2 turns 0.26 m into
    # ~11 deg); with the white-noise filter 7.7 deg; from the true home 37.6 deg at seed 1.
    assert worst <= TAKEOFF_TILT_MAX_DEG, [round(t, 1) for t, _ in results]


def test_kaifeng_completes_every_seed_with_every_target_truly_within_the_radius_on_most(flights):
    rows = [flights[("kaifeng.yaml", seed)] for seed in range(1, 11)]
    assert [r[0] for r in rows] == ["completed"] * 10, [r[-1] for r in rows]
    # The vehicle sequences on its estimate; on the truth each target's closest approach
    # counts. Measured: every target within 5 m on all 10 seeds (worst 3.9 m, seed 3).
    every = [r[1] == r[2] for r in rows]
    assert sum(every) >= 9, [max(m for _, m in r[6]) for r in rows]
    for r in rows:  # the summary's count is the true misses' within the radius
        radius = r[8]
        assert r[1] == len({name for name, miss in r[6] if miss <= radius})


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_the_true_tilt_stays_within_3_deg_of_the_tilt_limit(flights, path):
    for seed in range(1, 11):
        status, _, _, tilt, _, _, _, limit, _, message = flights[(path.name, seed)]
        # kaifeng_gps_outage's 15 s outage trips the position-loss failsafe (PX4's defaults): it lands in place.
        assert status == ("failsafe_landed" if path.stem == "kaifeng_gps_outage" else "completed"), (seed, message)
        # Measured (attitude kp 6.5, PX4's MC_ROLL_P): 37.25 deg at worst (fault_gps_jump seed 6,
        # when the position filter lets the 10 m jump in during the dwell at b and the vehicle
        # tilts to the limit chasing its estimate), the other scenarios 35.6-36.7 deg, against
        # 38. With kp 7 the attitude loop overshot the limit by 2-3 deg: 38.44 deg there.
        assert tilt <= limit + TILT_OVER_LIMIT_DEG, (seed, tilt)


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_the_cruise_altitude_stays_within_half_a_metre_below_the_setpoint_by_the_estimate(flights, path):
    # By the estimate, which is what the controller holds. Measured: at most 0.2 m in still
    # air; kaifeng_windy (8 m/s of wind, MIL-F-8785C turbulence) 0.27 m at worst (seed 9),
    # since the vertical velocity integrator rejects the climb's drag (controllers/gains.yaml;
    # before, the first leg began up to 0.73 m below the cruise altitude).
    for seed in range(1, 11):
        deficit_est = flights[(path.name, seed)][5]
        assert deficit_est <= ALTITUDE_DEFICIT_MAX_M, (seed, deficit_est)


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_the_cruise_altitude_stays_within_half_a_metre_below_the_setpoint_on_the_truth(flights, path):
    # The vehicle's true height: the estimate's own vertical error adds to the control's
    # deficit. Measured (end of session 6): 0.48 m at worst (kaifeng_windy seed 4), 0.36 m
    # in the still-air Kaifeng flights, 0.14-0.29 m in the others; before the GPS error
    # states (issue 16 part 3) the GPS height fused as white noise put it up to 3.6 m below.
    for seed in range(1, 11):
        deficit_true = flights[(path.name, seed)][4]
        assert deficit_true <= ALTITUDE_DEFICIT_MAX_M, (seed, deficit_true)
