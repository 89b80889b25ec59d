"""Compile (or load from numba's cache) every numeric kernel before a mission's clock starts.

The first call of a numba kernel compiles it (15-30 s after an install, once; a fraction of a
second to load from the on-disk cache after). A mission calls :func:`compile_kernels` before it
starts timing its decisions, and reports that time apart as ``compile_s``, so that the decision
latencies are what the UAV will see in flight.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..costs import get_cost_model
from ..grid import FieldGrid
from ..mrf.fitting import fit_parameters
from ..mrf.model import m1
from ..planning import NavigationTask, plan
from ..quality import expected_gain
from ..strategies import MissionView, Survey
from ..strategies.survey import compile_large_field_kernels

__all__ = ["compile_kernels", "compiled_signatures"]

log = logging.getLogger(__name__)

_done = False


def compile_kernels() -> float:
    """Run every kernel once on a tiny problem; return the seconds it took (0 once done)."""
    global _done
    if _done:
        return 0.0
    t0 = time.perf_counter()
    grid = FieldGrid(6, 9)
    for k in (4, 3):  # the unrolled K = 4 kernel and the generic one
        post = m1(grid, n_classes=k).posterior({0: 1, 20: 2})
        post = post.observe({40: 0}, local_half=3)
        expected_gain(post)
    goals = tuple(range(1, 54, 3))
    for coverage in ("neighbours", "self"):
        for metric in ("manhattan", "euclidean"):
            plan(NavigationTask(grid, 0, goals, coverage=coverage, metric=metric, return_to=0))
    big = FieldGrid(10, 10)  # beyond the small-instance ordering engine
    plan(NavigationTask(big, 0, tuple(range(1, 100)), coverage="self"))
    model = m1(grid)
    photos = {0: 1, 7: 2, 20: 2, 33: 0, 40: 3, 47: 1, 52: 2, 26: 1}
    fit_parameters(model, photos, max_steps=1)  # the learner's kernels
    for cost_name, budget in (("paper", 60.0), ("energy", 3000.0)):  # the survey's, under both cost models
        for learning in (False, True):
            view = MissionView(grid, model, model.posterior({}), 0, 0, budget, get_cost_model(cost_name), 20,
                               np.random.default_rng(0), learning=learning)
            survey = Survey(samples=2)
            survey.start(view)
            first = survey.next_plots(view)
            seen = {p: 1 for p in first[:2]}
            view = MissionView(grid, model, model.posterior(seen), first[1] if len(first) > 1 else 0, 0,
                               budget / 2, get_cost_model(cost_name), 20, np.random.default_rng(0),
                               tuple(seen), learning=learning)
            survey.next_plots(view)
    compile_large_field_kernels()
    _done = True
    seconds = time.perf_counter() - t0
    log.info("numeric kernels ready in %.2f s", seconds)
    return seconds


def compiled_signatures() -> dict[str, list[str]]:
    """Every numba kernel of fieldscout loaded so far, with the signatures compiled for it.

    Taken before and after a mission, it shows exactly what the mission compiled (the tests
    require nothing once :func:`compile_kernels` has run)."""
    import sys

    from numba.core.registry import CPUDispatcher

    out: dict[str, list[str]] = {}
    for name, module in list(sys.modules.items()):
        if name.startswith("fieldscout"):
            for attr, value in vars(module).items():
                if isinstance(value, CPUDispatcher):
                    out[f"{name}.{attr}"] = sorted(map(str, value.signatures))
    return out
