"""Which plots next, in which order: the paper's replanning strategy, the greedy baselines,
and the systematic designs. ``STRATEGIES`` maps a name to its class (the CLI's choices)."""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from .base import GainTracker, MissionView, Strategy, StrategyBase
from .greedy import Greedy, GreedyConstrained
from .replanning import Replanning
from .survey import Survey
from .systematic import LATTICES, Lattice, RandomDesign, lattice_plots

__all__ = [
    "DEFAULT_STRATEGY",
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
    "StrategyBase",
    "Survey",
    "lattice_plots",
    "make_strategy",
]

STRATEGIES: dict[str, type[Strategy]] = {
    "survey": Survey,
    "replanning": Replanning,
    "greedy": Greedy,
    "greedy-constrained": GreedyConstrained,
    "lattice": Lattice,
    "random": RandomDesign,
}


#: What ``fieldscout mission`` flies when no strategy is named.
DEFAULT_STRATEGY = "replanning"


def make_strategy(name: str | Strategy, **options: Any) -> Strategy:
    """A strategy by name (with constructor options), or the strategy itself."""
    if not isinstance(name, str):
        if not isinstance(name, Strategy):
            raise InputError(f"a strategy must be a name or a Strategy object, got {type(name).__name__}")
        return name
    if name not in STRATEGIES:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}")
    try:
        return STRATEGIES[name](**options)
    except TypeError as exc:  # an option the strategy does not take
        raise InputError(f"strategy {name!r}: {exc}") from None
