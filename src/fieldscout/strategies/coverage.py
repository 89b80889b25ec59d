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

Large fields
------------
Above :data:`LARGE_FIELD_PLOTS` plots (the paper's field has 425; a 100 ha field of 3 m plots
111 000) three things keep a decision within about a second, and leave smaller fields exactly
as they were:

* windows that read the same inputs share one clamped-BP run (``reuse_tol`` of
  :func:`~fieldscout.mrf.clamped.photo_value_windows`): under a stationary prior every window
  away from the field's sides and the photos is alike, so the prior's values cost a few
  hundred runs instead of one per plot;
* :func:`thinned_candidates`: the photos are chosen among the plots the budget can reach,
  thinned to a square lattice of about :data:`TARGET_CANDIDATES` plots (every 4th row and
  column of a 333 x 333 field), plus the plots a plan must keep (a design's);
* :meth:`CoverageValues.updated` recomputes only the candidates whose windows the new photos
  moved, so a re-plan costs the photos since the last one, not the field.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from ..costs import CostModel
from ..errors import InputError
from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior
from ..mrf.clamped import photo_value_runs
from ..planning.ordering import polish_path

__all__ = ["LARGE_FIELD_PLOTS", "OBJECTIVES", "REUSE_TOL", "TARGET_CANDIDATES", "CoverageValues", "Objective",
           "RoutePlan", "edge_mask", "edge_weights", "objective_values", "plan_coverage", "route_budget",
           "thinned_candidates"]

Objective = Literal["coverage", "sectors"]
OBJECTIVES: tuple[str, ...] = ("coverage", "sectors")

#: Fields with more plots than this are "large": windows with the same inputs share their run,
#: and the survey thins its candidates (:func:`thinned_candidates`). Every field up to it (the
#: paper's 17 x 25, the shipped real fields) is planned exactly as before.
LARGE_FIELD_PLOTS = 2500
#: Inputs of two windows that agree within this share one run on a large field: 10 times below
#: the runs' own tolerance (1e-3), so a shared ``a(i, j)`` moves by about 1e-4 at most.
REUSE_TOL = 1e-4
#: About this many candidate photos on a large field (:func:`thinned_candidates`).
TARGET_CANDIDATES = 8000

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
                       bp_margin: int = 0, reuse_tol: float | None = None) -> CoverageValues:
        """Compute ``a(i, j)`` for ``candidates`` (default: every unobserved plot inside the field)
        in windows of half-widths ``half`` (rows, cols).

        ``tol`` 1e-3 and no BP margin keep every ``a(i, j)`` within ~0.002 of a full-grid
        computation on the paper's models at a third of the cost of tol 3e-4 with a margin.
        ``reuse_tol``: windows whose inputs agree within it share one run (default
        :data:`REUSE_TOL` on fields above :data:`LARGE_FIELD_PLOTS` plots, else 0: none)."""
        grid = posterior.grid
        inside = posterior.model.mask
        if candidates is None:
            cand = np.flatnonzero(inside & ~posterior.observed_mask)
        else:
            cand = grid.check_plots(np.atleast_1d(np.asarray(candidates, dtype=np.int64)), "candidate plot")
        cand = cand.astype(np.int64)
        if reuse_tol is None:
            reuse_tol = REUSE_TOL if grid.n_plots > LARGE_FIELD_PLOTS else 0.0
        pv = photo_value_runs(posterior, cand, half, outcome_likelihoods=outcome_likelihoods, tol=tol,
                              bp_margin=bp_margin, reuse_tol=reuse_tol)
        hr, hc = pv.half
        width = (2 * hr + 1) * (2 * hc + 1)
        plots = np.empty((cand.size, width), dtype=np.int64)
        valid = np.empty((cand.size, width), dtype=np.bool_)
        value = np.empty((cand.size, width))
        _window_rows(pv.expected, pv.source, cand, grid.rows, grid.cols, hr, hc,
                     np.ascontiguousarray(inside), plots, valid, value)
        # the candidate seen from j: j lies at (dr, dc) from i, so i lies at (-dr, -dc) from j
        dr, dc = np.mgrid[-hr: hr + 1, -hc: hc + 1]
        side = np.where(np.abs(dr) >= np.abs(dc), np.where(dr > 0, _SIDE_UP, _SIDE_DOWN),
                        np.where(dc > 0, _SIDE_LEFT, _SIDE_RIGHT))
        side = np.where((dr == 0) & (dc == 0), _SELF, side).astype(np.int8).ravel()
        now = posterior.max_marginals().copy()
        now[~inside | posterior.observed_mask] = 1.0
        return cls(cand, plots, value, valid,
                   np.ascontiguousarray(np.broadcast_to(side, plots.shape)), now, (int(half[0]), int(half[1])))

    def updated(self, before: Posterior, after: Posterior, half: tuple[int, int], *,
                outcome_likelihoods: ArrayLike | None = None, change_tol: float = 0.005,
                tol: float = 1e-3, reuse_tol: float | None = None) -> CoverageValues:
        """These values after new evidence: candidates whose window saw a max-marginal move by
        more than ``change_tol`` are recomputed, the others kept; observed plots leave. The
        candidates stay these values' (less those observed since)."""
        grid = after.grid
        observed = after.observed_mask
        moved = np.abs(after.max_marginals() - before.max_marginals()) > change_tol
        moved |= observed & ~before.observed_mask
        near = _box_dilate(moved.reshape(grid.shape), half[0] + 1, half[1] + 1).ravel()
        keep_rows = ~near[self.candidates] & ~observed[self.candidates]
        fresh_plots = self.candidates[near[self.candidates] & ~observed[self.candidates]]
        fresh = CoverageValues.from_posterior(after, half, fresh_plots, outcome_likelihoods=outcome_likelihoods,
                                              tol=tol, reuse_tol=reuse_tol)
        order = np.argsort(np.concatenate([self.candidates[keep_rows], fresh.candidates]), kind="stable")

        def merge(a: NDArray, b: NDArray) -> NDArray:
            return np.concatenate([a[keep_rows], b])[order]

        now = after.max_marginals().copy()
        now[~after.model.mask | observed] = 1.0
        return CoverageValues(merge(self.candidates, fresh.candidates), merge(self.plots, fresh.plots),
                              merge(self.value, fresh.value), merge(self.valid, fresh.valid),
                              merge(self.side, fresh.side), now, self.half)


