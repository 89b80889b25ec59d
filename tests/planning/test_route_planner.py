"""The route planner's pipeline: immutable sites, one owner per goal at every step, and the
same plan for the same task in this process and in a fresh one."""

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fieldscout as fs
from fieldscout.errors import InfeasiblePlanError, InputError
from fieldscout.planning import NavigationTask, plan
from fieldscout.planning.orienteering import fit_budget
from fieldscout.planning.route_planner import Site, cover_goals, order_sites, route_plan, split_sites


def random_task(rows, cols, n, seed, **kwargs):
    grid = fs.FieldGrid(rows, cols)
    rng = np.random.default_rng(seed)
    plots = rng.choice(grid.n_plots, size=n + 1, replace=False)
    return NavigationTask(grid=grid, start=int(plots[0]), goals=plots[1:].tolist(), **kwargs)


def snapshot(sites):
    return [(s.plot, s.goals, s.options.tolist()) for s in sites]


def check_sites(task, sites):
    """Every goal has at most one responsible site; each site covers its goals from its plot."""
    assert isinstance(sites, tuple)
    owners = Counter(g for s in sites for g in s.goals)
    assert max(owners.values(), default=1) == 1, f"a goal owned twice: {owners.most_common(1)}"
    assert set(owners) <= set(task.goals)
    for s in sites:
        assert s.plot in s.options and not s.options.flags.writeable
        assert set(s.goals) <= task.covered_by([s.plot])


def test_sites_are_frozen():
    s = Site(4, (4, 5), np.array([4, 5]))
    with pytest.raises(AttributeError):
        s.plot = 3
    with pytest.raises(ValueError, match="read-only"):
        s.options[0] = 9
    assert s.at(5) == Site(5, (4, 5), np.array([4, 5])) and s.plot == 4
    with pytest.raises(InputError, match="does not cover"):
        Site(7, (4,), np.array([4]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(rows=st.integers(1, 9), cols=st.integers(2, 9), data=st.data())
def test_no_value_of_the_pipeline_is_ever_changed(rows, cols, data):
    """A rejected trial leaves the kept sites as they were (indeed nothing the pipeline has
    produced changes later), every goal has at most one owner at every step, and the plan
    passes its check."""
    grid = fs.FieldGrid(rows, cols)
    n = grid.n_plots
    start = data.draw(st.integers(0, n - 1))
    goals = data.draw(st.lists(st.integers(0, n - 1), unique=True, min_size=1, max_size=min(n, 14)))
    task = NavigationTask(
        grid=grid, start=start, goals=goals,
        values=data.draw(st.lists(st.floats(0.01, 10), min_size=len(goals), max_size=len(goals))),
        coverage=data.draw(st.sampled_from(["self", "neighbours"])),
        metric=data.draw(st.sampled_from(["manhattan", "euclidean"])),
        return_to=data.draw(st.one_of(st.none(), st.integers(0, n - 1))),
        budget=data.draw(st.one_of(st.just(float("inf")), st.floats(0, 120))),
    )
    seen = []

    def trace(step, sites):
        check_sites(task, sites)
        seen.append((step, sites, snapshot(sites)))

    try:
        p = route_plan(task, trace=trace)
    except InfeasiblePlanError:
        assert task.budget_use(task.route_length_m([]), 0) > task.budget
        return
    p.check(task)
    assert [s for s, *_ in seen][:2] == ["cover", "order"] and seen[-1][0] == "fit"
    for step, sites, before in seen:
        assert snapshot(sites) == before, f"the {step} value changed after it was made"
    assert list(p.observations) == [s.plot for s in seen[-1][1]]


def test_rejected_split_trials_leave_the_kept_sites_alone():
    """The paper-size instances where the old planner's trials altered its kept solution."""
    rejected = 0
    for seed in range(5):
        task = random_task(17, 25, 21, seed, coverage="neighbours")
        kept = order_sites(task, cover_goals(task))
        before = snapshot(kept)
        trials = []
        out = split_sites(task, kept, lambda step, sites, trials=trials: trials.append(sites))
        assert snapshot(kept) == before
        check_sites(task, out)
        for t in trials:
            check_sites(task, t)
        rejected += sum(t is not out for t in trials)
    assert rejected > 0  # the test saw rejections


def test_fit_budget_returns_new_sites_and_leaves_its_input():
    task = random_task(20, 20, 30, 1, coverage="neighbours", budget=80.0, return_to=0)
    sites = order_sites(task, cover_goals(task))
    before = snapshot(sites)
    fitted = fit_budget(task, sites)
    assert snapshot(sites) == before
    check_sites(task, fitted)
    plots = [s.plot for s in fitted]
    assert task.budget_use(task.route_length_m(plots), len(plots)) <= task.budget + 1e-9
    assert len(fitted) < len(sites)


@pytest.mark.parametrize("coverage", ["self", "neighbours"])
def test_large_budgeted_plans_fit(coverage):
    """Above 60 sites the drops re-optimise by local moves; the plan must still fit."""
    task = random_task(40, 40, 150, 2, coverage=coverage, budget=900.0, return_to=0)
    p = plan(task)
    p.check(task)
    assert p.dropped_goals and p.budget_used <= 900.0 + 1e-6


# the same plans in a fresh process: Python's hash seed, numba's cache and import order vary
_CASES = [(30, 30, 80, "self", None), (30, 30, 80, "neighbours", 0), (60, 60, 400, "self", 0),
          (60, 60, 400, "neighbours", None)]
_SCRIPT = """
import json, sys
import numpy as np
import fieldscout as fs
from fieldscout.planning import NavigationTask, plan
out = []
for rows, cols, n, coverage, ret in json.loads(sys.argv[1]):
    grid = fs.FieldGrid(rows, cols)
    plots = np.random.default_rng(11).choice(grid.n_plots, size=n + 1, replace=False)
    task = NavigationTask(grid=grid, start=int(plots[0]), goals=plots[1:].tolist(), coverage=coverage,
                          return_to=ret)
    out.append(list(plan(task).observations))
print(json.dumps(out))
"""


def _plans_here():
    out = []
    for rows, cols, n, coverage, ret in _CASES:
        grid = fs.FieldGrid(rows, cols)
        plots = np.random.default_rng(11).choice(grid.n_plots, size=n + 1, replace=False)
        task = NavigationTask(grid=grid, start=int(plots[0]), goals=plots[1:].tolist(), coverage=coverage,
                              return_to=ret)
        first = plan(task)
        first.check(task)
        assert plan(task).observations == first.observations  # twice in this process
        out.append(list(first.observations))
    return out


def test_same_task_same_plan_here_and_in_a_fresh_process():
    here = _plans_here()
    src = str(Path(fs.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")]),
           "PYTHONHASHSEED": "12345"}
    res = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(_CASES)], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    assert json.loads(res.stdout.strip().splitlines()[-1]) == here
