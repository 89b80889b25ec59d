"""The default planner: covering, ordering and budget in one search, as a pipeline of steps
over immutable sites; every step returns new values and leaves its input as it was.

1. *Cover* (:func:`cover_goals`). Under neighbour coverage one observation can serve several
   goals (any plot of a goal's neighbourhood covers it), so a greedy set cover picks
   observation sites and the goals each is responsible for.
2. *Order* (:func:`order_sites`): the sites' visiting order, by
   :func:`~fieldscout.planning.ordering.order`.
3. *Place*: each site may stand on any plot of its goals' common neighbourhood (its options).
   Up to 60 sites :func:`placed_order_search` searches the order with every move scored at the
   best placement (a DP over the order); beyond, :func:`placed_ils_search` runs the
   candidate-list ILS with a placement move beside 2-opt and Or-opt. :func:`place_sites` is the
   DP alone: the best options for a fixed order.
4. *Prune* (:func:`prune_sites`): sites made redundant by their neighbours' new places go.
   Place and prune alternate while the cost falls (a generalised TSP).
5. *Split* (:func:`split_sites`): a site serving several goals becomes one per goal when the
   extra observations buy a shorter route.
6. *Fit* (:func:`~fieldscout.planning.orienteering.fit_budget`): if the route does not fit
   the budget, drop the sites of least value per unit of budget saved, then re-insert what fits.

Every engine used is deterministic (work bounded by counts, never by the clock): the same task
gives the same plan in any process.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .ordering import ILS_MAX_STOPS, Stops, order, polish_path
from .ordering.knn_ils import knn_ils, knn_ils_order
from .orienteering import fit_budget
from .placement import placed_search
from .task import NavigationTask, Plan, build_plan

__all__ = [
    "PLACED_SEARCH_MAX_SITES",
    "Site",
    "Sites",
    "cover_goals",
    "merge_coincident",
    "order_sites",
    "place_sites",
    "placed_ils_search",
    "placed_order_search",
    "polish_sites",
    "prune_sites",
    "route_plan",
    "split_sites",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Site:
    """An observation site: the plot it is observed from and the goals it answers for.

    Attributes
    ----------
    plot : int
        Where the observation is made; one of ``options``.
    goals : tuple of int
        The goals this site is responsible for (each goal has one responsible site).
    options : ndarray of int, read-only
        The plots whose observation covers every goal of ``goals``, sorted.
    """

    plot: int
    goals: tuple[int, ...]
    options: NDArray[np.int64] = field(compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "plot", int(self.plot))
        object.__setattr__(self, "goals", tuple(int(g) for g in self.goals))
        opts = self.options
        # a frozen array of another site is shared as it is; anything else is copied and frozen
        if not (isinstance(opts, np.ndarray) and opts.dtype == np.int64 and opts.base is None
                and not opts.flags.writeable):
            opts = np.array(opts, dtype=np.int64)
            opts.flags.writeable = False
            object.__setattr__(self, "options", opts)
        if self.plot not in opts.tolist():
            raise InputError(f"site plot {self.plot} does not cover all of its goals {self.goals}")

    def at(self, plot: int) -> Site:
        """The same site observed from ``plot`` (one of its options)."""
        return Site(int(plot), self.goals, self.options)


#: The sites of a route, in visiting order.
Sites = tuple[Site, ...]
#: ``trace(step, sites)``: called with each value the pipeline produces (see :func:`route_plan`).
Trace = Callable[[str, Sites], None]

#: Up to this many sites, the order is searched with every move scored at the best placement
#: (cubic in the sites); beyond, placement and ordering alternate.
PLACED_SEARCH_MAX_SITES = 60


def _options(task: NavigationTask, goals: Sequence[int]) -> NDArray[np.int64]:
    """Plots whose observation covers all of ``goals``."""
    common = set(task.candidates(goals[0]).tolist())
    for g in goals[1:]:
        common &= set(task.candidates(g).tolist())
    return np.array(sorted(common), dtype=np.int64)


def _site(task: NavigationTask, plot: int, goals: Sequence[int]) -> Site:
    return Site(plot, tuple(goals), _options(task, goals))


def _cover_matrix(task: NavigationTask, plots: NDArray[np.int64]) -> NDArray[np.bool_]:
    """``cover[i, j]``: observing ``plots[i]`` covers goal j."""
    goals = np.asarray(task.goals, dtype=np.int64)
    reach = 0 if task.coverage == "self" else 1  # the plot itself, or it and its 4 neighbours
    return task.grid.steps(plots[:, None], goals[None, :]) <= reach


def _route_cost(task: NavigationTask, sites: Sites) -> float:
    return task.cost_of(task.route_length_m([s.plot for s in sites]), len(sites))


# ------------------------------------------------------------------------------------ cover
def cover_goals(task: NavigationTask) -> Sites:
    """Greedy set cover of the goals by candidate plots (each goal's own plot under ``self``)."""
    goals = list(task.goals)
    if task.coverage == "self":
        return tuple(Site(g, (g,), np.array([g], dtype=np.int64)) for g in goals)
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
        sites.append(_site(task, int(cand[best]), [goals[j] for j in mine]))
        is_goal = is_goal & (np.arange(len(cand)) != best)
    return tuple(sites)


# ------------------------------------------------------------------------------------ order
def _stops(task: NavigationTask, plots: Sequence[int], *, coordinates: bool = False) -> Stops:
    """The ordering problem over [start, *plots, (return plot)]: a matrix for the few-stop
    engines (as the grid measures it), coordinates for the candidate-list engine."""
    stops = [task.start, *plots]
    end = None
    if task.return_to is not None:
        if task.return_to == task.start:
            end = 0
        else:
            stops.append(task.return_to)
            end = len(stops) - 1
    s = np.asarray(stops, dtype=np.int64)
    if len(plots) <= ILS_MAX_STOPS and not coordinates:
        return Stops(dist=task.grid.distance_m(s[:, None], s[None, :], task.metric), end=end)
    return Stops(xy=task.grid.centres_m(s), metric=task.metric, end=end)


def _option_centres(task: NavigationTask, sites: Sites) -> list[NDArray[np.float64]]:
    """Each site's options as points (k_i, 2), from one call for all sites."""
    xy = task.grid.centres_m(np.concatenate([s.options for s in sites]))
    return np.split(xy, np.cumsum([len(s.options) for s in sites])[:-1])


def _reorder(sites: Sites, path: Sequence[int]) -> Sites:
    return tuple(sites[i - 1] for i in path if 1 <= i <= len(sites))


def _as_path(stops: Stops, n_sites: int) -> list[int]:
    """The current order [0, 1, .., n] as a path of ``stops`` (to the fixed end, if any)."""
    path = list(range(n_sites + 1))
    return path if stops.end in (None, 0) else [*path, stops.end]


def order_sites(task: NavigationTask, sites: Sites, solver: str = "auto", *, seed: int = 0,
                kicks: int | None = None, time_limit_s: float = 1.0) -> Sites:
    """The sites in the shortest visiting order from the start found by ``solver`` (see
    :func:`~fieldscout.planning.ordering.order` for ``kicks`` and ``time_limit_s``)."""
    if len(sites) <= 1:
        return tuple(sites)
    path = order(_stops(task, [s.plot for s in sites]), solver=solver, seed=seed, kicks=kicks,
                 time_limit_s=time_limit_s)
    return _reorder(sites, path)


def polish_sites(task: NavigationTask, sites: Sites) -> Sites:
    """The current order improved locally (2-opt, Or-opt) without a new global search."""
    if len(sites) <= 2:
        return tuple(sites)
    stops = _stops(task, [s.plot for s in sites])
    path = _as_path(stops, len(sites))
    if stops.dist is not None:
        out = polish_path(stops.dist, path if stops.end != 0 else [*path, 0], fixed_end=stops.end is not None)
    else:
        out = knn_ils_order(stops, initial=path, kicks=0)
    return _reorder(sites, out)


# ------------------------------------------------------------------------------------ place
def placed_ils_search(task: NavigationTask, sites: Sites, *, seed: int = 0, kicks: int | None = None,
                      from_order: bool = True) -> Sites:
    """Order and placement together for many sites: the candidate-list ILS with each site free
    to stand at any of its options (a generalised TSP move beside 2-opt and Or-opt).

    Starts from the current order (``from_order``) or else from a greedy tour; ``kicks``:
    default :func:`~fieldscout.planning.ordering.knn_ils.knn_ils_kicks`, 0 for local moves only.
    """
    if not sites:
        return tuple(sites)
    stops = _stops(task, [s.plot for s in sites], coordinates=True)
    assert stops.xy is not None  # coordinates=True
    options = [stops.xy[:1], *_option_centres(task, sites)]
    choice = [0, *(int(np.searchsorted(s.options, s.plot)) for s in sites)]
    if len(stops.xy) > len(sites) + 1:  # the return plot, fixed
        options.append(stops.xy[-1:])
        choice.append(0)
    path, chosen = knn_ils(stops, seed=seed, kicks=kicks, options=options, choice=choice,
                           initial=_as_path(stops, len(sites)) if from_order else None)
    assert chosen is not None  # knn_ils returns the choices when it is given options
    return merge_coincident(task, tuple(sites[i - 1].at(sites[i - 1].options[chosen[i]])
                                        for i in path if 1 <= i <= len(sites)))


def merge_coincident(task: NavigationTask, sites: Sites) -> Sites:
    """Sites placed on the same plot become one observation serving all their goals."""
    goals_at: dict[int, list[int]] = {}
    for s in sites:
        goals_at.setdefault(s.plot, []).extend(s.goals)
    out = []
    for s in sites:
        goals = goals_at.pop(s.plot, None)
        if goals is not None:  # the first site on this plot takes everyone's goals
            out.append(s if len(goals) == len(s.goals) else _site(task, s.plot, goals))
    return tuple(out)


def placed_order_search(task: NavigationTask, sites: Sites) -> Sites:
    """Or-opt/2-opt on the order with each site at its best option (generalised TSP)."""
    if not sites:
        return tuple(sites)
    g = task.grid
    options_xy = _option_centres(task, sites)
    end = g.centres_m([task.return_to])[0] if task.return_to is not None else None
    order_, choice, _ = placed_search(options_xy, g.centres_m([task.start])[0], end,
                                      task.metric == "euclidean", list(range(len(sites))))
    return merge_coincident(task, tuple(sites[i].at(sites[i].options[c]) for i, c in zip(order_, choice, strict=True)))


def place_sites(task: NavigationTask, sites: Sites) -> Sites:
    """Each site, in the given order, moved to the option that makes the path shortest (DP)."""
    if not sites:
        return tuple(sites)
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
    placed: list[Site] = []  # from the last site back
    for i in range(len(sites) - 1, -1, -1):
        placed.append(sites[i].at(sites[i].options[k]))
        k = int(back[i][k])
    return merge_coincident(task, tuple(reversed(placed)))


# ------------------------------------------------------------------------------------ prune
def prune_sites(task: NavigationTask, sites: Sites) -> Sites:
    """The sites without those whose goals are all covered by the others where they now stand;
    each goal of a removed site passes to a remaining site that covers it."""
    if task.coverage == "self" or len(sites) < 2:
        return tuple(sites)
    gidx = {g: j for j, g in enumerate(task.goals)}
    cover = _cover_matrix(task, np.array([s.plot for s in sites], dtype=np.int64))
    count = cover.sum(axis=0)  # sites covering each goal
    alive = np.ones(len(sites), dtype=bool)
    goals_of = [list(s.goals) for s in sites]
    for i in range(len(sites)):
        mine = [gidx[g] for g in goals_of[i]]
        if np.all(count[mine] - cover[i, mine] >= 1):  # every goal of site i has another site
            alive[i] = False
            count -= cover[i]
            for g in goals_of[i]:  # hand each goal to the first live site that covers it
                k = int(np.flatnonzero(alive & cover[:, gidx[g]])[0])
                goals_of[k].append(g)
            goals_of[i] = []
    # a site's plot covers all the goals it was handed, so its new options still hold it
    return tuple(s if len(goals_of[i]) == len(s.goals) else _site(task, s.plot, goals_of[i])
                 for i, s in enumerate(sites) if alive[i])


# ------------------------------------------------------------------------------------ split
def split_sites(task: NavigationTask, sites: Sites, trace: Trace | None = None) -> Sites:
    """Split a site serving several goals into one per goal when the extra observations buy a
    shorter route (an observation costs 1.1 moves: two sites on the way can beat one detour).
    Each trial is a new value; a rejected one leaves the kept sites as they were."""
    best = _route_cost(task, sites)
    i = 0
    while i < len(sites):
        s = sites[i]
        if len(s.goals) > 1:
            parts = tuple(_site(task, s.plot, [g]) for g in s.goals)
            trial = placed_order_search(task, (*sites[:i], *parts, *sites[i + 1 :]))
            if trace is not None:
                trace("split-trial", trial)
            cost = _route_cost(task, trial)
            if cost < best - 1e-9:
                sites, best = trial, cost
                continue
        i += 1
    return tuple(sites)


# ---------------------------------------------------------------------------------- pipeline
def route_plan(task: NavigationTask, *, time_limit_s: float | None = None, rounds: int = 4,
               solver: str = "auto", seed: int = 0, trace: Trace | None = None) -> Plan:
    """Plan ``task`` with the default planner; see the module docstring.

    Parameters
    ----------
    task : NavigationTask
    time_limit_s : float, optional
        Wall-clock cap of ``solver="fast-tsp"`` only (default 1 s); no other engine looks at
        the clock.
    rounds : int
        Most place-and-prune rounds under neighbour coverage.
    solver : str
        The ordering engine (:data:`~fieldscout.planning.ordering.ORDERINGS`); ``"auto"``
        (default) is deterministic at every size.
    seed : int
        Seed of the ordering's kicks.
    trace : callable, optional
        ``trace(step, sites)`` receives each value the pipeline produces, trials included:
        ``"cover"``, ``"order"``, ``"place"``, ``"prune"``, ``"split-trial"``, ``"split"``,
        ``"fit"``. For tests and diagnostics.
    """
    t0 = time.perf_counter()
    limit = 1.0 if time_limit_s is None else float(time_limit_s)

    def note(step: str, sites: Sites) -> Sites:
        if trace is not None:
            trace(step, sites)
        return sites

    sites = note("cover", cover_goals(task))
    many = len(sites) > PLACED_SEARCH_MAX_SITES
    if task.coverage == "neighbours" and many:
        # the search that follows moves sites as it orders them: a local-search order suffices
        sites = note("order", order_sites(task, sites, solver, seed=seed, kicks=0, time_limit_s=limit))
    else:
        sites = note("order", order_sites(task, sites, solver, seed=seed, time_limit_s=limit))
    if task.coverage == "neighbours":
        best = _route_cost(task, sites)
        for r in range(rounds):
            if not many:
                trial = note("place", placed_order_search(task, sites))
            else:  # kicks in the first round; later rounds repair what pruning changed
                trial = note("place", placed_ils_search(task, sites, seed=seed, kicks=None if r == 0 else 0))
            trial = note("prune", prune_sites(task, trial))
            cost = _route_cost(task, trial)
            if cost > best + 1e-9:
                break  # keep what we had
            sites = trial
            if cost >= best - 1e-9:
                break
            best = cost
        if not many:
            sites = note("split", split_sites(task, sites, trace))
        sites = note("place", place_sites(task, sites))
    sites = note("fit", fit_budget(task, sites, solver, seed=seed, time_limit_s=limit))
    result = build_plan(task, [s.plot for s in sites], "route", time.perf_counter() - t0)
    if len(task.goals) > 500:
        log.info("planned %d goals: %d observations, %.0f m, in %.2f s", len(task.goals),
                 len(result.observations), result.length_m, result.compute_s)
    return result
