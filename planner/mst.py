"""Minimum spanning trees under one strict total order of the edges.

Ties between equal weights are broken by the edge's vertex pair: edge ``(i, j)`` with
``i < j`` sorts by the key ``(w, i, j)``. Under a strict total order the MST is unique, so
Prim from any start set, and Kruskal over any edge superset of it (such as the Delaunay
triangulation), return the same tree. Every algorithm in :mod:`planner` uses this key.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.problem import Problem

Edge = tuple[int, int]


def edge(i: int, j: int) -> Edge:
    """The canonical form ``(min, max)`` of an undirected edge."""
    return (i, j) if i < j else (j, i)


@dataclass(frozen=True)
class PrimTree:
    """A minimum spanning tree grown by Prim's algorithm.

    Attributes:
        start_edge: the seed edge when grown from an edge (improved Prim's step 1),
            ``None`` when grown from a single vertex.
        root: the first vertex of the seed.
        edges: the ``n - 1`` tree edges, canonical, in the order Prim added them (the
            seed edge first when there is one); in key order for the sparse tree of
            :func:`planner.sparse.euclidean_mst`.
        weights: the edges' weights, same order.
    """

    start_edge: Edge | None
    root: int
    edges: tuple[Edge, ...]
    weights: tuple[float, ...]


def lightest_edge(d: NDArray) -> Edge:
    """The lightest edge of a dense matrix under the key ``(w, i, j)``."""
    n = d.shape[0]
    masked = np.where(np.triu(np.ones((n, n), dtype=bool), k=1), d, np.inf)
    # argmin scans row-major, so equal weights resolve to the smallest (i, j).
    i, j = np.unravel_index(int(np.argmin(masked)), masked.shape)
    return int(i), int(j)


def prim_dense(problem: Problem, seed: Edge | int) -> PrimTree:
    """Prim's MST on the dense matrix, grown from a seed vertex or a seed edge. O(n^2).

    Args:
        problem: the instance (its dense matrix is used).
        seed: a vertex, or an edge whose two vertices form the initial set U.
    """
    d = problem.matrix()
    n = problem.n
    in_tree = np.zeros(n, dtype=bool)
    edges: list[Edge] = []
    weights: list[float] = []
    if isinstance(seed, tuple):
        u, v = seed
        in_tree[[u, v]] = True
        edges.append(edge(u, v))
        weights.append(float(d[u, v]))
        best_w = np.minimum(d[u], d[v])
        best_from = np.where(d[v] < d[u], v, u)
        for c in np.flatnonzero(d[u] == d[v]):
            best_from[c] = u if edge(u, int(c)) < edge(v, int(c)) else v
        root, start_edge = u, edge(u, v)
    else:
        root, start_edge = int(seed), None
        in_tree[root] = True
        best_w = d[root].copy()
        best_from = np.full(n, root, dtype=np.intp)
    best_w[in_tree] = np.inf

    for _ in range(n - len(edges) - 1):
        w_min = best_w.min()
        candidates = np.flatnonzero(best_w == w_min)
        if len(candidates) == 1:
            v = int(candidates[0])
        else:
            v = min((int(c) for c in candidates), key=lambda c: edge(int(best_from[c]), c))
        edges.append(edge(int(best_from[v]), v))
        weights.append(float(w_min))
        in_tree[v] = True
        best_w[v] = np.inf
        row = d[v]
        closer = (row < best_w) & ~in_tree
        best_w[closer] = row[closer]
        best_from[closer] = v
        for c in np.flatnonzero((row == best_w) & ~in_tree & ~closer):
            if edge(v, int(c)) < edge(int(best_from[c]), int(c)):
                best_from[c] = v
    return PrimTree(start_edge, root, tuple(edges), tuple(weights))


def preorder(n: int, edges, root: int, weight_of) -> list[int]:
    """Depth-first preorder of a tree from ``root``; children in order of their edge key.

    Args:
        n: number of vertices.
        edges: iterable of ``(i, j)`` tree edges.
        root: the vertex to start from.
        weight_of: ``weight_of(i, j)`` -> edge weight, for ordering the children.
    """
    children: list[list[int]] = [[] for _ in range(n)]
    for i, j in edges:
        children[i].append(j)
        children[j].append(i)
    order: list[int] = []
    seen = np.zeros(n, dtype=bool)
    stack = [root]
    while stack:
        v = stack.pop()
        if seen[v]:
            continue
        seen[v] = True
        order.append(v)
        nxt = sorted(
            (c for c in children[v] if not seen[c]), key=lambda c: (weight_of(v, c), *edge(v, c))
        )
        # Reversed onto the stack so that the lightest child is visited first.
        stack.extend(reversed(nxt))
    return order
