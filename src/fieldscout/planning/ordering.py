"""Visiting order: the shortest path from a start through every stop (an open-path TSP, or a
tour back to launch).

Two engines. Our own iterated local search (compiled 2-opt/Or-opt with seeded double-bridge
kicks) is the default up to 60 stops: it is deterministic, which missions need (same seed, same
flight; a resumed mission must replay the same decisions), and it finds the CP-SAT optimum on the
paper's n = 21 instances in ~2 ms. Beyond, fast-tsp (MIT wheel, Or-opt/Lin-Kernighan) is ~1 %
shorter in the same time; it is time-limited and seeded internally, so its tours can differ
from run to run (measured: 4 distinct tours in 5 runs at n = 23). pyvrp's richer model
(prizes, distance limits) is not needed once :mod:`fieldscout.planning.orienteering` handles the
budget.
"""

from __future__ import annotations

import itertools

import fast_tsp
import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["order_stops", "path_length", "polish_path"]

# fast-tsp takes uint16 distances: scale the real ones into [0, _SCALE] and keep the
# "forbidden" dummy edges at _FAR, beyond any real path segment.
_SCALE = 20000
_FAR = 65000


def path_length(dist: NDArray[np.float64], path: NDArray[np.int64] | list[int]) -> float:
    """Sum of ``dist`` along consecutive nodes of ``path``."""
    p = np.asarray(path, dtype=np.int64)
    return float(dist[p[:-1], p[1:]].sum()) if len(p) > 1 else 0.0


@njit(cache=True)
def _polish(dist, path, fixed_end):
    """2-opt and Or-opt (segments of 1-3, either direction) on a path whose first node is fixed
    (and its last too when ``fixed_end``), first improvement, until no move helps."""
    n = path.shape[0]
    last = n - 2 if fixed_end else n - 1  # last movable position
    eps = 1e-9
    improved = True
    while improved:
        improved = False
        # 2-opt: reverse path[i..j]
        for i in range(1, last):
            for j in range(i + 1, last + 1):
                a = path[i - 1]
                b = path[i]
                c = path[j]
                before = dist[a, b]
                after = dist[a, c]
                if j + 1 < n:
                    d = path[j + 1]
                    before += dist[c, d]
                    after += dist[b, d]
                if after < before - eps:
                    lo, hi = i, j
                    while lo < hi:
                        t = path[lo]
                        path[lo] = path[hi]
                        path[hi] = t
                        lo += 1
                        hi -= 1
                    improved = True
        # Or-opt: move path[i..i+s-1] between two other neighbours, possibly reversed
        for s in range(1, 4):
            for i in range(1, last - s + 2):
                j = i + s - 1
                a = path[i - 1]
                b = path[i]
                c = path[j]
                remove_gain = dist[a, b]
                if j + 1 < n:
                    d = path[j + 1]
                    remove_gain += dist[c, d] - dist[a, d]
                best = -eps
                best_k = -1
                best_rev = False
                for k in range(0, n - 1 if fixed_end else n):
                    # insert between path[k] and path[k+1] (or after the open end)
                    if k >= i - 1 and k <= j:
                        continue
                    p = path[k]
                    if k + 1 < n:
                        q = path[k + 1]
                        base = dist[p, q]
                        fwd = dist[p, b] + dist[c, q] - base
                        rev = dist[p, c] + dist[b, q] - base
                    else:
                        fwd = dist[p, b]
                        rev = dist[p, c]
                    if remove_gain - fwd > best:
                        best = remove_gain - fwd
                        best_k = k
                        best_rev = False
                    if remove_gain - rev > best:
                        best = remove_gain - rev
                        best_k = k
                        best_rev = True
                if best_k >= 0 and best > eps:
                    seg = path[i : j + 1].copy()
                    if best_rev:
                        seg = seg[::-1].copy()
                    rest = np.concatenate((path[:i], path[j + 1 :]))
                    k2 = best_k if best_k < i else best_k - s
                    path[:] = np.concatenate((rest[: k2 + 1], seg, rest[k2 + 1 :]))
                    improved = True
    return path


