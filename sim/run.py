"""``python -m sim.run SCENARIO.yaml``: plan the cruise, fly it, record it with rerun.

The scenario may be a mission file (``.plan``, ``.waypoints``, ``.geojson``, ``.kml``,
``.csv``: its targets, every other key at its default); what reading it skipped or
interpreted is noted on stderr before the flight. Prints one line about the flight, a
progress bar on stderr while flying (when stderr is a terminal), then the summary table.
The recording goes to ``--out``, else the scenario's ``recording.path``, else
``<scenario name>.rrd`` in the current directory; ``--summary`` writes the summary as JSON;
``--track FILE.geojson|FILE.kml`` (repeatable, geodetic scenarios) the flown track (true
and estimated, every recorded sample) with the targets in visiting order (:mod:`sim.track`),
after the recording is closed, also when the flight failed or was interrupted.

The first flight after installing compiles the flight loop with numba (about 30 s here,
then cached on disk) and says so on one line, with what it is compiling and how far it
has come; ``python -m sim.compiled`` does it up front.

Exit codes: 0 mission completed; 1 mission failed (crashed, diverged, timeout, a target
missed); 2 bad input or usage, or a mission that cannot be flown (estimated mission time
over ``sim.navigation.mission.MAX_MISSION_TIME_S``: targets hundreds of km apart), refused before
the flight (one line on stderr, no traceback, no recording); 130 / 143 interrupted
by Ctrl-C / SIGTERM (128 + the signal's number, the shell's convention), with the
recording complete and the summary written. Every output file is checked to be writable
before the flight. When the reader of stdout goes away (``| head -1``) the flight goes on
and writes its recording and summary, silently; a completed mission then exits with 141
(128 + SIGPIPE, what the shell reports of a writer killed by it), any other outcome with
its own code.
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

from core.jit import CompileProgress
from planner.cli_support import (EXIT_SIGINT, EXIT_SIGTERM, OneLineParser, ProgressBar, Stdout, integer_in, unwritable,
                                  usage_error)
from planner.problem import PlannerError
from planner.scenario import ALGORITHM_NAMES, ScenarioError
from sim.compiled import BUILD_TIME_S, compiled_on_disk
from sim.flight import FlightOptions, check_flyable, exit_code, fly, prepare_engine
from sim.navigation.mission import Status
from sim.navigation.plan import plan_flight
from sim.recorder import FlightRecorder
from sim.scenario import load_sim_scenario
from sim.track import track_format, write_track

PROG = "python -m sim.run"
# The signals that stop a flight (noted by a handler, acted on at the flight's next step).
_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG,
                           description="Plan a UAV reconnaissance cruise, fly it in MuJoCo, record it with rerun.")
    parser.add_argument("scenario",
                        help="scenario YAML file, or a mission file (.plan, .waypoints, .geojson, .kml, .csv)")
    parser.add_argument("--out", metavar="FILE.rrd", help="recording (default: the scenario's recording.path, "
                        "else <scenario name>.rrd in the current directory)")
    parser.add_argument("--summary", metavar="FILE.json", help="write the summary as JSON")
    parser.add_argument("--track", metavar="FILE.geojson|FILE.kml", action="append", default=[],
                        help="write the flown track and the targets (kind by extension; repeatable; "
                             "geodetic scenarios only)")
    parser.add_argument("--seed", type=integer_in(0, 2**63 - 1),
                        help="seed of the sensor noise and turbulence (default: the scenario's)")
    parser.add_argument("--planner", choices=ALGORITHM_NAMES, help="planner algorithm (default: the scenario's)")
    parser.add_argument("--truth", action="store_true",
                        help="fly the controller on the ground truth instead of the navigation estimate")
    parser.add_argument("--spawn", action="store_true", help="also stream to a rerun viewer (where one can run)")
    return parser


class _Progress(ProgressBar):
    """Simulated time against the estimate."""

    def __call__(self, sim_time_s: float, estimate_s: float) -> None:
        frac = min(sim_time_s / estimate_s, 1.0) if estimate_s > 0 else 0.0
        rtf = sim_time_s / max(time.perf_counter() - self.wall0, 1e-9)
        self.draw(frac, f"{100 * frac:3.0f}%  {sim_time_s:6.1f} / {estimate_s:.0f} s simulated  x{rtf:.1f} real time")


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
        out = Path(args.out or sim.recording.path or f"{sim.name}.rrd")
        if problem := _track_problem(args, sim) or unwritable((out, "--out"), (args.summary, "--summary"),
                                                                *((track, "--track") for track in args.track)):
            return usage_error(PROG, problem)
        plan = plan_flight(sim, args.planner)
    except (ScenarioError, PlannerError) as err:
        return usage_error(PROG, str(err))
    options = FlightOptions(truth=args.truth, photos=True)
    if problem := check_flyable(sim, plan, options):
        return usage_error(PROG, f"{args.scenario}: {problem}")
    for note in sim.scenario.notes:  # what reading a mission file skipped or interpreted
        print(f"{PROG}: note: {note}", file=sys.stderr)

    received: list[int] = []

    def note(signum, frame) -> None:
        received.append(signum)

    def stop() -> str | None:
        return ("SIGTERM" if received[0] == signal.SIGTERM else "Ctrl-C (SIGINT)") if received else None

    def terminate(signum, frame) -> None:  # before the flight: exits, through the finally that closes the recording
        note(signum, frame)
        raise SystemExit(EXIT_SIGTERM)

    on_main = threading.current_thread() is threading.main_thread()  # only there can signals be handled
    previous = {sig: signal.getsignal(sig) for sig in _STOP_SIGNALS} if on_main else {}

    def handle(handlers: dict) -> None:
        for sig, handler in handlers.items() if on_main else ():
            signal.signal(sig, handler)

    handle({signal.SIGTERM: terminate})
    recorder = None
    progress = _Progress(sys.stderr) if sys.stderr.isatty() else None
    stdout = Stdout()
    try:
        try:
            recorder = FlightRecorder(out, spawn=args.spawn, recording_name=f"{sim.name} (seed {sim.seed})")
        except (OSError, RuntimeError) as err:
            return usage_error(PROG, f"--out {out}: cannot write ({err})")
        if recorder.spawn_error:
            print(f"{PROG}: warning: no viewer ({recorder.spawn_error}); recording to {out} only", file=sys.stderr)
        if not compiled_on_disk():
            with CompileProgress("the flight loop", BUILD_TIME_S, PROG):
                prepare_engine(sim, plan)
        # From here on a signal is noted and the flight stops at its next step, so that no
        # write to the recording is cut short (and the summary counts what the file holds).
        handle(dict.fromkeys(_STOP_SIGNALS, note))
        mode = "on ground truth" if args.truth else "on the navigation estimate"
        stdout.print(f"{PROG}: {sim.name}: {len(sim.scenario.targets)} targets, {plan.algorithm} "
                     f"({plan.endpoints}{' from home' if plan.from_home else ''}), planned "
                     f"{plan.planned_length_m:.0f} m, flying {mode}, seed {sim.seed}; recording to {out}")
        summary = fly(sim, plan, options, log=recorder, progress=progress, stop=stop)
    finally:
        if progress is not None:
            progress.clear()
        handle(dict.fromkeys(_STOP_SIGNALS, note))  # a second signal while the file is being finished is noted
        try:
            if recorder is not None:
                recorder.close()
                _write_tracks(args.track, recorder)
        finally:
            handle(previous)

    summary = replace(summary, recording=str(out), pose_samples=recorder.samples)
    if summary.camera_warning is not None:  # no GL here: the flight went on without photos (issue 14)
        print(f"{PROG}: warning: no photos: {summary.camera_warning}", file=sys.stderr)
    if args.summary is not None:
        Path(args.summary).write_text(json.dumps(summary.to_json(), indent=2) + "\n", encoding="utf-8")
    stdout.print(summary.table())
    if summary.status is Status.INTERRUPTED:
        print(f"{PROG}: {summary.message}", file=sys.stderr)
        return EXIT_SIGTERM if received and received[0] == signal.SIGTERM else EXIT_SIGINT
    if not summary.status.succeeded:
        print(f"{PROG}: mission failed: {summary.status}: {summary.message}", file=sys.stderr)
    return stdout.status(exit_code(summary.status))


def _track_problem(args: argparse.Namespace, sim) -> str | None:
    """Why the ``--track`` files cannot be written (before anything is flown), or None."""
    for track in args.track:
        if track_format(track) is None:
            return f"--track {track}: expected a .geojson or .kml file"
    if args.track and sim.scenario.frame is None:
        return (f"--track {args.track[0]}: {args.scenario}: the targets are local x/y metres: a track needs "
                f"a geodetic scenario (targets in lon/lat)")
    return None


def _write_tracks(paths: list[str], recorder: FlightRecorder) -> None:
    """Write the flown track to each ``--track`` file (what was recorded, however the flight ended)."""
    track = recorder.flown_track() if paths else None
    for path in paths if track is not None else ():
        try:
            write_track(path, track)
        except OSError as err:  # checked writable before the flight: the disk filled up, or it went away
            print(f"{PROG}: error: --track {path}: cannot write ({err.strerror or err})", file=sys.stderr)


if __name__ == "__main__":
    from planner.cli_support import survive_closed_stderr

    survive_closed_stderr()
    sys.exit(main())
