"""Which plots next, in which order: the paper's replanning strategy, the greedy baselines,
and the systematic designs. ``STRATEGIES`` maps a name to its class (the CLI's choices)."""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from .base import GainTracker, MissionView, Strategy
from .greedy import Greedy, GreedyConstrained
from .replanning import Replanning
from .systematic import LATTICES, Lattice, RandomDesign, lattice_plots

__all__ = [
    "LATTICES",
    "STRATEGIES",
    "GainTracker",
    "Greedy",
    "GreedyConstrained",
    "Lattice",
    "MissionView",
    "RandomDesign",
    "Replanning",
    "Strategy",
    "lattice_plots",
    "make_strategy",
]

STRATEGIES: dict[str, type] = {
    "replanning": Replanning,
    "greedy": Greedy,
    "greedy-constrained": GreedyConstrained,
    "lattice": Lattice,
    "random": RandomDesign,
}


def make_strategy(name: str | Strategy, **options: Any) -> Strategy:
    """A strategy by name (with constructor options), or the strategy itself."""
    if not isinstance(name, str):
        return name
    if name not in STRATEGIES:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}")
    return STRATEGIES[name](**options)
