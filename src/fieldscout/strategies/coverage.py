"""Choosing photos for the whole remaining budget: a coverage objective and a budgeted route.

What a set of photos S is worth is the expected number of plots the final map gets right,
``U(S) = E[sum_j max_k P(x_j = k | photos, S)]``. Computing it exactly means inference for every
outcome of every photo jointly; instead each candidate photo i is summarised by what it alone
would tell about each plot j near it, ``a(i, j) = E_y[max_k P(x_j = k | photos, y at i)]``
(:func:`fieldscout.mrf.clamped.photo_value_windows`, with ``a(j, j) = 1`` for an exact camera), and
U is approximated from those numbers in one of two ways:

``coverage`` (facility location): ``f(S) = sum_j max(m_j, max_{i in S} a(i, j))`` with ``m_j`` the
max-marginal now. Each plot counts its best informant only: right when photos are sparse (one
photo screens the ones behind it, the Markov property), pessimistic when several photos surround
a plot.

``sectors``: informants are grouped by the side of j they lie on (up, down, left, right; the
photo of j itself settles j); within a side only the best counts (screening), across sides their
effects combine like independent evidence: ``1 - (1 - m_j) prod_side (1 - r_side)`` with
``r = (a - m_j) / (1 - m_j)``. Better when photos are dense.

Both are monotone and submodular, so a greedy choice is sound: :func:`plan_coverage` adds, one at
a time, the photo with the best gain per share of the resources it uses (its cheapest insertion
into the route, in budget, over the budget left, plus one photo over the photos left), as long as
the route with the way home fits the budget, then shortens the route (2-opt, Or-opt). The budget
arithmetic is the mission's (:func:`fieldscout.costs.affordable`): a route that fits is flyable
photo by photo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from ..costs import CostModel
from ..errors import InputError
from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior
from ..mrf.clamped import photo_value_windows
from ..planning.ordering import polish_path

__all__ = ["OBJECTIVES", "CoverageValues", "Objective", "RoutePlan", "plan_coverage", "route_budget"]

Objective = Literal["coverage", "sectors"]
OBJECTIVES: tuple[str, ...] = ("coverage", "sectors")

_SIDE_UP, _SIDE_DOWN, _SIDE_LEFT, _SIDE_RIGHT, _SELF = 0, 1, 2, 3, 4


@dataclass(frozen=True, eq=False)
class CoverageValues:
    """``a(i, j)`` for every candidate photo i and the plots j of its window.

    Attributes
    ----------
    candidates : ndarray (n,)
        Candidate plots.
    plots : ndarray (n, w)
        The plot j of each window cell (0 where ``valid`` is False).
    value : ndarray (n, w)
        ``a(i, j)``.
    valid : ndarray of bool (n, w)
        Window cells on the grid and inside the field.
    side : ndarray of int8 (n, w)
        On which side of j the candidate lies (0 up, 1 down, 2 left, 3 right, 4 itself).
    now : ndarray (N,)
        Max-marginal of every plot now (1 outside the field and at observed plots).
    """

    candidates: NDArray[np.int64]
    plots: NDArray[np.int64]
    value: NDArray[np.float64]
    valid: NDArray[np.bool_]
    side: NDArray[np.int8]
    now: NDArray[np.float64]

    @classmethod
    def from_posterior(cls, posterior: Posterior, half: tuple[int, int], candidates: ArrayLike | None = None, *,
                       outcome_likelihoods: ArrayLike | None = None, tol: float = 1e-3,
                       bp_margin: int = 0) -> CoverageValues:
        """Compute ``a(i, j)`` for ``candidates`` (default: every unobserved plot inside the field)
        in windows of half-widths ``half`` (rows, cols).

        ``tol`` 1e-3 and no BP margin keep every ``a(i, j)`` within ~0.002 of a full-grid
        computation on the paper's models at a third of the cost of tol 3e-4 with a margin."""
        grid = posterior.grid
        inside = posterior.model.mask
        if candidates is None:
            cand = np.flatnonzero(inside & ~posterior.observed_mask)
        else:
            cand = grid.check_plots(np.atleast_1d(np.asarray(candidates, dtype=np.int64)), "candidate plot")
        pv = photo_value_windows(posterior, cand, half, outcome_likelihoods=outcome_likelihoods, tol=tol,
                                 bp_margin=bp_margin)
        dr, dc = pv.offsets()
        r, c = np.divmod(cand, grid.cols)
        rr = r[:, None, None] + dr[None]
        cc = c[:, None, None] + dc[None]
        on = (rr >= 0) & (rr < grid.rows) & (cc >= 0) & (cc < grid.cols)
        plots = np.where(on, rr * grid.cols + cc, 0).reshape(cand.size, -1)
        valid = on.reshape(cand.size, -1) & inside[plots]
        value = np.where(valid, np.nan_to_num(pv.expected.reshape(cand.size, -1)), 0.0)
        # the candidate seen from j: j lies at (dr, dc) from i, so i lies at (-dr, -dc) from j
        side = np.where(np.abs(dr) >= np.abs(dc), np.where(dr > 0, _SIDE_UP, _SIDE_DOWN),
                        np.where(dc > 0, _SIDE_LEFT, _SIDE_RIGHT))
        side = np.where((dr == 0) & (dc == 0), _SELF, side).astype(np.int8).ravel()
        now = posterior.max_marginals().copy()
        now[~inside | posterior.observed_mask] = 1.0
        return cls(cand.astype(np.int64), plots.astype(np.int64), value, valid,
                   np.ascontiguousarray(np.broadcast_to(side, plots.shape)), now)


    def updated(self, before: Posterior, after: Posterior, half: tuple[int, int], *,
                outcome_likelihoods: ArrayLike | None = None, change_tol: float = 0.005,
                tol: float = 1e-3) -> CoverageValues:
        """These values after new evidence: candidates whose window saw a max-marginal move by
        more than ``change_tol`` are recomputed, the others kept; observed plots leave."""
        grid = after.grid
        inside = after.model.mask
        moved = np.abs(after.max_marginals() - before.max_marginals()) > change_tol
        moved |= after.observed_mask & ~before.observed_mask
        near = _box_dilate(moved.reshape(grid.shape), half[0] + 1, half[1] + 1).ravel()
        keep_rows = ~near[self.candidates] & ~after.observed_mask[self.candidates]
        fresh_plots = np.flatnonzero(near & inside & ~after.observed_mask)
        fresh = CoverageValues.from_posterior(after, half, fresh_plots, outcome_likelihoods=outcome_likelihoods,
                                              tol=tol)
        order = np.argsort(np.concatenate([self.candidates[keep_rows], fresh.candidates]), kind="stable")

        def merge(a: NDArray, b: NDArray) -> NDArray:
            return np.concatenate([a[keep_rows], b])[order]

        now = after.max_marginals().copy()
        now[~inside | after.observed_mask] = 1.0
        return CoverageValues(merge(self.candidates, fresh.candidates), merge(self.plots, fresh.plots),
                              merge(self.value, fresh.value), merge(self.valid, fresh.valid),
                              merge(self.side, fresh.side), now)


