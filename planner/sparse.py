"""Sub-quadratic improved Prim for large point sets: a Delaunay MST and k-d-tree joins.

The dense code builds the ``n x n`` matrix (8 n^2 bytes). For point input this module
computes the same two things without it:

* :func:`euclidean_mst`: steps 1-2. The Euclidean MST is a subgraph of the Delaunay
  graph in any dimension, so Kruskal over the O(n) Delaunay edges, sorted by the strict
  key ``(w, i, j)`` of :mod:`planner.mst`, returns the unique tree the dense Prim grows.
* :func:`join_kdtree`: steps 4-5. Repeatedly the lightest admissible edge among the
  path ends, found from nearest-neighbour queries instead of sorting all ``|L|^2`` pairs.

Both compare weights computed by :meth:`Problem.dist_many`, the same floating-point
formula as the dense matrix, so ties and near-ties resolve exactly as in the dense code:
``trace_improved_prim(points, method="sparse")`` gives the dense route. One visible
difference: its ``mst`` lists the tree edges in key order (Kruskal's), not Prim's.

Limitations (documented, not hidden):

* Qhull decides degenerate cases (cocircular points, near-flat sets) in floating point.
  An MST edge always has an empty closed diametral ball, so it is in every Delaunay
  triangulation and Qhull's choices between cocircular diagonals do not matter. What
  could matter is a configuration decided by rounding: points that are distinct but
  closer than about 1e-12 of the set's extent, or sets flat to within that tolerance
  (projected onto their affine hull). There the graph may, in principle, miss a tree
  edge of the dense version. Exact duplicates are handled exactly. Points Qhull leaves
  out (near-duplicates) are joined to all points, exact again, unless that exceeds
  ``_DROPPED_ALL_PAIRS_BUDGET`` edges: then only to their 64 nearest neighbours.
* The Delaunay graph grows quickly with the dimension; intended for d <= 3.
* The join costs about ``c^2`` for ``c`` copies of one point among the path ends (each
  copy asks the k-d tree for more than ``c`` neighbours to see past the zero distances):
  fine for a few copies, slow for thousands.
"""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial import Delaunay, QhullError, cKDTree

from planner.improved_prim import UnionFind
from planner.mst import Edge, PrimTree
from planner.problem import PlannerError, Problem

# Up to this many distinct points every pair is a candidate edge: exact, and it keeps
# Qhull away from the tiny sets it refuses (fewer than d + 2 points).
_ALL_PAIRS_MAX = 16
# Points Qhull leaves out of the triangulation (near-duplicates) are joined to every
# other point while that stays under this many extra edges, else to their k nearest.
_DROPPED_ALL_PAIRS_BUDGET = 4_000_000
# Bound on the relative difference between cKDTree's distances and dist_many's. Both
# are a sum of d squares and a square root (a few ulps apart, measured 3e-16 at d = 5);
# the margin only makes a few more neighbours "uncertain", never a wrong answer.
_KD_REL_ERR = 1e-12
# Neighbours fetched per end in the batch query after each k-d tree (re)build.
_K_BATCH = 8
# Trees this small are not worth rebuilding.
_REBUILD_MIN = 64


