"""Route refinement: 2-opt and Or-opt local search, then iterated local search with kicks.

:func:`refine` improves any route (free path, fixed start or closed tour) without making
it longer. It is pure Python on top of numpy and scales to 100,000 vertices: nothing
here is quadratic in ``n``.

Design
------
*One tour type for all endpoint modes.* An open path is a closed tour through one extra
vertex, the *depot*, at zero distance from every vertex: the two path ends are the
depot's tour neighbours, so a 2-opt move through the depot moves an end of the path.
For a fixed start the depot-start edge gets length ``-M`` (``M`` larger than any gain a
move can have), so no improving move ever removes it and the path keeps its start.
A closed tour needs no depot.

*Array tour.* ``tour[i]`` is the vertex at position ``i``, ``pos[v]`` its inverse. Both
are ``array.array`` buffers: Python reads them at nearly list speed, and numpy views of
the same memory reverse long windows in C. Any reversal is done on the shorter side of
the cycle (reversing the complement gives the same cyclic tour), so it costs at most
``N / 2`` element moves. Every move, including a kick, is a composition of window
reversals, and a reversal is its own inverse: undoing a rejected kick replays its log.
``edge[i]``, the length of the edge leaving position ``i``, is kept alongside (a
reversal reverses the inner edges and recomputes its two boundary edges), so most
lengths a move needs are array reads rather than distance calls.

*Moves.* From vertex ``a``, 2-opt tries each candidate ``c`` among ``a``'s nearest
neighbours (the depot is every vertex's candidate too) such that the new edge ``(a, c)``
is shorter than the tour edge it replaces, on both tour sides of ``a``. Or-opt moves a
segment of 1-3 vertices, either way round, and is searched from both of the places where
it adds a candidate edge: a segment ending at ``a`` goes next to a candidate ``c`` (into
an edge of ``c``), and a segment ending at a candidate ``c`` goes into an edge of ``a``
next to ``a``. Every search stops at the first improving move and wakes the endpoints
of the changed edges. Each candidate scan stops at the first candidate whose edge is too
long to gain; on instances small enough that the candidate lists hold every vertex, the
result is therefore a true 2-opt and Or-opt optimum.

*Don't-look bits.* A queue holds the vertices whose surroundings changed; a vertex
leaves it when no move starting from it improves the tour. The first descent starts with
every vertex queued; after a kick only the kick's six endpoints are.

*Kicks.* Iterated local search: a segment-local double bridge swaps two adjacent short
segments ``p A B q -> p B A q`` (each of 1 to ``KICK_SEGMENT_MAX`` vertices, at a random
tour position). This is the double bridge with its outer segment taken as the rest of
the tour: three edges change, and Or-opt cannot undo it unless a segment is short. Local
search then repairs the neighbourhood; the result is kept if the tour is not longer and
undone otherwise, so the current tour is always the best one seen. A kick that would
cut the fixed depot-start edge (the only negative edge) is skipped.

*Measured* (CPython 3.11, one core, uniform random points, improved-Prim start):
n = 1,000: 0.1 s plain (3.3 % above LKH), 2.6 s with the default 5,000 kicks (0.7 %);
n = 10,000: 0.4 s plain (3.3 %), 27 s with 50,000 kicks (1.0 %); n = 100,000: 4.6 s
plain, 34 s with 50,000 kicks.

Randomness comes only from ``numpy.random.default_rng(seed)`` and iteration orders are
fixed, so the same inputs and seed give the same route on any machine, unless
``time_limit_s`` stops the search (where it stops depends on the machine's speed).
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque

import numpy as np
from numpy.typing import ArrayLike

from planner.problem import Endpoints, PlannerError, Problem, as_problem, check_start

# Candidate list size: the nearest neighbours searched from each vertex.
NEIGHBOURS = 10
# Longest segment Or-opt moves (1 to this many vertices).
OR_OPT_MAX = 3
# Longest segment a kick swaps. Or-opt alone cannot undo a swap of long segments; the
# repair cost hardly grows with the length, and on 1,000 random points 50 beat 15 and 30.
KICK_SEGMENT_MAX = 50
# Default number of kicks: KICKS_PER_VERTEX * n within [KICKS_MIN, KICKS_MAX]. A kick and
# its repair cost ~0.6 ms in CPython 3.11 at n >= 1,000 (less on small instances): about
# 3 s at n = 1,000 and 30 s from n = 10,000 on.
KICKS_PER_VERTEX = 5
KICKS_MIN = 300
KICKS_MAX = 50_000
# Reversals at least this long go through numpy; shorter ones are faster in Python.
_BULK = 48
# How many queue pops pass between time-limit checks.
_CLOCK_EVERY = 256


def default_kicks(n: int) -> int:
    """Number of kicks :func:`refine` makes when ``kicks`` is None: ``5 n`` within [300, 50,000]."""
    return min(max(KICKS_PER_VERTEX * n, KICKS_MIN), KICKS_MAX)


def refine(
    problem: Problem,
    order: ArrayLike,
    endpoints: Endpoints,
    start: int | None = None,
    *,
    kicks: int | None = None,
    seed: int = 0,
    time_limit_s: float | None = None,
) -> np.ndarray:
    """Improve a route by 2-opt and Or-opt local search and ``kicks`` perturbations.

    Args:
        problem: the instance (or anything :func:`planner.problem.as_problem` accepts).
        order: ``(n,)`` initial visiting order, a permutation of ``range(n)``. For
            ``FIXED_START`` it must begin (or end, it is then reversed) at ``start``; a
            closed tour may begin anywhere.
        endpoints: the endpoint mode the route must keep.
        start: the start vertex for ``FIXED_START`` and ``CLOSED``; default ``order[0]``.
        kicks: number of kick-and-repair rounds after the first descent; ``None`` means
            :func:`default_kicks` ``(n)``, 0 plain local search.
        seed: seed of the kick positions; equal inputs and seed give equal routes.
        time_limit_s: optional wall-clock cap in seconds for the whole call. The search
            stops where it is when the cap is reached, so a result that hit it depends on
            the machine's speed.

    Returns:
        ``(n,)`` intp array: the refined order, never longer than ``order``. Fixed-start
        and closed routes begin at ``start``; a free path's orientation is arbitrary.

    Raises:
        PlannerError: ``order`` is not a permutation of ``range(n)``, or does not start at
            ``start`` for ``FIXED_START``.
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
    kicks = default_kicks(n) if kicks is None else int(kicks)
    if kicks < 0:
        raise PlannerError(f"kicks must be >= 0, got {kicks}")
    closed = endpoints is Endpoints.CLOSED
    if n <= 3:  # too small for any move: enumerate
        return _best_small(problem, initial, endpoints, start)

    deadline = None if time_limit_s is None else time.perf_counter() + float(time_limit_s)
    depot = -1 if closed else n
    fixed = start if endpoints is Endpoints.FIXED_START else None
    dist, scale = _distance_function(problem, depot, fixed)
    cand, cand_d = _candidate_lists(problem, dist, depot, fixed)
    cycle = initial.tolist() if closed else [depot] + initial.tolist()
    search = _Search(cycle, cand, cand_d, dist, eps=1e-10 * scale, deadline=deadline)
    search.descend(search.tour.tolist())
    if kicks:
        search.iterate(kicks, np.random.default_rng(seed))

    result = _unroll(search.tour.tolist(), depot, start, endpoints)
    # Rounding could in principle make a no-gain result a hair longer than the input.
    if problem.path_length(result, closed) > problem.path_length(initial, closed):
        return initial
    return result


