"""``python -m sim.batch SCENARIO.yaml --runs N``: a Monte Carlo batch of flights.

Flies the scenario N times on a process pool of J workers (default: ``os.cpu_count()``),
without recording, each run with its own seed of the sensor noise and turbulence and,
with ``--vary``, its own draw of:

* ``wind``: the mean wind, speed uniform in ``WIND_SPEED_RANGE_M_S`` and the direction
  it blows from uniform in [0, 360) deg; the scenario's turbulence and gusts are kept
  as the file gives them.
* ``noise``: one scale factor per sensor (IMU, magnetometer, GPS, barometer),
  log-uniform in ``NOISE_SCALE_RANGE``, on every noise, bias and drift figure of that
  sensor (not its rate, latency or correlation time). The estimator is told the scaled
  figures, as an autopilot is configured for its receiver.
* ``gains``: one factor per loop (position, velocity, attitude, rate), log-uniform in
  ``GAIN_SCALE_RANGE``, on kp, ki and kd of both PIDs of that loop (limits untouched).

Everything is drawn from one master seed (``--seed``, default the scenario's seed): run
i draws from the i-th child of ``numpy.random.SeedSequence(master)``, always all values
in the same order, so a batch is reproducible, does not depend on J, and ``--vary wind``
and ``--vary wind,noise`` fly the same winds. ``seed`` is always varied.

Nothing is rendered unless ``--camera`` is given: then each flight renders its photos
(the scenario's ``camera`` section, issue 14) for the ``targets_photographed`` column, and
keeps no image (a batch records nothing).

Prints a progress bar on stderr (when it is a terminal), then a summary table: success
rate, percentiles p5 / p50 / p95 of mission time, flown length and max / RMS cross-track
error (over the runs that flew), throughput (flights per minute, simulated seconds per
wall second) and the parallel efficiency. Per-run results go to ``--out`` (CSV, one row
per run; default ``<scenario name>_batch.csv`` in the current directory).

Parallel efficiency is J-worker throughput / (J x one-worker throughput), ESTIMATED from
the batch itself: a flight is single-threaded and CPU-bound, so one uncontended worker
flies one in about its CPU time (``time.process_time`` in the worker); the efficiency is
then ``sum(flight CPU times) / (J x batch wall time)``. It counts the pool's start-up,
loading, planning, pickling, idle workers and cores taken by other processes (a worker
waiting for a core loses wall time, not CPU time); it does not see slower memory or
caches under load, which lengthen the CPU time too, so it is an upper bound: the
measured figure is the flights per minute of ``--jobs J`` over J times that of
``--jobs 1``.

``--engine dask`` flies the same runs (the same draws, the same CSV) on a Dask
distributed cluster: ``--scheduler ADDRESS`` names an existing one, else a LocalCluster
of ``--jobs`` single-threaded worker processes is started on 127.0.0.1 for the batch.
It needs the optional extra ``DASK_REQUIREMENT``; the workers must be able to import
this project.

Exit codes: 0 every run completed its mission; 1 a run failed (any status other than
completed, or an error in the worker); 2 bad input or usage (one line on stderr, no
traceback; ``--out`` is checked before any flight); 130 interrupted by Ctrl-C; 141
(128 + SIGPIPE) for a success whose reader of stdout went away before the table.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections import Counter
from contextlib import contextmanager
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from controllers.gains import CascadeGains
from core.jit import CompileProgress
from planner.cli_support import EXIT_SIGINT, OneLineParser, ProgressBar, Stdout, integer_in, unwritable, usage_error
from planner.problem import PlannerError
from planner.scenario import ScenarioError
from sim.compiled import BUILD_TIME_S, compiled_on_disk
from sim.flight import FlightOptions, fly, prepare_engine
from sim.navigation.mission import Status
from sim.navigation.plan import FlightPlan, plan_flight
from sim.scenario import SimScenario, load_sim_scenario
from sim.plant.sensors import SensorConfig
from sim.plant.wind import horizontal_wind_enu

PROG = "python -m sim.batch"

# What --vary accepts; "seed" is always varied.
VARY_CHOICES = ("seed", "wind", "noise", "gains")
# Mean wind speed drawn uniformly in this range, m/s: still air up to the 8 m/s of
# scenarios/kaifeng_windy.yaml (a "moderate breeze", Beaufort 4), which the default
# gains fly within the acceptance radius.
WIND_SPEED_RANGE_M_S = (0.0, 8.0)
# Sensor noise scale factors, log-uniform (median 1): half to twice the datasheet figures.
NOISE_SCALE_RANGE = (0.5, 2.0)
# Gain factors, log-uniform (median 1): +-20 %, inside the margins of controllers/gains.yaml
# (phase margins >= 55 deg, rate-loop gain margin 18).
GAIN_SCALE_RANGE = (1.0 / 1.2, 1.2)
SENSORS = ("imu", "mag", "gps", "baro")
LOOPS = ("position", "velocity", "attitude", "rate")
# Fields of the sensor configs that are not noise: kept when the noise is scaled.
_NOT_NOISE = ("rate_hz", "latency_s", "pos_gm_tau_s", "outage_start_s", "outage_end_s")
# Seeds drawn for the flights: below 2**32, so that they read and retype easily.
_SEED_LIMIT = 2**32
MAX_RUNS = 1_000_000
ENGINES = ("pool", "dask")
# The optional extra of --engine dask (pyproject: [project.optional-dependencies] dask).
DASK_REQUIREMENT = "dask[distributed]>=2024.1"
DASK_CONNECT_TIMEOUT_S = 10.0
# Status of a run whose worker raised instead of returning a summary.
ERROR_STATUS = "error"
# Percentiles of the summary table.
PERCENTILES = (5, 50, 95)


class BatchError(ValueError):
    """A batch that cannot be run (no Dask, no cluster)."""


@dataclass(frozen=True)
class RunSpec:
    """What one run of a batch flies.

    Attributes:
        index: the run's number in the batch, from 0.
        seed: the flight's seed (sensor noise and turbulence).
        wind_speed_m_s, wind_from_deg: the mean wind, m/s and deg clockwise from north
            (the meteorological "from"); the scenario's when wind is not varied.
        noise_scale: factors on the noise of (imu, mag, gps, baro); 1 when not varied.
        gain_scale: factors on kp, ki, kd of the (position, velocity, attitude, rate)
            loops; 1 when not varied.
    """

    index: int
    seed: int
    wind_speed_m_s: float
    wind_from_deg: float
    noise_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    gain_scale: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class RunResult:
    """The outcome of one run.

    Attributes:
        spec: what was flown.
        status: the mission's status (``sim.navigation.mission.Status`` as text) or ``"error"``.
        message: why it ended (the worker's exception for an error).
        targets_reached, targets_total: distinct targets reached, of all.
        mission_time_s: arming to landing (or the failure), s.
        sim_time_s: simulated time from power-on, s.
        flown_length_m: 3-D length of the true path, m.
        max_cross_track_m, rms_cross_track_m: cross-track error while armed, m.
        targets_photographed: targets in frame in their photo, with ``--camera``; None
            without it (the default: a batch renders nothing) or where no GL renders.
        wall_time_s: wall time of the flight in its worker, s (loading and planning
            excluded); ``cpu_time_s`` its CPU time there, s.
    """

    spec: RunSpec
    status: str
    message: str
    targets_reached: int = 0
    targets_total: int = 0
    mission_time_s: float = math.nan
    sim_time_s: float = 0.0
    flown_length_m: float = math.nan
    max_cross_track_m: float = math.nan
    rms_cross_track_m: float = math.nan
    targets_photographed: int | None = None
    wall_time_s: float = 0.0
    cpu_time_s: float = 0.0

    @property
    def succeeded(self) -> bool:
        return self.status == str(Status.COMPLETED)

    @property
    def flew(self) -> bool:
        return self.status != ERROR_STATUS


# What a run measures (RunResult's fields after spec, status and message); all but the
# last two (the worker's) are the flight summary's fields of the same name.
MEASURED = tuple(f.name for f in fields(RunResult))[3:]
CSV_COLUMNS = ("run", "seed", "wind_speed_m_s", "wind_from_deg", *(f"noise_{s}" for s in SENSORS),
               *(f"gain_{loop}" for loop in LOOPS), "status", *MEASURED, "message")
# Columns that depend on the machine, not on the flight.
WALL_CLOCK_COLUMNS = ("wall_time_s", "cpu_time_s")


@dataclass(frozen=True)
class BatchResult:
    """A finished batch.

    Attributes:
        scenario: the scenario's name.
        master_seed: the seed all runs were drawn from.
        vary: what was varied.
        jobs: the number of workers.
        runs: per-run results, in run order.
        wall_time_s: wall time of the whole batch (pool start-up included), s.
    """

    scenario: str
    master_seed: int
    vary: tuple[str, ...]
    jobs: int
    runs: tuple[RunResult, ...]
    wall_time_s: float

    def table(self) -> str:
        """The summary table: success rate, percentiles, throughput (flights per minute and
        simulated s per wall s) and the parallel efficiency (estimated: the sum of the
        flights' CPU times over jobs x batch wall time; see the module docstring)."""
        n, succeeded = len(self.runs), sum(r.succeeded for r in self.runs)
        per_wall_s = 1.0 / self.wall_time_s if self.wall_time_s > 0 else math.inf
        statuses = Counter(r.status for r in self.runs)
        lines = [
            f"{self.scenario}: {n} runs on {self.jobs} worker{'s' if self.jobs != 1 else ''}, "
            f"master seed {self.master_seed}, varying {', '.join(self.vary)}",
            f"  success rate          {succeeded}/{n} ({100.0 * succeeded / n:.1f} %)   "
            + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())),
            f"  {'':22}{'p5':>9}{'p50':>9}{'p95':>9}   (over the {sum(r.flew for r in self.runs)} runs that flew)",
        ]
        for label, name in (("mission time, s", "mission_time_s"), ("flown length, m", "flown_length_m"),
                            ("max cross-track, m", "max_cross_track_m"), ("RMS cross-track, m", "rms_cross_track_m")):
            values = [getattr(r, name) for r in self.runs if r.flew]  # NaN if none flew
            found = np.percentile(values, PERCENTILES) if values else [math.nan] * len(PERCENTILES)
            lines.append(f"  {label:22}" + "".join(f"{v:9.2f}" for v in found))
        lines += [
            f"  throughput            {60.0 * n * per_wall_s:.1f} flights/min, "
            f"{sum(r.sim_time_s for r in self.runs) * per_wall_s:.1f} simulated s per wall s "
            f"({self.wall_time_s:.1f} s wall)",
            f"  parallel efficiency   {100.0 * sum(r.cpu_time_s for r in self.runs) * per_wall_s / self.jobs:.0f} % "
            f"(estimated: sum of flight CPU times / ({self.jobs} x batch wall time))",
        ]
        return "\n".join(lines)

    def write_csv(self, path: str | Path) -> None:
        """Write one row per run (``CSV_COLUMNS``); floats at full precision."""
        with open(path, "w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(CSV_COLUMNS)
            for r in self.runs:
                s = r.spec
                writer.writerow([s.index, s.seed, s.wind_speed_m_s, s.wind_from_deg, *s.noise_scale, *s.gain_scale,
                                 r.status, *(getattr(r, name) for name in MEASURED), r.message])


# -- drawing the runs ---------------------------------------------------------------


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int) -> tuple[float, ...]:
    lo, hi = bounds
    return tuple(float(x) for x in np.exp(rng.uniform(math.log(lo), math.log(hi), size)))


