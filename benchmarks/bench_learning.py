"""Learning the field in flight (issue 9): missions with a learned prior, beside their targets.

* Synthetic fields, parameters unknown to the mission (it starts from uniform classes, beta = 1,
  and learns): CES of the learned mission minus the true-prior mission (target >= -0.01) at
  20 kJ, 60 kJ and the paper's 4500 m, M1 and M2.
* Misspecified start: M1 fields (beta = 2) mapped from beta = 1 or beta = 4, learning, against
  the true-beta mission at 60 kJ (target within 0.01).
* Real fields (the agridat larvae and weed-score fields shipped with fieldscout), several launch
  points: after every photo from the 10th on, the learned map against the better user baseline
  on the same photos (commonest class of the photos, nearest neighbour), and from 60 photos on
  (60 kJ) against the share of the whole field's commonest class.
* Zero-heavy synthetic fields (``--cases zeroheavy``, not in the default set): the same rule
  on 2-5 classes with 73-97 % zeros, and a 3-class field with equal class potentials.
* Cost: one re-estimation on 17 x 25 with 60 photos (target <= 50 ms) and a whole learned
  mission's CPU against the same mission without learning (target <= 2x): in the synthetic case
  the missions share a worker process (a campaign's way: the fixed prior's take-off plan is made
  once for every field), and in ``alone`` each mission is flown by itself in a fresh process
  (``fieldscout mission``'s way).

Run: ``python benchmarks/bench_learning.py`` (``--fields 50`` per case; ``--quick`` = 12).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numba
import numpy as np

import fieldscout as fs
from fieldscout.baselines import baseline_curves, true_commonest_share
from fieldscout.fields import builtin
from fieldscout.mission import run_mission
from fieldscout.mrf.fitting import MRFParameters, fit_parameters

FIELD_SEED = 90_210
STRATEGY = "survey"


def _synthetic(job: tuple) -> tuple[float, float, float, float]:
    truth_model, index, cost_model, budget, start, n = job
    grid = fs.FieldGrid(17, 25)
    true = fs.mrf.m2(grid) if truth_model == "m2" else fs.mrf.m1(grid, beta=2.0)
    truth = true.sample(n, seed=FIELD_SEED + (truth_model == "m2"))[index]
    t0 = time.process_time()
    fixed = run_mission(truth, true, STRATEGY, cost_model, budget, seed=index)
    t1 = time.process_time()
    prior = fs.mrf.m1(grid, beta=start)
    learned = run_mission(truth, prior, STRATEGY, cost_model, budget, seed=index, learn=True)
    t2 = time.process_time()
    return fixed.summary["ces"], learned.summary["ces"], t1 - t0, t2 - t1


def _real(job: tuple) -> dict:
    name, launch, budget, learn, strategy = job
    truth_fields = builtin(name)
    truth = truth_fields.classes[0].astype(np.int64)
    k = truth_fields.n_classes
    rows, cols = truth.shape
    # the field's own plots (the weed trial's are 15 m x 1.8 m), 3 m squares where none are stored
    grid = fs.FieldGrid(rows, cols, truth_fields.plot_width_m or 3.0, truth_fields.plot_length_m)
    model = fs.mrf.m1(grid, n_classes=k)
    res = run_mission(truth, model, strategy, "energy", budget, launch=launch, learn=learn)
    seen = [r["observed"] for r in res.trace]
    base = baseline_curves(grid, res.path, seen, truth, k)
    return {"ces": [r["ces"] for r in res.trace], "commonest": base["commonest_ces"][1:],
            "nn": base["nn_ces"][1:], "share": true_commonest_share(truth)}


def _se(x: np.ndarray) -> float:
    return float(x.std(ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


def _corners(shape: tuple[int, int]) -> list[int]:
    rows, cols = shape
    return [(rows - 1) * cols, rows * cols - 1, 0, cols - 1, (rows // 2) * cols + cols // 2]


def synthetic(pool: ProcessPoolExecutor, n: int) -> None:
    print("\n## Synthetic fields, the mission starts from uniform classes and beta = 1 and learns")
    for truth_model in ("m1", "m2"):
        for cost_model, budget in (("energy", 20_000.0), ("energy", 60_000.0), ("paper", 4500.0)):
            out = np.array(list(pool.map(_synthetic, [(truth_model, i, cost_model, budget, 1.0, n)
                                                      for i in range(n)])))
            d = out[:, 1] - out[:, 0]
            print(f"{truth_model} {cost_model} {budget:g}: true prior {out[:, 0].mean():.4f}, learned "
                  f"{out[:, 1].mean():.4f}, learned - true {d.mean():+.4f} +- {_se(d):.4f} (target >= -0.010: "
                  f"{'met' if d.mean() >= -0.010 else 'MISSED'}); CPU learned/fixed "
                  f"{np.median(out[:, 3]) / np.median(out[:, 2]):.2f}x (target <= 2x)", flush=True)
    print("\n## Misspecified start: M1 fields (beta = 2) mapped from beta = 1 or 4, learning, 60 kJ")
    for start in (1.0, 4.0):
        out = np.array(list(pool.map(_synthetic, [("m1", i, "energy", 60_000.0, start, n) for i in range(n)])))
        d = out[:, 1] - out[:, 0]
        print(f"start beta {start:g}: learned - true-beta {d.mean():+.4f} +- {_se(d):.4f} (target >= -0.010: "
              f"{'met' if d.mean() >= -0.010 else 'MISSED'})", flush=True)


def real(pool: ProcessPoolExecutor) -> None:
    print("\n## Real fields (agridat), 5 launch points, 60 kJ, energy cost model")
    for name in ("larvae", "weeds"):
        shape = builtin(name).classes.shape[1:]
        for strategy in (STRATEGY, "lattice"):
            for learn in (True, False):
                runs = list(pool.map(_real, [(name, launch, 60_000.0, learn, strategy) for launch in _corners(shape)]))
                share = runs[0]["share"]
                n_min = min(len(r["ces"]) for r in runs)
                steps = np.arange(9, n_min)  # photos 10.. (index 9 = after the 10th photo)
                ces = np.array([[r["ces"][s] for s in steps] for r in runs]).mean(axis=0)
                best_base = np.array([[max(r["commonest"][s], r["nn"][s]) for s in steps] for r in runs]).mean(axis=0)
                margin = ces - best_base
                after60 = ces[steps >= 59]
                print(f"{name} {strategy} learn={learn}: final CES {np.mean([r['ces'][-1] for r in runs]):.3f} "
                      f"({n_min}+ photos); commonest share {share:.3f}; "
                      f"map - better baseline from 10 photos: min {margin.min():+.3f} (target >= 0: "
                      f"{'met' if margin.min() >= 0 else 'MISSED'}), mean {margin.mean():+.3f}; "
                      f"from 60 photos map - share: min {after60.min() - share if after60.size else float('nan'):+.3f} "
                      f"(target > 0)", flush=True)


#: Zero-heavy synthetic fields (stop 24's draws): rows, cols, class potentials, beta_t, beta_o, pair form.
ZERO_HEAVY = {
    "3 classes, 91 % zeros": (20, 20, (0.0, -1.76, -2.4), 0.8, 0.8, "linear"),
    "3 classes, 97 % zeros": (25, 16, (0.0, -2.24, -2.8), 1.2, 1.2, "linear"),
    "3 classes, equal potentials": (20, 20, (0.0, 0.0, 0.0), 1.5, 1.5, "linear"),
    "60 x 8 Potts strip, 92 % zeros": (60, 8, (0.0, -1.3, -1.75), 0.9, 0.3, "potts"),
    "5 classes, 73 % zeros": (20, 20, (0.0, -1.2, -1.8, -2.4, -3.0), 0.8, 0.8, "linear"),
    "4 classes, 83 % zeros, beta 1.8": (24, 18, (0.0, -0.7, -1.4, -1.75), 1.8, 1.8, "linear"),
    "2 classes, 91 % zeros": (20, 20, (0.0, -0.84), 1.0, 1.0, "linear"),
}
ZERO_HEAVY_SEED = 4242


def _zero_heavy(job: tuple) -> tuple[np.ndarray, np.ndarray]:
    case, index, launch, budget = job
    rows, cols, u, bt, bo, form = ZERO_HEAVY[case]
    grid = fs.FieldGrid(rows, cols)
    truth = MRFParameters(u, bt, bo, form).build(grid).sample(4, seed=ZERO_HEAVY_SEED)[index].astype(np.int64)
    k = len(u)
    res = run_mission(truth, fs.mrf.m1(grid, n_classes=k), STRATEGY, "energy", budget, launch=launch, learn=True)
    base = baseline_curves(grid, res.path, [r["observed"] for r in res.trace], truth, k)
    better = np.maximum(base["commonest_ces"][1:], base["nn_ces"][1:])
    return np.array([r["ces"] for r in res.trace]), better


def zero_heavy(pool: ProcessPoolExecutor) -> None:
    """The real-field rule (map >= the better user baseline from 10 photos on) on synthetic
    zero-heavy fields: 4 fields per case, 5 launch points, learning from uniform classes."""
    print("\n## Zero-heavy synthetic fields, learning survey, 4 fields x 5 launches (worst field)")
    for budget in (60_000.0, 20_000.0):
        for case, (rows, cols, *_rest) in ZERO_HEAVY.items():
            jobs = [(case, f, launch, budget) for f in range(4) for launch in _corners((rows, cols))]
            runs = list(pool.map(_zero_heavy, jobs))
            worst, finals = [], []
            for f in range(4):
                mine = runs[5 * f:5 * f + 5]
                n_min = min(len(c) for c, _ in mine)
                if n_min < 10:
                    continue
                margin = np.mean([c[9:n_min] - b[9:n_min] for c, b in mine], axis=0)
                worst.append(margin.min())
                finals.append(np.mean([c[-1] for c, _ in mine]))
            print(f"{budget / 1000:g} kJ, {case}: worst field's minimum margin from 10 photos {min(worst):+.3f} "
                  f"(target >= 0: {'met' if min(worst) >= 0 else 'MISSED'}); mean final CES {np.mean(finals):.4f}",
                  flush=True)


_ALONE = """
import sys, time
import fieldscout as fs
from fieldscout.mission import run_mission
from fieldscout.mission.warmup import compile_kernels
truth_model, index, cost_model = sys.argv[1], int(sys.argv[2]), sys.argv[3]
budget, learn = float(sys.argv[4]), sys.argv[5] == "1"
compile_kernels()  # as `fieldscout mission` does before its clock starts
grid = fs.FieldGrid(17, 25)
true = fs.mrf.m2(grid) if truth_model == "m2" else fs.mrf.m1(grid, beta=2.0)
truth = true.sample(int(sys.argv[6]), seed=int(sys.argv[7]) + (truth_model == "m2"))[index]
prior = fs.mrf.m1(grid, beta=1.0) if learn else true
t = time.process_time()
run_mission(truth, prior, "survey", cost_model, budget, seed=index, learn=learn)
print(time.process_time() - t)
"""


def alone(n: int) -> None:
    """Each mission flown alone in a fresh process, one after the other, as ``fieldscout
    mission`` flies it: nothing is remembered from an earlier mission (the synthetic case's
    missions share a process, where the fixed prior's take-off plan is made once for all
    fields)."""
    print("\n## A mission flown alone (a fresh process each), learned against the true prior, CPU s")
    for truth_model, cost_model, budget in (("m2", "energy", 60_000.0), ("m1", "energy", 20_000.0)):
        cpu: dict[bool, list[float]] = {False: [], True: []}
        for index in range(n):
            for learn in (False, True):
                out = subprocess.run([sys.executable, "-c", _ALONE, truth_model, str(index), cost_model, str(budget),
                                      str(int(learn)), "50", str(FIELD_SEED)], capture_output=True, text=True,
                                     check=True)
                cpu[learn].append(float(out.stdout.split()[-1]))
        fixed, learned = np.median(cpu[False]), np.median(cpu[True])
        print(f"{truth_model} {cost_model} {budget:g}: fixed {fixed:.2f} s, learned {learned:.2f} s (median of "
              f"{n}): {learned / fixed:.2f}x (target <= 2x: {'met' if learned <= 2 * fixed else 'MISSED'})",
              flush=True)


def cost() -> None:
    print("\n## Cost of one re-estimation, 17 x 25, 60 photos")
    grid = fs.FieldGrid(17, 25)
    model = fs.mrf.m1(grid)
    truths = model.sample(10, seed=3)
    rng = np.random.default_rng(0)
    warm_ms, cold_ms = [], []
    start = fs.mrf.m1(grid, beta=1.0)
    for truth in truths:
        plots = rng.choice(grid.n_plots, 60, replace=False)
        obs = {int(p): int(truth.ravel()[p]) for p in plots}
        first = dict(list(obs.items())[:54])
        t = time.process_time()
        res = fit_parameters(start, first)
        cold_ms.append(1e3 * (time.process_time() - t))
        t = time.process_time()
        fit_parameters(start, obs, warm_start=res.exact_warm_start())  # as a mission's learner does
        warm_ms.append(1e3 * (time.process_time() - t))
    print(f"as in a mission (from the fit at 54 photos, FitResult.exact_warm_start): median "
          f"{np.median(warm_ms):.0f} ms CPU (target <= 50 ms: {'met' if np.median(warm_ms) <= 50 else 'MISSED'}); "
          f"cold {np.median(cold_ms):.0f} ms CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=50)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", default="synthetic,real,cost,alone")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    n = 12 if args.quick else args.fields
    cases = args.cases.split(",")
    # one numba thread per worker: the workers share the cores (and numba is imported already)
    with ProcessPoolExecutor(args.workers, initializer=numba.set_num_threads, initargs=(1,)) as pool:
        if "real" in cases:
            real(pool)
        if "synthetic" in cases:
            synthetic(pool, n)
        if "zeroheavy" in cases:
            zero_heavy(pool)
    if "cost" in cases:
        cost()
    if "alone" in cases:
        alone(3 if args.quick else 6)


if __name__ == "__main__":
    main()