def _box_dilate(mask: NDArray[np.bool_], hr: int, hc: int) -> NDArray[np.bool_]:
    """Cells within ``hr`` rows and ``hc`` columns of a True cell (a box filter by summed areas)."""
    rows, cols = mask.shape
    s = np.zeros((rows + 1, cols + 1), dtype=np.int64)
    s[1:, 1:] = np.cumsum(np.cumsum(mask, axis=0), axis=1)
    r = np.arange(rows)
    c = np.arange(cols)
    r0, r1 = np.clip(r - hr, 0, rows), np.clip(r + hr + 1, 0, rows)
    c0, c1 = np.clip(c - hc, 0, cols), np.clip(c + hc + 1, 0, cols)
    total = s[r1][:, c1] - s[r0][:, c1] - s[r1][:, c0] + s[r0][:, c0]
    return total > 0


@dataclass(frozen=True)
class RoutePlan:
    """Photos in flight order, and what the route (with the way home, if kept) takes from the budget."""

    plots: tuple[int, ...]
    budget_used: float
    objective_gain: float


def route_budget(grid: FieldGrid, cost_model: CostModel, start: int, plots: Sequence[int], launch: int) -> float:
    """Budget a route from ``start`` through ``plots`` (photographing each) takes, with the way
    home when the cost model keeps it."""
    stops = [start, *plots] + ([launch] if cost_model.return_to_launch else [])
    s = np.asarray(stops, dtype=np.int64)
    metres = float(grid.distance_m(s[:-1], s[1:], cost_model.metric).sum()) if len(s) > 1 else 0.0
    return cost_model.budget_use(metres, len(plots))


