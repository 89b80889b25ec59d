"""Thread pools kept for the kernels' callers.

A fit runs its coupling grid and its difference Hessians, and the survey its portfolio's plans,
as independent kernel calls on the threads numba may use (the kernels release the GIL). A pool
made for each call started its threads each time: in a learning mission about 16 thread starts
per re-estimation, on a loaded machine more than a millisecond each. One pool per size is kept
instead, per process: a forked worker (a campaign's) makes its own. The tasks given to a pool
never wait on another task of it, so sharing one cannot deadlock.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

__all__ = ["shared_pool"]

_POOLS: dict[int, ThreadPoolExecutor] = {}
_OWNER = os.getpid()
_LOCK = threading.Lock()


def shared_pool(workers: int) -> ThreadPoolExecutor:
    """This process's pool of ``workers`` threads (made on first use)."""
    global _OWNER
    with _LOCK:
        if os.getpid() != _OWNER:  # a forked child: the parent's threads did not come along
            _POOLS.clear()
            _OWNER = os.getpid()
        pool = _POOLS.get(workers)
        if pool is None:
            pool = _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix=f"fieldscout-{workers}")
        return pool
