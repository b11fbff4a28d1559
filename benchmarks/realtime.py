"""Real-time factor of a whole flight against the bare physics it steps (issue 7, "Speed").

Flies a scenario (default: the Kaifeng mission) with everything on: sensors, the
navigation estimator, the cascade controller on the estimate, the mission and the rerun
recording to a file. Then, in the same process, steps the same model (same timestep) the
same number of times with nothing else: ``mujoco.mj_step`` called from a Python loop,
as the Python engine calls it, from a hover (motors at m g / 4, airborne: no ground
contact to compute, as in most of the flight); and the same steps in one
``mj_step(..., nstep=N)`` call, without Python's per-call overhead (the compiled engine
calls MuJoCo from compiled code, so this is its stricter baseline). Prints the real-time
factors and the ratios (a flight's wall time over the bare physics'), against the goals
set for the testbed: at least 100x real time, at most 3x the bare physics cost (judged
on the Python loop, the baseline the goal was set against).

    python benchmarks/realtime.py [--scenario scenarios/kaifeng.yaml] [--seed 1] [--repeat 3]
                                  [--engines compiled,python]

Both engines of :func:`sim.flight.fly` are measured by default: ``compiled`` (the
default, after a short warm-up flight so that numba's compilation is not timed) and
``python`` (the readable reference, step by step).

The flight's wall time is that of :func:`sim.flight.fly` plus closing the recording (the
last chunks are written then). Timings are of the machine it runs on: run it alone.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from sim.compiled import compiled_on_disk
from sim.flight import ENGINES, FlightOptions, fly, prepare_engine
from sim.plan import plan_flight
from sim.recorder import FlightRecorder
from sim.scenario import load_sim_scenario
from sim.vehicle import Vehicle, load_model

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = REPO / "scenarios" / "kaifeng.yaml"
# The goals.
GOAL_REAL_TIME_FACTOR = 100.0
GOAL_COST_OVER_BARE = 3.0
HOVER_HEIGHT_M = 30.0


def bare_steps(timestep_s: float, n_steps: int, *, one_call: bool = False) -> float:
    """Wall time of ``n_steps`` bare ``mj_step`` calls on the vehicle model from a hover, s."""
    model = load_model()
    model.opt.timestep = timestep_s
    vehicle = Vehicle(model)
    vehicle.reset(pos_enu_m=(0.0, 0.0, HOVER_HEIGHT_M), airborne=True)
    data = vehicle.data
    step = mujoco.mj_step
    t0 = time.perf_counter()
    if one_call:
        step(model, data, nstep=n_steps)
    else:
        for _ in range(n_steps):
            step(model, data)
    return time.perf_counter() - t0


def fly_timed(sim, plan, engine: str) -> tuple[object, float, float]:
    """One recorded flight: its summary, wall time (fly() and closing the recording), MB."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / f"{sim.name}.rrd"
        recorder = FlightRecorder(out, recording_name=f"{sim.name} (benchmark)")
        t0 = time.perf_counter()
        try:
            summary = fly(sim, plan, FlightOptions(engine=engine), log=recorder)
        finally:
            recorder.close()
        return summary, time.perf_counter() - t0, out.stat().st_size / 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO), help="scenario YAML (default: Kaifeng)")
    parser.add_argument("--seed", type=int, default=1, help="flight seed (default 1, as in the README's table)")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of each measurement, best kept (default 3)")
    parser.add_argument("--engines", default=",".join(ENGINES),
                        help=f"comma-separated flight engines to measure (default: {','.join(ENGINES)})")
    args = parser.parse_args(argv)
    engines = [e for e in args.engines.split(",") if e]
    unknown = sorted(set(engines) - set(ENGINES))
    if unknown:
        parser.error(f"--engines: unknown {unknown}; expected some of {list(ENGINES)}")

    sim = load_sim_scenario(args.scenario).with_seed(args.seed)
    plan = plan_flight(sim)
    if "compiled" in engines:
        # numba compiles on first use (cached on disk after the first process): a short
        # flight first, so that the timings below are of the flight alone.
        what = "loading the kernels from numba's disk cache" if compiled_on_disk() else "numba compiling the kernels"
        print(f"compiled engine warm-up ({what}): {prepare_engine(sim, plan):.2f} s")
    results = {}
    for engine in engines:
        runs = [fly_timed(sim, plan, engine) for _ in range(args.repeat if engine == "compiled" else 1)]
        results[engine] = min(runs, key=lambda r: r[1])

    summary, _, rrd_mb = results[engines[0]]
    dt = sim.physics.timestep_s
    n_steps = int(round(summary.sim_time_s / dt))
    loop_wall = min(bare_steps(dt, n_steps) for _ in range(args.repeat))
    one_call_wall = min(bare_steps(dt, n_steps, one_call=True) for _ in range(args.repeat))

    sim_s = summary.sim_time_s
    print(f"{sim.name}, seed {sim.seed}: {summary.status}, {summary.targets_reached}/{summary.targets_total} targets, "
          f"{sim_s:.1f} s simulated = {n_steps} physics steps at {1.0 / dt:.0f} Hz "
          f"(IMU and rate loop {summary.imu_rate_hz:.0f} Hz, navigator {summary.navigator_rate_hz:.0f} Hz, "
          f"recording {sim.recording.rate_hz:.0f} Hz: {summary.pose_samples} samples, {rrd_mb:.1f} MB)")
    for engine, (s, wall, _) in results.items():
        print(f"  full flight, {engine:8s} engine (sensors, estimator, cascade, mission, recording): {wall:6.2f} s wall"
              f"  x{s.sim_time_s / wall:7.1f} real time  = {wall / loop_wall:5.2f}x bare (loop), "
              f"{wall / one_call_wall:5.2f}x bare (one call)")
    print(f"  bare mj_step, Python loop of {n_steps} calls:  {loop_wall:6.2f} s wall  x{sim_s / loop_wall:7.1f} real time")
    print(f"  bare mj_step, one call with nstep={n_steps}: {one_call_wall:6.2f} s wall  "
          f"x{sim_s / one_call_wall:7.1f} real time")
    if len(results) > 1:
        base = results["python"][1]
        for engine, (_, wall, _) in results.items():
            if engine != "python":
                print(f"  {engine} engine: {base / wall:.1f}x faster than the python engine")
    s, wall, _ = results[engines[0]]
    rtf, ratio = s.sim_time_s / wall, wall / loop_wall
    print(f"  goals ({engines[0]} engine): <= {GOAL_COST_OVER_BARE:g}x the bare physics cost (Python loop): "
          f"{ratio:.2f}x, {'met' if ratio <= GOAL_COST_OVER_BARE else 'not met'}; "
          f">= {GOAL_REAL_TIME_FACTOR:g}x real time: x{rtf:.1f}, {'met' if rtf >= GOAL_REAL_TIME_FACTOR else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
