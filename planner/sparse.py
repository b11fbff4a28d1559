"""Sub-quadratic improved Prim for large point sets: a Boruvka MST and k-d-tree joins.

The dense code builds the ``n x n`` matrix (8 n^2 bytes). For point input this module
computes the same two things without it:

* :func:`euclidean_mst`: steps 1-2. Boruvka's algorithm over a k-d tree: each round,
  every component's lightest edge to another component, found by a nearest-neighbour
  search that skips the tree's nodes lying wholly inside the component. Under the strict
  key ``(w, i, j)`` of :mod:`planner.mst` the tree is unique and each such edge is in it
  (the cut property), so the result is the tree the dense Prim grows, in any dimension
  and for any point set: flat, curved, cocircular, near-duplicate.
* :func:`join_kdtree`: steps 4-5. Repeatedly the lightest admissible edge among the
  path ends, found from nearest-neighbour queries instead of sorting all ``|L|^2`` pairs.

Both compare weights computed as :meth:`Problem.dist_many` computes them (the compiled
search sums the squares in the same order, bit for bit), so ties and near-ties resolve
exactly as in the dense code: ``trace_improved_prim(points, method="sparse")`` gives the
dense route. One visible difference: its ``mst`` lists the tree edges in key order
(Kruskal's), not Prim's.

Why not the Delaunay triangulation (the Euclidean MST lies in it, and this module used
it until issue 15): targets at the same height lie on the curved Earth, so their local
ENU coordinates are a thin, nearly cospherical slab, Qhull's worst case in 3-D (94 s for
100,000 targets over 0.1 deg, against 1.4-1.9 s here), and Qhull decides such near-
degenerate sets in floating point. The k-d tree's search needs no geometric predicate,
only distances.

Limitations (documented, not hidden):

* The search's cost grows with the dimension like any k-d tree's; intended for d <= 3
  (it stays exact in any dimension).
* The join costs about ``c^2`` for ``c`` copies of one point among the path ends (no
  k-d tree splits them: each copy's search scans them all): fine for a few copies, slow
  for thousands.
"""

from __future__ import annotations

import heapq

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree

from core.jit import njit_cached
from planner.mst import Edge, PrimTree
from planner.problem import PlannerError, Problem

# Points per leaf of the k-d trees: scipy's cKDTree default (its leafsize, 16). The
# sparse improved Prim on 100,000 ENU targets took 2.0-2.6 s with 8, 16 or 32 (no
# difference above the noise of a shared machine, load 6).
_LEAF_SIZE = 16


