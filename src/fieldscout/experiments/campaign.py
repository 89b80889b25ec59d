"""Campaigns: every strategy on every field, from every launch point, at every budget, as
independent missions on Dask, resumable.

A campaign flies the product

    field sets x fields x launch points x budgets x priors x strategies

and keys each mission's record by ``(strategy, model, field_set, field, launch, budget)`` in its
:class:`~fieldscout.experiments.store.ResultStore`. ``run_campaign`` checks the settings against
the store first (and refuses a folder holding another campaign before writing anything), skips
the missions the store already holds, runs the others on a Dask ``LocalCluster`` (one
single-threaded worker process per core), on an existing scheduler, or in-process
(``workers=1``), and writes each record as it arrives.

Fields
    A *field set* is a name and either an array ``(F, rows, cols)`` of classes (every plot
    known, K = ``n_classes``; what ``fieldscout generate`` samples), or a
    :class:`~fieldscout.fields.TruthFields` with its own K and mask (real survey fields). Plots
    outside the mask are outside the model (``mask=``): never flown, never scored.
Plot sizes
    ``plot_size`` (the plot's side, or its width across the rows) and ``plot_length`` (its
    length along them; default ``plot_size``: square plots) apply to every field that stores
    none; a :class:`~fieldscout.fields.TruthFields` that stores a plot width or length is flown
    on it (a ``plot_size`` or ``plot_length`` given that contradicts it is refused). A side
    neither stored nor given is 3 m for the width, the width for the length.
Priors
    ``models=None``: each set is flown under the model it is named after (sampled sets
    ``"m1"``, ``"m2"``). Otherwise every set is flown under every named model, built on that
    field's grid with that field's K and mask.
Launch points (``launches``)
    ``"default"``: the bottom-left corner (the nearest plot inside the mask), as the paper;
    ``"corners"``: the four corners (bottom-left, bottom-right, top-left, top-right), each the
    nearest plot inside the mask, duplicates dropped; ``"random:N"``: N distinct plots inside
    the mask drawn uniformly.
Seeds (explicit, so that a campaign is reproducible and its strategies paired)
    The mission seed of field ``f`` of the ``s``-th set from launch ``l`` is
    ``SeedSequence(seed, spawn_key=(s, f, 0, l)).generate_state(1)[0]``, the same for every
    strategy, budget and prior (a random design and a noisy camera draw alike across them);
    ``random:N`` launch points are drawn with ``default_rng(SeedSequence(seed, spawn_key=(s, f, 1)))``.
Budgets
    Each budget is flown as its own mission (a strategy planning for 4500 m flies differently
    when given 1000 m).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import FolderLock, save_npy
from ..baselines import baseline_curves, true_commonest_share
from ..errors import InputError
from ..fields import TruthFields
from ..grid import FieldGrid
from ..mission import Mission, get_cost_model
from ..mrf import MODELS
from ..strategies import format_strategy_spec, parse_strategy_spec
from ..validation import check_bool, check_integer, check_number
from .store import ResultStore

__all__ = ["CHECKPOINTS", "LAUNCH_RULES", "REPORT_FILES", "STORE_FILES", "TIMING_KEYS", "CampaignField",
           "MissionSpec", "campaign_fields", "field_plot_sizes", "fields_fingerprint", "launch_plots", "mission_seed",
           "parse_launches", "run_campaign", "run_one"]

log = logging.getLogger(__name__)

#: Sampled fractions at which the map is scored, as in the paper's tables.
CHECKPOINTS = tuple(round(0.05 * i, 2) for i in range(11))
#: The ``launches`` rules.
LAUNCH_RULES = ("default", "corners", "random:N")
#: Summary entries that measure the machine, not the mission: kept apart in ``record["timing"]``
#: so that two runs of one campaign give identical records otherwise.
TIMING_KEYS = ("compute_s", "compile_s", "wall_s", "decision_ms_median", "decision_ms_max")


@dataclass(frozen=True)
class CampaignField:
    """One truth field of a campaign (plain data).

    Attributes
    ----------
    field_set : str
        Name of the set it belongs to.
    index : int
        Its index in the set.
    classes : ndarray of int8, shape (rows, cols)
        Classes 0..K-1, -1 outside the mask.
    n_classes : int
        K.
    plot_width_m, plot_length_m : float or None
        The plot size stored with the field (``None``: not stored).
    """

    field_set: str
    index: int
    classes: NDArray[np.int8]
    n_classes: int
    plot_width_m: float | None = None
    plot_length_m: float | None = None

    @property
    def mask(self) -> NDArray[np.bool_]:
        return self.classes >= 0

    @property
    def label(self) -> str:
        return f"{self.field_set}[{self.index}]"


@dataclass(frozen=True)
class MissionSpec:
    """One mission of a campaign (plain data: it travels to Dask workers).

    ``strategy`` is the canonical strategy spec (:func:`~fieldscout.strategies.format_strategy_spec`);
    ``truth`` holds -1 on plots outside the mask; ``plot_size`` is the plot's width (its side when
    square) and ``plot_length`` its length along the rows (``None``: square).
    """

    strategy: str
    model: str
    field_set: str
    field: int
    launch: int
    launch_plot: int
    truth: NDArray[np.int8]
    n_classes: int
    cost_model: str
    budget: float
    seed: int
    plot_size: float
    sampling_limit: float
    noise: float = 0.0
    learn: bool = False
    plot_length: float | None = None

    @property
    def key(self) -> tuple[str, str, str, int, int, float]:
        return (self.strategy, self.model, self.field_set, self.field, self.launch, self.budget)


def run_one(spec: MissionSpec) -> dict[str, Any]:
    """Fly one mission and reduce it to a record: its key, summary, quality curves and path.

    ``curve`` holds one entry per observation (index 0: before the first): observations,
    distance_m, energy_j, replans, ces and eps_per_plot of the MRF map, and ``commonest_ces``
    / ``nn_ces`` of the two baselines drawn from the same photos (``None`` before the first).
    """
    from ..mission import NoisySensor
    from ..quality import ces, eps_per_plot

    name, options = parse_strategy_spec(spec.strategy)
    classes = np.asarray(spec.truth)
    inside = classes >= 0
    rows, cols = classes.shape
    grid = FieldGrid(rows, cols, spec.plot_size, spec.plot_length)
    model = MODELS[spec.model](grid, n_classes=spec.n_classes, mask=None if inside.all() else inside.ravel())
    truth = np.where(inside, classes, 0).astype(np.int64)  # plots outside are never flown nor scored
    sensor = (NoisySensor.symmetric(truth, spec.n_classes, spec.noise, seed=spec.seed) if spec.noise else None)
    mission = Mission(name, options, spec.cost_model, spec.budget, spec.seed, launch=spec.launch_plot,
                      sampling_limit=spec.sampling_limit, learn=spec.learn)
    cpu0 = time.process_time()
    res = mission.fly(model, truth, sensor=sensor)
    cpu_s = time.process_time() - cpu0
    prior = model.posterior().map()
    base = baseline_curves(grid, res.path, [r["observed"] for r in res.trace], truth, spec.n_classes, model.mask)
    curve = {
        "observations": [0] + [r["step"] + 1 for r in res.trace],
        "distance_m": [0.0] + [r["distance_m"] for r in res.trace],
        "energy_j": [0.0] + [r["energy_j"] for r in res.trace],
        "replans": [0] + [r["replans"] for r in res.trace],
        "ces": [round(ces(prior, truth, model.mask), 6)] + [r["ces"] for r in res.trace],
        "eps_per_plot": [round(eps_per_plot(prior, truth, model.mask), 6)] + [r["eps_per_plot"] for r in res.trace],
        **base,
    }
    summary = {k: v for k, v in res.summary.items() if k not in TIMING_KEYS}
    timing = {k: res.summary[k] for k in TIMING_KEYS if k in res.summary}
    timing["cpu_s"] = round(cpu_s, 6)  # the worker's CPU: what a campaign costs, whatever else runs
    timing["numba_threads"] = numba.get_num_threads()
    return {"strategy": spec.strategy, "model": spec.model, "field_set": spec.field_set, "field": spec.field,
            "launch": spec.launch, "budget": spec.budget, "launch_plot": res.launch, "summary": summary,
            "timing": timing, "curve": curve, "path": res.path, "n_plots": int(model.mask.sum()),
            "grid": [grid.rows, grid.cols], "n_classes": spec.n_classes, "noise": spec.noise,
            "true_commonest_ces": round(true_commonest_share(truth, model.mask), 6)}


# ------------------------------------------------------------------ fields
def campaign_fields(fields: Mapping[str, ArrayLike | TruthFields], n_classes: int = 4) -> list[CampaignField]:
    """The campaign's fields, set by set in the mapping's order, checked.

    Parameters
    ----------
    fields : mapping set name -> array (F, rows, cols) or TruthFields
        Arrays hold classes 0..``n_classes``-1 on every plot; :class:`TruthFields` bring their
        own K and mask.
    n_classes : int
        K of the array sets.

    Raises
    ------
    InputError
        An empty mapping, a bad set name, an array that is not (F, rows, cols) integer classes in
        0..K-1.
    """
    if not isinstance(fields, Mapping) or not fields:
        raise InputError("a campaign needs at least one set of fields")
    out: list[CampaignField] = []
    for name, value in fields.items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][\w.+-]*", name):
            raise InputError(f"field set name {name!r}: use letters, digits and . _ + - (it names files)")
        sizes: tuple[float | None, float | None] = (None, None)
        if isinstance(value, TruthFields):
            k = value.n_classes
            arr = np.where(value.mask, value.classes, -1).astype(np.int8)
            sizes = (value.plot_width_m, value.plot_length_m)
        else:
            k = check_integer(n_classes, "n_classes", minimum=2)
            a = np.asarray(value)
            if a.ndim == 2:
                a = a[None]
            if a.ndim != 3 or 0 in a.shape or not np.issubdtype(a.dtype, np.integer):
                raise InputError(f"{name} fields must be integer classes of shape (F, rows, cols), got "
                                 f"{a.dtype} {a.shape}")
            if a.min() < 0 or a.max() >= k:
                raise InputError(f"{name} fields must hold classes 0..{k - 1}, found {a.min()}..{a.max()}")
            arr = a.astype(np.int8)
        for i in range(arr.shape[0]):
            out.append(CampaignField(name, i, arr[i], int(k), *sizes))
    return out


def fields_fingerprint(fields: Sequence[CampaignField]) -> str:
    """SHA-256 of every field's set name, index, K, shape, classes, mask and stored plot size, in
    order: the same fields in another order are another campaign (their seeds and keys differ)."""
    h = hashlib.sha256()
    for f in fields:
        h.update(repr((f.field_set, f.index, f.n_classes, f.classes.shape)).encode())
        if f.plot_width_m is not None or f.plot_length_m is not None:  # none stored: as it always was
            h.update(repr((f.plot_width_m, f.plot_length_m)).encode())
        h.update(np.ascontiguousarray(f.classes, dtype=np.int8).tobytes())  # -1 marks the mask
    return h.hexdigest()


# ----------------------------------------------------------------- launches
def parse_launches(rule: str) -> str:
    """The canonical ``launches`` rule, or an :class:`InputError`."""
    text = str(rule).strip().lower()
    if text in ("default", "corners"):
        return text
    m = re.fullmatch(r"random:(\d+)", text)
    if m is None or int(m.group(1)) < 1:
        raise InputError(f"launches must be default, corners or random:N (N >= 1), got {rule!r}")
    return f"random:{int(m.group(1))}"


def _nearest_inside(grid: FieldGrid, inside: NDArray[np.bool_], plot: int) -> int:
    if inside[plot]:
        return plot
    cand = np.flatnonzero(inside)
    return int(cand[np.argmin(grid.distance_m(plot, cand, "euclidean"))])  # argmin: lowest index on ties


def launch_plots(mask: ArrayLike, rule: str, rng: np.random.Generator | None = None) -> list[int]:
    """The launch plots of one field under ``rule`` (see the module docstring).

    Parameters
    ----------
    mask : array of bool, (rows, cols)
        Plots inside the field.
    rule : {"default", "corners", "random:N"}
    rng : numpy.random.Generator, optional
        Draws the ``random:N`` plots (required for that rule).

    Examples
    --------
    >>> launch_plots(np.ones((3, 4), bool), "corners")
    [8, 11, 0, 3]
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2 or not m.any():
        raise InputError("a launch needs a (rows, cols) mask with a plot inside")
    rule = parse_launches(rule)
    rows, cols = m.shape
    grid = FieldGrid(rows, cols)
    inside = m.ravel()
    if rule == "default":
        return [_nearest_inside(grid, inside, (rows - 1) * cols)]
    if rule == "corners":
        out: list[int] = []
        for corner in ((rows - 1) * cols, rows * cols - 1, 0, cols - 1):
            p = _nearest_inside(grid, inside, corner)
            if p not in out:
                out.append(p)
        return out
    n = int(rule.split(":")[1])
    cand = np.flatnonzero(inside)
    if n > cand.size:
        raise InputError(f"launches {rule}: the field has only {cand.size} plots inside")
    if rng is None:
        raise InputError("launches random:N needs a generator")
    return [int(p) for p in rng.choice(cand, size=n, replace=False)]


