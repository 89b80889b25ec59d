"""Fitting a route into the budget (an orienteering problem): drop what is worth least per unit
of budget it costs, then put back what still fits, most valuable first."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InfeasiblePlanError
from .task import NavigationTask

if TYPE_CHECKING:
    from .route_planner import Site

__all__ = ["fit_budget"]


def _use(task: NavigationTask, plots: list[int]) -> float:
    return task.budget_use(task.route_length_m(plots), len(plots))


def _value(values: dict[int, float], site: Site) -> float:
    return float(sum(values[g] for g in site.goals))


def fit_budget(task: NavigationTask, sites: list[Site], time_limit_s: float, solver: str = "auto") -> list[Site]:
    """Return the sites (in order) that fit ``task.budget``; raise :class:`InfeasiblePlanError`
    only if the return leg alone does not fit."""
    from .route_planner import order_sites  # the ordering lives with the route planner

    if _use(task, []) > task.budget + 1e-9:
        raise InfeasiblePlanError(
            f"the return leg alone needs {_use(task, []):.1f} of the remaining budget {task.budget:.1f}"
        )
    plots = [s.plot for s in sites]
    if _use(task, plots) <= task.budget + 1e-9:
        return sites
    dropped: list[Site] = []
    values = dict(zip(task.goals, task.values, strict=True))
    g = task.grid
    while sites and _use(task, [s.plot for s in sites]) > task.budget + 1e-9:
        stops = [task.start, *[s.plot for s in sites]]
        stops += [task.return_to] if task.return_to is not None else []
        st = np.asarray(stops, dtype=np.int64)
        n = len(sites)
        pos = np.arange(n)
        prev, here = st[pos], st[pos + 1]
        has_next = pos + 2 < len(st)
        nxt = st[np.minimum(pos + 2, len(st) - 1)]
        detour = g.distance_m(prev, here, task.metric) + np.where(
            has_next, g.distance_m(here, nxt, task.metric) - g.distance_m(prev, nxt, task.metric), 0.0)
        saving = task.budget_per_m * detour + task.budget_per_observation
        worth = np.array([_value(values, s) for s in sites])
        ratio = np.where(saving > 1e-12, worth / np.maximum(saving, 1e-12), np.inf)
        k = int(np.argmin(ratio))
        dropped.append(sites.pop(k))
        if len(dropped) % 8 == 0 and sites:  # re-optimise the order now and then
            sites = order_sites(task, sites, time_limit_s, solver)
    if sites:
        sites = order_sites(task, sites, time_limit_s, solver)
    # put back the most valuable dropped sites wherever they fit most cheaply
    for site in sorted(dropped, key=lambda s: -_value(values, s)):
        plots = [s.plot for s in sites]
        best, best_use = None, np.inf
        for opt in site.options:
            for pos in range(len(plots) + 1):
                trial = [*plots[:pos], int(opt), *plots[pos:]]
                if len(set(trial)) < len(trial):
                    continue
                u = _use(task, trial)
                if u < best_use:
                    best, best_use = (pos, int(opt)), u
        if best is not None and best_use <= task.budget + 1e-9:
            site.plot = best[1]
            sites.insert(best[0], site)
    return sites
