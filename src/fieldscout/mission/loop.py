"""The mission: Algorithms 1-2 end to end, with a journal that survives a crash.

``run_mission`` asks the strategy for a plan, flies it observation by observation through a
:class:`~fieldscout.mission.vehicle.Vehicle` and :class:`~fieldscout.mission.vehicle.Sensor`,
updates the posterior after each observation, lets the strategy abandon the plan (replan), and
stops at the sampling limit, when the budget allows no further observation, or when the strategy
has nothing left worth observing. Every observation is journaled (flushed and synced) before the
next move; a resumed mission replays the journal through the same decisions, without flying,
and goes on from where it stopped.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..mrf.belief_propagation import Posterior
from ..mrf.model import PairwiseMRF
from ..quality import ces, eps_per_plot
from ..strategies import MissionView, Strategy, make_strategy
from .costs import CostModel, get_cost_model
from .journal import Journal
from .vehicle import Sensor, SimulatedUAV, TruthSensor, Vehicle

__all__ = ["TRACE_COLUMNS", "MissionResult", "default_launch", "run_mission"]

log = logging.getLogger(__name__)

TRACE_COLUMNS = ("step", "plot", "row", "col", "observed", "expected", "truth", "distance_m", "energy_j",
                 "budget_left", "replans", "ces", "eps_per_plot", "compute_s")

#: Half-width (plots) of the window in which BP reruns after one observation: the paper's
#: models move max-marginals by < 1 % beyond 4-9 plots.
LOCAL_UPDATE_HALF = 10


def default_launch(rows: int, cols: int) -> int:
    """The launch plot: the bottom-left corner (row rows-1, column 0), as in the paper's Fig. 5
    where the UAV starts at the bottom and works upwards."""
    return (rows - 1) * cols


@dataclass
class MissionResult:
    """What a mission returns.

    Attributes
    ----------
    posterior : Posterior
        Final beliefs; ``estimate`` is their MPM map, shape (rows, cols).
    trace : list of dict
        One row per observation, columns :data:`TRACE_COLUMNS`.
    summary : dict
        Strategy, model, cost model, budget, observations, distance_m, energy_j, replans,
        ces, eps_per_plot, compute_s, stop_reason, decision latencies.
    path : list of int
        Plots observed, in order, after the launch plot.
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
    if t.min() < 0 or t.max() >= model.n_classes:
        raise InputError(f"truth classes must lie in 0..{model.n_classes - 1}, found {t.min()}..{t.max()}")
    return t.astype(np.int64)


