"""The paper's "original algorithm": a route read off the plain Prim tree.

The paper compares against a route derived from Prim's MST without saying how the
route is read off the tree. Here it is the usual reading: Prim grows the tree from a
start vertex (vertex 0, the first target listed, or the fixed start), and the route is
the depth-first preorder of that tree from the same vertex, children visited lightest
edge first (ties by the key ``(w, i, j)``). Every vertex appears once in the order it is
first reached; the jumps back up the tree become straight legs. For a closed tour the
route returns to the start: the classic tree-doubling tour, at most twice the optimum
on metric instances.

The tree is built on the dense matrix, or by :func:`planner.sparse.euclidean_mst` for
large point sets (the same tree: see :mod:`planner.mst`).
"""

from __future__ import annotations

from planner.mst import preorder, prim_dense
from planner.problem import Endpoints, Problem
from planner.route import planner_algorithm


@planner_algorithm("prim")
def prim(problem: Problem, endpoints: Endpoints, start: int | None) -> list[int]:
    """Plan a route as the preorder walk of Prim's minimum spanning tree.

    Called as every planner (:func:`planner.route.planner_algorithm`):
    ``prim(problem, endpoints="free", start=None) -> Route``.
    """
    root = 0 if start is None else start
    if problem.dense_is_cheap():
        tree = prim_dense(problem, root)
    else:
        from planner import sparse

        tree = sparse.euclidean_mst(problem)
    weight = dict(zip(tree.edges, tree.weights))
    # A free path is reported from its lower-index end; the walk itself starts at root.
    return preorder(problem.n, tree.edges, root, lambda u, v: weight[(u, v) if u < v else (v, u)])
