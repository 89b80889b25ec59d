"""Ordering the visits: the navigation task, the default route planner, the paper's SIW
planner (optional ``lapkt`` extra), and PDDL export.

The route planner (:mod:`.route_planner`) is a pipeline over immutable sites; the visiting
order comes from the engines of :mod:`.ordering` (one module each, named in
:data:`ORDERINGS`), placement under neighbour coverage from :mod:`.placement`, the budget from
:mod:`.orienteering`. With the defaults every plan is deterministic: the same task gives the
same plan in any process, at any size.

``plan(task, planner="auto")`` always returns a :class:`Plan`; a plan with no observations
(``plan.is_empty``) is the answer "no plan": not even one goal fits the budget. That is the
``π = ∅`` that ends the paper's Algorithm 1.
"""

from __future__ import annotations

from collections.abc import Callable

from ..errors import InputError
from .ordering import ORDERINGS, order_points, order_stops
from .pddl import to_pddl
from .route_planner import route_plan
from .siw import siw_available, siw_plan
from .task import Coverage, NavigationTask, Plan, build_plan, staircase

__all__ = [
    "ORDERINGS",
    "PLANNERS",
    "Coverage",
    "NavigationTask",
    "Plan",
    "build_plan",
    "order_points",
    "order_stops",
    "plan",
    "siw_available",
    "staircase",
    "to_pddl",
]

#: Planner name -> function of the task.
PLANNERS: dict[str, Callable[..., Plan]] = {"route": route_plan, "siw": siw_plan}


def plan(task: NavigationTask, planner: str = "auto", **options: object) -> Plan:
    """Order the visits of ``task`` with the named planner (``"auto"`` = ``"route"``)."""
    if not isinstance(task, NavigationTask):
        raise InputError(f"plan() needs a NavigationTask, got {type(task).__name__}")
    name = "route" if planner == "auto" else planner
    if name not in PLANNERS:
        raise InputError(f"unknown planner {planner!r}; choose from auto, {', '.join(sorted(PLANNERS))}")
    return PLANNERS[name](task, **options)
