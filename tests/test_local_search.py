"""2-opt + Or-opt local search with kicks: validity, optimality on small cases, determinism."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.local_search import refine
from planner.problem import DistanceMatrix, Endpoints, PlannerError, as_problem

# Lengths here are sums of at most a few hundred edges of unit-scale length: relative
# rounding stays far below this.
REL_TOL = 1e-9


def length(problem, order, endpoints) -> float:
    return problem.path_length(order, closed=Endpoints(endpoints) is Endpoints.CLOSED)


def brute_force_length(problem, endpoints, start) -> float:
    """Optimal length by enumerating every order (n <= 8), vectorised over permutations."""
    d = problem.matrix()
    n = problem.n
    if endpoints is Endpoints.FREE:
        perms = np.array(list(itertools.permutations(range(n))))
    else:
        rest = [v for v in range(n) if v != start]
        tails = np.array(list(itertools.permutations(rest)))
        perms = np.column_stack([np.full(len(tails), start), tails])
    lengths = d[perms[:, :-1], perms[:, 1:]].sum(axis=1)
    if endpoints is Endpoints.CLOSED:
        lengths += d[perms[:, -1], perms[:, 0]]
    return float(lengths.min())


def initial_order(rng, n, endpoints, start):
    order = rng.permutation(n)
    if endpoints is not Endpoints.FREE:
        order = np.concatenate([[start], order[order != start]])
    return order


def assert_valid(result, n, endpoints, start):
    assert isinstance(result, np.ndarray) and result.dtype == np.intp
    assert sorted(result.tolist()) == list(range(n)), "not a permutation"
    if endpoints is not Endpoints.FREE:
        assert result[0] == start


@st.composite
def instances(draw):
    n = draw(st.integers(4, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    endpoints = draw(st.sampled_from(list(Endpoints)))
    dim = draw(st.sampled_from([2, 3]))
    rng = np.random.default_rng(seed)
    points = rng.random((n, dim)) * 1000.0  # metres
    start = None if endpoints is Endpoints.FREE else int(rng.integers(n))
    return points, endpoints, start, initial_order(rng, n, endpoints, start)


@settings(max_examples=60, deadline=None)
@given(instances(), st.sampled_from([0, 30]))
def test_valid_route_never_longer_than_input(instance, kicks):
    points, endpoints, start, order = instance
    problem = as_problem(points)
    result = refine(problem, order, endpoints, start, kicks=kicks, seed=1)
    assert_valid(result, problem.n, endpoints, start)
    before, after = length(problem, order, endpoints), length(problem, result, endpoints)
    assert after <= before * (1 + REL_TOL)


@pytest.mark.parametrize("endpoints", list(Endpoints))
@pytest.mark.parametrize("seed", range(6))
def test_finds_the_optimum_of_seven_random_points(endpoints, seed):
    rng = np.random.default_rng(100 + seed)
    problem = as_problem(rng.random((7, 2)) * 100.0)
    start = None if endpoints is Endpoints.FREE else int(rng.integers(7))
    order = initial_order(rng, 7, endpoints, start)
    result = refine(problem, order, endpoints, start, seed=seed)
    assert_valid(result, 7, endpoints, start)
    optimum = brute_force_length(problem, endpoints, start)
    assert length(problem, result, endpoints) == pytest.approx(optimum, rel=REL_TOL)


@pytest.mark.parametrize("endpoints", list(Endpoints))
def test_distance_matrix_input_reaches_the_optimum(endpoints):
    # Manhattan distances between grid-ish points: a metric that is not Euclidean.
    rng = np.random.default_rng(7)
    p = rng.integers(0, 20, size=(8, 2)).astype(float) + rng.random((8, 2)) * 0.1
    matrix = np.abs(p[:, None, :] - p[None, :, :]).sum(axis=2)
    problem = as_problem(DistanceMatrix(matrix))
    start = None if endpoints is Endpoints.FREE else 5
    order = initial_order(rng, 8, endpoints, start)
    result = refine(problem, order, endpoints, start, kicks=200, seed=3)
    assert_valid(result, 8, endpoints, start)
    optimum = brute_force_length(problem, endpoints, start)
    assert length(problem, result, endpoints) == pytest.approx(optimum, rel=REL_TOL)


def test_distance_matrix_and_points_agree():
    """The same instance as points and as a matrix gives the same route."""
    rng = np.random.default_rng(11)
    points = rng.random((60, 2)) * 500.0
    order = rng.permutation(60)
    problem = as_problem(points)
    as_matrix = as_problem(DistanceMatrix(problem.matrix()))
    from_points = refine(problem, order, Endpoints.FREE, kicks=300, seed=2)
    from_matrix = refine(as_matrix, order, Endpoints.FREE, kicks=300, seed=2)
    # Identical up to the last bit of a distance (hypot vs numpy), which can tip a tie.
    expected = length(problem, from_points, "free")
    assert length(problem, from_matrix, "free") == pytest.approx(expected, rel=1e-6)


def line_problem(n, seed):
    rng = np.random.default_rng(seed)
    x_m = np.sort(rng.random(n)) * 1000.0
    return as_problem(np.column_stack([x_m, np.zeros_like(x_m)])), x_m[-1] - x_m[0], rng


def test_reversed_segments_on_a_line_are_straightened_by_plain_local_search():
    problem, span_m, _ = line_problem(200, 5)
    order = np.arange(200)
    for lo, hi in [(0, 17), (20, 60), (61, 62), (90, 150), (170, 200)]:
        order[lo:hi] = order[lo:hi][::-1]
    result = refine(problem, order, Endpoints.FREE, kicks=0)
    assert result.tolist() in (list(range(200)), list(range(199, -1, -1)))
    assert length(problem, result, "free") == pytest.approx(span_m, rel=REL_TOL)


def test_scrambled_points_on_a_line_become_the_straight_line():
    # Plain local search can stall here: on a line the triangle inequality is tight, so
    # a zigzag can have no strictly improving 2-opt or Or-opt move. The kicks get out.
    problem, span_m, rng = line_problem(300, 6)
    order = rng.permutation(300)
    free = refine(problem, order, Endpoints.FREE)
    assert free.tolist() in (list(range(300)), list(range(299, -1, -1)))
    assert length(problem, free, "free") == pytest.approx(span_m, rel=REL_TOL)
    closed = refine(problem, order, Endpoints.CLOSED, 0)
    assert length(problem, closed, "closed") == pytest.approx(2 * span_m, rel=REL_TOL)


def test_fixed_start_inside_a_line_goes_to_the_nearer_end_first():
    problem, _, rng = line_problem(101, 9)
    x_m = problem.points[:, 0]
    start = 30  # nearer the left end
    order = initial_order(rng, 101, Endpoints.FIXED_START, start)
    result = refine(problem, order, Endpoints.FIXED_START, start)
    expected_m = (x_m[start] - x_m[0]) + (x_m[-1] - x_m[0])
    assert result[0] == start
    assert length(problem, result, "fixed_start") == pytest.approx(expected_m, rel=REL_TOL)


def reversal_gains(d, order, closed):
    """Largest gain of any segment reversal (all 2-opt moves; on a path also end moves)."""
    n = len(order)
    cost = lambda o: d[o[:-1], o[1:]].sum() + (d[o[-1], o[0]] if closed else 0.0)  # noqa: E731
    base, best = cost(order), 0.0
    for i in range(1 if closed else 0, n - 1):
        for j in range(i + 1, n):
            o = order.copy()
            o[i : j + 1] = o[i : j + 1][::-1]
            best = max(best, base - cost(o))
    return best


def or_opt_gains(d, order, closed):
    """Largest gain of moving any 1-3 vertex segment elsewhere, either way round."""
    n = len(order)
    cost = lambda o: d[o[:-1], o[1:]].sum() + (d[o[-1], o[0]] if closed else 0.0)  # noqa: E731
    base, best = cost(order), 0.0
    for m in (1, 2, 3):
        for i in range(n - m + 1):
            seg, rest = order[i : i + m], np.concatenate([order[:i], order[i + m :]])
            for k in range(len(rest) + 1):
                for piece in (seg, seg[::-1]):
                    o = np.concatenate([rest[:k], piece, rest[k:]])
                    best = max(best, base - cost(o))
    return best


@pytest.mark.parametrize("endpoints", [Endpoints.FREE, Endpoints.CLOSED])
@pytest.mark.parametrize("seed", range(3))
def test_plain_local_search_ends_in_a_two_opt_and_or_opt_optimum(endpoints, seed):
    # With 11 vertices the 10-neighbour candidate lists hold every vertex, so "no
    # improving move from the candidates" means "no improving move at all".
    rng = np.random.default_rng(seed)
    problem = as_problem(rng.random((11, 2)))
    start = None if endpoints is Endpoints.FREE else 0
    result = refine(problem, initial_order(rng, 11, endpoints, start), endpoints, start, kicks=0)
    d, closed = problem.matrix(), endpoints is Endpoints.CLOSED
    assert reversal_gains(d, result, closed) <= 1e-12
    assert or_opt_gains(d, result, closed) <= 1e-12


def test_kicks_improve_on_plain_local_search():
    rng = np.random.default_rng(21)
    problem = as_problem(rng.random((400, 2)) * 1000.0)
    order = rng.permutation(400)
    plain = length(problem, refine(problem, order, Endpoints.FREE, kicks=0), "free")
    kicked = length(problem, refine(problem, order, Endpoints.FREE, kicks=1000), "free")
    # LKH (elkai 2.0, RUNS = 1, the open path through a zero-distance dummy city, on
    # centimetres) finds 14,615 m here. The plain descent ends 1.5 % above it, and a
    # thousand kicks (2.5 per vertex) at 0.11 %: at least 1 % shorter than the plain
    # descent (measured 1.38 %) and within 1 % of LKH (margin 0.9 %).
    lkh_m = 14615.0
    assert kicked < plain * 0.99
    assert kicked < lkh_m * 1.01


def test_same_seed_same_route():
    rng = np.random.default_rng(3)
    problem = as_problem(rng.random((300, 2)) * 1000.0)
    order = rng.permutation(300)
    start = int(order[0])
    first, again = (refine(problem, order, "fixed_start", start, kicks=1000, seed=4) for _ in "ab")
    np.testing.assert_array_equal(first, again)


def test_more_kicks_with_the_same_seed_are_never_longer():
    # A longer run replays the shorter run's kicks first, then only accepts non-increases.
    rng = np.random.default_rng(12)
    problem = as_problem(rng.random((150, 2)) * 1000.0)
    order = rng.permutation(150)
    routes = [refine(problem, order, "closed", 0, kicks=k, seed=5) for k in (0, 100, 400)]
    lengths = [length(problem, route, "closed") for route in routes]
    assert lengths[0] >= lengths[1] >= lengths[2]


def test_time_limit_still_returns_a_valid_route():
    rng = np.random.default_rng(4)
    problem = as_problem(rng.random((2000, 2)))
    order = rng.permutation(2000)
    result = refine(problem, order, Endpoints.CLOSED, 0, time_limit_s=0.05)
    assert_valid(result, 2000, Endpoints.CLOSED, 0)
    assert length(problem, result, "closed") <= length(problem, order, "closed")


@pytest.mark.parametrize("endpoints", list(Endpoints))
@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_tiny_instances(endpoints, n):
    rng = np.random.default_rng(n)
    problem = as_problem(rng.random((n, 2)))
    start = None if endpoints is Endpoints.FREE else n - 1
    order = initial_order(rng, n, endpoints, start)
    result = refine(problem, order, endpoints, start)
    assert_valid(result, n, endpoints, start)
    optimum = brute_force_length(problem, endpoints, start)
    assert length(problem, result, endpoints) == pytest.approx(optimum, rel=REL_TOL)


def test_coincident_points_give_zero_length():
    problem = as_problem(np.ones((20, 2)))
    result = refine(problem, np.arange(20)[::-1], Endpoints.FREE)
    assert_valid(result, 20, Endpoints.FREE, None)
    assert length(problem, result, "free") == 0.0


def test_fixed_start_route_given_backwards_is_accepted():
    rng = np.random.default_rng(8)
    problem = as_problem(rng.random((30, 2)))
    order = initial_order(rng, 30, Endpoints.FIXED_START, 4)[::-1]
    assert refine(problem, order, Endpoints.FIXED_START, 4, kicks=10)[0] == 4


@pytest.mark.parametrize(
    "order, endpoints, start",
    [
        ([0, 1, 1, 3], Endpoints.FREE, None),  # a repeated vertex
        ([0, 1, 2], Endpoints.FREE, None),  # a missing vertex
        ([1, 0, 2, 3], Endpoints.FIXED_START, 2),  # does not start (or end) at the start
        ([0, 1, 2, 3], Endpoints.FREE, 0),  # a start for free endpoints
    ],
)
def test_bad_requests_raise(order, endpoints, start):
    problem = as_problem(np.eye(4))
    with pytest.raises(PlannerError):
        refine(problem, order, endpoints, start)


@pytest.mark.parametrize("endpoints", list(Endpoints))
def test_search_bookkeeping_stays_exact(endpoints):
    """White box: positions and the tracked length change stay exact through the
    descent, 500 kicks and their undos.

    The final never-longer guard in refine would hide a bookkeeping error; this does not.
    """
    from planner import local_search as ls

    rng = np.random.default_rng(13)
    problem = as_problem(rng.random((300, 2)) * 1000.0)
    start = None if endpoints is Endpoints.FREE else 7
    order = initial_order(rng, 300, endpoints, start)
    search = ls._Search(problem, order, endpoints, start)
    search.run(500, seed=0, deadline=np.inf)

    np.testing.assert_array_equal(search.pos[search.tour], np.arange(len(search.tour)))
    result = search.order()
    assert_valid(result, 300, endpoints, start)
    change = length(problem, result, endpoints) - length(problem, order, endpoints)
    assert search.fs[ls._CHANGE] == pytest.approx(change, rel=1e-9)
    assert search.st[ls._OVERFLOW] == 0


INTERPRETED = """
import json, sys
import numpy as np
from numba import config
assert config.DISABLE_JIT
sys.path.insert(0, {tests!r})
from test_local_search import compiled_cases
print(json.dumps(compiled_cases()))
"""


def compiled_cases() -> list[list[int]]:
    """Routes of 25 seeded points in every endpoint mode, 40 kicks each."""
    rng = np.random.default_rng(17)
    problem = as_problem(rng.random((25, 2)) * 100.0)
    return [refine(problem, initial_order(rng, 25, e, s), e, s, kicks=40, seed=2).tolist()
            for e, s in ((Endpoints.FREE, None), (Endpoints.FIXED_START, 3), (Endpoints.CLOSED, 5))]


def test_interpreted_search_gives_the_compiled_routes():
    """With NUMBA_DISABLE_JIT=1 (for debugging) the same functions run in the interpreter
    and must give exactly the compiled routes."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    tests = str(Path(__file__).resolve().parent)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1",
               PYTHONPATH=os.pathsep.join([str(Path(tests).parent), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", INTERPRETED.format(tests=tests)], env=env,
                         capture_output=True, text=True, timeout=300, check=True)
    assert json.loads(out.stdout) == compiled_cases()


def test_cli_time_limit_reaches_the_search_and_a_negative_one_is_refused(tmp_path, monkeypatch, capsys):
    import importlib

    from planner.cli import main

    module = importlib.import_module("planner.best")  # the name planner.best is the function
    seen = []
    search = module.refine
    monkeypatch.setattr(module, "refine", lambda *a, **kw: seen.append(kw["time_limit_s"]) or search(*a, **kw))
    rng = np.random.default_rng(5)
    targets = "".join(f"  - {{name: T{i}, x: {x:.1f}, y: {y:.1f}}}\n" for i, (x, y) in enumerate(rng.random((20, 2)) * 500))
    scenario = tmp_path / "twenty.yaml"
    scenario.write_text("targets:\n" + targets)
    assert main([str(scenario), "-a", "best", "--time-limit", "0.25", "--json"]) == 0
    # best's cap covers improved Prim too: the search gets what is left of the 0.25 s.
    assert len(seen) == 1 and 0.0 < seen[0] <= 0.25
    assert main([str(scenario), "-a", "best", "--time-limit", "-1"]) == 2
    assert capsys.readouterr().err.strip().endswith("time limit must be a number of seconds >= 0, got -1.0")


def test_stats_count_the_kicks_and_say_why_the_search_stopped():
    from planner.local_search import stall_kicks

    rng = np.random.default_rng(8)
    problem = as_problem(rng.random((60, 2)) * 1000.0)
    order = rng.permutation(60)
    fixed = {}
    refine(problem, order, Endpoints.CLOSED, 0, kicks=300, stats=fixed)
    assert fixed["kicks"] == 300 and fixed["stopped"] == "kicks"
    default = {}
    refine(problem, order, Endpoints.CLOSED, 0, time_limit_s=np.inf, stats=default)
    # 60 targets stall long before any limit: at least stall_kicks(60) kicks, the last
    # stall_kicks(60) of them without an improvement.
    assert default["stopped"] == "stall" and default["kicks"] >= stall_kicks(60)
    assert min(default["setup_s"], default["descent_s"], default["kicks_s"]) >= 0.0


def _alpha_by_brute_force(w: np.ndarray) -> np.ndarray:
    """alpha(i, j) = w(i, j) - (the longest edge on the MST path i..j), from scipy's MST."""
    from scipy.sparse.csgraph import minimum_spanning_tree

    n = len(w)
    tree = minimum_spanning_tree(w).toarray()
    tree = np.maximum(tree, tree.T)
    alpha = np.empty((n, n))
    for i in range(n):  # the longest edge on the path from i, by a walk over the tree
        beta, stack, seen = np.full(n, -np.inf), [i], {i}
        while stack:
            u = stack.pop()
            for v in np.flatnonzero(tree[u]):
                if v not in seen:
                    seen.add(v)
                    beta[v] = max(beta[u], tree[u, v])
                    stack.append(v)
        alpha[i] = w[i] - beta
    return alpha


def test_alpha_nearest_candidates_agree_with_the_definition():
    from planner.local_search import _alpha_nearest

    rng = np.random.default_rng(2)
    n, k = 25, 5
    p = rng.random((n, 2))
    pi = rng.normal(0.0, 0.05, n)  # penalties, as the ascent leaves them
    w = np.linalg.norm(p[:, None] - p[None], axis=-1) + pi[:, None] + pi[None, :]
    np.fill_diagonal(w, 0.0)
    i, j = np.triu_indices(n, 1)
    got = _alpha_nearest(i.astype(np.int64), j.astype(np.int64), w[i, j], n, k)
    alpha = _alpha_by_brute_force(w + 10.0 * (1.0 - np.eye(n)))  # shift keeps w > 0 for scipy
    for v in range(n):
        others = [u for u in range(n) if u != v]
        expected = sorted(others, key=lambda u: (round(alpha[v, u], 12), w[v, u]))[:k]
        assert got[v].tolist() == expected


def test_the_ascent_raises_the_one_tree_bound_below_the_optimum():
    from planner.exact import exact
    from planner.local_search import ASCENT_ITERATIONS, _ascent, _one_tree

    rng = np.random.default_rng(6)
    n = 12
    problem = as_problem(rng.random((n, 2)))
    optimum = length(problem, exact(problem, Endpoints.CLOSED, 0).order, "closed")
    i, j = (a.astype(np.int64) for a in np.triu_indices(n, 1))
    c = problem.matrix()[i, j]
    deg, in_tree = np.zeros(n, dtype=np.int64), np.zeros(len(c), dtype=np.int8)
    plain = _one_tree(i, j, c, n, deg, in_tree, np.argsort(c))
    pi = _ascent(i, j, c, n, ASCENT_ITERATIONS, optimum / n)
    w = c + pi[i] + pi[j]
    bound = _one_tree(i, j, w, n, deg, in_tree, np.argsort(w)) - 2.0 * pi.sum()
    # Held and Karp (1970): every 1-tree bound is a lower bound of the optimal tour.
    # Measured: 0.831 of the optimum without penalties, 1.000 with (the ascent ends on a
    # 1-tree that is the optimal tour); at least 0.95 asked (margin 0.05).
    assert plain < 0.95 * optimum < bound <= optimum * (1.0 + REL_TOL)
