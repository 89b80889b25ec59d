"""A tour as an array with positions, and the edge exchanges of the large-n engine.

``tour[i]`` is the node at position ``i`` of a cycle and ``pos[v]`` the position of node ``v``.
The improving moves here are sequences of 2-opt exchanges, each reversing whichever side of
the cycle is shorter, so that a move costs the length of the stretch it turns, not ``O(m)``;
the kick rewrites the short window it disturbs.

A path is made a cycle by one *dummy* node joined to the start (and to a fixed end) at no cost
and to every other node at a cost ``big`` that exceeds any saving: the cycle's best shape keeps
the dummy between the path's two ends, and the moves never need to know about it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["dist", "or_opt_move", "pred", "reverse", "segment_double_bridge", "set_option", "succ", "two_opt_move",
           "undo"]


@njit(cache=True)
def dist(i, j, geo):
    """Distance between nodes ``i`` and ``j``.

    ``geo = (dmat, xy, euclid, dummy, end, big, ox, oy, nopt, choice)``: a matrix (or a 0 x 0
    placeholder, then the coordinates ``xy`` and the metric flag count), the dummy node (-1:
    none, a closed tour), the fixed end (-1: free), the dummy's far cost, and for nodes that
    may stand at one of several points (placement) their options ``ox, oy`` (m, k), how many
    each has, and the one chosen, whose point ``xy`` holds (0-sized arrays: no options)."""
    dmat, xy, euclid, dummy, end, big = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5]
    if i == dummy or j == dummy:
        o = j if i == dummy else i
        if o == dummy or o == 0 or o == end:
            return 0.0
        return big
    if dmat.shape[0] > 0:
        return dmat[i, j]
    dx = abs(xy[i, 0] - xy[j, 0])
    dy = abs(xy[i, 1] - xy[j, 1])
    if euclid:
        return np.sqrt(dx * dx + dy * dy)
    return dx + dy


@njit(cache=True)
def succ(tour, pos, v):
    """The node after ``v``."""
    i = pos[v] + 1
    return tour[0 if i == tour.shape[0] else i]


@njit(cache=True)
def pred(tour, pos, v):
    """The node before ``v``."""
    i = pos[v] - 1
    return tour[tour.shape[0] - 1 if i < 0 else i]


@njit(cache=True)
def reverse(tour, pos, u, v, log):
    """Reverse the stretch from ``u`` forward to ``v``, or (the same cycle) everything else,
    whichever is shorter. While ``log[0, 0] >= 0`` it counts the entries of ``log[1:]``, and the
    reversal (first position, length) is appended, so that :func:`undo` can take it back."""
    m = tour.shape[0]
    i = pos[u]
    inner = pos[v] - i
    if inner < 0:
        inner += m
    inner += 1
    if 2 * inner > m:  # turn the rest instead: from the node after v round to the one before u
        i = pos[v] + 1
        if i == m:
            i = 0
        inner = m - inner
    _turn(tour, pos, i, inner)
    k = log[0, 0]
    if k >= 0:
        log[k + 1, 0] = i
        log[k + 1, 1] = inner
        log[0, 0] = k + 1


@njit(cache=True)
def _turn(tour, pos, i, inner):
    """Reverse the ``inner`` positions from ``i`` on (cyclic); its own inverse."""
    m = tour.shape[0]
    j = i + inner - 1
    if j >= m:
        j -= m
    for _ in range(inner // 2):
        a = tour[i]
        b = tour[j]
        tour[i] = b
        pos[b] = i
        tour[j] = a
        pos[a] = j
        i += 1
        if i == m:
            i = 0
        j -= 1
        if j < 0:
            j = m - 1


@njit(cache=True)
def set_option(geo, v, c):
    """Stand node ``v`` at its option ``c``."""
    geo[1][v, 0] = geo[6][v, c]
    geo[1][v, 1] = geo[7][v, c]
    geo[9][v] = c


@njit(cache=True)
def undo(tour, pos, log, geo, keep=0):
    """Take back the logged changes after the first ``keep``, last first: reversals
    (first position, length) and, as ``(-1 - node, option)``, a node's former option."""
    for k in range(log[0, 0], keep, -1):
        if log[k, 0] >= 0:
            _turn(tour, pos, log[k, 0], log[k, 1])
        else:
            set_option(geo, -1 - log[k, 0], log[k, 1])
    log[0, 0] = keep


@njit(cache=True)
def two_opt_move(tour, pos, a, b, c, d, log):
    """Replace edges (a, b) and (c, d) by (a, c) and (b, d). ``b`` follows ``a`` and ``d``
    follows ``c`` in the same direction (either)."""
    if succ(tour, pos, a) == b:
        reverse(tour, pos, b, c, log)  # a [b .. c] d  ->  a [c .. b] d
    else:
        reverse(tour, pos, a, d, log)  # b [a .. d] c  ->  b [d .. a] c


@njit(cache=True)
def or_opt_move(tour, pos, s1, s2, p, n, c, e, x, log):
    """Move the segment ``s1 .. s2`` (between ``p`` and ``n``) into the edge (c, e), with ``x``
    (one of ``s1``, ``s2``) next to ``c``: three 2-opt exchanges at most."""
    # In the frame where the segment runs p -> s1 .. s2 -> n, name the edge c1 -> e1.
    if (succ(tour, pos, c) == e) == (succ(tour, pos, p) == s1):
        c1, e1, x1 = c, e, x
    else:
        c1, e1 = e, c
        x1 = s1 if x == s2 else s2
    two_opt_move(tour, pos, p, s1, c1, e1, log)  # p c1 .. n s2 .. s1 e1
    two_opt_move(tour, pos, p, c1, n, s2, log)  # p n .. c1 s2 .. s1 e1
    if x1 == s1 and s1 != s2:
        two_opt_move(tour, pos, c1, s2, s1, e1, log)  # p n .. c1 s1 .. s2 e1


@njit(cache=True)
def segment_double_bridge(tour, pos, i, o1, o2, geo):
    """Swap the adjacent segments A = (i, i+o1] and B = (i+o1, i+o2] (positions, cyclic):
    ``.. t[i] A B t[i+o2+1] ..`` becomes ``.. t[i] B A t[i+o2+1] ..``, a double bridge whose
    cuts lie close together, so that local search repairs it locally. Returns the change in
    length; the caller restarts the local search at the six ends. Swapping back undoes it:
    ``segment_double_bridge(tour, pos, i, o2 - o1, o2, geo)``."""
    m = tour.shape[0]
    a0 = tour[i]
    a1 = tour[(i + 1) % m]
    a2 = tour[(i + o1) % m]
    b1 = tour[(i + o1 + 1) % m]
    b2 = tour[(i + o2) % m]
    z = tour[(i + o2 + 1) % m]
    delta = (dist(a0, b1, geo) + dist(b2, a1, geo) + dist(a2, z, geo)
             - dist(a0, a1, geo) - dist(a2, b1, geo) - dist(b2, z, geo))
    seg = np.empty(o2, dtype=tour.dtype)
    k = 0
    for t in range(o1 + 1, o2 + 1):
        seg[k] = tour[(i + t) % m]
        k += 1
    for t in range(1, o1 + 1):
        seg[k] = tour[(i + t) % m]
        k += 1
    for t in range(o2):
        q = (i + 1 + t) % m
        tour[q] = seg[t]
        pos[seg[t]] = q
    return delta
