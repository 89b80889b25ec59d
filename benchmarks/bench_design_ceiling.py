"""How much can any fixed photo set beat the best systematic design? ("Plan the whole budget").

Issue 10 asks the survey for +0.020 CES over the best systematic design under the energy cost
model. With the prior known, the survey's gain is mostly in where its photos go, not in reacting
to them (re-planning every 1-4 photos did not pay: ``docs/reproduction.md``). So this measures
the most a *non-adaptive* set of the same cost can win here.

For M1 and M2 on the paper's 17 x 25 field (energy model, launch bottom-left, sampling limit
0.5) at 20 and 60 kJ:

1. ``D`` = :func:`~fieldscout.strategies.designs.best_design` for the budget.
2. Local search from ``D``, on ``--tune`` fields sampled from the prior. A move shifts one photo
   to a plot at most two away (probability 0.7) or to any unobserved plot. It is kept only if
   the tuning fields' mean expected CES rises (:func:`design_scores`, the sum of max-marginals)
   and the set still fits the budget. Fit is checked by cheapest insertion into the tour, and
   failing that by a 2-opt/Or-opt polish, return leg included. The photo count stays that of
   ``D``.
3. Paired difference (found set - ``D``) on ``--test`` other fields: expected and realised CES,
   mean +- SE.

A lower bound on the ceiling (a local optimum, not a proven one). Use enough tuning fields: on
16 the search finds +0.007 to +0.017 that does not survive on new fields (overfitting). From 256,
the tuning and test gains agree.

Run: ``python benchmarks/bench_design_ceiling.py [--tune 256] [--evals 1000] [--test 512]``
(about 4 minutes a case on one core with the defaults).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fieldscout as fs
from fieldscout.costs import BUDGET_TOL, energy_cost_model
from fieldscout.mission import default_launch
from fieldscout.strategies.coverage import _shorten, route_budget
from fieldscout.strategies.designs import ChosenDesign, best_design, design_scores

GRID = fs.FieldGrid(17, 25)
CM = energy_cost_model()
MODELS = {"M1": fs.mrf.m1, "M2": fs.mrf.m2}
BUDGETS = (20_000.0, 60_000.0)


def _scores(model: fs.mrf.PairwiseMRF, plots: list[int], fields: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return design_scores(model, np.sort(np.asarray(plots, dtype=np.int64)), fields, on_nonconvergence="ignore")


def _cheapest_insertion(tour: list[int], plot: int, start: int, launch: int) -> list[int]:
    stops = np.asarray([start, *tour, launch])
    a, b = stops[:-1], stops[1:]
    extra = (GRID.distance_m(a, plot, CM.metric) + GRID.distance_m(plot, b, CM.metric)
             - GRID.distance_m(a, b, CM.metric))
    i = int(np.argmin(extra))
    return [*tour[:i], plot, *tour[i:]]


def local_search(model: fs.mrf.PairwiseMRF, budget: float, tune: int, evals: int, seed: int
                 ) -> tuple[ChosenDesign, list[int], float, int]:
    """The best design for ``budget`` and the set the search ends on, with its tuning gain and
    the moves it kept."""
    launch = default_launch(*GRID.shape)
    design = best_design(model, CM, budget, launch, launch, GRID.n_plots // 2)
    fields = model.sample(tune, seed=seed)
    rng = np.random.default_rng(seed)
    rows, cols = GRID.shape
    photos = [int(p) for p in design.plots]
    tour = list(photos)
    observed = np.zeros(GRID.n_plots, dtype=bool)
    observed[photos] = True
    start_value = value = float(_scores(model, photos, fields)[0].mean())
    kept = tried = 0
    while tried < evals:
        i = int(rng.integers(len(photos)))
        old = photos[i]
        if rng.random() < 0.7:
            r, c = divmod(old, cols)
            dr, dc = rng.integers(-2, 3, size=2)
            if (dr, dc) == (0, 0) or not (0 <= r + dr < rows and 0 <= c + dc < cols):
                continue
            new = int((r + dr) * cols + c + dc)
        else:
            new = int(rng.choice(np.flatnonzero(~observed & model.mask)))
        if observed[new] or not model.mask[new]:
            continue
        tried += 1
        candidate = [*photos[:i], new, *photos[i + 1:]]
        trial = float(_scores(model, candidate, fields)[0].mean())
        if trial <= value:
            continue
        new_tour = _cheapest_insertion([p for p in tour if p != old], new, launch, launch)
        if route_budget(GRID, CM, launch, new_tour, launch) > budget + BUDGET_TOL:
            new_tour = _shorten(GRID, CM, launch, new_tour, launch)
            if route_budget(GRID, CM, launch, new_tour, launch) > budget + BUDGET_TOL:
                continue
        photos, tour, value = candidate, new_tour, trial
        observed[old], observed[new] = False, True
        kept += 1
    return design, tour, value - start_value, kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tune", type=int, default=256, help="fields the search is tuned on (default 256)")
    parser.add_argument("--evals", type=int, default=1000, help="moves tried per case (default 1000)")
    parser.add_argument("--test", type=int, default=512, help="fields the sets are compared on (default 512)")
    parser.add_argument("--seed", type=int, default=2026, help="tuning fields and moves (test fields: seed + 1)")
    args = parser.parse_args()
    print(f"{'case':<12} {'design (photos)':<34} {'moves kept':>10} {'tuning gain':>12} "
          f"{'test: expected CES':>20} {'test: realised CES':>20} {'s':>6}   target")
    for name, build in MODELS.items():
        model = build(GRID)
        test = model.sample(args.test, seed=args.seed + 1)
        for budget in BUDGETS:
            t0 = time.perf_counter()
            design, found, gain, kept = local_search(model, budget, args.tune, args.evals, args.seed)
            (e0, r0), (e1, r1) = _scores(model, list(design.plots), test), _scores(model, found, test)
            de, dr = e1 - e0, r1 - r0
            se = np.sqrt(args.test)
            print(f"{name} {budget / 1000:.0f} kJ    {design.name + f' ({design.photos})':<34} {kept:>10} "
                  f"{gain:>+12.4f} {de.mean():>+11.4f} ± {de.std(ddof=1) / se:.4f} "
                  f"{dr.mean():>+11.4f} ± {dr.std(ddof=1) / se:.4f} {time.perf_counter() - t0:>6.0f}   "
                  "the survey's floor over the design: +0.020", flush=True)


if __name__ == "__main__":
    main()
