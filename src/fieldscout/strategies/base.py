"""What every strategy sees (:class:`MissionView`) and answers (:class:`Strategy`).

A strategy is configured once (its constructor takes only settings) and flies any number of
missions: :meth:`Strategy.start` is called at the beginning of each one and creates that
mission's state, in attributes named with a trailing underscore (scikit-learn style).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..costs import CostModel, affordable
from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior
from ..mrf.model import PairwiseMRF
from ..planning import NavigationTask
from ..quality import DEFAULT_GAIN_RADIUS_M, expected_gain, update_expected_gain

__all__ = ["GainTracker", "MissionView", "Strategy", "StrategyBase"]


@dataclass(frozen=True, eq=False)
class MissionView:
    """The mission as a strategy sees it at one decision (a snapshot; the mission makes a new one
    for each call).

    Attributes
    ----------
    grid : FieldGrid
    model : PairwiseMRF
        The prior the beliefs come from (re-estimated in flight when the mission learns).
    posterior : Posterior
        Beliefs given every observation so far.
    position, launch : int
        The UAV's plot now, and its launch plot.
    remaining_budget : float
        In the cost model's unit, as the vehicle reports it (return reserve not deducted).
    cost_model : CostModel
    max_observations : int
        The sampling limit.
    rng : numpy.random.Generator
        The mission's generator, for randomised strategies (the same object all mission long).
    observations : tuple of int
        Plots observed so far, in order.
    camera : ndarray (K, K) or None
        ``camera[y, k] = P(the camera reports y | true class k)``; ``None`` for an exact camera.
    learning : bool
        Whether the mission re-estimates its prior from the photos (the prior at take-off is then
        a guess, not knowledge).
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
    observations: tuple[int, ...] = ()
    camera: NDArray[np.float64] | None = None
    learning: bool = False

    @property
    def n_observed(self) -> int:
        return len(self.observations)

    @property
    def left_to_observe(self) -> int:
        return self.max_observations - len(self.observations)

    def observed_mask(self) -> NDArray[np.bool_]:
        return self.posterior.observed_mask

    def affordable_mask(self) -> NDArray[np.bool_]:
        """Plots inside the field that can be flown to and photographed now with the way home
        kept (:func:`fieldscout.costs.affordable`)."""
        plots = np.arange(self.grid.n_plots)
        ok = affordable(self.cost_model, self.grid, self.position, plots, self.launch, self.remaining_budget)
        return ok & self.model.mask

    def navigation_task(self, goals: list[int], values: list[float] | None = None,
                        coverage: str = "neighbours") -> NavigationTask:
        """The planning task of visiting ``goals`` from here under the remaining budget, with the
        return leg when the cost model keeps it: the same rule as :meth:`affordable_mask`."""
        cm = self.cost_model
        return NavigationTask(
            grid=self.grid, start=self.position, goals=goals, values=values, coverage=coverage,  # type: ignore[arg-type]
            metric=cm.metric, cost_per_m=cm.planning_cost_per_m_for(self.grid),
            observe_cost=cm.planning_observe_cost, budget=max(self.remaining_budget, 0.0),
            budget_per_m=cm.budget_per_m, budget_per_observation=cm.budget_per_observation,
            return_to=self.launch if cm.return_to_launch else None,
        )


@runtime_checkable
class Strategy(Protocol):
    """Decides which plots to observe next, and in which order.

    The mission calls :meth:`start` once, then :meth:`next_plots` for a plan, flies it
    observation by observation, and calls :meth:`observed` after each; when that returns
    ``True`` the rest of the plan is dropped and :meth:`next_plots` is asked again. An empty
    plan ends the mission.
    """

    name: str

    def start(self, view: MissionView) -> None:
        """Forget any earlier mission and create this one's state."""
        ...

    def next_plots(self, view: MissionView) -> list[int]:
        """The plots to observe next, in flight order; ``[]`` when nothing is worth it."""
        ...

    def observed(self, view: MissionView, plot: int, observed: int, expected: int) -> bool:
        """Take note of an observation (``expected``: the MPM class before it); ``True`` = replan."""
        ...

    @property
    def replans(self) -> int:
        """Replanning episodes so far in this mission (plans after the first)."""
        ...

    def outcome(self) -> dict[str, Any]:
        """What the strategy decided that a user should see in ``summary.json`` (JSON-able)."""
        ...


class StrategyBase:
    """Defaults for strategies that neither replan nor report anything."""

    name = "base"

    def start(self, view: MissionView) -> None:
        pass

    def observed(self, view: MissionView, plot: int, observed: int, expected: int) -> bool:
        return False

    @property
    def replans(self) -> int:
        return 0

    def outcome(self) -> dict[str, Any]:
        return {}


class GainTracker:
    """The expected-gain map (Eq. 4), recomputed in full or updated where evidence moved it."""

    def __init__(self, radius_m: float = DEFAULT_GAIN_RADIUS_M, **options: Any):
        self.radius_m = radius_m
        self.options = options  # for expected_gain: window_half, tol
        self.gains: NDArray[np.float64] | None = None
        self._posterior: Posterior | None = None
        self.computations = 0

    def full(self, posterior: Posterior) -> NDArray[np.float64]:
        self.gains = expected_gain(posterior, self.radius_m, **self.options)
        self._posterior = posterior
        self.computations += 1
        return self.gains

    def is_for_model(self, model: PairwiseMRF) -> bool:
        """Whether the map was computed under this prior."""
        return self._posterior is not None and self._posterior.model is model

    def is_for(self, posterior: Posterior) -> bool:
        """Whether the map was computed (or updated) for exactly this posterior."""
        return self._posterior is posterior

    def current(self, posterior: Posterior) -> NDArray[np.float64]:
        """Gains for ``posterior``: a full map the first time (or when the model changed, as
        when the mission re-estimates its prior), an incremental update after."""
        if self.gains is None or self._posterior is None or self._posterior.model is not posterior.model:
            return self.full(posterior)
        if posterior is not self._posterior:
            self.gains = update_expected_gain(self.gains, self._posterior, posterior, self.radius_m, **self.options)
            self._posterior = posterior
        return self.gains

