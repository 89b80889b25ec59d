"""A mission's configuration (:class:`Mission`), what it returns (:class:`MissionResult`), and
the one-call convenience :func:`run_mission`.

:class:`Mission` holds settings only (scikit-learn style): the command line, the journal header
and campaigns all describe a mission with the same object, and :meth:`Mission.fly` creates the
state of each flight afresh, so one configured mission flies any number of fields.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import array_fingerprint
from ..baselines import commonest_class_map, nearest_neighbour_map, true_commonest_share
from ..costs import CostModel, get_cost_model
from ..errors import InputError, JournalMismatchError
from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior
from ..mrf.model import PairwiseMRF
from ..quality import ces, eps_per_plot
from ..strategies import DEFAULT_STRATEGY, Strategy, make_strategy
from ..validation import check_bool, check_integer, check_number
from .journal import (
    Journal,
    JournalContents,
    JournalWriter,
    ReplayedPlansCheck,
    read_journal,
    refuse_existing_journal,
)
from .knowledge import Learner, MapKnowledge, PriorLearner, describe_prior
from .loop import DecisionClock, MissionState, fly
from .observers import Observers, TraceRecorder
from .replay import Replay
from .vehicle import NoisySensor, Sensor, SimulatedUAV, TruthSensor, Vehicle
from .warmup import compile_kernels

__all__ = ["Mission", "MissionResult", "default_launch", "model_fingerprint", "run_mission"]


def default_launch(rows: int, cols: int) -> int:
    """The launch plot: the bottom-left corner (row rows-1, column 0), as in the paper's Fig. 5
    where the UAV starts at the bottom and works upwards."""
    return (rows - 1) * cols


def model_fingerprint(model: PairwiseMRF) -> str:
    """A short SHA-256 of a model's grid (its plot sizes included), potentials and mask: ties a
    journal to its prior."""
    g = model.grid
    sizes = (g.plot_size_m,) if g.is_square else (g.plot_size_m, g.plot_length_m)  # square: as it always was
    h = hashlib.sha256(repr((g.rows, g.cols, *sizes, model.n_classes)).encode())
    for a in (model.log_along, model.log_across, model.log_unary, model.mask):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


@dataclass
class MissionResult:
    """What a mission returns.

    Attributes
    ----------
    posterior : Posterior
        Final beliefs (under the final, possibly re-estimated, prior; a learning mission's
        averaged over its couplings' posterior, ``FitResult.averaged_posterior``).
    estimate : ndarray (rows, cols)
        Their MPM map.
    trace : list of dict
        One row per observation, columns :data:`~fieldscout.mission.observers.TRACE_COLUMNS`.
    summary : dict
        Settings, observations, distance_m, energy_j, replans, ces, eps_per_plot, compute_s,
        compile_s, decision latencies, stop_reason, and what the strategy decided.
    path : list of int
        Plots observed, in order, after the launch plot.
    launch : int
    truth : ndarray (rows, cols) or None
    """

    posterior: Posterior
    estimate: NDArray[np.int64]
    trace: list[dict[str, Any]]
    summary: dict[str, Any]
    path: list[int]
    launch: int
    truth: NDArray[np.int64] | None = None
    info: dict[str, Any] = field(default_factory=dict)


def _check_truth(truth: ArrayLike | None, model: PairwiseMRF) -> NDArray[np.int64] | None:
    if truth is None:
        return None
    t = np.asarray(truth)
    if t.shape != model.grid.shape:
        raise InputError(f"truth has shape {t.shape}, the model's field is {model.grid.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise InputError(f"truth must hold integer classes, got dtype {t.dtype}")
    inside = model.mask.reshape(t.shape)
    v = t[inside]
    if v.min() < 0 or v.max() >= model.n_classes:
        where = " inside the field" if not inside.all() else ""
        raise InputError(f"truth classes{where} must lie in 0..{model.n_classes - 1}, found {v.min()}..{v.max()}")
    # outside the field (a campaign's files mark it -1) no plot is flown or scored
    return np.where(inside, t, 0).astype(np.int64)


@dataclass(frozen=True)
class Mission:
    """How to fly: the strategy, the cost model and budget, the seed, the launch plot, the limit.

    Parameters
    ----------
    strategy : name or Strategy
        A name of :data:`fieldscout.strategies.STRATEGIES` (with ``strategy_options`` for its
        constructor), or a configured strategy object.
    cost_model : "paper", "energy" or a CostModel
    budget : float, optional
        In the cost model's unit (metres or joules); default the model's (4500 m / 60 kJ).
    seed : int
        Seeds the mission's generator (random designs); same seed, same mission.
    launch : int, optional
        Launch plot; default the bottom-left corner (the nearest plot inside a field boundary).
    sampling_limit : float
        Stop after this fraction of the plots inside the field has been observed (the paper: 0.5).
    learn : bool
        Re-estimate the prior's class frequencies and couplings from the photos before each
        (re)plan (:class:`~fieldscout.mission.knowledge.PriorLearner`); the map and the next
        goals then come from the re-estimated prior.
    """

    strategy: str | Strategy = DEFAULT_STRATEGY
    strategy_options: Mapping[str, Any] = field(default_factory=dict)
    cost_model: str | CostModel = "paper"
    budget: float | None = None
    seed: int = 0
    launch: int | None = None
    sampling_limit: float = 0.5
    learn: bool = False

    def __post_init__(self) -> None:
        cm = get_cost_model(self.cost_model)
        object.__setattr__(self, "cost_model", cm)
        budget = cm.default_budget if self.budget is None else check_number(self.budget, "budget", minimum=0.0)
        object.__setattr__(self, "budget", float(budget))
        object.__setattr__(self, "seed", check_integer(self.seed, "seed", minimum=0))
        object.__setattr__(self, "sampling_limit", check_number(
            self.sampling_limit, "sampling_limit", minimum=0.0, maximum=1.0, include_minimum=False))
        if self.launch is not None:
            object.__setattr__(self, "launch", check_integer(self.launch, "launch", minimum=0))
        object.__setattr__(self, "strategy_options", dict(self.strategy_options or {}))
        object.__setattr__(self, "learn", check_bool(self.learn, "learn"))
        make_strategy(self.strategy, **self.strategy_options)  # an unknown name or option fails here

    # ------------------------------------------------------------ description
    @property
    def strategy_name(self) -> str:
        s = self.strategy
        return s if isinstance(s, str) else str(getattr(s, "name", type(s).__name__))

    def to_config(self) -> dict[str, Any]:
        """The settings as plain JSON-able data (the journal header, campaign records)."""
        assert isinstance(self.cost_model, CostModel)
        return {"strategy": self.strategy_name, "strategy_options": dict(self.strategy_options),
                "cost_model": dataclasses.asdict(self.cost_model), "budget": self.budget, "seed": self.seed,
                "launch": self.launch, "sampling_limit": self.sampling_limit, "learn": self.learn}

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> Mission:
        """The mission :meth:`to_config` described."""
        try:
            cm = config["cost_model"]
            cost_model = CostModel(**cm) if isinstance(cm, Mapping) else cm
            return cls(strategy=config["strategy"], strategy_options=config.get("strategy_options") or {},
                       cost_model=cost_model, budget=config["budget"], seed=config["seed"],
                       launch=config.get("launch"), sampling_limit=config["sampling_limit"],
                       learn=bool(config.get("learn", False)))
        except (KeyError, TypeError) as exc:
            raise InputError(f"not a mission configuration ({exc})") from None

    def header(self, model: PairwiseMRF, truth: ArrayLike | None,
               extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """What the journal's first line records: these settings, the prior's and the truth's
        fingerprints, and anything the caller adds (the command line's own settings)."""
        own = {"mission": self.to_config(), "model": {"name": model.name, "fingerprint": model_fingerprint(model)},
               "grid": _grid_record(model.grid),
               "truth": None if truth is None else array_fingerprint(np.asarray(truth))}
        extra = dict(extra or {})
        clash = sorted(({"type", "version"} | set(own)) & set(extra))
        if clash:  # overwritten, the journal could never be resumed
            raise InputError(f"header keys {', '.join(map(repr, clash))} are the journal's own; name yours otherwise")
        try:  # before the journal's file is opened (and emptied)
            json.dumps(extra, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise InputError(f"header must hold plain JSON data (str, int, float, bool, None, lists, dicts): {exc}"
                             ) from None
        return {**own, **extra}

    def launch_plot(self, model: PairwiseMRF) -> int:
        grid = model.grid
        if self.launch is not None:
            launch = int(grid.check_plots(self.launch, "launch plot"))
            if not model.mask[launch]:
                raise InputError(f"launch plot {launch} lies outside the field")
            return launch
        launch = default_launch(*grid.shape)
        if not model.mask[launch]:  # the corner is outside the field: take the nearest plot inside
            inside = np.flatnonzero(model.mask)
            launch = int(inside[np.argmin(grid.distance_m(launch, inside, "euclidean"))])
        return launch

    # ------------------------------------------------------------------ flying
    def fly(
        self,
        model: PairwiseMRF,
        truth: ArrayLike | None = None,
        *,
        sensor: Sensor | None = None,
        vehicle: Vehicle | None = None,
        journal: str | Path | None = None,
        header: Mapping[str, Any] | None = None,
        resume: JournalContents | Sequence[dict[str, Any]] | str | os.PathLike | None = None,
        observers: Sequence[object] = (),
        progress: Callable[[dict[str, Any]], None] | None = None,
        learner: Learner | None = None,
        overwrite_journal: bool = False,
    ) -> MissionResult:
        """Fly one mission over ``model``'s field and return the map.

        Parameters
        ----------
        model : PairwiseMRF
            The prior at take-off.
        truth : array (rows, cols), optional
            The real field, for the simulated camera and for the metrics; ``None`` with a real sensor.
        sensor, vehicle : optional
            Default: a :class:`TruthSensor` over ``truth`` and a :class:`SimulatedUAV`.
        journal : path, optional
            JSON-lines journal to write (a new one, or appended to when resuming). An existing
            file there is refused, unless resuming or ``overwrite_journal``.
        header : mapping, optional
            Extra entries for a new journal's header (the command line's settings).
        resume : path, JournalContents or observation records, optional
            An interrupted run of this same mission (its journal's path, or what
            :func:`~fieldscout.mission.read_journal` read from it): it is replayed through the same decisions
            without flying (checked against the journal's fingerprints and records), then the
            mission goes on.
        observers : sequence
            Objects with ``on_plan`` / ``on_observation`` / ``on_stop`` methods.
        progress : callable, optional
            Called with each trace row.
        learner : callable, optional
            Re-estimates the prior from the photos before each (re)plan; default a
            :class:`~fieldscout.mission.knowledge.PriorLearner` when the mission learns.
        overwrite_journal : bool
            Start ``journal`` afresh even if a file is there (its photos are lost).
        """
        t_true = _check_truth(truth, model)
        cm = self.cost_model
        assert isinstance(cm, CostModel) and self.budget is not None
        launch = self.launch_plot(model)
        contents = _contents(resume)
        if contents is not None and contents.header:
            self._check_resumable(contents.header, model, t_true)
        if journal is not None and contents is None and not overwrite_journal:
            refuse_existing_journal(journal)  # before the flight's checks spend any time
        if sensor is None:
            if t_true is None:
                raise InputError("a simulated mission needs the truth field (or pass a sensor)")
            sensor = TruthSensor(t_true)
        elif not isinstance(sensor, Sensor):
            raise InputError(f"sensor {type(sensor).__name__} has no observe(plot) and likelihood(observed) methods")
        elif isinstance(sensor, TruthSensor | NoisySensor) and sensor.truth.size != model.grid.n_plots:
            raise InputError(f"the sensor's truth has {sensor.truth.size} plots, the field {model.grid.n_plots}")
        elif isinstance(sensor, NoisySensor) and sensor.confusion.shape[0] != model.n_classes:
            raise InputError(f"the sensor sees {sensor.confusion.shape[0]} classes, the model has {model.n_classes}")
        if vehicle is None:
            vehicle = SimulatedUAV(model.grid, cm, self.budget, launch)
        elif vehicle.launch != launch:
            raise InputError(f"the vehicle's launch plot {vehicle.launch} is not the mission's {launch}")
        strategy = make_strategy(self.strategy, **self.strategy_options)
        inside = model.mask
        max_obs = int(np.floor(self.sampling_limit * int(inside.sum()) + 1e-9))
        compile_s = compile_kernels()
        replay = Replay(contents.observations if contents else [])
        if replay.active:
            vehicle, sensor = replay.wrap(vehicle, sensor)
        trace = TraceRecorder(model.grid, t_true, inside, progress)
        watchers: list[object] = [trace, *observers]
        if contents is not None and (contents.plans or contents.priors):
            watchers.insert(0, ReplayedPlansCheck(contents.plans, contents.priors))
        writer = None
        if journal is not None:
            jr = Journal(journal, resume=True) if contents is not None else Journal(
                journal, self.header(model, t_true, header), overwrite=overwrite_journal)
            writer = JournalWriter(jr, contents)
            watchers.insert(1, writer)
        if learner is None and self.learn:
            learner = PriorLearner()
        knowledge = MapKnowledge(model, learner)
        state = MissionState(knowledge, vehicle, sensor, cm, max_obs, np.random.default_rng(self.seed))
        clock = DecisionClock()
        t_start = time.perf_counter()
        try:
            stop_reason = fly(strategy, state, Observers(watchers), clock)
        finally:
            if writer is not None:
                writer.close()
        if replay.active:
            raise JournalMismatchError(f"the journal holds {len(replay.records)} observations but this mission "
                                       f"stops after {len(state.path)}: it is not the journal of this mission")
        return self._result(strategy, state, trace, clock, stop_reason, t_true, launch, compile_s,
                            time.perf_counter() - t_start)

    def _check_resumable(self, header: Mapping[str, Any], model: PairwiseMRF, truth: NDArray | None) -> None:
        def same(a: object, b: object) -> bool:
            return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)

        if "mission" in header and not same(header["mission"], self.to_config()):
            raise JournalMismatchError("the journal was written by a mission with other settings: "
                                       "it is not the journal of this mission")
        grid = header.get("grid")
        if isinstance(grid, Mapping) and not same(grid, _grid_record(model.grid)):
            was, now = (f"{g['rows']} x {g['cols']} plots of {g['plot_length_m']:g} m x {g['plot_width_m']:g} m"
                        for g in (grid, _grid_record(model.grid)))
            raise JournalMismatchError(f"the journal was flown over {was} (length x width), this mission has {now}: "
                                       "it is not the journal of this mission")
        fp = (header.get("model") or {}).get("fingerprint")
        if fp is not None and fp != model_fingerprint(model):
            raise JournalMismatchError("the journal was written over another prior or field grid: "
                                       "it is not the journal of this mission")
        if truth is not None and header.get("truth") is not None and header["truth"] != array_fingerprint(truth):
            raise JournalMismatchError("the truth field differs from the one the journal was flown over: "
                                       "it is not the journal of this mission")

    def _result(self, strategy: Strategy, state: MissionState, trace: TraceRecorder, clock: DecisionClock,
                stop_reason: str, truth: NDArray[np.int64] | None, launch: int, compile_s: float,
                wall_s: float) -> MissionResult:
        k = state.knowledge
        grid = k.model.grid
        inside = k.model.mask
        post = k.posterior
        estimate = post.map().reshape(grid.shape)
        cm = self.cost_model
        assert isinstance(cm, CostModel)
        v = state.vehicle
        decisions = clock.decisions
        summary: dict[str, Any] = {
            "strategy": strategy.name,
            "strategy_options": dict(self.strategy_options),
            "model": k.initial_model.name,
            "n_classes": k.initial_model.n_classes,
            "cost_model": cm.name,
            "budget": self.budget,
            "budget_unit": cm.budget_unit,
            "seed": self.seed,
            "launch": launch,
            "launch_row_col": [int(x) for x in grid.rowcol(launch)],
            "plot_width_m": grid.plot_width_m,
            "plot_length_m": grid.plot_length_m,
            "sampling_limit": self.sampling_limit,
            "observations": len(state.path),
            "distance_m": round(v.distance_m, 6),
            "return_leg_m": round(float(grid.distance_m(v.position, launch, cm.metric)), 6)
            if cm.return_to_launch else 0.0,
            "energy_j": round(v.energy_j, 6),
            "replans": strategy.replans,
            "ces": round(ces(estimate, truth, inside), 6) if truth is not None else None,
            "eps_per_plot": round(eps_per_plot(estimate, truth, inside), 6) if truth is not None else None,
            "utility": round(post.utility(), 6),
            "compute_s": round(float(np.sum(decisions)), 6),
            "compile_s": round(compile_s, 6),
            "wall_s": round(wall_s, 6),
            "decision_ms_median": round(1e3 * float(np.median(decisions)), 3) if decisions else 0.0,
            "decision_ms_max": round(1e3 * float(np.max(decisions)), 3) if decisions else 0.0,
            "stop_reason": stop_reason,
        }
        if truth is not None and state.path:
            seen = dict(zip(state.path, (r["observed"] for r in trace.rows), strict=True))
            for label, est in (("commonest", commonest_class_map(grid, seen, k.model.n_classes, inside)),
                               ("nearest_neighbour", nearest_neighbour_map(grid, seen, inside))):
                summary[f"baseline_{label}_ces"] = round(ces(est, truth, inside), 6)
            summary["true_commonest_share"] = round(true_commonest_share(truth, inside), 6)
        if (trace.final_prior is not None or k.landed_points) and trace.rows:
            # the end-of-flight re-estimation (from every photo) and the average over the
            # couplings change the map, not the photos: the last row shows the map as landed,
            # the one summary.json and the outputs hold
            last = trace.rows[-1]
            if trace.final_prior is not None:
                last["prior"] = trace.final_prior
            if truth is not None:
                last["ces"], last["eps_per_plot"] = summary["ces"], summary["eps_per_plot"]
        summary["learn"] = k.learner is not None
        summary["prior"] = describe_prior(k.model)
        if k.learner is not None:
            summary["initial_prior"] = describe_prior(k.initial_model)
            summary["map_couplings_averaged"] = k.landed_points
        outcome = strategy.outcome()
        if outcome:
            summary["decided"] = outcome
        return MissionResult(post, estimate, trace.rows, summary, list(state.path), launch, truth)


def _grid_record(grid: FieldGrid) -> dict[str, Any]:
    """The field grid as the journal header records it: rows, columns and the plot's sizes."""
    return {"rows": grid.rows, "cols": grid.cols, "plot_width_m": grid.plot_width_m,
            "plot_length_m": grid.plot_length_m}


def _contents(resume: JournalContents | Sequence[dict[str, Any]] | str | os.PathLike | None
              ) -> JournalContents | None:
    if resume is None:
        return None
    if isinstance(resume, JournalContents):
        return resume
    if isinstance(resume, str | os.PathLike):  # the journal's file: the natural thing to pass
        return read_journal(Path(resume))
    records = list(resume)
    if not (all(isinstance(r, Mapping) for r in records)
            and all("plot" in r for r in records if r.get("type", "observation") == "observation")):
        raise InputError("resume takes a journal (its path, or read_journal's contents), or its observation "
                         "records (dicts with 'plot', 'observed', ...)")
    if not records:
        return None
    return JournalContents({}, [r for r in records if r.get("type", "observation") == "observation"],
                           [r for r in records if r.get("type") == "plan"],
                           [r for r in records if r.get("type") == "prior"])


def run_mission(
    truth: ArrayLike | None,
    model: PairwiseMRF,
    strategy: str | Strategy = DEFAULT_STRATEGY,
    cost_model: str | CostModel = "paper",
    budget: float | None = None,
    seed: int = 0,
    *,
    launch: int | None = None,
    sampling_limit: float = 0.5,
    strategy_options: Mapping[str, Any] | None = None,
    sensor: Sensor | None = None,
    vehicle: Vehicle | None = None,
    journal: str | Path | None = None,
    header: Mapping[str, Any] | None = None,
    replay: JournalContents | Sequence[dict[str, Any]] | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    observers: Sequence[object] = (),
    learn: bool = False,
    learner: Learner | None = None,
    overwrite_journal: bool = False,
) -> MissionResult:
    """Fly one mission and return the map: ``Mission(...).fly(model, truth, ...)`` in one call.

    See :class:`Mission` for the settings and :meth:`Mission.fly` for the rest.

    Examples
    --------
    >>> import fieldscout as fs
    >>> model = fs.mrf.m1(fs.FieldGrid(6, 7))
    >>> truth = model.sample(1, seed=0)[0]
    >>> run_mission(truth, model, "lattice", "paper", 100.0).summary["observations"] > 0
    True
    """
    mission = Mission(strategy, strategy_options or {}, cost_model, budget, seed, launch, sampling_limit, learn)
    return mission.fly(model, truth, sensor=sensor, vehicle=vehicle, journal=journal, header=header,
                       resume=replay, observers=observers, progress=progress, learner=learner,
                       overwrite_journal=overwrite_journal)
