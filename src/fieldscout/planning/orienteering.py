"""Fitting a route into the budget (an orienteering problem): drop what is worth least per unit
of budget it costs, then put back what still fits, most valuable first.

A pipeline step like the others of :mod:`~fieldscout.planning.route_planner`: it returns a new
tuple of sites and leaves the sites it was given as they were.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InfeasiblePlanError
from .task import NavigationTask

if TYPE_CHECKING:
    from .route_planner import Site, Sites

__all__ = ["fit_budget"]

#: While dropping, the order is re-optimised after every this many drops.
REORDER_EVERY = 8


def _use(task: NavigationTask, plots: list[int]) -> float:
    return task.budget_use(task.route_length_m(plots), len(plots))


def _value(values: dict[int, float], site: Site) -> float:
    return float(sum(values[g] for g in site.goals))


def _stop_array(task: NavigationTask, plots: list[int]) -> np.ndarray:
    stops = [task.start, *plots] + ([task.return_to] if task.return_to is not None else [])
    return np.asarray(stops, dtype=np.int64)


def fit_budget(task: NavigationTask, sites: Sites, solver: str = "auto", *, seed: int = 0,
               time_limit_s: float = 1.0) -> Sites:
    """The sites (in order) that fit ``task.budget``.

    Parameters
    ----------
    task : NavigationTask
    sites : tuple of Site
        The route, in visiting order.
    solver, seed, time_limit_s
        How the order is re-optimised after drops (see :func:`~fieldscout.planning.ordering.order`).

    Returns
    -------
    tuple of Site
        ``sites`` when they fit; otherwise a subset in a new order, re-inserted sites at
        new plots.

    Raises
    ------
    InfeasiblePlanError
        Only if the return leg alone does not fit.
    """
    from .ordering import ILS_MAX_STOPS
    from .route_planner import order_sites, polish_sites  # the ordering of sites lives there

    if _use(task, []) > task.budget + 1e-9:
        raise InfeasiblePlanError(
            f"the return leg alone needs {_use(task, []):.1f} of the remaining budget {task.budget:.1f}"
        )
    kept = list(sites)
    if _use(task, [s.plot for s in kept]) <= task.budget + 1e-9:
        return tuple(kept)
    dropped: list[Site] = []
    assert task.values is not None  # NavigationTask sets the default
    values = dict(zip(task.goals, task.values, strict=True))
    g = task.grid
    worth = [_value(values, s) for s in kept]  # kept in step with ``kept``
    while kept and _use(task, [s.plot for s in kept]) > task.budget + 1e-9:
        st = _stop_array(task, [s.plot for s in kept])
        n = len(kept)
        pos = np.arange(n)
        prev, here = st[pos], st[pos + 1]
        has_next = pos + 2 < len(st)
        nxt = st[np.minimum(pos + 2, len(st) - 1)]
        detour = g.distance_m(prev, here, task.metric) + np.where(
            has_next, g.distance_m(here, nxt, task.metric) - g.distance_m(prev, nxt, task.metric), 0.0)
        saving = task.budget_per_m * detour + task.budget_per_observation
        ratio = np.where(saving > 1e-12, np.asarray(worth) / np.maximum(saving, 1e-12), np.inf)
        k = int(np.argmin(ratio))
        dropped.append(kept.pop(k))
        worth.pop(k)
        if len(dropped) % REORDER_EVERY == 0 and kept:
            # a full search while it is cheap; beyond, local moves from the current order
            if len(kept) <= ILS_MAX_STOPS:
                kept = list(order_sites(task, tuple(kept), solver, seed=seed, time_limit_s=time_limit_s))
            else:
                kept = list(polish_sites(task, tuple(kept)))
            worth = [_value(values, s) for s in kept]
    if kept:
        kept = list(order_sites(task, tuple(kept), solver, seed=seed, time_limit_s=time_limit_s))
    # put back the most valuable dropped sites wherever they fit most cheaply
    for site in sorted(dropped, key=lambda s: -_value(values, s)):
        plots = [s.plot for s in kept]
        taken = set(plots)
        st = _stop_array(task, plots)
        base = task.route_length_m(plots)
        n_obs = len(plots) + 1
        best, best_use = None, np.inf
        for opt in site.options:
            if int(opt) in taken:
                continue  # a plot is observed once
            # inserting before position p (0 .. len(plots)) replaces the leg st[p] -> st[p+1]
            # by two; after the last stop of an open route it only adds a leg
            prev = st[: len(plots) + 1]
            added = g.distance_m(prev, int(opt), task.metric)
            nxt = st[1 : len(plots) + 2]
            if len(nxt) == len(prev):
                added = added + g.distance_m(int(opt), nxt, task.metric) - g.distance_m(prev, nxt, task.metric)
            else:
                added[:-1] += g.distance_m(int(opt), nxt, task.metric) - g.distance_m(prev[:-1], nxt, task.metric)
            use = task.budget_per_m * (base + added) + task.budget_per_observation * n_obs
            p = int(np.argmin(use))
            if use[p] < best_use:
                best, best_use = (p, int(opt)), float(use[p])
        if best is not None and best_use <= task.budget + 1e-9:
            kept.insert(best[0], site.at(best[1]))
    return tuple(kept)
