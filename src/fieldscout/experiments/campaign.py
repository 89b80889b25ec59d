"""Campaigns: every strategy on every field, as independent missions on Dask, resumable.

``run_campaign`` skips the missions its store already holds, runs the others on a Dask
``LocalCluster`` (one single-threaded worker process per core), on an existing scheduler, or
in-process (``workers=1``), and writes each result to the store as it arrives.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..grid import FieldGrid
from ..mission import get_cost_model, run_mission
from ..mrf import MODELS
from ..strategies import STRATEGIES
from .store import ResultStore

__all__ = ["CHECKPOINTS", "MissionSpec", "run_campaign", "run_one"]

log = logging.getLogger(__name__)

#: Sampled fractions at which the map is scored, as in the paper's tables.
CHECKPOINTS = tuple(round(0.05 * i, 2) for i in range(11))


@dataclass(frozen=True)
class MissionSpec:
    """One mission of a campaign (plain data: it travels to Dask workers)."""

    strategy: str
    model: str
    field: int
    truth: np.ndarray
    cost_model: str
    budget: float
    seed: int
    plot_size: float
    n_classes: int
    sampling_limit: float
    noise: float = 0.0


def run_one(spec: MissionSpec) -> dict[str, Any]:
    """Fly one mission and reduce it to a record: checkpoints and the quality/distance curve."""
    from ..mission import NoisySensor

    grid = FieldGrid(*spec.truth.shape, spec.plot_size)
    model = MODELS[spec.model](grid, n_classes=spec.n_classes)
    sensor = (NoisySensor.symmetric(spec.truth, spec.n_classes, spec.noise, seed=spec.seed)
              if spec.noise else None)
    res = run_mission(spec.truth, model, spec.strategy, spec.cost_model, spec.budget, spec.seed,
                      sampling_limit=spec.sampling_limit, sensor=sensor)
    prior = model.posterior().map()
    from ..quality import ces, eps_per_plot

    curve = {
        "observations": [0] + [r["step"] + 1 for r in res.trace],
        "distance_m": [0.0] + [r["distance_m"] for r in res.trace],
        "energy_j": [0.0] + [r["energy_j"] for r in res.trace],
        "replans": [0] + [r["replans"] for r in res.trace],
        "ces": [ces(prior, spec.truth, model.mask)] + [r["ces"] for r in res.trace],
        "eps_per_plot": [eps_per_plot(prior, spec.truth, model.mask)] + [r["eps_per_plot"] for r in res.trace],
    }
    return {"strategy": spec.strategy, "model": spec.model, "field": spec.field, "summary": res.summary,
            "curve": curve, "path": res.path, "launch": res.launch, "n_plots": grid.n_plots, "noise": spec.noise}


def _client(workers: int, scheduler: str | None):
    from dask.distributed import Client, LocalCluster

    for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.worker",
                 "distributed.core", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.ERROR)  # the campaign reports its own progress
    if scheduler:
        return Client(scheduler), None
    # one core per worker: numba's own threads would oversubscribe the cores the workers share
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR,
                           env={"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
    return Client(cluster), cluster


def run_campaign(
    fields: dict[str, np.ndarray],
    strategies: Sequence[str],
    out: str | Path,
    *,
    cost_model: str = "paper",
    budget: float | None = None,
    seed: int = 0,
    plot_size: float = 3.0,
    n_classes: int = 4,
    sampling_limit: float = 0.5,
    noise: float = 0.0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> ResultStore:
    """Run (or finish) a campaign; return its store.

    Parameters
    ----------
    fields : dict model name -> array (F, rows, cols)
    strategies : names from :data:`fieldscout.strategies.STRATEGIES`
    out : folder of the store (``results.sqlite``) and of the tables written later
    noise : camera error rate (:meth:`NoisySensor.symmetric`); 0 = the paper's exact camera
    workers : Dask worker processes (default: one per core); 1 runs in this process
    scheduler : address of an existing Dask scheduler instead of a local cluster
    progress : called with (done, total, elapsed seconds) as missions finish
    """
    for s in strategies:
        if s not in STRATEGIES:
            raise InputError(f"unknown strategy {s!r}; choose from {', '.join(STRATEGIES)}")
    for m, arr in fields.items():
        if m not in MODELS:
            raise InputError(f"unknown model {m!r}; choose from {', '.join(MODELS)}")
        if arr.ndim != 3 or arr.min() < 0 or arr.max() >= n_classes:
            raise InputError(f"{m} fields must be (F, rows, cols) with classes 0..{n_classes - 1}")
    if not 0 <= noise < 1:
        raise InputError(f"noise must lie in [0, 1), got {noise!r}")
    cm = get_cost_model(cost_model)
    budget = cm.default_budget if budget is None else float(budget)
    out = Path(out)
    store = ResultStore(out / "results.sqlite")
    config = {"cost_model": cm.name, "budget": budget, "seed": seed, "plot_size": plot_size,
              "n_classes": n_classes, "sampling_limit": sampling_limit, "noise": float(noise),
              "fields": {m: [int(a.shape[0]), *map(int, a.shape[1:]), int(np.asarray(a, np.int64).sum())]
                         for m, a in fields.items()}}
    previous = store.meta("config")
    if previous is not None and previous != config:
        raise InputError(f"{out} holds a campaign with other settings ({previous}); use another --out")
    store.set_meta("config", config)
    done = store.done()
    specs = [MissionSpec(s, m, f, np.asarray(arr[f], dtype=np.int64), cm.name, budget, seed * 100_003 + f,
                         plot_size, n_classes, sampling_limit, float(noise))
             for m, arr in fields.items() for s in strategies for f in range(arr.shape[0])
             if (s, m, f) not in done]
    total = len(done) + len(specs)
    finished = len(done)
    t0 = time.perf_counter()
    if progress:
        progress(finished, total, 0.0)
    workers = workers or os.cpu_count() or 1
    if not specs:
        return store
    if workers == 1 and not scheduler:
        for spec in specs:
            store.put(run_one(spec))
            finished += 1
            if progress:
                progress(finished, total, time.perf_counter() - t0)
        return store
    from dask.distributed import as_completed

    client, cluster = _client(workers, scheduler)
    try:
        # greedy missions are the long ones: start them first so the tail of the campaign is short
        order = sorted(specs, key=lambda s: s.strategy not in ("greedy", "greedy-constrained"))
        futures = [client.submit(run_one, s, pure=False) for s in order]
        for fut in as_completed(futures):
            store.put(fut.result())
            finished += 1
            if progress:
                progress(finished, total, time.perf_counter() - t0)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return store
