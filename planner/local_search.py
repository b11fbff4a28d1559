"""Route refinement: Lin-Kernighan and Or-opt local search, iterated with local kicks.

:func:`refine` improves any route (free path, fixed start or closed tour) without making
it longer. The search is compiled with numba (cached on disk by :func:`core.jit.njit_cached`;
with ``NUMBA_DISABLE_JIT=1`` the same functions run in the interpreter, slowly, for
debugging). Nothing in it is quadratic in ``n``.

Design
------
*One tour type for all endpoint modes.* An open path is a closed tour through one extra
vertex, the *depot*, at zero distance from every vertex: the two path ends are the
depot's tour neighbours, so a move through the depot moves an end of the path. For a
fixed start the depot-start edge gets length ``-M`` and no move may remove it, so the
path keeps its start. A closed tour needs no depot.

*Array tour.* ``tour[i]`` is the vertex at position ``i``, ``pos[v]`` its inverse. Every
move is a composition of path reversals, each done on the shorter side of the cycle
(reversing the complement gives the same cyclic tour), and a reversal is its own inverse:
undoing a move or a rejected kick replays its log backwards.

*Moves.* From a vertex ``t1`` and either tour neighbour ``t2``, a Lin-Kernighan chain of
2-opt steps (the standard LK step): add ``(t2, t3)`` for a candidate ``t3`` of ``t2``,
remove the tour edge ``(t3, t4)`` that keeps a Hamiltonian path, close with ``(t4, t1)``,
and go on from ``t4`` while the partial gain stays positive, up to ``LK_DEPTH`` steps,
keeping the best closed prefix. Every candidate ``t3`` is first tried as a plain 2-opt
move (one step, the first improving one is taken); otherwise one chain starts from the
best first step (largest removed minus added edge) and goes on greedily. An edge added in
a chain is never removed in it, and chains do not pass through the depot (its moves, the
path's ends, are plain 2-opt and Or-opt moves). Or-opt moves a segment of 1-3 vertices,
either way round, next to a candidate of its end; a segment is tried from both its ends
(from each end, the segment running away from it). A candidate too far to gain is
skipped; up to ``POOL + 1`` vertices the candidate lists hold every vertex, so a plain
descent there ends in a true 2-opt and Or-opt optimum.

*Candidates* (:func:`alpha_candidates`): the ``CANDIDATES`` alpha-nearest vertices
(Helsgaun 2000, section 4.1), not the nearest. ``alpha(i, j)`` is how much longer the
minimum 1-tree gets when it must hold the edge ``(i, j)``, under node penalties ``pi``
from a short subgradient ascent of the Held-Karp 1-tree bound. Clustered instances need
it: the 10 nearest neighbours miss 10 edges of LKH's d1655 tour and 15 of its mu1979
tour, the 8 alpha-nearest 6 and 7. Only the edges of the ``POOL`` nearest neighbours
and the MST are scored, so set-up is O(n log n) per ascent step.

*Don't-look bits.* A queue holds the vertices whose surroundings changed; a vertex leaves
it when no move from it improves the tour. The first descent starts with every vertex
queued; after a kick only the kick's six endpoints are.

*Kicks.* Iterated local search: a segment-local double bridge swaps two adjacent short
segments ``p A B q -> p B A q`` (each of 1 to ``KICK_SEGMENT_MAX`` vertices, at a random
tour position): three edges change, and neither Or-opt nor a short LK chain undoes it
unless a segment is short. Local search repairs the neighbourhood; the result is kept if
the tour is not longer and undone otherwise, so the current tour is the best one seen
(were the undo log, ``4 N + 4096`` reversals, ever to overflow, that kick would stay).
A kick that would cut the fixed depot-start edge is skipped.

*Budget.* By default the kicks go on until ``stall_kicks(n)`` kicks in a row brought no
improvement, or the time limit is spent (``default_time_limit(n)``: 1.8 ms per target,
0.5 s at least, 30 s at most, the construction included in :func:`planner.best.best`);
tens of targets stall in a tenth of a second. Randomness comes only from
``numpy.random.default_rng(seed)`` (drawn in Python, row by row, and handed to the
compiled loop), so the same inputs and seed give the same route on any machine unless
the time limit stops the search.

*Compiled.* The search itself, :func:`_run` and the eight functions it calls, is compiled
(with :func:`_candidate_lengths`, the 1-tree and the alpha values); Python sets up the
arrays, draws the kicks and reads the clock between calls of about 20 ms. The first use
after installing compiles it: 28 s on the shared 2-core machine this was written on (load
average 7; half of it the candidates' functions), then 0.5 s to load it.

*Measured*: see the README's TSP-quality table (``benchmarks/tsp_quality.py``).
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.typing import ArrayLike

from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from core.jit import njit_cached
from planner.mst import prim_dense
from planner.problem import Endpoints, PlannerError, Problem, as_problem, check_start
import planner.sparse as sparse_module
from planner.sparse import euclidean_mst, find_root

# Candidates searched from each vertex: the CANDIDATES alpha-nearest among the POOL
# nearest neighbours (and the MST's edges). Helsgaun (2000) uses 5 alpha-nearest.
CANDIDATES = 8
POOL = 16
# The subgradient ascent of the node penalties: ASCENT_ITERATIONS 1-trees at most, fewer
# on big graphs (ASCENT_EDGE_STEPS edge visits in all, at least ASCENT_MIN 1-trees);
# the first step is ASCENT_FIRST_STEP times the mean edge of the initial tour; it doubles
# while the bound rises, then halves after ASCENT_PATIENCE 1-trees without a better one
# (tuned on d1655 and mu1979: the bound reaches 97.6 % of the optimum in 100 1-trees).
ASCENT_ITERATIONS = 100
ASCENT_FIRST_STEP = 0.01
ASCENT_MIN = 10
ASCENT_EDGE_STEPS = 5_000_000
ASCENT_PATIENCE = 5
# Longest segment Or-opt moves (1 to this many vertices).
OR_OPT_MAX = 3
# LK: the most 2-opt steps in one chain.
LK_DEPTH = 10
# Longest segment a kick swaps.
KICK_SEGMENT_MAX = 100
# Default stop: this many kicks in a row without an improvement (STALL_PER_VERTEX * n
# within [STALL_MIN, STALL_MAX]), or the time limit.
STALL_PER_VERTEX = 50
STALL_MIN = 2_000
STALL_MAX = 200_000
# Wall-clock cap of the default search: TIME_PER_TARGET_S * n, within [TIME_LIMIT_MIN_S,
# TIME_LIMIT_MAX_S] (planner.best counts its construction in it). 1.8 ms: 1,000 targets
# end within the 2 s with 10 % to spare for the route's bookkeeping. The floor
# lets tens of targets end by the stall (deterministic), in 0.1-0.2 s here (load 6), not
# by the clock (1.8 ms x 20 targets is less than their 2,000 stall kicks take).
TIME_PER_TARGET_S = 0.0018
TIME_LIMIT_MIN_S = 0.5
TIME_LIMIT_MAX_S = 30.0
# Queue pops per compiled call in the first descent (a time-limit check between calls).
_POPS_PER_CALL = 20_000
# State slots of the compiled search (the int array ``st`` and the float array ``fs``).
_QHEAD, _QCOUNT, _NLOG, _LOGGING, _OVERFLOW, _STALL = range(6)
_CHANGE, _BEST = range(2)


def default_time_limit(n: int) -> float:
    """Wall-clock cap in seconds of :func:`refine` without ``kicks`` or ``time_limit_s``."""
    return min(max(TIME_PER_TARGET_S * n, TIME_LIMIT_MIN_S), TIME_LIMIT_MAX_S)


def check_time_limit(time_limit_s: float | None) -> None:
    """Raise :class:`PlannerError` unless ``time_limit_s`` is None or a number >= 0."""
    if time_limit_s is not None and not time_limit_s >= 0:
        raise PlannerError(f"time limit must be a number of seconds >= 0, got {time_limit_s}")


def stall_kicks(n: int) -> int:
    """Kicks in a row without improvement after which the default search stops."""
    return min(max(STALL_PER_VERTEX * n, STALL_MIN), STALL_MAX)


def refine(
    problem: Problem,
    order: ArrayLike,
    endpoints: Endpoints,
    start: int | None = None,
    *,
    kicks: int | None = None,
    seed: int = 0,
    time_limit_s: float | None = None,
    stats: dict | None = None,
) -> np.ndarray:
    """Improve a route by Lin-Kernighan and Or-opt local search and perturbation kicks.

    Args:
        problem: the instance (or anything :func:`planner.problem.as_problem` accepts).
        order: ``(n,)`` initial visiting order, a permutation of ``range(n)``. For
            ``FIXED_START`` it must begin (or end, it is then reversed) at ``start``; a
            closed tour may begin anywhere.
        endpoints: the endpoint mode the route must keep.
        start: the start vertex for ``FIXED_START`` and ``CLOSED``; default ``order[0]``.
        kicks: exactly this many kick-and-repair rounds after the first descent (0: plain
            local search); ``None``: until :func:`stall_kicks` ``(n)`` kicks in a row gave
            no improvement.
        seed: seed of the kick positions; equal inputs and seed give equal routes.
        time_limit_s: wall-clock cap in seconds of the search (``math.inf``: none);
            ``None``: :func:`default_time_limit` ``(n)`` if ``kicks`` is None, else none.
            The search stops where it is when the cap is reached, so a result that hit
            it depends on the machine's speed.
        stats: if given, filled with the work done: ``kicks`` (kick rounds made),
            ``stopped`` (``"kicks"``, ``"stall"`` or ``"time"``), and the wall time in
            seconds of the set-up (candidates) ``setup_s``, the first descent
            ``descent_s`` and the kicks ``kicks_s``.

    Returns:
        ``(n,)`` intp array: the refined order, never longer than ``order``. Fixed-start
        and closed routes begin at ``start``; a free path's orientation is arbitrary.

    Raises:
        PlannerError: ``order`` is not a permutation of ``range(n)``, or does not start at
            ``start`` for ``FIXED_START``; ``kicks`` or ``time_limit_s`` is negative.
    """
    problem = as_problem(problem)
    endpoints = Endpoints(endpoints)
    n = problem.n
    initial = _validated_order(order, n)
    if start is None and endpoints is not Endpoints.FREE:
        start = int(initial[0])
    start = check_start(problem, endpoints, start)
    if endpoints is Endpoints.FIXED_START and initial[0] != start:
        if initial[-1] != start:
            raise PlannerError(f"a fixed-start route must begin at vertex {start}")
        initial = initial[::-1].copy()
    if kicks is not None and kicks < 0:
        raise PlannerError(f"kicks must be >= 0, got {kicks}")
    check_time_limit(time_limit_s)
    closed = endpoints is Endpoints.CLOSED
    if n <= 3:  # too small for any move: enumerate
        return _best_small(problem, initial, endpoints, start)

    if time_limit_s is None:
        time_limit_s = default_time_limit(n) if kicks is None else math.inf
    _compile()  # before the clock starts: the first call after installing compiles
    t0 = time.perf_counter()
    deadline = t0 + float(time_limit_s)
    search = _Search(problem, initial, endpoints, start)
    search.run(kicks, seed, deadline)
    if stats is not None:
        stats.update(search.stats, setup_s=search.t_setup - t0)
    result = search.order()
    # Rounding could in principle make a no-gain result a hair longer than the input.
    if problem.path_length(result, closed) > problem.path_length(initial, closed):
        return initial
    return result


_compiled = False


def _compile() -> None:
    """Compile (or load from the disk cache) the search, on a tiny instance, once."""
    global _compiled
    if not _compiled:
        points = as_problem(np.random.default_rng(0).random((16, 2)))
        _Search(points, np.arange(16), Endpoints.FREE, None).run(1, 0, math.inf)
        _compiled = True


class _Search:
    """The arrays of one compiled search, and the Python loop that drives it in chunks."""

    def __init__(self, problem: Problem, initial: np.ndarray, endpoints: Endpoints, start: int | None):
        n = problem.n
        self.endpoints, self.start = endpoints, start
        self.depot = -1 if endpoints is Endpoints.CLOSED else n
        fixed = start if endpoints is Endpoints.FIXED_START else -1
        if problem.has_matrix or problem.points is None:
            mat, pts = _read_only(problem.matrix()), _read_only(np.zeros((0, 0)))
            scale = float(mat.max())
        else:
            pts, mat = _read_only(problem.points), _read_only(np.zeros((0, 0)))
            scale = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
        # -M outweighs any gain: a chain removes at most LK_DEPTH + 1 edges.
        big = (LK_DEPTH + 10) * scale + 1.0
        self.geometry = (pts, mat, self.depot, fixed, big, 1e-10 * scale)
        nb = alpha_candidates(problem, problem.path_length(initial, closed=True))
        N = n + (self.depot >= 0)
        cand = np.full((N, nb.shape[1] + 1), -1, dtype=np.int64)
        if self.depot >= 0:  # the depot, at distance 0, is every vertex's first candidate
            cand[:n, 0], cand[:n, 1:] = self.depot, nb
            if fixed >= 0:  # except the fixed start's: that edge is permanent
                cand[fixed, :-1], cand[fixed, -1] = nb[fixed], -1
        else:
            cand[:, :-1] = nb
        self.cand, self.cand_d = cand, _candidate_lengths(cand, self.geometry)
        cycle = initial if self.depot < 0 else np.append(self.depot, initial)
        self.tour = cycle.astype(np.int64)
        self.pos = np.empty(N, dtype=np.int64)
        self.pos[self.tour] = np.arange(N)
        self.queue, self.queued = self.tour.copy(), np.ones(N, dtype=np.uint8)
        self.log = np.zeros((4 * N + 4096, 2), dtype=np.int64)
        self.st, self.fs = np.array([0, N, 0, 0, 0, 0], dtype=np.int64), np.zeros(2)  # queue full
        self.t_setup = time.perf_counter()
        self.stats = {"kicks": 0, "stopped": "time", "descent_s": 0.0, "kicks_s": 0.0}

    def _call(self, u: np.ndarray, max_pops: int, stall_limit: int) -> int:
        return _run(self.tour, self.pos, self.geometry, self.cand, self.cand_d, self.queue, self.queued,
                    self.log, self.st, self.fs, u, max_pops, stall_limit)

    def run(self, kicks: int | None, seed: int, deadline: float) -> None:
        """The first descent, then the kicks; between compiled calls, the clock."""
        t0 = time.perf_counter()
        try:
            self._run(kicks, seed, deadline)
        finally:
            self.stats["kicks_s"] = time.perf_counter() - t0 - self.stats["descent_s"]

    def _run(self, kicks: int | None, seed: int, deadline: float) -> None:
        t_start, no_kicks = time.perf_counter(), np.zeros((0, 3))
        while self._call(no_kicks, _POPS_PER_CALL, 0) < 0:
            if time.perf_counter() > deadline:
                self.stats["descent_s"] = time.perf_counter() - t_start
                return
        self.stats["descent_s"] = time.perf_counter() - t_start
        stall_limit = stall_kicks(len(self.pos) - (self.depot >= 0)) if kicks is None else 0
        left = math.inf if kicks is None else kicks
        rng, chunk = np.random.default_rng(seed), 16
        while left > 0:
            t0 = time.perf_counter()
            if t0 >= deadline:
                return
            # One draw per kick, row by row: the first k kicks of a longer run are the same
            # k kicks, so with one seed more kicks never give a longer route.
            u = rng.random((int(min(chunk, left)), 3))
            done = self._call(u, 0, stall_limit)
            self.stats["kicks"] += done
            if done < len(u):
                self.stats["stopped"] = "stall"
                return
            left -= done
            # About 20 ms per call, and no further than the deadline.
            per_kick = max(time.perf_counter() - t0, 1e-6) / done
            chunk = int(min(1 << 16, max(16, min(0.02, deadline - time.perf_counter()) / per_kick)))
        self.stats["stopped"] = "kicks"

    def order(self) -> np.ndarray:
        """The search's cycle as an order that honours the endpoint mode."""
        cycle = self.tour
        k = int(self.pos[self.start if self.depot < 0 else self.depot])
        if self.depot < 0:
            return np.roll(cycle, -k).astype(np.intp)
        path = np.concatenate([cycle[k + 1 :], cycle[:k]]).astype(np.intp)
        if self.endpoints is Endpoints.FIXED_START and path[0] != self.start:
            path = path[::-1].copy()
        return path


