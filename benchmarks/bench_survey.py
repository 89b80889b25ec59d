"""The survey strategy against the best systematic design for the same budget (issue 10).

Every budget is flown as its own mission (17 x 25 fields of the paper, launch bottom-left,
sampling limit 50 %), `survey` and `lattice` (the best systematic design for the budget) on the
same fields; the table gives mean CES and the paired difference survey - lattice with its
standard error, beside the targets. Also: the outer two-plot ring's CES, the noisy camera, the
energy survey needs to match the lattice's map at 60 kJ, the survey's CPU time, and a wrong prior
(``wrongprior``: M1 fields mapped with beta = 1, M2 fields with the isotropic M1) at 1500 m and
60 kJ, where survey learns the prior in flight and is compared with the lattice flown on the same
wrong prior, fixed and learning.

Run: ``python benchmarks/bench_survey.py`` (100 fields per model, ~1 h on 2 cores);
``--fields 20`` for a quick look; ``--cases paper`` / ``energy`` / ``noise`` / ``match`` /
``wrongprior`` to pick.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numba
import numpy as np

import fieldscout as fs
from fieldscout.mission import NoisySensor, run_mission
from fieldscout.strategies.coverage import edge_mask

PAPER_BUDGETS = (600.0, 1000.0, 1500.0, 4500.0)
ENERGY_BUDGETS = (20_000.0, 40_000.0, 60_000.0)
TARGET = {"paper": 0.010, "energy": 0.020, "noise": 0.020}
FIELD_SEED = 20_261_214  # fields never used to tune the strategy's settings (those used seed 777)


def ring_mask(grid: fs.FieldGrid, width: int = 2) -> np.ndarray:
    """The outer ``width`` plots of the field, where weeds often enter from the margins."""
    return edge_mask(grid, width=width)


def wrong_prior(model_name: str, grid: fs.FieldGrid) -> fs.mrf.PairwiseMRF:
    """The issue's misspecified priors: M1 fields mapped with beta = 1, M2 fields isotropic (M1)."""
    return fs.mrf.m1(grid, beta=1.0) if model_name == "m1" else fs.mrf.m1(grid)


def _fly(job: tuple) -> dict:
    model_name, index, cost_model, budget, noise, strategy, *rest = job
    prior, learn = rest if rest else ("true", False)
    grid = fs.FieldGrid(17, 25)
    model = fs.mrf.MODELS[model_name](grid) if prior == "true" else wrong_prior(model_name, grid)
    truth = _fields(model_name)[index]
    sensor = NoisySensor.symmetric(truth, 4, noise, seed=index) if noise else None
    t0 = time.process_time()
    res = run_mission(truth, model, strategy, cost_model, budget, seed=index, sensor=sensor, learn=learn)
    cpu = time.process_time() - t0
    ring = ring_mask(grid)
    est = res.estimate.ravel()
    return {"ces": res.summary["ces"], "ring": float(np.mean(est[ring] == truth.ravel()[ring])),
            "photos": res.summary["observations"], "cpu": cpu, "decision_ms": res.summary["decision_ms_median"],
            "decision_ms_max": res.summary["decision_ms_max"],
            "replans": res.summary["replans"], "decided": res.summary.get("decided", {}),
            "curve": [(r["energy_j"], r["ces"]) for r in res.trace]}


_FIELDS: dict[str, np.ndarray] = {}
N_FIELDS = 100


def _fields(model_name: str) -> np.ndarray:
    if model_name not in _FIELDS:
        model = fs.mrf.MODELS[model_name](fs.FieldGrid(17, 25))
        _FIELDS[model_name] = model.sample(N_FIELDS, seed=FIELD_SEED + (model_name == "m2"))
    return _FIELDS[model_name]


def _init(n: int) -> None:
    global N_FIELDS
    N_FIELDS = n
    # one numba thread per worker process, set here: NUMBA_NUM_THREADS in the environment comes
    # too late, the worker has imported numba (with this script) before the initializer runs
    numba.set_num_threads(1)


def _mean_se(x: np.ndarray) -> str:
    return f"{x.mean():+.4f} +- {x.std(ddof=1) / np.sqrt(x.size):.4f}"


def run_case(pool: ProcessPoolExecutor, n: int, model_name: str, cost_model: str, budget: float,
             noise: float = 0.0) -> tuple[list[dict], list[dict]]:
    jobs = [(model_name, i, cost_model, budget, noise, s) for s in ("survey", "lattice") for i in range(n)]
    out = list(pool.map(_fly, jobs, chunksize=4))
    return out[:n], out[n:]


