"""Resuming a mission: the journal answers for the vehicle and the camera, then hands over.

A resumed mission runs the same decisions from the start. :class:`Replay` wraps the real vehicle
and sensor (Gymnasium-wrapper style): while journaled observations remain, a flight "to" a plot
checks that the mission chose the journaled plot, the accounts take what the vehicle really spent
(a real one measures it), and the camera "sees" the journaled class; after the last one, the real
vehicle takes over from there (and a plan-following autopilot is handed the rest of the plan).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import JournalMismatchError
from .vehicle import PlanFollower, Sensor, Vehicle

__all__ = ["Replay", "ReplaySensor", "ReplayVehicle"]


class Replay:
    """The journaled observations of an interrupted mission and how far the replay has come."""

    def __init__(self, observations: Sequence[dict[str, Any]]):
        self.records = list(observations)
        self.cursor = 0

    @property
    def active(self) -> bool:
        return self.cursor < len(self.records)

    @property
    def finished(self) -> bool:
        return not self.active

    def current(self, plot: int) -> dict[str, Any]:
        rec = self.records[self.cursor]
        if rec["plot"] != plot:
            raise JournalMismatchError(
                f"journal step {self.cursor} observed plot {rec['plot']} but this mission chooses {plot}: "
                "it is not the journal of this mission")
        return rec

    def wrap(self, vehicle: Vehicle, sensor: Sensor) -> tuple[ReplayVehicle, ReplaySensor]:
        rv = ReplayVehicle(vehicle, self)
        return rv, ReplaySensor(sensor, self, rv)


class ReplayVehicle:
    """A :class:`~fieldscout.mission.vehicle.Vehicle` that replays the journal, then is ``inner``."""

    def __init__(self, inner: Vehicle, replay: Replay):
        self.inner = inner
        self.replay = replay
        self._position = inner.position
        self._distance = inner.distance_m
        self._energy = inner.energy_j
        self._observations = 0
        self._plan: list[int] = []
        self._cost_model = getattr(inner, "cost_model", None)

    # --- accounts: the journal's while replaying, the vehicle's after
    @property
    def position(self) -> int:
        return self._position if self.replay.active else self.inner.position

    @property
    def launch(self) -> int:
        return self.inner.launch

    @property
    def distance_m(self) -> float:
        return self._distance if self.replay.active else self.inner.distance_m

    @property
    def energy_j(self) -> float:
        return self._energy if self.replay.active else self.inner.energy_j

    @property
    def remaining_budget(self) -> float:
        if not self.replay.active:
            return self.inner.remaining_budget
        cm = self._cost_model
        budget = getattr(self.inner, "budget", None)
        if cm is None or budget is None:  # a vehicle without public accounts: restore it as we go
            self.inner.restore(self._position, self._distance, self._energy, self._observations)
            return self.inner.remaining_budget
        return float(budget - cm.budget_use(self._distance, self._observations))

    def fly_to(self, plot: int) -> tuple[float, float]:
        if not self.replay.active:
            return self.inner.fly_to(plot)
        rec = self.replay.current(plot)
        metres = float(rec["distance_m"]) - self._distance
        self._position = int(plot)
        self._distance = float(rec["distance_m"])
        return metres, 0.0

    def hover_for_observation(self) -> float:
        if not self.replay.active:
            return self.inner.hover_for_observation()
        rec = self.replay.records[self.replay.cursor]
        joules = float(rec["energy_j"]) - self._energy
        self._energy = float(rec["energy_j"])
        self._observations += 1
        return joules

    def restore(self, position: int, distance_m: float, energy_j: float, observations: int) -> None:
        self.inner.restore(position, distance_m, energy_j, observations)

    def follow_plan(self, plots: Sequence[int]) -> None:
        if self.replay.active:
            self._plan = list(plots)  # handed over with the rest of the plan when the replay ends
        elif isinstance(self.inner, PlanFollower):
            self.inner.follow_plan(plots)

    def expect_replan(self) -> None:
        hook = getattr(self.inner, "expect_replan", None)
        if not self.replay.active and hook is not None:
            hook()

    def hand_over(self) -> None:
        """The last journaled observation is done: the real vehicle takes the accounts (and the
        rest of the current plan) from here."""
        self.inner.restore(self._position, self._distance, self._energy, self._observations)
        if isinstance(self.inner, PlanFollower) and self._position in self._plan:
            rest = self._plan[self._plan.index(self._position) + 1:]
            if rest:
                self.inner.follow_plan(rest)

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()


class ReplaySensor:
    """A :class:`~fieldscout.mission.vehicle.Sensor` that sees the journaled classes, then is ``inner``."""

    def __init__(self, inner: Sensor, replay: Replay, vehicle: ReplayVehicle):
        self.inner = inner
        self.replay = replay
        self.vehicle = vehicle

    def observe(self, plot: int) -> int:
        if not self.replay.active:
            return self.inner.observe(plot)
        seen = int(self.replay.current(plot)["observed"])
        self.replay.cursor += 1
        if self.replay.finished:
            self.vehicle.hand_over()
        return seen

    def likelihood(self, observed: int) -> NDArray[np.float64] | None:
        return self.inner.likelihood(observed)