def scenario_wind(sim: SimScenario) -> tuple[float, float]:
    """The scenario's mean wind as (speed m/s, from deg clockwise from north, in [0, 360))."""
    east, north = float(sim.wind.mean_enu_m_s[0]), float(sim.wind.mean_enu_m_s[1])
    speed = math.hypot(east, north)
    # The wind blows towards (east, north): it comes from the opposite direction.
    from_deg = math.degrees(math.atan2(-east, -north)) % 360.0 if speed > 0.0 else 270.0
    return speed, from_deg


def draw_runs(sim: SimScenario, runs: int, master_seed: int, vary: Sequence[str]) -> tuple[RunSpec, ...]:
    """The ``runs`` (>= 1) runs of a batch, in order, drawn from ``master_seed`` (>= 0); ``vary``
    holds any of ``VARY_CHOICES`` (``seed`` is always varied), the scenario's wind is kept where
    wind is not varied."""
    base_speed, base_from = scenario_wind(sim)
    specs = []
    for index, child in enumerate(np.random.SeedSequence(master_seed).spawn(runs)):
        rng = np.random.default_rng(child)
        # Always every draw, in this order: a run's wind does not depend on what else varies.
        seed = int(rng.integers(_SEED_LIMIT))
        speed = float(rng.uniform(*WIND_SPEED_RANGE_M_S))
        from_deg = float(rng.uniform(0.0, 360.0))
        noise = _log_uniform(rng, NOISE_SCALE_RANGE, len(SENSORS))
        gains = _log_uniform(rng, GAIN_SCALE_RANGE, len(LOOPS))
        specs.append(RunSpec(
            index, seed,
            speed if "wind" in vary else base_speed,
            from_deg if "wind" in vary else base_from,
            noise if "noise" in vary else (1.0,) * len(SENSORS),
            gains if "gains" in vary else (1.0,) * len(LOOPS),
        ))
    return tuple(specs)


