"""The paper's improved Prim algorithm: a minimum spanning tree cut into paths, then joined.

The five steps (Zhou et al., section 3 of ``shared/reference/improved-prim-uav.md``):

1. The lightest edge over all edges seeds the tree set ``U``.
2. Prim from ``U`` gives the MST ``T``.
3. Every vertex of degree > 2 in ``T`` keeps its two lightest incident edges; the rest
   are deleted. The result is a set of vertex-disjoint simple paths.
4. Among edges whose two ends both have degree < 2, take the lightest that does not
   close a loop;
5. add it, and repeat step 4 until there are ``n - 1`` edges: the cruise path.

Choices the paper leaves open, made here:

* Ties: every comparison of edges uses the strict key ``(w, i, j)`` with ``i < j``
  (see :mod:`planner.mst`). The MST is then unique and the result is deterministic.
* Step 3, literal reading: each vertex of degree > 2 *marks* its incident edges beyond
  its two lightest, judged on ``T`` as it stands; then all marked edges go at once. When
  two neighbouring vertices both have degree > 2, an edge marked by either is deleted,
  even if deleting the other's edges first would have left it within its neighbour's
  two lightest. Degrees may therefore fall below 2 at both ends of a deleted edge.
* Step 4 runs as one pass over the candidate edges in key order: degrees only grow and
  fragments only merge, so an edge rejected once stays inadmissible, and the single
  pass picks exactly the edges the repeated "take the lightest admissible" would.

Endpoint modes:

* ``FREE``: the paper, unchanged.
* ``FIXED_START``: the start vertex may hold one edge instead of two. In step 3 it keeps
  only its lightest incident edge; in step 4 it counts as full at degree 1. The start
  is therefore an end of the final path.
* ``CLOSED``: the free path is built, then its two ends are joined (the one edge step 4
  refuses because it closes the loop). The tour is reported from the start vertex.

Complexity: O(n^2) time and memory on the dense matrix for step 2, plus sorting the
candidate edges of step 4, O(|L|^2 log |L|) where L is the set of path ends. Large point
sets use a sparse variant of the same steps (:mod:`planner.sparse`), which returns the
same route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from planner.mst import Edge, PrimTree, edge, lightest_edge, prim_dense
from planner.problem import DistanceMatrix, Endpoints, Problem, prepare
from planner.route import planner_algorithm


@dataclass(frozen=True)
class ImprovedPrimTrace:
    """The intermediate states of one improved-Prim run, for study and for tests.

    Attributes:
        first_edge: step 1, the lightest edge (canonical ``(i, j)``, ``i < j``).
        mst: step 2, the MST edges in the order they were added (seed edge first).
        deleted: step 3, the deleted edges, sorted by key.
        ends: step 3, the set L of vertices whose degree is below 2 (below 1 for a
            fixed start) after the deletion, sorted.
        added: steps 4-5, the joining edges in the order they were added.
        closing_edge: the edge that closes a tour (``CLOSED`` only).
        order: the vertex order of the resulting path or tour, from one end (free),
            the start vertex (fixed start, closed).
    """

    first_edge: Edge
    mst: tuple[Edge, ...]
    deleted: tuple[Edge, ...]
    ends: tuple[int, ...]
    added: tuple[Edge, ...]
    closing_edge: Edge | None
    order: tuple[int, ...]


@planner_algorithm("improved_prim")
def improved_prim(problem: Problem, endpoints: Endpoints, start: int | None) -> tuple[int, ...]:
    """Plan a route with the paper's improved Prim algorithm (free path: the paper).

    Called as every planner (:func:`planner.route.planner_algorithm`):
    ``improved_prim(problem, endpoints="free", start=None) -> Route``.
    """
    return trace_improved_prim(problem, endpoints, start).order


def trace_improved_prim(
    problem: ArrayLike | DistanceMatrix | Problem,
    endpoints: Endpoints | str = Endpoints.FREE,
    start: int | None = None,
    *,
    method: str = "auto",
) -> ImprovedPrimTrace:
    """Run improved Prim and return every intermediate state.

    Args:
        problem, endpoints, start: as :func:`improved_prim`.
        method: ``"dense"`` (the matrix, O(n^2) memory), ``"sparse"`` (points only:
            Delaunay MST and k-d-tree joins, no matrix) or ``"auto"`` (dense while the
            matrix is cheap, else sparse).
    """
    p, endpoints, s = prepare(problem, endpoints, start)
    if method == "auto":
        method = "dense" if p.dense_is_cheap() else "sparse"
    if method == "dense":
        first = lightest_edge(p.matrix())
        tree = prim_dense(p, first)
        join = _join_dense
    elif method == "sparse":
        from planner import sparse

        tree = sparse.euclidean_mst(p)
        first = tree.start_edge
        join = sparse.join_kdtree
    else:
        raise ValueError(f"method must be 'auto', 'dense' or 'sparse', got {method!r}")

    cap = np.full(p.n, 2, dtype=np.intp)
    if endpoints is Endpoints.FIXED_START:
        cap[s] = 1
    kept, deleted = cut_to_paths(p.n, tree, cap)
    degree = np.bincount(np.array(kept, dtype=np.intp).ravel(), minlength=p.n)
    ends = np.flatnonzero(degree < cap)
    added = join(p, kept, degree, cap, ends)
    edges = kept + added
    if len(edges) != p.n - 1:
        raise AssertionError(f"improved Prim built {len(edges)} edges, expected {p.n - 1}")

    head = s if endpoints is Endpoints.FIXED_START else None
    order = walk_path(p.n, edges, head)
    closing = edge(order[0], order[-1]) if endpoints is Endpoints.CLOSED else None
    return ImprovedPrimTrace(
        first_edge=first,
        mst=tree.edges,
        deleted=tuple(deleted),
        ends=tuple(int(v) for v in ends),
        added=tuple(added),
        closing_edge=closing,
        order=tuple(order),
    )


def cut_to_paths(n: int, tree: PrimTree, cap) -> tuple[list[Edge], list[Edge]]:
    """Step 3: each vertex over its cap marks its incident edges beyond its ``cap`` lightest.

    Returns:
        ``(kept, deleted)``: kept edges in the tree's order, deleted edges sorted by key.
    """
    e = np.array(tree.edges, dtype=np.intp).reshape(-1, 2)
    w = np.array(tree.weights, dtype=float)
    # Each edge once at each end; sorted by (vertex, w, i, j), an incident edge's rank
    # among its vertex's is its position after the vertex's first (the strict key).
    at = np.concatenate([e[:, 0], e[:, 1]])
    which = np.concatenate([np.arange(len(e))] * 2)
    o = np.lexsort((e[which, 1], e[which, 0], w[which], at))
    at, which = at[o], which[o]
    rank = np.arange(len(at)) - np.searchsorted(at, at, side="left")
    marked = np.zeros(len(e), dtype=bool)
    marked[which[rank >= np.asarray(cap)[at]]] = True
    kept = e[~marked]
    gone = np.flatnonzero(marked)
    gone = gone[np.lexsort((e[gone, 1], e[gone, 0], w[gone]))]
    return _edge_list(kept), _edge_list(e[gone])


def _edge_list(e) -> list[Edge]:
    return list(zip(e[:, 0].tolist(), e[:, 1].tolist()))


def _join_dense(p: Problem, kept: list[Edge], degree, cap, ends) -> list[Edge]:
    """Steps 4-5 on the dense matrix: one pass over the edges among ``ends`` in key order."""
    d = p.matrix()
    a, b = np.triu_indices(len(ends), k=1)
    i, j = ends[a], ends[b]  # ends is sorted, so i < j
    w = d[i, j]
    order = np.lexsort((j, i, w))
    forest = UnionFind(p.n)
    for u, v in kept:
        forest.union(u, v)
    degree = degree.copy()
    need = p.n - 1 - len(kept)
    added: list[Edge] = []
    for k in order:
        if len(added) == need:
            break
        u, v = int(i[k]), int(j[k])
        if degree[u] >= cap[u] or degree[v] >= cap[v] or not forest.union(u, v):
            continue
        degree[u] += 1
        degree[v] += 1
        added.append((u, v))
    return added


def walk_path(n: int, edges: list[Edge], head: int | None = None) -> list[int]:
    """The vertex sequence of a Hamiltonian path given as edges.

    Args:
        head: the end to start from; default the end with the smaller index.
    """
    e = np.array(edges, dtype=np.intp).reshape(-1, 2)
    degree = np.bincount(e.ravel(), minlength=n)
    if np.any(degree > 2):
        raise AssertionError(f"edges do not form a path: vertex {int(np.argmax(degree))} has degree {degree.max()}")
    # Each vertex's (at most two) neighbours, -1 where it has fewer.
    at, other = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
    o = np.argsort(at, kind="stable")
    at, other = at[o], other[o]
    nbr = np.full((n, 2), -1, dtype=np.intp)
    nbr[at, np.arange(len(at)) - np.searchsorted(at, at, side="left")] = other
    if head is None:
        head = int(np.flatnonzero(degree <= 1)[0])
    nb = nbr.tolist()
    order = [head]
    prev, cur = -1, head
    for _ in range(n - 1):
        a, b = nb[cur]
        nxt = b if a == prev else a
        if nxt < 0:
            break
        prev, cur = cur, nxt
        order.append(cur)
    if len(order) != n:
        raise AssertionError(f"edges do not form a Hamiltonian path: walked {len(order)} of {n}")
    return order


class UnionFind:
    """Disjoint sets over ``0..n-1`` with path halving and union by size."""

    def __init__(self, n: int) -> None:
        self.parent = list(range(n))
        self.size = [1] * n

    def find(self, x: int) -> int:
        parent = self.parent
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    def union(self, a: int, b: int) -> bool:
        """Merge the sets of ``a`` and ``b``; False if they were already one set."""
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        if self.size[ra] < self.size[rb]:
            ra, rb = rb, ra
        self.parent[rb] = ra
        self.size[ra] += self.size[rb]
        return True
