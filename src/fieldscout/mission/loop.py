"""The mission loop: the paper's Algorithm 1 (plan, execute, replan) around Algorithm 2 (execute
a plan photo by photo, and give it up when the photos depart from what was expected).

:func:`fly` is the whole loop. What the UAV has and knows is in :class:`MissionState`; what is
written, traced or shown along the way is done by observers (:mod:`fieldscout.mission.observers`)
and the journal's replay by wrappers around the vehicle and sensor
(:mod:`fieldscout.mission.replay`), so none of it is a branch here.
"""

from __future__ import annotations

import logging
import time
from types import TracebackType

import numpy as np
from numpy.typing import NDArray

from ..costs import CostModel, affordable
from ..errors import BudgetExceededError
from ..strategies import MissionView, Strategy
from .knowledge import MapKnowledge, describe_prior
from .observers import ObservationEvent, Observers, PlanEvent, PriorEvent
from .vehicle import PlanFollower, Sensor, Vehicle

__all__ = ["STOP_BUDGET", "STOP_LIMIT", "STOP_NOTHING_LEFT", "STOP_SENT_HOME", "MissionState", "camera_matrix",
           "fly"]

log = logging.getLogger(__name__)

STOP_LIMIT = "sampling limit reached"
STOP_BUDGET = "the budget allows no further observation"
STOP_NOTHING_LEFT = "the strategy has nothing left worth observing"
#: the vehicle's own check before a leg (its battery, or a real track longer than planned) sent it home
STOP_SENT_HOME = "the vehicle was sent home"


class DecisionClock:
    """CPU-side time spent deciding (planning, updating beliefs), not flying."""

    def __init__(self) -> None:
        self.pending = 0.0
        self.decisions: list[float] = []
        self._t0 = 0.0

    def __enter__(self) -> DecisionClock:
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.pending += time.perf_counter() - self._t0

    def lap(self) -> float:
        """Time decided since the last lap (one observation's worth, its plan included)."""
        t, self.pending = self.pending, 0.0
        self.decisions.append(t)
        return t


class MissionState:
    """The vehicle, the camera, the knowledge of the field and the limits of one mission."""

    def __init__(self, knowledge: MapKnowledge, vehicle: Vehicle, sensor: Sensor, cost_model: CostModel,
                 max_observations: int, rng: np.random.Generator):
        self.knowledge = knowledge
        self.vehicle = vehicle
        self.sensor = sensor
        self.cost_model = cost_model
        self.max_observations = max_observations
        self.rng = rng
        self.grid = knowledge.model.grid
        self.path: list[int] = []
        self.camera = camera_matrix(sensor, knowledge.n_classes)

    @property
    def at_limit(self) -> bool:
        return len(self.path) >= self.max_observations

    def view(self) -> MissionView:
        k = self.knowledge
        return MissionView(self.grid, k.model, k.posterior, self.vehicle.position, self.vehicle.launch,
                           self.vehicle.remaining_budget, self.cost_model, self.max_observations, self.rng,
                           tuple(self.path), self.camera, k.learner is not None)

    def can_observe(self, plot: int) -> bool:
        """Inside the field, not yet seen, and the leg, the photo and the way home still fit."""
        if not self.knowledge.model.mask[plot] or self.knowledge.is_observed(plot):
            return False
        v = self.vehicle
        return bool(affordable(self.cost_model, self.grid, v.position, plot, v.launch, v.remaining_budget))

    def any_affordable(self) -> bool:
        plots = np.flatnonzero(self.knowledge.model.mask & ~self.knowledge.posterior.observed_mask)
        v = self.vehicle
        return bool(affordable(self.cost_model, self.grid, v.position, plots, v.launch, v.remaining_budget).any())

    def follow(self, plan: list[int]) -> None:
        if isinstance(self.vehicle, PlanFollower):  # a real autopilot flies the plan whole
            self.vehicle.follow_plan([p for p in plan if not self.knowledge.is_observed(p)])

    def expect_replan(self) -> None:
        """Tell a vehicle that can hold (a real autopilot) that a re-plan is being computed."""
        hook = getattr(self.vehicle, "expect_replan", None)
        if hook is not None:
            hook()

    def photograph(self, plot: int) -> int:
        """Fly to ``plot``, hold for the photo and return the class the camera sees."""
        self.vehicle.fly_to(plot)
        self.vehicle.hover_for_observation()
        return int(self.sensor.observe(plot))

    def learn(self, seen_plot: int, seen: int) -> None:
        self.knowledge.observe(seen_plot, seen, self.sensor.likelihood(seen))
        self.path.append(seen_plot)

    def event(self, plot: int, seen: int, expected: int, compute_s: float, replans: int,
              plan_index: int) -> ObservationEvent:
        v = self.vehicle
        return ObservationEvent(len(self.path) - 1, plot, seen, expected, v.distance_m, v.energy_j,
                                v.remaining_budget, replans, compute_s, self.knowledge.posterior, plan_index)


