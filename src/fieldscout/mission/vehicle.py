"""The UAV and its camera as two small protocols, and the simulator that stands in for both.

A mission talks to any vehicle and sensor through :class:`Vehicle` and :class:`Sensor`; the
simulator (:class:`SimulatedUAV`, :class:`TruthSensor`, :class:`NoisySensor`) is the reference
implementation, and :func:`check_vehicle` is the conformance test any real vehicle must pass.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FieldscoutError, InputError
from ..grid import FieldGrid
from .costs import CostModel

__all__ = ["BudgetExceededError", "NoisySensor", "Sensor", "SimulatedUAV", "TruthSensor", "Vehicle",
           "VehicleAccounts", "check_vehicle"]


class BudgetExceededError(FieldscoutError):
    """A vehicle was asked to fly or observe beyond its budget (with its return reserve)."""


@runtime_checkable
class Vehicle(Protocol):
    """A UAV that flies to plots.

    Positions are plot indices of the mission's :class:`~fieldscout.grid.FieldGrid`; distances
    are metres along the flown path; energy is joules; the budget is in the cost model's unit.
    """

    @property
    def position(self) -> int:
        """The plot the UAV is over now."""
        ...

    @property
    def launch(self) -> int:
        """The plot it took off from (and returns to)."""
        ...

    @property
    def distance_m(self) -> float:
        """Metres flown so far."""
        ...

    @property
    def energy_j(self) -> float:
        """Joules spent so far (flight and observations)."""
        ...

    @property
    def remaining_budget(self) -> float:
        """Budget left, in the cost model's unit (return reserve not deducted)."""
        ...

    def fly_to(self, plot: int) -> tuple[float, float]:
        """Fly to ``plot``; return ``(metres, joules)`` of the leg.

        Raises :class:`BudgetExceededError` if the leg would overdraw the budget.
        """
        ...

    def hover_for_observation(self) -> float:
        """Hold position for one observation; return its joules (and charge the budget)."""
        ...

    def restore(self, position: int, distance_m: float, energy_j: float, observations: int) -> None:
        """Take over the state of an interrupted mission (resume), without flying."""
        ...


@runtime_checkable
class Sensor(Protocol):
    """A camera and classifier that tell the abundance class (0..K-1) of the plot below."""

    def observe(self, plot: int) -> int:
        """The class seen at ``plot``."""
        ...

    def likelihood(self, observed: int) -> NDArray[np.float64] | None:
        """``P(observed | true class k)`` for each k, or ``None`` for an exact sensor."""
        ...


class VehicleAccounts:
    """The bookkeeping every vehicle shares: where it is, what it has spent, what is left."""

    def __init__(self, cost_model: CostModel, budget: float, launch: int):
        if budget != budget or budget < 0:
            raise InputError(f"budget must be a non-negative number, got {budget!r}")
        self.cost_model = cost_model
        self.budget = float(budget)
        self._launch = int(launch)
        self._position = self._launch
        self._distance = 0.0
        self._energy = 0.0
        self._observations = 0

    @property
    def position(self) -> int:
        return self._position

    @property
    def launch(self) -> int:
        return self._launch

    @property
    def distance_m(self) -> float:
        return self._distance

    @property
    def energy_j(self) -> float:
        return self._energy

    @property
    def observations(self) -> int:
        return self._observations

    @property
    def remaining_budget(self) -> float:
        return self.budget - self.cost_model.budget_use(self._distance, self._observations)

    def restore(self, position: int, distance_m: float, energy_j: float, observations: int) -> None:
        self._position = int(position)
        self._distance = float(distance_m)
        self._energy = float(energy_j)
        self._observations = int(observations)

    def _charge_observation(self) -> float:
        self._observations += 1
        joules = self.cost_model.energy_per_observation_j
        self._energy += joules
        return joules


class SimulatedUAV(VehicleAccounts):
    """A simulated UAV: moves instantly and keeps exact accounts under a cost model."""

    def __init__(self, grid: FieldGrid, cost_model: CostModel, budget: float, launch: int):
        super().__init__(cost_model, budget, int(grid.check_plots(launch, "launch plot")))
        self.grid = grid

    def leg_m(self, a: int, b: int) -> float:
        return float(self.grid.distance_m(a, b, self.cost_model.metric))

    def fly_to(self, plot: int) -> tuple[float, float]:
        plot = int(self.grid.check_plots(plot, "destination plot"))
        metres = self.leg_m(self._position, plot)
        if self.cost_model.budget_per_m * metres > self.remaining_budget + 1e-9:
            raise BudgetExceededError(f"flying {metres:.1f} m to plot {plot} exceeds the remaining budget")
        joules = self.cost_model.energy_per_m_j * metres
        self._position = plot
        self._distance += metres
        self._energy += joules
        return metres, joules

    def hover_for_observation(self) -> float:
        if self.cost_model.budget_per_observation > self.remaining_budget + 1e-9:
            raise BudgetExceededError("an observation exceeds the remaining budget")
        return self._charge_observation()