@njit(cache=True)
def _dist(ax, ay, bx, by, euclid):
    dx = ax - bx
    dy = ay - by
    return np.sqrt(dx * dx + dy * dy) if euclid else abs(dx) + abs(dy)


@njit(cache=True)
def _plot_value(m, best, sectors):
    """Value of one plot given the best informant per side (``best[5]``)."""
    if best[_SELF] >= 1.0:
        return 1.0
    if not sectors:
        v = m
        for s in range(5):
            if best[s] > v:
                v = best[s]
        return v
    if m >= 1.0:
        return 1.0
    keep = 1.0
    for s in range(4):
        if best[s] > m:
            keep *= 1.0 - (best[s] - m) / (1.0 - m)
    v = 1.0 - (1.0 - m) * keep
    if best[_SELF] > v:  # a noisy photo of j itself
        v = best[_SELF]
    return v


@njit(cache=True)
def _gain(t, plots, value, valid, side, now, best, sectors, scratch):
    g = 0.0
    for q in range(plots.shape[1]):
        if not valid[t, q]:
            continue
        j = plots[t, q]
        s = side[t, q]
        a = value[t, q]
        if a <= best[j, s]:
            continue
        for u in range(5):
            scratch[u] = best[j, u]
        before = _plot_value(now[j], scratch, sectors)
        scratch[s] = a
        g += _plot_value(now[j], scratch, sectors) - before
    return g


@njit(cache=True)
def _take(t, plots, value, valid, side, best):
    for q in range(plots.shape[1]):
        if valid[t, q]:
            j = plots[t, q]
            s = side[t, q]
            if value[t, q] > best[j, s]:
                best[j, s] = value[t, q]


@njit(cache=True)
def _greedy(route_x, route_y, route_id, length, has_end, chosen, best, now, plots, value, valid, side, xy,
            euclid, per_m, per_photo, budget, used, slots_left, sectors):
    """Add photos by gain per share of resources while the route fits; returns the new route
    length, the budget used, the photos left and the gain added."""
    n = xy.shape[0]
    scratch = np.empty(5)
    total = 0.0
    while slots_left > 0:
        best_ratio = -1.0
        bi = -1
        bpos = -1
        bcost = 0.0
        bgain = 0.0
        left = budget - used
        n_gaps = length - 1 if has_end else length
        for t in range(n):
            if chosen[t]:
                continue
            g = _gain(t, plots, value, valid, side, now, best, sectors, scratch)
            if g <= 1e-12:
                continue
            x = xy[t, 0]
            y = xy[t, 1]
            ins_best = 1e300
            pos = -1
            for p in range(n_gaps):
                d1 = _dist(route_x[p], route_y[p], x, y, euclid)
                if p + 1 < length:
                    ins = d1 + _dist(x, y, route_x[p + 1], route_y[p + 1], euclid) \
                        - _dist(route_x[p], route_y[p], route_x[p + 1], route_y[p + 1], euclid)
                else:
                    ins = d1
                if ins < ins_best:
                    ins_best = ins
                    pos = p
            cost = per_m * ins_best + per_photo
            if cost > left + 1e-9:
                continue
            ratio = g / (cost / max(left, 1e-9) + 1.0 / slots_left)
            if ratio > best_ratio:
                best_ratio = ratio
                bi = t
                bpos = pos
                bcost = cost
                bgain = g
        if bi < 0:
            break
        for p in range(length, bpos + 1, -1):
            route_x[p] = route_x[p - 1]
            route_y[p] = route_y[p - 1]
            route_id[p] = route_id[p - 1]
        route_x[bpos + 1] = xy[bi, 0]
        route_y[bpos + 1] = xy[bi, 1]
        route_id[bpos + 1] = bi
        length += 1
        used += bcost
        chosen[bi] = True
        slots_left -= 1
        total += bgain
        _take(bi, plots, value, valid, side, best)
    return length, used, slots_left, total


