"""Route quality against the optimum, the paper's Table 5/6 comparison on many instances.

The paper plans 8-13 random targets in nine Chinese cities and compares improved Prim,
the original Prim and the exhaustive optimum by length and error rate
(length / optimum - 1), but does not publish the coordinates. This study draws seeded
random targets (uniform in a square around each city centre, CGCS2000 lon/lat, h = 0),
converts them to ENU with pyproj, and reports for prim, improved_prim, improved_prim refined by local search (what ``best``
does above its exact limit) and best the mean
and median excess over the exact optimum and how often each is optimal.

    python benchmarks/quality_study.py [--instances 40] [--side-m 3000] [--seed 2024]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planner import best, exact, improved_prim, prim
from planner.geodesy import LocalENU
from planner.local_search import refine
from planner.route import planner_algorithm

# Approximate city centres, (lon, lat) in degrees: the paper's nine cities.
CITIES = {
    "Datong": (113.30, 40.08),
    "Nanjing": (118.80, 32.06),
    "Shangqiu": (115.65, 34.41),
    "Shanghai": (121.47, 31.23),
    "Suzhou": (120.58, 31.30),
    "Wuxi": (120.31, 31.49),
    "Xi'an": (108.94, 34.34),
    "Zhengzhou": (113.63, 34.75),
    "Chongqing": (106.55, 29.56),
}
SIZES = range(8, 14)


@planner_algorithm("ip+local_search")
def refined_improved_prim(problem, endpoints, start):
    """Improved Prim plus 2-opt/Or-opt with kicks: what ``best`` does above 16 targets."""
    return refine(problem, improved_prim(problem, endpoints, start).order, endpoints, start)


HEURISTICS = {"prim": prim, "improved_prim": improved_prim, "ip+local_search": refined_improved_prim, "best": best}
# Two lengths within this relative gap are the same route length (float sums).
OPTIMAL_REL = 1e-9


def random_targets(rng: np.random.Generator, centre, n: int, side_m: float) -> np.ndarray:
    """``n`` targets uniform in a ``side_m`` square around ``centre``, as ENU metres (n, 3)."""
    lon0, lat0 = centre
    # Degrees per metre at the centre (spherical, good enough for drawing samples).
    dlat = side_m / 6.371e6 * 180 / np.pi
    dlon = dlat / np.cos(np.radians(lat0))
    lon = lon0 + rng.uniform(-0.5, 0.5, n) * dlon
    lat = lat0 + rng.uniform(-0.5, 0.5, n) * dlat
    return LocalENU(lon0, lat0).to_enu(lon, lat, 0.0)


def run(instances: int, side_m: float, seed: int) -> dict[str, dict[int, np.ndarray]]:
    """Excess over the optimum, percent, per heuristic and size: arrays over instances."""
    rng = np.random.default_rng(seed)
    excess = {name: {n: [] for n in SIZES} for name in HEURISTICS}
    for centre in CITIES.values():
        for n in SIZES:
            for _ in range(instances):
                p = random_targets(rng, centre, n, side_m)
                opt = exact(p).length
                for name, algorithm in HEURISTICS.items():
                    excess[name][n].append(100.0 * (algorithm(p).length / opt - 1.0))
    return {name: {n: np.array(v) for n, v in by_n.items()} for name, by_n in excess.items()}


def table(excess: dict[str, dict[int, np.ndarray]]) -> str:
    header = f"{'n':>4} " + " ".join(f"{name + ' mean/median/opt%':>36}" for name in HEURISTICS)
    lines = [header, "-" * len(header)]

    def cell(x: np.ndarray) -> str:
        optimal = 100.0 * np.mean(x <= 100.0 * OPTIMAL_REL)
        return f"{np.mean(x):9.2f} {np.median(x):9.2f} {optimal:9.1f}%"

    for n in SIZES:
        lines.append(f"{n:>4} " + " ".join(f"{cell(excess[name][n]):>36}" for name in HEURISTICS))
    every = {name: np.concatenate(list(by_n.values())) for name, by_n in excess.items()}
    lines.append(f"{'all':>4} " + " ".join(f"{cell(every[name]):>36}" for name in HEURISTICS))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=40, help="instances per city and size")
    parser.add_argument("--side-m", type=float, default=3000.0, help="side of the square, metres")
    parser.add_argument("--seed", type=int, default=2024)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    excess = run(args.instances, args.side_m, args.seed)
    count = args.instances * len(CITIES) * len(SIZES)
    print(f"{count} instances: {len(CITIES)} cities x n = {SIZES.start}..{SIZES.stop - 1} x "
          f"{args.instances}, targets uniform in a {args.side_m:g} m square, seed {args.seed}")
    print("excess over the exact optimum, percent: mean, median, and share of instances solved optimally")
    print(table(excess))
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
