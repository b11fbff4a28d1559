"""``python -m sim.compiled [--quiet]``: build the compiled flight engine into numba's disk
cache (30-40 s the first time after installing or changing a kernel; nothing to do
after), so that the next flights start at once.

``python -m sim.run`` starts this in the background when it finds no compiled engine
(and flies that first flight on the Python engine meanwhile). The kernels' types do not
depend on the scenario: a built-in two-target hop is flown for 1.5 s after the
alignment, which compiles every kernel the flight loop calls.

Exit codes: 0 built (or already built), 1 the build failed (the error on stderr).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

# A hop of two targets 40 m apart: any scenario compiles the same kernels.
_WARM_UP_SCENARIO = """\
name: compile
mission: {cruise_altitude_m: 10}
targets:
  - {name: a, x: 40, y: 0}
  - {name: b, x: 40, y: 30}
"""


def build() -> float:
    """Compile the flight loop's kernels (or load them from numba's cache); the wall
    time it took, s."""
    from sim.flight import prepare_engine
    from sim.plan import plan_flight
    from sim.scenario import load_sim_scenario

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "compile.yaml"
        path.write_text(_WARM_UP_SCENARIO, encoding="utf-8")
        sim = load_sim_scenario(path)
    return prepare_engine(sim, plan_flight(sim))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.compiled", description=__doc__.splitlines()[0])
    parser.add_argument("--quiet", action="store_true", help="print nothing")
    args = parser.parse_args(argv)
    from sim.compiled import compiled_on_disk

    if compiled_on_disk():
        if not args.quiet:
            print("python -m sim.compiled: the compiled flight engine is built (numba's disk cache)")
        return 0
    wall0 = time.perf_counter()
    try:
        build()
    except Exception as err:  # a failed build leaves the engine to compile at its first flight
        print(f"python -m sim.compiled: the build failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"python -m sim.compiled: built the compiled flight engine in {time.perf_counter() - wall0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
