"""Exact (or best-known) routes by OR-Tools CP-SAT: the oracle for tests and benchmarks.

Needs the ``test`` extra (``ortools``). Models the whole task: which plots to observe (any plot
that covers some goal), the order (a circuit through start, observed plots and a closing
node), the coverage of every goal, and the cost ``cost_per_m * metres + observe_cost * obs``.
No budget: it answers "how short can the route covering all goals be".
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from ..errors import InputError
from .task import NavigationTask, Plan, build_plan

__all__ = ["cpsat_plan"]

_SCALE = 1000  # CP-SAT works in integers: costs are scaled and rounded


def cpsat_plan(task: NavigationTask, *, time_limit_s: float = 10.0, workers: int = 2,
               hint: Plan | None = None) -> Plan:
    """Minimum-cost covering route; ``plan.info["optimal"]`` says whether it was proven.

    ``hint``: a known covering route (without return leg handling) to start the search from.
    """
    try:
        from ortools.sat.python import cp_model
    except ImportError:
        raise InputError("the CP-SAT oracle needs ortools: pip install 'fieldscout[test]'") from None
    t0 = time.perf_counter()
    grid = task.grid
    cand = sorted({int(c) for g in task.goals for c in task.candidates(g)} - {task.start})
    start_covers = task.covered_by([task.start])
    nodes = [task.start, *cand]
    closing = len(nodes)  # the node after the last observation: return plot, or a free end
    n = closing + 1
    pts = np.asarray(nodes, dtype=np.int64)
    d = grid.distance_m(pts[:, None], pts[None, :], task.metric) * task.cost_per_m
    ret = (grid.distance_m(pts, task.return_to, task.metric) * task.cost_per_m
           if task.return_to is not None else np.zeros(len(nodes)))
    m = cp_model.CpModel()
    arcs: list[tuple[int, int, cp_model.LiteralT]] = []
    cost: list[tuple[float, cp_model.IntVar]] = []
    lit: dict[tuple[int, int], cp_model.IntVar] = {}
    visit = [m.new_bool_var(f"v{i}") for i in range(1, closing)]  # visit[i - 1]: node i is observed
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            if i == closing and j != 0:
                continue  # the closing node leads back to the start only
            if j == 0 and i != closing:
                continue
            x = m.new_bool_var(f"x{i}_{j}")
            lit[i, j] = x
            arcs.append((i, j, x))
            if j == closing:
                cost.append((ret[i], x))
            elif i != closing:
                cost.append((d[i, j], x))
    for i in range(1, closing):
        arcs.append((i, i, visit[i - 1].Not()))
    m.add_circuit(arcs)
    observe_start = m.new_bool_var("observe_start")  # observing the start plot itself
    for g in task.goals:
        options = [visit[cand.index(c)] for c in task.candidates(g).tolist() if c in cand]
        if g in start_covers:
            options.append(observe_start)
        m.add_bool_or(options)
    terms = [round(c * _SCALE) * x for c, x in cost]
    terms += [round(task.observe_cost * _SCALE) * v for v in visit]
    terms.append(round(task.observe_cost * _SCALE) * observe_start)
    m.minimize(sum(terms))
    if hint is not None:
        stops = [0, *[nodes.index(o) for o in hint.observations if o != task.start], closing]
        used = set(itertools.pairwise(stops)) | {(closing, 0)}
        for key, x in lit.items():
            m.add_hint(x, key in used)
        for i in range(1, closing):
            m.add_hint(visit[i - 1], i in stops)
        m.add_hint(observe_start, task.start in hint.observations)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit_s)
    solver.parameters.num_workers = int(workers)
    status = solver.Solve(m)
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        raise InputError(f"CP-SAT found no route within {time_limit_s} s")
    order, here = [], 0
    while True:
        nxt = next(j for (i, j), x in lit.items() if i == here and solver.Value(x))
        if nxt == closing:
            break
        order.append(nodes[nxt])
        here = nxt
    if solver.Value(observe_start):
        order = [task.start, *order]
    return build_plan(task, order, "cpsat", time.perf_counter() - t0,
                      optimal=status == cp_model.OPTIMAL, bound=solver.BestObjectiveBound() / _SCALE)
