"""Placement under neighbour coverage: a generalised TSP in which every site may be observed
from any of several plots (its options), and a path must pick one option per site.

For a fixed visiting order the best options follow by dynamic programming over the order
(:func:`placed_length`, ``O(n k^2)``); :func:`placed_search` runs Or-opt and 2-opt over the
order with every move scored at its best placement (cubic in the sites, so kept to ~60).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["placed_length", "placed_search"]


@njit(cache=True)
def _leg(ax, ay, bx, by, euclid):
    dx = abs(ax - bx)
    dy = abs(ay - by)
    return np.sqrt(dx * dx + dy * dy) if euclid else dx + dy


@njit(cache=True)
def placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice):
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
    best = placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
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
                c = placed_length(trial, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
                if c < best - 1e-9:
                    best = c
                    order[:] = trial
                    improved = True
        for i in range(n - 1):  # reverse order[i..j]
            for j in range(i + 1, n):
                trial[:] = order
                trial[i : j + 1] = order[i : j + 1][::-1]
                c = placed_length(trial, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
                if c < best - 1e-9:
                    best = c
                    order[:] = trial
                    improved = True
        if not improved:
            break
    placed_length(order, ox, oy, nopt, sx, sy, ex, ey, has_end, euclid, choice)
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
    ex, ey = (float(end_xy[0]), float(end_xy[1])) if end_xy is not None else (0.0, 0.0)
    arr = np.asarray(order, dtype=np.int64).copy()
    length, choice = _placed_search(arr, ox, oy, nopt, float(start_xy[0]), float(start_xy[1]), ex, ey,
                                    has_end, bool(euclidean), int(max_passes))
    return arr.tolist(), choice.tolist(), float(length)
