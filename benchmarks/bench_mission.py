"""On-board compute of whole missions on the paper's 17 x 25 field (issue 4).

For each strategy: the seconds spent deciding in one mission (plans, gain maps, posterior
updates; wall time), the process CPU seconds of the whole mission (both cores of the parallel
gain kernel counted), and per-decision latency, median and worst, over fields of M1 and M2.
Run: ``python benchmarks/bench_mission.py [--fields N]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fieldscout as fs
from fieldscout.mission import run_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fields", type=int, default=5, help="fields per model (default 5)")
    args = ap.parse_args()
    grid = fs.FieldGrid(17, 25)
    run_mission(fs.mrf.m1(grid).sample(1, seed=0)[0], fs.mrf.m1(grid), "replanning")  # compile
    print(f"{'strategy':<20}{'model':<6}{'obs':>6}{'dist m':>8}{'CES':>7}{'deciding s':>12}{'CPU s':>8}"
          f"{'decision ms med':>17}{'max':>8}{'wall s':>8}")
    for strategy in ("replanning", "greedy", "greedy-constrained", "lattice", "random"):
        for name in ("m1", "m2"):
            model = fs.mrf.MODELS[name](grid)
            fields = model.sample(args.fields, seed=100)
            rows = []
            for f, truth in enumerate(fields):
                t, cpu = time.perf_counter(), time.process_time()
                s = run_mission(truth, model, strategy, "paper", 4500.0, seed=f).summary
                rows.append((s["observations"], s["distance_m"], s["ces"], s["compute_s"], time.process_time() - cpu,
                             s["decision_ms_median"], s["decision_ms_max"], time.perf_counter() - t))
            a = np.array(rows)
            med = np.median(a, axis=0)
            print(f"{strategy:<20}{name:<6}{med[0]:>6.0f}{med[1]:>8.0f}{med[2]:>7.3f}{med[3]:>12.3f}{med[4]:>8.2f}"
                  f"{med[5]:>17.2f}{a[:, 6].max():>8.1f}{med[7]:>8.2f}")
    print("target: the whole replanning mission well under 1 s of CPU on 17 x 25")


if __name__ == "__main__":
    main()
