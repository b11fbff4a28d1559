"""``python -m planner SCENARIO.yaml``: plan a scenario's cruise with every algorithm.

Prints a table (or ``--json``) of each algorithm's order, length in metres, excess over
the optimum where the optimum is known, and compute time. Exit codes: 0 success,
2 bad input or usage (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from planner import ALGORITHMS, EXACT_MAX_N
from planner.best import BEST_EXACT_MAX_N
from planner.cli_support import OneLineParser, usage_error
from planner.problem import Endpoints, PlannerError
from planner.route import Route
from planner.scenario import ALGORITHM_NAMES, Scenario, ScenarioError, load_scenario

PROG = "python -m planner"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description="Plan a UAV cruise order over a scenario's targets.")
    parser.add_argument("scenario", help="scenario YAML file")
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
                        help="wall-clock cap of best's local search in seconds (default: 2 ms per target, at most 30 s)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        endpoints, start = _endpoints(args, scenario)
        routes, points = plan_all(scenario, args.algorithms, endpoints, start, args.geodesy, args.seed, args.time_limit_s)
    except (ScenarioError, PlannerError) as err:
        return usage_error(PROG, str(err))
    if args.json:
        print(json.dumps(_as_json(scenario, routes, args.geodesy)))
    else:
        print(_table(scenario, routes, endpoints, args.geodesy, points))
    return 0


def _endpoints(args, scenario: Scenario) -> tuple[Endpoints, int | None]:
    endpoints = Endpoints(args.endpoints) if args.endpoints else scenario.planner.endpoints
    names = scenario.targets.names
    if args.start is not None:
        if endpoints is Endpoints.FREE:
            raise PlannerError("--start needs --endpoints fixed_start or closed")
        if args.start not in names:
            raise PlannerError(f"--start: no target named {args.start!r}")
        return endpoints, names.index(args.start)
    if endpoints is Endpoints.FREE:
        return endpoints, None
    return endpoints, scenario.planner.start if scenario.planner.start is not None else 0


def planning_points(scenario: Scenario, geodesy: str = "pyproj") -> np.ndarray:
    """The Cartesian points the planner works on, metres, ``(n, 3)``.

    ENU for pyproj (distances are those of ECEF: the two frames differ by a rotation
    and a shift); the paper's equation-(1) ECEF when asked for.
    """
    if geodesy == "paper-eq1" and scenario.targets.kind == "geodetic":
        return scenario.targets.ecef_m("paper-eq1")
    return scenario.targets.enu_m


def plan_all(
    scenario: Scenario,
    algorithms: Sequence[str] | None,
    endpoints: Endpoints,
    start: int | None,
    geodesy: str = "pyproj",
    seed: int = 0,
    time_limit_s: float | None = None,
) -> tuple[dict[str, Route], np.ndarray]:
    """Run the chosen algorithms (default: all, exact where n allows) on a scenario."""
    points = planning_points(scenario, geodesy)
    n = len(points)
    if algorithms is None:
        algorithms = [a for a in ALGORITHM_NAMES if a != "exact" or n <= EXACT_MAX_N]
    routes: dict[str, Route] = {}
    for name in dict.fromkeys(algorithms):
        kwargs = {"seed": seed, "time_limit_s": time_limit_s} if name == "best" else {}
        routes[name] = ALGORITHMS[name](points, endpoints, start, **kwargs)
    return routes, points


def _optimum(routes: dict[str, Route], n: int) -> float | None:
    if "exact" in routes:
        return routes["exact"].length
    if "best" in routes and n <= BEST_EXACT_MAX_N:
        return routes["best"].length
    return None


def _table(scenario: Scenario, routes: dict[str, Route], endpoints: Endpoints, geodesy: str, points) -> str:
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
