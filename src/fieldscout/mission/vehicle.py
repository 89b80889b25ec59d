"""The UAV and its camera as small protocols, and the simulator that stands in for both.

A mission talks to any vehicle and sensor through :class:`Vehicle` and :class:`Sensor`; the
simulator (:class:`SimulatedUAV`, :class:`TruthSensor`, :class:`NoisySensor`) is the reference
implementation, and :mod:`fieldscout.mission.conformance` holds the checks any real one must
pass. A vehicle that flies whole plans (a real autopilot) also implements
:class:`PlanFollower`.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import TracebackType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..costs import CostModel, affordable
from ..errors import BudgetExceededError, CameraError, FieldscoutError, InputError
from ..grid import FieldGrid
from ..validation import check_integer, check_number

__all__ = ["CheckedSensor", "NoisySensor", "PlanFollower", "Sensor", "SimulatedUAV", "TruthSensor", "Vehicle",
           "VehicleAccounts", "symmetric_confusion"]


@runtime_checkable
class Vehicle(Protocol):
    """A UAV that flies to plots.

    Positions are plot indices of the mission's :class:`~fieldscout.grid.FieldGrid`; distances
    are metres along the flown path; energy is joules; the budget is in the cost model's unit.
    Every vehicle keeps the budget rule of :func:`fieldscout.costs.affordable`: it never flies a
    leg or takes a photo after which the way home (when the cost model keeps it) no longer fits.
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
        """Budget left, in the cost model's unit (the return reserve not deducted)."""
        ...

    def fly_to(self, plot: int) -> tuple[float, float]:
        """Fly to ``plot``; return ``(metres, joules)`` of the leg.

        Raises :class:`~fieldscout.errors.BudgetExceededError` if the leg would leave too little
        budget to get home.
        """
        ...

    def hover_for_observation(self) -> float:
        """Hold position for one observation; return its joules (and charge the budget)."""
        ...

    def restore(self, position: int, distance_m: float, energy_j: float, observations: int) -> None:
        """Take over the state of an interrupted mission (resume), without flying."""
        ...


@runtime_checkable
class PlanFollower(Protocol):
    """A vehicle that takes each (re)plan whole, as a real autopilot flies an uploaded mission."""

    def follow_plan(self, plots: Sequence[int]) -> None:
        """The plots the mission will observe next, in order (it may still drop some)."""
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


class CheckedSensor:
    """A camera plug-in held to the :class:`Sensor` contract: whatever it raises, and any answer
    that is not a class 0..K-1 (or a likelihood of K non-negative numbers), becomes one
    :class:`~fieldscout.errors.CameraError` naming the camera and the plot, so that a mission
    stops cleanly (the vehicle sent home, the journal kept) instead of with a stranger's traceback."""

    def __init__(self, inner: Sensor, n_classes: int, name: str = "camera"):
        self.inner = inner
        self.n_classes = int(n_classes)
        self.name = name

    def _fail(self, what: str, exc: BaseException | None = None) -> CameraError:
        why = "" if exc is None else f": {type(exc).__name__}: {' '.join(str(exc).split())[:160]}"
        return CameraError(f"{self.name} failed {what}{why}")

    def _ask(self, method: Any, arg: int, what: str) -> Any:
        """``method(arg)`` of the plug-in; whatever it raises (but fieldscout's own) becomes a CameraError."""
        try:
            return method(arg)
        except FieldscoutError:
            raise
        except Exception as exc:
            raise self._fail(what, exc) from exc

    def observe(self, plot: int) -> int:
        seen = self._ask(self.inner.observe, plot, f"at plot {plot}")
        if isinstance(seen, bool) or not isinstance(seen, int | np.integer) or not 0 <= seen < self.n_classes:
            raise self._fail(f"at plot {plot}: it told {seen!r}, not a class 0..{self.n_classes - 1}")
        return int(seen)

    def likelihood(self, observed: int) -> NDArray[np.float64] | None:
        row = self._ask(self.inner.likelihood, observed, f"to give the likelihood of class {observed}")
        if row is None:
            return None
        lik = np.asarray(row, dtype=np.float64)
        if lik.shape != (self.n_classes,) or not np.isfinite(lik).all() or (lik < 0).any() or lik.sum() <= 0:
            raise self._fail(f"to give the likelihood of class {observed}: {self.n_classes} non-negative numbers, "
                             f"not all 0, expected, got {np.asarray(row).tolist()!r}"[:300])
        return lik


