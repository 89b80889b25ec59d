"""The kept thread pools: one per size, work in order, nested maps run in their own thread."""

import threading

from fieldscout import _threads


def test_pools_are_kept_per_size_and_map_in_order():
    assert _threads.shared_pool(2) is _threads.shared_pool(2)
    assert _threads.shared_pool(3) is not _threads.shared_pool(2)
    assert _threads.map_on_threads(lambda x: x * x, range(20), 2) == [x * x for x in range(20)]
    names = set(_threads.map_on_threads(lambda _: threading.current_thread().name, range(8), 2))
    assert all(name.startswith(_threads._PREFIX) for name in names)
    # one thread: in the caller's
    assert _threads.map_on_threads(lambda _: threading.current_thread().name, range(3), 1) == [
        threading.current_thread().name] * 3


def test_a_map_inside_a_pooled_task_runs_in_that_task():
    # were the inner maps queued on the same two threads, both tasks would wait for ever
    def outer(i):
        inner = _threads.map_on_threads(lambda _: threading.current_thread().name, range(4), 2)
        return len(set(inner)), inner[0] == threading.current_thread().name

    assert _threads.map_on_threads(outer, range(2), 2) == [(1, True), (1, True)]


def test_a_forked_child_starts_without_the_parents_pools():
    pool = _threads.shared_pool(2)
    _threads._forget_after_fork()  # what os.register_at_fork runs in the child
    assert _threads.shared_pool(2) is not pool
