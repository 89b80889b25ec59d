"""What every strategy sees (:class:`MissionView`) and answers (:class:`Strategy`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..grid import FieldGrid
from ..mission.costs import CostModel
from ..mrf.belief_propagation import Posterior
from ..mrf.model import PairwiseMRF
from ..planning import NavigationTask
from ..quality import DEFAULT_GAIN_RADIUS_M, expected_gain, update_expected_gain

__all__ = ["GainTracker", "MissionView", "Strategy"]


@dataclass
class MissionView:
    """The mission state a strategy decides from (read it, do not change it).

    Attributes
    ----------
    grid, model : the field and its prior
    posterior : Posterior
        Beliefs given every observation so far.
    position, launch : int
        The UAV's plot now, and its launch plot.
    remaining_budget : float
        In the cost model's unit (return reserve not deducted).
    cost_model : CostModel
    max_observations : int
        The sampling limit.
    rng : numpy.random.Generator
        The mission's generator, for randomised strategies.
    """

    grid: FieldGrid
    model: PairwiseMRF
    posterior: Posterior
    position: int
    launch: int
    remaining_budget: float
    cost_model: CostModel
    max_observations: int
    rng: np.random.Generator
    observations: list[int] = field(default_factory=list)

    @property
    def n_observed(self) -> int:
        return len(self.observations)

    @property
    def left_to_observe(self) -> int:
        return self.max_observations - len(self.observations)

    def observed_mask(self) -> NDArray[np.bool_]:
        return self.posterior.observed_mask

    def affordable_mask(self) -> NDArray[np.bool_]:
        """Plots that can be flown to and observed now with the return reserve kept."""
        g, cm = self.grid, self.cost_model
        plots = np.arange(g.n_plots)
        leg = g.distance_m(self.position, plots, cm.metric)
        need = cm.budget_per_m * leg + cm.budget_per_observation
        if cm.return_to_launch:
            need = need + cm.budget_per_m * g.distance_m(plots, self.launch, cm.metric)
        return (need <= self.remaining_budget + 1e-9) & self.model.mask

    def navigation_task(self, goals: list[int], values: list[float] | None = None,
                        coverage: str = "neighbours") -> NavigationTask:
        """The planning task of visiting ``goals`` from here under the remaining budget."""
        cm = self.cost_model
        return NavigationTask(
            grid=self.grid, start=self.position, goals=goals, values=values, coverage=coverage,
            metric=cm.metric, cost_per_m=cm.planning_cost_per_m_for(self.grid),
            observe_cost=cm.planning_observe_cost, budget=max(self.remaining_budget, 0.0),
            budget_per_m=cm.budget_per_m, budget_per_observation=cm.budget_per_observation,
            return_to=self.launch if cm.return_to_launch else None,
        )


@runtime_checkable
class Strategy(Protocol):
    """Decides which plots to observe next, and in which order.

    The mission calls :meth:`next_plots` for a plan, flies it observation by observation, and
    calls :meth:`observed` after each; when that returns ``True`` the rest of the plan is
    dropped and :meth:`next_plots` is asked again. An empty plan ends the mission.
    """

    name: str

    def next_plots(self, view: MissionView) -> list[int]:
        """The plots to observe next, in flight order; ``[]`` when nothing is worth it."""
        ...

    def observed(self, view: MissionView, plot: int, observed: int, expected: int) -> bool:
        """Take note of an observation (``expected``: the MPM class before it); ``True`` = replan."""
        ...

    @property
    def replans(self) -> int:
        """Replanning episodes so far (plans after the first)."""
        ...


class GainTracker:
    """The expected-gain map (Eq. 4), recomputed in full or updated where evidence moved it."""

    def __init__(self, radius_m: float = DEFAULT_GAIN_RADIUS_M):
        self.radius_m = radius_m
        self.gains: NDArray[np.float64] | None = None
        self._posterior: Posterior | None = None
        self.computations = 0

    def full(self, posterior: Posterior) -> NDArray[np.float64]:
        self.gains = expected_gain(posterior, self.radius_m)
        self._posterior = posterior
        self.computations += 1
        return self.gains

    def is_for(self, posterior: Posterior) -> bool:
        """Whether the map was computed (or updated) for exactly this posterior."""
        return self._posterior is posterior

    def current(self, posterior: Posterior) -> NDArray[np.float64]:
        """Gains for ``posterior``: a full map the first time, an incremental update after."""
        if self.gains is None or self._posterior is None:
            return self.full(posterior)
        if posterior is not self._posterior:
            self.gains = update_expected_gain(self.gains, self._posterior, posterior, self.radius_m)
            self._posterior = posterior
        return self.gains
