"""Route quality and speed of the planners, beside the targets of issue 3 and of the
hardening issue (deterministic at every size).

Instances are fixed-seed random goal sets: 17 x 25 with n = 21 (5 seeds, own-plot and
neighbour coverage), 50 x 50 with n = 50 and 100, 100 x 100 with n = 200, and own-plot
333 x 333 with n = 1000 and 5000. "Best known" is the best of: CP-SAT (30 s, hinted with our
route; proven optimal where it says so), our planner, and the planner on fast-tsp's ordering
given 10 s (20 rounds), when fast-tsp is installed. The large instances are also planned twice
to show that the plan does not change.

Run: ``python benchmarks/bench_planning.py`` (``--siw-large`` also runs SIW on 100 x 100,
which takes about a minute and 1 GB; ``--quick`` uses short oracle runs, 3 s).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time

import numpy as np

import fieldscout as fs
from fieldscout.planning import NavigationTask, plan, siw_available
from fieldscout.planning.exact import cpsat_plan
from fieldscout.planning.route_planner import route_plan


def instance(rows: int, cols: int, n: int, seed: int, coverage: str) -> NavigationTask:
    grid = fs.FieldGrid(rows, cols)
    rng = np.random.default_rng(seed)
    plots = rng.choice(grid.n_plots, size=n + 1, replace=False)
    return NavigationTask(grid=grid, start=int(plots[0]), goals=plots[1:].tolist(), coverage=coverage)


HAVE_FAST_TSP = importlib.util.find_spec("fast_tsp") is not None


def timed_plan(task: NavigationTask, planner: str = "auto", repeat: int = 5):
    """The plan, its median wall-clock and CPU planning times, and whether every repeat gave
    the same plan. The planners are single-threaded: on a quiet machine the two times agree,
    on a shared one the CPU time is what the planner cost (SIW runs in a child process, whose
    CPU time is not counted)."""
    first = plan(task, planner)  # warm-up (numba compile on first use)
    times, cpu, result, same = [], [], None, True
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        result = plan(task, planner)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        same &= result.observations == first.observations
    result.check(task)
    return result, (float(np.median(times)), float(np.median(cpu))), same


def fast_tsp_plan(task: NavigationTask, seconds: float, rounds: int = 20):
    if not HAVE_FAST_TSP:
        return None
    p = route_plan(task, time_limit_s=seconds, rounds=rounds, solver="fast-tsp")
    p.check(task)
    return p


def best_known(task: NavigationTask, ours, oracle_s: float):
    cands = [ours]
    if len(task.goals) <= 50:
        try:
            c = cpsat_plan(task, time_limit_s=oracle_s, hint=ours)
            c.check(task)
            cands.append(c)
        except fs.InputError:  # no solution within the time limit
            pass
    ref = fast_tsp_plan(task, min(10.0, oracle_s))
    if ref is not None:
        cands.append(ref)
    best = min(cands, key=lambda p: p.cost)
    proven = any(p.info.get("optimal") and abs(p.cost - best.cost) < 1e-6 for p in cands)
    return best, proven


def _ms(rows: list) -> str:
    """Median wall-clock (CPU) milliseconds of summary rows."""
    return (f"{1e3 * np.median([x[1][0] for x in rows]):.1f} ms "
            f"({1e3 * np.median([x[1][1] for x in rows]):.1f} ms)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--siw-large", action="store_true", help="also run SIW on 100 x 100, n = 200")
    ap.add_argument("--quick", action="store_true", help="short oracle runs (3 s)")
    args = ap.parse_args()
    oracle_s = 3.0 if args.quick else 30.0
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores at the start")
    print(f"{'instance':<34}{'planner':<8}{'length m':>10}{'cost':>9}{'/best':>8}{'time ms':>10}{'cpu ms':>9}")
    summary: dict[str, list] = {}
    cases = [(17, 25, 21, s, cov) for cov in ("self", "neighbours") for s in range(5)]
    cases += [(50, 50, 50, 0, "self"), (50, 50, 50, 0, "neighbours"), (50, 50, 100, 0, "self"),
              (50, 50, 100, 0, "neighbours"), (100, 100, 200, 0, "self"), (100, 100, 200, 0, "neighbours")]
    for rows, cols, n, seed, cov in cases:
        task = instance(rows, cols, n, seed, cov)
        ours, dt, _ = timed_plan(task)
        best, proven = best_known(task, ours, oracle_s)
        name = f"{rows}x{cols} n={n} {cov} seed={seed}"
        ratio = ours.cost / best.cost
        print(f"{name:<34}{'route':<8}{ours.length_m:>10.0f}{ours.cost:>9.1f}{ratio:>8.4f}{1e3 * dt[0]:>10.1f}"
              f"{1e3 * dt[1]:>9.1f}   best {best.cost:.1f} ({best.planner}{', optimal' if proven else ''})")
        key = f"{rows}x{cols} n={n} {cov}"
        summary.setdefault(key, []).append((ratio, dt, proven and ratio < 1 + 1e-9))
        if siw_available() and (n <= 100 or args.siw_large):
            siw, sdt, _ = timed_plan(task, "siw", repeat=1)
            print(f"{'':<34}{'siw':<8}{siw.length_m:>10.0f}{siw.cost:>9.1f}{siw.cost / best.cost:>8.4f}"
                  f"{1e3 * sdt[0]:>10.1f}{'-':>9}   route is {100 * (1 - ours.length_m / siw.length_m):.1f} % shorter")
            summary.setdefault("siw", []).append(1 - ours.length_m / siw.length_m)
    large = {}
    for n in (1000, 5000):
        task = instance(333, 333, n, 0, "self")
        ours, dt, same = timed_plan(task, repeat=3 if n <= 1000 else 2)
        ref_s = oracle_s if args.quick else 10.0
        ref = fast_tsp_plan(task, ref_s, rounds=1)
        name = f"333x333 n={n} self seed=0"
        tail = "   fast-tsp not installed"
        if ref is not None:
            tail = (f"   fast-tsp {ref_s:.0f} s: {ref.length_m:.0f} m, cost {ref.cost:.1f}; "
                    f"ours {100 * (ours.length_m / ref.length_m - 1):+.2f} % length")
        ratio = ours.cost / ref.cost if ref is not None else float("nan")
        print(f"{name:<34}{'route':<8}{ours.length_m:>10.0f}{ours.cost:>9.1f}{ratio:>8.4f}{1e3 * dt[0]:>10.1f}"
              f"{1e3 * dt[1]:>9.1f}{tail}")
        large[n] = (ours, dt, same, ref, ref_s)
    print(f"load average {os.getloadavg()[0]:.1f} at the end; times below: median wall clock (CPU)")
    print()
    r = summary["17x25 n=21 self"]
    worst = 100 * (max(x[0] for x in r) - 1)
    print(f"n=21 own-plot: optimal on {sum(x[2] for x in r)}/5 (target >= 4), max +{worst:.2f} %"
          f" (target <= 1 %), median {_ms(r)} (target <= 15 ms)")
    r = summary["17x25 n=21 neighbours"]
    print(f"n=21 neighbours: median +{100 * (np.median([x[0] for x in r]) - 1):.2f} % (target <= 2 %), "
          f"max +{100 * (max(x[0] for x in r) - 1):.2f} % (target <= 3 %), "
          f"median {_ms(r)} (target <= 20 ms)")
    for cov in ("self", "neighbours"):
        r = summary[f"100x100 n=200 {cov}"]
        print(f"n=200 {cov}: +{100 * (r[0][0] - 1):.2f} % (target <= 1 %) in {_ms(r)} (target <= 200 ms)")
    for n, limit in ((1000, 1.0), (5000, 5.0)):
        ours, dt, same, ref, ref_s = large[n]
        vs = "fast-tsp not installed"
        if ref is not None:
            vs = (f"{100 * (ours.cost / ref.cost - 1):+.2f} % cost, {100 * (ours.length_m / ref.length_m - 1):+.2f} %"
                  f" length vs fast-tsp given {ref_s:.0f} s (target <= +3 %)")
        print(f"n={n} self: {'deterministic' if same else 'NOT deterministic'} (same plan every run), {vs}, "
              f"in {dt[0]:.2f} s ({dt[1]:.2f} s) (target <= {limit:.0f} s)")
    if "siw" in summary:
        s = summary["siw"]
        print(f"route vs SIW: {100 * np.min(s):.1f}-{100 * np.max(s):.1f} % shorter, "
              f"median {100 * np.median(s):.1f} % (target >= 15 %)")


if __name__ == "__main__":
    main()