def euclidean_mst(problem: Problem) -> PrimTree:
    """The Euclidean MST of ``problem.points`` from the Delaunay graph, without a matrix.

    The tree is the one :func:`planner.mst.prim_dense` returns (unique under the strict
    key ``(w, i, j)``), as an edge set. Time is typically O(n log n) and memory O(n)
    for d <= 3 (Qhull's Delaunay triangulation dominates).

    Args:
        problem: an instance with ``points`` of shape ``(n, d)``, d >= 1.

    Returns:
        A :class:`PrimTree` whose ``edges`` are in Kruskal order, i.e. by ascending key
        ``(w, i, j)`` (not Prim's insertion order). The first edge, ``start_edge``, is
        the lightest of all ``n (n - 1) / 2`` pairs: improved Prim's step 1. ``root`` is
        its first vertex; ``weights`` are in the units of the points.

    Raises:
        PlannerError: the problem has no points (a distance-matrix instance).
    """
    pts = _points_of(problem)
    n = problem.n
    # Exact duplicates: Qhull would drop all but one. Each group of equal points is
    # represented by its lowest index (np.unique's first occurrence); the other members
    # hang off it by zero-length edges, exactly the zero edges the strict key picks
    # first (the star from the group's lowest index). Between two groups every pair has
    # the same weight, and the pair of lowest indices has the smallest key, so Kruskal
    # on the representatives decides those edges as it would on all points.
    uniq, first, inverse = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    rep = first.astype(np.intp)
    a_u, b_u = _candidate_edges(uniq)
    a, b = rep[a_u], rep[b_u]
    dup = np.flatnonzero(rep[inverse] != np.arange(n))
    a = np.concatenate([a, rep[inverse[dup]]])
    b = np.concatenate([b, dup])
    tree = _kruskal(problem, np.minimum(a, b), np.maximum(a, b))
    if tree is None:
        raise AssertionError("candidate graph is not connected")  # a bug, not an input
    i, j, w = tree
    edges = tuple(zip(i.tolist(), j.tolist()))
    return PrimTree(start_edge=edges[0], root=edges[0][0], edges=edges, weights=tuple(w.tolist()))


def _points_of(problem: Problem) -> NDArray:
    if problem.points is None:
        raise PlannerError("the sparse method needs points; a distance matrix is dense")
    return problem.points


def _kruskal(problem: Problem, i: NDArray, j: NDArray) -> tuple[NDArray, NDArray, NDArray] | None:
    """Kruskal over the canonical candidate edges ``(i, j)``, ``i < j``, by key ``(w, i, j)``.

    Returns:
        ``(i, j, w)`` of the ``n - 1`` tree edges in key order, or None if the candidate
        graph is not connected.
    """
    key = i.astype(np.int64) * problem.n + j
    key, pos = np.unique(key, return_index=True)  # drop repeated pairs
    i, j = i[pos], j[pos]
    w = problem.dist_many(i, j)
    order = np.lexsort((j, i, w))
    # Replacing each weight by its rank (1, 2, ...: exact, distinct, non-zero, so zero-
    # length edges stay edges) makes the MST unique and equal to the strict-key MST, and
    # lets scipy's compiled Kruskal do the work.
    rank = np.empty(len(order), dtype=float)
    rank[order] = np.arange(1, len(order) + 1)
    g = coo_matrix((rank, (i, j)), shape=(problem.n, problem.n)).tocsr()
    t = minimum_spanning_tree(g).tocoo()
    if t.nnz != problem.n - 1:
        return None
    sel = order[np.sort(t.data).astype(np.intp) - 1]
    return i[sel], j[sel], w[sel]


def _candidate_edges(x: NDArray) -> tuple[NDArray, NDArray]:
    """Index pairs of distinct points ``x`` (``(m, d)``) containing their Euclidean MST.

    Flat sets are projected onto their affine hull (exact for truly flat sets, whose
    distances the projection preserves; only the graph is taken from it, never a
    weight). Collinear sets reduce to consecutive points in sorted order.
    """
    m, d = x.shape
    if m <= _ALL_PAIRS_MAX:
        return np.triu_indices(m, k=1)
    centred = x - x.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    # numpy.linalg.matrix_rank's tolerance: a flat set's roundoff, not real thickness.
    rank = int(np.sum(s > s[0] * max(m, d) * np.finfo(float).eps))
    for r in range(max(rank, 1), 0, -1):
        if r == 1:
            y = x[:, 0] if d == 1 else centred @ vt[0]
            o = np.argsort(y, kind="stable")
            return o[:-1], o[1:]
        y = x if r == d else centred @ vt[:r].T
        for options in (None, "QJ"):
            # Qhull may still call a nearly flat set degenerate; joggling ("QJ") or, failing
            # that, one dimension less describe such a set to within its roundoff.
            try:
                simplices = Delaunay(y, qhull_options=options).simplices
            except QhullError:
                continue
            return _simplex_edges(x, simplices)
    raise AssertionError("unreachable: the 1-D case always returns")


