"""Planner time, peak memory and quality against n, beside a strong reference solver.

For n random targets (uniform in a square at constant density, 100 m between
neighbours on average), runs improved_prim and best, each in a fresh process so that
its peak memory can be read, and, where `elkai` is installed (`pip install elkai`; LKH,
research-only licence, never a project dependency), LKH as the reference:

* n <= 2,000: LKH on the open path itself (a zero-distance dummy city joins the ends);
* larger n: LKH's closed tour with its longest edge removed, an open path a little
  longer than LKH's open optimum would be, so the excess shown is a slight flattery.

    python benchmarks/scaling.py [--sizes 16 100 1000 10000 100000] [--lkh-max-n 1000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

import planner

try:  # imported here, so that a child process has it before its baseline reading
    import elkai
except ImportError:
    elkai = None

SPACING_M = 100.0
# An open-path LKH reference needs an (n+1)^2 matrix: fine up to here.
LKH_OPEN_MAX_N = 2000


def points(n: int, seed: int) -> np.ndarray:
    side = SPACING_M * np.sqrt(n)
    return np.random.default_rng(seed).uniform(0.0, side, (n, 2))


def _path_length(p: np.ndarray, order) -> float:
    q = p[np.asarray(order)]
    return float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))


def _measure(algorithm: str, n: int, seed: int) -> tuple[float, float, float]:
    """In the child process: run one algorithm; (length, seconds, peak RSS growth MB)."""
    p = points(n, seed)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    length = _lkh(p) if algorithm == "lkh" else getattr(planner, algorithm)(p).length
    seconds = time.perf_counter() - t0
    return length, seconds, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base) / 1024.0


def _lkh(p: np.ndarray) -> float:
    n = len(p)
    if n <= LKH_OPEN_MAX_N:
        d = np.zeros((n + 1, n + 1))
        d[:n, :n] = np.linalg.norm(p[:, None] - p[None], axis=-1)
        tour = elkai.DistanceMatrix(d.tolist()).solve_tsp(runs=1)
    else:
        names = {str(i): (float(x), float(y)) for i, (x, y) in enumerate(p)}
        tour = [int(c) for c in elkai.Coordinates2D(names).solve_tsp(runs=1)]
    tour = tour[:-1] if tour[0] == tour[-1] else tour
    if n <= LKH_OPEN_MAX_N:
        k = tour.index(n)  # the dummy city joins the ends
        return _path_length(p, tour[k + 1 :] + tour[:k])
    q = p[tour + tour[:1]]
    legs = np.linalg.norm(np.diff(q, axis=0), axis=1)
    return float(legs.sum() - legs.max())


def measure(algorithm: str, n: int, seed: int) -> tuple[float, float, float]:
    """:func:`_measure` in a fresh process, so that its peak memory is its own."""
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(_measure, algorithm, n, seed).result()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 100, 1000, 10_000, 100_000])
    # LKH (runs=1) takes ~5 s at n = 1,000 and ~37 min at 10,000 on this machine.
    parser.add_argument("--lkh-max-n", type=int, default=1000, help="largest n given to LKH")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    have_lkh = elkai is not None
    if not have_lkh:
        print("elkai is not installed: no LKH reference (pip install elkai)")

    header = (f"{'n':>7} {'algorithm':<14} {'time_s':>9} {'peak_MB':>9} {'length_m':>14} "
              f"{'vs_LKH_%':>9}")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        ref = None
        if have_lkh and n <= args.lkh_max_n:
            ref, t, mb = measure("lkh", n, args.seed)
            kind = "open" if n <= LKH_OPEN_MAX_N else "tour-longest"
            print(f"{n:>7} {'lkh (' + kind + ')':<14} {t:9.3f} {mb:9.1f} {ref:14.1f} {'':>9}", flush=True)
        for algorithm in ("improved_prim", "best"):
            length, t, mb = measure(algorithm, n, args.seed)
            vs = f"{100.0 * (length / ref - 1.0):9.2f}" if ref else f"{'-':>9}"
            print(f"{n:>7} {algorithm:<14} {t:9.3f} {mb:9.1f} {length:14.1f} {vs}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
