"""``python -m sim.compiled [--quiet]``: compile the flight loop into numba's disk cache
(about 30 s the first time after installing or changing a kernel; nothing to do after),
so that the next flights start at once.

``python -m sim.run`` does the same before its first flight. The kernels' types do not
depend on the scenario: a built-in two-target hop is flown for 1.5 s, through the
alignment, which compiles every kernel the flight loop calls.

Exit codes: 0 built (or already built), 1 the build failed (the error on stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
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
    from sim.navigation.plan import plan_flight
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
    from core.jit import CompileProgress
    from sim.compiled import BUILD_TIME_S, compiled_on_disk

    if compiled_on_disk():
        if not args.quiet:
            print("python -m sim.compiled: the flight loop is compiled (numba's disk cache)")
        return 0
    try:
        with contextlib.nullcontext() if args.quiet else CompileProgress("the flight loop", BUILD_TIME_S,
                                                                         "python -m sim.compiled", sys.stdout):
            build()
    except Exception as err:  # a failed build leaves the loop to compile at its first flight
        print(f"python -m sim.compiled: the build failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