def _simplex_edges(x: NDArray, simplices: NDArray) -> tuple[NDArray, NDArray]:
    """The edges of a triangulation, plus edges for the points Qhull left out of it."""
    m = x.shape[0]
    cols = simplices.shape[1]
    pairs = [(simplices[:, c], simplices[:, e]) for c in range(cols) for e in range(c + 1, cols)]
    a = np.concatenate([p for p, _ in pairs])
    b = np.concatenate([q for _, q in pairs])
    ok = (a < m) & (b < m)  # a joggled "point at infinity", if Qhull adds one
    a, b = a[ok], b[ok]
    used = np.zeros(m, dtype=bool)
    used[a] = used[b] = True
    lost = np.flatnonzero(~used)
    if len(lost):
        # A point within Qhull's tolerance of another is left out ("coplanar"). Removing
        # points keeps the other Delaunay edges, so the MST edges not at a lost point are
        # still here; those at a lost point are among its edges to all points.
        if len(lost) * m <= _DROPPED_ALL_PAIRS_BUDGET:
            la = np.repeat(lost, m)
            lb = np.tile(np.arange(m), len(lost))
        else:
            # Best effort (see the module's limitations): the nearest neighbours, plus
            # the nearest triangulated point, which keeps the graph connected.
            k = min(m, 64)
            _, idx = cKDTree(x).query(x[lost], k=k)
            inside = np.flatnonzero(used)
            _, near = cKDTree(x[inside]).query(x[lost], k=1)
            la = np.concatenate([np.repeat(lost, k), lost])
            lb = np.concatenate([idx.ravel(), inside[near]])
        keep = la != lb
        a = np.concatenate([a, la[keep]])
        b = np.concatenate([b, lb[keep]])
    return np.minimum(a, b), np.maximum(a, b)


