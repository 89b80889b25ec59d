"""Iterated local search for a few stops (up to ~60): 2-opt and Or-opt over all pairs, then a
fixed number of seeded double-bridge kicks, each polished and kept if shorter.

Deterministic (same stops and seed, same path) and fast where it is used: it finds the CP-SAT
optimum on the paper's n = 21 instances in ~2 ms.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from .moves import double_bridge, local_search
from .stops import Stops

__all__ = ["ils_kicks", "ils_order", "iterated_local_search", "polish_path"]


@njit(cache=True)
def iterated_local_search(dist, path, fixed_end, kicks, seed):
    """Polish ``path``, then ``kicks`` times: double-bridge the best path, polish the result,
    keep it if shorter. Seeded: same inputs, same path."""
    np.random.seed(seed)  # noqa: NPY002 - numba's generator is seeded this way, per call
    n = path.shape[0]
    last = n - 2 if fixed_end else n - 1
    best = local_search(dist, path.copy(), fixed_end)
    best_len = 0.0
    for t in range(n - 1):
        best_len += dist[best[t], best[t + 1]]
    if last < 4:
        return best
    for _ in range(kicks):
        trial = double_bridge(best, last)
        if trial.shape[0] == 0:
            continue
        trial = local_search(dist, trial, fixed_end)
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
    return local_search(np.ascontiguousarray(dist, dtype=np.float64), p, fixed_end).tolist()


def ils_kicks(n: int) -> int:
    """Kicks for ``n`` stops: enough to find the optimum at the paper's n = 21 on nearly every
    instance measured."""
    return int(np.clip(4000 // max(n, 1), 20, 400))


def ils_order(stops: Stops, *, seed: int = 0, initial: list[int] | None = None,
              kicks: int | None = None) -> list[int]:
    """Shortest path through ``stops`` by the dense iterated local search.

    Starts from ``initial`` (node 0 first, a fixed end last) or else from nearest neighbour;
    ``kicks`` defaults to :func:`ils_kicks` of the free stops. Returns the nodes in visiting
    order from 0 (a closed tour does not repeat 0).
    """
    dist = stops.matrix
    end = stops.end
    if initial is not None:
        path = [int(v) for v in initial]
        if end == 0 and path[-1] != 0:
            path.append(0)
    else:
        left = set(stops.middle)
        path = [0]
        while left:
            here = path[-1]
            nxt = min(left, key=lambda v: (dist[here, v], v))
            path.append(nxt)
            left.remove(nxt)
        if end is not None:
            path.append(end)
    n_kicks = ils_kicks(len(stops.middle)) if kicks is None else int(kicks)
    out = iterated_local_search(np.array(dist, dtype=np.float64), np.asarray(path, dtype=np.int64),
                                end is not None, n_kicks, int(seed)).tolist()
    return out[:-1] if end == 0 else out
