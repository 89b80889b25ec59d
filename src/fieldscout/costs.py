"""Cost models and the budget rule: what a leg and an observation cost, and whether they fit.

This is the one place that answers "can I fly this leg, take this photo and still get home?"
(:func:`affordable`); strategies, the planner's tasks, the simulator and the MAVLink vehicle all
ask it, so the rule is written once.

``paper``: the paper's grid world. The UAV moves between adjacent plots (Manhattan distance);
planning counts one unit per move and 1.1 per observation ("slightly higher" than a move); the
budget is the distance flown, in metres (the paper's 4500 m); observations take no distance.

``energy``: a multirotor flying straight between plot centres. Defaults, all configurable:

* cruise at 5 m/s spending 29 J per metre: a 1-1.5 kg quadcopter draws ~150 W in forward
  flight at that speed (e.g. a DJI Phantom 4 class airframe: 89 Wh battery, ~28 min endurance,
  i.e. ~190 W average including hover), 150 W / 5 m/s = 30 J/m;
* a stop-and-shoot observation costs 700 J: braking, ~4 s of hover at ~150-200 W to steady the
  camera, and accelerating again (0.5-0.9 kJ by the same figures);
* the budget is energy in joules, and the energy to fly back to the launch plot is a reserve
  that is never spent: every leg is flown only if the return still fits afterwards.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .grid import FieldGrid, Metric

__all__ = [
    "COST_MODELS",
    "CostModel",
    "affordable",
    "budget_needed",
    "energy_cost_model",
    "get_cost_model",
    "paper_cost_model",
    "return_reserve",
]

#: Slack on budget comparisons, so that a plan that uses its budget exactly is not refused
#: for a rounding error.
BUDGET_TOL = 1e-9

#: Forward-flight energy of a small multirotor at 5 m/s (see the module docstring).
ENERGY_PER_M_J = 29.0
#: Energy of one stop-and-shoot observation.
ENERGY_PER_OBSERVATION_J = 700.0
CRUISE_SPEED_M_S = 5.0
#: The paper's distance limit (about 20 minutes of flight).
PAPER_BUDGET_M = 4500.0
#: Default energy budget: ~60 kJ, a fifth of an 89 Wh battery, enough to observe roughly
#: 15 % of the paper's 425-plot field, where the choice of plots matters most.
ENERGY_BUDGET_J = 60_000.0


@dataclass(frozen=True)
class CostModel:
    """How legs and observations are costed.

    Attributes
    ----------
    name : str
    metric : {"manhattan", "euclidean"}
        How the UAV moves between plots.
    planning_cost_per_m : float or None
        Planner's cost per metre; ``None`` = one unit per plot side (a grid move; on rectangular
        plots, per the shorter side: a move along the longer one costs length / width units).
    planning_observe_cost : float
        Planner's cost of one observation, same units.
    budget_per_m, budget_per_observation : float
        What the budget counts per metre and per observation.
    budget_unit : str
        "m" or "J", for messages and tables.
    return_to_launch : bool
        Keep the way back to the launch plot in reserve.
    energy_per_m_j, energy_per_observation_j, cruise_speed_m_s : float
        Energy accounting, reported under every model.
    default_budget : float
    """

    name: str
    metric: Metric
    planning_cost_per_m: float | None
    planning_observe_cost: float
    budget_per_m: float
    budget_per_observation: float
    budget_unit: str
    return_to_launch: bool
    energy_per_m_j: float = ENERGY_PER_M_J
    energy_per_observation_j: float = ENERGY_PER_OBSERVATION_J
    cruise_speed_m_s: float = CRUISE_SPEED_M_S
    default_budget: float = PAPER_BUDGET_M

    def __post_init__(self) -> None:
        for name in ("planning_observe_cost", "budget_per_m", "budget_per_observation",
                     "energy_per_m_j", "energy_per_observation_j", "cruise_speed_m_s", "default_budget"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float | np.number) or not v >= 0 or v == np.inf:
                raise InputError(f"cost model {name} must be a non-negative number, got {v!r}")
            object.__setattr__(self, name, float(v))

    def planning_cost_per_m_for(self, grid: FieldGrid) -> float:
        return 1.0 / grid.shortest_side_m if self.planning_cost_per_m is None else self.planning_cost_per_m

    @overload
    def budget_use(self, metres: float, observations: int) -> float: ...
    @overload
    def budget_use(self, metres: NDArray[np.float64],
                   observations: int | NDArray[np.integer]) -> NDArray[np.floating]: ...
    def budget_use(self, metres: float | NDArray[np.float64],
                   observations: int | NDArray[np.integer]) -> float | NDArray[np.floating]:
        return self.budget_per_m * metres + self.budget_per_observation * observations

    def energy(self, metres: float, observations: int) -> float:
        return self.energy_per_m_j * metres + self.energy_per_observation_j * observations

    def with_return_reserve(self, keep: bool = True) -> CostModel:
        """The same model, keeping (or not) the way back to launch in reserve. A live vehicle
        always keeps it, whatever the model the simulation used."""
        return dataclasses.replace(self, return_to_launch=bool(keep))


def return_reserve(cost_model: CostModel, grid: FieldGrid, plots: ArrayLike, launch: int) -> NDArray[np.float64]:
    """Budget needed to fly from each of ``plots`` back to ``launch`` (0 when the model keeps no
    return reserve)."""
    plots = np.asarray(plots)
    if not cost_model.return_to_launch:
        return np.zeros(plots.shape)
    return cost_model.budget_per_m * grid.distance_m(plots, launch, cost_model.metric)


def budget_needed(cost_model: CostModel, grid: FieldGrid, position: int, targets: ArrayLike, launch: int,
                  photos: int = 1) -> NDArray[np.float64]:
    """Budget to fly from ``position`` to each of ``targets``, take ``photos`` there, and keep
    the way home from there in reserve."""
    targets = np.asarray(targets)
    leg = grid.distance_m(position, targets, cost_model.metric)
    return (cost_model.budget_per_m * leg + cost_model.budget_per_observation * photos
            + return_reserve(cost_model, grid, targets, launch))


def affordable(cost_model: CostModel, grid: FieldGrid, position: int, targets: ArrayLike, launch: int,
               remaining: float, photos: int = 1) -> NDArray[np.bool_]:
    """Whether the UAV at ``position`` with ``remaining`` budget can fly to each target, take
    ``photos`` there and still get home: the budget rule of every vehicle, strategy and plan.

    Examples
    --------
    >>> g = FieldGrid(1, 4)
    >>> affordable(energy_cost_model(), g, 0, [1, 3], launch=0, remaining=900.0).tolist()
    [True, False]
    """
    return budget_needed(cost_model, grid, position, targets, launch, photos) <= remaining + BUDGET_TOL


def paper_cost_model(return_to_launch: bool = False) -> CostModel:
    """The paper's model: grid moves, 1 per move and 1.1 per observation, budget in metres."""
    return CostModel("paper", "manhattan", None, 1.1, 1.0, 0.0, "m", return_to_launch,
                     default_budget=PAPER_BUDGET_M)


def energy_cost_model(
    energy_per_m_j: float = ENERGY_PER_M_J,
    energy_per_observation_j: float = ENERGY_PER_OBSERVATION_J,
    cruise_speed_m_s: float = CRUISE_SPEED_M_S,
    return_to_launch: bool = True,
) -> CostModel:
    """Straight flight, energy per metre and per observation, budget in joules with a
    return-to-launch reserve."""
    return CostModel("energy", "euclidean", energy_per_m_j, energy_per_observation_j, energy_per_m_j,
                     energy_per_observation_j, "J", return_to_launch, energy_per_m_j,
                     energy_per_observation_j, cruise_speed_m_s, default_budget=ENERGY_BUDGET_J)


COST_MODELS: dict[str, Callable[[], CostModel]] = {"paper": paper_cost_model, "energy": energy_cost_model}


def get_cost_model(model: str | CostModel) -> CostModel:
    """A cost model by name, or the model itself."""
    if isinstance(model, CostModel):
        return model
    if model not in COST_MODELS:
        raise InputError(f"unknown cost model {model!r}; choose from {', '.join(COST_MODELS)}")
    return COST_MODELS[model]()