def _scale_noise(sensors: SensorConfig, scale: Sequence[float]) -> SensorConfig:
    parts = {}
    for name, factor in zip(SENSORS, scale):
        cfg = getattr(sensors, name)
        parts[name] = replace(cfg, **{f.name: getattr(cfg, f.name) * factor for f in fields(cfg)
                                      if f.name not in _NOT_NOISE and getattr(cfg, f.name) is not None})
    return SensorConfig(**parts)


def _scale_gains(gains: CascadeGains, scale: Sequence[float]) -> CascadeGains:
    """kp, ki and kd of both PIDs of each loop (xy and z, or roll_pitch and yaw) times its factor."""
    def pid(g, k):
        return replace(g, kp=g.kp * k, ki=g.ki * k, kd=g.kd * k)

    loops = {}
    for name, k in zip(LOOPS, scale):
        loop = getattr(gains, name)
        loops[name] = replace(loop, **{f.name: pid(getattr(loop, f.name), k) for f in fields(loop)})
    return replace(gains, **loops)


def varied_scenario(sim: SimScenario, spec: RunSpec) -> SimScenario:
    """The scenario as run ``spec`` flies it."""
    wind = sim.wind
    if (spec.wind_speed_m_s, spec.wind_from_deg) != scenario_wind(sim):  # not the file's own, bit for bit
        wind = replace(sim.wind, mean_enu_m_s=horizontal_wind_enu(spec.wind_speed_m_s, spec.wind_from_deg))
    return replace(sim, seed=spec.seed, wind=wind, sensors=_scale_noise(sim.sensors, spec.noise_scale),
                   gains=_scale_gains(sim.gains, spec.gain_scale))


