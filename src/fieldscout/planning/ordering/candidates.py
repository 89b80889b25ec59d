"""Candidate lists and the starting tour of the large-n engine.

Local search at scale only tries to join a node to one of its ``k`` nearest neighbours
(Johnson & McGeoch 1997): a cell grid over the coordinates finds them in ``O(m k)``. The start
is the greedy-edge tour (shortest candidate edges first, no node of degree 3, no early cycle;
the fragments left are chained nearest end first), ~15 % above optimal where nearest neighbour
is ~25 %, and the local search ends shorter from it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .tour import dist

__all__ = ["greedy_tour", "nearest_neighbours"]


@njit(cache=True)
def _insert(best_d, best_j, count, k, d, j):
    """Keep the ``k`` smallest ``(d, j)`` in ``best_*[:count]``, sorted; returns the new count."""
    if count == k and (d > best_d[k - 1] or (d == best_d[k - 1] and j > best_j[k - 1])):
        return count
    t = count if count < k else k - 1
    while t > 0 and (best_d[t - 1] > d or (best_d[t - 1] == d and best_j[t - 1] > j)):
        best_d[t] = best_d[t - 1]
        best_j[t] = best_j[t - 1]
        t -= 1
    best_d[t] = d
    best_j[t] = j
    return count + 1 if count < k else k


@njit(cache=True)
def nearest_neighbours(m, k, geo):
    """``(m, k)`` array: row ``i`` holds the ``k`` nodes nearest ``i`` (ties by index), among
    the real nodes ``0 .. m-1``."""
    dmat, xy = geo[0], geo[1]
    k = min(k, m - 1)
    out = np.empty((m, max(k, 0)), dtype=np.int64)
    if k <= 0:
        return out
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    if dmat.shape[0] > 0:
        for i in range(m):
            count = 0
            for j in range(m):
                if j != i:
                    count = _insert(best_d, best_j, count, k, dmat[i, j], j)
            out[i] = best_j
        return out
    # a cell grid with ~2 nodes per cell; search rings of cells until the k-th best is nearer
    # than anything a further ring can hold
    x0, x1 = xy[:m, 0].min(), xy[:m, 0].max()
    y0, y1 = xy[:m, 1].min(), xy[:m, 1].max()
    w, h = x1 - x0, y1 - y0
    cell = max(np.sqrt(2.0 * w * h / m), 2.0 * max(w, h) / m, 1e-9)
    nx = int(w / cell) + 1
    ny = int(h / cell) + 1
    cx = np.empty(m, dtype=np.int64)
    cy = np.empty(m, dtype=np.int64)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(m):
        cx[i] = min(int((xy[i, 0] - x0) / cell), nx - 1)
        cy[i] = min(int((xy[i, 1] - y0) / cell), ny - 1)
        start[cy[i] * nx + cx[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(m, dtype=np.int64)
    for i in range(m):
        c = cy[i] * nx + cx[i]
        items[fill[c]] = i
        fill[c] += 1
    for i in range(m):
        count = 0
        r = 0
        while True:
            for gy in range(max(cy[i] - r, 0), min(cy[i] + r, ny - 1) + 1):
                edge_row = gy == cy[i] - r or gy == cy[i] + r
                step = 1 if edge_row else 2 * r
                gx = cx[i] - r
                while gx <= cx[i] + r:
                    if 0 <= gx < nx:
                        c = gy * nx + gx
                        for t in range(start[c], start[c + 1]):
                            j = items[t]
                            if j != i:
                                count = _insert(best_d, best_j, count, k, dist(i, j, geo), j)
                    gx += step if step > 0 else 1
            if count == k and best_d[k - 1] < r * cell:
                break
            if r > nx and r > ny:
                break
            r += 1
        out[i] = best_j
    return out


@njit(cache=True)
def _find(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@njit(cache=True)
def _link(adj, deg, parent, u, v):
    adj[u, deg[u]] = v
    deg[u] += 1
    adj[v, deg[v]] = u
    deg[v] += 1
    parent[_find(parent, u)] = _find(parent, v)


@njit(cache=True)
def greedy_tour(m, knn, geo):
    """The greedy-edge cycle over ``m`` real nodes (and the dummy, if ``geo`` has one, already
    joined to the start and to a fixed end)."""
    dummy = geo[3]
    end = geo[4]
    size = m + 1 if dummy >= 0 else m
    adj = np.full((size, 2), -1, dtype=np.int64)
    deg = np.zeros(size, dtype=np.int64)
    parent = np.arange(size)
    if dummy >= 0:
        _link(adj, deg, parent, 0, dummy)
        if end > 0:
            _link(adj, deg, parent, dummy, end)
    k = knn.shape[1]
    eu = np.empty(m * k, dtype=np.int64)
    ev = np.empty(m * k, dtype=np.int64)
    ew = np.empty(m * k)
    for i in range(m):
        for t in range(k):
            eu[i * k + t] = i
            ev[i * k + t] = knn[i, t]
            ew[i * k + t] = dist(i, knn[i, t], geo)
    for e in np.argsort(ew, kind="mergesort"):
        u, v = eu[e], ev[e]
        if deg[u] < 2 and deg[v] < 2 and _find(parent, u) != _find(parent, v):
            _link(adj, deg, parent, u, v)
    # chain the fragments: walk each to its far end, then jump to the nearest free end
    tour = np.empty(size, dtype=np.int64)
    done = np.zeros(size, dtype=np.bool_)
    ends = np.flatnonzero(deg < 2)
    here = dummy if dummy >= 0 and deg[dummy] < 2 else -1
    if here < 0:  # start from an end of the fragment holding the dummy (or node 0)
        here = dummy if dummy >= 0 else 0
        prev = -1
        while deg[here] == 2:
            nxt = adj[here, 0] if adj[here, 0] != prev else adj[here, 1]
            if nxt == (dummy if dummy >= 0 else 0):
                break  # a closed cycle: everything is one fragment
            prev, here = here, nxt
    t = 0
    while True:
        prev = -1
        while True:
            tour[t] = here
            t += 1
            done[here] = True
            nxt = -1
            for s in range(deg[here]):
                if adj[here, s] != prev and not done[adj[here, s]]:
                    nxt = adj[here, s]
            if nxt < 0:
                break
            prev, here = here, nxt
        if t == size:
            break
        best, best_d = -1, np.inf
        for q in ends:
            if not done[q]:
                dq = dist(here, q, geo)
                if dq < best_d:
                    best, best_d = q, dq
        here = best
    return tour
