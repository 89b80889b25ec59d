"""Exact ordering by enumeration, for a handful of stops (7 free nodes: 5040 paths)."""

from __future__ import annotations

import itertools

import numpy as np

from .stops import Stops, path_length

__all__ = ["brute_force_order"]


def brute_force_order(stops: Stops, *, seed: int = 0) -> list[int]:
    """The shortest path through ``stops`` (first found among equals); ``seed`` is unused.

    Returns the nodes in visiting order from 0 (a closed tour does not repeat 0).
    """
    dist, end = stops.matrix, stops.end
    best, best_len = None, np.inf
    for perm in itertools.permutations(stops.middle):
        path = [0, *perm] + ([end] if end is not None else [])
        length = path_length(dist, path)
        if length < best_len - 1e-12:
            best, best_len = path, length
    assert best is not None
    return best[:-1] if end == 0 else best
