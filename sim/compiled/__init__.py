"""The flight loop, compiled with numba (:mod:`sim.compiled.loop`).

Every component's per-step algorithm is written once, as numba functions in its own
module (``sim.plant.sensors``, ``sim.estimation.estimator``, ``controllers``, ``sim.navigation.mission``); the loop
here steps them together, with MuJoCo, without returning to the interpreter.
"""

# About how long numba takes to compile the loop the first time after installing, s (a
# shared 2-core machine; said on the line that reports the compilation).
BUILD_TIME_S = 35.0


def compiled_on_disk() -> bool:
    """Whether the compiled flight loop is in numba's disk cache (else the next flight
    compiles it first, once per installation; ``python -m sim.compiled`` builds it)."""
    from core.jit import cached_on_disk
    from sim.compiled.loop import run

    return cached_on_disk(run)