def mission_seed(seed: int, set_no: int, field: int, launch: int) -> int:
    """The seed of every mission on field ``field`` of set number ``set_no`` from launch
    ``launch`` (module docstring)."""
    ss = np.random.SeedSequence(seed, spawn_key=(set_no, field, 0, launch))
    return int(ss.generate_state(1, np.uint32)[0])


def _launch_rng(seed: int, set_no: int, field: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(set_no, field, 1)))


# ----------------------------------------------------------------- running
#: seconds to wait for a ``--scheduler`` to answer: a scheduler that is up answers at once
SCHEDULER_CONNECT_S = 10.0


def _client(workers: int, scheduler: str | None):
    from dask.distributed import Client, LocalCluster

    for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.worker",
                 "distributed.core", "distributed.http.proxy"):
        logging.getLogger(name).setLevel(logging.ERROR)  # the campaign reports its own progress
    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_CONNECT_S), None
        except ValueError as exc:  # dask's parse of the address
            raise InputError(f"--scheduler {scheduler!r}: not a Dask scheduler address such as tcp://HOST:8786 "
                             f"({' '.join(str(exc).split())[:120]})") from None
        except OSError as exc:  # dask's own wait is 30 s, and then a long chain of retries
            raise InputError(f"no Dask scheduler answered at {scheduler} within {SCHEDULER_CONNECT_S:g} s "
                             f"({' '.join(str(exc).split())[:120]}); is it running, and is the address right?"
                             ) from None
    # one core per worker; numba's threads are limited per task (_run_on_one_thread)
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _run_on_one_thread(spec: MissionSpec) -> dict[str, Any]:
    """:func:`run_one` with one numba thread, as each Dask task runs.

    The workers share the cores: numba's threads in each would only fight over them (greedy
    launches a parallel kernel every millisecond, on a few candidates), and greedy missions ran
    2-4 times slower than alone. ``NUMBA_NUM_THREADS=1`` in the workers' environment did not
    do it: a worker process re-imports the script that started the campaign, and numba with it,
    before that environment applies; hence the setting here, per task thread."""
    numba.set_num_threads(1)
    return run_one(spec)


