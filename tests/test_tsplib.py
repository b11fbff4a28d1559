"""``best`` on published TSPLIB and national instances, against their proven optima.

The instances and their optima are in ``tests/data/tsplib`` (its README names the source
of each). Tours are measured in each instance's own TSPLIB metric (rounded Euclidean,
ATT, GEO: ``tests/tsplib.py``), and up to n = 2,000 the search works on that same integer
matrix, so the results are exact and the same on every machine: a fixed number of kicks,
no time limit. ei8246 (8,246 targets) is searched on its coordinates (no 544 MB
matrix), in plain Euclidean distances, and measured in its metric. Time is measured in
``benchmarks/tsp_quality.py``, never here.
"""

from __future__ import annotations

import pytest
import tsplib

from planner import DistanceMatrix, best

# Kicks per target: a deterministic budget of about what the default time limit allows
# here at n = 1,000-2,000 (the benchmark's rows give the kicks made).
KICKS_PER_TARGET = 20
# The goal: within 1 % of the optimum. Measured with seed 0 (exact: integer
# lengths, seeded kicks), alpha-nearness candidates: 0.00 % on kroA100, ch130, qa194,
# gr202; 0.12 % att532, 0.17 % uy734, 0.09 % rat783, 0.28 % lu980, 0.54 % pr1002, 0.02 %
# d1655, 0.09 % mu1979 (with the 10 nearest neighbours as candidates, before: 0.95 %
# d1655 and 0.84 % mu1979).
GOAL_PERCENT = 1.0
# Largest instance searched on its integer matrix here.
MATRIX_MAX_N = 2000
# The goal at n = 10,000: within 2 % of LKH. LKH's tour is never shorter than the
# optimum, so 2 % over the optimum is the stricter check. At 2 n kicks ei8246 measured
# 0.95 % (margin 1.05 %; the default budget makes about 15 n kicks here).
LARGE_KICKS_PER_TARGET = 2
LARGE_GOAL_PERCENT = 2.0

SIZES = {name: tsplib.load(name).n for name in tsplib.optima()}


@pytest.mark.parametrize("name", ["att48", "ulysses16", "ch130"])
def test_the_metrics_give_the_published_optimal_tours_their_published_lengths(name):
    # One instance per metric (ATT, GEO, EUC_2D), with TSPLIB's optimal tour.
    instance = tsplib.load(name)
    tour = tsplib.load_tour(name)
    assert sorted(tour.tolist()) == list(range(instance.n))
    assert instance.tour_length(tour) == instance.optimum


@pytest.mark.parametrize("name", sorted((n for n in SIZES if 100 <= SIZES[n] <= MATRIX_MAX_N), key=SIZES.get))
def test_within_one_percent_of_the_published_optimum(name):
    instance = tsplib.load(name)
    d = instance.matrix()
    route = best(DistanceMatrix(d), "closed", 0, kicks=KICKS_PER_TARGET * instance.n, seed=0)
    assert sorted(route.order) == list(range(instance.n))
    gap_percent = 100.0 * (instance.tour_length(route.order, d) / instance.optimum - 1.0)
    assert 0.0 <= gap_percent <= GOAL_PERCENT, f"{name}: {gap_percent:.2f} % over the optimum"


def test_ei8246_within_two_percent_of_the_published_optimum():
    instance = tsplib.load("ei8246")
    route = best(instance.coords, "closed", 0, kicks=LARGE_KICKS_PER_TARGET * instance.n, seed=0)
    assert sorted(route.order) == list(range(instance.n))
    gap_percent = 100.0 * (instance.tour_length(route.order) / instance.optimum - 1.0)
    assert 0.0 <= gap_percent <= LARGE_GOAL_PERCENT, f"ei8246: {gap_percent:.2f} % over the optimum"