def euclidean_mst(problem: Problem) -> PrimTree:
    """The Euclidean MST of ``problem.points`` by Boruvka over a k-d tree, without a matrix.

    The tree is the one :func:`planner.mst.prim_dense` returns (unique under the strict
    key ``(w, i, j)``), as an edge set. Time is typically O(n log n) (a k-d tree search
    per point in each of at most log2(n) rounds) and memory O(n).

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
    # Exact duplicates: no k-d tree can split a pile of them. Each group of equal points is
    # represented by its lowest index (np.unique's first occurrence); the other members
    # hang off it by zero-length edges, exactly the zero edges the strict key picks
    # first (the star from the group's lowest index). Between two groups every pair has
    # the same weight, and the pair of lowest indices has the smallest key, so the tree
    # of the representatives (under their own indices) has the edges the whole set's has.
    uniq, first, inverse = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    rep = first.astype(np.intp)
    a_u, b_u = _tree_edges(uniq, rep)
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


def _tree_edges(x: NDArray, label: NDArray) -> tuple[NDArray, NDArray]:
    """The Euclidean MST of distinct points ``x`` (``(m, d)``), as ``m - 1`` pairs of row
    indices; ties are broken by the key ``(w, label_i, label_j)`` (``label``: ``(m,)``
    distinct integers, the points' indices in the problem).

    Boruvka over a k-d tree (:func:`_build_kdtree`, :func:`_boruvka`). Exact: each round
    adds every component's lightest outgoing edge under the strict key, which the cut
    property puts in the (unique) tree.
    """
    m = len(x)
    if m < 2:
        return np.empty(0, dtype=np.intp), np.empty(0, dtype=np.intp)
    x = np.ascontiguousarray(x, dtype=float)
    perm, start, end, left, right, lo, hi = _build_kdtree(x, _LEAF_SIZE)
    # The search runs over the points in tree order (neighbours near in memory); the
    # key's indices stay the problem's, so ties resolve as in the dense code.
    a, b = _boruvka(np.ascontiguousarray(x[perm]), np.asarray(label, dtype=np.int64)[perm],
                    start, end, left, right, lo, hi)
    if len(a) != m - 1:
        raise AssertionError(f"Boruvka built {len(a)} edges, expected {m - 1}")  # a bug, not an input
    return perm[a], perm[b]


@njit_cached()
def _build_kdtree(x, leaf_size):
    """A k-d tree over ``x`` (``(m, d)``): median splits on the widest side.

    Returns:
        ``(perm, start, end, left, right, lo, hi)``: node ``k`` holds the points
        ``perm[start[k]:end[k]]``, its children are ``left[k]``, ``right[k]`` (-1 for a
        leaf, of at most ``leaf_size`` points or all alike), its bounding box is
        ``lo[k]``-``hi[k]``. Children come after their parent (root 0).
    """
    m, d = x.shape
    cap = 2 * m + 1
    perm = np.arange(m)
    start = np.empty(cap, dtype=np.int64)
    end = np.empty(cap, dtype=np.int64)
    left = np.full(cap, -1, dtype=np.int64)
    right = np.full(cap, -1, dtype=np.int64)
    lo = np.empty((cap, d))
    hi = np.empty((cap, d))
    todo = np.empty(cap, dtype=np.int64)
    start[0], end[0], todo[0] = 0, m, 0
    n_nodes, top = 1, 1
    while top > 0:
        top -= 1
        k = todo[top]
        s, e = start[k], end[k]
        for c in range(d):
            lo[k, c] = np.inf
            hi[k, c] = -np.inf
        for i in range(s, e):
            for c in range(d):
                v = x[perm[i], c]
                lo[k, c] = min(lo[k, c], v)
                hi[k, c] = max(hi[k, c], v)
        widest = 0
        for c in range(1, d):
            if hi[k, c] - lo[k, c] > hi[k, widest] - lo[k, widest]:
                widest = c
        if e - s <= leaf_size or hi[k, widest] == lo[k, widest]:
            continue
        part = perm[s:e]
        perm[s:e] = part[np.argsort(x[part, widest])]
        mid = (s + e) // 2
        for child, cs, ce in ((n_nodes, s, mid), (n_nodes + 1, mid, e)):
            start[child], end[child] = cs, ce
            todo[top] = child
            top += 1
        left[k], right[k] = n_nodes, n_nodes + 1
        n_nodes += 2
    return (perm, start[:n_nodes].copy(), end[:n_nodes].copy(), left[:n_nodes].copy(),
            right[:n_nodes].copy(), lo[:n_nodes].copy(), hi[:n_nodes].copy())


@njit_cached()
def _boruvka(xs, label, start, end, left, right, lo, hi):
    """Boruvka's MST of the points ``xs`` (in the k-d tree's order) under the key
    ``(w, label_i, label_j)``, ``label_i < label_j``; returns the edges as position pairs.

    Each round, for every point, a depth-first search of the tree for its lightest edge
    to another component: a node is skipped when all its points are in the point's own
    component, or when its box is farther than the component's lightest edge so far (the
    box's distance, summed like the points', is never above a point's in it, so a tie is
    never skipped). An edge found improves both components it joins.
    """
    m = xs.shape[0]
    n_nodes = start.shape[0]
    parent = np.arange(m)
    size = np.ones(m, dtype=np.int64)
    comp = np.empty(m, dtype=np.int64)
    node_comp = np.empty(n_nodes, dtype=np.int64)
    best_w = np.empty(m)
    best_i = np.empty(m, dtype=np.int64)  # the key's labels
    best_j = np.empty(m, dtype=np.int64)
    best_a = np.empty(m, dtype=np.int64)  # the same edge's positions
    best_b = np.empty(m, dtype=np.int64)
    out_a = np.empty(m - 1, dtype=np.int64)
    out_b = np.empty(m - 1, dtype=np.int64)
    stack = np.empty(n_nodes + 1, dtype=np.int64)
    stack_lb = np.empty(n_nodes + 1)
    n_out = 0
    while n_out < m - 1:
        for v in range(m):
            comp[v] = find_root(parent, v)
        for k in range(n_nodes - 1, -1, -1):  # children before parents
            if left[k] < 0:
                c = comp[start[k]]
                for v in range(start[k] + 1, end[k]):
                    if comp[v] != c:
                        c = -1
                        break
                node_comp[k] = c
            else:
                c = node_comp[left[k]]
                node_comp[k] = c if c == node_comp[right[k]] else -1
        best_w[:] = np.inf
        best_i[:] = -1
        best_j[:] = -1
        best_a[:] = -1
        for q in range(m):
            c = comp[q]
            stack[0], stack_lb[0], top = 0, 0.0, 1
            while top > 0:
                top -= 1
                k = stack[top]
                if stack_lb[top] > best_w[c] or node_comp[k] == c:
                    continue
                if left[k] < 0:
                    for p in range(start[k], end[k]):
                        cp = comp[p]
                        if cp == c:
                            continue
                        w = _dist(xs, q, p)
                        i, j = min(label[q], label[p]), max(label[q], label[p])
                        for g in (c, cp):
                            if _lighter(w, i, j, best_w[g], best_i[g], best_j[g]):
                                best_w[g], best_i[g], best_j[g], best_a[g], best_b[g] = w, i, j, q, p
                else:
                    top = _push_children(stack, stack_lb, top, xs, q, lo, hi, left[k], right[k])
        added = 0
        for c in range(m):
            if comp[c] == c and best_a[c] >= 0 and _union(parent, size, best_a[c], best_b[c]):
                out_a[n_out], out_b[n_out] = best_a[c], best_b[c]
                n_out += 1
                added += 1
        if added == 0:
            break  # cannot happen for m >= 2 points; the caller checks the count
    return out_a[:n_out], out_b[:n_out]


@njit_cached()
def _dist(xs, a, b):
    """The distance of points ``a`` and ``b``, bit for bit as :func:`planner.problem._norm`
    sums it (the first square, then the others in axis order, then the root)."""
    t = xs[a, 0] - xs[b, 0]
    s = t * t
    for c in range(1, xs.shape[1]):
        t = xs[a, c] - xs[b, c]
        s = s + t * t
    return np.sqrt(s)


@njit_cached()
def _lighter(w, i, j, w0, i0, j0):
    """Whether edge ``(i, j)`` of weight ``w`` is lighter than ``(i0, j0)`` of ``w0`` under
    the strict key ``(w, i, j)``."""
    return w < w0 or (w == w0 and (i < i0 or (i == i0 and j < j0)))


@njit_cached()
def _push_children(stack, stack_lb, top, xs, q, lo, hi, a, b):
    """Push nodes ``a`` and ``b`` with their box distances from point ``q``, the nearer
    on top (searched first); return the new stack height."""
    d_a, d_b = _box_dist(xs, q, lo, hi, a), _box_dist(xs, q, lo, hi, b)
    if d_b < d_a:
        a, b, d_a, d_b = b, a, d_b, d_a
    stack[top], stack_lb[top] = b, d_b
    stack[top + 1], stack_lb[top + 1] = a, d_a
    return top + 2


@njit_cached()
def _box_dist(xs, q, lo, hi, k):
    """A lower bound on the distance of point ``q`` to every point in node ``k``'s box:
    each term ``|x_c - q_c| >= gap_c`` survives rounding, which is monotonic."""
    s = 0.0
    for c in range(xs.shape[1]):
        v = xs[q, c]
        t = lo[k, c] - v if v < lo[k, c] else (v - hi[k, c] if v > hi[k, c] else 0.0)
        s = s + t * t
    return np.sqrt(s)


@njit_cached()
def find_root(parent, v):
    """The root of ``v`` in the union-find forest ``parent`` (int array), halving the path."""
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@njit_cached()
def _union(parent, size, a, b):
    ra, rb = find_root(parent, a), find_root(parent, b)
    if ra == rb:
        return False
    if size[ra] < size[rb]:
        ra, rb = rb, ra
    parent[rb] = ra
    size[ra] += size[rb]
    return True


def join_kdtree(problem: Problem, kept: list[Edge], degree, cap, ends) -> list[Edge]:
    """Steps 4-5 without a matrix: the edges, in order, of ``improved_prim._join_dense``.

    Repeatedly adds the lightest edge, under the key ``(w, i, j)``, whose two ends are
    below their degree cap and lie in different path fragments, until there are
    ``n - 1`` edges.

    How (:func:`_join`, compiled): a heap holds, for each active end ``v`` (degree below
    its cap), one candidate: its lightest admissible partner, from a search of a k-d tree
    over the ends that skips the nodes with no active end. An active end's fragment is a
    path whose only other active vertex can be its other end, so admissible means active
    and not that one. A candidate becomes inadmissible only permanently (an end fills up,
    two fragments merge), so the heap minimum is a lower bound on every admissible edge
    and the first admissible pop is the lightest one; an inadmissible pop searches again.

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
    ends = np.asarray(ends, dtype=np.intp)
    x = np.ascontiguousarray(pts[ends], dtype=float)
    perm, start, end, left, right, lo, hi = _build_kdtree(x, _LEAF_SIZE)
    # In the tree's order: each end's vertex, degree, cap and its fragment's other end.
    vertex = ends[perm]
    where = np.full(n, -1, dtype=np.int64)
    where[vertex] = np.arange(len(vertex))
    other = where[_other_end(n, kept, degree)[vertex]]
    a, b = _join(np.ascontiguousarray(x[perm]), vertex.astype(np.int64), start, end, left, right, lo, hi, other,
                 np.asarray(degree, dtype=np.int64)[vertex], np.asarray(cap, dtype=np.int64)[vertex], need)
    if len(a) != need:
        raise AssertionError("no admissible joining edge left")  # a bug, not an input
    i, j = vertex[a], vertex[b]
    return list(zip(np.minimum(i, j).tolist(), np.maximum(i, j).tolist()))


