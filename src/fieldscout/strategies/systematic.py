"""Systematic designs, what a farmer would fly instead of an adaptive method.

``lattice``: a regular pattern of plots (checkerboard, every other row, a sparser square or
staggered grid), the densest one whose serpentine flight fits the budget and the sampling
limit, flown row by row. ``random``: uniformly random plots, as many as the budget allows,
in the shortest route the planner finds.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..planning import plan as plan_route
from .base import MissionView, StrategyBase

__all__ = ["LATTICES", "Lattice", "RandomDesign", "lattice_plots"]

#: Designs from dense to sparse: (row step, column step, staggered). Staggered shifts every
#: other observed row by half a column step (checkerboard / quincunx).
LATTICES: dict[str, tuple[int, int, bool]] = {
    "checkerboard": (1, 2, True),
    "rows": (2, 1, False),
    "quincunx-2": (2, 2, True),
    "grid-2": (2, 2, False),
    "quincunx-3": (3, 3, True),
    "grid-3": (3, 3, False),
    "quincunx-4": (4, 4, True),
    "grid-4": (4, 4, False),
    "grid-5": (5, 5, False),
    "grid-6": (6, 6, False),
}


def lattice_plots(rows: int, cols: int, design: str, start_row: int = 0) -> list[int]:
    """Plots of a design in serpentine order, starting with the row nearest ``start_row``."""
    if design not in LATTICES:
        raise InputError(f"unknown lattice design {design!r}; choose from {', '.join(LATTICES)}")
    dr, dc, stagger = LATTICES[design]
    row_ids = list(range(0, rows, dr))
    if abs(start_row - row_ids[-1]) < abs(start_row - row_ids[0]):
        row_ids = row_ids[::-1]
    out = []
    for k, r in enumerate(row_ids):
        shift = dc // 2 if stagger and (r // dr) % 2 else 0
        cs = list(range(shift, cols, dc))
        if k % 2:
            cs = cs[::-1]
        out.extend(r * cols + c for c in cs)
    return out


class Lattice(StrategyBase):
    """Fly the densest regular design that fits (or the one named by ``design``)."""

    name = "lattice"

    def __init__(self, design: str = "auto"):
        if design != "auto" and design not in LATTICES:
            raise InputError(f"unknown lattice design {design!r}; choose from auto, {', '.join(LATTICES)}")
        self.design = design

    def start(self, view: MissionView) -> None:
        self.design_: str | None = None
        self.done_ = False

    def outcome(self) -> dict[str, object]:
        return {"design": getattr(self, "design_", None)}

    def _fits(self, view: MissionView, plots: list[int]) -> bool:
        cm = view.cost_model
        task = view.navigation_task(plots, coverage="self")
        metres = task.route_length_m(plots)
        return cm.budget_use(metres, len(plots)) <= view.remaining_budget + 1e-9

    def next_plots(self, view: MissionView) -> list[int]:
        if self.done_:
            return []
        self.done_ = True
        rows, cols = view.grid.shape
        start_row = view.grid.rowcol(view.position)[0]
        names = list(LATTICES) if self.design == "auto" else [self.design]
        inside = view.model.mask
        for name in names:
            plots = [p for p in lattice_plots(rows, cols, name, start_row) if inside[p]]
            # a design a little over the sampling limit is flown to the limit (a checkerboard
            # of an odd field has one plot more than half)
            if len(plots) <= 1.1 * view.left_to_observe:
                plots = plots[: view.left_to_observe]
                if self._fits(view, plots):
                    self.design_ = name
                    return plots
        # nothing fits whole: fly the sparsest design as far as the budget goes
        self.design_ = names[-1]
        return [p for p in lattice_plots(rows, cols, names[-1], start_row) if inside[p]][: view.left_to_observe]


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
