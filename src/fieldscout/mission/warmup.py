"""Compile (or load from numba's cache) every numeric kernel before a mission's clock starts.

The first call of a numba kernel compiles it (15-30 s after an install, once; a fraction of a
second to load from the on-disk cache after). A mission calls :func:`compile_kernels` before it
starts timing its decisions, and reports that time apart as ``compile_s``, so that the decision
latencies are what the UAV will see in flight.
"""

from __future__ import annotations

import logging
import time

from ..grid import FieldGrid
from ..mrf.model import m1
from ..planning import NavigationTask, plan
from ..quality import expected_gain

__all__ = ["compile_kernels"]

log = logging.getLogger(__name__)

_done = False


def compile_kernels() -> float:
    """Run every kernel once on a tiny problem; return the seconds it took (0 once done)."""
    global _done
    if _done:
        return 0.0
    t0 = time.perf_counter()
    grid = FieldGrid(6, 9)
    for k in (4, 3):  # the unrolled K = 4 kernel and the generic one
        post = m1(grid, n_classes=k).posterior({0: 1, 20: 2})
        post = post.observe({40: 0}, local_half=3)
        expected_gain(post)
    goals = tuple(range(1, 54, 3))
    for coverage in ("neighbours", "self"):
        for metric in ("manhattan", "euclidean"):
            plan(NavigationTask(grid, 0, goals, coverage=coverage, metric=metric, return_to=0))
    big = FieldGrid(10, 10)  # beyond the small-instance ordering engine
    plan(NavigationTask(big, 0, tuple(range(1, 100)), coverage="self"))
    _done = True
    seconds = time.perf_counter() - t0
    log.info("numeric kernels ready in %.2f s", seconds)
    return seconds
