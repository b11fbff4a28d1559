"""Improved Prim: the paper's worked example step by step, step 3's reading, endpoint modes."""

import numpy as np
import pytest

from paper_data import TABLE_1_POINTS, TABLE_2_MATRIX, e, v
from planner import DistanceMatrix, Endpoints, exact, improved_prim, trace_improved_prim
from planner.mst import PrimTree, prim_dense
from planner.problem import as_problem

PAPER_ORDER = v(7, 10, 4, 6, 5, 1, 9, 2, 3, 8)
# Sum of the rounded Table 2 entries along that order.
PAPER_LENGTH = 30.07 + 26.17 + 23.35 + 17.12 + 14.87 + 23.85 + 30.02 + 28.23 + 41.00


@pytest.fixture(scope="module")
def table_2():
    return DistanceMatrix(TABLE_2_MATRIX)


def test_table_2_is_table_1_rounded():
    d = np.linalg.norm(TABLE_1_POINTS[:, None] - TABLE_1_POINTS[None], axis=-1)
    assert np.max(np.abs(np.round(d, 2) - TABLE_2_MATRIX)) < 1e-9


def test_step_1_lightest_edge_is_v1_v5(table_2):
    assert trace_improved_prim(table_2).first_edge == e(1, 5)


def test_step_2_mst_has_v4_and_v6_of_degree_3(table_2):
    trace = trace_improved_prim(table_2)
    mst = set(trace.mst)
    assert mst == {e(1, 5), e(5, 6), e(4, 6), e(1, 9), e(4, 10), e(3, 6), e(2, 3), e(7, 10), e(4, 8)}
    assert trace.mst[0] == e(1, 5)  # Prim grew it from the step-1 edge
    degree = np.bincount(np.array(list(mst)).ravel(), minlength=10)
    assert {i for i in range(10) if degree[i] > 2} == set(v(4, 6))
    assert all(degree[i] == 3 for i in v(4, 6))
    # The MST of this matrix is unique: a Prim from any single vertex gives the same tree.
    for root in range(10):
        assert set(prim_dense(as_problem(table_2), root).edges) == mst


def test_step_3_deletes_v4_v8_and_v3_v6_leaving_l(table_2):
    trace = trace_improved_prim(table_2)
    assert set(trace.deleted) == {e(4, 8), e(3, 6)}
    assert trace.ends == tuple(sorted(v(2, 3, 7, 8, 9)))


def test_steps_4_5_add_v2_v9_then_v3_v8(table_2):
    assert trace_improved_prim(table_2).added == (e(2, 9), e(3, 8))


def test_worked_example_route_and_length(table_2):
    route = improved_prim(table_2)
    assert route.order in (PAPER_ORDER, PAPER_ORDER[::-1])
    assert route.length == pytest.approx(234.68, abs=1e-9)
    assert route.length == pytest.approx(PAPER_LENGTH, abs=1e-9)
    assert route.algorithm == "improved_prim"
    assert route.time_s > 0


def test_worked_example_is_optimal(table_2):
    opt = exact(table_2)
    assert opt.order in (PAPER_ORDER, PAPER_ORDER[::-1])
    assert opt.length == pytest.approx(234.68, abs=1e-9)


def test_worked_example_on_the_exact_points_gives_the_same_order():
    route = improved_prim(TABLE_1_POINTS)
    assert route.order in (PAPER_ORDER, PAPER_ORDER[::-1])
    assert route.length == pytest.approx(234.669, abs=1e-3)


def _star_of_stars() -> DistanceMatrix:
    """Two adjacent vertices of degree 4 joined by an edge: the step-3 ambiguity.

    Hub 0 has leaves 2, 3, 4 at 0.6, 0.7, 0.95; hub 1 has leaves 5, 6, 7 at 1.2, 1.3, 1.4;
    the hubs are 1.0 apart; every other pair is far (5 and more), so the MST is the
    double star. At hub 0 the hub edge is its third lightest, so hub 0 marks it; at hub 1
    it is the lightest, so hub 1 alone would keep it.
    """
    d = np.full((8, 8), 5.0) + 0.01 * np.add.outer(np.arange(8), np.arange(8))
    for (i, j), w in {(0, 1): 1.0, (0, 2): 0.6, (0, 3): 0.7, (0, 4): 0.95,
                      (1, 5): 1.2, (1, 6): 1.3, (1, 7): 1.4}.items():
        d[i, j] = d[j, i] = w
    np.fill_diagonal(d, 0.0)
    return DistanceMatrix(d)


def test_step_3_literal_reading_when_two_hubs_are_neighbours():
    trace = trace_improved_prim(_star_of_stars())
    assert set(trace.mst) == {(0, 1), (0, 2), (0, 3), (0, 4), (1, 5), (1, 6), (1, 7)}
    # Hub 0 keeps (0, 2) and (0, 3), marks (0, 4) and the hub edge (0, 1); hub 1 keeps
    # (0, 1) and (1, 5), marks (1, 6) and (1, 7). Every marked edge goes.
    assert set(trace.deleted) == {(0, 4), (0, 1), (1, 6), (1, 7)}
    # Hub 1 is left with one edge, below the two it would have kept on its own; hub 0
    # keeps its two.
    assert 1 in trace.ends and 0 not in trace.ends
    assert sorted(trace.order) == list(range(8))


def test_ties_are_broken_by_vertex_index():
    # A unit square: all four sides tie, as do the two diagonals.
    square = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], dtype=float)
    trace = trace_improved_prim(square)
    assert trace.first_edge == (0, 1)
    assert trace.mst == ((0, 1), (0, 3), (1, 2))
    # Permuting nothing but re-running gives the identical result.
    assert trace_improved_prim(square) == trace


def test_fixed_start_keeps_the_start_at_an_end(table_2):
    for s in range(10):
        trace = trace_improved_prim(table_2, Endpoints.FIXED_START, s)
        route = improved_prim(table_2, Endpoints.FIXED_START, s)
        assert route.order[0] == s
        assert sorted(route.order) == list(range(10))
        # In step 3 the start keeps at most its lightest edge.
        kept = set(trace.mst) - set(trace.deleted)
        assert sum(s in edge for edge in kept) <= 1


def test_fixed_start_at_a_free_end_changes_nothing(table_2):
    # V7 ends the free route, so starting there gives the same path.
    assert improved_prim(table_2, Endpoints.FIXED_START, v(7)[0]).order == PAPER_ORDER


def test_closed_tour_joins_the_two_ends(table_2):
    trace = trace_improved_prim(table_2, Endpoints.CLOSED, 0)
    assert trace.closing_edge == e(7, 8)
    route = improved_prim(table_2, Endpoints.CLOSED, 0)
    assert route.order[0] == 0
    assert route.length == pytest.approx(234.68 + TABLE_2_MATRIX[6, 7], abs=1e-9)


def test_mst_weights_follow_the_edges(table_2):
    tree: PrimTree = prim_dense(as_problem(table_2), e(1, 5))
    for (i, j), w in zip(tree.edges, tree.weights):
        assert w == TABLE_2_MATRIX[i, j]
    assert sum(tree.weights) == pytest.approx(14.87 + 17.12 + 23.35 + 23.85 + 26.17 + 28.16 + 28.23 + 30.07 + 33.24)
