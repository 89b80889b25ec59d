"""Systematic designs, what a farmer would fly instead of an adaptive method.

``lattice``: the best systematic design for the budget (:func:`~fieldscout.strategies.designs.best_design`:
lines of plots along or across the rows, every k-th plot, staggered or not, of any spacing, fitted
to the budget with the return reserve and the sampling limit, ranked by expected map quality under
the prior), flown once. ``rule="densest-whole"`` is the earlier rule (the densest of ten regular
lattices whose whole serpentine fits), kept for the paper's reproduction. ``random``: uniformly
random plots, as many as the budget allows, in the shortest route the planner finds.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..planning import plan as plan_route
from ..validation import check_integer
from .base import MissionView, StrategyBase
from .designs import RULES, TODAY_LATTICES, best_design, candidate_designs, densest_whole, fit_to_budget

__all__ = ["LATTICES", "Lattice", "RandomDesign", "lattice_plots"]

#: The ten regular lattices of the earlier rule, dense to sparse: (row step, column step,
#: staggered). Staggered shifts every other observed row by half a column step.
LATTICES = TODAY_LATTICES


def lattice_plots(rows: int, cols: int, design: str, start_row: int = 0) -> list[int]:
    """Plots of a design in serpentine order, starting with the row nearest ``start_row``."""
    if design not in LATTICES:
        raise InputError(f"unknown lattice design {design!r}; choose from {', '.join(LATTICES)}")
    dr, dc, stagger = LATTICES[design]
    row_ids = list(range(0, rows, dr))
    if abs(start_row - row_ids[-1]) < abs(start_row - row_ids[0]):
        row_ids = row_ids[::-1]
    out: list[int] = []
    for k, r in enumerate(row_ids):
        shift = dc // 2 if stagger and (r // dr) % 2 else 0
        cs = list(range(shift, cols, dc))
        if k % 2:
            cs = cs[::-1]
        out.extend(r * cols + c for c in cs)
    return out


class Lattice(StrategyBase):
    """Fly the best systematic design for the budget, once, before any photo is seen.

    Parameters
    ----------
    rule : {"best", "densest-whole"}
        ``"best"``: rank every design of the catalogue fitted to the budget by its expected CES
        under the prior (16 sampled fields); ``"densest-whole"``: the earlier rule.
    design : str, optional
        Fly this design of the catalogue (e.g. ``"checkerboard"``, ``"rows-9-step2-staggered"``),
        fitted to the budget, instead of choosing.
    samples : int
        Fields sampled from the prior to rank the designs.
    """

    name = "lattice"

    def __init__(self, rule: str = "best", design: str | None = None, samples: int = 16):
        if rule not in RULES:
            raise InputError(f"unknown lattice rule {rule!r}; choose from {', '.join(RULES)}")
        if design == "auto":
            design = None
        self.rule = rule
        self.design = design
        self.samples = check_integer(samples, "samples", minimum=1)

    def start(self, view: MissionView) -> None:
        self.design_: str | None = None
        self.expected_ces_: float | None = None
        self.done_ = False
        names = {d.name for d in candidate_designs(view.grid, view.model.mask)} if self.design else set()
        if self.design is not None and self.design not in names:
            raise InputError(f"unknown lattice design {self.design!r} on this field")

    def outcome(self) -> dict[str, object]:
        out: dict[str, object] = {"design": getattr(self, "design_", None), "rule": self.rule}
        if getattr(self, "expected_ces_", None) is not None:
            out["expected_ces"] = self.expected_ces_
        return out

    def next_plots(self, view: MissionView) -> list[int]:
        if self.done_:
            return []
        self.done_ = True
        args = (view.cost_model, view.remaining_budget, view.position, view.launch, view.left_to_observe)
        if self.design is not None:
            design = next(d for d in candidate_designs(view.grid, view.model.mask) if d.name == self.design)
            self.design_ = design.name
            return fit_to_budget(design, *args, view.grid)
        if self.rule == "densest-whole":
            self.design_, plots = densest_whole(view.model, *args)
            return plots
        chosen = best_design(view.model, *args, samples=self.samples)
        self.design_ = chosen.name
        self.expected_ces_ = round(float(chosen.expected_ces), 6)
        return list(chosen.plots)


class RandomDesign(StrategyBase):
    """Uniformly random plots in a short tour (the mission's generator decides which)."""

    name = "random"

    def start(self, view: MissionView) -> None:
        self.done_ = False

    def next_plots(self, view: MissionView) -> list[int]:
        if self.done_ or view.left_to_observe <= 0:
            return []
        self.done_ = True
        free = np.flatnonzero(~view.observed_mask() & view.model.mask)
        picks = view.rng.permutation(free)[: view.left_to_observe]
        task = view.navigation_task(picks.tolist(), coverage="self")
        return list(plan_route(task).observations)
