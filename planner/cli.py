"""``python -m planner SCENARIO.yaml``: plan a scenario's cruise with every algorithm.

Prints a table (or ``--json``) of each algorithm's order, length in metres, excess over
the optimum where the optimum is known, and compute time. The file is read as
``python -m sim.run`` reads it (:func:`sim.scenario.load_sim_scenario`, which imports
neither mujoco nor rerun), so that a file one refuses the other refuses too; a mission
file (``.plan``, ``.waypoints``, ``.geojson``, ``.kml``, ``.csv``) stands for a scenario of
its targets, and what reading it skipped or interpreted is noted on stderr.
``--export FILE`` (repeatable) writes the flight's mission (:mod:`planner.missionfiles`);
the files are checked writable before any work, written before the table is printed,
and each one written is reported on stderr. Exit codes: 0 success, 2 bad input or usage
(one line on stderr, no traceback, nothing written), 141 (128 + SIGPIPE) when the
reader of stdout went away before the output was written (the exported files are
complete).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import replace

from core.jit import CompileProgress, cached_on_disk
from planner import ALGORITHMS, EXACT_MAX_N
from planner.best import BEST_EXACT_MAX_N
from planner.cli_support import OneLineParser, Stdout, unwritable, usage_error
from planner.missionfiles import WRITE_EXTENSIONS, export_format, export_mission_files
from planner.missionfiles.mission import FIRMWARE_TYPES
from planner.problem import DENSE_LIMIT, Endpoints, PlannerError
from planner.route import Route
from planner.scenario import ALGORITHM_NAMES, PlannerConfig, Scenario, ScenarioError
from sim.scenario import load_sim_scenario  # the one validation of every section

PROG = "python -m planner"
# numba's first compilation of the sparse path (planner.sparse), once after installing, s:
# measured 14.3 s by CompileProgress (load 5) and about 22 s (load 7, the first run on
# 100,000 targets 27.9 s against 6.2 s for the next).
SPARSE_BUILD_TIME_S = 20.0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description="Plan a UAV cruise order over a scenario's targets.")
    parser.add_argument("scenario",
                        help="scenario YAML file, or a mission file (.plan, .waypoints, .geojson, .kml, .csv)")
    parser.add_argument(
        "-a", "--algorithm", action="append", choices=ALGORITHM_NAMES, dest="algorithms",
        help="algorithm to run (repeatable); default: all, exact only up to "
        f"{EXACT_MAX_N} targets",
    )
    parser.add_argument(
        "--endpoints", choices=[e.value for e in Endpoints],
        help="free path, fixed start or closed tour (default: the scenario's planner.endpoints)",
    )
    parser.add_argument("--start", help="start target name for fixed_start and closed")
    parser.add_argument(
        "--geodesy", choices=("pyproj", "paper-eq1"), default="pyproj",
        help="geodetic-to-Cartesian transformation: pyproj (correct, default) or the "
        "paper's equation (1) as printed",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of best's local search (default 0)")
    parser.add_argument("--time-limit", type=float, metavar="S", dest="time_limit_s",
                        help="wall-clock cap of best in seconds (default: 1.8 ms per target, 0.5 s to 30 s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--export", action="append", metavar="FILE", default=[],
                        help="write the flight's mission (repeatable; .plan, .waypoints, .geojson or .kml)")
    parser.add_argument("--firmware", choices=tuple(FIRMWARE_TYPES), default="px4",
                        help="the autopilot an exported .plan is for (its firmwareType; default px4)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if problem := _export_problem(args.export):
        return usage_error(PROG, problem)
    try:
        sim = load_sim_scenario(args.scenario)
        scenario = sim.scenario
        endpoints, start = _endpoints(args, scenario)
        with compiling(len(scenario.targets)):
            routes = plan_all(scenario, args.algorithms, endpoints, start, args.geodesy, args.seed, args.time_limit_s)
        wrote = _export(args, sim, endpoints, start) if args.export else []
    except (ScenarioError, PlannerError) as err:
        return usage_error(PROG, str(err))
    for line in (*(f"note: {note}" for note in scenario.notes), *wrote):
        print(f"{PROG}: {line}", file=sys.stderr)
    stdout = Stdout()
    if args.json:
        stdout.print(json.dumps(_as_json(scenario, routes, args.geodesy)))
    else:
        stdout.print(_table(scenario, routes, endpoints, args.geodesy))
    return stdout.status(0)


def compiling(n: int) -> AbstractContextManager:
    """A line on stderr while numba compiles the sparse path, when ``n`` targets need it
    and its disk cache has none (as sim.run says so of the flight loop)."""
    from planner import sparse

    if n > DENSE_LIMIT and not all(cached_on_disk(f) for f in (sparse._boruvka, sparse._join)):
        return CompileProgress("the sparse planner", SPARSE_BUILD_TIME_S, PROG)
    return nullcontext()


def _export_problem(paths: list[str]) -> str | None:
    """The first ``--export`` path that cannot be written (no format's extension, or
    :func:`planner.cli_support.unwritable`), as one line; None when all can."""
    for path in paths:
        if export_format(path) is None:
            return f"--export {path}: expected a file ending in {', '.join(WRITE_EXTENSIONS)}"
    return unwritable(*((path, "--export") for path in paths))


def _export(args, sim, endpoints: Endpoints, start: int | None) -> list[str]:
    """Write the ``--export`` files: the mission the flight flies (the first ``-a``
    algorithm, else the scenario's), over ``--endpoints``/``--start`` where given."""
    scenario, given = sim.scenario, sim.endpoints_given
    if args.endpoints is not None or args.start is not None:
        scenario, given = replace(scenario, planner=PlannerConfig(scenario.planner.algorithm, endpoints, start)), True
    return export_mission_files(scenario, args.export, sim.mission, given,
                                algorithm=(args.algorithms or [None])[0], seed=args.seed, firmware=args.firmware)


def _endpoints(args, scenario: Scenario) -> tuple[Endpoints, int | None]:
    endpoints = Endpoints(args.endpoints) if args.endpoints else scenario.planner.endpoints
    names = scenario.targets.names
    if args.start is not None:
        if endpoints is Endpoints.FREE:
            raise PlannerError("--start needs --endpoints fixed_start or closed")
        if args.start not in names:
            raise PlannerError(f"--start: no target named {args.start!r}")
        return endpoints, names.index(args.start)
    return endpoints, None if endpoints is Endpoints.FREE else scenario.planner.start or 0


def plan_all(scenario: Scenario, algorithms: Sequence[str] | None, endpoints: Endpoints, start: int | None,
             geodesy: str = "pyproj", seed: int = 0, time_limit_s: float | None = None) -> dict[str, Route]:
    """Run the chosen algorithms (default: all, exact where n allows) on a scenario.

    They plan over ENU metres for pyproj (distances are those of ECEF: the two frames
    differ by a rotation and a shift), over the paper's equation-(1) ECEF when asked for.
    ``seed`` and ``time_limit_s`` (s; None: best's default budget) go to best's search.
    """
    t = scenario.targets
    points = t.ecef_m("paper-eq1") if geodesy == "paper-eq1" and t.kind == "geodetic" else t.enu_m
    if algorithms is None:
        algorithms = [a for a in ALGORITHM_NAMES if a != "exact" or len(points) <= EXACT_MAX_N]
    routes: dict[str, Route] = {}
    for name in dict.fromkeys(algorithms):
        kwargs = {"seed": seed, "time_limit_s": time_limit_s} if name == "best" else {}
        routes[name] = ALGORITHMS[name](points, endpoints, start, **kwargs)
    return routes


def _optimum(routes: dict[str, Route], n: int) -> float | None:
    if "exact" in routes:
        return routes["exact"].length
    if "best" in routes and n <= BEST_EXACT_MAX_N:
        return routes["best"].length
    return None


def _table(scenario: Scenario, routes: dict[str, Route], endpoints: Endpoints, geodesy: str) -> str:
    t = scenario.targets
    names = t.names
    frame = f"geodetic (CGCS2000, {geodesy})" if t.kind == "geodetic" else "local ENU"
    lines = [f"{scenario.name}: {len(t)} targets, {frame}, endpoints {endpoints.value}"]
    opt = _optimum(routes, len(t))
    header = f"{'algorithm':<14} {'length_m':>12} {'excess_%':>9} {'time_ms':>9}  order"
    lines += [header, "-" * len(header)]
    for name, r in routes.items():
        excess = f"{100.0 * (r.length / opt - 1.0):9.2f}" if opt else f"{'-':>9}"
        order = "-".join(r.named(names)) + (f"-{names[r.order[0]]}" if r.closed else "")
        lines.append(f"{name:<14} {r.length:12.2f} {excess} {1e3 * r.time_s:9.2f}  {order}")
    return "\n".join(lines)


def _as_json(scenario: Scenario, routes: dict[str, Route], geodesy: str) -> dict:
    t = scenario.targets
    out: dict = {"targets": list(t.names)}
    if t.kind == "geodetic":
        ecef = t.ecef_m(geodesy)
        out["points_ecef_m"] = {name: [float(c) for c in ecef[i]] for i, name in enumerate(t.names)}
    out["routes"] = {
        name: {"order": r.named(t.names), "length_m": r.length, "time_s": r.time_s}
        for name, r in routes.items()
    }
    return out
