"""The bottom layer: what every other package shares and none of them owns.

* :mod:`core.yamlfile`: reading YAML input files safely (scenarios, gains files).
* :mod:`core.jit`: numba plumbing (a disk cache keyed on several files, a dispatch-free
  call, a call of a C function by address).
* :mod:`core.pymath`: CPython's semantics of ``max``, ``min``, ``clip`` and ``hypot`` for
  compiled code, and an exact fused multiply-add.
* :mod:`core.rotations`: Hamilton quaternions and rotations, the one implementation
  (compiled functions of scalars, numpy wrappers), and the w x y z / x y z w reordering.

It imports neither mujoco nor rerun nor scipy, and nothing from ``planner``, ``sim`` or
``controllers``.
"""