# -- the compiled search -----------------------------------------------------------------
# ``g`` is the geometry tuple (points, matrix, depot, fixed start, M, eps); ``st`` and ``fs``
# hold the queue's head and length, the undo log's length, whether it logs, whether it
# overflowed, the kicks since the last improvement, the length change so far and its best.


@njit_cached()
def _dist(u, v, g):
    """Distance of the search: the problem's, 0 to the depot, ``-M`` depot to fixed start."""
    pts, mat, depot, fixed = g[0], g[1], g[2], g[3]
    if u == depot or v == depot:
        return -g[4] if (u == fixed or v == fixed) else 0.0
    if mat.shape[0] > 0:
        return mat[u, v]
    s = 0.0
    for k in range(pts.shape[1]):
        t = pts[u, k] - pts[v, k]
        s += t * t
    return math.sqrt(s)


@njit_cached()
def _candidate_lengths(cand, g):
    out = np.zeros(cand.shape)
    for v in range(cand.shape[0]):
        for k in range(cand.shape[1]):
            if cand[v, k] >= 0:
                out[v, k] = _dist(v, cand[v, k], g)
    return out


@njit_cached()
def _flip(tour, pos, i, m, log, st):
    """Reverse the ``m`` tour positions ``i, i+1, ... (mod N)``; into the undo log while
    it logs. Reversing the same window again undoes it."""
    N = len(tour)
    if st[_LOGGING] and m >= 2:
        if st[_NLOG] < len(log):
            log[st[_NLOG], 0], log[st[_NLOG], 1] = i, m
            st[_NLOG] += 1
        else:
            st[_OVERFLOW] = 1
    a, b = i, i + m - 1  # no modulo per element: integer division is slow
    if b >= N:
        b -= N
    for _ in range(m // 2):
        u, v = tour[a], tour[b]
        tour[a], tour[b] = v, u
        pos[v], pos[u] = a, b
        a = a + 1 if a + 1 < N else 0
        b = b - 1 if b > 0 else N - 1


@njit_cached()
def _two_opt_step(tour, pos, t1, t2, t4, log, st):
    """Replace ``(t1, t2), (t3, t4)`` by ``(t2, t3), (t4, t1)``: reverse the path t2..t4
    (or its complement, if shorter). Returns the window reversed."""
    N = len(tour)
    u, v = (t2, t4) if tour[(pos[t1] + 1) % N] == t2 else (t4, t2)
    i, m = pos[u], (pos[v] - pos[u]) % N + 1
    if 2 * m > N:
        i, m = (pos[v] + 1) % N, N - m
    _flip(tour, pos, i, m, log, st)
    return i, m


@njit_cached()
def _move_segment(tour, pos, first, last, c, d, flip, log, st):
    """Move the forward segment ``first..last`` between tour neighbours ``c -> d``
    (``d`` after ``c``), reversed (``c, last..first, d``) if ``flip``."""
    N = len(tour)
    i = pos[first]
    m = (pos[last] - i) % N + 1
    # The rest splits into X (after the segment, up to c) and Y (from d back to the
    # segment); sliding the segment past the shorter one is cheapest.
    mx = (pos[c] - i - m) % N + 1
    my = N - m - mx
    if mx <= my:  # [S X] -> [X S]
        _flip(tour, pos, i, m + mx, log, st)
        _flip(tour, pos, i, mx, log, st)
        if not flip:
            _flip(tour, pos, (i + mx) % N, m, log, st)
    else:  # [Y S] -> [S Y]
        lo = pos[d]
        _flip(tour, pos, lo, my + m, log, st)
        _flip(tour, pos, (lo + m) % N, my, log, st)
        if not flip:
            _flip(tour, pos, lo, m, log, st)


@njit_cached()
def _wake(v, queue, queued, st):
    if not queued[v]:
        queued[v] = 1
        queue[(st[_QHEAD] + st[_QCOUNT]) % len(queue)] = v
        st[_QCOUNT] += 1


@njit_cached()
def _lk(t1, tour, pos, g, cand, cand_d, queue, queued, log, st, chain, ts):
    """Apply an improving 2-opt move or LK chain from ``t1``; return its gain (0: none)."""
    N, eps = len(tour), g[5]
    for side in range(2):
        t2 = tour[(pos[t1] + 1) % N] if side == 0 else tour[pos[t1] - 1]
        g0 = _dist(t1, t2, g)
        if g0 <= eps:
            continue
        s3, s4, s_open = -1, -1, -math.inf  # the best first step of a chain
        for k in range(cand.shape[1]):
            t3 = cand[t2, k]
            if t3 < 0:
                break
            if g0 - cand_d[t2, k] <= eps:
                continue
            t4 = tour[pos[t3] - 1] if side == 0 else tour[(pos[t3] + 1) % N]
            d34 = _dist(t3, t4, g)
            if t3 == t1 or t4 == t2 or d34 < 0:
                continue
            g_open = g0 - cand_d[t2, k] + d34
            gain = g_open - _dist(t4, t1, g)
            if gain > eps:  # a plain 2-opt move
                _two_opt_step(tour, pos, t1, t2, t4, log, st)
                for v in (t1, t2, t3, t4):
                    _wake(v, queue, queued, st)
                return gain
            if g_open > s_open and t3 != g[2]:  # chains do not pass the depot
                s3, s4, s_open = t3, t4, g_open
        if s3 >= 0:
            t3, t4, g_open = s3, s4, s_open
            # A chain: step one, then greedy steps (largest removed minus added edge),
            # then back to its best closed prefix. Its windows go to the undo log only
            # once kept.
            logging, st[_LOGGING] = st[_LOGGING], 0
            chain[0, 0], chain[0, 1] = _two_opt_step(tour, pos, t1, t2, t4, log, st)
            ts[0], ts[1], ts[2] = t2, t3, t4
            steps, best, best_steps, t2 = 1, eps, 0, t4
            while steps < LK_DEPTH:
                fwd = tour[(pos[t1] + 1) % N] == t2
                c_best, e_best, value = -1, -1, -math.inf
                for kk in range(cand.shape[1]):
                    c = cand[t2, kk]
                    if c < 0:
                        break
                    if g_open - cand_d[t2, kk] <= eps:
                        continue
                    e = tour[pos[c] - 1] if fwd else tour[(pos[c] + 1) % N]
                    if c == t1 or e == t2 or e == t1 or c == g[2]:
                        continue
                    d_ce = _dist(c, e, g)
                    if d_ce < 0 or d_ce - cand_d[t2, kk] <= value:
                        continue
                    added = False  # an edge added in this chain stays
                    for q in range(steps):
                        a, b = ts[2 * q], ts[2 * q + 1]
                        added |= (a == c and b == e) or (a == e and b == c)
                    if not added:
                        c_best, e_best, value = c, e, d_ce - cand_d[t2, kk]
                if c_best < 0:
                    break
                g_open += value
                chain[steps, 0], chain[steps, 1] = _two_opt_step(tour, pos, t1, t2, e_best, log, st)
                ts[2 * steps + 1], ts[2 * steps + 2] = c_best, e_best
                steps += 1
                t2 = e_best
                closed = g_open - _dist(t2, t1, g)
                if closed > best:
                    best, best_steps = closed, steps
            for s in range(steps - 1, best_steps - 1, -1):
                _flip(tour, pos, chain[s, 0], chain[s, 1], log, st)
            st[_LOGGING] = logging
            if best_steps > 0:
                for s in range(best_steps):  # into the undo log: replaying them is a no-op here
                    if logging and st[_NLOG] < len(log):
                        log[st[_NLOG], 0], log[st[_NLOG], 1] = chain[s, 0], chain[s, 1]
                        st[_NLOG] += 1
                    elif logging:
                        st[_OVERFLOW] = 1
                _wake(t1, queue, queued, st)
                for q in range(2 * best_steps + 1):
                    _wake(ts[q], queue, queued, st)
                return best
    return 0.0


@njit_cached()
def _or_opt(a, tour, pos, g, cand, cand_d, queue, queued, log, st):
    """Apply the first improving move of a 1-3 vertex segment ending at ``a`` next to a
    candidate of ``a``; return its gain (0: none)."""
    N, eps = len(tour), g[5]
    i = pos[a]
    for m in range(1, OR_OPT_MAX + 1):
        if N < m + 3:  # a segment needs three vertices outside it for a move to exist
            break
        for forward in (True, False):
            if m == 1 and not forward:
                continue
            s = 1 if forward else -1
            b = tour[(i + s * (m - 1)) % N]
            out_a, out_b = tour[(i - s) % N], tour[(i + s * m) % N]
            removed = _dist(out_a, a, g) + _dist(b, out_b, g) - _dist(out_a, out_b, g)
            if removed <= eps:
                continue
            for k in range(cand.shape[1]):
                c = cand[a, k]
                gain = removed - cand_d[a, k]
                if c < 0:
                    break
                if gain <= eps:
                    continue
                if (s * (pos[c] - i)) % N < m:
                    continue  # c is in the segment
                j = pos[c]
                for e in (tour[(j + 1) % N], tour[j - 1]):
                    if (s * (pos[e] - i)) % N < m:
                        continue
                    delta = gain + _dist(c, e, g) - _dist(b, e, g)
                    if delta > eps:
                        first, last = (a, b) if forward else (b, a)
                        if e == tour[(j + 1) % N]:  # c, a..b, e
                            _move_segment(tour, pos, first, last, c, e, not forward, log, st)
                        else:  # e, b..a, c
                            _move_segment(tour, pos, first, last, e, c, forward, log, st)
                        for v in (out_a, out_b, a, b, c, e):
                            _wake(v, queue, queued, st)
                        return delta
    return 0.0


@njit_cached()
def _descend(max_pops, tour, pos, g, cand, cand_d, queue, queued, log, st, fs, chain, ts):
    """Apply improving moves until none starts from a queued vertex; False if it stopped
    after ``max_pops`` (> 0) queue pops with work left."""
    pops = 0
    while st[_QCOUNT] > 0:
        if max_pops > 0 and pops == max_pops:
            return False
        pops += 1
        a = queue[st[_QHEAD]]
        st[_QHEAD] = (st[_QHEAD] + 1) % len(queue)
        st[_QCOUNT] -= 1
        queued[a] = 0
        if a == g[2]:
            continue  # the depot: its moves are found from the path ends
        gain = _lk(a, tour, pos, g, cand, cand_d, queue, queued, log, st, chain, ts)
        if gain == 0.0:
            gain = _or_opt(a, tour, pos, g, cand, cand_d, queue, queued, log, st)
        if gain > 0.0:
            fs[_CHANGE] -= gain
            _wake(a, queue, queued, st)
    return True


@njit_cached()
def _run(tour, pos, g, cand, cand_d, queue, queued, log, st, fs, u, max_pops, stall_limit):
    """Finish the descent (at most ``max_pops`` pops, 0: no limit; returns -1 if left
    unfinished), then one kick per row of ``u`` (uniform draws: position, two segment
    lengths). Returns the kicks made: fewer than ``len(u)`` once ``stall_limit`` (> 0)
    kicks in a row gave no improvement."""
    N, eps = len(tour), g[5]
    chain = np.empty((LK_DEPTH, 2), dtype=np.int64)
    ts = np.empty(2 * LK_DEPTH + 1, dtype=np.int64)
    if not _descend(max_pops, tour, pos, g, cand, cand_d, queue, queued, log, st, fs, chain, ts):
        return -1
    fs[_BEST] = min(fs[_BEST], fs[_CHANGE])
    span = min(KICK_SEGMENT_MAX, (N - 2) // 2)
    if span < 1:
        return len(u)
    for r in range(len(u)):
        if stall_limit > 0 and st[_STALL] >= stall_limit:
            return r
        st[_STALL] += 1
        i, la, lb = int(u[r, 0] * N), 1 + int(u[r, 1] * span), 1 + int(u[r, 2] * span)
        j, k = (i + la) % N, (i + la + lb) % N
        p, a0, a1 = tour[i], tour[(i + 1) % N], tour[j]
        b0, b1, q = tour[(j + 1) % N], tour[k], tour[(k + 1) % N]
        cut = _dist(p, a0, g), _dist(a1, b0, g), _dist(b1, q, g)
        if cut[0] < 0 or cut[1] < 0 or cut[2] < 0:
            continue  # the fixed depot-start edge, the only negative one, would be cut
        before = fs[_CHANGE]
        fs[_CHANGE] += _dist(p, b0, g) + _dist(b1, a0, g) + _dist(a1, q, g) - cut[0] - cut[1] - cut[2]
        st[_NLOG], st[_LOGGING], st[_OVERFLOW] = 0, 1, 0
        # p [A B] q -> p [B^r A^r] q -> p [B A^r] q -> p [B A] q
        _flip(tour, pos, (i + 1) % N, la + lb, log, st)
        _flip(tour, pos, (i + 1) % N, lb, log, st)
        _flip(tour, pos, (i + 1 + lb) % N, la, log, st)
        for v in (p, a0, a1, b0, b1, q):
            _wake(v, queue, queued, st)
        _descend(0, tour, pos, g, cand, cand_d, queue, queued, log, st, fs, chain, ts)
        st[_LOGGING] = 0
        if fs[_CHANGE] > before and not st[_OVERFLOW]:
            for w in range(st[_NLOG] - 1, -1, -1):
                _flip(tour, pos, log[w, 0], log[w, 1], log, st)
            fs[_CHANGE] = before
        elif fs[_CHANGE] < fs[_BEST] - eps:
            fs[_BEST] = fs[_CHANGE]
            st[_STALL] = 0
    return len(u)


# -- candidates: alpha-nearness (Helsgaun 2000, section 4) ---------------------------------
# The candidates of a vertex are the CANDIDATES pool vertices of smallest alpha, where
# alpha(i, j) = c(i, j) - beta(i, j): how much longer the minimum spanning tree gets when it
# must contain (i, j) (beta is the longest edge on the tree path i..j), and c the distance
# plus the node penalties pi of a short subgradient ascent on the 1-tree bound (Held and
# Karp 1970; Helsgaun's alpha-nearness with optimised pi). The pool is the sparse graph
# of the POOL nearest neighbours of every vertex (symmetrised) plus the MST's edges, so
# the ascent runs Kruskal on O(n) edges, never on n^2.


def alpha_candidates(problem: Problem, upper_bound: float, k: int | None = None) -> np.ndarray:
    """The ``(n, k)`` alpha-nearest candidates of each vertex (``-1`` pads short rows).

    Args:
        problem: the instance.
        upper_bound: the length of some closed tour (it sizes the ascent's first step;
            any tour will do).
        k: candidates per vertex (default ``CANDIDATES``, or all ``n - 1`` other
            vertices where ``n - 1 <= POOL``).

    Returns:
        ``(n, min(k, n - 1))`` int64 array, each row ordered by ascending alpha (ties by
        the penalised distance).
    """
    n = problem.n
    if k is None:  # up to POOL + 1 vertices every other vertex is a candidate
        k = CANDIDATES if n - 1 > POOL else n - 1
    nb = problem.neighbours(POOL)
    a = np.repeat(np.arange(n), nb.shape[1])
    b = nb.ravel()
    i, j = np.minimum(a, b), np.maximum(a, b)
    if not _connected(n, i, j):  # clustered points: the k nearest do not span
        mst = prim_dense(problem, 0) if problem.dense_is_cheap() else euclidean_mst(problem)
        tree = np.array(mst.edges)
        i, j = np.concatenate([i, tree[:, 0]]), np.concatenate([j, tree[:, 1]])
    key = np.unique(i.astype(np.int64) * n + j)
    i, j = key // n, key % n
    c = problem.dist_many(i, j).astype(np.float64)
    iterations = min(ASCENT_ITERATIONS, max(ASCENT_MIN, ASCENT_EDGE_STEPS // len(c)))
    pi = _ascent(i, j, c, n, iterations, float(upper_bound) / n)
    return _alpha_nearest(i, j, c + pi[i] + pi[j], n, min(k, n - 1))


def _connected(n: int, i: np.ndarray, j: np.ndarray) -> bool:
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return connected_components(g, directed=False)[0] == 1


@njit_cached(sparse_module)
def _one_tree(i, j, w, n, deg, in_tree, order):
    """Minimum 1-tree of the graph under weights ``w``: Kruskal's spanning tree plus, at
    the leaf whose shortest other edge is longest, that edge (Helsgaun's choice of the
    special vertex; with it, the minimum 1-tree whose special vertex is that leaf). The
    edges are taken in ``order``, their order by ``w``. Fills ``deg`` and ``in_tree``;
    returns the 1-tree's weight."""
    uf = np.arange(n)
    deg[:] = 0
    in_tree[:] = 0
    total, count = 0.0, 0
    for e in order:
        ra, rb = find_root(uf, i[e]), find_root(uf, j[e])
        if ra != rb:
            uf[ra] = rb
            in_tree[e] = 1
            deg[i[e]] += 1
            deg[j[e]] += 1
            total += w[e]
            count += 1
            if count == n - 1:
                break
    second = np.full(n, np.inf)
    arg = np.full(n, -1)
    for e in range(len(w)):
        if not in_tree[e]:
            for v in (i[e], j[e]):
                if deg[v] == 1 and w[e] < second[v]:
                    second[v], arg[v] = w[e], e
    leaf, longest = -1, -np.inf
    for v in range(n):
        if arg[v] >= 0 and second[v] > longest:
            leaf, longest = v, second[v]
    if leaf >= 0:
        e = arg[leaf]
        in_tree[e] = 2
        deg[i[e]] += 1
        deg[j[e]] += 1
        total += w[e]
    return total


def _ascent(i: np.ndarray, j: np.ndarray, c: np.ndarray, n: int, iterations: int,
            edge_length: float) -> np.ndarray:
    """Node penalties ``pi`` that raise the 1-tree bound ``w(T_pi) - 2 sum(pi)``: steps
    ``t d`` along ``d = 0.7 v + 0.3 v_prev``, ``v`` the degrees less 2 (Helsgaun's mix).
    ``t`` starts at ``ASCENT_FIRST_STEP`` of a mean tour edge and doubles while the bound
    rises (Helsgaun's first period), then halves after ``ASCENT_PATIENCE`` 1-trees
    without a better bound. Returns the penalties of the best bound. (numpy's argsort
    here: three times faster than numba's on these arrays; the 1-tree is compiled.)"""
    pi, best_pi, v_prev = np.zeros(n), np.zeros(n), np.zeros(n)
    deg = np.zeros(n, dtype=np.int64)
    in_tree = np.zeros(len(c), dtype=np.int8)
    best, t, doubling, stale = -np.inf, ASCENT_FIRST_STEP * edge_length, True, 0
    for _ in range(iterations):
        w = c + pi[i] + pi[j]
        bound = _one_tree(i, j, w, n, deg, in_tree, np.argsort(w)) - 2.0 * pi.sum()
        if bound > best:
            best, stale = bound, 0
            best_pi[:] = pi
            if doubling:
                t *= 2.0
        else:
            doubling, stale = False, stale + 1
            if stale >= ASCENT_PATIENCE:
                t, stale = 0.5 * t, 0
        v = (deg - 2).astype(np.float64)
        if not v.any():
            break  # the 1-tree is a tour
        pi += t * (0.7 * v + 0.3 * v_prev)
        v_prev = v
    return best_pi


@njit_cached()
def _alpha_nearest(i, j, w, n, k):
    """For each vertex, its ``k`` graph neighbours of smallest alpha under weights ``w``."""
    deg = np.zeros(n, dtype=np.int64)
    in_tree = np.zeros(len(w), dtype=np.int8)
    _one_tree(i, j, w, n, deg, in_tree, np.argsort(w))
    # The spanning tree (in_tree == 1), rooted at 0: parent, depth, weight to the parent.
    start = np.zeros(n + 1, dtype=np.int64)
    for e in range(len(w)):
        if in_tree[e] == 1:
            start[i[e] + 1] += 1
            start[j[e] + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    adj, adj_w, fill = np.empty(start[n], dtype=np.int64), np.empty(start[n]), start[:-1].copy()
    for e in range(len(w)):
        if in_tree[e] == 1:
            for a, b in ((i[e], j[e]), (j[e], i[e])):
                adj[fill[a]], adj_w[fill[a]] = b, w[e]
                fill[a] += 1
    levels = 1
    while (1 << levels) < n:
        levels += 1
    up = np.zeros((levels, n), dtype=np.int64)
    mx = np.full((levels, n), -np.inf)
    depth = np.full(n, -1)
    stack = np.empty(n, dtype=np.int64)
    for root in range(n):  # one tree, unless the graph were disconnected
        if depth[root] >= 0:
            continue
        depth[root], up[0, root], top = 0, root, 1
        stack[0] = root
        while top > 0:
            top -= 1
            u = stack[top]
            for q in range(start[u], start[u + 1]):
                x = adj[q]
                if depth[x] < 0:
                    depth[x], up[0, x], mx[0, x] = depth[u] + 1, u, adj_w[q]
                    stack[top] = x
                    top += 1
    for lv in range(1, levels):
        for v in range(n):
            up[lv, v] = up[lv - 1, up[lv - 1, v]]
            mx[lv, v] = max(mx[lv - 1, v], mx[lv - 1, up[lv - 1, v]])
    # alpha of every graph edge, then each vertex's k smallest (ties by w).
    alpha = np.empty(len(w))
    for e in range(len(w)):
        a, b, beta = i[e], j[e], -np.inf
        if depth[a] < depth[b]:
            a, b = b, a
        diff, lv = depth[a] - depth[b], 0
        while diff > 0:
            if diff & 1:
                beta = max(beta, mx[lv, a])
                a = up[lv, a]
            diff >>= 1
            lv += 1
        if a != b:
            for lv in range(levels - 1, -1, -1):
                if up[lv, a] != up[lv, b]:
                    beta = max(beta, mx[lv, a], mx[lv, b])
                    a, b = up[lv, a], up[lv, b]
            if up[0, a] == up[0, b]:
                beta = max(beta, mx[0, a], mx[0, b])
            else:
                beta = -np.inf  # different trees: never preferred
        alpha[e] = w[e] - beta if beta > -np.inf else np.inf
    start[:] = 0
    for e in range(len(w)):
        start[i[e] + 1] += 1
        start[j[e] + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    nbr, fill = np.empty(start[n], dtype=np.int64), start[:-1].copy()
    key_a, key_w = np.empty(start[n]), np.empty(start[n])
    for e in range(len(w)):
        for a, b in ((i[e], j[e]), (j[e], i[e])):
            nbr[fill[a]], key_a[fill[a]], key_w[fill[a]] = b, alpha[e], w[e]
            fill[a] += 1
    out = np.full((n, k), -1, dtype=np.int64)
    for v in range(n):
        lo, hi = start[v], start[v + 1]
        for q in range(lo + 1, hi):  # insertion sort of a short row by (alpha, w)
            x, xa, xw, r = nbr[q], key_a[q], key_w[q], q
            while r > lo and (key_a[r - 1] > xa or (key_a[r - 1] == xa and key_w[r - 1] > xw)):
                nbr[r], key_a[r], key_w[r] = nbr[r - 1], key_a[r - 1], key_w[r - 1]
                r -= 1
            nbr[r], key_a[r], key_w[r] = x, xa, xw
        m = min(k, hi - lo)
        out[v, :m] = nbr[lo : lo + m]
    return out


# -- set-up helpers ----------------------------------------------------------------------


def _validated_order(order: ArrayLike, n: int) -> np.ndarray:
    o = np.asarray(order)
    if o.shape != (n,) or not np.issubdtype(o.dtype, np.integer):
        raise PlannerError(f"order must be {n} integer vertex indices, got shape {o.shape}")
    o = o.astype(np.intp)
    if not np.array_equal(np.sort(o), np.arange(n)):
        raise PlannerError(f"order must be a permutation of range({n})")
    return o


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only C-contiguous float64 view: one compiled signature for points and matrices."""
    view = np.ascontiguousarray(a, dtype=np.float64).view()
    view.setflags(write=False)
    return view


def _best_small(problem: Problem, order: np.ndarray, endpoints: Endpoints, start: int | None):
    """n <= 3: every closed tour is equal; an open path only chooses its middle vertex."""
    o = order.tolist()
    if endpoints is Endpoints.CLOSED:
        k = o.index(start)
        return np.array(o[k:] + o[:k], dtype=np.intp)
    if len(o) < 3:
        return np.array(o, dtype=np.intp)
    if endpoints is Endpoints.FIXED_START:
        options = [o, [o[0], o[2], o[1]]]
    else:
        options = [o, [o[0], o[2], o[1]], [o[1], o[0], o[2]]]
    return np.array(min(options, key=problem.path_length), dtype=np.intp)
