"""The paper's "original algorithm": a route read off the plain Prim tree.

The paper compares against a route derived from Prim's MST without saying how the
route is read off the tree. Here it is the usual reading: Prim grows the tree from a
start vertex (vertex 0, the first target listed, or the fixed start), and the route is
the depth-first preorder of that tree from the same vertex, children visited lightest
edge first (ties by the key ``(w, i, j)``). Every vertex appears once in the order it is
first reached; the jumps back up the tree become straight legs. For a closed tour the
route returns to the start: the classic tree-doubling tour, at most twice the optimum
on metric instances.

The tree is built on the dense matrix, or from the Delaunay triangulation for large
point sets (the same tree: see :mod:`planner.mst`).
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from planner.mst import preorder, prim_dense
from planner.problem import DistanceMatrix, Endpoints, Problem, prepare
from planner.route import Route, make_route, timed

ALGORITHM = "prim"


@timed
def prim(
    problem: ArrayLike | DistanceMatrix | Problem,
    endpoints: Endpoints | str = Endpoints.FREE,
    start: int | None = None,
) -> Route:
    """Plan a route as the preorder walk of Prim's minimum spanning tree.

    Args:
        problem: ``(n, d)`` points or a :class:`DistanceMatrix`.
        endpoints: free path, fixed start, or closed tour.
        start: the start vertex for ``FIXED_START`` and ``CLOSED`` (default 0).

    Returns:
        The route, with its length and compute time.
    """
    p, endpoints, s = prepare(problem, endpoints, start)
    root = 0 if s is None else s
    if p.dense_is_cheap():
        tree = prim_dense(p, root)
    else:
        from planner import sparse

        tree = sparse.euclidean_mst(p)
    weight = dict(zip(tree.edges, tree.weights))
    order = preorder(p.n, tree.edges, root, lambda u, v: weight[(u, v) if u < v else (v, u)])
    # A free path is reported from its lower-index end; the walk itself starts at root.
    return make_route(p, order, ALGORITHM, endpoints, s)
