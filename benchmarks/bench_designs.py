"""Today's lattice rule against the best systematic design for the budget ("Plan the whole budget").

For M1 and M2 on the paper's 17 x 25 field (K = 4, launch bottom-left, sampling limit 0.5), at
paper budgets 600 / 1000 / 1500 / 4500 m and energy budgets 20 / 40 / 60 kJ: for today's rule
(``densest-whole``) and for :func:`~fieldscout.strategies.designs.best_design`, the photos, the
budget used (return leg included), the CES of the final map on ``--fields`` fields sampled with
a seed other than the ranking's (mean +- SE), the same on the outer two-plot ring of the field,
the paired difference best - today, the design chosen and the ranking time. The CES of a fixed
design needs no flight: the map is the MPM of ``model.posterior({plot: truth[plot]})``;
``--check`` confirms on a few cases that ``run_mission`` flies exactly those plots.

Ranking times are wall seconds and process CPU seconds (the two differ on a shared machine).
``--large`` also times one ranking per cost model on a 100 x 100 field.

Run: ``python benchmarks/bench_designs.py [--fields 30] [--samples 16] [--check] [--large]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fieldscout as fs
from fieldscout.costs import energy_cost_model, paper_cost_model
from fieldscout.mission import default_launch, run_mission
from fieldscout.strategies import StrategyBase
from fieldscout.strategies import designs as D
from fieldscout.strategies.coverage import edge_mask

CASES = [(paper_cost_model(), b) for b in (600.0, 1000.0, 1500.0, 4500.0)] + \
        [(energy_cost_model(), b) for b in (20_000.0, 40_000.0, 60_000.0)]


class FixedPlan(StrategyBase):
    """A strategy that flies one given list of plots (to check the mission flies the design)."""

    name = "fixed"

    def __init__(self, plots: list[int]):
        self.plots = list(plots)

    def start(self, view: object) -> None:
        self._done = False

    def next_plots(self, view: object) -> list[int]:
        if self._done:
            return []
        self._done = True
        return self.plots


def ring_mask(grid: fs.FieldGrid, width: int = 2) -> np.ndarray:
    """The outer ``width`` plots of the field, where weeds often enter from the margins."""
    return edge_mask(grid, width=width)


def mean_se(x: np.ndarray) -> str:
    return f"{x.mean():.3f} +- {x.std(ddof=1) / np.sqrt(x.size):.3f}"


def check_missions(model: fs.mrf.PairwiseMRF, truths: np.ndarray, launch: int, max_obs: int) -> None:
    """Fly the chosen designs and today's lattice through ``run_mission``; compare."""
    for cm, budget in ((paper_cost_model(), 600.0), (energy_cost_model(), 60_000.0)):
        best = D.best_design(model, cm, budget, launch, launch, max_obs)
        name, today = D.densest_whole(model, cm, budget, launch, launch, max_obs)
        same_path, worst = True, 0.0
        for truth in truths[:3]:
            flown = run_mission(truth, model, FixedPlan(list(best.plots)), cm, budget)
            lattice = run_mission(truth, model, fs.strategies.Lattice(rule="densest-whole"), cm, budget)
            same_path &= flown.path == list(best.plots) and lattice.path == today
            offline = D.design_ces(model, best.plots, truth[None])[0]
            worst = max(worst, abs(flown.summary["ces"] - offline))
        print(f"  check {model.name} {cm.name} {budget:g}: run_mission flies the chosen design and today's "
              f"lattice ({name}) plot for plot: {same_path}; |CES mission - CES offline| <= {worst:.4f} "
              f"(the mission updates BP in windows)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=30, help="test fields per model (default 30)")
    ap.add_argument("--samples", type=int, default=16, help="fields the ranking samples (default 16)")
    ap.add_argument("--seed", type=int, default=2024, help="seed of the test fields (the ranking uses 0)")
    ap.add_argument("--check", action="store_true", help="also fly a few cases through run_mission")
    ap.add_argument("--large", action="store_true", help="also time rankings on a 100 x 100 field")
    args = ap.parse_args()
    grid = fs.FieldGrid(17, 25)
    launch = default_launch(*grid.shape)
    max_obs = int(np.floor(0.5 * grid.n_plots + 1e-9))
    ring = ring_mask(grid)
    warm = fs.mrf.m1(fs.FieldGrid(4, 4))
    D.best_design(warm, paper_cost_model(), 30.0, 12, 12, 8, samples=2)  # compile the BP kernels
    D.clear_design_cache()
    print(f"17 x 25, K=4, launch bottom-left, sampling limit {max_obs} photos; ranking on {args.samples} "
          f"fields (seed 0), CES on {args.fields} other fields (seed {args.seed}); ring = outer 2 plots "
          f"({int(ring.sum())} plots)")
    head = (f"{'model':<5} {'budget':>8} {'rule':<6} {'design':<30} {'photos':>6} {'used':>8} "
            f"{'CES':>15} {'ring CES':>15} ranking s")
    for make in (fs.mrf.m1, fs.mrf.m2):
        model = make(grid)
        truths = model.sample(args.fields, seed=args.seed)
        t0, c0 = time.perf_counter(), time.process_time()
        D._sampled_fields(model, D._model_key(model), args.samples, 0)
        print(f"\n{model!r}: sampling the {args.samples} ranking fields took {time.perf_counter() - t0:.2f} s "
              f"({time.process_time() - c0:.2f} s CPU; once per model)")
        print(head)
        for cm, budget in CASES:
            t0, c0 = time.perf_counter(), time.process_time()
            best = D.best_design(model, cm, budget, launch, launch, max_obs, samples=args.samples)
            rank_s, rank_cpu = time.perf_counter() - t0, time.process_time() - c0
            t0 = time.perf_counter()
            D.best_design(model, cm, budget, launch, launch, max_obs, samples=args.samples)
            cached_us = 1e6 * (time.perf_counter() - t0)
            today = D.best_design(model, cm, budget, launch, launch, max_obs, samples=args.samples,
                                  rule="densest-whole")
            scores = {}
            for label, chosen in (("today", today), ("best", best)):
                maps = D.design_maps(model, chosen.plots, truths)
                t = truths.reshape(maps.shape)
                hit = maps == t
                scores[label] = (hit.mean(axis=1), hit[:, ring].mean(axis=1))
                unit = f"{chosen.budget_used / (1000 if cm.name == 'energy' else 1):.1f}" + \
                    (" kJ" if cm.name == "energy" else " m")
                design = f"{chosen.name} ({chosen.order[:3]})"
                timing = f"{rank_s:>5.2f} ({rank_cpu:.2f} CPU)" if label == "best" else ""
                print(f"{model.name:<5} {budget / (1000 if cm.name == 'energy' else 1):>6g}"
                      f"{'kJ' if cm.name == 'energy' else ' m'} {label:<6} {design:<30} {chosen.photos:>6} "
                      f"{unit:>8} {mean_se(scores[label][0]):>15} {mean_se(scores[label][1]):>15} {timing}")
            diff = scores["best"][0] - scores["today"][0]
            diff_ring = scores["best"][1] - scores["today"][1]
            print(f"{'':<15}best - today: CES {mean_se(diff)}, ring {mean_se(diff_ring)}; expected CES "
                  f"(ranking fields) {best.expected_ces:.3f} vs {today.expected_ces:.3f}; "
                  f"{best.fitted} fitted designs, {best.scored} scored; cached call {cached_us:.0f} us")
        if args.check:
            check_missions(model, truths, launch, max_obs)
    if args.large:
        time_large()


def time_large() -> None:
    """One ranking per cost model on a 100 x 100 M1 field (coarse catalogue, fewer fields)."""
    big = fs.FieldGrid(100, 100)
    model = fs.mrf.m1(big)
    launch = default_launch(*big.shape)
    t0, c0 = time.perf_counter(), time.process_time()
    fields = D._sampled_fields(model, D._model_key(model), 4, 0)
    print(f"\n100 x 100 M1: sampling {len(fields)} ranking fields {time.perf_counter() - t0:.1f} s "
          f"({time.process_time() - c0:.1f} s CPU); {len(D.candidate_designs(big))} designs in the catalogue")
    for cm, budget in ((paper_cost_model(), 4500.0), (energy_cost_model(), 60_000.0)):
        t0, c0 = time.perf_counter(), time.process_time()
        best = D.best_design(model, cm, budget, launch, launch, big.n_plots // 2)
        print(f"  {cm.name} {budget:g}: {best.name} ({best.order}), {best.photos} photos, used "
              f"{best.budget_used:.0f}, expected CES {best.expected_ces:.3f} +- {best.ces_se:.3f} on "
              f"{best.samples} fields; ranking {time.perf_counter() - t0:.1f} s ({time.process_time() - c0:.1f} s CPU)")


if __name__ == "__main__":
    main()