class _Search:
    """2-opt + Or-opt local search with don't-look bits on one cyclic array tour.

    Args:
        cycle: ``(N,)`` vertices in tour order (the depot included for open paths).
        cand: per vertex, its candidate neighbours sorted by distance.
        cand_d: per vertex, the distances to ``cand``.
        dist: ``dist(u, v) -> float``, the (depot-extended) distance.
        eps: smallest gain that counts as an improvement (guards against rounding cycles).
        deadline: ``time.perf_counter()`` value at which to stop, or None.
    """

    def __init__(self, cycle, cand, cand_d, dist, eps, deadline):
        self.N = len(cycle)
        self.tour = array("q", cycle)
        self.pos = array("q", bytes(8 * self.N))
        for i, v in enumerate(cycle):
            self.pos[v] = i
        # edge[i]: length of the tour edge from position i to i + 1 (mod N). Reading it
        # is several times cheaper than a distance call, and a reversal only reverses
        # the inner edges and changes the two at the window's ends.
        self.edge = array("d", [dist(u, v) for u, v in zip(cycle, cycle[1:] + cycle[:1])])
        self._tour_np = np.frombuffer(self.tour, dtype=np.int64)
        self._pos_np = np.frombuffer(self.pos, dtype=np.int64)
        self._edge_np = np.frombuffer(self.edge, dtype=np.float64)
        self.cand, self.cand_d, self.dist = cand, cand_d, dist
        self.eps, self.deadline = eps, deadline
        self.timed_out = False
        self.length_change = 0.0  # sum of applied move deltas (negative is shorter)
        self.log: list[tuple[int, int]] | None = None  # reversals since the last kick
        self._queued = bytearray(self.N)
        self._queue: deque[int] = deque()

    # -- tour primitives ---------------------------------------------------------------

    def reverse_window(self, i: int, m: int) -> None:
        """Reverse the ``m`` tour positions ``i, i+1, ... (mod N)`` in place, ``m < N``."""
        if m < 2:
            return
        if self.log is not None:
            self.log.append((i, m))
        N, tour, pos, edge = self.N, self.tour, self.pos, self.edge
        if i + m <= N:
            if m >= _BULK:
                seg = self._tour_np[i : i + m][::-1].copy()
                self._tour_np[i : i + m] = seg
                self._pos_np[seg] = np.arange(i, i + m)
                self._edge_np[i : i + m - 1] = self._edge_np[i : i + m - 1][::-1].copy()
            else:
                seg = tour[i : i + m]
                seg.reverse()
                tour[i : i + m] = seg
                for k, v in enumerate(seg, i):
                    pos[v] = k
                inner = edge[i : i + m - 1]
                inner.reverse()
                edge[i : i + m - 1] = inner
        elif m >= _BULK:
            idx = np.arange(i, i + m) % N
            seg = self._tour_np[idx[::-1]]
            self._tour_np[idx] = seg
            self._pos_np[seg] = idx
            self._edge_np[idx[:-1]] = self._edge_np[idx[-2::-1]]
        else:
            lo, hi = i, i + m - 1
            while lo < hi:
                a, b = lo % N, hi % N
                u, v = tour[a], tour[b]
                tour[a], pos[v] = v, a
                tour[b], pos[u] = u, b
                lo += 1
                hi -= 1
            lo, hi = i, i + m - 2
            while lo < hi:
                a, b = lo % N, hi % N
                edge[a], edge[b] = edge[b], edge[a]
                lo += 1
                hi -= 1
        # The two edges that cross the window's ends now join different vertices.
        dist = self.dist
        edge[i - 1] = dist(tour[i - 1], tour[i % N])
        j = (i + m - 1) % N
        edge[j] = dist(tour[j], tour[j + 1 - N])

    def reverse_path(self, u: int, v: int) -> None:
        """Reverse the tour path from ``u`` forward to ``v``, or its complement if shorter."""
        i, j = self.pos[u], self.pos[v]
        m = (j - i) % self.N + 1
        if 2 * m > self.N:
            i, m = (j + 1) % self.N, self.N - m
        self.reverse_window(i, m)

    def move_segment(self, first: int, last: int, c: int, d: int, flip: bool) -> None:
        """Move the forward segment ``first..last`` between tour neighbours ``c -> d``.

        Args:
            first, last: ends of the segment, ``first`` before ``last`` in tour order.
            c, d: the insertion edge, ``d`` the successor of ``c``; both outside the segment.
            flip: insert the segment reversed (``c, last, ..., first, d``).
        """
        N = self.N
        i = self.pos[first]
        m = (self.pos[last] - i) % N + 1
        # The rest of the cycle splits into X (after the segment, up to c) and Y (from d
        # back to the segment); sliding the segment past the shorter one is cheapest.
        mx = (self.pos[c] - i - m) % N + 1
        my = N - m - mx
        if mx <= my:  # [S X] -> [X S]
            self.reverse_window(i, m + mx)
            self.reverse_window(i, mx)
            if not flip:
                self.reverse_window((i + mx) % N, m)
        else:  # [Y S] -> [S Y]
            lo = self.pos[d]
            self.reverse_window(lo, my + m)
            self.reverse_window((lo + m) % N, my)
            if not flip:
                self.reverse_window(lo, m)

    def _wake(self, *vertices: int) -> None:
        queued, queue = self._queued, self._queue
        for v in vertices:
            if not queued[v]:
                queued[v] = 1
                queue.append(v)

    # -- local search ------------------------------------------------------------------

    def descend(self, vertices) -> None:
        """Apply improving moves until none starts from a queued vertex (or time is up).

        Args:
            vertices: the vertices to queue first (their don't-look bits are cleared).
        """
        self._wake(*vertices)
        queue, queued = self._queue, self._queued
        deadline, clock = self.deadline, _CLOCK_EVERY
        while queue:
            if deadline is not None:
                clock -= 1
                if clock == 0:
                    clock = _CLOCK_EVERY
                    if time.perf_counter() > deadline:
                        self.timed_out = True
                        return
            a = queue.popleft()
            queued[a] = 0
            if self._two_opt(a) or self._or_opt(a) or self._or_insert(a):
                self._wake(a)

    def _two_opt(self, a: int) -> bool:
        """Apply the first improving 2-opt move that adds a candidate edge at ``a``."""
        tour, pos, edge, N, dist, eps = self.tour, self.pos, self.edge, self.N, self.dist, self.eps
        i = pos[a]
        succ_a, pred_a = tour[i + 1 - N], tour[i - 1]
        d_succ, d_pred = edge[i], edge[i - 1]
        longest = max(d_succ, d_pred) - eps
        for c, d_ac in zip(self.cand[a], self.cand_d[a]):
            if d_ac >= longest:
                break
            j = pos[c]
            # Replace (a, succ a), (c, succ c) by (a, c), (succ a, succ c).
            succ_c = tour[j + 1 - N]
            if c != succ_a and succ_c != a:
                delta = d_succ - d_ac + edge[j] - dist(succ_a, succ_c)
                if delta > eps:
                    self.reverse_path(succ_a, c)
                    self.length_change -= delta
                    self._wake(succ_a, c, succ_c)
                    return True
            # Replace (pred a, a), (pred c, c) by (a, c), (pred a, pred c).
            pred_c = tour[j - 1]
            if c != pred_a and pred_c != a:
                delta = d_pred - d_ac + edge[j - 1] - dist(pred_a, pred_c)
                if delta > eps:
                    self.reverse_path(a, pred_c)
                    self.length_change -= delta
                    self._wake(pred_a, c, pred_c)
                    return True
        return False

    def _segments(self, a: int):
        """The segments of 1-3 vertices that end at ``a``, with their surroundings.

        Returns:
            list of ``(seg, b, out_a, out_b, removed, forward)``: the segment's vertices
            from ``a`` to its other end ``b``, the tour neighbours just outside ``a`` and
            ``b``, the length saved by cutting it out and joining ``out_a`` to ``out_b``,
            and whether it runs forward (in tour order) from ``a``.
        """
        tour, edge, N, dist = self.tour, self.edge, self.N, self.dist
        i = self.pos[a]
        f1, f2, f3 = tour[(i + 1) % N], tour[(i + 2) % N], tour[(i + 3) % N]
        b1, b2, b3 = tour[i - 1], tour[i - 2], tour[i - 3]
        e_f0, e_f1, e_f2 = edge[i], edge[(i + 1) % N], edge[(i + 2) % N]
        e_b0, e_b1, e_b2 = edge[i - 1], edge[i - 2], edge[i - 3]
        # A segment needs at least three vertices outside it for a move to exist.
        found = [((a,), a, b1, f1, e_b0 + e_f0 - dist(b1, f1), True)]
        if N >= 5:
            found.append(((a, f1), f1, b1, f2, e_b0 + e_f1 - dist(b1, f2), True))
            found.append(((a, b1), b1, f1, b2, e_f0 + e_b1 - dist(f1, b2), False))
        if N >= 6:
            found.append(((a, f1, f2), f2, b1, f3, e_b0 + e_f2 - dist(b1, f3), True))
            found.append(((a, b1, b2), b2, f1, b3, e_f0 + e_b2 - dist(f1, b3), False))
        return found

    def _or_opt(self, a: int) -> bool:
        """Apply the first improving move of a 1-3 vertex segment from ``a`` to a candidate."""
        tour, pos, edge, N, dist, eps = self.tour, self.pos, self.edge, self.N, self.dist, self.eps
        cand, cand_d = self.cand[a], self.cand_d[a]
        for seg, b, out_a, out_b, removed, forward in self._segments(a):
            if removed <= eps:
                continue
            for c, d_ac in zip(cand, cand_d):
                gain = removed - d_ac
                if gain <= eps:
                    break
                if c in seg:
                    continue
                j = pos[c]
                succ_c, pred_c = tour[j + 1 - N], tour[j - 1]
                # New edges (c, a) and (b, e) replace the tour edge (c, e).
                if succ_c not in seg:
                    delta = gain + edge[j] - dist(b, succ_c)
                    if delta > eps:
                        # The stretch becomes c, a..b, succ c.
                        first, last = (a, b) if forward else (b, a)
                        self.move_segment(first, last, c, succ_c, flip=not forward)
                        self.length_change -= delta
                        self._wake(out_a, out_b, a, b, c, succ_c)
                        return True
                if pred_c not in seg:
                    delta = gain + edge[j - 1] - dist(b, pred_c)
                    if delta > eps:
                        # The stretch becomes pred c, b..a, c.
                        first, last = (a, b) if forward else (b, a)
                        self.move_segment(first, last, pred_c, c, flip=forward)
                        self.length_change -= delta
                        self._wake(out_a, out_b, a, b, c, pred_c)
                        return True
        return False

    def _or_insert(self, a: int) -> bool:
        """Apply the first improving move of a segment from a candidate into an edge at ``a``."""
        tour, pos, edge, N, dist, eps = self.tour, self.pos, self.edge, self.N, self.dist, self.eps
        i = pos[a]
        succ_a, pred_a = tour[i + 1 - N], tour[i - 1]
        d_succ, d_pred = edge[i], edge[i - 1]
        longest = max(d_succ, d_pred) - eps
        for c, d_ac in zip(self.cand[a], self.cand_d[a]):
            if d_ac >= longest:
                break
            segments = self._segments(c)
            for e, gain in ((succ_a, d_succ - d_ac), (pred_a, d_pred - d_ac)):
                if gain <= eps:
                    continue
                for seg, b, out_c, out_b, removed, forward in segments:
                    if a in seg or e in seg:
                        continue
                    # New edges (a, c), (b, e) and (out_c, out_b) replace (a, e) and the
                    # segment's two outer edges.
                    delta = gain + removed - dist(b, e)
                    if delta > eps:
                        first, last = (c, b) if forward else (b, c)
                        if e == succ_a:  # a, c..b, e
                            self.move_segment(first, last, a, e, flip=not forward)
                        else:  # e, b..c, a
                            self.move_segment(first, last, e, a, flip=forward)
                        self.length_change -= delta
                        self._wake(out_c, out_b, a, b, c, e)
                        return True
        return False

    # -- iterated local search ---------------------------------------------------------

    def iterate(self, kicks: int, rng: np.random.Generator) -> None:
        """Kick, repair by local search, keep if not longer; ``kicks`` times (or until time is up).

        Args:
            kicks: number of kicks.
            rng: the only source of randomness.
        """
        N, tour, edge, dist, deadline = self.N, self.tour, self.edge, self.dist, self.deadline
        span = min(KICK_SEGMENT_MAX, (N - 2) // 2)
        if span < 1:
            return
        # One draw per kick, row by row: the first k kicks of a longer run are the same
        # k kicks, so with one seed more kicks never give a longer route.
        for u_start, u_a, u_b in rng.random((kicks, 3)).tolist():
            i, la, lb = int(u_start * N), 1 + int(u_a * span), 1 + int(u_b * span)
            if self.timed_out or (deadline is not None and time.perf_counter() > deadline):
                return
            j, k = (i + la) % N, (i + la + lb) % N
            p, a0 = tour[i], tour[i + 1 - N]
            a1, b0 = tour[j], tour[j + 1 - N]
            b1, q = tour[k], tour[k + 1 - N]
            if edge[i] < 0 or edge[j] < 0 or edge[k] < 0:
                continue  # the fixed depot-start edge, the only negative one, would be cut
            before = self.length_change
            cut = edge[i] + edge[j] + edge[k]
            self.length_change += dist(p, b0) + dist(b1, a0) + dist(a1, q) - cut
            self.log = []
            # p [A B] q -> p [B^r A^r] q -> p [B A^r] q -> p [B A] q
            self.reverse_window((i + 1) % N, la + lb)
            self.reverse_window((i + 1) % N, lb)
            self.reverse_window((i + 1 + lb) % N, la)
            self.descend((p, a0, a1, b0, b1, q))
            log, self.log = self.log, None
            if self.length_change > before:
                for start, m in reversed(log):
                    self.reverse_window(start, m)
                self.length_change = before
                # The restored tour is the old local optimum: nothing needs looking at.
                while self._queue:
                    self._queued[self._queue.pop()] = 0


# -- set-up helpers ----------------------------------------------------------------------


def _validated_order(order: ArrayLike, n: int) -> np.ndarray:
    o = np.asarray(order)
    if o.shape != (n,) or not np.issubdtype(o.dtype, np.integer):
        raise PlannerError(f"order must be {n} integer vertex indices, got shape {o.shape}")
    o = o.astype(np.intp)
    if not np.array_equal(np.sort(o), np.arange(n)):
        raise PlannerError(f"order must be a permutation of range({n})")
    return o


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
        options = [o, [o[1], o[0], o[2]], [o[0], o[2], o[1]]]
    return np.array(min(options, key=problem.path_length), dtype=np.intp)


def _distance_function(problem: Problem, depot: int, fixed: int | None):
    """The distance used by the search, and a length scale of the instance.

    Args:
        problem: the instance.
        depot: index of the virtual depot vertex, or -1 for none (closed tours).
        fixed: the vertex whose depot edge is permanent (fixed start), or None.

    Returns:
        ``(dist, scale)``: ``dist(u, v) -> float`` is the problem's distance, 0 between
        the depot and any vertex but ``fixed``, and ``-M`` between the depot and
        ``fixed``; ``scale`` is an upper bound of the largest distance.
    """
    if problem.has_matrix or problem.points is None:
        m = np.ascontiguousarray(problem.matrix(), dtype=np.float64)
        scale = float(m.max())
    else:
        p = problem.points
        scale = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    # -M outweighs any gain, since a move adds and removes at most three edges each.
    to_depot = [0.0] * (problem.n + 1)
    if fixed is not None:
        to_depot[fixed] = -(10.0 * scale + 1.0)

    # One closure per representation, each with the depot test inlined: this function
    # is the innermost call of the search.
    if problem.has_matrix or problem.points is None:
        rows = [memoryview(row) for row in m]

        def dist(u: int, v: int) -> float:
            if u == depot:
                return to_depot[v]
            if v == depot:
                return to_depot[u]
            return rows[u][v]

    elif problem.points.shape[1] == 2:
        xs, ys = problem.points[:, 0].tolist(), problem.points[:, 1].tolist()
        hypot = math.hypot

        def dist(u: int, v: int) -> float:
            if u == depot:
                return to_depot[v]
            if v == depot:
                return to_depot[u]
            return hypot(xs[u] - xs[v], ys[u] - ys[v])

    else:
        pts = [tuple(row) for row in problem.points.tolist()]
        euclid = math.dist

        def dist(u: int, v: int) -> float:
            if u == depot:
                return to_depot[v]
            if v == depot:
                return to_depot[u]
            return euclid(pts[u], pts[v])

    return dist, scale


def _candidate_lists(problem: Problem, dist, depot: int, fixed: int | None):
    """Per vertex, its ``NEIGHBOURS`` nearest vertices (the depot first) and their distances.

    Returns:
        ``(cand, cand_d)``: lists indexed by vertex (the depot's lists are empty), each
        sorted by distance.
    """
    nb = problem.neighbours(NEIGHBOURS).tolist()
    if depot >= 0:
        # The depot is at distance 0 from all: the first candidate of each vertex
        # (except the fixed start, whose edge to it is permanent).
        nb = [row if v == fixed else [depot] + row for v, row in enumerate(nb)]
        nb.append([])
    cand_d = [[dist(v, c) for c in row] for v, row in enumerate(nb)]
    return nb, cand_d


def _unroll(cycle: list[int], depot: int, start: int | None, endpoints: Endpoints) -> np.ndarray:
    """Turn the search's cycle back into an order that honours the endpoint mode."""
    if endpoints is Endpoints.CLOSED:
        k = cycle.index(start)
        return np.array(cycle[k:] + cycle[:k], dtype=np.intp)
    k = cycle.index(depot)
    path = cycle[k + 1 :] + cycle[:k]
    if endpoints is Endpoints.FIXED_START and path[0] != start:
        path.reverse()
    return np.array(path, dtype=np.intp)