@njit(cache=True)
def _ils(dist, path, fixed_end, kicks, seed):
    """Iterated local search: polish, then repeatedly apply a random double-bridge kick to
    the best path and polish it, keeping improvements. Seeded: same inputs, same path."""
    np.random.seed(seed)  # noqa: NPY002 - numba's generator is seeded this way, per call
    n = path.shape[0]
    last = n - 2 if fixed_end else n - 1
    best = _polish(dist, path.copy(), fixed_end)
    best_len = 0.0
    for t in range(n - 1):
        best_len += dist[best[t], best[t + 1]]
    if last < 4:
        return best
    for _ in range(kicks):
        cuts = np.sort(np.random.choice(last, 3, replace=False) + 1)  # noqa: NPY002
        p1, p2, p3 = cuts[0], cuts[1], cuts[2]
        if p3 - p1 < 2:
            continue
        trial = np.concatenate((best[:p1], best[p2 : p3 + 1], best[p1:p2], best[p3 + 1 :]))
        trial = _polish(dist, trial, fixed_end)
        length = 0.0
        for t in range(n - 1):
            length += dist[trial[t], trial[t + 1]]
        if length < best_len - 1e-9:
            best = trial
            best_len = length
    return best


def polish_path(dist: NDArray[np.float64], path: list[int] | NDArray[np.int64], fixed_end: bool) -> list[int]:
    """Improve ``path`` (first node fixed; last too when ``fixed_end``) by 2-opt and Or-opt."""
    p = np.asarray(path, dtype=np.int64).copy()
    if len(p) < 3:
        return p.tolist()
    return _polish(np.ascontiguousarray(dist, dtype=np.float64), p, fixed_end).tolist()


def order_stops(dist: NDArray[np.float64], *, end: int | None = None, time_limit_s: float = 0.05,
                solver: str = "auto", seed: int = 0) -> list[int]:
    """Shortest path from node 0 through every node of ``dist``.

    Parameters
    ----------
    dist : ndarray (m, m)
        Symmetric distances; node 0 is the start.
    end : int, optional
        A node the path must finish at (0 for a closed tour back to the start); by default the
        path ends wherever is shortest.
    time_limit_s : float
        Wall-clock cap for fast-tsp's search (it stops earlier once converged).
    solver : {"auto", "ils", "fast-tsp"}
        ``"ils"``: nearest-neighbour start, 2-opt/Or-opt and seeded double-bridge kicks,
        deterministic; optimal on the paper's n = 21 instances measured in ~2 ms.
        ``"fast-tsp"``: fast-tsp's Or-opt/Lin-Kernighan search, about 1 % shorter than the ILS
        on hundreds of stops but not reproducible (seeded internally, time-limited).
        ``"auto"`` (default): ILS up to :data:`ILS_MAX_STOPS` stops, fast-tsp beyond.
    seed : int
        Seed of the ILS kicks.

    Returns
    -------
    list of int
        The nodes in visiting order, starting with 0 (and ending with ``end`` if given; a closed
        tour does not repeat 0).
    """
    if solver not in ("auto", "ils", "fast-tsp"):
        raise ValueError(f"unknown ordering solver {solver!r}; expected auto, ils or fast-tsp")
    m = dist.shape[0]
    middle = [v for v in range(1, m) if v != end]
    if m <= 1:
        return [0]
    if len(middle) <= 7:
        return _brute_force(dist, middle, end)
    if solver == "ils" or (solver == "auto" and len(middle) <= ILS_MAX_STOPS):
        return _ils_order(dist, middle, end, seed)
    top = float(dist.max())
    scale = _SCALE / top if top > 0 else 1.0
    d_int = np.rint(dist * scale).astype(np.int64)
    if end == 0:
        tour = _find_tour(d_int, time_limit_s)
        k = tour.index(0)
        path = tour[k:] + tour[:k]
        path = polish_path(dist, [*path, 0], fixed_end=True)[:-1]
        return path
    # a dummy node tied to the start (and to the end, if one is fixed) turns the path into a tour
    dummy = m
    big = np.full((m + 1, m + 1), 0, dtype=np.int64)
    big[:m, :m] = d_int
    big[dummy, :] = big[:, dummy] = _FAR
    big[dummy, dummy] = 0
    big[dummy, 0] = big[0, dummy] = 0
    if end is not None:
        big[dummy, end] = big[end, dummy] = 0
    tour = _find_tour(big, time_limit_s)
    k = tour.index(dummy)
    seq = tour[k + 1 :] + tour[:k]
    if seq[-1] == 0:
        seq = seq[::-1]
    if seq[0] != 0:  # the search left the dummy away from the start: rotate the start to the front
        seq.remove(0)
        seq = [0, *seq]
    if end is not None and seq[-1] != end:
        seq.remove(end)
        seq.append(end)
    return polish_path(dist, seq, fixed_end=end is not None)


