"""fast-tsp (MIT wheel, Or-opt/Lin-Kernighan) as an explicit opt-in ordering.

Never the default: its search is time-limited and seeds itself, so the same stops can give a
different path on the next run (measured: 4 tours in 4 runs at n = 70, 200 and 1000), which a
mission that must replay its decisions cannot use. It remains here as the benchmark's reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from .iterated_local_search import polish_path
from .stops import Stops

__all__ = ["fast_tsp_order"]

# fast-tsp takes uint16 distances: scale the real ones into [0, _SCALE] and keep the
# "forbidden" dummy edges at _FAR, beyond any real path segment.
_SCALE = 20000
_FAR = 65000
#: fast-tsp solves up to 20 nodes exactly by Held-Karp, which takes ~60 ms at 20 nodes; from
#: this size on, copies of node 0 pad the instance past 20 so that its local search runs.
_PAD_FROM = 15


def _find_tour(d_int: NDArray[np.int64], time_limit_s: float) -> list[int]:
    try:
        import fast_tsp
    except ImportError:
        raise InputError("solver='fast-tsp' needs the fast-tsp package: pip install fast-tsp") from None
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


def fast_tsp_order(stops: Stops, *, seed: int = 0, time_limit_s: float = 1.0) -> list[int]:
    """Shortest path through ``stops`` by fast-tsp within ``time_limit_s`` (wall clock), then
    polished by 2-opt/Or-opt. ``seed`` is unused: fast-tsp seeds itself.

    Returns the nodes in visiting order from 0 (a closed tour does not repeat 0).
    """
    dist, end = stops.matrix, stops.end
    m = stops.m
    top = float(dist.max())
    scale = _SCALE / top if top > 0 else 1.0
    d_int = np.rint(dist * scale).astype(np.int64)
    if end == 0:
        tour = _find_tour(d_int, time_limit_s)
        k = tour.index(0)
        path = tour[k:] + tour[:k]
        return polish_path(dist, [*path, 0], fixed_end=True)[:-1]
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
