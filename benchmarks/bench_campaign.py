"""Time the paper's campaign, and check what greedy's lazy gain refresh changes.

    python benchmarks/bench_campaign.py --count 150 --workers 2        # the 8-minute target
    python benchmarks/bench_campaign.py --greedy-check 30              # CES before/after, paired
    python benchmarks/bench_campaign.py --agreement 10                 # chosen plots vs exact

``--count``: 150 fields x 2 models (M1, M2; 17 x 25 plots of 3 m, K = 4, seed 2026 as in
docs/reproduction.md) x 5 strategies (``--strategies``: the paper's three and the two baselines by
default, ``all`` adds survey), the paper cost model, 4500 m, on Dask; prints the wall time
beside the target (8 min for 150 fields, scaled linearly for fewer).

``--greedy-check N``: greedy and greedy-constrained on N fields per model, with the earlier
reach-based refresh (``refresh=incremental``) and the default lazy one; the paired CES
difference ± its standard error, gain evaluations per step and CPU seconds per mission.

``--agreement N``: the lazy greedy flown on N fields per model, and at every step the exact
choice (the whole gain map recomputed) beside it: the share of steps that pick the same plot,
and the exact gain given up when they differ.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

import fieldscout as fs
from fieldscout.experiments import run_campaign, write_report
from fieldscout.mission import run_mission
from fieldscout.quality import expected_gain
from fieldscout.strategies import STRATEGIES, Greedy

TARGET_S = 8 * 60
TARGET_FIELDS = 150


def paper_fields(count: int, seed: int = 2026) -> dict[str, np.ndarray]:
    """The fields ``fieldscout campaign --model m1,m2 --count N --seed 2026`` samples."""
    grid = fs.FieldGrid(17, 25, 3.0)
    return {m: fs.mrf.MODELS[m](grid).sample(count, seed=seed + 7919 * i).astype(np.int64)
            for i, m in enumerate(("m1", "m2"))}


#: The issue's campaign: the paper's strategies and the two baselines (``survey`` came later).
CAMPAIGN_STRATEGIES = ("replanning", "greedy", "greedy-constrained", "lattice", "random")


def time_campaign(count: int, workers: int, out: str | None, strategies: list[str]) -> None:
    fields = paper_fields(count)
    folder = out or tempfile.mkdtemp(prefix="bench-campaign-")
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    own0 = time.process_time()
    store = run_campaign(fields, strategies, folder, budget=4500.0, workers=workers)
    records = store.records()
    run_s = time.perf_counter() - t0
    own_s = time.process_time() - own0  # this process: the scheduler, the store, the report
    write_report(records, folder, strategies=strategies, budget=4500.0, cost_model="paper", fields=fields)
    total = time.perf_counter() - t0
    target = TARGET_S * count / TARGET_FIELDS
    cpu: dict[str, list[float]] = {}
    for r in records:
        cpu.setdefault(r["strategy"], []).append(r["timing"].get("cpu_s", r["timing"]["wall_s"]))
    all_cpu = sum(sum(v) for v in cpu.values())
    print(f"campaign: {len(records)} missions ({count} fields x 2 models x {len(strategies)} strategies) on "
          f"{workers} workers: {run_s:.0f} s flying, {total:.0f} s with the report; target {target:.0f} s "
          f"({'met' if total <= target else 'MISSED'}); load average {load:.1f} at the start, "
          f"{os.getloadavg()[0]:.1f} at the end; tables in {folder}")
    print(f"  missions' CPU: {all_cpu:.0f} s in all = {all_cpu / workers:.0f} s on {workers} cores with nothing else "
          f"running; the command's own process (scheduler, store): {own_s:.0f} s CPU")
    for s, v in cpu.items():
        print(f"  {s:20s} {np.mean(v):6.2f} s CPU per mission, {np.sum(v):7.0f} s in all")


def greedy_check(n: int) -> None:
    grid = fs.FieldGrid(17, 25, 3.0)
    for name in ("m1", "m2"):
        model = fs.mrf.MODELS[name](grid)
        truth = model.sample(n, seed=4242)
        run_mission(truth[0], model, "greedy", "paper", 100.0, 0)  # compile, and the prior's gain map
        for strategy in ("greedy", "greedy-constrained"):
            res = {}
            for label, opts in (("before", {"refresh": "incremental"}), ("after", {})):
                t0 = time.process_time()
                ces, evals, steps = [], 0, 0
                for f in range(n):
                    r = run_mission(truth[f], model, strategy, "paper", 4500.0, f, strategy_options=opts)
                    ces.append(r.summary["ces"])
                    evals += r.summary["decided"]["gain_evaluations"]
                    steps += r.summary["observations"]
                res[label] = (np.asarray(ces), (time.process_time() - t0) / n, evals / max(steps, 1))
            d = res["after"][0] - res["before"][0]
            b, a = res["before"], res["after"]
            print(f"{name} {strategy:18s} CES before {b[0].mean():.4f} ± {b[0].std(ddof=1) / np.sqrt(n):.4f}, "
                  f"after {a[0].mean():.4f}; paired difference {d.mean():+.4f} ± {d.std(ddof=1) / np.sqrt(n):.4f} "
                  f"({n} fields); CPU {b[1]:.2f} -> {a[1]:.2f} s per mission", flush=True)


class _Checked(Greedy):
    """The lazy greedy, with the exact per-step choice computed beside it."""

    def start(self, view):
        super().start(view)
        self.same_ = self.steps_ = 0
        self.given_up_: list[float] = []

    def next_plots(self, view):
        out = super().next_plots(view)
        if out:
            full = expected_gain(view.posterior, self.radius_m)
            cand = np.flatnonzero(self.candidates(view) & np.isfinite(full))
            exact = int(cand[np.argmax(full[cand])])
            self.steps_ += 1
            self.same_ += exact == out[0]
            self.given_up_.append(float(full[exact] - full[out[0]]))
        return out


class _CheckedConstrained(_Checked):
    name = "greedy-constrained"
    exclude_neighbours = True


def agreement(n: int) -> None:
    grid = fs.FieldGrid(17, 25, 3.0)
    for name in ("m1", "m2"):
        model = fs.mrf.MODELS[name](grid)
        truth = model.sample(n, seed=7777)
        for cls in (_Checked, _CheckedConstrained):
            same = steps = 0
            lost: list[float] = []
            for f in range(n):
                s = cls()
                run_mission(truth[f], model, s, "paper", 4500.0, f)
                same += s.same_
                steps += s.steps_
                lost += s.given_up_
            lost_a = np.asarray(lost)
            print(f"{name} {cls.name:18s} same plot as the exact choice on {same}/{steps} steps "
                  f"({100 * same / max(steps, 1):.1f} %); exact gain given up: mean {lost_a.mean():.4f}, "
                  f"max {lost_a.max():.3f} ({n} fields)", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--count", type=int, default=None, help="time a campaign of this many fields per model")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None, help="campaign folder (default: a temporary one)")
    p.add_argument("--strategies", default="campaign",
                   help="'campaign' (the issue's five: " + ", ".join(CAMPAIGN_STRATEGIES) + "), 'all' "
                        "(every strategy, survey included) or a comma-separated list")
    p.add_argument("--greedy-check", type=int, default=None, metavar="N")
    p.add_argument("--agreement", type=int, default=None, metavar="N")
    a = p.parse_args()
    if a.count:
        chosen = {"campaign": list(CAMPAIGN_STRATEGIES), "all": list(STRATEGIES)}.get(
            a.strategies, a.strategies.split(","))
        time_campaign(a.count, a.workers, a.out, chosen)
    if a.greedy_check:
        greedy_check(a.greedy_check)
    if a.agreement:
        agreement(a.agreement)
    if not (a.count or a.greedy_check or a.agreement):
        p.print_help()


if __name__ == "__main__":
    main()