#: Up to this many stops "auto" orders with the deterministic ILS.
ILS_MAX_STOPS = 60


def ils_kicks(n: int) -> int:
    """Kicks for ``n`` stops: enough to find the optimum at the paper's n = 21 on nearly every
    instance measured, and to stay near 0.1 s at n = 200."""
    return int(np.clip(4000 // max(n, 1), 20, 400))


def _ils_order(dist: NDArray[np.float64], middle: list[int], end: int | None, seed: int) -> list[int]:
    # nearest neighbour from the start, then iterated local search
    left = set(middle)
    path = [0]
    while left:
        here = path[-1]
        nxt = min(left, key=lambda v: (dist[here, v], v))
        path.append(nxt)
        left.remove(nxt)
    if end is not None:
        path.append(end)
    kicks = ils_kicks(len(middle))
    out = _ils(np.ascontiguousarray(dist, dtype=np.float64), np.asarray(path, dtype=np.int64),
               end is not None, kicks, int(seed)).tolist()
    return out[:-1] if end == 0 else out


#: fast-tsp solves up to 20 nodes exactly by Held-Karp, which takes ~60 ms at 20 nodes; from
#: this size on, copies of node 0 pad the instance past 20 so that its local search runs.
_PAD_FROM = 15


def _find_tour(d_int: NDArray[np.int64], time_limit_s: float) -> list[int]:
    m = d_int.shape[0]
    if not _PAD_FROM <= m <= 20:
        return fast_tsp.find_tour(d_int, time_limit_s, stop_when_converged=True)
    # a copy of node 0 has node 0's distances and lies at 0 from it: an optimal tour of the
    # padded matrix visits the copies next to node 0 at no cost, so it is optimal here too
    pad = 21 - m
    idx = np.concatenate([np.arange(m), np.zeros(pad, dtype=np.int64)])
    padded = d_int[np.ix_(idx, idx)]
    tour = fast_tsp.find_tour(padded, time_limit_s, stop_when_converged=True)
    return [v for v in tour if v < m]


def _brute_force(dist: NDArray[np.float64], middle: list[int], end: int | None) -> list[int]:
    best, best_len = None, np.inf
    for perm in itertools.permutations(middle):
        path = [0, *perm] + ([end] if end is not None else [])
        length = path_length(dist, path)
        if length < best_len - 1e-12:
            best, best_len = path, length
    assert best is not None
    return best[:-1] if end == 0 else best


@njit(cache=True)
def _leg(ax, ay, bx, by, euclid):
    dx = abs(ax - bx)
    dy = abs(ay - by)
    return np.sqrt(dx * dx + dy * dy) if euclid else dx + dy


@njit(cache=True)
def _placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice):
    """Shortest path length through the sites in ``order``, each at its best option (DP);
    ``choice`` receives the option chosen for each position."""
    n = order.shape[0]
    m = ox.shape[1]
    cost = np.empty(m)
    prev = np.empty(m)
    back = np.empty((n, m), dtype=np.int64)
    s0 = order[0]
    for a in range(nopt[s0]):
        prev[a] = _leg(sx, sy, ox[s0, a], oy[s0, a], euclid)
    for t in range(1, n):
        u = order[t - 1]
        v = order[t]
        for b in range(nopt[v]):
            best = np.inf
            arg = 0
            for a in range(nopt[u]):
                c = prev[a] + _leg(ox[u, a], oy[u, a], ox[v, b], oy[v, b], euclid)
                if c < best:
                    best = c
                    arg = a
            cost[b] = best
            back[t, b] = arg
        for b in range(nopt[v]):
            prev[b] = cost[b]
    last = order[n - 1]
    best = np.inf
    arg = 0
    for a in range(nopt[last]):
        c = prev[a] + (_leg(ox[last, a], oy[last, a], ex, ey, euclid) if has_end else 0.0)
        if c < best:
            best = c
            arg = a
    for t in range(n - 1, -1, -1):
        choice[t] = arg
        if t > 0:
            arg = back[t, arg]
    return best


@njit(cache=True)
def _placed_search(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, max_passes):
    """Or-opt and 2-opt over the visiting order where every move is scored with each site at
    its best option (the DP above): a local search for the generalised TSP."""
    n = order.shape[0]
    choice = np.empty(n, dtype=np.int64)
    best = _placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
    trial = order.copy()
    for _ in range(max_passes):
        improved = False
        for i in range(n):  # move site at i to position j
            for j in range(n):
                if j == i:
                    continue
                k = 0
                for t in range(n):
                    if t == i:
                        continue
                    if k == j:
                        trial[k] = order[i]
                        k += 1
                    trial[k] = order[t]
                    k += 1
                if k == j:
                    trial[k] = order[i]
                c = _placed_length(trial, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
                if c < best - 1e-9:
                    best = c
                    order[:] = trial
                    improved = True
        for i in range(n - 1):  # reverse order[i..j]
            for j in range(i + 1, n):
                trial[:] = order
                trial[i : j + 1] = order[i : j + 1][::-1]
                c = _placed_length(trial, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
                if c < best - 1e-9:
                    best = c
                    order[:] = trial
                    improved = True
        if not improved:
            break
    _placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
    return best, choice


def placed_search(
    options_xy: list[NDArray[np.float64]], start_xy: NDArray, end_xy: NDArray | None,
    euclidean: bool, order: list[int], max_passes: int = 50,
) -> tuple[list[int], list[int], float]:
    """Improve the order of sites that may each stand at one of several points.

    Parameters
    ----------
    options_xy : list of arrays (k_i, 2)
        The points where site i may be observed from.
    start_xy, end_xy : array (2,)
        Where the path starts and (optionally) must end.
    order : list of int
        An initial order of the sites.

    Returns
    -------
    (order, option index per position, path length)
    """
    n = len(options_xy)
    m = max(len(o) for o in options_xy)
    ox = np.zeros((n, m))
    oy = np.zeros((n, m))
    nopt = np.array([len(o) for o in options_xy], dtype=np.int64)
    for i, o in enumerate(options_xy):
        ox[i, : len(o)] = o[:, 0]
        oy[i, : len(o)] = o[:, 1]
    has_end = end_xy is not None
    ex, ey = (float(end_xy[0]), float(end_xy[1])) if has_end else (0.0, 0.0)
    arr = np.asarray(order, dtype=np.int64).copy()
    length, choice = _placed_search(arr, ox, oy, nopt, float(start_xy[0]), float(start_xy[1]), ex, ey,
                                    has_end, bool(euclidean), int(max_passes))
    return arr.tolist(), choice.tolist(), float(length)
