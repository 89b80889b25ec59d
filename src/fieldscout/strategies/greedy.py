"""Greedy adaptive sampling (Peyrard et al. 2013) and its constrained variant.

``greedy``: observe next the unobserved plot of highest expected quality gain (Eq. 4), fly
straight there; the gain map is updated after every observation. ``greedy-constrained`` (the
paper's improved greedy): plots next to observed plots are excluded, as the planner's
neighbour coverage does. Both only pick plots that the remaining budget (with the return
reserve) still allows.

Keeping the gain map up to date is what a greedy mission spends its time on. With
``refresh="lazy"`` (the default) only the gains that could decide the step are recomputed
(*lazy greedy*, Minoux 1978): after a photo every stored gain is stale, and the stale value plus
a slack bounds the fresh one; the candidates are recomputed in descending order of that bound
until the best fresh gain is at least the largest bound left. Eq. 4 is not submodular: a photo
raises some gains around it (a surprise unsettles its neighbours), so bare stale values are no
bound (the exact per-step choice on only 25-30 % of the steps, CES 0.014-0.028 lower). The slack
is ``slack_factor`` times the change of the max-marginals in the plot's disk since its gain was
computed (photographed plots left out: they add nothing to any gain): measured over greedy
missions on M1 and M2, a gain rises by at most 1.3 times that sum, and by more than half of it on
0.1 % of the plot-steps. The default 0.1 trades exactness for speed (0.5: 98-99 % of steps
agree with the exact choice, 35-50 evaluations a step; 0.2: about 36; 0.1: about 25; counted
with the earlier window and tolerance below).

Each gain evaluation clamps the plot to each class and reruns BP in a window around it. By
default (``window="disk"``) the window reaches one plot beyond the disk, and BP stops when no
message moves by more than ``tol=1e-3``. The earlier defaults ran out to the model's influence
extent (11 x 17 plots for M2 instead of 11 x 11) and to ``tol=3e-4``, with slack 0.2. On 30
fields per model (paper cost model, 4500 m), the new defaults change CES by -0.0046 ± 0.0058 (M1
greedy), -0.0015 ± 0.0047 (M1 greedy-constrained), +0.0071 ± 0.0042 (M2 greedy) and -0.0008 ±
0.0053 (M2 greedy-constrained), all within two standard errors of no change. CPU per mission
falls from 1.03 / 0.78 / 2.50 / 1.81 s to 0.65 / 0.47 / 0.81 / 0.89 s: the campaign's greedy
missions had been 80 % of its time. ``"incremental"`` recomputes every plot within
reach of a max-marginal that moved by 1 % (:func:`~fieldscout.quality.update_expected_gain`, the
earlier behaviour), ``"full"`` the whole map every step (the exact reference).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..mrf.belief_propagation import Posterior
from ..quality import disk_window_half, expected_gain, gain_window_half, gains_at
from ..validation import check_integer, check_number
from .base import GainTracker, MissionView, StrategyBase

__all__ = ["REFRESH", "Greedy", "GreedyConstrained"]

#: How the gain map is kept up to date between steps.
REFRESH = ("lazy", "incremental", "full")

#: The window each clamped inference of Eq. 4 runs in (module docstring).
WINDOWS = ("disk", "influence")


class Greedy(StrategyBase):
    """Myopic: the single best plot by expected gain, every step.

    Parameters
    ----------
    radius_m : float
        Eq. 4's radius (12 m).
    refresh : {"lazy", "incremental", "full"}
        How the gains follow the photos (module docstring): lazy evaluation (default), the
        reach-based incremental update, or a full recomputation every step.
    batch : int
        Lazy refresh: stale candidates recomputed together (one compiled call).
    slack_factor : float
        Lazy refresh: the bound's slack per unit of max-marginal change in the disk (module
        docstring); a large value makes the lazy refresh the exact greedy.
    window : {"disk", "influence"}
        Where each clamped inference of Eq. 4 runs: one plot beyond the disk (default), or out
        to the model's influence extent (:func:`~fieldscout.quality.gain_window_half`; wider
        along the rows for M2), as the planner's gain map does.
    tol : float
        Convergence of each clamped inference (largest message change).

    Attributes
    ----------
    evaluations_ : int
        Plots whose gain was computed in the current mission (all classes of one plot = one).
    """

    name = "greedy"
    exclude_neighbours = False

    def __init__(self, radius_m: float = 12.0, refresh: str = "lazy", batch: int = 4, slack_factor: float = 0.1,
                 slack_over: str = "disk", window: str = "disk", tol: float = 1e-3):
        self.radius_m = check_number(radius_m, "radius_m", minimum=0.0)
        if window not in WINDOWS:
            raise InputError(f"unknown greedy window {window!r}; choose from {', '.join(WINDOWS)}")
        self.window = window
        self.tol = check_number(tol, "tol", minimum=0.0, include_minimum=False)
        self.slack_factor = check_number(slack_factor, "slack_factor", minimum=0.0)
        if slack_over not in ("window", "disk"):
            raise InputError(f"slack_over must be 'window' or 'disk', got {slack_over!r}")
        self.slack_over = slack_over
        if refresh not in REFRESH:
            raise InputError(f"unknown greedy refresh {refresh!r}; choose from {', '.join(REFRESH)}")
        self.refresh = refresh
        self.batch = check_integer(batch, "batch", minimum=1)

    def start(self, view: MissionView) -> None:
        disk = disk_window_half(view.grid, self.radius_m) if self.window == "disk" else None
        self.tracker_ = GainTracker(self.radius_m, window_half=disk, tol=self.tol)  # None: per model
        self.half_: tuple[int, int] = (0, 0)
        self.gains_: NDArray[np.float64] | None = None
        self.fresh_: NDArray[np.bool_] | None = None
        self.posterior_: Posterior | None = None
        self.slack_: NDArray[np.float64] = np.zeros(0)
        self.reach_: NDArray[np.int64] = np.zeros((0, 2), dtype=np.int64)
        self.evaluations_ = 0

    def outcome(self) -> dict[str, object]:
        return {"refresh": self.refresh, "window": self.window, "gain_evaluations": int(self.evaluations_)}

    def candidates(self, view: MissionView) -> NDArray[np.bool_]:
        """Plots this strategy may pick now (before looking at the gains)."""
        ok = view.affordable_mask() & ~view.observed_mask()
        observed = view.observed_mask()
        if self.exclude_neighbours and observed.any():
            ok &= ~view.grid.neighbour_mask(np.flatnonzero(observed))
        return ok

    def next_plots(self, view: MissionView) -> list[int]:
        if view.left_to_observe <= 0:
            return []
        ok = self.candidates(view)
        if self.refresh == "lazy":
            best = self._lazy_best(view.posterior, ok)
            return [] if best is None else [best]
        if self.refresh == "full":
            gains = self.tracker_.full(view.posterior)
            self.evaluations_ += int(np.isfinite(gains).sum())
        else:
            gains = self.tracker_.current(view.posterior)
        cand = np.flatnonzero(ok & np.isfinite(gains))
        if cand.size == 0:
            return []
        return [int(cand[np.argmax(gains[cand])])]

    def _lazy_best(self, post: Posterior, ok: NDArray[np.bool_]) -> int | None:
        """The best candidate by expected gain, recomputing stale gains only while one could win."""
        if self.gains_ is None or self.fresh_ is None or self.posterior_ is None \
                or self.posterior_.model is not post.model:
            # first step, or a re-estimated prior: every gain from scratch
            self.half_ = disk_window_half(post.grid, self.radius_m) if self.window == "disk" \
                else gain_window_half(post, self.radius_m)
            self.gains_ = expected_gain(post, self.radius_m, window_half=self.half_, tol=self.tol)
            self.fresh_ = np.isfinite(self.gains_)
            self.slack_ = np.zeros(post.grid.n_plots)
            self.reach_ = _reach(post, self.radius_m, self.slack_over)
            self.evaluations_ += int(self.fresh_.sum())
        elif post is not self.posterior_:
            # new evidence: a stored gain plus its slack bounds the fresh one (module docstring)
            moved = np.abs(post.max_marginals() - self.posterior_.max_marginals())
            # a photographed plot adds nothing to any gain any more: its own jump cannot raise one
            moved[post.observed_mask] = 0.0
            self.slack_ += self.slack_factor * _disk_sum(moved.reshape(post.grid.shape), self.reach_)
            self.fresh_[:] = False
            self.gains_[post.observed_mask] = np.nan
        self.posterior_ = post
        gains, fresh, slack = self.gains_, self.fresh_, self.slack_
        cand = np.flatnonzero(ok & np.isfinite(gains))
        if cand.size == 0:
            return None
        while True:
            vals = gains[cand]
            is_fresh = fresh[cand]
            if is_fresh.any():
                i = int(np.argmax(np.where(is_fresh, vals, -np.inf)))  # first maximum: lowest index
                best = vals[i]
            else:
                i, best = -1, -np.inf
            # a stale gain whose bound reaches the best fresh one could still win
            bound = vals + slack[cand]
            contenders = cand[~is_fresh & (bound >= best)]
            if contenders.size == 0:
                return int(cand[i])
            top = contenders[np.argsort(-(gains[contenders] + slack[contenders]), kind="stable")[: self.batch]]
            gains[top] = gains_at(post, top, self.radius_m, self.half_, self.tol)
            fresh[top] = True
            slack[top] = 0.0
            self.evaluations_ += int(top.size)


def _reach(post: Posterior, radius_m: float, over: str) -> NDArray[np.int64]:
    """Offsets of the plots whose change can move a plot's gain: its Eq. 4 disk, or the ellipse
    inscribed in the window its clamped inference runs in (:func:`~fieldscout.quality.gain_window_half`;
    longer along the rows for M2, whose influence reaches further there)."""
    if over == "disk":
        return post.grid.disk_offsets(radius_m)
    h_r, h_c = gain_window_half(post, radius_m)
    dr, dc = np.mgrid[-h_r : h_r + 1, -h_c : h_c + 1]
    inside = (dr / max(h_r, 1)) ** 2 + (dc / max(h_c, 1)) ** 2 <= 1 + 1e-9
    return np.stack([dr[inside], dc[inside]], axis=1).astype(np.int64)


def _disk_sum(values: NDArray[np.float64], offsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """For each plot, the sum of ``values`` (rows, cols) over the plots at ``offsets`` from it
    (zero beyond the field), flat (N,).

    The offsets form a shape symmetric in each row (a disk, an ellipse): each row offset
    contributes one band of columns, summed from prefix sums, so the work is one whole-array
    operation per row offset, not per offset.
    """
    rows, cols = values.shape
    if offsets.size == 0:
        return np.zeros(rows * cols)
    h_r = int(np.abs(offsets[:, 0]).max())
    h_c = int(np.abs(offsets[:, 1]).max())
    padded = np.zeros((rows + 2 * h_r, cols + 2 * h_c + 1))
    padded[h_r : h_r + rows, h_c + 1 : h_c + 1 + cols] = values
    prefix = np.cumsum(padded, axis=1)  # prefix[:, j] = sum of the padded columns before j
    out = np.zeros((rows, cols))
    col = np.arange(cols)
    for dr in range(-h_r, h_r + 1):
        w = int(np.abs(offsets[offsets[:, 0] == dr, 1]).max(initial=-1))
        if w < 0:
            continue
        band = prefix[h_r + dr : h_r + dr + rows]
        out += band[:, col + h_c + w + 1] - band[:, col + h_c - w]
    return out.ravel()


class GreedyConstrained(Greedy):
    """Greedy that skips the neighbours of observed plots."""

    name = "greedy-constrained"
    exclude_neighbours = True
