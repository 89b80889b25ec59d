"""Speed and accuracy of the knowledge model, each figure beside its target (issue 2).

Run: ``python benchmarks/bench_inference.py`` (add ``--quick`` to skip the 100 ha field).
Timings are medians of repeated runs after a warm-up (numba compiles on first use).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fieldscout as fs
from fieldscout import quality
from fieldscout.quality import update_expected_gain


def median_ms(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def row(what: str, value: str, target: str, ok: bool) -> None:
    print(f"{what:<58} {value:>14}   target {target:<14} {'ok' if ok else 'MISSED'}")


def observations(grid, truth, count, seed):
    rng = np.random.default_rng(seed)
    plots = rng.choice(grid.n_plots, size=count, replace=False)
    return dict(zip(plots.tolist(), truth.ravel()[plots].tolist(), strict=True))


def paper_field(name: str) -> None:
    grid = fs.FieldGrid(17, 25)
    model = fs.mrf.MODELS[name](grid)
    truths = model.sample(3, seed=7)
    lbp, gain, err, same = [], [], [], []
    for f, truth in enumerate(truths):
        obs = observations(grid, truth, 20, seed=f)
        lbp.append(median_ms(lambda obs=obs: model.posterior(obs, tol=1e-6), 30))
        post = model.posterior(obs)
        # whole maps are remembered per beliefs (quality._WHOLE_MAPS): time the computation, not the lookup
        gain.append(median_ms(lambda post=post: (quality._WHOLE_MAPS.clear(), fs.expected_gain(post)), 7))
        windowed = fs.expected_gain(post)
        full = fs.expected_gain(post, window_half=max(grid.shape), tol=1e-7, max_sweeps=400)
        err.append(float(np.nanmax(np.abs(windowed - full))))
        same.append(int(np.nanargmax(windowed) == np.nanargmax(full)))
    tag = name.upper()
    row(f"{tag} 17x25 one LBP from scratch, tol 1e-6 (ms)", f"{np.median(lbp):.2f}", "<= 2 ms",
        np.median(lbp) <= 2)
    row(f"{tag} 17x25 full expected-gain map (ms)", f"{np.median(gain):.1f}", "<= 100 ms",
        np.median(gain) <= 100)
    row(f"{tag} gain map max error vs full-grid computation", f"{max(err):.4f}", "<= 0.03",
        max(err) <= 0.03)
    row(f"{tag} same best plot as full computation (fields)", f"{sum(same)}/{len(same)}",
        "all", all(same))


def large_field() -> None:
    grid = fs.FieldGrid(333, 333)
    model = fs.mrf.m1(grid)
    truth = model.sample(1, seed=3, sweeps=100)[0]
    obs = observations(grid, truth, 200, seed=0)
    t = time.perf_counter()
    post = model.posterior(obs, tol=1e-6)
    lbp_s = time.perf_counter() - t
    row("M1 333x333 (100 ha) one LBP from scratch (s)", f"{lbp_s:.3f}", "<= 0.5 s", lbp_s <= 0.5)
    t = time.perf_counter()
    gains = fs.expected_gain(post)
    full_s = time.perf_counter() - t
    row("M1 333x333 full gain map, once per mission (s)", f"{full_s:.2f}", "(info)", True)
    rng = np.random.default_rng(1)
    times, upd_times = [], []
    for plot in rng.choice(np.flatnonzero(~post.observed_mask), size=5, replace=False):
        plot = int(plot)
        t0 = time.perf_counter()
        after = post.observe({plot: int(truth.ravel()[plot])}, local_half=10)
        t1 = time.perf_counter()
        gains = update_expected_gain(gains, post, after)
        t2 = time.perf_counter()
        upd_times.append(t1 - t0)
        times.append(t2 - t1)
        post = after
    row("M1 333x333 local posterior update after one observation (ms)",
        f"{1e3 * np.median(upd_times):.1f}", "(info)", True)
    row("M1 333x333 gain-map update after one observation (ms)", f"{1e3 * np.median(times):.1f}",
        "<= 50 ms", 1e3 * np.median(times) <= 50)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the 100 ha field")
    args = parser.parse_args()
    for name in ("m1", "m2"):
        paper_field(name)
    if not args.quick:
        large_field()


if __name__ == "__main__":
    main()
