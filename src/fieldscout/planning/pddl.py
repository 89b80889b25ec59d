"""PDDL export of a navigation task, for external planners (Fast Downward, LAPKT's front end).

STRIPS with action costs (``:action-costs``), no conditional effects, so that any classical
planner accepts it:

* ``(goto ?from ?to)``: between 4-neighbour plots, cost one move; on rectangular plots it joins
  the neighbours along the rows (cost ``cost_per_m`` times the plot length) and
  ``(goto-across ?from ?to)`` those across them (``(adjacent-across ?a ?b)``, times the width);
* ``(observe ?p)``: marks ``(observed ?p)``, cost ``observe_cost``;
* ``(mark ?p ?g)``: free; once ``?p`` is observed, every goal ``?g`` it covers (``(covers ?p ?g)``:
  the plot itself, and its neighbours under neighbour coverage) becomes ``(covered ?g)``.

Costs are integers in PDDL: they are scaled by ``cost_scale`` (default 10, so the paper's 1 move
and 1.1 observation become 10 and 11).
"""

from __future__ import annotations

import numpy as np

from .task import NavigationTask

__all__ = ["to_pddl"]


def _cost(value: float, scale: int) -> int:
    return round(value * scale)


def to_pddl(task: NavigationTask, *, cost_scale: int = 10, name: str = "fieldscout") -> tuple[str, str]:
    """Return ``(domain, problem)`` PDDL texts for ``task``."""
    grid = task.grid
    assert task.cost_per_m is not None  # NavigationTask sets the default
    move = _cost(task.cost_per_m * grid.plot_length_m, cost_scale)
    observe = _cost(task.observe_cost, cost_scale)
    move_across = _cost(task.cost_per_m * grid.plot_width_m, cost_scale)
    across = "" if grid.is_square else f"""
  (:action goto-across
    :parameters (?from ?to - plot)
    :precondition (and (at ?from) (adjacent-across ?from ?to))
    :effect (and (at ?to) (not (at ?from)) (increase (total-cost) {move_across})))"""
    across_predicate = "" if grid.is_square else " (adjacent-across ?a ?b - plot)"
    domain = f"""(define (domain {name}-navigation)
  (:requirements :strips :typing :action-costs)
  (:types plot)
  (:predicates (at ?p - plot) (adjacent ?a ?b - plot){across_predicate} (observed ?p - plot)
               (covers ?p ?g - plot) (covered ?g - plot))
  (:functions (total-cost) - number)
  (:action goto
    :parameters (?from ?to - plot)
    :precondition (and (at ?from) (adjacent ?from ?to))
    :effect (and (at ?to) (not (at ?from)) (increase (total-cost) {move}))){across}
  (:action observe
    :parameters (?p - plot)
    :precondition (at ?p)
    :effect (and (observed ?p) (increase (total-cost) {observe})))
  (:action mark
    :parameters (?p ?g - plot)
    :precondition (and (observed ?p) (covers ?p ?g))
    :effect (covered ?g))
)
"""
    plots = [f"p{i}" for i in range(grid.n_plots)]
    if grid.is_square:
        adjacent = [f"(adjacent p{a} p{b}) (adjacent p{b} p{a})" for a, b in grid.edges().tolist()]
    else:
        adjacent = [f"(adjacent p{a} p{b}) (adjacent p{b} p{a})" for a, b in grid.edges_along_rows().tolist()]
        adjacent += [f"(adjacent-across p{a} p{b}) (adjacent-across p{b} p{a})"
                     for a, b in grid.edges_across_rows().tolist()]
    covers = []
    for g in task.goals:
        for c in task.candidates(g).tolist():
            covers.append(f"(covers p{c} p{g})")
    goal = [f"(covered p{g})" for g in task.goals]
    if task.return_to is not None:
        goal.append(f"(at p{task.return_to})")
    lines = np.array_split(np.array(plots), max(1, len(plots) // 20))
    problem = "\n".join([
        f"(define (problem {name}-task)",
        f"  (:domain {name}-navigation)",
        "  (:objects",
        *[f"    {' '.join(chunk)}" for chunk in lines],
        "    - plot)",
        "  (:init",
        f"    (at p{task.start})",
        *[f"    {a}" for a in adjacent],
        *[f"    {c}" for c in covers],
        "    (= (total-cost) 0))",
        f"  (:goal (and {' '.join(goal)}))" if goal else "  (:goal (and))",
        "  (:metric minimize (total-cost)))",
        "",
    ])
    return domain, problem