def run_mission(
    truth: ArrayLike | None,
    model: PairwiseMRF,
    strategy: str | Strategy = "replanning",
    cost_model: str | CostModel = "paper",
    budget: float | None = None,
    seed: int = 0,
    *,
    launch: int | None = None,
    sampling_limit: float = 0.5,
    sensor: Sensor | None = None,
    vehicle: Vehicle | None = None,
    journal: str | Path | None = None,
    header: dict[str, Any] | None = None,
    replay: Sequence[dict[str, Any]] = (),
    progress: Callable[[dict[str, Any]], None] | None = None,
    strategy_options: dict[str, Any] | None = None,
) -> MissionResult:
    """Fly a mission and return the map.

    Parameters
    ----------
    truth : array (rows, cols) or None
        The real field, for the simulated camera and for the metrics; ``None`` with a real sensor.
    model : PairwiseMRF
        The prior.
    strategy : name or Strategy
        ``"replanning"`` (the paper), ``"greedy"``, ``"greedy-constrained"``, ``"lattice"``, ``"random"``.
    cost_model : "paper", "energy" or a CostModel
    budget : float, optional
        In the cost model's unit (metres or joules); default the model's (4500 m / 60 kJ).
    seed : int
        Seeds the mission's generator (random designs); same seed, same mission.
    launch : int, optional
        Launch plot; default :func:`default_launch`.
    sampling_limit : float
        Stop after this fraction of the plots has been observed (the paper: 0.5).
    sensor, vehicle : optional
        Default: a :class:`TruthSensor` over ``truth`` and a :class:`SimulatedUAV`.
    journal : path, optional
        JSON-lines journal to write (``header`` is its first line).
    replay : records
        Journal records of an interrupted run of the same mission: they are replayed through
        the same decisions without flying, then the mission goes on (see ``fieldscout mission --resume``).
    progress : callable, optional
        Called with each trace row.
    """
    grid = model.grid
    t_true = _check_truth(truth, model)
    cm = get_cost_model(cost_model)
    budget = cm.default_budget if budget is None else budget
    if isinstance(budget, bool) or not isinstance(budget, int | float) or budget != budget or budget < 0:
        raise InputError(f"budget must be a non-negative number, got {budget!r}")
    if not 0 < sampling_limit <= 1:
        raise InputError(f"sampling_limit must lie in (0, 1], got {sampling_limit!r}")
    if launch is None:
        launch = default_launch(*grid.shape)
        if not model.mask[launch]:  # the corner is outside the field: take the nearest plot inside
            inside_plots = np.flatnonzero(model.mask)
            launch = int(inside_plots[np.argmin(grid.distance_m(launch, inside_plots, "euclidean"))])
    launch = int(grid.check_plots(launch, "launch plot"))
    if sensor is None:
        if t_true is None:
            raise InputError("a simulated mission needs the truth field (or pass a sensor)")
        sensor = TruthSensor(t_true)
    if vehicle is None:
        vehicle = SimulatedUAV(grid, cm, float(budget), launch)
    strat = make_strategy(strategy, **(strategy_options or {}))
    rng = np.random.default_rng(seed)
    inside = model.mask
    max_obs = int(np.floor(sampling_limit * int(inside.sum()) + 1e-9))
    posterior = model.posterior()
    view = MissionView(grid, model, posterior, vehicle.position, launch, vehicle.remaining_budget, cm, max_obs, rng)
    jr = Journal(journal, header or {}, resume=bool(replay)) if journal is not None else None
    trace: list[dict[str, Any]] = []
    path: list[int] = []
    decisions: list[float] = []
    stop_reason = "the strategy has nothing left worth observing"
    replayed = list(replay)
    # during replay the accounts are kept here and handed to the vehicle at the end
    acct = {"position": vehicle.position, "distance": vehicle.distance_m, "energy": vehicle.energy_j}
    t_mission = time.perf_counter()
    try:
        while True:
            t0 = time.perf_counter()
            plan = strat.next_plots(view)
            plan_s = time.perf_counter() - t0
            if not plan:
                break
            if len(path) >= len(replayed) and hasattr(vehicle, "follow_plan"):
                vehicle.follow_plan([p for p in plan if p not in view.posterior.observed])  # a real autopilot
            progressed = False
            for plot in plan:
                step = len(path)
                if step >= max_obs:
                    break
                if plot in view.posterior.observed or plot in view.posterior.likelihoods:
                    continue
                if not view.affordable_mask()[plot]:
                    continue  # a leg the budget (with the return reserve) no longer allows
                expected = int(np.argmax(view.posterior.marginals[plot]))
                if step < len(replayed):
                    rec = replayed[step]
                    if rec["plot"] != plot:
                        raise InputError(
                            f"journal step {step} observed plot {rec['plot']} but this mission chooses {plot}: "
                            "it is not the journal of this mission")
                    seen = int(rec["observed"])
                    leg = float(grid.distance_m(acct["position"], plot, cm.metric))
                    acct["position"] = plot
                    # the journal holds what the vehicle really spent (a real one measures it)
                    acct["distance"] = float(rec.get("distance_m", acct["distance"] + leg))
                    acct["energy"] = float(rec.get("energy_j", acct["energy"] + cm.energy(leg, 1)))
                    if step == len(replayed) - 1:
                        vehicle.restore(plot, acct["distance"], acct["energy"], step + 1)
                else:
                    vehicle.fly_to(plot)
                    vehicle.hover_for_observation()
                    seen = int(sensor.observe(plot))
                    if not 0 <= seen < model.n_classes:
                        raise InputError(
                            f"the sensor reported class {seen} at plot {plot}, outside 0..{model.n_classes - 1}")
                t1 = time.perf_counter()
                lik = sensor.likelihood(seen)
                if lik is None:
                    new_post = view.posterior.observe({plot: seen}, local_half=LOCAL_UPDATE_HALF)
                else:
                    new_post = view.posterior.observe(likelihoods={plot: lik}, local_half=LOCAL_UPDATE_HALF)
                path.append(plot)
                in_replay = step < len(replayed)
                distance = acct["distance"] if in_replay else vehicle.distance_m
                energy = acct["energy"] if in_replay else vehicle.energy_j
                remaining = float(budget) - cm.budget_use(distance, step + 1)
                view.posterior = new_post
                view.position = plot
                view.remaining_budget = remaining
                view.observations = path
                replan = strat.observed(view, plot, seen, expected)
                compute = plan_s + (time.perf_counter() - t1)
                plan_s = 0.0
                decisions.append(compute)
                r, c = grid.rowcol(plot)
                row = {"step": step, "plot": plot, "row": r, "col": c, "observed": seen, "expected": expected,
                       "truth": int(t_true.ravel()[plot]) if t_true is not None else None,
                       "distance_m": round(distance, 6), "energy_j": round(energy, 6),
                       "budget_left": round(remaining, 6), "replans": strat.replans,
                       "ces": None, "eps_per_plot": None, "compute_s": round(compute, 6)}
                if t_true is not None:
                    est = new_post.map()
                    row["ces"] = round(ces(est, t_true, inside), 6)
                    row["eps_per_plot"] = round(eps_per_plot(est, t_true, inside), 6)
                trace.append(row)
                if jr is not None and not in_replay:
                    jr.append({"type": "observation", "step": step, "plot": plot, "observed": seen,
                               "expected": expected, "distance_m": distance, "energy_j": energy})
                if progress is not None:
                    progress(row)
                progressed = True
                if replan:
                    break
            if len(path) >= max_obs or not progressed:
                break
    finally:
        if jr is not None:
            jr.close()
    if len(path) < len(replayed):
        raise InputError(f"the journal holds {len(replayed)} observations but this mission stops after {len(path)}")
    if len(path) >= max_obs:
        stop_reason = "sampling limit reached"
    elif not (view.affordable_mask() & ~view.posterior.observed_mask).any():
        stop_reason = "the budget allows no further observation"
    estimate = view.posterior.map().reshape(grid.shape)
    final_distance = vehicle.distance_m
    summary = {
        "strategy": getattr(strat, "name", type(strat).__name__),
        "model": model.name,
        "cost_model": cm.name,
        "budget": float(budget),
        "budget_unit": cm.budget_unit,
        "seed": int(seed),
        "launch": launch,
        "sampling_limit": sampling_limit,
        "observations": len(path),
        "distance_m": round(final_distance, 6),
        "return_leg_m": round(float(grid.distance_m(vehicle.position, launch, cm.metric)), 6)
        if cm.return_to_launch else 0.0,
        "energy_j": round(vehicle.energy_j, 6),
        "replans": strat.replans,
        "ces": round(ces(estimate, t_true, inside), 6) if t_true is not None else None,
        "eps_per_plot": round(eps_per_plot(estimate, t_true, inside), 6) if t_true is not None else None,
        "utility": round(view.posterior.utility(), 6),
        "compute_s": round(float(np.sum(decisions)), 6),
        "wall_s": round(time.perf_counter() - t_mission, 6),
        "decision_ms_median": round(1e3 * float(np.median(decisions)), 3) if decisions else 0.0,
        "decision_ms_max": round(1e3 * float(np.max(decisions)), 3) if decisions else 0.0,
        "stop_reason": stop_reason,
    }
    return MissionResult(view.posterior, estimate, trace, summary, path, launch, t_true)
