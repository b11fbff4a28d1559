"""``python -m sim.run SCENARIO.yaml``: plan the cruise, fly it, record it with rerun.

Usage::

    python -m sim.run SCENARIO.yaml [--out FILE.rrd] [--summary FILE.json] [--seed N]
                      [--planner NAME] [--truth] [--spawn]

Prints one line about the flight, a progress bar on stderr while flying (when stderr is
a terminal), then the summary table. The recording goes to ``--out``, else the
scenario's ``recording.path``, else ``<scenario name>.rrd`` in the current directory;
``--summary`` writes the summary as JSON.

The first flight after installing compiles the flight loop with numba (about 30 s here,
then cached on disk) and says so on one line, with what it is compiling and how far it
has come; ``python -m sim.compiled`` does it up front.

Exit codes: 0 mission completed; 1 mission failed (crashed, diverged, timeout, a target
missed); 2 bad input or usage, or a mission that cannot be flown (estimated mission time
over ``sim.navigation.mission.MAX_MISSION_TIME_S``: targets hundreds of km apart), refused before
the flight (one line on stderr, no traceback, no recording); 130 / 143 interrupted
by Ctrl-C / SIGTERM (128 + the signal's number, the shell's convention), with the
recording complete and the summary written.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from planner.cli_support import OneLineParser, writable_problem
from planner.problem import PlannerError
from planner.scenario import ALGORITHM_NAMES, ScenarioError
from core.jit import CompileProgress
from sim.compiled import BUILD_TIME_S, compiled_on_disk
from sim.flight import FlightOptions, check_flyable, exit_code, fly, prepare_engine
from sim.navigation.mission import Status
from sim.navigation.plan import plan_flight
from sim.recorder import FlightRecorder
from sim.scenario import load_sim_scenario

PROG = "python -m sim.run"
EXIT_USAGE = 2
EXIT_SIGINT = 128 + int(signal.SIGINT)
EXIT_SIGTERM = 128 + int(signal.SIGTERM)
# The progress bar redraws at most this often, s of wall time.
_PROGRESS_REDRAW_S = 0.2
_BAR_WIDTH = 30


# The signals that stop a flight (noted by a handler, acted on at the flight's next step).
_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _signal_name(signum: int) -> str:
    return "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C (SIGINT)"


class Terminated(SystemExit):
    """Raised by the SIGTERM handler, so that ``finally`` blocks close the recording."""

    def __init__(self) -> None:
        super().__init__(EXIT_SIGTERM)

    def __str__(self) -> str:
        return "SIGTERM"


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description="Plan a UAV reconnaissance cruise, fly it in MuJoCo, record it with rerun.")
    parser.add_argument("scenario", help="scenario YAML file, or a mission file (.plan, .waypoints, .geojson, .kml, .csv)")
    parser.add_argument("--out", metavar="FILE.rrd", help="recording (default: the scenario's recording.path, "
                        "else <scenario name>.rrd in the current directory)")
    parser.add_argument("--summary", metavar="FILE.json", help="write the summary as JSON")
    parser.add_argument("--seed", type=_seed, help="seed of the sensor noise and turbulence (default: the scenario's)")
    parser.add_argument("--planner", choices=ALGORITHM_NAMES, help="planner algorithm (default: the scenario's)")
    parser.add_argument("--truth", action="store_true",
                        help="fly the controller on the ground truth instead of the navigation estimate")
    parser.add_argument("--spawn", action="store_true", help="also stream to a rerun viewer (where one can run)")
    return parser


class _Progress:
    """A one-line progress bar on a terminal: simulated time against the estimate."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self._wall0 = time.perf_counter()
        self._last = -1.0
        self._drawn = False

    def __call__(self, sim_time_s: float, estimate_s: float) -> None:
        now = time.perf_counter()
        if now - self._last < _PROGRESS_REDRAW_S:
            return
        self._last = now
        frac = min(sim_time_s / estimate_s, 1.0) if estimate_s > 0 else 0.0
        filled = int(round(frac * _BAR_WIDTH))
        rtf = sim_time_s / max(now - self._wall0, 1e-9)
        self.stream.write(f"\r[{'#' * filled}{'.' * (_BAR_WIDTH - filled)}] {100 * frac:3.0f}%  "
                          f"{sim_time_s:6.1f} / {estimate_s:.0f} s simulated  x{rtf:.1f} real time ")
        self.stream.flush()
        self._drawn = True

    def clear(self) -> None:
        if self._drawn:
            self.stream.write("\r" + " " * (_BAR_WIDTH + 60) + "\r")
            self.stream.flush()


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    try:
        return _run(build_parser().parse_args(argv))
    except KeyboardInterrupt:  # before or after the flight (fly() handles it during)
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_SIGINT