def _other_end(n: int, kept: list[Edge], degree) -> NDArray:
    """For each vertex, the other end of its path fragment: the fragment's other vertex of
    degree below 2 in ``kept`` (itself for a lone vertex; any for an inner vertex)."""
    e = np.array(kept, dtype=np.intp).reshape(-1, 2)
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, label = connected_components(g, directed=False)
    tip = np.flatnonzero(np.asarray(degree) < 2)  # each fragment's one or two ends, by label
    tip = tip[np.argsort(label[tip], kind="stable")]
    first = np.searchsorted(label[tip], label[tip], side="left")
    last = np.searchsorted(label[tip], label[tip], side="right") - 1
    other = np.arange(n)
    other[tip] = np.where(np.arange(len(tip)) == first, tip[last], tip[first])
    return other


@njit_cached()
def _join(xs, vertex, start, end, left, right, lo, hi, other, degree, cap, need):
    """The joining edges as position pairs in the order added (see :func:`join_kdtree`).

    ``xs``, ``vertex`` (the key's indices), ``other``, ``degree`` and ``cap`` are per end
    in the k-d tree's order; ``other`` is -1 where the other end is full (a fixed start).
    """
    m = xs.shape[0]
    n_nodes = start.shape[0]
    active = degree < cap
    # Active ends below each node, kept up to date along the leaf-to-root path.
    up = np.full(n_nodes, -1, dtype=np.int64)
    leaf = np.empty(m, dtype=np.int64)
    count = np.zeros(n_nodes, dtype=np.int64)
    for k in range(n_nodes):
        if left[k] >= 0:
            up[left[k]] = k
            up[right[k]] = k
        else:
            for p in range(start[k], end[k]):
                leaf[p] = k
    for p in range(m):
        if active[p]:
            k = leaf[p]
            while k >= 0:
                count[k] += 1
                k = up[k]
    stack = np.empty(n_nodes + 1, dtype=np.int64)
    stack_lb = np.empty(n_nodes + 1)
    heap = [(0.0, 0, 0, 0, 0)]  # (w, i, j, v, u): the key, then whose candidate, the partner
    heap.pop()
    for v in range(m):
        if active[v]:
            _push_candidate(heap, v, xs, vertex, start, end, left, right, lo, hi, other, active, count, stack, stack_lb)
    out_a = np.empty(need, dtype=np.int64)
    out_b = np.empty(need, dtype=np.int64)
    n_out = 0
    while n_out < need and len(heap) > 0:
        _, _, _, v, u = heapq.heappop(heap)
        if not active[v]:
            continue  # v filled up after this entry was pushed
        if active[u] and u != other[v]:
            out_a[n_out], out_b[n_out] = v, u
            n_out += 1
            # The merged fragment's ends: each side's other end, or the vertex itself if
            # it was alone (then it is still an end, with degree 1).
            end_v = v if other[v] == v else other[v]
            end_u = u if other[u] == u else other[u]
            if end_v >= 0:
                other[end_v] = end_u
            if end_u >= 0:
                other[end_u] = end_v
            for x in (v, u):
                degree[x] += 1
                if degree[x] >= cap[x]:
                    active[x] = False
                    k = leaf[x]
                    while k >= 0:
                        count[k] -= 1
                        k = up[k]
            if not active[v]:
                continue
        _push_candidate(heap, v, xs, vertex, start, end, left, right, lo, hi, other, active, count, stack, stack_lb)
    return out_a[:n_out], out_b[:n_out]


@njit_cached()
def _push_candidate(heap, v, xs, vertex, start, end, left, right, lo, hi, other, active, count, stack, stack_lb):
    """Push ``v``'s lightest admissible edge under the key onto ``heap``, if it has one."""
    best_w, best_i, best_j, best_u = np.inf, -1, -1, -1
    stack[0], stack_lb[0], top = 0, 0.0, 1
    while top > 0:
        top -= 1
        k = stack[top]
        if stack_lb[top] > best_w or count[k] == 0:
            continue
        if left[k] < 0:
            for u in range(start[k], end[k]):
                if u == v or u == other[v] or not active[u]:
                    continue
                w = _dist(xs, v, u)
                i, j = min(vertex[v], vertex[u]), max(vertex[v], vertex[u])
                if _lighter(w, i, j, best_w, best_i, best_j):
                    best_w, best_i, best_j, best_u = w, i, j, u
        else:
            top = _push_children(stack, stack_lb, top, xs, v, lo, hi, left[k], right[k])
    if best_u >= 0:
        heapq.heappush(heap, (best_w, best_i, best_j, v, best_u))
