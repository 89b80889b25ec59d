import heapq
import itertools

import pytest

import fieldscout as fs
from fieldscout.planning import NavigationTask, plan, to_pddl

pddl = pytest.importorskip("pddl")


def _parse(tmp_path, task):
    domain, problem = to_pddl(task)
    (tmp_path / "d.pddl").write_text(domain)
    (tmp_path / "p.pddl").write_text(problem)
    return pddl.parse_domain(tmp_path / "d.pddl"), pddl.parse_problem(tmp_path / "p.pddl")


def _atoms(formula, kind="Predicate"):
    """The (name, args) literals of a conjunction, split by type."""
    parts = formula.operands if type(formula).__name__ == "And" else [formula]
    return [p for p in parts if type(p).__name__ == kind]


def _ground(domain, problem):
    """Ground every action over the problem's objects, from the parsed PDDL alone:
    (name, args, pre, add, delete, cost)."""
    objects = sorted(o.name for o in problem.objects)
    actions = []
    for act in domain.actions:
        params = [v.name for v in act.parameters]
        pre = _atoms(act.precondition)
        adds = _atoms(act.effect)
        dels = [n.argument for n in _atoms(act.effect, "Not")]
        incs = _atoms(act.effect, "Increase")
        cost = int(str(incs[0].operands[1])) if incs else 0
        for binding in itertools.product(objects, repeat=len(params)):
            env = dict(zip(params, binding, strict=True))

            def lit(p, env=env):
                return (p.name, tuple(env.get(t.name, t.name) for t in p.terms))

            actions.append((act.name, binding, {lit(p) for p in pre}, {lit(p) for p in adds},
                            {lit(p) for p in dels}, cost))
    init = {(a.name, tuple(t.name for t in a.terms)) for a in problem.init if type(a).__name__ == "Predicate"}
    goal = {(a.name, tuple(t.name for t in a.terms)) for a in _atoms(problem.goal)}
    return init, goal, actions


def test_domain_and_problem_parse_back(tmp_path):
    task = NavigationTask(grid=fs.FieldGrid(3, 4), start=0, goals=[5, 11], coverage="neighbours")
    domain, problem = _parse(tmp_path, task)
    assert {a.name for a in domain.actions} == {"goto", "observe", "mark"}
    assert len(problem.objects) == 12


def test_a_plan_found_from_the_pddl_is_valid_and_as_cheap_as_ours(tmp_path):
    grid = fs.FieldGrid(3, 4)
    task = NavigationTask(grid=grid, start=0, goals=[5, 11], coverage="neighbours")
    domain, problem = _parse(tmp_path, task)
    init, goal, actions = _ground(domain, problem)
    # uniform-cost search over the grounded task: a real planner run on the exported PDDL
    frontier = [(0, 0, frozenset(init), ())]
    seen = {}
    tie = 0
    found = None
    while frontier:
        c, _, state, path = heapq.heappop(frontier)
        if goal <= state:
            found = (c, path)
            break
        if seen.get(state, 1e18) <= c:
            continue
        seen[state] = c
        for name, args, pre, add, delete, cost in actions:
            if pre <= state:
                tie += 1
                nxt = frozenset((state - delete) | add)
                heapq.heappush(frontier, (c + cost, tie, nxt, (*path, (name, args))))
    assert found is not None
    total, steps = found
    # replay: every step applicable, goal reached
    state = set(init)
    for name, args in steps:
        act = next(a for a in actions if a[0] == name and a[1] == args)
        assert act[2] <= state
        state = (state - act[4]) | act[3]
    assert goal <= state
    ours = plan(task)
    assert total == round(10 * ours.cost)  # costs scaled by 10: the PDDL optimum equals ours