# -- flying ---------------------------------------------------------------------------

# Per worker process: the scenario and its plan, loaded once (planning does not depend
# on anything a run varies).
_LOADED: dict[str, tuple[SimScenario, FlightPlan]] = {}


def _load(path: str) -> tuple[SimScenario, FlightPlan]:
    if path not in _LOADED:
        sim = load_sim_scenario(path)
        _LOADED[path] = (sim, plan_flight(sim))
    return _LOADED[path]


def fly_run(path: str, spec: RunSpec, photos: bool = False) -> RunResult:
    """Fly one run of a batch, without recording (the function a worker runs); ``photos``:
    render the camera's photos too (``--camera``: their figures only, no recording).

    An exception is returned as a result with status ``"error"``, so that one bad run
    does not lose the batch.
    """
    try:
        sim, plan = _load(path)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        s = fly(varied_scenario(sim, spec), plan, FlightOptions(photos=photos), log=None)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    except Exception as err:  # noqa: BLE001 - reported in the run's row, the batch goes on
        text = " ".join(str(err).split())
        return RunResult(spec, ERROR_STATUS, f"{type(err).__name__}: {text}")
    return RunResult(spec, str(s.status), " ".join(s.message.split()),
                     **{name: getattr(s, name) for name in MEASURED[:-2]}, wall_time_s=wall, cpu_time_s=cpu)


