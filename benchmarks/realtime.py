"""Real-time factor of a whole flight against the bare physics it steps (issues 7 and 12, "Speed").

Flies a scenario (default: the Kaifeng mission) with everything on: sensors, the
navigation estimator, the cascade controller on the estimate, the mission and the rerun
recording to a file. Then, in the same process, steps the same model (same timestep) the
same number of times with nothing else: ``mujoco.mj_step`` called from a Python loop,
from a hover (motors at m g / 4, airborne: no ground contact to compute, as in most of
the flight); and the same steps in one ``mj_step(..., nstep=N)`` call, without Python's
per-call overhead (the flight loop calls MuJoCo from compiled code, so this is the
stricter baseline). The three are measured in turn, ``--repeat`` rounds, so that a load
on the machine weighs on all of them alike; prints the best of each, the ratios (a
flight's wall time over the bare physics') and the goals set for the testbed: at least
100x real time, at most 2.5x the bare physics cost (judged on the Python loop). The
flight's and the Python loop's CPU time (``time.process_time``: this process, all its
threads, the recorder's writer included) and their ratio are printed too: on a machine
loaded by other processes they move far less than wall times.

    python benchmarks/realtime.py [--scenario scenarios/kaifeng.yaml] [--seed 1] [--repeat 5]

A short warm-up flight first, so that numba's compilation (or loading its disk cache)
is not timed. The flight's wall time is that of :func:`sim.flight.fly` plus closing the
recording (the last chunks are written then). Timings are of the machine it runs on:
run it alone.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from sim.compiled import compiled_on_disk
from sim.flight import fly, prepare_engine
from sim.navigation.plan import plan_flight
from sim.recorder import FlightRecorder
from sim.scenario import load_sim_scenario
from sim.plant.vehicle import Vehicle, load_model

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = REPO / "scenarios" / "kaifeng.yaml"
# The goals.
GOAL_REAL_TIME_FACTOR = 100.0
GOAL_COST_OVER_BARE = 2.5
HOVER_HEIGHT_M = 30.0


def bare_steps(timestep_s: float, n_steps: int, *, one_call: bool = False) -> tuple[float, float]:
    """Wall and CPU time of ``n_steps`` bare ``mj_step`` calls on the vehicle model from a hover, s."""
    model = load_model()
    model.opt.timestep = timestep_s
    vehicle = Vehicle(model)
    vehicle.reset(pos_enu_m=(0.0, 0.0, HOVER_HEIGHT_M), airborne=True)
    data = vehicle.data
    step = mujoco.mj_step
    t0, c0 = time.perf_counter(), time.process_time()
    if one_call:
        step(model, data, nstep=n_steps)
    else:
        for _ in range(n_steps):
            step(model, data)
    return time.perf_counter() - t0, time.process_time() - c0


def fly_timed(sim, plan) -> tuple[object, float, float, float]:
    """One recorded flight: its summary, wall time (fly() and closing the recording), MB, CPU time."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"{sim.name}.rrd"
        recorder = FlightRecorder(out, recording_name=f"{sim.name} (benchmark)")
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            summary = fly(sim, plan, log=recorder)
        finally:
            recorder.close()
        return summary, time.perf_counter() - t0, out.stat().st_size / 1e6, time.process_time() - c0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario YAML (default: Kaifeng)")
    parser.add_argument("--seed", type=int, default=1, help="flight seed (default 1, as in the README's table)")
    parser.add_argument("--repeat", type=int, default=5, help="rounds of the three measurements, best kept (default 5)")
    args = parser.parse_args(argv)

    sim = load_sim_scenario(args.scenario).with_seed(args.seed)
    plan = plan_flight(sim)
    what = "loading the compiled loop from numba's disk cache" if compiled_on_disk() else "numba compiling the loop"
    print(f"warm-up ({what}): {prepare_engine(sim, plan):.2f} s")
    dt = sim.physics.timestep_s
    flights, loops, one_calls = [], [], []
    for _ in range(args.repeat):
        flights.append(fly_timed(sim, plan))
        n_steps = int(round(flights[-1][0].sim_time_s / dt))
        loops.append(bare_steps(dt, n_steps))
        one_calls.append(bare_steps(dt, n_steps, one_call=True))
    summary, wall, rrd_mb, _ = min(flights, key=lambda r: r[1])
    loop_wall, one_call_wall = min(w for w, _ in loops), min(w for w, _ in one_calls)
    flight_cpu, loop_cpu = min(f[3] for f in flights), min(c for _, c in loops)
    rounds = [f[1] / lw for f, (lw, _) in zip(flights, loops)]

    sim_s = summary.sim_time_s
    print(f"{sim.name}, seed {sim.seed}: {summary.status}, {summary.targets_reached}/{summary.targets_total} targets, "
          f"{sim_s:.1f} s simulated = {n_steps} physics steps at {1.0 / dt:.0f} Hz "
          f"(IMU and rate loop {summary.imu_rate_hz:.0f} Hz, navigator {summary.navigator_rate_hz:.0f} Hz, "
          f"recording {sim.recording.rate_hz:.0f} Hz: {summary.pose_samples} samples, {rrd_mb:.1f} MB)")
    print(f"  full flight (sensors, estimator, cascade, mission, recording): {wall:6.2f} s wall"
          f"  x{sim_s / wall:7.1f} real time  = {wall / loop_wall:5.2f}x bare (loop), "
          f"{wall / one_call_wall:5.2f}x bare (one call)")
    print(f"  bare mj_step, Python loop of {n_steps} calls:  {loop_wall:6.2f} s wall  x{sim_s / loop_wall:7.1f} real time")
    print(f"  bare mj_step, one call with nstep={n_steps}: {one_call_wall:6.2f} s wall  "
          f"x{sim_s / one_call_wall:7.1f} real time")
    print(f"  flight / bare (loop), round by round: {', '.join(f'{r:.2f}' for r in rounds)}")
    print(f"  CPU time (best): flight {flight_cpu:.2f} s, bare loop {loop_cpu:.2f} s = {flight_cpu / loop_cpu:.2f}x")
    rtf, ratio = sim_s / wall, wall / loop_wall
    print(f"  goals: <= {GOAL_COST_OVER_BARE:g}x the bare physics cost (Python loop): "
          f"{ratio:.2f}x, {'met' if ratio <= GOAL_COST_OVER_BARE else 'not met'}; "
          f">= {GOAL_REAL_TIME_FACTOR:g}x real time: x{rtf:.1f}, {'met' if rtf >= GOAL_REAL_TIME_FACTOR else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
