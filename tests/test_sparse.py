"""The sparse improved Prim (Boruvka MST over a k-d tree, k-d-tree joins) against the dense version."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import Delaunay

import planner.problem
from planner import DistanceMatrix, Endpoints, PlannerError, improved_prim, prim, sparse
from planner import trace_improved_prim
from planner.geodesy import LocalENU
from planner.mst import lightest_edge, prim_dense
from planner.problem import as_problem

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _dense_mst(pts):
    p = as_problem(pts)
    return prim_dense(p, lightest_edge(p.matrix()))


def _assert_same_mst(pts):
    dense, tree = _dense_mst(pts), sparse.euclidean_mst(as_problem(pts))
    assert set(tree.edges) == set(dense.edges)
    assert tree.start_edge == dense.start_edge == tree.edges[0]
    assert tree.root == tree.start_edge[0]
    assert all(i < j for i, j in tree.edges)
    # Kruskal order: ascending by the strict key (w, i, j); weights as in the matrix.
    keys = [(w, *e) for e, w in zip(tree.edges, tree.weights)]
    assert keys == sorted(keys)
    m = as_problem(pts).matrix()
    assert tree.weights == tuple(float(m[i, j]) for i, j in tree.edges)


def _assert_same_trace(pts, mode, start=None):
    a = trace_improved_prim(pts, mode, start, method="dense")
    b = trace_improved_prim(pts, mode, start, method="sparse")
    assert b.order == a.order
    assert b.added == a.added
    assert b.first_edge == a.first_edge
    assert set(b.mst) == set(a.mst)
    assert (b.deleted, b.ends, b.closing_edge) == (a.deleted, a.ends, a.closing_edge)


# Small integer grids force ties and duplicate points; floats are the generic case.
def _points(dim: int, max_n: int = 60):
    # Rounded to micrometres: separations below ~1e-154 square to zero in float64, which
    # makes distinct points coincide in the metric, a case of no physical meaning.
    coord = st.integers(0, 6).map(float) | st.floats(-50.0, 50.0, allow_nan=False).map(lambda x: round(x, 6))
    row = st.tuples(*[coord] * dim)
    return st.lists(row, min_size=2, max_size=max_n).map(lambda p: np.array(p, dtype=float))


def _grid(dim: int, side: int, max_n: int = 80):
    row = st.tuples(*[st.integers(0, side).map(float)] * dim)
    return st.lists(row, min_size=2, max_size=max_n).map(lambda p: np.array(p, dtype=float))


@SETTINGS
@given(pts=st.sampled_from([1, 2, 3]).flatmap(_points))
def test_mst_matches_dense_on_mixed_points(pts):
    _assert_same_mst(pts)


@SETTINGS
@given(pts=st.sampled_from([2, 3]).flatmap(lambda d: _grid(d, 4)))
def test_mst_matches_dense_on_grids_with_ties_and_duplicates(pts):
    _assert_same_mst(pts)


@SETTINGS
@given(pts=_grid(2, 8), z=st.sampled_from([0.0, 3.5]))
def test_mst_matches_dense_on_coplanar_3d_points(pts, z):
    flat = np.column_stack([pts, np.full(len(pts), z)])
    _assert_same_mst(flat)


def test_mst_matches_dense_on_tilted_planes_lines_and_4d():
    rng = np.random.default_rng(7)
    basis = rng.normal(size=(2, 3))
    _assert_same_mst(rng.random((400, 2)) @ basis + [5.0, -2.0, 1.0])  # a tilted plane
    _assert_same_mst(np.outer(rng.random(300), [0.1, 0.2, 0.3]) + 1.0)  # a line in 3-D
    _assert_same_mst(np.outer(rng.integers(0, 50, 300), [1.0, 2.0]))  # a line, duplicates
    _assert_same_mst(rng.random((300, 1)))
    _assert_same_mst(rng.random((200, 4)))
    thin = rng.random((400, 3))
    thin[:, 2] *= 1e-12  # nearly flat: 1e-12 thick
    _assert_same_mst(thin)


@pytest.mark.parametrize(
    "pts",
    [
        [[0.0, 0.0], [1.0, 1.0]],
        [[0.0, 0.0], [0.0, 0.0]],
        [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
        [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
        [[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]],
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
    ],
)
def test_tiny_instances(pts):
    pts = np.array(pts)
    _assert_same_mst(pts)
    for mode in Endpoints:
        for start in [None] if mode is Endpoints.FREE else range(len(pts)):
            _assert_same_trace(pts, mode, start)


def test_near_duplicates_are_joined_exactly():
    # Distinct points 1e-17 and 3e-16 apart beside an extent of 1: below any geometric
    # predicate's tolerance, but the tree search needs only distances.
    rng = np.random.default_rng(3)
    pts = rng.random((500, 2))
    pts[1] = pts[0] + [1e-17, 0.0]
    pts[2] = pts[0] + [0.0, 3e-16]
    _assert_same_mst(pts)
    _assert_same_trace(pts, Endpoints.FREE)


def test_mst_matches_dense_on_targets_over_the_curved_earth():
    # Targets at h = 0 over 0.1 deg (about 9 x 11 km) at Kaifeng: in ENU a slab about
    # 10 m thick, nearly cospherical (the case that took Qhull's 3-D Delaunay 94 s at
    # n = 100,000); and the same area with heights 0-50 m, a real 3-D set.
    rng = np.random.default_rng(21)
    enu = LocalENU(114.3194, 34.8249)
    lon, lat = 114.3194 + 0.1 * rng.random(2000), 34.8249 + 0.1 * rng.random(2000)
    flat = enu.to_enu(lon, lat, 0.0)
    assert np.ptp(flat[:, 2]) > 5.0, "the Earth's curvature, not a plane"
    _assert_same_mst(flat)
    _assert_same_mst(enu.to_enu(lon, lat, 50.0 * rng.random(2000)))


def test_mst_matches_dense_on_far_clusters_and_deep_trees(monkeypatch):
    # Two dense clusters 1e6 apart: the last round's edge is long, every other point's
    # search is pruned by its own component; one point per leaf makes the tree deepest.
    rng = np.random.default_rng(4)
    pts = np.concatenate([rng.random((300, 3)), rng.random((300, 3)) + [1e6, 0.0, 0.0]])
    _assert_same_mst(pts)
    monkeypatch.setattr(sparse, "_LEAF_SIZE", 1)
    _assert_same_mst(pts)
    _assert_same_mst(rng.integers(0, 5, (300, 2)).astype(float))  # ties and duplicates


def test_mst_matches_scipys_delaunay_mst_beyond_the_dense_size():
    # 20,000 points, too many for the dense reference (3.2 GB): an independent exact tree
    # instead, scipy's MST over scipy's 2-D Delaunay edges (the Euclidean MST lies in the
    # Delaunay graph; uniform random floats have neither ties nor cocircular quadruples).
    pts = _instance("uniform", 20_000, seed=9)
    tri = Delaunay(pts).simplices
    a = np.concatenate([tri[:, 0], tri[:, 1], tri[:, 2]])
    b = np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0]])
    key = np.unique(np.minimum(a, b) * 20_000 + np.maximum(a, b))  # each edge once (a sparse matrix adds repeats)
    i, j = key // 20_000, key % 20_000
    w = np.linalg.norm(pts[i] - pts[j], axis=1)
    ref = minimum_spanning_tree(coo_matrix((w, (i, j)), shape=(20_000, 20_000))).tocoo()
    expected = set(zip(np.minimum(ref.row, ref.col).tolist(), np.maximum(ref.row, ref.col).tolist()))
    assert set(sparse.euclidean_mst(as_problem(pts)).edges) == expected


def test_compiled_distance_is_dist_many_bit_for_bit():
    # The tree search decides ties with its own compiled sum of squares: it must be
    # dist_many's exactly (no reordering, no fused multiply-add), in every dimension.
    rng = np.random.default_rng(8)
    for d in (1, 2, 3, 5):
        pts = rng.normal(size=(400, d)) * 10.0 ** rng.integers(-3, 7, (400, 1))
        i, j = rng.integers(0, 400, 5000), rng.integers(0, 400, 5000)
        compiled = np.array([sparse._dist(pts, a, b) for a, b in zip(i, j)])
        assert np.array_equal(compiled, as_problem(pts).dist_many(i, j))


def _instance(kind: str, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "uniform":
        return rng.random((n, 2)) * 1000.0
    if kind == "clustered":
        centres = rng.random((8, 2)) * 1000.0
        return centres[rng.integers(0, 8, n)] + rng.normal(0.0, 10.0, (n, 2))
    if kind == "grid":  # many ties and duplicates
        return rng.integers(0, int(np.sqrt(n)), (n, 2)).astype(float)
    return rng.random((n, 3)) * 100.0


# The issue asks for the dense route up to n = 2,000.
SIZES = [("uniform", 50), ("uniform", 300), ("uniform", 2000), ("clustered", 2000)]


@pytest.mark.parametrize("mode", list(Endpoints))
@pytest.mark.parametrize(("kind", "n"), SIZES)
def test_route_matches_dense(kind, n, mode):
    pts = _instance(kind, n, seed=n)
    start = None if mode is Endpoints.FREE else n // 3
    _assert_same_trace(pts, mode, start)


@pytest.mark.parametrize("mode", list(Endpoints))
@pytest.mark.parametrize("kind", ["grid", "3d"])
def test_route_matches_dense_on_grids_and_3d(kind, mode):
    pts = _instance(kind, 600, seed=11)
    _assert_same_trace(pts, mode, None if mode is Endpoints.FREE else 5)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pts=st.sampled_from([2, 3]).flatmap(lambda d: _grid(d, 5, max_n=120)) | _points(2, 120),
    mode=st.sampled_from(list(Endpoints)),
    data=st.data(),
)
def test_route_matches_dense_on_random_instances(pts, mode, data):
    start = None if mode is Endpoints.FREE else data.draw(st.integers(0, len(pts) - 1))
    _assert_same_trace(pts, mode, start)


@pytest.mark.parametrize("mode", list(Endpoints))
def test_join_with_one_point_leaves_is_exact(monkeypatch, mode):
    # The deepest k-d trees: every search crosses many nodes whose ends have filled up.
    monkeypatch.setattr(sparse, "_LEAF_SIZE", 1)
    for kind in ("uniform", "grid", "3d"):
        start = None if mode is Endpoints.FREE else 0
        _assert_same_trace(_instance(kind, 400, seed=5), mode, start)


def test_auto_uses_sparse_above_the_dense_limit(monkeypatch):
    pts = _instance("uniform", 300, seed=2)
    cases = [(m, None if m is Endpoints.FREE else 4) for m in Endpoints]
    expected = [(improved_prim(pts, m, s).order, prim(pts, m, s).order) for m, s in cases]
    monkeypatch.setattr(planner.problem, "DENSE_LIMIT", 10)
    monkeypatch.setattr(planner.problem.Problem, "matrix", _no_matrix)
    assert [(improved_prim(pts, m, s).order, prim(pts, m, s).order) for m, s in cases] == expected


def _no_matrix(self):
    raise AssertionError("the sparse path must not build the dense matrix")


def test_large_instance_gives_a_valid_path():
    pts = _instance("uniform", 20_000, seed=1)
    trace = trace_improved_prim(pts, method="sparse")
    assert sorted(trace.order) == list(range(20_000))
    route = prim(pts)
    assert sorted(route.order) == list(range(20_000))


def test_sparse_needs_points():
    with pytest.raises(PlannerError):
        trace_improved_prim(DistanceMatrix(np.array([[0.0, 1.0], [1.0, 0.0]])), method="sparse")
