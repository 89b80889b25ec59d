"""Watching a mission: plans and observations as events, handed to observers.

The loop only announces what happened (:class:`PlanEvent`, :class:`ObservationEvent`); the
trace, the journal, progress lines and anything a user adds listen to it
(:class:`MissionObserver`), so that none of them is a branch inside the loop.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior
from ..quality import ces, eps_per_plot

__all__ = ["TRACE_COLUMNS", "MissionObserver", "ObservationEvent", "Observers", "PlanEvent", "PriorEvent",
           "TraceRecorder"]

TRACE_COLUMNS = ("step", "plot", "row", "col", "observed", "expected", "truth", "distance_m", "energy_j",
                 "budget_left", "replans", "ces", "eps_per_plot", "compute_s", "prior")


@dataclass(frozen=True, eq=False)
class PlanEvent:
    """A (re)plan: ``plots`` to observe in order, decided after ``step`` observations.

    ``prior`` holds the parameters of the prior the plan was made with when the mission learns
    the field (``None`` otherwise).
    """

    index: int
    step: int
    plots: tuple[int, ...]
    prior: dict[str, Any] | None
    compute_s: float


@dataclass(frozen=True, eq=False)
class PriorEvent:
    """The prior was re-estimated from the first ``step`` photos (``final``: at the mission's end)."""

    step: int
    prior: dict[str, Any]
    final: bool = False


@dataclass(frozen=True, eq=False)
class ObservationEvent:
    """One photo: where, what was seen and expected, the accounts after it, and the beliefs."""

    step: int
    plot: int
    observed: int
    expected: int
    distance_m: float
    energy_j: float
    budget_left: float
    replans: int
    compute_s: float
    posterior: Posterior
    plan_index: int


@runtime_checkable
class MissionObserver(Protocol):
    """Something that follows a mission; every method is optional in :class:`Observers`."""

    def on_plan(self, event: PlanEvent) -> None: ...

    def on_observation(self, event: ObservationEvent) -> None: ...

    def on_prior(self, event: PriorEvent) -> None: ...

    def on_stop(self, reason: str) -> None: ...


class Observers:
    """Hands each event to every observer that has a method for it, in order."""

    def __init__(self, observers: Sequence[object] = ()):
        self.observers = list(observers)

    def _emit(self, method: str, arg: object) -> None:
        for obs in self.observers:
            fn = getattr(obs, method, None)
            if fn is not None:
                fn(arg)

    def on_plan(self, event: PlanEvent) -> None:
        self._emit("on_plan", event)

    def on_observation(self, event: ObservationEvent) -> None:
        self._emit("on_observation", event)

    def on_prior(self, event: PriorEvent) -> None:
        self._emit("on_prior", event)

    def on_stop(self, reason: str) -> None:
        self._emit("on_stop", reason)


class TraceRecorder:
    """The mission's trace: one row per observation, columns :data:`TRACE_COLUMNS`, with the
    map's quality against the truth when it is known.

    ``on_row`` (optional) is called with each row as it is made (progress lines).
    """

    def __init__(self, grid: FieldGrid, truth: NDArray[np.int64] | None, inside: NDArray[np.bool_],
                 on_row: Callable[[dict[str, Any]], None] | None = None):
        self.grid = grid
        self.truth = None if truth is None else np.asarray(truth).ravel()
        self.inside = inside
        self.on_row = on_row
        self.rows: list[dict[str, Any]] = []
        self.final_prior: dict[str, Any] | None = None

    def on_prior(self, event: PriorEvent) -> None:
        """A re-estimated prior goes on the row of the photo it was learned after."""
        if event.final:
            self.final_prior = event.prior
        elif self.rows and self.rows[-1]["step"] == event.step - 1:
            self.rows[-1]["prior"] = event.prior

    def on_observation(self, e: ObservationEvent) -> None:
        r, c = self.grid.rowcol(e.plot)
        row: dict[str, Any] = {
            "step": e.step, "plot": e.plot, "row": r, "col": c, "observed": e.observed, "expected": e.expected,
            "truth": None, "distance_m": round(e.distance_m, 6), "energy_j": round(e.energy_j, 6),
            "budget_left": round(e.budget_left, 6), "replans": e.replans, "ces": None, "eps_per_plot": None,
            "compute_s": round(e.compute_s, 6), "prior": None,
        }
        if self.truth is not None:
            est = e.posterior.map()
            row["truth"] = int(self.truth[e.plot])
            row["ces"] = round(ces(est, self.truth, self.inside), 6)
            row["eps_per_plot"] = round(eps_per_plot(est, self.truth, self.inside), 6)
        self.rows.append(row)
        if self.on_row is not None:
            self.on_row(row)