class VehicleAccounts:
    """The bookkeeping every vehicle shares: where it is, what it has spent, what is left, and
    the budget rule (:func:`fieldscout.costs.affordable`) checked before each leg and photo."""

    def __init__(self, grid: FieldGrid, cost_model: CostModel, budget: float, launch: int):
        self.grid = grid
        self.cost_model = cost_model
        self.budget = check_number(budget, "budget", minimum=0.0)
        self._launch = int(grid.check_plots(launch, "launch plot"))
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
        self._position = int(self.grid.check_plots(position, "restored position"))
        self._distance = float(distance_m)
        self._energy = float(energy_j)
        self._observations = int(observations)

    def can_fly_to(self, plot: int) -> bool:
        """The leg to ``plot`` fits with the way home from there kept in reserve."""
        return bool(affordable(self.cost_model, self.grid, self._position, plot, self._launch,
                               self.remaining_budget, photos=0))

    def can_observe(self) -> bool:
        """One photo here fits with the way home kept in reserve."""
        return bool(affordable(self.cost_model, self.grid, self._position, self._position, self._launch,
                               self.remaining_budget, photos=1))

    def _charge_observation(self) -> float:
        if not self.can_observe():
            raise BudgetExceededError(f"a photo at plot {self._position} would spend the return reserve")
        self._observations += 1
        joules = self.cost_model.energy_per_observation_j
        self._energy += joules
        return joules

    def close(self) -> None:
        """Release the link to the vehicle (nothing to do for a simulator)."""

    def __enter__(self) -> VehicleAccounts:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class SimulatedUAV(VehicleAccounts):
    """A simulated UAV: moves instantly and keeps exact accounts under a cost model."""

    def leg_m(self, a: int, b: int) -> float:
        return float(self.grid.distance_m(a, b, self.cost_model.metric))

    def fly_to(self, plot: int) -> tuple[float, float]:
        plot = int(self.grid.check_plots(plot, "destination plot"))
        if not self.can_fly_to(plot):
            raise BudgetExceededError(f"flying to plot {plot} would spend the return reserve")
        metres = self.leg_m(self._position, plot)
        joules = self.cost_model.energy_per_m_j * metres
        self._position = plot
        self._distance += metres
        self._energy += joules
        return metres, joules

    def hover_for_observation(self) -> float:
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
        return cls(truth, symmetric_confusion(n_classes, error_rate), seed)

    def observe(self, plot: int) -> int:
        plot = int(plot)
        visit = self._visits.get(plot, 0)
        self._visits[plot] = visit + 1
        rng = np.random.default_rng([self.seed, plot, visit])
        return int(rng.choice(self.confusion.shape[1], p=self.confusion[self.truth[plot]]))

    def likelihood(self, observed: int) -> NDArray[np.float64]:
        return self.confusion[:, int(observed)].copy()


def symmetric_confusion(n_classes: int, error_rate: float) -> NDArray[np.float64]:
    """``P(see j | true k)``: right with probability ``1 - error_rate``, else an adjacent class."""
    rate = check_number(error_rate, "error rate", minimum=0.0, maximum=1.0, include_maximum=False)
    n_classes = check_integer(n_classes, "n_classes", minimum=2)  # one class has no other to mistake it for
    c = np.eye(n_classes) * (1 - rate)
    for k in range(n_classes):
        nb = [j for j in (k - 1, k + 1) if 0 <= j < n_classes]
        for j in nb:
            c[k, j] += rate / len(nb)
    return c