def _run(args: argparse.Namespace) -> int:
    try:
        sim = load_sim_scenario(args.scenario)
        if args.seed is not None:
            sim = sim.with_seed(args.seed)
        plan = plan_flight(sim, args.planner)
    except (ScenarioError, PlannerError) as err:
        return _error(str(err))
    for note in sim.scenario.notes:
        print(f"{PROG}: note: {note}", file=sys.stderr)
    problem = check_flyable(sim, plan, FlightOptions(truth=args.truth))
    if problem is not None:
        return _error(f"{args.scenario}: {problem}")
    out = Path(args.out or sim.recording.path or f"{sim.name}.rrd")
    summary_path = Path(args.summary) if args.summary else None
    for path, what in ((out, "--out"), (summary_path, "--summary")):
        problem = writable_problem(path, what) if path is not None else None
        if problem:
            return _error(problem)

    received: list[int] = []

    def on_sigterm(signum, frame) -> None:
        received.append(signum)
        raise Terminated()

    previous = previous_sigint = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, on_sigterm)
        previous_sigint = signal.getsignal(signal.SIGINT)
    recorder = None
    progress = _Progress(sys.stderr) if sys.stderr.isatty() else None
    try:
        try:
            recorder = FlightRecorder(out, spawn=args.spawn, recording_name=f"{sim.name} (seed {sim.seed})")
        except (OSError, RuntimeError) as err:
            return _error(f"--out {out}: cannot write ({err})")
        if recorder.spawn_error:
            print(f"{PROG}: warning: no viewer ({recorder.spawn_error}); recording to {out} only", file=sys.stderr)
        if not compiled_on_disk():
            with CompileProgress("the flight loop", BUILD_TIME_S, PROG):
                prepare_engine(sim, plan)
        if previous is not None:
            # From here on a signal is noted and the flight stops at its next step, so
            # that no write to the recording is cut short (and the summary counts what
            # the file holds).
            for sig in _STOP_SIGNALS:
                signal.signal(sig, lambda signum, frame: received.append(signum))
        mode = "on ground truth" if args.truth else "on the navigation estimate"
        print(f"{PROG}: {sim.name}: {len(sim.scenario.targets)} targets, {plan.algorithm} "
              f"({plan.endpoints}{' from home' if plan.from_home else ''}), planned {plan.planned_length_m:.0f} m, "
              f"flying {mode}, seed {sim.seed}; recording to {out}", flush=True)
        summary = fly(sim, plan, FlightOptions(truth=args.truth), log=recorder, progress=progress,
                      stop=lambda: _signal_name(received[0]) if received else None)
    finally:
        if progress is not None:
            progress.clear()
        if previous is not None:
            # A second signal while the file is being finished is noted, not raised.
            for sig in _STOP_SIGNALS:
                signal.signal(sig, lambda signum, frame: received.append(signum))
        try:
            if recorder is not None:
                recorder.close()
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
                signal.signal(signal.SIGINT, previous_sigint)

    summary = replace(summary, recording=str(out), pose_samples=recorder.samples)
    print(summary.table())
    if summary_path is not None:
        summary_path.write_text(json.dumps(summary.to_json(), indent=2) + "\n", encoding="utf-8")
    if summary.status is Status.INTERRUPTED:
        print(f"{PROG}: {summary.message}", file=sys.stderr)
        return EXIT_SIGTERM if received and received[0] == signal.SIGTERM else EXIT_SIGINT
    if not summary.status.succeeded:
        print(f"{PROG}: mission failed: {summary.status}: {summary.message}", file=sys.stderr)
    return exit_code(summary.status)


if __name__ == "__main__":
    sys.exit(main())
