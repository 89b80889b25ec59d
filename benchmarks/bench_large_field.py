"""The survey strategy on a 100 ha field: 333 x 333 plots of 3 m (issue 10's latency target).

Samples one truth field from the model, then flies a ``survey`` mission over it for each budget
(each budget its own mission, in a fresh process, so that every mission starts with empty
in-process caches and its peak memory is its own) and prints, beside the targets:

* the take-off decision (the portfolio: best systematic design, design + coverage completion,
  coverage alone; its ranking fields and coverage values included);
* the median and worst of the later decisions (each photo's belief update, and the re-plans);
* the mission's CPU seconds (process time, every thread counted) and wall seconds, the numba
  compile / cache-load time apart (``compile_s``);
* the peak resident memory of the mission's process;
* photos, budget use and CES, and with ``--compare lattice`` the best systematic design's CES
  on the same field.

Targets (issue 10): a decision <= 2 s on 333 x 333; median decision <= 50 ms and the whole
mission <= 1 s CPU on the paper's 17 x 25 (see ``bench_survey.py`` for quality there).

Run: ``python benchmarks/bench_large_field.py`` (energy model, 60 and 180 kJ, a few minutes);
``--cost-model paper --budgets 1500`` for the paper's model; ``--max-photos 200`` caps the
photos (the sampling limit), ``--rows 120 --cols 120`` a smaller field, ``--profile 25`` prints
the 25 costliest functions of each mission (cProfile, cumulative).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numba
import numpy as np

import fieldscout as fs
from fieldscout.mission import run_mission
from fieldscout.mission.warmup import compile_kernels

DECISION_TARGET_S = 2.0
DEFAULT_BUDGETS = {"energy": "60000,180000", "paper": "1500"}


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _fly(job: dict[str, Any]) -> dict[str, Any]:
    # numba is imported already (with this script): only set_num_threads still changes the threads
    numba.set_num_threads(min(int(job["threads"]), numba.config.NUMBA_NUM_THREADS))
    grid = fs.FieldGrid(job["rows"], job["cols"], job["plot_size"])
    model = fs.mrf.MODELS[job["model"]](grid)
    truth = job["truth"]
    compile_s = compile_kernels()
    rss0 = _peak_rss_mb()
    n_inside = int(model.mask.sum())
    limit = min(0.5, job["max_photos"] / n_inside) if job["max_photos"] else 0.5
    prof = cProfile.Profile() if job["profile"] else None
    cpu0, wall0 = time.process_time(), time.perf_counter()
    if prof is not None:
        prof.enable()
    res = run_mission(truth, model, job["strategy"], job["cost_model"], job["budget"], seed=job["seed"],
                      sampling_limit=limit)
    if prof is not None:
        prof.disable()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    laps = np.array([r["compute_s"] for r in res.trace])
    s = res.summary
    out = {"strategy": job["strategy"], "budget": job["budget"], "photos": s["observations"], "ces": s["ces"],
           "spent": job["budget"] - (res.trace[-1]["budget_left"] if res.trace else job["budget"]),
           "first_s": float(laps[0]) if laps.size else float("nan"),
           "later_median_ms": 1e3 * float(np.median(laps[1:])) if laps.size > 1 else float("nan"),
           "later_max_s": float(laps[1:].max()) if laps.size > 1 else float("nan"),
           "decision_ms_median": s["decision_ms_median"], "decision_ms_max": s["decision_ms_max"],
           "compute_s": s["compute_s"], "compile_s": compile_s, "cpu_s": cpu, "wall_s": wall,
           "replans": s["replans"], "decided": s.get("decided", {}), "rss0_mb": rss0, "peak_mb": _peak_rss_mb(),
           "profile": ""}
    if prof is not None:
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(job["profile"])
        out["profile"] = buf.getvalue()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=333)
    ap.add_argument("--cols", type=int, default=333)
    ap.add_argument("--plot-size", type=float, default=3.0, help="plot side in metres (default 3)")
    ap.add_argument("--model", default="m1", choices=sorted(fs.mrf.MODELS))
    ap.add_argument("--cost-model", default="energy", choices=("energy", "paper"))
    ap.add_argument("--budgets", default=None,
                    help="comma-separated budgets in the cost model's unit (default energy 60000,180000 J; "
                         "paper 1500 m)")
    ap.add_argument("--max-photos", type=int, default=0, help="cap on the photos (the sampling limit); 0: 50 %%")
    ap.add_argument("--strategy", default="survey")
    ap.add_argument("--compare", default="", help="also fly these strategies (comma-separated), e.g. lattice")
    ap.add_argument("--seed", type=int, default=1, help="seed of the truth field and of the missions")
    ap.add_argument("--truth-sweeps", type=int, default=None, help="Gibbs sweeps of the truth (default 200)")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1, help="numba threads per mission")
    ap.add_argument("--profile", type=int, default=0, help="print the N costliest functions (cProfile)")
    args = ap.parse_args()
    grid = fs.FieldGrid(args.rows, args.cols, args.plot_size)
    model = fs.mrf.MODELS[args.model](grid)
    t0 = time.perf_counter()
    truth = model.sample(1, seed=args.seed, sweeps=args.truth_sweeps)[0]
    print(f"{args.rows} x {args.cols} plots of {args.plot_size:g} m ({grid.n_plots} plots, "
          f"{grid.n_plots * args.plot_size ** 2 / 1e4:.1f} ha), {args.model}, truth sampled in "
          f"{time.perf_counter() - t0:.1f} s; {args.cost_model} cost model")
    budgets = [float(b) for b in (args.budgets or DEFAULT_BUDGETS[args.cost_model]).split(",")]
    strategies = [args.strategy] + [s for s in args.compare.split(",") if s]
    unit = "J" if args.cost_model == "energy" else "m"
    for budget in budgets:
        for strategy in strategies:
            job = {"rows": args.rows, "cols": args.cols, "plot_size": args.plot_size, "model": args.model,
                   "truth": truth, "cost_model": args.cost_model, "budget": budget, "strategy": strategy,
                   "seed": args.seed, "max_photos": args.max_photos, "threads": args.threads,
                   "profile": args.profile}
            with ProcessPoolExecutor(1) as pool:  # a fresh process: empty caches, its own peak memory
                r = pool.submit(_fly, job).result()
            ok = max(r["first_s"], r["later_max_s"]) <= DECISION_TARGET_S
            print(f"{strategy} {budget:g} {unit}: {r['photos']} photos, {r['spent']:.0f} {unit} spent, "
                  f"CES {r['ces']:.4f}, replans {r['replans']}, decided {r['decided']}")
            print(f"  take-off decision {r['first_s']:.2f} s | later decisions median {r['later_median_ms']:.1f} ms, "
                  f"max {r['later_max_s']:.2f} s (target <= {DECISION_TARGET_S:g} s each: "
                  f"{'met' if ok else 'MISSED'})")
            print(f"  deciding {r['compute_s']:.1f} s, CPU {r['cpu_s']:.1f} s, wall {r['wall_s']:.1f} s "
                  f"(compile {r['compile_s']:.1f} s apart); peak memory {r['peak_mb']:.0f} MB "
                  f"({r['rss0_mb']:.0f} MB before take-off)", flush=True)
            if r["profile"]:
                print(r["profile"])


if __name__ == "__main__":
    main()
