"""Conformance checks: what any vehicle, sensor or strategy must do to fly a fieldscout mission.

The simulator passes them in CI; run them against a real vehicle before its first mission.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..grid import FieldGrid
from ..mrf.model import m1
from ..strategies import Strategy
from .vehicle import Sensor, Vehicle

__all__ = ["check_sensor", "check_strategy", "check_vehicle"]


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
    side = float(grid.distance_m(start, nb))  # the plot's length along the rows, its width across them
    assert abs(metres - side) < 1e-6 * side + 0.5, f"adjacent leg measured {metres} m"
    assert joules >= 0 and vehicle.energy_j >= before_e, "energy must not decrease"
    assert abs(vehicle.distance_m - before_d - metres) < 1e-6 + 0.5, "distance_m does not add up"
    e = vehicle.hover_for_observation()
    assert e >= 0, "observation energy must be >= 0"
    vehicle.fly_to(start)
    assert vehicle.position == start
    assert vehicle.remaining_budget <= before_b + 1e-9, "remaining budget grew while flying"


def check_sensor(sensor: Sensor, n_classes: int, plots: Sequence[int]) -> None:
    """Conformance of a :class:`Sensor`: classes in range, a likelihood of K non-negative
    numbers (or ``None``); raises ``AssertionError`` naming the first fault."""
    assert isinstance(sensor, Sensor), "does not implement the Sensor protocol"
    for plot in plots:
        seen = sensor.observe(int(plot))
        assert isinstance(seen, int | np.integer) and 0 <= seen < n_classes, f"class {seen!r} at plot {plot}"
        lik = sensor.likelihood(int(seen))
        if lik is not None:
            v = np.asarray(lik, dtype=np.float64)
            assert v.shape == (n_classes,) and np.all(v >= 0) and v.sum() > 0, f"likelihood {v!r}"


def check_strategy(strategy: Strategy) -> None:
    """Conformance of a :class:`~fieldscout.strategies.Strategy`: raises ``AssertionError``
    naming the first fault.

    Flies the same strategy object twice on one small simulated field with the same seed: the
    two missions must be identical (its per-mission state is created in ``start``), and the
    budget must hold.
    """
    from .mission import run_mission

    assert isinstance(strategy, Strategy), "does not implement the Strategy protocol"
    model = m1(FieldGrid(6, 7))
    truth = model.sample(1, seed=4)[0]
    first = run_mission(truth, model, strategy, "paper", 120.0, seed=3)
    second = run_mission(truth, model, strategy, "paper", 120.0, seed=3)
    assert first.path == second.path, "a second mission with the same strategy object flew differently"
    assert first.summary["replans"] == second.summary["replans"], "replans carried over between missions"
    assert first.summary["distance_m"] <= 120.0 + 1e-9, "the budget was exceeded"
