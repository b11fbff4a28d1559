"""The flight loop's per-step work, compiled with numba.

The readable Python classes (``sim.sensors``, ``sim.estimator``, ``controllers``) are the
model; this package runs the same computations at the IMU and physics rates without the
interpreter's per-operation cost, and its tests hold it to those classes.
"""