def _budgets(cost_model: str, budget: float | None, budgets: Sequence[float] | None) -> list[float]:
    cm = get_cost_model(cost_model)
    if budgets is not None:
        if budget is not None:
            raise InputError("give one budget or a list of budgets, not both")
        if isinstance(budgets, str | bytes) or not isinstance(budgets, Sequence) or not budgets:
            raise InputError(f"budgets must be a non-empty list of numbers, got {budgets!r}")
        values = [check_number(b, "each budget", minimum=0.0) for b in budgets]
        if len(set(values)) != len(values):
            raise InputError(f"budgets repeat a value: {list(budgets)}")
        return sorted(values)
    return [cm.default_budget if budget is None else check_number(budget, "budget", minimum=0.0)]


def _strategy_specs(strategies: Sequence[str]) -> list[str]:
    if isinstance(strategies, str) or not strategies:
        raise InputError("strategies must be a non-empty list of strategy specs")
    specs = [format_strategy_spec(*parse_strategy_spec(s)) for s in strategies]
    if len(set(specs)) != len(specs):
        raise InputError(f"a strategy is named twice: {', '.join(specs)}")
    return specs


def _config_difference(previous: Mapping[str, Any], config: Mapping[str, Any]) -> str:
    keys = sorted(set(previous) | set(config))
    diff = [k for k in keys if json.dumps(previous.get(k), sort_keys=True) != json.dumps(config.get(k), sort_keys=True)]
    parts = []
    for k in diff:
        if k == "fields":
            try:
                was, now = dict(map(tuple, previous[k]["sets"])), dict(map(tuple, config[k]["sets"]))
            except (KeyError, TypeError, ValueError):  # a store of an earlier fieldscout
                parts.append("other fields")
                continue
            counts = [f"{name}: {was[name]} fields there, {now[name]} now" for name in sorted(set(was) & set(now))
                      if was[name] != now[name]]
            if set(was) != set(now):
                counts.append(f"field sets {', '.join(sorted(was))} there, {', '.join(sorted(now))} now")
            parts.append("other fields" + (f": {'; '.join(counts)}" if counts else " (the same counts, other plots)"))
        else:
            parts.append(f"{k} {previous.get(k)!r} there, {config.get(k)!r} now")
    return "; ".join(parts)