def join_kdtree(problem: Problem, kept: list[Edge], degree, cap, ends) -> list[Edge]:
    """Steps 4-5 without a matrix: the edges, in order, of ``improved_prim._join_dense``.

    Repeatedly adds the lightest edge, under the key ``(w, i, j)``, whose two ends are
    below their degree cap and lie in different path fragments, until there are
    ``n - 1`` edges.

    How: a heap holds, for each active end ``v`` (degree below its cap), one candidate,
    its nearest active end not yet ruled out, from a k-d tree over the active ends.
    A candidate becomes inadmissible only permanently (an end fills up, two fragments
    merge), so the heap minimum is a lower bound on every admissible edge and the first
    admissible pop is the lightest one. Inadmissible candidates are skipped; an end whose
    fetched neighbours run out queries again with twice as many. When half the ends in
    the tree are full it is rebuilt over the rest, so queries stay short (each fragment
    has at most two active ends, so few neighbours are in the same fragment).

    Args:
        problem: the instance; needs ``points``.
        kept: the step-3 path edges, canonical.
        degree: ``(n,)`` int, vertex degrees in ``kept`` (not modified).
        cap: ``(n,)`` int, the degree cap per vertex (2, or 1 for a fixed start).
        ends: sorted vertex indices with ``degree < cap``.

    Returns:
        The joining edges, canonical ``(i, j)`` with ``i < j``, in the order added.
    """
    pts = _points_of(problem)
    n = problem.n
    need = n - 1 - len(kept)
    if need <= 0:
        return []
    degree = np.array(degree, dtype=np.intp)
    cap = np.asarray(cap)
    forest = _forest(n, kept)
    find = forest.find
    active = np.zeros(n, dtype=bool)
    active[np.asarray(ends, dtype=np.intp)] = True

    # Per end: its certain candidates (ascending (w, u)), a read pointer, how many
    # neighbours the last query asked for, and whether that covered the whole tree.
    cand_u: dict[int, list[int]] = {}
    cand_w: dict[int, list[float]] = {}
    ptr: dict[int, int] = {}
    asked: dict[int, int] = {}
    complete: dict[int, bool] = {}
    state: dict = {}

    def build() -> list[tuple[float, int, int, int]]:
        """(Re)build the tree over the active ends; return a fresh heap of candidates."""
        members = np.flatnonzero(active)
        state["members"], state["tree"] = members, cKDTree(pts[members])
        cand_u.clear(), cand_w.clear(), ptr.clear(), asked.clear(), complete.clear()
        fill(members, _K_BATCH)
        heap = []
        for v in members.tolist():
            c = advance(v)
            if c is not None:
                heap.append(c)
        heapq.heapify(heap)
        return heap

    def fill(vs: NDArray, k: int) -> None:
        """Query the ``k`` nearest members of each of ``vs``; keep the certain ones."""
        members, tree = state["members"], state["tree"]
        kq = min(k + 1, len(members))  # + 1: the query returns the vertex itself
        dist, loc = tree.query(pts[vs], k=kq)
        dist, loc = dist.reshape(len(vs), kq), loc.reshape(len(vs), kq)
        u = members[loc]
        w = problem.dist_many(np.broadcast_to(vs[:, None], u.shape), u)
        w[u == vs[:, None]] = np.inf
        whole = kq == len(members)
        if whole:
            limit = np.full(len(vs), np.inf)
        else:
            # Members not returned are at tree distance >= the last one returned, so at
            # dist_many distance >= limit; a returned one strictly below is certainly
            # ahead of all of them (ties at the boundary may have been cut arbitrarily).
            limit = dist[:, -1] * (1 - _KD_REL_ERR)
        certain = w < limit[:, None]
        o = np.lexsort((u, w), axis=-1)
        u, w = np.take_along_axis(u, o, axis=-1), np.take_along_axis(w, o, axis=-1)
        counts = certain.sum(axis=1).tolist()  # the certain ones sort first
        for r, (v, c) in enumerate(zip(vs.tolist(), counts)):
            cand_u[v] = u[r, :c].tolist()
            cand_w[v] = w[r, :c].tolist()
            ptr[v], asked[v], complete[v] = 0, k, whole

    def advance(v: int) -> tuple[float, int, int, int] | None:
        """The heap entry for ``v``'s next admissible candidate, or None if none is left."""
        fv = find(v)
        while True:
            us = cand_u[v]
            p = ptr[v]
            while p < len(us):
                u = us[p]
                if active[u] and find(u) != fv:
                    ptr[v] = p
                    w = cand_w[v][p]
                    return (w, v, u, v) if v < u else (w, u, v, v)
                p += 1
            ptr[v] = p
            if complete[v]:
                return None  # no admissible partner is left anywhere
            fill(np.array([v]), 2 * asked[v])

    added: list[Edge] = []
    n_active = int(active.sum())
    heap = build()
    while len(added) < need:
        if not heap:
            raise AssertionError("no admissible joining edge left")
        _, a, b, v = heapq.heappop(heap)
        if not active[v]:
            continue  # v filled up after this entry was pushed
        u = a if b == v else b
        if active[u] and forest.union(a, b):
            added.append((a, b))
            for x in (a, b):
                degree[x] += 1
                if degree[x] >= cap[x]:
                    active[x] = False
                    n_active -= 1
            size = len(state["members"])
            if size > _REBUILD_MIN and n_active <= size // 2 and len(added) < need:
                heap = build()
                continue
            if not active[v]:
                continue
        c = advance(v)
        if c is not None:
            heapq.heappush(heap, c)
    return added


def _forest(n: int, kept: list[Edge]) -> UnionFind:
    """A union-find whose sets are the fragments (connected components) of ``kept``."""
    forest = UnionFind(n)
    if kept:
        e = np.array(kept, dtype=np.intp)
        g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
        _, label = connected_components(g, directed=False)
        # Each fragment's root: its lowest vertex; sizes as union by size expects.
        _, root = np.unique(label, return_index=True)
        forest.parent = root[label].tolist()
        forest.size = np.bincount(root[label], minlength=n).tolist()
    return forest
