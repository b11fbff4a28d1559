"""Properties every planner's route has, on random instances (hypothesis)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner import ALGORITHMS, DistanceMatrix, Endpoints, best, exact, improved_prim, prim
from planner.problem import as_problem

# Integer grid coordinates provoke ties and coincident points on purpose.
coordinate = st.integers(min_value=0, max_value=12).map(float) | st.floats(0.0, 100.0, allow_nan=False)


def points(min_n: int, max_n: int):
    return st.integers(min_n, max_n).flatmap(
        lambda n: st.lists(st.tuples(coordinate, coordinate), min_size=n, max_size=n)
    ).map(lambda p: np.array(p, dtype=float))


endpoint_modes = st.sampled_from(list(Endpoints))
PROPERTY_SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# Lengths are sums of at most ~25 float distances: agreement to 1e-9 relative.
REL = 1e-9


def _start(data, n: int, mode: Endpoints):
    return None if mode is Endpoints.FREE else data.draw(st.integers(0, n - 1), label="start")


@PROPERTY_SETTINGS
@given(p=points(2, 11), mode=endpoint_modes, data=st.data())
def test_every_route_is_valid(p, mode, data):
    n = len(p)
    start = _start(data, n, mode)
    problem = as_problem(p)
    for name, algorithm in ALGORITHMS.items():
        route = algorithm(problem, mode, start)
        assert route.algorithm == name
        assert sorted(route.order) == list(range(n)), "visits each target once"
        assert route.endpoints is mode
        expected = problem.path_length(route.order, closed=mode is Endpoints.CLOSED)
        assert route.length == pytest.approx(expected, rel=REL, abs=1e-12)
        if mode is not Endpoints.FREE:
            assert route.order[0] == start, "starts at the start"
        assert route.n_edges == (n if mode is Endpoints.CLOSED else n - 1)


@PROPERTY_SETTINGS
@given(p=points(2, 11), mode=endpoint_modes, data=st.data())
def test_exact_is_no_longer_than_best_no_longer_than_improved_prim(p, mode, data):
    start = _start(data, len(p), mode)
    opt, b, ip = exact(p, mode, start), best(p, mode, start), improved_prim(p, mode, start)
    assert opt.length <= b.length * (1 + REL)
    assert b.length <= ip.length * (1 + REL)
    assert opt.length <= prim(p, mode, start).length * (1 + REL)


@settings(max_examples=25, deadline=None)
@given(p=points(17, 40), mode=endpoint_modes, data=st.data())
def test_best_refines_improved_prim_beyond_the_exact_limit(p, mode, data):
    start = _start(data, len(p), mode)
    b, ip = best(p, mode, start), improved_prim(p, mode, start)
    assert sorted(b.order) == list(range(len(p)))
    assert b.length <= ip.length * (1 + REL)
    if mode is not Endpoints.FREE:
        assert b.order[0] == start


def test_closed_tours_close():
    p = np.random.default_rng(5).random((9, 2))
    problem = as_problem(p)
    for algorithm in ALGORITHMS.values():
        tour = algorithm(p, Endpoints.CLOSED, 4)
        path = problem.path_length(tour.order)
        closing = problem.dist(tour.order[-1], tour.order[0])
        assert tour.length == pytest.approx(path + closing, rel=REL)


def test_matrix_and_points_agree():
    p = np.random.default_rng(9).random((12, 3))
    d = DistanceMatrix(np.linalg.norm(p[:, None] - p[None], axis=-1))
    for algorithm in ALGORITHMS.values():
        a, b = algorithm(p), algorithm(d)
        assert a.order == b.order
        assert a.length == pytest.approx(b.length, rel=REL)


def test_exact_beats_brute_force_never_and_matches_it():
    from itertools import permutations

    p = np.random.default_rng(11).random((7, 2))
    problem = as_problem(p)
    for mode, start in ((Endpoints.FREE, None), (Endpoints.FIXED_START, 2), (Endpoints.CLOSED, 2)):
        closed = mode is Endpoints.CLOSED
        candidates = (
            perm for perm in permutations(range(7)) if start is None or perm[0] == start
        )
        brute = min(problem.path_length(perm, closed=closed) for perm in candidates)
        assert exact(p, mode, start).length == pytest.approx(brute, rel=REL)