def _refuse_links(out: Path, names: Sequence[str]) -> None:
    for name in names:
        if (out / name).is_symlink():
            raise InputError(f"{out / name} is a symbolic link; fieldscout does not write through links")


#: The most worker processes a campaign starts: each holds its own interpreter, numba and NumPy
#: (a few hundred MB); far more than the cores only thrashes the machine.
MAX_WORKERS = 256

#: What a campaign writes in its folder: the store, and the report (:func:`write_report`); a
#: planted symbolic link among them is refused before anything is flown or written.
STORE_FILES = ("results.sqlite", "results.sqlite-wal", "results.sqlite-shm", "results.sqlite-journal")
REPORT_FILES = ("checkpoints.csv", "tables.csv", "quality_at_budget.csv", "fields.csv", "tables.md",
                "quality_vs_distance.png", "path_example.png")


def run_campaign(
    fields: Mapping[str, ArrayLike | TruthFields],
    strategies: Sequence[str],
    out: str | Path,
    *,
    models: Sequence[str] | None = None,
    cost_model: str = "paper",
    budget: float | None = None,
    budgets: Sequence[float] | None = None,
    launches: str = "default",
    seed: int = 0,
    plot_size: float | None = None,
    plot_length: float | None = None,
    n_classes: int = 4,
    sampling_limit: float = 0.5,
    noise: float = 0.0,
    learn: bool | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    lock: bool = True,
) -> ResultStore:
    """Run (or finish) a campaign; return its store.

    Parameters
    ----------
    fields : mapping set name -> array (F, rows, cols) or TruthFields
        See the module docstring (:func:`campaign_fields`).
    strategies : sequence of str
        Strategy specs, e.g. ``"lattice(rule=densest-whole)"``
        (:func:`~fieldscout.strategies.parse_strategy_spec`); records are keyed by the canonical spec.
    out : path
        Folder of the store (``results.sqlite``), of a copy of the fields (``fields-<set>.npy``,
        -1 outside the mask) and of the tables written later.
    models : sequence of str, optional
        Priors flown on every set; default: the model each set is named after.
    cost_model : "paper" or "energy"
    budget, budgets : optional
        One budget (default: the cost model's), or several, each flown as its own mission.
    launches : {"default", "corners", "random:N"}
    seed : int
        Seeds the missions and random launch points (module docstring).
    plot_size, plot_length : float, optional
        A plot's side in metres, or its width across the rows and its length along them, for
        the fields that store no plot size (module docstring); default 3 m square plots.
    n_classes : int
        K of the fields given as arrays.
    noise : float
        Camera error rate (:meth:`NoisySensor.symmetric`); 0 = the paper's exact camera.
    learn : bool, optional
        Re-estimate each mission's prior from its photos (``Mission(learn=True)``). Default: on
        when the fields are given as :class:`~fieldscout.fields.TruthFields` (real fields, whose
        frequencies and coupling nobody knows), off for arrays (fields sampled from the prior).
    workers : int, optional
        Dask worker processes (default: one per core); 1 runs in this process.
    scheduler : str, optional
        Address of an existing Dask scheduler instead of a local cluster.
    progress : callable, optional
        Called with (done, total, elapsed seconds) as missions finish.
    lock : bool
        Hold the folder's lock while running (pass ``False`` when the caller holds it).

    Raises
    ------
    InputError
        A bad setting, or a folder that holds a campaign with other settings (nothing in the
        folder is changed then), or that another command is writing.
    """
    specs_s = _strategy_specs(strategies)
    flist = campaign_fields(fields, n_classes)
    set_names = list(dict.fromkeys(f.field_set for f in flist))
    if models is None:
        bad = [s for s in set_names if s not in MODELS]
        if bad:
            raise InputError(f"field set {bad[0]!r} names no model: pass models (choose from {', '.join(MODELS)})")
        priors = {s: [s] for s in set_names}
    else:
        if isinstance(models, str) or not models:
            raise InputError("models must be a non-empty list of model names")
        for m in models:
            if m not in MODELS:
                raise InputError(f"unknown model {m!r}; choose from {', '.join(MODELS)}")
        priors = {s: list(dict.fromkeys(models)) for s in set_names}
    if isinstance(noise, bool) or not isinstance(noise, int | float) or not 0 <= noise < 1:
        raise InputError(f"noise must lie in [0, 1), got {noise!r}")
    if learn is None:
        learn = any(isinstance(v, TruthFields) for v in fields.values())
    learn = check_bool(learn, "learn")
    cm = get_cost_model(cost_model)
    budget_list = _budgets(cm.name, budget, budgets)
    launches = parse_launches(launches)
    seed = check_integer(seed, "seed", minimum=0)
    if workers is not None:  # 0 would have meant "every core"
        workers = check_integer(workers, "workers", minimum=1, maximum=MAX_WORKERS)
    sizes = field_plot_sizes(flist, plot_size, plot_length)
    plot_size = 3.0 if plot_size is None else check_number(plot_size, "plot_size", minimum=0.0, include_minimum=False)
    sampling_limit = check_number(sampling_limit, "sampling_limit", minimum=0.0, maximum=1.0,
                                  include_minimum=False)
    config = {"cost_model": cm.name, "budgets": budget_list, "seed": seed, "plot_size": plot_size,
              "sampling_limit": sampling_limit, "noise": float(noise), "launches": launches, "learn": learn,
              "fields": {"sets": [[s, sum(f.field_set == s for f in flist)] for s in set_names],
                         "sha256": fields_fingerprint(flist)}}
    if plot_length is not None:  # not given: the configuration as it always was
        config["plot_length"] = float(plot_length)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out, "campaign folder") if lock else contextlib.nullcontext():
        _refuse_links(out, [*STORE_FILES, *REPORT_FILES, *(f"fields-{s}.npy" for s in set_names)])
        if not (out / "results.sqlite").exists():
            found = [name for name in REPORT_FILES if (out / name).exists()]
            if found:  # a campaign's names, but no campaign's store: someone else's files
                raise InputError(f"{out} holds {', '.join(found[:3])} but no campaign store (results.sqlite): not a "
                                 "campaign's files to replace; choose another --out")
        store = ResultStore(out / "results.sqlite")
        previous = store.meta("config")
        if previous is not None and previous != config:
            store.close()
            raise InputError(f"{out} holds a campaign with other settings ({_config_difference(previous, config)}); "
                             "use another --out")
        # the settings are checked: only now is anything in the folder written
        store.set_meta("config", config)
        for s in set_names:
            save_npy(out / f"fields-{s}.npy", np.stack([f.classes for f in flist if f.field_set == s]))
        todo = _missions(flist, set_names, priors, specs_s, budget_list, launches, cm.name, seed, sizes,
                         sampling_limit, float(noise), learn)
        done = store.done()
        pending = [m for m in todo if m.key not in done]
        total = len(todo)
        _run(store, pending, total - len(pending), total, workers, scheduler, progress)
        return store


