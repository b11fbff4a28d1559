"""State estimation: the navigation estimator and its two filters.

:mod:`sim.estimation.attitude_filter` (Mahony, GPS tilt aiding),
:mod:`sim.estimation.position_filter` (the Kalman filter with its GPS replay) and
:mod:`sim.estimation.estimator` (the alignment, the published estimate).

Here, what they share: :class:`RecordHolder`, the base of their classes,
:func:`check_config` (their configurations' validation), and the ring
buffers of the filters' histories (:func:`ring_capacity`, :func:`ring_append`,
:func:`ring_pop`, :func:`ring_slot`). A ring is an array of entries of its own, not a
field of the filter's record, so that the record's type (and the compiled code) does not
depend on the rates and horizons; it is sized at construction, and one that would
overflow raises :class:`BufferOverflowError`, never drops silently.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from core.jit import njit_cached

# Margin on the steps a ring's horizon spans (clock rounding, uneven sensor periods).
CAPACITY_MARGIN = 1.25


class BufferOverflowError(RuntimeError):
    """A filter's ring buffer is full (its ``max_rate_hz`` was too low for the sensor rates)."""


class RecordHolder:
    """Base of the classes that hold their state in :attr:`record`, a 1-element recarray of
    the class's ``dtype`` (``_r``: its element, which the compiled functions take).

    Each field of the record reads as an attribute of the same name: arrays and nested
    records as copies, scalars as Python numbers: the record is the state, and the
    compiled functions write it.
    """

    dtype: np.dtype

    def __init__(self) -> None:
        self.record = np.zeros(1, self.dtype).view(np.recarray)
        self._r = self.record[0]

    def __getattr__(self, name: str) -> Any:
        if name in type(self).dtype.names:
            value = self._r[name]
            return value.copy() if isinstance(value, (np.ndarray, np.void)) else value.item()
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


def check_config(config: Any, positive: Collection[str] | None = None) -> None:
    """Every field of a filter's configuration (a dataclass of floats) must be a finite
    number, > 0 if named in ``positive`` (all of them when None), else >= 0."""
    for name in config.__dataclass_fields__:
        value, strict = getattr(config, name), positive is None or name in positive
        if not (math.isfinite(value) and (value > 0.0 if strict else value >= 0.0)):
            raise ValueError(f"{type(config).__name__}.{name} must be a finite number {'>' if strict else '>='} 0, "
                             f"got {value!r}")


def vec3(v: ArrayLike) -> tuple[float, float, float]:
    """A 3-vector as three floats (the compiled functions take vectors as floats)."""
    a = np.asarray(v, dtype=float)
    return float(a[0]), float(a[1]), float(a[2])


# -- the rings: an array of entries, and in the filter's record its capacity, the slot of
# the oldest entry (head) and the number of entries (count) ------------------------------


def ring_capacity(horizon_s: float, max_rate_hz: float) -> int:
    """The steps of at most ``max_rate_hz`` (Hz) that ``horizon_s`` (s) spans, with margin."""
    if not (math.isfinite(max_rate_hz) and max_rate_hz > 0.0):
        raise ValueError(f"max_rate_hz must be a finite number > 0, got {max_rate_hz!r}")
    return math.ceil(horizon_s * max_rate_hz * CAPACITY_MARGIN) + 2


@njit_cached(error_model="numpy")
def ring_slot(ring, i):
    """The slot of the ring's ``i``-th entry, oldest first (``ring``: the record holding
    ``capacity``, ``head`` and ``count``)."""
    return (ring.head + i) % ring.capacity


@njit_cached(error_model="numpy")
def ring_append(ring):
    """Count one more entry in at the ring's end and return its slot; -1 when the ring is
    full (the caller raises :class:`BufferOverflowError`: numba raises constant messages
    only, and each ring names itself)."""
    n = ring.count
    if n == ring.capacity:
        return -1
    ring.count = n + 1
    return (ring.head + n) % ring.capacity


@njit_cached(error_model="numpy")
def ring_pop(ring):
    """Forget the ring's oldest entry."""
    ring.head = (ring.head + 1) % ring.capacity
    ring.count -= 1