class TruthSensor:
    """A perfect camera over a known truth map (the paper's semantic camera)."""

    def __init__(self, truth: ArrayLike):
        self.truth = np.asarray(truth).ravel().astype(np.int64)

    def observe(self, plot: int) -> int:
        return int(self.truth[int(plot)])

    def likelihood(self, observed: int) -> None:
        return None


class NoisySensor:
    """A camera whose classifier errs: the seen class is drawn from ``confusion[true class]``.

    ``confusion[k, j] = P(see j | true k)``, rows summing to 1. Draws are keyed on
    ``(seed, plot, visit)`` so that they do not depend on the order of the flight: a resumed
    mission sees what the interrupted one would have seen.
    """

    def __init__(self, truth: ArrayLike, confusion: ArrayLike, seed: int = 0):
        self.truth = np.asarray(truth).ravel().astype(np.int64)
        c = np.asarray(confusion, dtype=np.float64)
        k = c.shape[0] if c.ndim == 2 else -1
        if c.ndim != 2 or c.shape != (k, k) or np.any(c < 0) or not np.allclose(c.sum(axis=1), 1.0):
            raise InputError("confusion must be a K x K matrix of probabilities with rows summing to 1")
        if self.truth.size and self.truth.max() >= k:
            raise InputError(f"truth has class {self.truth.max()} but the confusion matrix only {k} classes")
        self.confusion = c
        self.seed = int(seed)
        self._visits: dict[int, int] = {}

    @classmethod
    def symmetric(cls, truth: ArrayLike, n_classes: int, error_rate: float, seed: int = 0) -> NoisySensor:
        """Right with probability ``1 - error_rate``, else an adjacent class (errors between
        neighbouring abundance classes are what a classifier makes)."""
        if not 0 <= error_rate < 1:
            raise InputError(f"error rate must lie in [0, 1), got {error_rate!r}")
        c = np.eye(n_classes) * (1 - error_rate)
        for k in range(n_classes):
            nb = [j for j in (k - 1, k + 1) if 0 <= j < n_classes]
            for j in nb:
                c[k, j] += error_rate / len(nb)
        return cls(truth, c, seed)

    def observe(self, plot: int) -> int:
        plot = int(plot)
        visit = self._visits.get(plot, 0)
        self._visits[plot] = visit + 1
        rng = np.random.default_rng([self.seed, plot, visit])
        return int(rng.choice(self.confusion.shape[1], p=self.confusion[self.truth[plot]]))

    def likelihood(self, observed: int) -> NDArray[np.float64]:
        return self.confusion[:, int(observed)].copy()


def check_vehicle(vehicle: Vehicle, grid: FieldGrid) -> None:
    """Conformance of a :class:`Vehicle`: raises ``AssertionError`` naming the first fault.

    Flies one adjacent step and back, observing once, and checks the accounts.
    """
    assert isinstance(vehicle, Vehicle), "does not implement the Vehicle protocol"
    start = vehicle.position
    assert 0 <= start < grid.n_plots, f"position {start} outside the grid"
    before_d, before_e, before_b = vehicle.distance_m, vehicle.energy_j, vehicle.remaining_budget
    nb = int(grid.neighbours(start)[0])
    metres, joules = vehicle.fly_to(nb)
    assert vehicle.position == nb, "fly_to did not move the vehicle"
    assert abs(metres - grid.plot_size_m) < 1e-6 * grid.plot_size_m + 0.5, f"adjacent leg measured {metres} m"
    assert joules >= 0 and vehicle.energy_j >= before_e, "energy must not decrease"
    assert abs(vehicle.distance_m - before_d - metres) < 1e-6 + 0.5, "distance_m does not add up"
    e = vehicle.hover_for_observation()
    assert e >= 0, "observation energy must be >= 0"
    vehicle.fly_to(start)
    assert vehicle.position == start
    assert vehicle.remaining_budget <= before_b + 1e-9, "remaining budget grew while flying"
