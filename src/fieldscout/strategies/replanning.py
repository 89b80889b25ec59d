"""The paper's strategy: plan a route through the n best plots, fly it, replan on surprise.

Algorithm 1 (``ReplanningLoop``): goals <- the n plots of highest expected quality gain (Eq. 4),
excluding observed plots and their neighbours; plan the route under the remaining budget
(neighbour coverage: observing a plot also covers its neighbours); execute; repeat until no plan.

Algorithm 2 (``Execute``): after each observation the posterior is updated; the deviation
``|observed class - expected class|`` (expected: the MPM class just before observing) is
accumulated, and when it exceeds the threshold the plan is abandoned and the gains are
recomputed from everything observed so far.

The threshold. The paper writes it as ``0.6 * N`` with N "the total number of plots in the
field", but with N = 425 that is 255 class-steps of error, more than a whole 50 % sampling run
accumulates, while its tables report a replan every ~21 observations. We read N as the plan's
number of goals n: the threshold is ``threshold_per_goal * n`` = 0.6 x 21 = 12.6, a mean surprise
of 0.6 class per observed goal. ``threshold`` overrides it with an absolute number. The paper
also refreshes the gains only when the threshold is crossed; after a plan completes without
that, the next goals come from the same (stale) gain map, as here (``refresh_gains="on_replan"``;
``"always"`` recomputes them for every plan).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..planning import PLANNERS
from ..planning import plan as plan_route
from ..validation import check_integer, check_number
from .base import GainTracker, MissionView, StrategyBase

__all__ = ["Replanning"]


class Replanning(StrategyBase):
    """The paper's replanning strategy (Algorithms 1-2).

    Parameters
    ----------
    n_goals : int, optional
        Goals per plan; default 5 % of the field (the paper's 21 of 425).
    threshold_per_goal : float
        Replan when the accumulated deviation exceeds this times the plan's goal count.
    threshold : float, optional
        An absolute threshold instead.
    radius_m : float
        Eq. 4's radius (12 m).
    planner : str
        Route planner (``"auto"``, or the paper's ``"siw"``).
    refresh_gains : {"on_replan", "always"}
    relax_when_exhausted : bool
        Once every unobserved plot is next to an observed one (at ~35 % sampling on the
        paper's fields), go on planning over those plots, each covering only itself, while the
        budget and the sampling limit allow; the paper's runs went on to 45 %. ``False`` stops
        there instead.
    """

    name = "replanning"

    def __init__(self, n_goals: int | None = None, threshold_per_goal: float = 0.6,
                 threshold: float | None = None, radius_m: float = 12.0, planner: str = "auto",
                 refresh_gains: str = "on_replan", relax_when_exhausted: bool = True):
        if n_goals is not None:
            n_goals = check_integer(n_goals, "n_goals", minimum=1)
        self.n_goals = n_goals
        self.threshold_per_goal = check_number(threshold_per_goal, "threshold_per_goal", minimum=0.0)
        self.threshold = None if threshold is None else check_number(threshold, "threshold", minimum=0.0)
        self.radius_m = check_number(radius_m, "radius_m", minimum=0.0)
        if planner not in ("auto", *PLANNERS):
            raise InputError(f"unknown planner {planner!r}; choose from auto, {', '.join(sorted(PLANNERS))}")
        self.planner = planner
        if refresh_gains not in ("on_replan", "always"):
            raise InputError(f"refresh_gains must be 'on_replan' or 'always', got {refresh_gains!r}")
        self.refresh_gains = refresh_gains
        self.relax_when_exhausted = bool(relax_when_exhausted)

    def start(self, view: MissionView) -> None:
        self.tracker_ = GainTracker(self.radius_m)
        self.relaxed_ = False
        self.episodes_ = 0
        self.deviation_ = 0.0
        self.plan_threshold_ = np.inf
        self.stale_ = True

    @property
    def replans(self) -> int:
        return max(getattr(self, "episodes_", 0) - 1, 0)

    def outcome(self) -> dict[str, object]:
        return {"relaxed_neighbour_rule": getattr(self, "relaxed_", False)}

    def _goals(self, view: MissionView, gains: np.ndarray) -> tuple[list[int], list[float]]:
        n = self.n_goals or max(1, round(0.05 * int(view.model.mask.sum())))
        n = min(n, view.left_to_observe)
        observed = view.observed_mask()
        # the map may be stale: plots observed since it was computed still carry a gain there
        ok = np.isfinite(gains) & (gains > 1e-9) & view.affordable_mask() & ~observed
        if observed.any() and not self.relaxed_:
            apart = ok & ~view.grid.neighbour_mask(np.flatnonzero(observed))
            if apart.any() or not self.relax_when_exhausted:
                ok = apart
            else:
                self.relaxed_ = True  # from now on plots next to observed ones are goals too
        cand = np.flatnonzero(ok)
        if cand.size == 0 or n <= 0:
            return [], []
        best = cand[np.lexsort((cand, -gains[cand]))][:n]  # highest gain first, ties by index
        return best.tolist(), gains[best].tolist()

    def next_plots(self, view: MissionView) -> list[int]:
        if view.left_to_observe <= 0:
            return []
        # a re-estimated prior makes every gain stale
        relearnt = self.tracker_.gains is not None and not self.tracker_.is_for_model(view.model)
        if self.stale_ or self.refresh_gains == "always" or relearnt:
            gains = self.tracker_.full(view.posterior)
            self.stale_ = False
        else:
            assert self.tracker_.gains is not None  # stale_ until the first full map
            gains = self.tracker_.gains
        goals, values = self._goals(view, gains)
        if not goals and self.tracker_.computations and not self.tracker_.is_for(view.posterior):
            gains = self.tracker_.full(view.posterior)  # the stale map ran dry: look again
            goals, values = self._goals(view, gains)
        if not goals:
            return []
        # neighbour coverage could "cover" a goal from an observed plot once plots touch
        task = view.navigation_task(goals, values, coverage="self" if self.relaxed_ else "neighbours")
        route = plan_route(task, self.planner)
        if route.is_empty:
            return []
        self.episodes_ += 1
        self.deviation_ = 0.0
        self.plan_threshold_ = (self.threshold if self.threshold is not None
                                else self.threshold_per_goal * len(goals))
        return list(route.observations)

    def observed(self, view: MissionView, plot: int, observed: int, expected: int) -> bool:
        self.deviation_ += abs(int(observed) - int(expected))
        if self.deviation_ > self.plan_threshold_:
            self.stale_ = True
            return True
        return False