def run_batch(sim: SimScenario, specs: Sequence[RunSpec], executor: Executor, jobs: int, vary: Sequence[str],
              master_seed: int, on_done: Callable[[int, int], None] | None = None,
              photos: bool = False) -> BatchResult:
    """Fly the runs on an executor (a process pool, or any ``concurrent.futures.Executor``).

    The workers load ``sim``'s file; ``jobs`` is the executor's number of workers; ``vary``
    and ``master_seed`` are recorded in the result; ``on_done`` is called with (runs done,
    runs in all) as runs finish; ``photos``: the flights render their photos (``--camera``). The result holds the runs in run order; its ``wall_time_s``
    runs from this call to the last result: a process pool's workers start within it (they
    start on the first submission), a Dask cluster's start is not counted.
    """
    wall0 = time.perf_counter()
    futures = {executor.submit(fly_run, str(sim.path), spec, photos): spec for spec in specs}
    results: dict[int, RunResult] = {}
    try:
        for future in as_completed(futures):
            spec = futures[future]
            err = future.exception()
            if err is not None:  # the worker died (e.g. killed), not the flight
                results[spec.index] = RunResult(spec, ERROR_STATUS, f"{type(err).__name__}: {err}")
            else:
                results[spec.index] = future.result()
            if on_done is not None:
                on_done(len(results), len(specs))
    except BaseException:
        for future in futures:
            future.cancel()
        raise
    wall = time.perf_counter() - wall0
    return BatchResult(sim.name, master_seed, tuple(["seed", *[v for v in VARY_CHOICES[1:] if v in vary]]),
                       jobs, tuple(results[s.index] for s in specs), wall)


# -- command line ---------------------------------------------------------------------


def _vary(text: str) -> tuple[str, ...]:
    items = tuple(v.strip() for v in text.split(",") if v.strip())
    for v in items:
        if v not in VARY_CHOICES:
            raise argparse.ArgumentTypeError(f"unknown {v!r}; expected a comma-separated list of {', '.join(VARY_CHOICES)}")
    return items


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description="Fly a scenario many times (Monte Carlo) on a process pool.")
    parser.add_argument("scenario", help="scenario YAML file")
    parser.add_argument("--runs", type=integer_in(1, MAX_RUNS), required=True, help="number of flights")
    parser.add_argument("--jobs", type=integer_in(1, 1024), default=None,
                        help="worker processes (default: os.cpu_count())")
    parser.add_argument("--vary", type=_vary, default=("seed",),
                        help="what to vary, comma-separated: seed (always), wind, noise, gains")
    parser.add_argument("--out", metavar="FILE.csv", help="per-run results (default: <scenario name>_batch.csv)")
    parser.add_argument("--seed", type=integer_in(0, 2**63 - 1),
                        help="master seed of the batch (default: the scenario's)")
    parser.add_argument("--engine", choices=ENGINES, default="pool",
                        help="pool: a local process pool (default); dask: a Dask distributed cluster "
                        f"(the optional extra: pip install '{DASK_REQUIREMENT}')")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="with --engine dask: the scheduler to use (e.g. tcp://10.0.0.5:8786); default: a "
                        "LocalCluster of --jobs single-threaded worker processes on 127.0.0.1")
    parser.add_argument("--camera", action="store_true",
                        help="render each flight's photos (the scenario's camera section) for the "
                        "targets_photographed column; without it a batch renders nothing")
    return parser


