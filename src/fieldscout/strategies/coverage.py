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

__all__ = ["OBJECTIVES", "CoverageValues", "Objective", "RoutePlan", "objective_values", "plan_coverage",
           "route_budget"]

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
    half : (int, int)
        The windows' half-widths (rows, cols).
    """

    candidates: NDArray[np.int64]
    plots: NDArray[np.int64]
    value: NDArray[np.float64]
    valid: NDArray[np.bool_]
    side: NDArray[np.int8]
    now: NDArray[np.float64]
    half: tuple[int, int]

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
                   np.ascontiguousarray(np.broadcast_to(side, plots.shape)), now, (int(half[0]), int(half[1])))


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
                              merge(self.side, fresh.side), now, self.half)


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
def _edge_cost(route_x, route_y, length, p, x, y, euclid):
    """Extra metres to visit (x, y) between route stops p and p + 1 (after p if p is the last)."""
    d1 = _dist(route_x[p], route_y[p], x, y, euclid)
    if p + 1 < length:
        return d1 + _dist(x, y, route_x[p + 1], route_y[p + 1], euclid) \
            - _dist(route_x[p], route_y[p], route_x[p + 1], route_y[p + 1], euclid)
    return d1


@njit(cache=True)
def _cheapest_insertion(route_x, route_y, length, has_end, x, y, euclid):
    n_gaps = length - 1 if has_end else length
    best = 1e300
    pos = -1
    for p in range(n_gaps):
        ins = _edge_cost(route_x, route_y, length, p, x, y, euclid)
        if ins < best:
            best = ins
            pos = p
    return best, pos


@njit(cache=True)
def _greedy(route_x, route_y, route_id, length, has_end, chosen, best, now, plots, value, valid, side, xy,
            cand_r, cand_c, reach_r, reach_c, euclid, per_m, per_photo, budget, used, slots_left, sectors):
    """Add photos by gain per share of resources while the route fits; returns the new route
    length, the budget used, the photos left and the gain added.

    Exact and incremental: a candidate's gain depends only on the plots of its window, so after
    a photo only candidates within ``reach`` of it are re-scored; its cheapest insertion changes
    only if the route edge it used was split (recomputed) or a new edge is cheaper (checked)."""
    n = xy.shape[0]
    scratch = np.empty(5)
    total = 0.0
    gain = np.empty(n)
    ins = np.empty(n)
    pos = np.empty(n, dtype=np.int64)
    for t in range(n):
        if not chosen[t]:
            gain[t] = _gain(t, plots, value, valid, side, now, best, sectors, scratch)
            ins[t], pos[t] = _cheapest_insertion(route_x, route_y, length, has_end, xy[t, 0], xy[t, 1], euclid)
    while slots_left > 0:
        best_ratio = -1.0
        bi = -1
        left = budget - used
        for t in range(n):
            if chosen[t] or gain[t] <= 1e-12:
                continue
            cost = per_m * ins[t] + per_photo
            if cost > left + 1e-9:
                continue
            ratio = gain[t] / (cost / max(left, 1e-9) + 1.0 / slots_left)
            if ratio > best_ratio:
                best_ratio = ratio
                bi = t
        if bi < 0:
            break
        bpos = pos[bi]
        bcost = per_m * ins[bi] + per_photo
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
        total += gain[bi]
        _take(bi, plots, value, valid, side, best)
        n_gaps = length - 1 if has_end else length
        for t in range(n):
            if chosen[t]:
                continue
            if abs(cand_r[t] - cand_r[bi]) <= reach_r and abs(cand_c[t] - cand_c[bi]) <= reach_c:
                gain[t] = _gain(t, plots, value, valid, side, now, best, sectors, scratch)
            x = xy[t, 0]
            y = xy[t, 1]
            if pos[t] == bpos:  # its edge was split: look again everywhere
                ins[t], pos[t] = _cheapest_insertion(route_x, route_y, length, has_end, x, y, euclid)
                continue
            if pos[t] > bpos:
                pos[t] += 1
            for p in (bpos, bpos + 1):
                if p < n_gaps:
                    e = _edge_cost(route_x, route_y, length, p, x, y, euclid)
                    if e < ins[t]:
                        ins[t] = e
                        pos[t] = p
    return length, used, slots_left, total


@njit(cache=True)
def _set_values(starts, members, plots, value, valid, side, now, sectors):
    """The objective of each photo set (members[starts[s]:starts[s+1]] are candidate rows)."""
    n_sets = starts.shape[0] - 1
    out = np.empty(n_sets)
    n = now.shape[0]
    best = np.zeros((n, 5))
    touched = np.zeros(n, dtype=np.bool_)
    scratch = np.empty(5)
    base = 0.0
    for j in range(n):
        base += now[j]
    for s in range(n_sets):
        gain = 0.0
        for m in range(starts[s], starts[s + 1]):
            t = members[m]
            for q in range(plots.shape[1]):
                if not valid[t, q]:
                    continue
                j = plots[t, q]
                u = side[t, q]
                a = value[t, q]
                if a <= best[j, u]:
                    continue
                for v in range(5):
                    scratch[v] = best[j, v]
                before = _plot_value(now[j], scratch, sectors)
                scratch[u] = a
                gain += _plot_value(now[j], scratch, sectors) - before
                best[j, u] = a
                touched[j] = True
        out[s] = base + gain
        for m in range(starts[s], starts[s + 1]):  # reset what this set touched
            t = members[m]
            for q in range(plots.shape[1]):
                if valid[t, q]:
                    j = plots[t, q]
                    if touched[j]:
                        for v in range(5):
                            best[j, v] = 0.0
                        touched[j] = False
    return out


def objective_values(values: CoverageValues, photo_sets: Sequence[ArrayLike],
                     objective: Objective = "sectors") -> NDArray[np.float64]:
    """The approximate expected number of correctly mapped plots after each photo set
    (plots that are not candidates count for nothing)."""
    if objective not in OBJECTIVES:
        raise InputError(f"unknown coverage objective {objective!r}; choose from {', '.join(OBJECTIVES)}")
    row = np.full(int(values.now.shape[0]), -1, dtype=np.int64)
    row[values.candidates] = np.arange(values.candidates.size)
    members, starts = [], [0]
    for plots in photo_sets:
        r = row[np.asarray(plots, dtype=np.int64)]
        members.append(r[r >= 0])
        starts.append(starts[-1] + int((r >= 0).sum()))
    flat = np.concatenate(members) if members else np.zeros(0, dtype=np.int64)
    return _set_values(np.asarray(starts, dtype=np.int64), flat.astype(np.int64), values.plots, values.value,
                       values.valid, values.side, values.now, objective == "sectors")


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
    cand_r, cand_c = np.divmod(cand, grid.cols)
    reach_r, reach_c = values.half[0] * 2, values.half[1] * 2
    length, used, _, gain = _greedy(rx, ry, rid, length, has_end, chosen, best, values.now, values.plots,
                                    values.value, values.valid, values.side, xy_all, cand_r.astype(np.int64),
                                    cand_c.astype(np.int64), int(reach_r), int(reach_c), euclid,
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