@njit(cache=True, parallel=True)
def _window_rows(expected, source, cand, rows, cols, hr, hc, inside, plots, valid, value):
    """Candidate t's window cells: ``plots[t, q]`` (0 off the grid), ``valid[t, q]`` (on the
    grid and inside the field) and ``value[t, q]``, its shared run's ``a(i, j)`` where valid,
    else 0 (NaN read as 0, infinities clipped to the largest floats, as ``numpy.nan_to_num``)."""
    w = 2 * hc + 1
    big = np.finfo(np.float64).max
    for t in prange(cand.shape[0]):
        r = cand[t] // cols
        c = cand[t] - r * cols
        s = source[t]
        for i in range(2 * hr + 1):
            rr = r + i - hr
            for j in range(w):
                cc = c + j - hc
                q = i * w + j
                if 0 <= rr < rows and 0 <= cc < cols:
                    p = rr * cols + cc
                    plots[t, q] = p
                    if inside[p]:
                        e = expected[s, i, j]
                        valid[t, q] = True
                        value[t, q] = 0.0 if np.isnan(e) else min(max(e, -big), big)
                        continue
                else:
                    plots[t, q] = 0
                valid[t, q] = False
                value[t, q] = 0.0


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


def thinned_candidates(posterior: Posterior, cost_model: CostModel, budget: float, start: int, launch: int, *,
                       keep: ArrayLike = (), target: int = TARGET_CANDIDATES) -> NDArray[np.int64] | None:
    """The candidate photos of a large field; ``None`` (every plot) up to :data:`LARGE_FIELD_PLOTS`.

    The unobserved plots inside the field that a flight from ``start`` could photograph and
    still get back to ``launch`` within ``budget`` (no plan can hold any other), on a square
    lattice of stride ``s``, the smallest that leaves at most about ``target`` of them
    (``s = ceil(sqrt(reachable / target))``, rows and columns ``s // 2 mod s``), together with
    the unobserved plots of ``keep``. Sorted.

    With a few hundred photos on a field of 10^5 plots the photos lie far apart, and a photo
    moved by up to ``s // 2`` plots (6 m on a 333 x 333 field of 3 m plots) tells about as much;
    a dense systematic design is still flown whole when it is worth it (its plots are kept).
    """
    grid = posterior.grid
    free = posterior.model.mask & ~posterior.observed_mask
    if grid.n_plots <= LARGE_FIELD_PLOTS:
        return None
    plots = np.flatnonzero(free)
    need = cost_model.budget_per_m * grid.distance_m(start, plots, cost_model.metric) \
        + cost_model.budget_per_observation
    if cost_model.return_to_launch:
        need = need + cost_model.budget_per_m * grid.distance_m(plots, launch, cost_model.metric)
    plots = plots[need <= budget + 1e-9]
    stride = max(1, int(np.ceil(np.sqrt(plots.size / max(int(target), 1)))))
    r, c = np.divmod(plots, grid.cols)
    lattice = plots[(r % stride == stride // 2) & (c % stride == stride // 2)]
    extra = np.asarray(keep, dtype=np.int64).ravel()
    extra = extra[free[extra]] if extra.size else extra
    return np.union1d(lattice, extra).astype(np.int64)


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
def _value_gain(m, best, j, s, a, sectors):
    """What plot j's value (:func:`_plot_value`, with ``m`` its value now) gains when its best
    informant on side ``s`` rises to ``a`` (above ``best[j, s]``). Both values are computed
    from ``best`` in place, in :func:`_plot_value`'s order (the same floats), without copying
    the informants: this is the plans' and the objective values' innermost loop."""
    own = best[j, _SELF]
    if own >= 1.0 or (sectors and m >= 1.0):  # known: 1 before and after
        return 0.0
    own_after = a if s == _SELF else own
    if not sectors:
        # the largest informant or the plot's own value; raising side s to a (above its old
        # best) makes it the larger of the old value and a
        before = m
        for u in range(5):
            if best[j, u] > before:
                before = best[j, u]
        after = 1.0 if own_after >= 1.0 else max(before, a)
    else:
        keep = 1.0
        keep_after = 1.0
        for u in range(4):
            b = best[j, u]
            if b > m:
                keep *= 1.0 - (b - m) / (1.0 - m)
            b = a if u == s else b
            if b > m:
                keep_after *= 1.0 - (b - m) / (1.0 - m)
        before = 1.0 - (1.0 - m) * keep
        if own > before:  # a noisy photo of j itself
            before = own
        if own_after >= 1.0:
            after = 1.0
        else:
            after = 1.0 - (1.0 - m) * keep_after
            if own_after > after:
                after = own_after
    return after - before


@njit(cache=True)
def _gain(t, plots, value, valid, side, now, best, sectors, weight):
    """What photo t adds to the objective: per plot of its window where it beats the best
    informant on its side, :func:`_value_gain`, weighted."""
    g = 0.0
    for q in range(plots.shape[1]):
        if not valid[t, q]:
            continue
        j = plots[t, q]
        s = side[t, q]
        a = value[t, q]
        if a <= best[j, s]:
            continue
        g += weight[j] * _value_gain(now[j], best, j, s, a, sectors)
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
    """:func:`_edge_cost` at every gap, the cheapest (the first on ties); each stop's distance
    to (x, y) is taken once, for the two edges that share it (the same floats)."""
    n_gaps = length - 1 if has_end else length
    best = 1e300
    pos = -1
    to_a = _dist(route_x[0], route_y[0], x, y, euclid) if length > 0 else 0.0
    for p in range(n_gaps):
        if p + 1 < length:
            to_b = _dist(x, y, route_x[p + 1], route_y[p + 1], euclid)
            ins = to_a + to_b - _dist(route_x[p], route_y[p], route_x[p + 1], route_y[p + 1], euclid)
            to_a = to_b
        else:
            ins = to_a
        if ins < best:
            best = ins
            pos = p
    return best, pos


#: Metres by which a lower bound on an insertion cost must exceed the cheapest one found for
#: the bound to rule the insertion out (far above the rounding of sums of distances).
_BOUND_SLACK_M = 1e-6


@njit(cache=True, nogil=True)
def _ratio(gain, ins, per_m, per_photo, left, share):
    """A candidate's gain per share of resources (its cost over the budget left plus ``share``,
    one photo's share of the slots left); -1 when it gains nothing or no longer fits."""
    if gain <= 1e-12:
        return -1.0
    cost = per_m * ins + per_photo
    if cost > left + 1e-9:
        return -1.0
    return gain / (cost / max(left, 1e-9) + share)


@njit(cache=True, nogil=True)
def _best_ratio(chosen, gain, ins, per_m, per_photo, left, slots_left):
    """The candidate of best :func:`_ratio` (-1: none), the first on ties."""
    best_ratio = -1.0
    bi = -1
    if slots_left <= 0:
        return bi
    share = 1.0 / slots_left
    for t in range(gain.shape[0]):
        if not chosen[t]:
            ratio = _ratio(gain[t], ins[t], per_m, per_photo, left, share)
            if ratio > best_ratio:
                best_ratio = ratio
                bi = t
    return bi


@njit(cache=True, nogil=True)
def _greedy(route_x, route_y, route_id, length, has_end, chosen, best, now, plots, value, valid, side, xy,
            cand_r, cand_c, reach_r, reach_c, euclid, per_m, per_photo, budget, used, slots_left, sectors,
            weight, lazy=False):
    """Add photos by gain per share of resources while the route fits; returns the new route
    length, the budget used, the photos left and the gain added.

    Exact and incremental: a candidate's gain depends only on the plots of its window, so after
    a photo only candidates within ``reach`` of it are re-scored; its cheapest insertion changes
    only if the route edge it used was split (recomputed) or a new edge is cheaper (checked).

    ``lazy`` (large fields): a candidate whose edge was split is not rescanned at once. Its old
    insertion cost stays as a lower bound (every other edge cost at least as much, and a new
    edge that costs less is then its cheapest, checked as before), and it is rescanned only when
    that bound would make it the next photo. The photo chosen is the same (the best ratio, the
    first on ties) but for ties between edges of equal cost, broken by route order at the time
    of the rescan; with thousands of free photos (the paper's model on a large field) most
    rescans are never needed."""
    n = xy.shape[0]
    total = 0.0
    gain = np.empty(n)
    ins = np.empty(n)
    pos = np.empty(n, dtype=np.int64)
    for t in range(n):
        if not chosen[t]:
            gain[t] = _gain(t, plots, value, valid, side, now, best, sectors, weight)
            ins[t], pos[t] = _cheapest_insertion(route_x, route_y, length, has_end, xy[t, 0], xy[t, 1], euclid)
    stale = np.zeros(n, dtype=np.bool_)
    # the choice of the next photo is made in the same pass that updates the candidates (each
    # candidate's ratio needs only its own gain and insertion, final once it is updated), so a
    # photo costs one pass over the candidates instead of two; a full scan only at the start
    # and after a lazy rescan
    bi = _best_ratio(chosen, gain, ins, per_m, per_photo, budget - used, slots_left)
    while slots_left > 0:
        if bi < 0:
            break
        if stale[bi]:  # its ratio was a bound: rescan, and choose again
            ins[bi], pos[bi] = _cheapest_insertion(route_x, route_y, length, has_end, xy[bi, 0], xy[bi, 1], euclid)
            stale[bi] = False
            bi = _best_ratio(chosen, gain, ins, per_m, per_photo, budget - used, slots_left)
            continue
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
        # the two new route edges both end at the new photo N: an edge (A, N) costs t at least
        # 2 d(t, N) - 2 d(A, N) (triangle inequality), an open end d(t, N); far from N neither
        # can beat t's cheapest insertion, which one distance tells (a large field's plan
        # checks thousands of candidates per photo)
        nx = route_x[bpos + 1]
        ny = route_y[bpos + 1]
        d_a = _dist(route_x[bpos], route_y[bpos], nx, ny, euclid)
        two_ended = bpos + 2 < length
        d_b = _dist(nx, ny, route_x[bpos + 2], route_y[bpos + 2], euclid) if two_ended else 0.0
        after_n = bpos + 1 < n_gaps
        left = budget - used
        share = 1.0 / slots_left if slots_left > 0 else 0.0  # unused at 0: the loop ends
        new_r = cand_r[bi]
        new_c = cand_c[bi]
        best_ratio = -1.0
        bi = -1
        for t in range(n):
            if chosen[t]:
                continue
            if abs(cand_r[t] - new_r) <= reach_r and abs(cand_c[t] - new_c) <= reach_c:
                gain[t] = _gain(t, plots, value, valid, side, now, best, sectors, weight)
            x = xy[t, 0]
            y = xy[t, 1]
            rescanned = False
            if not stale[t]:
                if pos[t] == bpos:  # its edge was split: look again everywhere
                    if not lazy:
                        ins[t], pos[t] = _cheapest_insertion(route_x, route_y, length, has_end, x, y, euclid)
                        rescanned = True
                    else:
                        stale[t] = True  # (lazy) ins[t] is now a lower bound
                elif pos[t] > bpos:
                    pos[t] += 1
            if not rescanned:
                near = _dist(x, y, nx, ny, euclid)
                lower = 2.0 * (near - d_a)
                if after_n:
                    lower = min(lower, 2.0 * (near - d_b) if two_ended else near)
                if lower <= ins[t] + _BOUND_SLACK_M:
                    for p in (bpos, bpos + 1):
                        if p < n_gaps:
                            e = _edge_cost(route_x, route_y, length, p, x, y, euclid)
                            if e < ins[t]:
                                ins[t] = e
                                pos[t] = p
                                stale[t] = False
            # the next choice (as _best_ratio, candidate by candidate)
            if slots_left > 0:
                ratio = _ratio(gain[t], ins[t], per_m, per_photo, left, share)
                if ratio > best_ratio:
                    best_ratio = ratio
                    bi = t
    return length, used, slots_left, total


@njit(cache=True, nogil=True)
def _facility_sets(lo, hi, starts, members, plots, value, valid, side, now, base, out):
    """:func:`_set_values` of sets ``lo:hi``, facility location: only the best informant of each
    plot beside itself and its own photo count (:func:`_plot_value`), without the per-side
    bookkeeping."""
    n = now.shape[0]
    top = np.zeros(n)
    own = np.zeros(n)
    for s in range(lo, hi):
        gain = 0.0
        for m in range(starts[s], starts[s + 1]):
            t = members[m]
            for q in range(plots.shape[1]):
                if valid[t, q]:
                    j = plots[t, q]
                    a = value[t, q]
                    mine = side[t, q] == _SELF
                    if a <= (own[j] if mine else top[j]):
                        continue  # no change of the plot's value
                    before = 1.0 if own[j] >= 1.0 else max(now[j], max(top[j], own[j]))
                    if mine:
                        own[j] = a
                    else:
                        top[j] = a
                    gain += (1.0 if own[j] >= 1.0 else max(now[j], max(top[j], own[j]))) - before
        out[s] = base + gain
        for m in range(starts[s], starts[s + 1]):
            t = members[m]
            for q in range(plots.shape[1]):
                if valid[t, q]:
                    top[plots[t, q]] = 0.0
                    own[plots[t, q]] = 0.0


@njit(cache=True, nogil=True)
def _sector_sets(lo, hi, starts, members, plots, value, valid, side, now, base, out):
    """:func:`_set_values` of sets ``lo:hi``, the sectors objective."""
    n = now.shape[0]
    best = np.zeros((n, 5))
    touched = np.zeros(n, dtype=np.bool_)
    for s in range(lo, hi):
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
                gain += _value_gain(now[j], best, j, u, a, True)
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


@njit(cache=True, nogil=True)
def _total(now):
    base = 0.0
    for j in range(now.shape[0]):
        base += now[j]
    return base


@njit(cache=True, parallel=True)
def _set_values(starts, members, plots, value, valid, side, now, sectors, blocks):
    """The objective of each photo set (members[starts[s]:starts[s+1]] are candidate rows), the
    sets shared out in ``blocks`` runs with their own scratch (each set's value is its own: the
    same floats for any ``blocks``)."""
    n_sets = starts.shape[0] - 1
    out = np.empty(n_sets)
    base = _total(now)
    for b in prange(blocks):
        lo = b * n_sets // blocks
        hi = (b + 1) * n_sets // blocks
        if sectors:
            _sector_sets(lo, hi, starts, members, plots, value, valid, side, now, base, out)
        else:
            _facility_sets(lo, hi, starts, members, plots, value, valid, side, now, base, out)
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
    # a block per thread when the sets are many (a large field's screen: ~1,000 designs)
    blocks = max(1, min(numba.get_num_threads(), len(photo_sets) // 64))
    return _set_values(np.asarray(starts, dtype=np.int64), flat.astype(np.int64), values.plots, values.value,
                       values.valid, values.side, values.now, objective == "sectors", blocks)


def plan_coverage(values: CoverageValues, grid: FieldGrid, cost_model: CostModel, *, budget: float, start: int,
                  launch: int, slots: int, objective: Objective = "coverage",
                  committed: Sequence[int] = (), weights: ArrayLike | None = None) -> RoutePlan:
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
    weights : array (N,), optional
        What a correctly mapped plot counts for in the objective (default 1 everywhere), e.g.
        more on the field's margins (:func:`edge_weights`).
    """
    if objective not in OBJECTIVES:
        raise InputError(f"unknown coverage objective {objective!r}; choose from {', '.join(OBJECTIVES)}")
    cand = values.candidates
    index = {int(p): t for t, p in enumerate(cand)}
    euclid = cost_model.metric == "euclidean"
    has_end = bool(cost_model.return_to_launch)
    fixed = [int(p) for p in committed if int(p) in index]
    keep = _committed_that_fit(grid, cost_model, start, fixed, launch, slots, budget)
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
    if weights is None:
        weight = np.ones(grid.n_plots)
    else:
        weight = np.ascontiguousarray(weights, dtype=np.float64)
        if weight.shape != (grid.n_plots,) or not np.all(np.isfinite(weight)) or np.any(weight < 0):
            raise InputError(f"weights must be {grid.n_plots} non-negative numbers, one per plot")
    reach_r, reach_c = values.half[0] * 2, values.half[1] * 2
    length, used, _, gain = _greedy(rx, ry, rid, length, has_end, chosen, best, values.now, values.plots,
                                    values.value, values.valid, values.side, xy_all, cand_r.astype(np.int64),
                                    cand_c.astype(np.int64), int(reach_r), int(reach_c), euclid,
                                    cost_model.budget_per_m, cost_model.budget_per_observation, float(budget), used,
                                    int(slots) - len(keep), objective == "sectors", weight,
                                    grid.n_plots > LARGE_FIELD_PLOTS)
    order = [int(cand[i]) for i in rid[1: length - (1 if has_end else 0)]]
    order = _shorten(grid, cost_model, start, order, launch)
    return RoutePlan(tuple(order), route_budget(grid, cost_model, start, order, launch), float(gain))


#: Within this of the budget the incremental route sum defers to :func:`route_budget`'s.
_NEAR_BUDGET = 1e-6


def _committed_that_fit(grid: FieldGrid, cost_model: CostModel, start: int, plots: list[int], launch: int,
                        slots: int, budget: float) -> list[int]:
    """The committed photos that fit, in their order: each kept when the route through those
    kept so far, it and the way home fit ``budget`` (what :func:`route_budget` of that route
    says). The route is summed leg by leg (a design's ~1,500 photos on a large field: one
    :func:`route_budget` per photo was quadratic), and :func:`route_budget` decides where the
    sum is within :data:`_NEAR_BUDGET` of the budget, so the answer is the same."""
    keep: list[int] = []
    if not plots or slots <= 0:
        return keep
    euclid = cost_model.metric == "euclidean"
    has_end = bool(cost_model.return_to_launch)
    xy = grid.centres_m([start, *plots, launch]).tolist()
    hx, hy = xy[-1]
    per_m, per_photo = cost_model.budget_per_m, cost_model.budget_per_observation
    limit = budget + 1e-9
    path = 0.0
    lx, ly = xy[0]
    for i, p in enumerate(plots, start=1):
        if len(keep) >= slots:
            break
        x, y = xy[i]
        leg = math.hypot(x - lx, y - ly) if euclid else abs(x - lx) + abs(y - ly)
        home = (math.hypot(hx - x, hy - y) if euclid else abs(hx - x) + abs(hy - y)) if has_end else 0.0
        use = per_m * (path + leg + home) + per_photo * (len(keep) + 1)
        if abs(use - limit) <= _NEAR_BUDGET:
            fits = route_budget(grid, cost_model, start, [*keep, p], launch) <= limit
        else:
            fits = use <= limit
        if fits:
            keep.append(p)
            path += leg
            lx, ly = x, y
    return keep


def edge_mask(grid: FieldGrid, mask: ArrayLike | None = None, *, width: int = 2) -> NDArray[np.bool_]:
    """The field's margins, flat (N,): the plots inside the field with a cell off the grid or
    outside the field (``mask``) within ``width`` rows and columns (on a whole grid: its outer
    ``width`` rows and columns)."""
    inside = np.ones(grid.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool).reshape(grid.shape)
    outside = np.ones((grid.rows + 2 * width, grid.cols + 2 * width), dtype=bool)
    outside[width: width + grid.rows, width: width + grid.cols] = ~inside
    near = _box_dilate(outside, width, width)[width: width + grid.rows, width: width + grid.cols]
    return (inside & near).ravel()


def edge_weights(grid: FieldGrid, mask: ArrayLike | None = None, *, width: int = 2,
                 weight: float = 1.5) -> NDArray[np.float64]:
    """Plot weights for :func:`plan_coverage`: ``weight`` on the field's margins
    (:func:`edge_mask`), 1 elsewhere.

    A photo near the edge informs fewer plots (its window is cut by the edge), so an objective
    that counts every plot alike leaves the margins under-photographed, while pests and weeds
    often come in from them."""
    return np.where(edge_mask(grid, mask, width=width), float(weight), 1.0)


@njit(cache=True, nogil=True)
def _distance_matrix(r, c, by_offset, out):
    """``out[i, j]``: ``by_offset[|r_i - r_j|, |c_i - c_j|]``."""
    n = r.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = by_offset[abs(r[i] - r[j]), abs(c[i] - c[j])]


def _stop_distances(grid: FieldGrid, stops: NDArray[np.int64], metric: str) -> NDArray[np.float64]:
    """``grid.distance_matrix_m(stops, metric)``, the same floats, looked up by offset
    (:meth:`FieldGrid.offset_distances_m`) in a compiled loop: a large field's plan has ~1,500
    stops, 25-65 ms in NumPy (a NumPy gather from the table is no faster), 6-10 ms so."""
    r, c = np.divmod(grid.check_plots(stops), grid.cols)
    out = np.empty((stops.size, stops.size))
    _distance_matrix(r, c, np.ascontiguousarray(grid.offset_distances_m(metric)), out)  # type: ignore[arg-type]
    return out


def _shorten(grid: FieldGrid, cost_model: CostModel, start: int, plots: list[int], launch: int) -> list[int]:
    """The same photos in a shorter order (2-opt, Or-opt), start fixed (and the way home)."""
    if len(plots) < 3:
        return plots
    has_end = bool(cost_model.return_to_launch)
    stops = np.asarray([start, *plots] + ([launch] if has_end else []), dtype=np.int64)
    dist = _stop_distances(grid, stops, cost_model.metric)
    path = polish_path(dist, list(range(len(stops))), fixed_end=has_end)
    inner = path[1: len(path) - (1 if has_end else 0)]
    return [int(stops[i]) for i in inner]
