"""Thread pools kept for the kernels' callers.

A fit runs its coupling grid and its difference Hessians, and the survey its portfolio's plans,
as independent kernel calls on the threads numba may use (the kernels release the GIL). A pool
made for each call started its threads each time: in a learning mission about 16 thread starts
per re-estimation, on a loaded machine more than a millisecond each. One pool per size is kept
instead, per process (a forked child starts afresh). A task that itself maps work over threads
runs that work in its own thread, so that no task ever waits on another one of its pool.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["map_on_threads", "shared_pool"]

T = TypeVar("T")
R = TypeVar("R")

_PREFIX = "fieldscout-pool"
_POOLS: dict[int, ThreadPoolExecutor] = {}
_LOCK = threading.Lock()


def _forget_after_fork() -> None:
    # the parent's threads did not come along, and its lock may have been held at the fork
    global _LOCK
    _POOLS.clear()
    _LOCK = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_after_fork)


def shared_pool(workers: int) -> ThreadPoolExecutor:
    """This process's pool of ``workers`` threads (made on first use)."""
    with _LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            pool = _POOLS[workers] = ThreadPoolExecutor(workers, thread_name_prefix=f"{_PREFIX}-{workers}")
        return pool


def map_on_threads(fn: Callable[[T], R], items: Iterable[T], threads: int) -> list[R]:
    """``[fn(x) for x in items]``, computed on ``threads`` pooled threads (in this thread when
    ``threads`` is 1 or less, or when this thread is itself one of the pools')."""
    if threads <= 1 or threading.current_thread().name.startswith(_PREFIX):
        return [fn(x) for x in items]
    return list(shared_pool(threads).map(fn, items))