def _missions(flist: Sequence[CampaignField], set_names: Sequence[str], priors: Mapping[str, list[str]],
              strategies: Sequence[str], budgets: Sequence[float], launches: str, cost_model: str, seed: int,
              sizes: Sequence[tuple[float, float | None]], sampling_limit: float, noise: float,
              learn: bool) -> list[MissionSpec]:
    out = []
    for f, (width, length) in zip(flist, sizes, strict=True):
        s_no = set_names.index(f.field_set)
        rng = _launch_rng(seed, s_no, f.index) if launches.startswith("random") else None
        plots = launch_plots(f.mask, launches, rng)
        for li, lp in enumerate(plots):
            ms = mission_seed(seed, s_no, f.index, li)
            for model in priors[f.field_set]:
                for b in budgets:
                    for s in strategies:
                        out.append(MissionSpec(s, model, f.field_set, f.index, li, lp, f.classes, f.n_classes,
                                               cost_model, float(b), ms, width, sampling_limit, noise,
                                               learn, length))
    return out


def field_plot_sizes(flist: Sequence[CampaignField], plot_size: float | None,
                plot_length: float | None) -> list[tuple[float, float | None]]:
    """Each field's plot (width, length or ``None`` when square): stored with the field, else
    given, else 3 m square (module docstring); a given size contradicting a stored one is an
    :class:`InputError`."""
    given = [check_number(v, name, minimum=0.0, include_minimum=False) if v is not None else None
             for v, name in ((plot_size, "plot_size"), (plot_length, "plot_length"))]
    out = []
    for f in flist:
        for stored, value, name, what in ((f.plot_width_m, given[0], "plot_size", "width"),
                                          (f.plot_length_m, given[1], "plot_length", "length")):
            if stored is not None and value is not None and not math.isclose(stored, value, rel_tol=1e-9):
                raise InputError(f"{name} {value:g} m contradicts the plot {what} {stored:g} m stored with field "
                                 f"{f.label}; leave it out to fly the stored size")
        width = f.plot_width_m if f.plot_width_m is not None else given[0] if given[0] is not None else 3.0
        length = f.plot_length_m if f.plot_length_m is not None else given[1]
        out.append((float(width), None if length is None or length == width else float(length)))
    return out


