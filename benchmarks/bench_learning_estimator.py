"""Learning the prior from photos: each figure beside its target (issue "The map learns the field").

Run: ``python benchmarks/bench_learning_estimator.py`` (50 fields per case, several minutes on
two cores) or ``--quick`` (10 fields, the cost rows included). Every case starts from the
default prior (uniform classes, beta = 1) and fits to the photos of a random design with
:func:`fieldscout.mrf.fit_parameters`; all seeds are fixed.

Figures
-------
* ``beta_t``, ``beta_o``: median estimate over the fields (target: within 25 % of the truth),
  and the fraction of fields within 25 %.
* class frequencies: ``max_k |f_fit(k) - f_true(k)|``, median over the fields (target 0.05),
  where ``f_fit`` is the mean BP prior marginal of the fitted model and ``f_true`` the class
  frequencies of 200 Gibbs fields of the true model.
* CES: the MPM map of the fitted model's posterior given the same photos against the truth,
  minus that of the true-parameter model and of the default model (mean over the fields).
* cost: one re-estimation on 17 x 25 with 60 photos, as a mission's learner makes it (from the fit
  at 48 photos, exactly warm-started), warm (from the fit at 40 and at 59 photos,
  as in flight) and cold; median wall and CPU milliseconds.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

import fieldscout as fs
from fieldscout.mrf import MRFParameters, fit_parameters

GRID = fs.FieldGrid(17, 25)
DEFAULT = MRFParameters.default(4)
#: unequal classes like real fields (60 % of the plots in class 0)
UNEQUAL = tuple(float(v) for v in np.log([0.6, 0.2, 0.12, 0.08]) - np.log(0.6))


def row(what: str, value: str, target: str, ok: bool | None) -> None:
    flag = "" if ok is None else ("ok" if ok else "MISSED")
    print(f"{what:<62} {value:>22}   {target:<18} {flag}", flush=True)


def random_design(truth: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    plots = rng.choice(GRID.n_plots, size=count, replace=False)
    return plots, truth.ravel()[plots]


def noisy_camera(k: int, right: float = 0.8) -> np.ndarray:
    """Confusion ``C[true, seen]``: right with probability ``right``, else an adjacent class."""
    c = np.zeros((k, k))
    for t in range(k):
        c[t, t] = right
        near = [s for s in (t - 1, t + 1) if 0 <= s < k]
        for s in near:
            c[t, s] = (1 - right) / len(near)
    return c


def evidence(plots: np.ndarray, classes: np.ndarray, noise: np.ndarray | None, seed: int) -> dict:
    """``observations`` and ``likelihoods`` keyword arguments for one set of photos."""
    if noise is None:
        return {"observations": dict(zip(plots.tolist(), classes.tolist(), strict=True))}
    rng = np.random.default_rng(seed + 10_000)
    seen = [int(rng.choice(noise.shape[0], p=noise[c])) for c in classes]
    return {"likelihoods": {int(p): noise[:, s] for p, s in zip(plots, seen, strict=True)}}


def posterior_map(model: fs.mrf.PairwiseMRF, ev: dict) -> np.ndarray:
    return model.posterior(ev.get("observations"), likelihoods=ev.get("likelihoods")).map()


def run_case(label: str, truth_params: MRFParameters, count: int, fields: int, *, noise: np.ndarray | None = None,
             method: str = "predictive", targets: bool = True) -> None:
    truth = truth_params.build(GRID)
    xs = truth.sample(fields, seed=2026)
    pooled = truth.sample(200, seed=77)
    f_true = np.bincount(pooled.ravel(), minlength=4) / pooled.size
    start = MRFParameters.default(4, pair_form=truth_params.pair_form).build(GRID)
    bt, bo, ferr, d_true, d_default, learn = [], [], [], [], [], []
    for f, x in enumerate(xs):
        plots, classes = random_design(x, count, seed=100 + f)
        ev = evidence(plots, classes, noise, seed=100 + f)
        res = fit_parameters(start, ev.get("observations"), likelihoods=ev.get("likelihoods"), method=method)
        bt.append(res.parameters.beta_t)
        bo.append(res.parameters.beta_o)
        learn.append(res.unequal_classes_weight)
        ferr.append(float(np.abs(res.model.posterior().marginals.mean(axis=0) - f_true).max()))
        ces_fit = fs.quality.ces(posterior_map(res.model, ev), x)
        d_true.append(ces_fit - fs.quality.ces(posterior_map(truth, ev), x))
        d_default.append(ces_fit - fs.quality.ces(posterior_map(start, ev), x))
    head = f"{label}, {count} photos" + (" (noisy camera)" if noise is not None else "")
    head += "" if method == "predictive" else f", {method}"
    for name, est, true in (("beta_t", bt, truth_params.beta_t), ("beta_o", bo, truth_params.beta_o)):
        med = float(np.median(est))
        within = float(np.mean(np.abs(np.asarray(est) / true - 1) <= 0.25))
        ok = abs(med / true - 1) <= 0.25 if targets else None
        row(f"{head}: {name} median (truth {true:g})", f"{med:.2f} ({within:.0%} in 25%)",
            f"{0.75 * true:.2f}..{1.25 * true:.2f}" if targets else "(report)", ok)
    med = float(np.median(ferr))
    row(f"{head}: class frequency error, median", f"{med:.3f}", "<= 0.05" if targets else "(report)",
        med <= 0.05 if targets else None)
    row(f"{head}: CES vs true parameters / vs default", f"{np.mean(d_true):+.4f} / {np.mean(d_default):+.4f}",
        "(report)", None)
    row(f"{head}: weight on unequal classes, median", f"{np.median(learn):.2f}", "(report)", None)


def median_ms(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.median(cpu))


def cost(fields: int) -> None:
    start = DEFAULT.build(GRID)
    xs = fs.mrf.m2(GRID).sample(fields, seed=2026)
    cold, warm40, warm59, mission48 = [], [], [], []
    for f, x in enumerate(xs):
        plots, classes = random_design(x, 60, seed=100 + f)
        obs = dict(zip(plots.tolist(), classes.tolist(), strict=True))
        first40 = fit_parameters(start, dict(list(obs.items())[:40]))
        first48 = fit_parameters(start, dict(list(obs.items())[:48])).exact_warm_start()
        first59 = fit_parameters(start, dict(list(obs.items())[:59]))
        cold.append(median_ms(lambda obs=obs: fit_parameters(start, obs), 3))
        warm40.append(median_ms(lambda obs=obs, w=first40: fit_parameters(start, obs, warm_start=w), 3))
        warm59.append(median_ms(lambda obs=obs, w=first59: fit_parameters(start, obs, warm_start=w), 3))
        mission48.append(median_ms(lambda obs=obs, w=first48: fit_parameters(start, obs, warm_start=w), 3))
    # a mission's learner re-fits after 25 % more photos, warm-started exactly (FitResult.exact_warm_start)
    for label, t in (("as in a mission, 48 -> 60 photos", mission48), ("warm, 40 -> 60 photos", warm40),
                     ("warm, 59 -> 60 photos", warm59)):
        wall, cpu = np.median([a for a, _ in t]), np.median([b for _, b in t])
        row(f"M2 17x25 one re-estimation {label} (ms wall / cpu)", f"{wall:.0f} / {cpu:.0f}", "<= 50 ms",
            wall <= 50)
    wall, cpu = np.median([a for a, _ in cold]), np.median([b for _, b in cold])
    row("M2 17x25 one re-estimation, cold, 60 photos (ms wall / cpu)", f"{wall:.0f} / {cpu:.0f}", "(report)", None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 fields per case instead of 50")
    parser.add_argument("--fields", type=int, default=None, help="fields per case (default 50, quick 10)")
    args = parser.parse_args()
    fields = args.fields or (10 if args.quick else 50)
    m1, m2 = MRFParameters.default(4, 2.0), MRFParameters((0.0,) * 4, 4.0, 1.0)
    print(f"fieldscout learning benchmark: {fields} fields per case, 17 x 25, K = 4, random designs")
    cost(min(fields, 5))
    for label, params in (("M1", m1), ("M2", m2)):
        for count in (20, 60, 120):
            run_case(label, params, count, fields, targets=count == 60)
        run_case(label, params, 60, fields, noise=noisy_camera(4), targets=False)
    for label, params in (("M1 beta=1 (misspecified start)", MRFParameters.default(4, 1.0)),
                          ("M1 beta=4 (misspecified start)", MRFParameters.default(4, 4.0)),
                          ("linear, 60% class 0, beta 1/0.7", MRFParameters(UNEQUAL, 1.0, 0.7)),
                          ("Potts, 60% class 0, beta 0.5/0.35", MRFParameters(UNEQUAL, 0.5, 0.35, "potts"))):
        run_case(label, params, 60, fields, targets=False)
    if not args.quick:  # the estimator the prototype used, for comparison
        for label, params in (("M1", m1), ("M2", m2)):
            run_case(label, params, 60, fields, method="bethe", targets=False)


if __name__ == "__main__":
    main()
