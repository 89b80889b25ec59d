"""The default planner: covering, ordering and budget in one search.

1. *Covering.* Under neighbour coverage one observation can serve several goals (any plot of a
   goal's neighbourhood covers it), so a greedy set cover first picks observation sites and
   the goals each is responsible for.
2. *Ordering.* The sites are ordered by :func:`~fieldscout.planning.ordering.order_stops`.
3. *Placement.* With the order fixed, a dynamic programme moves each site to the plot of its
   responsibility's common neighbourhood that makes the whole path shortest, and sites made
   redundant by their neighbours' new places are removed; ordering and placement alternate
   while the cost falls (a generalised TSP by DP over the tour order plus local search).
4. *Budget.* If the route does not fit, :mod:`~fieldscout.planning.orienteering` drops the
   sites of least value per unit of budget saved, then re-inserts what fits.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from .ordering import order_stops, placed_search, polish_path
from .orienteering import fit_budget
from .task import NavigationTask, Plan, build_plan

__all__ = ["Site", "route_plan"]


class Site:
    """An observation site: where it is and which goals it answers for."""

    __slots__ = ("goals", "options", "plot")

    def __init__(self, plot: int, goals: list[int], options: NDArray[np.int64]):
        self.plot = plot
        self.goals = goals
        self.options = options

    def __repr__(self) -> str:
        return f"Site({self.plot}, goals={self.goals})"


def _options(task: NavigationTask, goals: list[int]) -> NDArray[np.int64]:
    """Plots whose observation covers all of ``goals``."""
    common = set(task.candidates(goals[0]).tolist())
    for g in goals[1:]:
        common &= set(task.candidates(g).tolist())
    return np.array(sorted(common), dtype=np.int64)


def _cover_matrix(task: NavigationTask, plots: NDArray[np.int64]) -> NDArray[np.bool_]:
    """``cover[i, j]``: observing ``plots[i]`` covers goal j."""
    goals = np.asarray(task.goals, dtype=np.int64)
    reach = 0.0 if task.coverage == "self" else task.grid.plot_size_m
    return task.grid.distance_m(plots[:, None], goals[None, :], "manhattan") <= reach + 1e-9


def initial_sites(task: NavigationTask) -> list[Site]:
    """Greedy set cover of the goals by candidate plots (each goal's own plot under ``self``)."""
    goals = list(task.goals)
    if task.coverage == "self":
        return [Site(g, [g], np.array([g], dtype=np.int64)) for g in goals]
    cand = np.array(sorted({int(p) for g in goals for p in task.candidates(g)}), dtype=np.int64)
    cover = _cover_matrix(task, cand)
    is_goal = np.isin(cand, goals)
    uncovered = np.ones(len(goals), dtype=bool)
    counts = cover.sum(axis=1)
    sites = []
    while uncovered.any():
        # most goals first; among equals prefer a goal's own plot (the paper's choice), then the lowest index
        key = counts * 4 + is_goal * 2
        best = np.flatnonzero(key == key.max())[0]
        mine = np.flatnonzero(cover[best] & uncovered)
        uncovered[mine] = False
        counts -= cover[:, mine].sum(axis=1)
        gl = [goals[j] for j in mine]
        sites.append(Site(int(cand[best]), gl, _options(task, gl)))
        is_goal = is_goal & (np.arange(len(cand)) != best)
    return sites


def _stops_matrix(task: NavigationTask, plots: list[int]) -> tuple[NDArray, int | None]:
    """Distances among [start, *plots, (return plot)] and the index of the fixed end."""
    stops = [task.start, *plots]
    end = None
    if task.return_to is not None:
        if task.return_to == task.start:
            end = 0
        else:
            stops.append(task.return_to)
            end = len(stops) - 1
    s = np.asarray(stops, dtype=np.int64)
    return task.grid.distance_m(s[:, None], s[None, :], task.metric), end


def order_sites(task: NavigationTask, sites: list[Site], time_limit_s: float, solver: str = "auto") -> list[Site]:
    """Sites in the shortest visiting order from the start."""
    if len(sites) <= 1:
        return list(sites)
    dist, end = _stops_matrix(task, [s.plot for s in sites])
    order = order_stops(dist, end=end, time_limit_s=time_limit_s, solver=solver)
    return [sites[i - 1] for i in order if 1 <= i <= len(sites)]


def polish_sites(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Improve the current order locally (2-opt, Or-opt) without a new global search."""
    if len(sites) <= 2:
        return list(sites)
    dist, end = _stops_matrix(task, [s.plot for s in sites])
    path = list(range(len(dist))) if end != 0 else [*range(len(dist)), 0]
    order = polish_path(dist, path, fixed_end=end is not None)
    return [sites[i - 1] for i in order if 1 <= i <= len(sites)]


#: Up to this many sites, the order is searched with every move scored at the best placement
#: (cubic in the sites); beyond, placement and ordering alternate.
PLACED_SEARCH_MAX_SITES = 60


def placed_order_search(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Or-opt/2-opt on the order with each site at its best option (generalised TSP)."""
    if not sites:
        return sites
    g = task.grid
    options_xy = [g.centres_m(s.options) for s in sites]
    end = g.centres_m([task.return_to])[0] if task.return_to is not None else None
    order, choice, _ = placed_search(options_xy, g.centres_m([task.start])[0], end,
                                     task.metric == "euclidean", list(range(len(sites))))
    out = [sites[i] for i in order]
    for s, c in zip(out, choice, strict=True):
        s.plot = int(s.options[c])
    return merge_coincident(task, out)


def merge_coincident(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Sites placed on the same plot become one observation serving all their goals."""
    first: dict[int, Site] = {}
    out = []
    for s in sites:
        if s.plot in first:
            keep = first[s.plot]
            keep.goals.extend(s.goals)
            keep.options = _options(task, keep.goals)
        else:
            first[s.plot] = s
            out.append(s)
    return out


def try_splits(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Split a site serving several goals into one per goal when the extra observations buy a
    shorter route (an observation costs 1.1 moves: two sites on the way can beat one detour)."""
    best = _route_cost(task, sites)
    i = 0
    while i < len(sites):
        s = sites[i]
        if len(s.goals) > 1:
            parts = [Site(s.plot, [g], _options(task, [g])) for g in s.goals]
            trial = placed_order_search(task, [*sites[:i], *parts, *sites[i + 1 :]])
            cost = _route_cost(task, trial)
            if cost < best - 1e-9:
                sites, best = trial, cost
                continue
        i += 1
    return sites


def place_sites(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Move each site, in the given order, to the option that makes the path shortest (DP)."""
    if not sites:
        return sites
    g = task.grid
    prev_plots = np.array([task.start], dtype=np.int64)
    prev_cost = np.zeros(1)
    back = []
    for s in sites:
        d = g.distance_m(prev_plots[:, None], s.options[None, :], task.metric)
        total = prev_cost[:, None] + d
        arg = np.argmin(total, axis=0)
        back.append(arg)
        prev_cost = total[arg, np.arange(len(s.options))]
        prev_plots = s.options
    if task.return_to is not None:
        prev_cost = prev_cost + g.distance_m(prev_plots, task.return_to, task.metric)
    k = int(np.argmin(prev_cost))
    for i in range(len(sites) - 1, -1, -1):
        sites[i].plot = int(sites[i].options[k])
        k = int(back[i][k])
    return merge_coincident(task, sites)


def drop_redundant(task: NavigationTask, sites: list[Site]) -> list[Site]:
    """Remove sites whose goals are all covered by the other sites where they now stand."""
    if task.coverage == "self" or len(sites) < 2:
        return sites
    gidx = {g: j for j, g in enumerate(task.goals)}
    cover = _cover_matrix(task, np.array([s.plot for s in sites], dtype=np.int64))
    count = cover.sum(axis=0)  # sites covering each goal
    alive = np.ones(len(sites), dtype=bool)
    for i, s in enumerate(sites):
        mine = [gidx[g] for g in s.goals]
        if np.all(count[mine] - cover[i, mine] >= 1):  # every goal of s has another site
            alive[i] = False
            count -= cover[i]
            for g in s.goals:  # hand each goal to a live site that covers it
                k = next(k for k in np.flatnonzero(alive & cover[:, gidx[g]]))
                o = sites[k]
                o.goals.append(g)
                # o.plot covers all its goals, so the intersection keeps it
                o.options = _options(task, o.goals)
    return [s for s, keep in zip(sites, alive, strict=True) if keep]


def _route_cost(task: NavigationTask, sites: list[Site]) -> float:
    return task.cost_of(task.route_length_m([s.plot for s in sites]), len(sites))


def time_limit_for(n: int) -> float:
    """Local-search time for ``n`` stops: ~10 ms at the paper's 21, ~0.1 s at 200."""
    return float(np.clip(0.0005 * n, 0.006, 0.15))


def route_plan(task: NavigationTask, *, time_limit_s: float | None = None, rounds: int = 4,
               solver: str = "auto") -> Plan:
    """Plan ``task`` with the default planner; see the module docstring.

    ``solver`` picks the ordering engine (:func:`~fieldscout.planning.ordering.order_stops`):
    the default is deterministic up to 60 stops; ``"ils"`` makes it deterministic at any size.
    ``time_limit_s`` caps fast-tsp's search (default: ~10 ms at 21 stops, 0.1 s at 200).
    """
    t0 = time.perf_counter()
    limit = time_limit_for(len(task.goals)) if time_limit_s is None else time_limit_s
    sites = order_sites(task, initial_sites(task), limit, solver)
    if task.coverage == "neighbours":
        best = _route_cost(task, sites)
        for _ in range(rounds):
            if len(sites) <= PLACED_SEARCH_MAX_SITES:
                sites = placed_order_search(task, sites)
            else:
                sites = polish_sites(task, place_sites(task, sites))
            sites = drop_redundant(task, sites)
            cost = _route_cost(task, sites)
            if cost >= best - 1e-9:
                break
            best = cost
        if len(sites) <= PLACED_SEARCH_MAX_SITES:
            sites = try_splits(task, sites)
        sites = place_sites(task, sites)
    sites = fit_budget(task, sites, limit, solver)
    return build_plan(task, [s.plot for s in sites], "route", time.perf_counter() - t0)
