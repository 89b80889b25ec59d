"""The paper's planner: the navigation task as a classical planning problem with action costs,
solved by Serialized Iterated Width (Lipovetzky & Geffner 2012) from LAPKT, the paper's toolkit.

Needs the optional extra ``fieldscout[lapkt]``. STRIPS encoding, through LAPKT's Python API:

* atoms ``at(p)`` for each plot and ``covered(g)`` for each goal;
* ``goto(p, q)`` for 4-neighbours p, q: pre ``at(p)``; add ``at(q)``, delete ``at(p)``; cost = one
  move (``cost_per_m`` times the plot's length along the rows, its width across them);
* ``observe(p)`` for each plot that covers some goal: pre ``at(p)``; add ``covered(g)`` for every
  goal it covers (the plot itself, and its neighbours under neighbour coverage); cost
  ``observe_cost``;
* goal: every ``covered(g)`` (and ``at(return_to)`` when a return leg is asked for).

SIW knows no numeric budget. As the paper prunes states over the distance limit, the plan found
is cut after the last observation that still fits the budget.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import FieldscoutError, InputError
from .task import NavigationTask, Plan, build_plan

__all__ = ["siw_available", "siw_plan"]


def siw_available() -> bool:
    """Whether the ``lapkt`` extra is installed."""
    try:
        from lapkt.core.lib import planner  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """LAPKT's C++ core prints to file descriptor 1: send it to /dev/null meanwhile."""
    import sys

    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def siw_plan(task: NavigationTask, *, iw_bound: int = 2, time_limit_s: float | None = None) -> Plan:
    """Plan ``task`` with LAPKT's SIW (see the module docstring)."""
    if not siw_available():
        raise InputError("planner 'siw' needs the optional extra: pip install 'fieldscout[lapkt]'")
    del time_limit_s  # SIW runs to completion; kept for a uniform planner signature
    t0 = time.perf_counter()
    grid = task.grid
    if not task.goals:
        return build_plan(task, [], "siw", time.perf_counter() - t0)
    n = grid.n_plots
    goal_atom = {g: n + i for i, g in enumerate(task.goals)}
    assert task.cost_per_m is not None  # NavigationTask sets the default
    actions: list[tuple[str, int, list[tuple[int, bool]], float]] = []
    for edges, side in ((grid.edges_along_rows(), grid.plot_length_m), (grid.edges_across_rows(), grid.plot_width_m)):
        move_cost = task.cost_per_m * side
        for a, b in edges.tolist():
            for u, v in ((a, b), (b, a)):
                actions.append((f"goto_{u}_{v}", u, [(v, False), (u, True)], move_cost))
    observable = sorted({int(c) for g in task.goals for c in task.candidates(g)})
    for plot in observable:
        effects = [(goal_atom[int(g)], False) for g in task.covers(plot)]
        actions.append((f"observe_{plot}_{plot}", plot, effects, task.observe_cost))
    goal = [(goal_atom[g], False) for g in task.goals]
    if task.return_to is not None:
        goal.append((task.return_to, False))
    atoms = [f"at_{p}" for p in range(n)] + [f"covered_{g}" for g in task.goals]
    steps = _solve_isolated(atoms, actions, task.start, goal, int(iw_bound))
    waypoints = [task.start]
    observations: list[int] = []
    observed_at: list[int] = []  # index in waypoints of each observation
    for step in steps:
        kind, u, v = step.split("_")
        if kind == "goto":
            waypoints.append(int(v))
        elif int(u) not in observations:
            observations.append(int(u))
            observed_at.append(len(waypoints) - 1)
    return _cut_to_budget(task, observations, observed_at, waypoints, time.perf_counter() - t0)


def _run_siw(atoms, actions, start, goal, iw_bound, conn) -> None:
    """In the child process: encode, solve, send the plan's steps back, exit at once."""
    try:
        from lapkt.core.lib import planner as lapkt_planner

        p = lapkt_planner.SIW_Planner()
        for name in atoms:
            p.add_atom(name)
        p.create_negated_fluents()  # sizes LAPKT's negation table; no negated fluents are used
        for idx, (name, pre, effects, cost) in enumerate(actions):
            p.add_action(name, False)
            p.add_precondition(idx, [(pre, False)])
            p.add_effect(idx, effects)
            p.set_cost(idx, cost)
        p.finalize_actions()
        p.set_init([(start, False)])
        p.set_goal(goal)
        with tempfile.TemporaryDirectory(prefix="fieldscout-siw-") as tmp:
            plan_file = Path(tmp) / "plan.ipc"
            p.plan_filename = str(plan_file)
            p.log_filename = str(Path(tmp) / "siw.log")
            p.iw_bound = iw_bound
            with _quiet_stdout():
                p.setup(True)
                p.solve()
            text = plan_file.read_text() if plan_file.exists() else None
        conn.send(text)
    except BaseException as exc:  # report, never hang the parent
        conn.send(exc)
    finally:
        conn.close()
        os._exit(0)  # LAPKT's destructors corrupt the heap: skip them


def _solve_isolated(atoms, actions, start, goal, iw_bound) -> list[str]:
    """Run SIW in a forked child: LAPKT frees its planners twice (a crash at the second
    planner's teardown, seen with lapkt 0.2.1), and a large task's gigabyte goes with the child."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_run_siw, args=(atoms, actions, start, goal, iw_bound, send), daemon=True)
    child.start()
    send.close()
    try:
        result = recv.recv()
    except EOFError:
        result = None
    child.join()
    if isinstance(result, BaseException):
        raise FieldscoutError(f"SIW failed: {result}") from result
    if result is None:
        raise FieldscoutError(f"SIW found no plan for the navigation task (child exit code {child.exitcode})")
    return [line.strip().strip("()").lower() for line in result.splitlines() if line.strip()]


def _cut_to_budget(task: NavigationTask, observations: list[int], observed_at: list[int],
                   waypoints: list[int], elapsed: float) -> Plan:
    """SIW's flown path, cut after the last observation whose route still fits the budget."""
    if observations:  # the path after the last observation only matters for the return leg
        waypoints = waypoints[: observed_at[-1] + 1]
    for k in range(len(observations), -1, -1):
        cut = waypoints[: observed_at[k - 1] + 1] if k else [task.start]
        trial = build_plan(task, observations[:k], "siw", elapsed, waypoints=_with_return(task, cut))
        if trial.budget_used <= task.budget + 1e-9:
            return trial
    return trial


def _with_return(task: NavigationTask, waypoints: list[int]) -> list[int]:
    from .task import staircase

    if task.return_to is None or waypoints[-1] == task.return_to:
        return waypoints
    return [*waypoints, *staircase(task.grid, waypoints[-1], task.return_to)]
