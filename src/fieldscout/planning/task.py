"""The navigation task (what must be visited, under which costs and budget) and its plans.

A plan's identity is its ordered list of observation plots; everything else about it (the
waypoints flown, its length, cost and budget use) follows from the task, and
:meth:`Plan.check` recomputes all of it.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, PlanCheckError
from ..grid import FieldGrid, Metric

__all__ = ["Coverage", "NavigationTask", "Plan", "build_plan", "staircase"]

Coverage = Literal["self", "neighbours"]
_TOL = 1e-6


def _number(name: str, value: float, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.number) or not np.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    if value < 0 or (positive and value == 0):
        raise InputError(f"{name} must be {'positive' if positive else 'non-negative'}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class NavigationTask:
    """Visit (cover) every goal plot from ``start``, cheaply, within a budget.

    Parameters
    ----------
    grid : FieldGrid
    start : int
        The plot the UAV is over now.
    goals : sequence of int
        Plots to cover, distinct.
    values : sequence of float, optional
        Worth of each goal (e.g. its expected quality gain); under a tight budget the least
        valuable goals are dropped first. Default: all 1.
    coverage : {"self", "neighbours"}
        ``"self"``: a goal is covered when it is observed. ``"neighbours"`` (the paper): observing
        a plot also covers its 4 neighbours.
    metric : {"manhattan", "euclidean"}
        Grid moves between adjacent plots (the paper) or straight flight between plot centres.
    cost_per_m : float, optional
        Planning cost of one metre flown; default ``1 / plot_size_m`` (one unit per adjacent move;
        on rectangular plots ``1 / grid.shortest_side_m``, one unit per move across the shorter side).
    observe_cost : float
        Planning cost of one observation, in the same units (the paper: "slightly higher" than a
        move; 1.1).
    budget : float
        Upper limit on ``budget_per_m * metres + budget_per_observation * observations``, the
        return leg included. Default: unlimited.
    budget_per_m, budget_per_observation : float
        What the budget counts: metres (1, 0: the paper's distance budget) or joules
        (e.g. 29 J/m and 700 J per stop-and-shoot observation).
    return_to : int, optional
        A plot that the UAV must still reach after the last observation (return to launch).
    """

    grid: FieldGrid
    start: int
    goals: tuple[int, ...]
    values: tuple[float, ...] | None = None
    coverage: Coverage = "self"
    metric: Metric = "manhattan"
    cost_per_m: float | None = None
    observe_cost: float = 1.1
    budget: float = float("inf")
    budget_per_m: float = 1.0
    budget_per_observation: float = 0.0
    return_to: int | None = None

    def __post_init__(self) -> None:
        g = self.grid
        if not isinstance(g, FieldGrid):
            raise InputError(f"grid must be a FieldGrid, got {type(g).__name__}")
        object.__setattr__(self, "start", int(g.check_plots(self.start, "start plot")))
        goals = g.check_plots(np.atleast_1d(np.asarray(self.goals, dtype=np.int64)), "goal plot")
        if goals.ndim != 1:
            raise InputError(f"goals must be a flat list of plots, got shape {goals.shape}")
        uniq, counts = np.unique(goals, return_counts=True)
        if np.any(counts > 1):
            raise InputError(f"goal plot {int(uniq[counts > 1][0])} is listed more than once")
        object.__setattr__(self, "goals", tuple(int(x) for x in goals))
        if self.values is None:
            object.__setattr__(self, "values", tuple(1.0 for _ in goals))
        else:
            vals = tuple(_number("goal value", v) for v in self.values)
            if len(vals) != len(goals):
                raise InputError(f"values has {len(vals)} entries for {len(goals)} goals")
            object.__setattr__(self, "values", vals)
        if self.coverage not in ("self", "neighbours"):
            raise InputError(f"coverage must be 'self' or 'neighbours', got {self.coverage!r}")
        if self.metric not in ("manhattan", "euclidean"):
            raise InputError(f"metric must be 'manhattan' or 'euclidean', got {self.metric!r}")
        cpm = 1.0 / g.shortest_side_m if self.cost_per_m is None else self.cost_per_m
        object.__setattr__(self, "cost_per_m", _number("cost_per_m", cpm))
        object.__setattr__(self, "observe_cost", _number("observe_cost", self.observe_cost))
        if isinstance(self.budget, bool) or not isinstance(self.budget, int | float | np.number) \
                or np.isnan(self.budget) or self.budget < 0:
            raise InputError(f"budget must be a non-negative number, got {self.budget!r}")
        object.__setattr__(self, "budget", float(self.budget))
        object.__setattr__(self, "budget_per_m", _number("budget_per_m", self.budget_per_m))
        object.__setattr__(self, "budget_per_observation",
                           _number("budget_per_observation", self.budget_per_observation))
        if self.return_to is not None:
            object.__setattr__(self, "return_to", int(g.check_plots(self.return_to, "return_to plot")))

    # ---------------------------------------------------------------- coverage
    def covers(self, observation: int) -> NDArray[np.int64]:
        """The goals that observing ``observation`` covers."""
        goals = np.asarray(self.goals, dtype=np.int64)
        if self.coverage == "self":
            return goals[goals == observation]
        return goals[self.grid.steps(goals, observation) <= 1]

    def covered_by(self, observations: Sequence[int]) -> set[int]:
        """Goals covered by a set of observations."""
        if len(observations) == 0 or len(self.goals) == 0:
            return set()
        g = self.grid
        goals = np.asarray(self.goals, dtype=np.int64)
        seen = np.zeros(g.n_plots, dtype=bool)  # a mask, not a goals x observations matrix:
        seen[g.check_plots(np.asarray(observations, dtype=np.int64))] = True  # O(n) at 5000 stops
        hit = seen[goals]
        if self.coverage == "neighbours":  # a goal's own plot or one of its 4 neighbours
            r, c = np.divmod(goals, g.cols)
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                inside = (rr >= 0) & (rr < g.rows) & (cc >= 0) & (cc < g.cols)
                hit[inside] |= seen[rr[inside] * g.cols + cc[inside]]
        return set(goals[hit].tolist())

    def candidates(self, goal: int) -> NDArray[np.int64]:
        """Plots whose observation covers ``goal``: itself, and its neighbours under
        neighbour coverage."""
        if self.coverage == "self":
            return np.array([goal], dtype=np.int64)
        return np.concatenate([[goal], self.grid.neighbours(goal)]).astype(np.int64)

    # ------------------------------------------------------------------ costs
    def route_length_m(self, observations: Sequence[int]) -> float:
        """Metres flown from ``start`` through ``observations`` (and back to ``return_to``)."""
        stops = [self.start, *observations]
        if self.return_to is not None:
            stops.append(self.return_to)
        if len(stops) < 2:
            return 0.0
        s = np.asarray(stops, dtype=np.int64)
        return float(self.grid.distance_m(s[:-1], s[1:], self.metric).sum())

    def cost_of(self, length_m: float, n_observations: int) -> float:
        """Planning cost of flying ``length_m`` and making ``n_observations``."""
        assert self.cost_per_m is not None  # __post_init__ sets the default
        return self.cost_per_m * length_m + self.observe_cost * n_observations

    def budget_use(self, length_m: float, n_observations: int) -> float:
        """What a route of that length with that many observations takes from the budget."""
        return self.budget_per_m * length_m + self.budget_per_observation * n_observations


def staircase(grid: FieldGrid, a: int, b: int) -> list[int]:
    """Adjacent-plot path from ``a`` to ``b`` (excluding ``a``): along the row, then the column."""
    ra, ca = grid.rowcol(a)
    rb, cb = grid.rowcol(b)
    return _staircase(grid, int(ra), int(ca), int(rb), int(cb))


def _staircase(grid: FieldGrid, ra: int, ca: int, rb: int, cb: int) -> list[int]:
    step_c = 1 if cb >= ca else -1
    step_r = 1 if rb >= ra else -1
    path = [ra * grid.cols + c for c in range(ca + step_c, cb + step_c, step_c)] if cb != ca else []
    path += [r * grid.cols + cb for r in range(ra + step_r, rb + step_r, step_r)] if rb != ra else []
    return path


@dataclass(frozen=True)
class Plan:
    """An ordered visit of observation plots.

    Attributes
    ----------
    start : int
    observations : tuple of int
        Plots to observe, in flight order.
    waypoints : tuple of int
        Every plot the route passes, from ``start`` (included) to the last observation (or the
        return plot): adjacent plots for the Manhattan metric, the stops for straight flight.
    covered_goals, dropped_goals : tuple of int
        Goals the plan covers, and goals it leaves out because the budget would not allow them.
    length_m : float
        Metres flown, return leg included.
    return_leg_m : float
        Metres of the final leg to ``return_to`` (0 without one).
    cost : float
        Planning cost: ``cost_per_m * length_m + observe_cost * len(observations)``.
    budget_used : float
    planner : str
    compute_s : float
    """

    start: int
    observations: tuple[int, ...]
    waypoints: tuple[int, ...]
    covered_goals: tuple[int, ...]
    dropped_goals: tuple[int, ...]
    length_m: float
    return_leg_m: float
    cost: float
    budget_used: float
    planner: str = ""
    compute_s: float = 0.0
    info: dict = field(default_factory=dict, compare=False)

    @property
    def is_empty(self) -> bool:
        return len(self.observations) == 0

    def check(self, task: NavigationTask) -> None:
        """Verify the plan against ``task``; raise :class:`PlanCheckError` naming the violation."""
        g = task.grid
        if self.start != task.start:
            raise PlanCheckError(f"plan starts at plot {self.start}, the task at {task.start}")
        g.check_plots(np.asarray(self.observations, dtype=np.int64), "observation plot")
        if len(set(self.observations)) != len(self.observations):
            raise PlanCheckError("plan observes some plot twice")
        covered = task.covered_by(self.observations)
        missing = set(task.goals) - set(self.dropped_goals) - covered
        if missing:
            raise PlanCheckError(f"goal {min(missing)} is neither covered nor dropped")
        if set(self.covered_goals) != covered & set(task.goals):
            raise PlanCheckError("covered_goals does not match what the observations cover")
        if set(self.dropped_goals) & covered:
            raise PlanCheckError(f"goal {min(set(self.dropped_goals) & covered)} is both dropped and covered")
        if not set(self.dropped_goals) <= set(task.goals):
            raise PlanCheckError("dropped_goals holds plots that are not goals")
        wp = list(self.waypoints)
        if not wp or wp[0] != task.start:
            raise PlanCheckError("waypoints must begin at the start plot")
        last = self.observations[-1] if self.observations else task.start
        end = task.return_to if task.return_to is not None else last
        if wp[-1] != end:
            raise PlanCheckError(f"waypoints end at plot {wp[-1]}, expected {end}")
        it = iter(wp)
        if not all(any(w == o for w in it) for o in self.observations):
            raise PlanCheckError("observations are not visited in order along the waypoints")
        shortest = task.route_length_m(self.observations)
        if task.metric == "manhattan":
            # the waypoints are the flight: each step one adjacent plot
            a, b = np.asarray(wp[:-1], dtype=np.int64), np.asarray(wp[1:], dtype=np.int64)
            steps = g.distance_m(a, b, "manhattan") if len(wp) > 1 else np.zeros(0)
            if len(wp) > 1 and np.any(g.steps(a, b) != 1):
                raise PlanCheckError("consecutive Manhattan waypoints must be adjacent plots")
            length = float(steps.sum())
        else:
            length = shortest
        if length < shortest - _TOL * max(1.0, shortest):
            raise PlanCheckError(f"length {length:.3f} m is shorter than the stops allow ({shortest:.3f} m)")
        if abs(length - self.length_m) > _TOL * max(1.0, length):
            raise PlanCheckError(f"length_m {self.length_m:.3f} but the route measures {length:.3f} m")
        cost = task.cost_of(length, len(self.observations))
        if abs(cost - self.cost) > _TOL * max(1.0, cost):
            raise PlanCheckError(f"cost {self.cost:.3f} but the route costs {cost:.3f}")
        used = task.budget_use(length, len(self.observations))
        if abs(used - self.budget_used) > _TOL * max(1.0, used):
            raise PlanCheckError(f"budget_used {self.budget_used:.3f} but the route uses {used:.3f}")
        if used > task.budget * (1 + 1e-9) + 1e-9:
            raise PlanCheckError(f"the route uses {used:.3f} of a budget of {task.budget:.3f}")


def build_plan(task: NavigationTask, observations: Sequence[int], planner: str,
               compute_s: float = 0.0, waypoints: Sequence[int] | None = None,
               **info: object) -> Plan:
    """Assemble a :class:`Plan` for ``observations`` (in order), deriving everything else."""
    obs = tuple(int(o) for o in observations)
    task.grid.check_plots(np.asarray(obs, dtype=np.int64), "observation plot")
    if waypoints is None:
        stops = [task.start, *obs] + ([task.return_to] if task.return_to is not None else [])
        if task.metric == "manhattan":
            wp = [task.start]
            # all stops are checked plots: their rows and columns at once, not leg by leg
            rows, cols = np.divmod(np.asarray(stops, dtype=np.int64), task.grid.cols)
            rc = list(zip(rows.tolist(), cols.tolist(), strict=True))
            for (ra, ca), (rb, cb) in itertools.pairwise(rc):
                wp.extend(_staircase(task.grid, ra, ca, rb, cb))
        else:
            wp = [stops[0]] + [b for a, b in itertools.pairwise(stops) if b != a]
    else:
        wp = [int(w) for w in waypoints]
    if task.metric == "manhattan" and task.grid.is_square:
        length = float(task.grid.plot_size_m * (len(wp) - 1))
    elif task.metric == "manhattan":  # adjacent steps: a plot's length along the rows, its width across
        w = np.asarray(wp, dtype=np.int64)
        length = float(task.grid.distance_m(w[:-1], w[1:], "manhattan").sum()) if len(w) > 1 else 0.0
    else:
        length = task.route_length_m(obs)
    ret = 0.0
    if task.return_to is not None:
        last = obs[-1] if obs else task.start
        ret = float(task.grid.distance_m(last, task.return_to, task.metric))
    covered = task.covered_by(obs)
    goals = set(task.goals)
    return Plan(
        start=task.start,
        observations=obs,
        waypoints=tuple(wp),
        covered_goals=tuple(sorted(covered & goals)),
        dropped_goals=tuple(sorted(goals - covered)),
        length_m=length,
        return_leg_m=ret,
        cost=task.cost_of(length, len(obs)),
        budget_used=task.budget_use(length, len(obs)),
        planner=planner,
        compute_s=compute_s,
        info=dict(info),
    )