@contextmanager
def process_pool(jobs: int) -> Iterator[tuple[Executor, int]]:
    """A local process pool of ``jobs`` workers, as (executor, workers)."""
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        yield pool, jobs


@contextmanager
def dask_executor(address: str | None, jobs: int) -> Iterator[tuple[Executor, int]]:
    """A Dask distributed cluster as a ``concurrent.futures`` executor, as (executor, workers).

    Args:
        address: the scheduler's address; None starts a LocalCluster of ``jobs``
            single-threaded worker processes on the loopback interface (and stops it after).
        jobs: workers of the local cluster (ignored with an address: the cluster's
            worker threads are counted instead).

    Raises:
        BatchError: the extra is not installed, or the scheduler cannot be reached.
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise BatchError(f"--engine dask needs the dask extra: pip install '{DASK_REQUIREMENT}'") from None
    cluster = None
    try:
        if address is None:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as err:
        if cluster is not None:
            cluster.close()
        where = f"--scheduler {address}" if address else "local Dask cluster"
        raise BatchError(f"{where}: cannot connect ({' '.join(str(err).split()) or type(err).__name__})") from None
    try:
        workers = sum(client.nthreads().values())
        if workers < 1:
            raise BatchError(f"--scheduler {address}: the cluster has no workers")
        yield client.get_executor(), workers
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class _Progress(ProgressBar):
    """Finished flights against all (the last is always drawn)."""

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.perf_counter() - self.wall0
        eta = elapsed / done * (total - done) if done else math.nan
        self.draw(done / total, f"{done}/{total} flights  {elapsed:.0f} s, ~{eta:.0f} s left", force=done == total)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = build_parser().parse_args(argv)
    if args.scheduler is not None and args.engine != "dask":
        return usage_error(PROG, "--scheduler needs --engine dask")
    try:
        sim = load_sim_scenario(args.scenario)
        out = Path(args.out or f"{sim.name}_batch.csv")
        if problem := unwritable((out, "--out")):
            return usage_error(PROG, problem)
        plan = plan_flight(sim)  # a scenario the planner refuses is bad input, found before any worker starts
    except (ScenarioError, PlannerError) as err:
        return usage_error(PROG, str(err))
    master_seed = sim.seed if args.seed is None else args.seed
    specs = draw_runs(sim, args.runs, master_seed, args.vary)
    jobs = min(args.jobs or os.cpu_count() or 1, len(specs))
    if not compiled_on_disk():  # once, here, rather than in every worker at the same time (they load the cache)
        with CompileProgress("the flight loop", BUILD_TIME_S, PROG):
            prepare_engine(sim, plan)
    engine = process_pool(jobs) if args.engine == "pool" else dask_executor(args.scheduler, jobs)
    progress = _Progress(sys.stderr) if sys.stderr.isatty() else None
    try:
        with engine as (executor, workers):
            result = run_batch(sim, specs, executor, workers, args.vary, master_seed, on_done=progress,
                               photos=args.camera)
    except BatchError as err:
        return usage_error(PROG, str(err))
    except KeyboardInterrupt:
        result = None
    if progress is not None:
        progress.clear()
    if result is None:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    try:
        result.write_csv(out)
    except OSError as err:
        return usage_error(PROG, f"--out {out}: cannot write ({err.strerror or err})")
    stdout = Stdout()
    stdout.print(result.table())
    stdout.print(f"per-run results: {out}")
    failed = [r for r in result.runs if not r.succeeded]
    if failed:
        first = failed[0]
        print(f"{PROG}: {len(failed)} of {len(result.runs)} runs failed; first: run {first.spec.index} "
              f"(seed {first.spec.seed}): {first.status}: {first.message}", file=sys.stderr)
    return stdout.status(1 if failed else 0)


if __name__ == "__main__":
    from planner.cli_support import survive_closed_stderr

    survive_closed_stderr()
    sys.exit(main())
