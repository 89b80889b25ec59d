"""Greedy adaptive sampling (Peyrard et al. 2013) and its constrained variant.

``greedy``: observe next the unobserved plot of highest expected quality gain (Eq. 4), fly
straight there; the gain map is updated after every observation. ``greedy-constrained`` (the
paper's improved greedy): plots next to observed plots are excluded, as the planner's
neighbour coverage does. Both only pick plots that the remaining budget (with the return
reserve) still allows.
"""

from __future__ import annotations

import numpy as np

from ..validation import check_number
from .base import GainTracker, MissionView, StrategyBase

__all__ = ["Greedy", "GreedyConstrained"]


class Greedy(StrategyBase):
    """Myopic: the single best plot by expected gain, every step.

    Parameters
    ----------
    radius_m : float
        Eq. 4's radius (12 m).
    """

    name = "greedy"
    exclude_neighbours = False

    def __init__(self, radius_m: float = 12.0):
        self.radius_m = check_number(radius_m, "radius_m", minimum=0.0)

    def start(self, view: MissionView) -> None:
        self.tracker_ = GainTracker(self.radius_m)

    def next_plots(self, view: MissionView) -> list[int]:
        if view.left_to_observe <= 0:
            return []
        gains = self.tracker_.current(view.posterior)
        ok = np.isfinite(gains) & view.affordable_mask()
        observed = view.observed_mask()
        if self.exclude_neighbours and observed.any():
            ok &= ~view.grid.neighbour_mask(np.flatnonzero(observed))
        cand = np.flatnonzero(ok)
        if cand.size == 0:
            return []
        return [int(cand[np.argmax(gains[cand])])]


class GreedyConstrained(Greedy):
    """Greedy that skips the neighbours of observed plots."""

    name = "greedy-constrained"
    exclude_neighbours = True
