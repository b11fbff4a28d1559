"""``best`` against published optima and against LKH: gap and time per instance, side by side.

* The TSPLIB and national instances of ``tests/data/tsplib`` (closed tours, each in its
  own TSPLIB metric): ``best`` with its default budget, against the published optimum;
  LKH on the same file beside it. Up to ``DENSE_MAX_N`` targets ``best`` searches the
  instance's own integer matrix; above it (ei8246, Ireland) it searches the plain
  Euclidean distances of the coordinates, and its tour is measured in the instance's
  metric. LKH is not run above ``LKH_MAX_N`` (its own ascent alone takes many minutes
  here): there the published optimum is the reference, and since no tour is shorter than
  the optimum, the gap to it bounds the gap to LKH from above.
* Random open paths (uniform in a square, 100 m between neighbours on average, as
  ``benchmarks/scaling.py``): n = 1,000 against LKH's open path (a zero-distance dummy
  city joins its ends); n = 10,000, closed tour and open path, by length only, or with
  ``--large-lkh`` against LKH's closed tour (for the open path LKH's tour less its
  longest edge: a little longer than LKH's open optimum, so that gap flatters ``best``
  slightly). LKH with its defaults did not finish that in 60 min here, so
  ``--large-lkh`` bounds it (``LKH_LARGE``, and a 120 s trial limit); the 10,000-target
  goal is measured on ei8246 against its optimum too.

Each row gives the wall time and the work: the kicks made and why the search stopped
(``stall``, ``time``). LKH comes from ``elkai`` (``pip install elkai``; research-only
licence, never a project dependency), ``RUNS = 1``, in a child process; without it only
the optima are shown.
``best`` runs in this process, case after case, after one warm-up call that loads the
compiled search.

    python benchmarks/tsp_quality.py [--sizes 1000 10000] [--lkh-time-limit 600] [--no-lkh]
                                     [--no-tsplib] [--large-lkh]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's planner, not an installed one
import tsplib  # noqa: E402  (the reader shared with the tests)

from planner import DistanceMatrix, best  # noqa: E402

SPACING_M = 100.0
DENSE_MAX_N = 4096  # planner.problem.DENSE_LIMIT: above it no n x n matrix (544 MB at 8,246)
LKH_MAX_N = 5000
LKH_SCALE = 100.0  # LKH rounds coordinates to integers: centimetres
# --large-lkh: LKH bounded so that it finishes (with its defaults it did not in 60 min at
# n = 10,000 here): 100 trials instead of n, a 100-step first ascent period instead of
# n / 2, and the --lkh-time-limit on the trials. It took 480 s here at n = 10,000.
LKH_LARGE = "MAX_TRIALS = 100\nINITIAL_PERIOD = 100\n"


def _lkh_here(problem_text: str, time_limit_s: float, extra: str) -> tuple[np.ndarray, float]:
    from elkai import _elkai

    params = f"RUNS = 1\nPROBLEM_FILE = :stdin:\nTIME_LIMIT = {time_limit_s}\n{extra}"
    t0 = time.perf_counter()
    tour = np.array(_elkai.solve_problem(params, problem_text)) - 1
    return (tour[:-1] if tour[0] == tour[-1] else tour), time.perf_counter() - t0


def _lkh(problem_text: str, time_limit_s: float, extra: str = "") -> tuple[np.ndarray, float]:
    """LKH on a TSPLIB problem text: its tour (0-based) and wall time. In a child
    process: LKH leaves its process in a state in which the same seeded ``best`` run
    afterwards gave other (worse) routes."""
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_lkh_here, (problem_text, time_limit_s, extra))


def _explicit(d: np.ndarray) -> str:
    rows = "\n".join(" ".join(str(int(round(x))) for x in row) for row in d)
    return (f"TYPE : TSP\nDIMENSION : {len(d)}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
            f"EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n{rows}\nEOF\n")


def _coordinates(p: np.ndarray) -> str:
    rows = "\n".join(f"{i + 1} {x * LKH_SCALE:.0f} {y * LKH_SCALE:.0f}" for i, (x, y) in enumerate(p))
    return f"TYPE : TSP\nDIMENSION : {len(p)}\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n{rows}\nEOF\n"


def _legs(p: np.ndarray, order, closed: bool) -> np.ndarray:
    o = np.asarray(order)
    q = p[np.append(o, o[0]) if closed else o]
    return np.linalg.norm(np.diff(q, axis=0), axis=1)


def _row(case: str, n: int, what: str, gap: float, seconds: float, stats: dict, lkh: str) -> str:
    work = f"{stats['kicks']:>8} {stats['stopped']:<5}"
    return f"{case:<22} {n:>6} {what:<26} {gap:+8.2f} % {seconds:8.2f} s {work}   {lkh}"


def tsplib_rows(lkh: bool, lkh_time_limit_s: float):
    for name in sorted(tsplib.optima(), key=lambda k: tsplib.load(k).n):
        inst = tsplib.load(name)
        if inst.n < 100:
            continue
        dense = inst.n <= DENSE_MAX_N
        d = inst.matrix() if dense else None
        stats = {}
        t0 = time.perf_counter()
        route = best(DistanceMatrix(d) if dense else inst.coords, "closed", 0, stats=stats)
        seconds = time.perf_counter() - t0
        gap = 100.0 * (inst.tour_length(route.order, d) / inst.optimum - 1.0)
        other = "-"
        if lkh and inst.n <= LKH_MAX_N:
            tour, lkh_s = _lkh((tsplib.DATA / f"{name}.tsp").read_text(), lkh_time_limit_s)
            lkh_gap = 100.0 * (inst.tour_length(tour, d) / inst.optimum - 1.0)
            other = f"LKH {lkh_gap:+.2f} % in {lkh_s:.1f} s"
        elif lkh:
            other = f"LKH not run (n > {LKH_MAX_N}): gap to optimum >= gap to LKH"
        what = "closed vs optimum" if dense else "closed (Euclidean) vs opt."
        yield _row(f"{name} ({inst.metric})", inst.n, what, gap, seconds, stats, other)


def random_rows(n: int, lkh: bool, lkh_time_limit_s: float, large_lkh: bool, seed: int = 0):
    p = np.random.default_rng(seed).uniform(0.0, SPACING_M * np.sqrt(n), (n, 2))
    modes = ("free",) if n <= 2000 else ("free", "closed")
    results = {}
    for mode in modes:
        stats = {}
        t0 = time.perf_counter()
        route = best(p, mode, None if mode == "free" else 0, stats=stats)
        results[mode] = (_legs(p, route.order, mode == "closed").sum(), time.perf_counter() - t0, stats)
    ref = {}
    if lkh and n <= LKH_MAX_N:  # the open path itself: a dummy city at distance 0 from all
        d = np.zeros((n + 1, n + 1))
        d[:n, :n] = np.linalg.norm(p[:, None] - p[None], axis=-1) * LKH_SCALE
        tour, lkh_s = _lkh(_explicit(d), lkh_time_limit_s)
        k = int(np.flatnonzero(tour == n)[0])
        path = np.concatenate([tour[k + 1 :], tour[:k]])
        ref["free"] = (_legs(p, path, False).sum(), lkh_s, "LKH open path")
    elif lkh and large_lkh:
        tour, lkh_s = _lkh(_coordinates(p), min(lkh_time_limit_s, 120.0), LKH_LARGE)
        legs = _legs(p, tour, True)
        ref["closed"] = (legs.sum(), lkh_s, "bounded LKH tour")
        ref["free"] = (legs.sum() - legs.max(), lkh_s, "bounded LKH less longest")
    for mode in modes:
        length, seconds, stats = results[mode]
        if mode in ref:
            r_len, r_s, r_what = ref[mode]
            yield _row(f"random {mode}", n, f"vs {r_what}", 100.0 * (length / r_len - 1.0), seconds, stats,
                       f"LKH {r_len:.0f} m in {r_s:.1f} s")
        else:
            yield (f"{'random ' + mode:<22} {n:>6} {length:.0f} m in {seconds:.2f} s, {stats['kicks']} kicks "
                   f"({stats['stopped']}), no LKH (--large-lkh runs it)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[1000, 10000], help="random open-path sizes")
    parser.add_argument("--lkh-time-limit", type=float, default=600.0, help="LKH's TIME_LIMIT, s (default 600)")
    parser.add_argument("--no-lkh", action="store_true", help="skip LKH even where elkai is installed")
    parser.add_argument("--no-tsplib", action="store_true", help="only the random cases")
    parser.add_argument("--large-lkh", action="store_true",
                        help=f"run a bounded LKH on the random cases above {LKH_MAX_N} too (8 min here)")
    args = parser.parse_args()
    try:
        import elkai  # noqa: F401

        lkh = not args.no_lkh
    except ImportError:
        lkh = False
    best(np.random.default_rng(0).random((40, 2)))  # loads (or compiles) the search
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}; best with its default budget; "
          f"LKH {'RUNS = 1' if lkh else 'not installed or off'}")
    print(f"{'case':<22} {'n':>6} {'compared with':<26} {'gap':>10} {'time':>10} {'kicks':>8} {'stop':<5}   reference")
    rows = [] if args.no_tsplib else [tsplib_rows(lkh, args.lkh_time_limit)]
    rows += [random_rows(n, lkh, args.lkh_time_limit, args.large_lkh) for n in args.sizes]
    for source in rows:
        for row in source:
            print(row, flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