def plan_coverage(values: CoverageValues, grid: FieldGrid, cost_model: CostModel, *, budget: float, start: int,
                  launch: int, slots: int, objective: Objective = "coverage",
                  committed: Sequence[int] = ()) -> RoutePlan:
    """Photos for the whole ``budget``, by greedy gain per resource share, in flight order.

    Parameters
    ----------
    values : CoverageValues
    grid, cost_model
    budget : float
        Budget left, in the cost model's unit.
    start, launch : int
        Where the UAV is, and where it must get back to (when the model keeps the way home).
    slots : int
        Photos left under the sampling limit.
    objective : {"coverage", "sectors"}
    committed : plots
        Photos the plan keeps (a systematic design's rest), in their flight order; the route
        starts as them (as many as fit) and the greedy photos are inserted among them.
    """
    if objective not in OBJECTIVES:
        raise InputError(f"unknown coverage objective {objective!r}; choose from {', '.join(OBJECTIVES)}")
    cand = values.candidates
    index = {int(p): t for t, p in enumerate(cand)}
    euclid = cost_model.metric == "euclidean"
    has_end = bool(cost_model.return_to_launch)
    fixed = [int(p) for p in committed if int(p) in index]
    # the committed photos that fit, in their order
    keep: list[int] = []
    for p in fixed:
        if len(keep) >= slots:
            break
        if route_budget(grid, cost_model, start, [*keep, p], launch) <= budget + 1e-9:
            keep.append(p)
    cap = slots + 3
    rx, ry = np.zeros(cap), np.zeros(cap)
    rid = np.full(cap, -1, dtype=np.int64)
    sxy = grid.centres_m([start])[0]
    stops = [*(grid.centres_m(keep) if keep else np.zeros((0, 2)))]
    pts = [sxy, *stops] + ([grid.centres_m([launch])[0]] if has_end else [])
    length = len(pts)
    for p, xy in enumerate(pts):
        rx[p], ry[p] = xy
    for p, plot in enumerate(keep, start=1):
        rid[p] = index[plot]
    used = route_budget(grid, cost_model, start, keep, launch)
    chosen = np.zeros(cand.size, dtype=np.bool_)
    best = np.zeros((grid.n_plots, 5))
    for plot in keep:
        chosen[index[plot]] = True
        _take(index[plot], values.plots, values.value, values.valid, values.side, best)
    xy_all = grid.centres_m(cand) if cand.size else np.zeros((0, 2))
    length, used, _, gain = _greedy(rx, ry, rid, length, has_end, chosen, best, values.now, values.plots,
                                    values.value, values.valid, values.side, xy_all, euclid,
                                    cost_model.budget_per_m, cost_model.budget_per_observation, float(budget), used,
                                    int(slots) - len(keep), objective == "sectors")
    order = [int(cand[i]) for i in rid[1: length - (1 if has_end else 0)]]
    order = _shorten(grid, cost_model, start, order, launch)
    return RoutePlan(tuple(order), route_budget(grid, cost_model, start, order, launch), float(gain))


def _shorten(grid: FieldGrid, cost_model: CostModel, start: int, plots: list[int], launch: int) -> list[int]:
    """The same photos in a shorter order (2-opt, Or-opt), start fixed (and the way home)."""
    if len(plots) < 3:
        return plots
    has_end = bool(cost_model.return_to_launch)
    stops = np.asarray([start, *plots] + ([launch] if has_end else []), dtype=np.int64)
    dist = grid.distance_m(stops[:, None], stops[None, :], cost_model.metric)
    path = polish_path(dist, list(range(len(stops))), fixed_end=has_end)
    inner = path[1: len(path) - (1 if has_end else 0)]
    return [int(stops[i]) for i in inner]
