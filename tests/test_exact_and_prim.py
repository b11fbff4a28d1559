"""The exact solver's limits and timing-free behaviour, and the Prim preorder baseline."""

import numpy as np
import pytest

from paper_data import TABLE_2_MATRIX, v
from planner import EXACT_MAX_N, DistanceMatrix, Endpoints, PlannerError, best, exact, prim
from planner.best import BEST_EXACT_MAX_N


def test_exact_refuses_above_its_limit_at_once():
    p = np.random.default_rng(0).random((EXACT_MAX_N + 1, 2))
    with pytest.raises(PlannerError, match=f"limited to {EXACT_MAX_N}"):
        exact(p)


def test_exact_solves_16_targets():
    p = np.random.default_rng(16).random((16, 2))
    route = exact(p)
    assert sorted(route.order) == list(range(16))
    # No 2-opt move (segment reversal) can shorten an optimal path.
    o = list(route.order)
    for i in range(15):
        for j in range(i + 2, 16):
            cand = o[: i + 1] + o[i + 1 : j + 1][::-1] + o[j + 1 :]
            length = sum(np.linalg.norm(p[a] - p[b]) for a, b in zip(cand, cand[1:]))
            assert length >= route.length - 1e-12


def test_best_is_exact_up_to_its_limit():
    p = np.random.default_rng(3).random((BEST_EXACT_MAX_N, 2))
    assert best(p).order == exact(p).order


def test_prim_is_the_preorder_of_the_prim_tree_from_vertex_0():
    # Table 2's MST from V1: V1-V5, V5-V6, V6-V4, V1-V9, V4-V10, V6-V3, V3-V2, V10-V7, V4-V8.
    # Preorder from V1, lightest child first: V1 V5 V6 V4 V10 V7 V8 V3 V2 V9.
    route = prim(DistanceMatrix(TABLE_2_MATRIX))
    assert route.order == v(1, 5, 6, 4, 10, 7, 8, 3, 2, 9)
    assert route.algorithm == "prim"


def test_prim_from_a_fixed_start_walks_from_there():
    route = prim(DistanceMatrix(TABLE_2_MATRIX), Endpoints.FIXED_START, v(7)[0])
    # From V7: V10, then V4 (its only other neighbour), whose children are V6 (23.35)
    # and V8 (33.24): V6's subtree V5 V1 V9 then V3 V2 comes first.
    assert route.order == v(7, 10, 4, 6, 5, 1, 9, 3, 2, 8)


def test_prim_is_no_better_than_improved_prim_on_the_paper_example():
    d = DistanceMatrix(TABLE_2_MATRIX)
    assert prim(d).length > exact(d).length
