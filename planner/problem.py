"""The planning problem: points or a symmetric distance matrix, and the endpoint mode.

Every algorithm in :mod:`planner` takes either an ``(n, d)`` array of points (Euclidean
distances are used) or a :class:`DistanceMatrix`, and normalises it through
:func:`as_problem`. Points allow the sparse, sub-quadratic code paths for large ``n``;
a matrix is always dense.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

# Above this many points a dense n x n float64 matrix (8 n^2 bytes: 128 MB at 4,096)
# is not built implicitly; the sparse code paths are used instead.
DENSE_LIMIT = 4096


class Endpoints(enum.StrEnum):
    """Which ends of the route are fixed.

    FREE: an open path with both ends free (the paper's cruise path, n - 1 edges).
    FIXED_START: an open path that begins at a given vertex (the take-off point).
    CLOSED: a tour that returns to its start (n edges).
    """

    FREE = "free"
    FIXED_START = "fixed_start"
    CLOSED = "closed"


class PlannerError(ValueError):
    """A planning request that cannot be served (bad input, a size above a limit)."""


@dataclass(frozen=True)
class DistanceMatrix:
    """A validated symmetric distance matrix: finite, non-negative, zero diagonal.

    Attributes:
        values: ``(n, n)`` float64 array (metres in this project, any unit in general).
    """

    values: NDArray

    def __post_init__(self) -> None:
        d = np.array(self.values, dtype=float)
        if d.ndim != 2 or d.shape[0] != d.shape[1]:
            raise PlannerError(f"distance matrix must be square, got shape {d.shape}")
        if not np.all(np.isfinite(d)):
            raise PlannerError("distance matrix has non-finite entries")
        if np.any(d < 0):
            raise PlannerError("distance matrix has negative entries")
        if np.any(np.diag(d) != 0):
            raise PlannerError("distance matrix must have a zero diagonal")
        if not np.array_equal(d, d.T):
            raise PlannerError("distance matrix must be symmetric")
        d.setflags(write=False)
        object.__setattr__(self, "values", d)


@dataclass(frozen=True, eq=False)
class Problem:
    """A normalised instance: ``n`` vertices with points, a matrix, or both.

    Use :func:`as_problem` to build one. Distances are Euclidean between ``points`` when
    no matrix was given.
    """

    n: int
    points: NDArray | None
    _matrix: NDArray | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def has_matrix(self) -> bool:
        return self._matrix is not None

    def matrix(self) -> NDArray:
        """The dense ``(n, n)`` distance matrix (built once for point input)."""
        if self._matrix is not None:
            return self._matrix
        if "matrix" not in self._cache:
            p = self.points
            m = np.empty((self.n, self.n))
            # Row blocks bound the (rows, n, d) difference temporary to ~32 MB; each entry
            # is computed exactly as dist_many computes it, so the two agree bit for bit.
            rows = max(1, (1 << 22) // (self.n * p.shape[1]))
            for lo in range(0, self.n, rows):
                diff = p[lo : lo + rows, None, :] - p[None, :, :]
                m[lo : lo + rows] = _norm(diff)
            m.setflags(write=False)
            self._cache["matrix"] = m
        return self._cache["matrix"]

    def dense_is_cheap(self) -> bool:
        """Whether a dense matrix exists or may be built without surprising memory use."""
        return self._matrix is not None or self.n <= DENSE_LIMIT

    def dist(self, i: int, j: int) -> float:
        """Distance between vertices ``i`` and ``j``."""
        if self._matrix is not None or "matrix" in self._cache:
            return float(self.matrix()[i, j])
        return float(_norm(self.points[i] - self.points[j]))

    def dist_many(self, i: NDArray, j: NDArray) -> NDArray:
        """Vectorised distances between paired vertex index arrays ``i`` and ``j``."""
        if self._matrix is not None or "matrix" in self._cache:
            return self.matrix()[i, j]
        return _norm(self.points[i] - self.points[j])

    def path_length(self, order: ArrayLike, closed: bool = False) -> float:
        """Length of the path visiting ``order``; with ``closed`` the return edge too."""
        o = np.asarray(order, dtype=np.intp)
        if len(o) < 2:
            return 0.0
        a, b = o[:-1], o[1:]
        if closed:
            a, b = np.append(a, o[-1]), np.append(b, o[0])
        return float(np.sum(self.dist_many(a, b)))

    def neighbours(self, k: int) -> NDArray:
        """The ``k`` nearest other vertices of each vertex, ``(n, min(k, n-1))`` int array.

        Sorted by distance, ties by vertex index.
        """
        k = min(k, self.n - 1)
        key = ("neighbours", k)
        if key not in self._cache:
            if self.points is not None and not self.dense_is_cheap():
                _, idx = cKDTree(self.points).query(self.points, k=k + 1)
                nb = _drop_self(idx, k)
            else:
                m = self.matrix()
                # lexsort by (distance, index): stable argsort on distance keeps index order.
                idx = np.argsort(m, axis=1, kind="stable")[:, : k + 1]
                nb = _drop_self(idx, k)
            self._cache[key] = nb
        return self._cache[key]


def _norm(diff: NDArray) -> NDArray:
    """Euclidean norm over the last axis, summed in a fixed order.

    Every distance in the package goes through here, so the dense matrix and the sparse
    code paths agree bit for bit and break exact ties the same way (einsum and BLAS may
    sum in an order that depends on the array's shape).
    """
    sq = diff[..., 0] * diff[..., 0]
    for k in range(1, diff.shape[-1]):
        sq = sq + diff[..., k] * diff[..., k]
    return np.sqrt(sq)


def _drop_self(idx: NDArray, k: int) -> NDArray:
    n = idx.shape[0]
    own = idx == np.arange(n)[:, None]
    # Each row holds itself once, unless coincident points pushed it past column k.
    has_self = own.any(axis=1)
    out = np.empty((n, k), dtype=np.intp)
    out[has_self] = idx[has_self][~own[has_self]].reshape(-1, k)
    out[~has_self] = idx[~has_self][:, :k]
    return out


def as_problem(problem: ArrayLike | DistanceMatrix | Problem) -> Problem:
    """Normalise points (``(n, d)`` array) or a :class:`DistanceMatrix` into a :class:`Problem`.

    Raises:
        PlannerError: fewer than 2 vertices, non-finite coordinates, a bad shape.
    """
    if isinstance(problem, Problem):
        return problem
    if isinstance(problem, DistanceMatrix):
        n = problem.values.shape[0]
        if n < 2:
            raise PlannerError(f"need at least 2 vertices, got {n}")
        return Problem(n=n, points=None, _matrix=problem.values)
    p = np.array(problem, dtype=float)
    if p.ndim != 2 or p.shape[1] < 1:
        raise PlannerError(
            f"points must be an (n, d) array, got shape {p.shape}; "
            "wrap a distance matrix in planner.DistanceMatrix"
        )
    if p.shape[0] < 2:
        raise PlannerError(f"need at least 2 vertices, got {p.shape[0]}")
    if not np.all(np.isfinite(p)):
        raise PlannerError("points have non-finite coordinates")
    p.setflags(write=False)
    return Problem(n=p.shape[0], points=p)


def prepare(
    problem: ArrayLike | DistanceMatrix | Problem, endpoints: Endpoints | str, start: int | None
) -> tuple[Problem, Endpoints, int | None]:
    """The common preamble of every algorithm: normalise the instance, the mode and the start.

    Raises:
        PlannerError: as :func:`as_problem` and :func:`check_start`.
    """
    p = as_problem(problem)
    mode = Endpoints(endpoints)
    return p, mode, check_start(p, mode, start)


def check_start(problem: Problem, endpoints: Endpoints, start: int | None) -> int | None:
    """Validate ``start`` for the endpoint mode; FIXED_START and CLOSED default to vertex 0."""
    endpoints = Endpoints(endpoints)
    if endpoints is Endpoints.FREE:
        if start is not None:
            raise PlannerError("a start vertex needs endpoints 'fixed_start' or 'closed'")
        return None
    s = 0 if start is None else int(start)
    if not 0 <= s < problem.n:
        raise PlannerError(f"start vertex {s} out of range 0..{problem.n - 1}")
    return s
