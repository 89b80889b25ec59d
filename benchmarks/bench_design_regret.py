"""What not knowing the field's coupling costs a fixed design ("The map learns the field").

Issue 9 asks a learning mission, which starts from beta = 1 and does not know whether the field
is M1 (isotropic, beta 2) or M2 (beta_t 4 along the tillage rows, beta_o 1), to map within 0.01
CES of the mission that knows the true prior. The true-prior survey flies the best design for
its model (at 60 kJ a different family for each: M1 rows with staggered steps, M2 dense
columns). This measures what the best *single* design loses, on either model, against the
design that model would choose: the regret a mission pays when it picks its design before its
photos tell M1 from M2. A design chosen with the maps made under the true model, so the
regrets below are before any learning error.

For the paper's 17 x 25 field (energy model, launch bottom-left, no sampling limit) at 20 and
60 kJ:

1. Every catalogue design (:func:`candidate_designs`), fitted to the budget in both flight
   orders (:func:`fit_to_budget`), distinct plot sets only.
2. Screen: realised CES of each on ``--screen`` fields of each model (the MPM map under the
   true model, :func:`design_ces`); keep the ``--keep`` designs of least maximum regret and
   each model's ``--keep`` best.
3. Choose, on ``--select`` new fields of each model, each model's best kept design and the
   kept design of least maximum regret over M1 and M2.
4. Score the chosen designs on ``--test`` other new fields; per model, regret = that model's
   chosen best design's CES minus this design's (paired, mean +- SE over the fields).

Run: ``python benchmarks/bench_design_regret.py [--screen 24] [--keep 12] [--select 96] [--test 96]``
(about 3 minutes on one core).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fieldscout as fs
from fieldscout.costs import energy_cost_model
from fieldscout.mission import default_launch
from fieldscout.strategies.designs import ORDERS, candidate_designs, design_ces, fit_to_budget

GRID = fs.FieldGrid(17, 25)
FIELD_SEED = 31_415


def fitted_designs(budget: float) -> tuple[list[str], list[list[int]]]:
    """Each catalogue design in each flight order fitted to ``budget``, distinct plot sets."""
    cm = energy_cost_model()
    launch = default_launch(*GRID.shape)
    names, sets, seen = [], [], set()
    for design in candidate_designs(GRID):
        for order in ORDERS:
            plots = fit_to_budget(design, cm, budget, launch, launch, GRID.n_plots, GRID, order=order)
            key = tuple(sorted(plots))
            if plots and key not in seen:
                seen.add(key)
                names.append(f"{design.name} ({order})")
                sets.append(plots)
    return names, sets


def scores(models: dict[str, fs.mrf.PairwiseMRF], sets: list[list[int]], n: int, seed: int) -> dict[str, np.ndarray]:
    """Realised CES, (designs, fields), per model, on ``n`` fields drawn from it."""
    out = {}
    for name, model in models.items():
        truths = model.sample(n, seed=seed)
        out[name] = np.array([design_ces(model, plots, truths, on_nonconvergence="ignore") for plots in sets])
    return out


def paired(test: dict[str, np.ndarray], best: dict[str, int], k: str, j: int) -> str:
    """Model ``k``'s best kept design minus design ``j``, mean +- SE over the test fields."""
    d = test[k][best[k]] - test[k][j]
    return f"{d.mean():.4f} +- {d.std(ddof=1) / np.sqrt(d.size):.4f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--screen", type=int, default=24, help="fields per model to screen every design on")
    ap.add_argument("--keep", type=int, default=12, help="designs kept for the test (least regret, each model's best)")
    ap.add_argument("--select", type=int, default=96, help="new fields per model to choose among the kept designs on")
    ap.add_argument("--test", type=int, default=96, help="other new fields per model to score the chosen designs on")
    args = ap.parse_args()
    models = {"M1": fs.mrf.m1(GRID, beta=2.0), "M2": fs.mrf.m2(GRID)}
    print("| budget | design of least maximum regret | its photos | regret on M1 | regret on M2 | "
          "M1's best | its regret on M2 | M2's best | its regret on M1 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for budget in (20_000.0, 60_000.0):
        t0 = time.perf_counter()
        names, sets = fitted_designs(budget)
        screen = {k: v.mean(axis=1) for k, v in scores(models, sets, args.screen, FIELD_SEED).items()}
        regret = np.max([screen[k].max() - screen[k] for k in models], axis=0)
        kept = set(np.argsort(regret, kind="stable")[: args.keep].tolist())
        for k in models:
            kept |= set(np.argsort(-screen[k], kind="stable")[: args.keep].tolist())
        idx = sorted(kept)
        # chosen on one set of fields, scored on another: chosen and scored on the same fields,
        # the regrets would come out optimistic
        chosen = scores(models, [sets[i] for i in idx], args.select, FIELD_SEED + 1)
        best = {k: int(np.argmax(chosen[k].mean(axis=1))) for k in models}
        worst = np.max([chosen[k][best[k]].mean() - chosen[k].mean(axis=1) for k in models], axis=0)
        j = int(np.argmin(worst))
        test = scores(models, [sets[i] for i in idx], args.test, FIELD_SEED + 2)
        print(f"| {budget / 1000:g} kJ | {names[idx[j]]} | {len(sets[idx[j]])} | {paired(test, best, 'M1', j)} | "
              f"{paired(test, best, 'M2', j)} | {names[idx[best['M1']]]} | {paired(test, best, 'M2', best['M1'])} | "
              f"{names[idx[best['M2']]]} | {paired(test, best, 'M1', best['M2'])} | "
              f" ({time.perf_counter() - t0:.0f} s, {len(sets)} designs, {len(idx)} kept)", flush=True)


if __name__ == "__main__":
    main()