def camera_matrix(sensor: Sensor, n_classes: int) -> NDArray[np.float64] | None:
    """``P(report y | true k)`` as rows y, from the sensor's likelihoods; ``None`` if exact."""
    rows = [sensor.likelihood(y) for y in range(n_classes)]
    if all(r is None for r in rows):
        return None
    return np.stack([np.eye(n_classes)[y] if r is None else np.asarray(r, dtype=np.float64)
                     for y, r in enumerate(rows)])


def fly(strategy: Strategy, state: MissionState, observers: Observers, clock: DecisionClock) -> str:
    """Fly the mission to its end (Algorithms 1-2); return why it stopped."""
    strategy.start(state.view())
    plans = 0
    knowledge = state.knowledge
    sent_home = None
    while not state.at_limit and sent_home is None:
        with clock:                                        # Algorithm 1: plan from what is known
            plan = strategy.next_plots(state.view())
        if not plan:
            break                                          # no plan: the mission is over
        prior = describe_prior(knowledge.model) if knowledge.learner is not None else None
        observers.on_plan(PlanEvent(plans, len(state.path), tuple(plan), prior, clock.pending))
        state.follow(plan)
        flown = False
        for plot in plan:                                  # Algorithm 2: execute the plan
            if state.at_limit:
                break
            if not state.can_observe(plot):
                continue                                   # seen meanwhile, or no longer affordable
            expected = state.knowledge.expected_class(plot)
            try:
                seen = state.photograph(plot)
            except BudgetExceededError as exc:             # it is on its way home: map what was seen
                sent_home = str(exc)
                break
            with clock:
                state.learn(plot, seen)
                relearnt = knowledge.relearn()             # the field's own frequencies and coupling
                replan = strategy.observed(state.view(), plot, seen, expected)
            observers.on_observation(state.event(plot, seen, expected, clock.lap(), strategy.replans, plans))
            if relearnt is not None:
                observers.on_prior(PriorEvent(len(state.path), relearnt))
            flown = True
            if replan:
                log.info("replan after %d photos (%s)", len(state.path), strategy.name)
                state.expect_replan()
                break                                      # the photos departed from the plan
        plans += 1
        if not flown:
            break
    final = knowledge.relearn(force=True) if knowledge.learner is not None and knowledge.learner_behind() else None
    if final is not None:                                  # the map from every photo's evidence
        observers.on_prior(PriorEvent(len(state.path), final, final=True))
    if knowledge.learner is not None:
        knowledge.land()                                   # averaged over the couplings it may have
    if sent_home is not None:
        reason = f"{STOP_SENT_HOME}: {sent_home}"
    elif state.at_limit:
        reason = STOP_LIMIT
    elif not state.any_affordable():
        reason = STOP_BUDGET
    else:
        reason = STOP_NOTHING_LEFT
    observers.on_stop(reason)
    return reason