def _cost_rank(spec: MissionSpec) -> tuple:
    # greedy missions are the long ones, and the larger budgets and fields: start them first so
    # that the tail of the campaign is short
    greedy = spec.strategy.split("(")[0] in ("greedy", "greedy-constrained")
    return (not greedy, -spec.budget, -spec.truth.size)


def _run(store: ResultStore, specs: list[MissionSpec], finished: int, total: int, workers: int | None,
         scheduler: str | None, progress: Callable[[int, int, float], None] | None) -> None:
    t0 = time.perf_counter()
    if not specs:
        if progress:
            progress(finished, total, 0.0)
        return
    workers = workers or os.cpu_count() or 1
    if workers == 1 and not scheduler:
        if progress:
            progress(finished, total, 0.0)
        for spec in specs:
            store.put(run_one(spec))
            finished += 1
            if progress:
                progress(finished, total, time.perf_counter() - t0)
        return
    from dask.distributed import as_completed

    client, cluster = _client(workers, scheduler)  # before the progress bar: an unreachable one is one line
    if progress:
        progress(finished, total, time.perf_counter() - t0)
    try:
        futures = [client.submit(_run_on_one_thread, s, pure=False) for s in sorted(specs, key=_cost_rank)]
        for fut in as_completed(futures):
            store.put(fut.result())
            finished += 1
            if progress:
                progress(finished, total, time.perf_counter() - t0)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
