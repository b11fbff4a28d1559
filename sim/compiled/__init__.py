"""The flight loop's per-step work, compiled with numba.

The readable Python classes (``sim.sensors``, ``sim.estimator``, ``controllers``) are the
model; this package runs the same computations at the IMU and physics rates without the
interpreter's per-operation cost, and its tests hold it to those classes.
"""


def compiled_on_disk() -> bool:
    """Whether the compiled flight loop is in numba's disk cache (else the next compiled
    flight compiles it first: 30-40 s, once per installation; ``python -m sim.compiled`` builds it)."""
    from core.jit import cached_on_disk
    from sim.compiled.loop import run

    return cached_on_disk(run)
