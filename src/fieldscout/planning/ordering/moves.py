"""The moves of the small-n local search, on a path held as an array (node 0 first, fixed).

Every pass scans all pairs (``O(m^2)``), which at up to 60 stops is cheaper than keeping
candidate lists, and finds the move that a candidate list would have missed.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["double_bridge", "local_search", "or_opt_pass", "two_opt_pass"]

_EPS = 1e-9


@njit(cache=True, nogil=True)
def two_opt_pass(dist, path, fixed_end):
    """One sweep of 2-opt (reverse ``path[i..j]``), first improvement; returns whether any
    reversal shortened the path. The last node moves only if not ``fixed_end``."""
    n = path.shape[0]
    last = n - 2 if fixed_end else n - 1  # last movable position
    improved = False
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
            if after < before - _EPS:
                lo, hi = i, j
                while lo < hi:
                    t = path[lo]
                    path[lo] = path[hi]
                    path[hi] = t
                    lo += 1
                    hi -= 1
                improved = True
    return improved


@njit(cache=True, nogil=True)
def or_opt_pass(dist, path, fixed_end):
    """One sweep of Or-opt: move each segment of 1-3 nodes to its best place between two
    other nodes (or after the open end), either way round; returns whether any move helped."""
    n = path.shape[0]
    last = n - 2 if fixed_end else n - 1
    improved = False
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
            best = -_EPS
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
            if best_k >= 0 and best > _EPS:
                seg = path[i : j + 1].copy()
                if best_rev:
                    seg = seg[::-1].copy()
                rest = np.concatenate((path[:i], path[j + 1 :]))
                k2 = best_k if best_k < i else best_k - s
                path[:] = np.concatenate((rest[: k2 + 1], seg, rest[k2 + 1 :]))
                improved = True
    return improved


@njit(cache=True, nogil=True)
def local_search(dist, path, fixed_end):
    """2-opt and Or-opt sweeps until neither shortens ``path`` (changed in place and returned)."""
    improved = True
    while improved:
        improved = two_opt_pass(dist, path, fixed_end)
        improved = or_opt_pass(dist, path, fixed_end) or improved
    return path


@njit(cache=True)
def double_bridge(path, last):
    """A random double bridge: cut ``path[1..last]`` at three places and swap the middle two
    pieces (a move 2-opt and Or-opt cannot undo). Returns the new path, or an empty array when
    the cuts fall too close together. Draws from numba's seeded generator."""
    cuts = np.sort(np.random.choice(last, 3, replace=False) + 1)  # noqa: NPY002
    p1, p2, p3 = cuts[0], cuts[1], cuts[2]
    if p3 - p1 < 2:
        return path[:0]
    return np.concatenate((path[:p1], path[p2 : p3 + 1], path[p1:p2], path[p3 + 1 :]))
