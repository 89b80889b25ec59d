"""Iterated local search over candidate lists: the deterministic engine for many stops.

1. *Start*: the greedy-edge tour over k-nearest-neighbour candidate lists (:mod:`.candidates`).
2. *Local search* (:func:`local_search`), driven by a queue of "dirty" nodes (don't-look bits:
   a node whose surroundings did not change is not looked at again). At each node, first
   improvement among: a placement move (:func:`replace_step`, when stops may stand at one of
   several points), 2-opt (:func:`two_opt_step`), Or-opt of 1-3 nodes (:func:`or_opt_step`) and
   a Lin-Kernighan chain of up to :data:`CHAIN_DEPTH` 2-opt exchanges (:func:`chain_step`,
   the sequential 3-opt moves), each only towards a node's candidates.
3. *Kicks*: a fixed number of seeded double bridges whose cuts lie close together
   (:func:`~fieldscout.planning.ordering.tour.segment_double_bridge`), repaired by local
   search from their six ends; a kick is kept unless the tour got longer (equal lengths are
   common on a grid, and drifting across them measured better) and undone from a log of its
   reversals otherwise.

Work is bounded by counts (moves, kicks), never by the clock, so the same stops and seed give
the same path on any machine.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ...errors import InputError
from .candidates import greedy_tour, nearest_neighbours
from .stops import Stops
from .tour import dist, or_opt_move, pred, segment_double_bridge, set_option, succ, two_opt_move, undo

__all__ = ["CHAIN_DEPTH", "KICK_WINDOW", "KNN_NEIGHBOURS", "chain_step", "knn_ils", "knn_ils_kicks", "knn_ils_order",
           "local_search", "or_opt_step", "replace_step", "two_opt_step"]

#: Candidate-list length: 2-opt and Or-opt only try to join a node to its nearest few.
KNN_NEIGHBOURS = 10
#: Most 2-opt exchanges in one Lin-Kernighan chain: 3 finds the sequential 3-opt moves.
CHAIN_DEPTH = 3
#: A kick's cuts lie within this many consecutive positions (50 measured best of 10-200).
KICK_WINDOW = 50
_EPS = 1e-9


@njit(cache=True)
def _nb(tour, pos, v, direction):
    return succ(tour, pos, v) if direction > 0 else pred(tour, pos, v)


@njit(cache=True)
def _push(queue, queued, head_tail, v):
    if not queued[v]:
        queued[v] = True
        queue[head_tail[1] % queue.shape[0]] = v
        head_tail[1] += 1


@njit(cache=True)
def _dist_to(i, x, y, geo):
    """Distance from node ``i`` to the point (x, y), for a node that may move (so from the
    dummy it is always the far cost)."""
    if i == geo[3]:
        return geo[5]
    xy = geo[1]
    dx = abs(xy[i, 0] - x)
    dy = abs(xy[i, 1] - y)
    if geo[2]:
        return np.sqrt(dx * dx + dy * dy)
    return dx + dy


@njit(cache=True)
def replace_step(tour, pos, geo, a, queue, queued, ht, log):
    """Stand ``a`` at the option nearest its two neighbours, if that shortens the tour (the
    placement move of the generalised TSP); returns the gain."""
    ox, oy, nopt, choice = geo[6], geo[7], geo[8], geo[9]
    if a >= nopt.shape[0] or nopt[a] <= 1:
        return 0.0
    p = pred(tour, pos, a)
    n = succ(tour, pos, a)
    now = dist(p, a, geo) + dist(a, n, geo)
    best = now - _EPS
    best_c = -1
    for c in range(nopt[a]):
        if c != choice[a]:
            v = _dist_to(p, ox[a, c], oy[a, c], geo) + _dist_to(n, ox[a, c], oy[a, c], geo)
            if v < best:
                best = v
                best_c = c
    if best_c < 0:
        return 0.0
    k = log[0, 0]
    if k >= 0:
        log[k + 1, 0] = -1 - a
        log[k + 1, 1] = choice[a]
        log[0, 0] = k + 1
    set_option(geo, a, best_c)
    for v in (p, a, n):
        _push(queue, queued, ht, v)
    return now - best


@njit(cache=True)
def two_opt_step(tour, pos, knn, geo, a, queue, queued, ht, log):
    """First improving 2-opt exchange that joins ``a`` to a candidate; returns the gain (0: none)."""
    for direction in (1, -1):
        b = _nb(tour, pos, a, direction)
        d_ab = dist(a, b, geo)
        for t in range(knn.shape[1]):
            c = knn[a, t]
            d_ac = dist(a, c, geo)
            if d_ac >= d_ab - _EPS:
                break  # candidates are sorted: no later one can gain
            d = _nb(tour, pos, c, direction)
            if c == b or d == a:
                continue
            gain = d_ab + dist(c, d, geo) - d_ac - dist(b, d, geo)
            if gain > _EPS:
                two_opt_move(tour, pos, a, b, c, d, log)
                for v in (a, b, c, d):
                    _push(queue, queued, ht, v)
                return gain
    return 0.0


@njit(cache=True)
def or_opt_step(tour, pos, knn, geo, a, queue, queued, ht, log):
    """First improving move of a segment of 1-3 nodes starting at ``a`` (either way along the
    tour) next to a candidate of one of its ends, in either orientation; returns the gain."""
    m = tour.shape[0]
    dummy = geo[3]
    for direction in (1, -1):
        s2 = a
        for length in range(1, 4):
            if m < length + 3:
                break
            if length > 1:
                s2 = _nb(tour, pos, s2, direction)
            if s2 == dummy or a == dummy:
                break
            mid = _nb(tour, pos, a, direction) if length == 3 else -1
            p = _nb(tour, pos, a, -direction)
            n = _nb(tour, pos, s2, direction)
            removed = dist(p, a, geo) + dist(s2, n, geo) - dist(p, n, geo)
            if removed <= _EPS:
                continue
            for side in range(2):
                x = a if side == 0 else s2
                y = s2 if side == 0 else a
                for t in range(knn.shape[1]):
                    c = knn[x, t]
                    d_cx = dist(c, x, geo)
                    if d_cx >= removed - _EPS:
                        break
                    if c == a or c == s2 or c == mid:
                        continue
                    for e in (succ(tour, pos, c), pred(tour, pos, c)):
                        if e == a or e == s2 or e == mid or (c == p and e == n) or (c == n and e == p):
                            continue
                        gain = removed + dist(c, e, geo) - d_cx - dist(y, e, geo)
                        if gain > _EPS:
                            or_opt_move(tour, pos, a, s2, p, n, c, e, x, log)
                            for v in (p, n, c, e, a, s2):
                                _push(queue, queued, ht, v)
                            return gain
    return 0.0


@njit(cache=True)
def chain_step(tour, pos, knn, geo, t1, queue, queued, ht, log, trial_log, max_depth):
    """A Lin-Kernighan chain of 2-opt exchanges from ``t1`` (3-opt and deeper sequential moves):
    break (t1, t2), join t2 to a candidate t3, break (t3, t4) so that (t4, t1) closes a cycle,
    then close or go on from t4 with the candidate that leaves the most gain. Every first
    candidate is tried; the best prefix of a chain is kept if it gains. Returns the gain."""
    n_real = knn.shape[0]
    for direction in (1, -1):
        t2 = _nb(tour, pos, t1, direction)
        if t2 >= n_real:
            continue
        first = t2
        g0 = dist(t1, first, geo)
        for first_choice in range(knn.shape[1]):
            c0 = knn[first, first_choice]
            if g0 - dist(first, c0, geo) <= _EPS:
                break
            trial_log[0, 0] = 0
            g = g0
            t2 = first
            best_gain = 0.0
            best_entries = 0
            best_depth = 0
            depth = 0
            while depth < max_depth and t2 < n_real:
                ahead = 1 if succ(tour, pos, t1) == t2 else -1
                t3 = -1
                t4 = -1
                best_g = -np.inf
                # the first exchange takes each candidate in turn (breadth k); deeper ones take
                # the candidate that leaves the most gain (breadth 1, Lin-Kernighan's look-ahead)
                for t in range(knn.shape[1]):
                    c = c0 if depth == 0 else knn[t2, t]
                    g1 = g - dist(t2, c, geo)
                    if g1 <= _EPS:
                        break
                    if c != t1:
                        d = _nb(tour, pos, c, -ahead)
                        if d != t2 and g1 + dist(c, d, geo) > best_g:
                            best_g = g1 + dist(c, d, geo)
                            t3 = c
                            t4 = d
                    if depth == 0:
                        break
                if t3 < 0:
                    break
                two_opt_move(tour, pos, t2, t1, t3, t4, trial_log)  # t1 [t2 .. t4] t3 -> t1 [t4 .. t2] t3
                g = best_g
                depth += 1
                trial_log[depth, 2] = t3  # the chain's nodes, to be looked at again if it is kept
                trial_log[depth, 3] = t4
                close = g - dist(t4, t1, geo)
                if close > best_gain + _EPS:
                    best_gain = close
                    best_entries = trial_log[0, 0]
                    best_depth = depth
                t2 = t4
            undo(tour, pos, trial_log, geo, best_entries)
            if best_gain > _EPS:
                k = log[0, 0]
                if k >= 0:  # the kept exchanges join the caller's undo log
                    for e in range(1, best_entries + 1):
                        log[k + e, 0] = trial_log[e, 0]
                        log[k + e, 1] = trial_log[e, 1]
                    log[0, 0] = k + best_entries
                _push(queue, queued, ht, t1)
                _push(queue, queued, ht, first)
                for e in range(1, best_depth + 1):
                    _push(queue, queued, ht, trial_log[e, 2])
                    _push(queue, queued, ht, trial_log[e, 3])
                return best_gain
    return 0.0


@njit(cache=True)
def local_search(tour, pos, knn, geo, queue, queued, ht, log, trial_log, max_moves, max_depth):
    """Apply improving moves until no dirty node has one (or ``max_moves``); returns the gain."""
    total = 0.0
    moves = 0
    n_real = knn.shape[0]
    while ht[0] < ht[1] and moves < max_moves:
        a = queue[ht[0] % queue.shape[0]]
        ht[0] += 1
        queued[a] = False
        if a >= n_real:
            continue  # the dummy has no candidates
        gain = replace_step(tour, pos, geo, a, queue, queued, ht, log)
        if gain == 0.0:
            gain = two_opt_step(tour, pos, knn, geo, a, queue, queued, ht, log)
        if gain == 0.0:
            gain = or_opt_step(tour, pos, knn, geo, a, queue, queued, ht, log)
        if gain == 0.0 and max_depth > 1:
            gain = chain_step(tour, pos, knn, geo, a, queue, queued, ht, log, trial_log, max_depth)
        if gain > 0.0:
            total += gain
            moves += 1
            _push(queue, queued, ht, a)
    return total


@njit(cache=True)
def _search(tour, knn, geo, kicks, window, seed, max_depth, max_moves, kick_moves):
    """Local search from ``tour`` (changed in place and returned), then ``kicks`` seeded local
    double bridges. A kick is kept when the repaired cycle is no longer (equal lengths are
    common on a grid, and drifting across them helps), else undone."""
    np.random.seed(seed)  # noqa: NPY002 - numba's generator is seeded this way, per call
    m = tour.shape[0]
    dummy = geo[3]
    pos = np.empty(m, dtype=np.int64)
    for i in range(m):
        pos[tour[i]] = i
    queue = np.empty(m, dtype=np.int64)
    queued = np.zeros(m, dtype=np.bool_)
    ht = np.zeros(2, dtype=np.int64)  # queue head and tail (counters; indices modulo m)
    for i in range(m):
        _push(queue, queued, ht, tour[i])
    log = np.full((1, 2), -1, dtype=np.int64)  # no undo log for the first descent
    trial_log = np.zeros((max_depth + 2, 4), dtype=np.int64)  # a chain's exchanges and nodes, on trial
    local_search(tour, pos, knn, geo, queue, queued, ht, log, trial_log, max_moves, max_depth)
    window = min(window, m - 2)
    if window < 3:
        return tour
    # a kick is undone from the log of its reversals: max(3, depth) per move at most
    log = np.zeros((max(3, max_depth) * kick_moves + 2, 2), dtype=np.int64)
    for _ in range(kicks):
        i = np.random.randint(m)  # noqa: NPY002
        o1 = 1 + np.random.randint(window - 1)  # noqa: NPY002
        o2 = o1 + 1 + np.random.randint(window - o1)  # noqa: NPY002
        if dummy >= 0:
            off = pos[dummy] - i
            if off < 0:
                off += m
            if off <= o2 + 1:
                continue  # the dummy stays between the path's ends: kick elsewhere
        log[0, 0] = 0
        delta = segment_double_bridge(tour, pos, i, o1, o2, geo)
        for off in (0, 1, o1, o1 + 1, o2, o2 + 1):
            _push(queue, queued, ht, tour[(i + off) % m])
        delta -= local_search(tour, pos, knn, geo, queue, queued, ht, log, trial_log, kick_moves, max_depth)
        while ht[0] < ht[1]:  # a search cut short leaves nodes queued: forget them
            queued[queue[ht[0] % m]] = False
            ht[0] += 1
        if delta > _EPS:
            undo(tour, pos, log, geo)
            segment_double_bridge(tour, pos, i, o2 - o1, o2, geo)  # swap the segments back
    return tour


def knn_ils_kicks(n: int) -> int:
    """Kicks for ``n`` stops: 10 per stop from 2000 (within 1 % of fast-tsp's 10-second tours at
    200 stops in ~0.1 s), growing by 3 per stop beyond 500: 8000 at 1000 stops, 20000 at 5000
    (~0.4 s and ~1 s of search on one core; an onboard computer may be several times slower)."""
    return max(2000, min(10 * int(n), 5000 + 3 * int(n)))


def knn_ils(stops: Stops, *, seed: int = 0, initial: list[int] | None = None, kicks: int | None = None,
            options: list[NDArray[np.float64]] | None = None, choice: list[int] | None = None,
            neighbours: int = KNN_NEIGHBOURS, depth: int = CHAIN_DEPTH,
            window: int = KICK_WINDOW) -> tuple[list[int], list[int] | None]:
    """Shortest path through ``stops`` by iterated local search over candidate lists, each
    node optionally standing at the best of several points (a generalised TSP).

    Parameters
    ----------
    stops : Stops
    seed : int
        Seed of the kicks.
    initial : list of int, optional
        A path to start from (node 0 first, ``stops.end`` last if fixed); by default the
        greedy-edge tour.
    kicks : int, optional
        Number of kicks; default :func:`knn_ils_kicks` of the number of free stops. 0: local
        search only.
    options : list of arrays (k_i, 2), optional
        The points node i may stand at (coordinates stops only); ``stops.xy[i]`` must be one of
        them, given by ``choice[i]``. Node 0 and a fixed end stay where they are.
    choice : list of int, optional
        The option each node stands at now (required with ``options``).
    neighbours : int
        Candidate-list length.
    depth : int
        Most 2-opt exchanges in one Lin-Kernighan chain (1: none).
    window : int
        The kicks' three cuts lie within this many consecutive positions.

    Returns
    -------
    path : list of int
        The nodes in visiting order from 0 (ending at ``stops.end`` if fixed; a closed tour does
        not repeat 0).
    choice : list of int or None
        With ``options``: the option each node (by node index) stands at.
    """
    m = stops.m
    end = stops.end
    if len(stops.middle) <= 1 and options is None:  # nothing to search
        return [0, *stops.middle] + ([end] if end not in (None, 0) else []), None
    closed = end == 0
    dummy = -1 if closed else m
    if stops.dist is not None:
        if options is not None:
            raise InputError("placement options need stops given by coordinates")
        dmat, xy = np.array(stops.dist, dtype=np.float64), np.zeros((0, 2))
        span = float(dmat.max())
    else:
        dmat, xy = np.zeros((0, 0)), np.array(stops.xy, dtype=np.float64)
        span = float(np.ptp(xy[:, 0]) + np.ptp(xy[:, 1]))
    if options is None:
        ox = oy = np.zeros((0, 0))
        nopt = chosen = np.zeros(0, dtype=np.int64)
    else:
        if len(options) != m or choice is None or len(choice) != m:
            raise InputError(f"options and choice need one entry per stop ({m})")
        k = max(len(o) for o in options)
        ox, oy = np.zeros((m, k)), np.zeros((m, k))
        nopt = np.array([len(o) for o in options], dtype=np.int64)
        for i, o in enumerate(options):
            ox[i, : len(o)], oy[i, : len(o)] = o[:, 0], o[:, 1]
        nopt[0] = 1 if nopt[0] else 0  # the start stays
        if end not in (None, 0):
            nopt[end] = min(nopt[end], 1)
        chosen = np.array(choice, dtype=np.int64)
        if not np.allclose(xy, np.stack([ox[np.arange(m), chosen], oy[np.arange(m), chosen]], axis=1)):
            raise InputError("each stop's coordinates must be its chosen option")
        span += float(np.ptp(ox[nopt > 0]) + np.ptp(oy[nopt > 0]))
    # far enough that the dummy's place between the path's ends is never worth giving up
    big = 4.0 * span + 1.0
    geo = (dmat, xy, stops.metric == "euclidean", dummy, -1 if end is None else end, big, ox, oy, nopt, chosen)
    knn = nearest_neighbours(m, int(neighbours), geo)
    if initial is None:
        tour = greedy_tour(m, knn, geo)
    else:
        path = [int(v) for v in initial]
        if closed and len(path) > 1 and path[-1] == 0:
            path = path[:-1]
        if sorted(path) != list(range(m)) or path[0] != 0 or (end not in (None, 0) and path[-1] != end):
            raise InputError("initial must visit every stop once, from node 0 (to the fixed end)")
        tour = np.asarray(path if closed else [*path, dummy], dtype=np.int64)
    n_kicks = knn_ils_kicks(len(stops.middle)) if kicks is None else int(kicks)
    # bounds on the moves of one descent, far above what converging takes, against any cycling
    best = _search(tour, knn, geo, n_kicks, int(window), int(seed), max(1, int(depth)), 1000 * m + 1000, 1000)
    # read the path from node 0, away from the dummy
    k = int(np.flatnonzero(best == 0)[0])
    rolled = np.roll(best, -k)
    if not closed and rolled[1] == dummy:
        rolled = np.roll(rolled[::-1], 1)
    out = [int(v) for v in rolled if v != dummy]
    if end not in (None, 0) and out[-1] != end:  # cannot happen while big outweighs any saving
        out.remove(end)
        out.append(end)
    return out, (None if options is None else chosen.tolist())


def knn_ils_order(stops: Stops, *, seed: int = 0, initial: list[int] | None = None,
                  kicks: int | None = None, **options: Any) -> list[int]:
    """The path of :func:`knn_ils` (its ordering-engine face, in
    :data:`~fieldscout.planning.ordering.ORDERINGS`)."""
    return knn_ils(stops, seed=seed, initial=initial, kicks=kicks, **options)[0]