def wrong_prior_case(pool: ProcessPoolExecutor, n: int, model_name: str) -> None:
    """Survey learning from a wrong prior against the lattice on the same prior (fixed, learning)."""
    for cost_model, budget in (("paper", 1500.0), ("energy", 60_000.0)):
        t0 = time.perf_counter()
        runs = [("survey", True), ("lattice", False), ("lattice", True)]
        jobs = [(model_name, i, cost_model, budget, 0.0, s, "wrong", learn) for s, learn in runs for i in range(n)]
        out = list(pool.map(_fly, jobs, chunksize=4))
        survey, fixed, learned = out[:n], out[n:2 * n], out[2 * n:]
        d_fixed = np.array([a["ces"] - b["ces"] for a, b in zip(survey, fixed, strict=True)])
        d_learn = np.array([a["ces"] - b["ces"] for a, b in zip(survey, learned, strict=True)])
        label = f"{model_name} {cost_model} {budget:g} wrong prior"
        print(f"{label:26s} lattice {np.mean([b['ces'] for b in fixed]):.4f} (learning "
              f"{np.mean([b['ces'] for b in learned]):.4f})  survey+learn {np.mean([a['ces'] for a in survey]):.4f}  "
              f"diff vs lattice {_mean_se(d_fixed)} ({'>= 0' if d_fixed.mean() >= 0 else 'BELOW'}), vs lattice+learn "
              f"{_mean_se(d_learn)} ({'>= 0' if d_learn.mean() >= 0 else 'BELOW'})  "
              f"[{time.perf_counter() - t0:.0f} s]", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=100)
    ap.add_argument("--cases", default="paper,energy,noise,match,wrongprior")
    ap.add_argument("--models", default="m1,m2")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    n = args.fields
    cases = args.cases.split(",")
    print(f"survey vs the best systematic design (lattice), {n} fields per model, paired differences +- SE")
    with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(n,)) as pool:
        for model_name in args.models.split(","):
            rows = []
            if "paper" in cases:
                rows += [("paper", b, 0.0) for b in PAPER_BUDGETS]
            if "energy" in cases:
                rows += [("energy", b, 0.0) for b in ENERGY_BUDGETS]
            if "noise" in cases:
                rows += [("energy", 60_000.0, 0.2)]
            for cost_model, budget, noise in rows:
                t0 = time.perf_counter()
                s, lat = run_case(pool, n, model_name, cost_model, budget, noise)
                d = np.array([a["ces"] - b["ces"] for a, b in zip(s, lat, strict=True)])
                ring = np.array([a["ring"] - b["ring"] for a, b in zip(s, lat, strict=True)])
                target = TARGET["noise" if noise else cost_model]
                shares = {}
                for a in s:
                    key = a["decided"].get("design_share")
                    shares[key] = shares.get(key, 0) + 1
                label = f"{model_name} {cost_model} {budget:g}" + (f" noise {noise:g}" if noise else "")
                print(f"{label:26s} lattice {np.mean([b['ces'] for b in lat]):.4f}  survey "
                      f"{np.mean([a['ces'] for a in s]):.4f}  diff {_mean_se(d)} (target >= +{target:.3f}: "
                      f"{'met' if d.mean() >= target else 'MISSED'})  ring diff {_mean_se(ring)} "
                      f"({'>= 0' if ring.mean() >= 0 else 'BELOW'})  photos {np.mean([a['photos'] for a in s]):.0f}"
                      f"/{np.mean([b['photos'] for b in lat]):.0f}  cpu {np.median([a['cpu'] for a in s]):.2f} s "
                      # a worker's first mission of a case plans the take-off afresh (later ones reuse it)
                      f"(max {max(a['cpu'] for a in s):.2f} s, slowest decision "
                      f"{max(a['decision_ms_max'] for a in s) / 1000:.2f} s)  "
                      f"decision {np.median([a['decision_ms'] for a in s]):.1f} ms  shares {shares}  "
                      f"[{time.perf_counter() - t0:.0f} s]", flush=True)
                if "match" in cases and cost_model == "energy" and budget == 60_000.0 and not noise:
                    # the energy at which survey's map is as good as the lattice's at 60 kJ
                    goal = np.mean([b["ces"] for b in lat])
                    grid_e = np.linspace(0, 60_000, 121)
                    mean_curve = np.zeros_like(grid_e)
                    for a in s:
                        e = np.array([0.0] + [x[0] for x in a["curve"]])
                        c = np.array([np.nan] + [x[1] for x in a["curve"]])
                        k = np.searchsorted(e, grid_e + 1e-9, side="right") - 1
                        mean_curve += np.nan_to_num(c[k], nan=0.0)
                    mean_curve /= len(s)
                    hit = np.flatnonzero(mean_curve >= goal - 1e-9)  # the same map: the same mean, up to rounding
                    need = grid_e[hit[0]] if hit.size else float("nan")
                    print(f"{'':26s} energy survey needs for the lattice's 60 kJ map: {need / 1000:.1f} kJ "
                          f"({100 * need / 60_000:.0f} % of 60 kJ; target <= 85 %)", flush=True)
            if "wrongprior" in cases:
                wrong_prior_case(pool, n, model_name)


if __name__ == "__main__":
    main()
