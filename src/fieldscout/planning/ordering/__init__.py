"""Visiting order: the shortest path from a start through every stop (an open-path TSP,
optionally to a fixed end, or a tour back to the start).

One module per engine, each a function ``(stops, *, seed, initial) -> path`` in
:data:`ORDERINGS`:

* ``"brute-force"`` (:mod:`.brute_force`): exact, up to 8 free stops;
* ``"ils"`` (:mod:`.iterated_local_search`): 2-opt/Or-opt over all pairs with seeded
  double-bridge kicks; optimal on the paper's n = 21 instances in ~2 ms;
* ``"knn-ils"`` (:mod:`.knn_ils`): the same idea over candidate lists with don't-look bits and
  local kicks; ~1 % above fast-tsp's 10-second tours at 1000-5000 stops, in well under a second
  per thousand stops;
* ``"fast-tsp"`` (:mod:`.fast_tsp_adapter`): opt-in only, not reproducible.

``"auto"`` picks brute force, then ``"ils"`` up to :data:`ILS_MAX_STOPS`, then ``"knn-ils"``:
every engine it uses is deterministic, with work bounded by counts and never by the clock, so a
mission replays the same decisions on resume.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from ...grid import Metric
from .brute_force import brute_force_order
from .fast_tsp_adapter import fast_tsp_order
from .iterated_local_search import ils_kicks, ils_order, polish_path
from .knn_ils import knn_ils_kicks, knn_ils_order
from .stops import Stops, path_length

__all__ = [
    "BRUTE_FORCE_MAX_STOPS",
    "ILS_MAX_STOPS",
    "ORDERINGS",
    "Stops",
    "auto_ordering",
    "ils_kicks",
    "knn_ils_kicks",
    "order",
    "order_points",
    "order_stops",
    "path_length",
    "polish_path",
]

log = logging.getLogger(__name__)

#: Up to this many free stops "auto" enumerates every order.
BRUTE_FORCE_MAX_STOPS = 7
#: Up to this many free stops "auto" uses the dense ILS; beyond, the candidate-list ILS.
ILS_MAX_STOPS = 60
#: Plans of more stops than this log their size and time.
LOG_FROM_STOPS = 500


class _Registry(dict):
    """A name -> ordering mapping whose lookup of an unknown name raises :class:`InputError`."""

    def __missing__(self, name: str) -> Callable[..., list[int]]:
        raise InputError(f"unknown ordering solver {name!r}; choose from auto, {', '.join(sorted(self))}")


#: Ordering name -> function ``(stops, *, seed=0, initial=None, **options) -> path``.
ORDERINGS: dict[str, Callable[..., list[int]]] = _Registry({
    "brute-force": brute_force_order,
    "ils": ils_order,
    "knn-ils": knn_ils_order,
    "fast-tsp": fast_tsp_order,
})


def auto_ordering(n_free: int) -> str:
    """The engine ``"auto"`` uses for ``n_free`` stops (those between the start and a fixed end)."""
    if n_free <= BRUTE_FORCE_MAX_STOPS:
        return "brute-force"
    return "ils" if n_free <= ILS_MAX_STOPS else "knn-ils"


def order(stops: Stops, *, solver: str = "auto", seed: int = 0, initial: Sequence[int] | None = None,
          kicks: int | None = None, time_limit_s: float = 1.0) -> list[int]:
    """Shortest path from node 0 through every node of ``stops``.

    Parameters
    ----------
    stops : Stops
    solver : str
        A name in :data:`ORDERINGS`, or ``"auto"`` (see :func:`auto_ordering`). A handful of
        stops (up to :data:`BRUTE_FORCE_MAX_STOPS` free) is enumerated whatever the solver.
    seed : int
        Seed of the kicks.
    initial : sequence of int, optional
        A path to improve (node 0 first, a fixed end last) instead of building one; used by
        ``"ils"`` and ``"knn-ils"``.
    kicks : int, optional
        Kicks of ``"ils"`` and ``"knn-ils"`` (0: local search only); default by the number of
        stops (:func:`ils_kicks`, :func:`knn_ils_kicks`).
    time_limit_s : float
        Wall-clock cap of ``"fast-tsp"`` only; no other engine looks at the clock.

    Returns
    -------
    list of int
        The nodes in visiting order, starting with 0 (and ending with ``stops.end`` if given; a
        closed tour does not repeat 0).

    Raises
    ------
    InputError
        For an unknown solver, or brute force asked for more than 8 free stops.
    """
    name = solver
    if solver != "auto":
        _ = ORDERINGS[solver]  # an unknown name raises InputError here, before any work
    if stops.m <= 1:
        return [0]
    n_free = len(stops.middle)
    if solver == "auto" or n_free <= BRUTE_FORCE_MAX_STOPS:
        name = auto_ordering(n_free)
    if name == "brute-force" and n_free > BRUTE_FORCE_MAX_STOPS + 1:
        raise InputError(f"brute force orders at most {BRUTE_FORCE_MAX_STOPS + 1} free stops, got {n_free}")
    t0 = time.perf_counter()
    if name == "fast-tsp":
        path = fast_tsp_order(stops, seed=seed, time_limit_s=time_limit_s)
    elif name in ("ils", "knn-ils"):
        path = ORDERINGS[name](stops, seed=seed, initial=None if initial is None else list(initial), kicks=kicks)
    else:
        path = ORDERINGS[name](stops, seed=seed)
    if stops.m > LOG_FROM_STOPS:
        log.info("ordered %d stops with %s in %.2f s", stops.m, name, time.perf_counter() - t0)
    return path


def order_stops(dist: NDArray[np.float64], *, end: int | None = None, time_limit_s: float = 0.05,
                solver: str = "auto", seed: int = 0) -> list[int]:
    """Shortest path from node 0 through every node of the distance matrix ``dist``.

    A thin wrapper of :func:`order` for a matrix (``end``: a node the path must finish at, 0 for
    a closed tour; ``time_limit_s`` for ``"fast-tsp"`` only). Deterministic with the default
    ``solver="auto"``.
    """
    return order(Stops(dist=dist, end=end), solver=solver, seed=seed, time_limit_s=time_limit_s)


def order_points(xy: NDArray[np.float64], *, metric: Metric = "manhattan", end: int | None = None,
                 solver: str = "auto", seed: int = 0, initial: Sequence[int] | None = None,
                 time_limit_s: float = 1.0) -> list[int]:
    """:func:`order` for stops given by coordinates ``xy`` (m, 2) in metres under ``metric``;
    no distance matrix is built for the candidate-list engine."""
    return order(Stops(xy=xy, metric=metric, end=end), solver=solver, seed=seed, initial=initial,
                 time_limit_s=time_limit_s)
