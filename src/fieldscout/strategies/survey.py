"""``survey``: plan the whole remaining budget against the model, and re-plan as photos come in.

Before take-off the strategy weighs a small portfolio of plans for the whole budget, each built
against the prior and scored by its expected map quality on fields sampled from the prior (the
rule that picks the best systematic design, :func:`~fieldscout.strategies.designs.best_design`):

* the best systematic design for the budget itself;
* a systematic design for a share of the budget (and of the photos), completed by photos chosen
  for the rest of the budget by a coverage objective (:mod:`~fieldscout.strategies.coverage`):
  the design spreads the photos evenly, the completion puts the rest where they tell most;
* photos chosen by the coverage objective alone.

The plan with the highest expected quality is flown, with two rules in favour of the best
systematic design (the simpler plan, and the honest baseline): another plan is flown only when
its paired advantage over the design on the ranking fields exceeds ``beat_design_by`` standard
errors (with 16 fields a small advantage is often noise), and, with ``keep_edges``, only when it
is also expected to map the field's margins (the outer two plots) at least as well. Each coverage
plan is in the portfolio once per weight of ``edge_weights`` on those margins: counting every plot
alike under-photographs them, since a photo near the edge informs fewer plots.

The design part is kept all flight long; the chosen part is re-planned from the current beliefs
about ``max_replans`` times a mission (every ``replan_every`` photos at least) and when the photos
depart from what was expected by more than ``surprise`` classes on average, with the budget and
photos then left: that is where the photos seen so far pay, by placing the rest where the map is
still uncertain. When the mission learns the field, the re-plans use the re-estimated prior, and
the take-off plan is a systematic design for part of the budget (the prior at take-off is a
guess), unless the portfolio keeps a design that reaches the photo limit (dense photos), which
is then flown whole. Because the best systematic design is one of the candidates, the plan flown
is expected to map at least as well as that design (up to the noise of the ranking fields).

On a large field (above :data:`~fieldscout.strategies.coverage.LARGE_FIELD_PLOTS` plots, e.g.
a 100 ha field of 333 x 333 plots) the same plan is made within about a second per decision:
the portfolio is scored by :func:`~fieldscout.strategies.designs.drawn_scores` (the designs'
photos drawn from the prior one after the other; no whole fields sampled), the chosen photos
come from :func:`~fieldscout.strategies.coverage.thinned_candidates` (the reachable plots on a
lattice of about 8000, and the design's plots), and the take-off's coverage values are carried
into the first re-plan and updated there only where the photos moved the beliefs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from .._threads import map_on_threads
from ..errors import InputError
from ..grid import FieldGrid
from ..mrf.belief_propagation import Posterior, infer
from ..mrf.fitting import MRFParameters
from ..mrf.model import PairwiseMRF
from ..quality import influence_extent
from ..validation import check_bool, check_integer, check_number
from .base import MissionView, StrategyBase
from .coverage import (
    LARGE_FIELD_PLOTS,
    OBJECTIVES,
    REUSE_TOL,
    CoverageValues,
    RoutePlan,
    edge_mask,
    edge_weights,
    plan_coverage,
    route_budget,
    thinned_candidates,
)
from .designs import (
    ChosenDesign,
    _model_key,
    _sampled_fields,
    best_designs,
    drawn_scores,
    expected_scores,
    prior_posterior,
    ranking_draws,
)

__all__ = ["Survey", "SurveyChoice", "compile_large_field_kernels"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SurveyChoice:
    """The plan picked before take-off: its design share, design, objective and expected CES."""

    share: float
    design: str | None
    objective: str | None
    committed: tuple[int, ...]
    plots: tuple[int, ...]
    expected_ces: float
    candidates: tuple[tuple[float, str | None, str | None, float], ...]
    edge_weight: float = 1.0


_CHOICES: OrderedDict[tuple, SurveyChoice] = OrderedDict()
_CHOICE_CACHE_SIZE = 128


class Survey(StrategyBase):
    """Plan the whole remaining budget against the model; re-plan the chosen photos in flight.

    Parameters
    ----------
    shares : sequence of float
        Budget shares given to a systematic design in the portfolio (1.0 = the design alone,
        0.0 = the coverage objective alone).
    objectives : sequence of {"coverage", "sectors"}
        Coverage objectives tried for the chosen photos.
    replan_every : int
        Re-plan the chosen photos after this many photos (at least; see ``max_replans``).
    max_replans : int
        At most about this many re-plans in a mission (surprises aside): with many photos
        planned (a dense survey under the paper's cost model) the re-plans are spaced further
        apart, so that the whole mission's deciding stays within a second of CPU on the paper's
        field. 6 rather than 12: on 30 fields per case (M2 600 m, 40 kJ) the CES moved by
        -0.0005 +- 0.0015 and +0.000 +- 0.000 for 40 % less CPU.
    surprise : float
        Also re-plan when the mean |seen - expected| class difference since the last plan
        exceeds this (after at least two photos).
    samples : int
        Fields sampled from the prior to score the portfolio.
    learning_share : float
        When the mission learns its prior, the portfolio (scored under a prior that is only a
        guess) is skipped: the best systematic design for this share of the budget is flown
        first, and the rest is planned against the prior learned from its photos.
    beat_design_by : float
        Leave the best systematic design (share 1.0) only for a plan whose mean advantage over
        it, field by field on the ranking fields, exceeds this many standard errors of that
        mean (0: the plan with the best mean, whatever its margin).
    edge_weights : sequence of float
        What a plot within two plots of the field's edge counts for in the coverage objective
        (:func:`~fieldscout.strategies.coverage.edge_weights`; 1: like any other plot), one
        coverage plan per weight in the portfolio.
    keep_edges : bool
        Fly a plan other than the best systematic design only if it is also expected to map the
        field's margins (the outer two plots) at least as well as that design: pests and weeds
        often come in from the margins, and a coverage objective that counts every plot alike
        under-photographs them (a photo there informs fewer plots).
    learned_classes_after : float
        When the mission learns its prior, the re-plans take the learned class potentials only
        once this many photos per class are in (K = 4: 32); before that they take the learned
        couplings with the take-off prior's class potentials (the map takes every learned
        parameter either way). 0: always the learned ones; ``inf``: never. From the ~10 photos of
        a 20 kJ mission's design half the learned potentials are mostly noise (up to 0.66 on
        fields whose truth is 0), and the coverage objective sends the photos wherever the
        model is unsure, so the noise moves the plan; with more photos they are worth planning
        on (``docs/learning.md``).
    """

    name = "survey"

    def __init__(self, shares: tuple[float, ...] = (1.0, 0.7, 0.0), objectives: tuple[str, ...] = OBJECTIVES,
                 replan_every: int = 8, max_replans: int = 6, surprise: float = 1.0, samples: int = 16,
                 learning_share: float = 0.5, beat_design_by: float = 1.0,
                 edge_weights: tuple[float, ...] = (1.0, 1.5), keep_edges: bool = True,
                 learned_classes_after: float = 8.0):
        self.shares = tuple(check_number(s, "share", minimum=0.0, maximum=1.0) for s in shares)
        if not self.shares:
            raise InputError("survey needs at least one design share")
        for o in objectives:
            if o not in OBJECTIVES:
                raise InputError(f"unknown coverage objective {o!r}; choose from {', '.join(OBJECTIVES)}")
        self.objectives = tuple(objectives)
        if not self.objectives and any(s < 1.0 for s in self.shares):
            raise InputError("a design share below 1 needs a coverage objective")
        self.replan_every = check_integer(replan_every, "replan_every", minimum=1)
        self.max_replans = check_integer(max_replans, "max_replans", minimum=1)
        self.surprise = check_number(surprise, "surprise", minimum=0.0)
        self.samples = check_integer(samples, "samples", minimum=1)
        self.learning_share = check_number(learning_share, "learning_share", minimum=0.0, maximum=1.0,
                                           include_minimum=False)
        self.beat_design_by = check_number(beat_design_by, "beat_design_by", minimum=0.0)
        self.edge_weights = tuple(check_number(w, "edge_weight", minimum=0.0) for w in edge_weights)
        if not self.edge_weights:
            raise InputError("survey needs at least one edge weight (1.0: the plain objective)")
        self.keep_edges = check_bool(keep_edges, "keep_edges")
        self.learned_classes_after = check_number(learned_classes_after, "learned_classes_after", minimum=0.0,
                                                  allow_inf=True)

    # ------------------------------------------------------------------ lifecycle
    def start(self, view: MissionView) -> None:
        self.choice_: SurveyChoice | None = None
        self.committed_: list[int] = []
        self.episodes_ = 0
        self.since_plan_ = 0
        self.deviation_ = 0.0
        self.cadence_ = self.replan_every
        self.values_: tuple | None = None
        self.in_design_ = False
        self.take_off_model_: PairwiseMRF = view.model
        self.planning_: tuple[PairwiseMRF, PairwiseMRF] | None = None

    @property
    def replans(self) -> int:
        return max(getattr(self, "episodes_", 0) - 1, 0)

    def outcome(self) -> dict[str, Any]:
        c = getattr(self, "choice_", None)
        if c is None:
            return {}
        return {"design_share": c.share, "design": c.design, "objective": c.objective,
                "expected_ces": round(c.expected_ces, 6), "edge_weight": c.edge_weight}

    # ------------------------------------------------------------------ decisions
    def next_plots(self, view: MissionView) -> list[int]:
        if view.left_to_observe <= 0:
            return []
        if self.choice_ is None:
            plan = self._take_off(view)
        else:
            self.in_design_ = False
            plan = self._replan(view)
        self.since_plan_ = 0
        self.deviation_ = 0.0
        if plan:
            self.episodes_ += 1
        return plan

    def _take_off(self, view: MissionView) -> list[int]:
        """The first plan: the portfolio's choice, or, when the mission learns its prior, a
        design for part of the budget whose photos the prior is learned from."""
        part = None
        if view.learning:
            part, may_be_dense = self._learning_designs(view)
            if not may_be_dense:  # the portfolio cannot keep a dense design: no need to weigh it
                return self._fly_part(part)
        choice, values = _choose(view, self.shares, self.objectives, self.samples, self.beat_design_by,
                                 self.edge_weights, self.keep_edges)
        # a learning mission flies the portfolio's choice only where it is the design alone and
        # photographs up to the sampling limit (dense photos: the paper's cost model from ~1000 m
        # on 17 x 25); learning then only sharpens the map. On 30 M1 fields mapped from beta = 1
        # at 1500 m, half a design and a coverage plan against the learned prior mapped
        # 0.008 +- 0.004 worse than the design with learning. Where the budget binds (real fields
        # at 60 kJ) the spread half design and the plan against the learned prior did better.
        dense = choice.share >= 1.0 and len(choice.plots) >= view.left_to_observe
        if part is not None and not dense:
            return self._fly_part(part)
        self.choice_ = choice
        if values is not None and view.grid.n_plots > LARGE_FIELD_PLOTS:
            # a large field's first re-plan updates these where the photos moved the beliefs
            self.values_ = (view.posterior, values)
        self.committed_ = list(choice.committed)
        self.cadence_ = self._cadence(len(choice.plots))
        return list(choice.plots)

    def _learning_designs(self, view: MissionView) -> tuple[tuple[ChosenDesign, str], bool]:
        """A learning mission's design for part of the budget (with the objective that completes
        it), and whether the portfolio might keep a dense design instead: only if the best
        design for the whole budget photographs up to the sampling limit. Ranked together (the
        whole budget's ranking is the one the portfolio then reuses); where the whole budget's
        design stops short of the limit, the portfolio's coverage plans and their scores (most
        of a take-off's CPU) are not made at all: the same flight either way."""
        # the prior at take-off is a guess: fly a systematic design for part of the budget
        # first (it spreads the photos the prior is learned from), then plan the rest
        # against the prior learned from them
        share = self.learning_share
        cm = view.cost_model
        part_slots = (view.left_to_observe if cm.budget_per_observation > 0
                      else max(1, int(view.left_to_observe * share)))
        if view.grid.n_plots > LARGE_FIELD_PLOTS:  # the mission's prior beliefs: no second BP run
            prior_posterior(view.model, _model_key(view.model), known=view.posterior)
        missions = [(view.remaining_budget * share, view.position, view.launch, part_slots)]
        if 1.0 in self.shares:
            missions.append((view.remaining_budget, view.position, view.launch, view.left_to_observe))
        chosen = best_designs(view.model, cm, missions, samples=self.samples)
        objective = "sectors" if cm.budget_per_observation == 0 else "coverage"
        may_be_dense = len(chosen) > 1 and len(chosen[1].plots) >= view.left_to_observe
        return (chosen[0], objective), may_be_dense

    def _fly_part(self, part: tuple[ChosenDesign, str]) -> list[int]:
        chosen, objective = part
        self.choice_ = SurveyChoice(self.learning_share, chosen.name, objective, (), tuple(chosen.plots),
                                    float(chosen.expected_ces), ())
        self.committed_ = []
        self.in_design_ = True  # flown whole: no re-plan until it is done
        return list(chosen.plots)

    def _replan(self, view: MissionView) -> list[int]:
        observed = view.observed_mask()
        committed = [p for p in self.committed_ if not observed[p]]
        assert self.choice_ is not None
        if self.choice_.objective is None:  # the design alone: nothing to re-plan
            return committed
        if view.learning and len(view.observations) < self.learned_classes_after * view.model.n_classes:
            view = self._planning_view(view)
        post = view.posterior
        prev = getattr(self, "values_", None)
        if prev is not None and prev[0].model is view.model:  # same model: the same window
            values = prev[1].updated(prev[0], post, photo_value_window(view.model), outcome_likelihoods=view.camera,
                                     tol=PHOTO_VALUE_TOL)
        else:  # the first re-plan, or the prior was re-estimated: everything moved
            cands = thinned_candidates(post, view.cost_model, view.remaining_budget, view.position, view.launch,
                                       keep=committed)
            values = _photo_values(post, cands, view.camera)
        self.values_ = (post, values)
        plan = plan_coverage(values, view.grid, view.cost_model, budget=view.remaining_budget, start=view.position,
                             launch=view.launch, slots=view.left_to_observe,
                             objective=self.choice_.objective, committed=committed,  # type: ignore[arg-type]
                             weights=_weights(view.grid, view.model, self.choice_.edge_weight))
        self.cadence_ = self._cadence(len(plan.plots))
        return list(plan.plots)

    def _planning_view(self, view: MissionView) -> MissionView:
        """The view the re-plans of a learning mission see: the learned couplings with the
        take-off prior's class potentials, and the beliefs under that model (see
        ``learned_classes_after``)."""
        learned = view.model
        if learned is self.take_off_model_:
            return view
        if self.planning_ is None or self.planning_[0] is not learned:
            try:
                fitted = MRFParameters.from_model(learned)
                classes = MRFParameters.from_model(self.take_off_model_).log_unary
            except InputError:  # a prior outside the family: nothing to separate
                return view
            # one model object per fit, so that the photo values' reuse sees the same model
            planning = MRFParameters(classes, fitted.beta_t, fitted.beta_o, fitted.pair_form).build(
                view.grid, learned.mask, name="planning")
            self.planning_ = (learned, planning)
        planning = self.planning_[1]
        post = view.posterior
        beliefs = infer(planning, post.observed, likelihoods=post.likelihoods, warm_start=post)
        return dataclasses.replace(view, model=planning, posterior=beliefs)

    def _cadence(self, planned: int) -> int:
        """Photos until the next re-plan: the plan's photos spread over the re-plans still
        allowed (``max_replans`` in the whole mission), at least ``replan_every``. Spreading the
        plan over ``max_replans`` afresh at each re-plan gave 20-25 re-plans instead of 12 (with
        ``max_replans`` 12; the plan shrinks, and so does the spacing) and about twice the
        mission's CPU, with no CES to show for it."""
        left = max(self.max_replans - self.replans, 1)
        return max(self.replan_every, -(-planned // left))

    def observed(self, view: MissionView, plot: int, observed: int, expected: int) -> bool:
        assert self.choice_ is not None
        if self.choice_.objective is None or self.in_design_:
            return False
        self.since_plan_ += 1
        self.deviation_ += abs(int(observed) - int(expected))
        if self.since_plan_ >= self.cadence_:
            return True
        return self.since_plan_ >= 2 and self.deviation_ / self.since_plan_ > self.surprise


#: The survey's photo values ``a(i, j)`` are computed in windows of this share of the model's
#: influence extent (M2: 3 x 6 half-widths instead of 4 x 8), with windowed BP stopped at
#: :data:`PHOTO_VALUE_TOL`. Paired against the full extent and tol 1e-3 (30 fields per case, with
#: ``max_replans`` 12 -> 6): CES -0.0027 to +0.0053, every case within its SE, at 20-58 % of the
#: mission's CPU (``docs/reproduction.md``).
PHOTO_VALUE_WINDOW_SHARE = 0.75
PHOTO_VALUE_TOL = 3e-3


def photo_value_window(model: Any) -> tuple[int, int]:
    """The survey's photo-value window half-widths (rows, cols) for ``model``."""
    rows, cols = influence_extent(model)
    # Python's round (halves to even: 4.5 -> 4, 7.5 -> 8) is what the benchmarks measured
    return (max(1, round(rows * PHOTO_VALUE_WINDOW_SHARE)), max(1, round(cols * PHOTO_VALUE_WINDOW_SHARE)))


def _photo_values(posterior: Posterior, candidates: NDArray[np.int64] | None,
                  camera: NDArray[np.float64] | None) -> CoverageValues:
    """The survey's photo values, at take-off and in the re-plans alike (a large field's first
    re-plan updates the take-off's, so both must use one window and tolerance)."""
    return CoverageValues.from_posterior(posterior, photo_value_window(posterior.model), candidates,
                                         outcome_likelihoods=camera, tol=PHOTO_VALUE_TOL)


def _weights(grid: FieldGrid, model: Any, edge_weight: float) -> np.ndarray | None:
    return None if edge_weight == 1.0 else edge_weights(grid, model.mask, weight=edge_weight)


def _choose(view: MissionView, shares: tuple[float, ...], objectives: tuple[str, ...],
            samples: int, beat_design_by: float = 1.0, weights_tried: tuple[float, ...] = (1.0,),
            keep_edges: bool = False) -> tuple[SurveyChoice, CoverageValues | None]:
    """The portfolio choice before take-off (cached per model, budget, start and limits), with the
    coverage values it computed (None when cached)."""
    model, cm = view.model, view.cost_model
    camera = None if view.camera is None else view.camera.tobytes()
    key = (_model_key(model), cm, round(float(view.remaining_budget), 9), view.position, view.launch,
           view.left_to_observe, shares, objectives, samples, float(beat_design_by), weights_tried, keep_edges,
           camera,
           hashlib.sha256(np.packbits(view.observed_mask()).tobytes()).hexdigest())
    if key in _CHOICES:
        _CHOICES.move_to_end(key)
        return _CHOICES[key], None
    grid = view.grid
    budget, start, launch, slots = view.remaining_budget, view.position, view.launch, view.left_to_observe
    large = grid.n_plots > LARGE_FIELD_PLOTS
    mkey = _model_key(model)
    if large:  # the mission's prior beliefs are the ranking's starting point: no second BP run
        prior_posterior(model, mkey, known=view.posterior)
    fields = None if large else _sampled_fields(model, mkey, samples, 0)
    by_share = sorted(set(shares), reverse=True)
    with_design = [share for share in by_share if share > 0]
    # ranked together: on a large field a part budget's design often begins as the whole
    # budget's (the same lattice, cut shorter), and then shares its draws
    chosen_designs = best_designs(model, cm, [(budget * share, start, launch,
                                       slots if share >= 1.0 or cm.budget_per_observation > 0
                                       else max(1, int(slots * share))) for share in with_design], samples=samples)
    designs: list[tuple[float, str | None, tuple[int, ...]]] = [
        (share, chosen.name, tuple(chosen.plots)) for share, chosen in zip(with_design, chosen_designs, strict=True)]
    designs += [(share, None, ()) for share in by_share if share <= 0]
    values: CoverageValues | None = None
    options: list[tuple[float, str | None, str | None, tuple[int, ...], tuple[int, ...], float]] = []
    jobs: list[tuple[float, str | None, tuple[int, ...], str, float]] = []
    for share, design_name, committed in designs:
        if share >= 1.0:
            options.append((1.0, design_name, None, committed, committed, 1.0))
            continue
        if values is None:
            keep = np.concatenate([np.asarray(d[2], dtype=np.int64) for d in designs if d[0] < 1.0] + [
                np.zeros(0, dtype=np.int64)])
            cands = thinned_candidates(view.posterior, cm, budget, start, launch, keep=keep) if large else None
            values = _photo_values(view.posterior, cands, view.camera)
        jobs.extend((share, design_name, committed, objective, float(weight))
                    for objective in objectives for weight in weights_tried)

    def plan(job: tuple) -> RoutePlan:
        assert values is not None
        return plan_coverage(values, grid, cm, budget=budget, start=start, launch=launch, slots=slots,
                             objective=job[3], committed=job[2], weights=_weights(grid, model, job[4]))

    # the plans are independent and their kernels release the GIL: on a large field, where each
    # takes ~0.1 s, they share the cores numba may use (one in a campaign's workers)
    plans = map_on_threads(plan, jobs, min(numba.get_num_threads(), len(jobs)) if large else 1)
    designs_alone = len(options)
    for (share, design_name, committed, objective, weight), route in zip(jobs, plans, strict=True):
        # the committed photos are flown in the plan's order; keep those the plan kept
        in_design = set(committed)
        kept = tuple(p for p in route.plots if p in in_design)
        options.append((share, design_name, objective, kept, route.plots, weight))
    for o in options:
        assert route_budget(grid, cm, start, o[4], launch) <= budget + 1e-6
    shares_of = [o[0] for o in options]
    if fields is not None:
        edge = edge_mask(grid, model.mask)
        both = np.array([expected_scores(model, o[4], fields, edge, on_nonconvergence="ignore")
                         for o in options])  # (options, whole field | margins, fields)
        per_field = both[:, 0]
        eligible = _clear_of_design(per_field, shares_of, beat_design_by)
        if keep_edges and 1.0 in shares_of:
            design_edge = both[shares_of.index(1.0), 1].mean()
            eligible = [e and (s >= 1.0 or both[i, 1].mean() >= design_edge - 1e-9)
                        for i, (e, s) in enumerate(zip(eligible, shares_of, strict=True))]
    else:  # a large field: the options' photos drawn from the prior (designs.drawn_scores)
        drawn_sets = [o[4] for o in options[:designs_alone]] + [
            _design_first(job[2], route.plots) for job, route in zip(jobs, plans, strict=True)]
        per_field = _drawn_portfolio(model, drawn_sets, shares_of, ranking_draws(grid.n_plots, samples),
                                     beat_design_by)
        eligible = _clear_of_design(per_field, shares_of, beat_design_by)
    means = per_field.mean(axis=1)
    scored = [(float(m), *o) for m, o in zip(means.tolist(), options, strict=True)]
    # best expected quality among the plans clear of the design; ties to the larger design
    # share (the simpler plan)
    ranked = sorted(range(len(scored)), key=lambda i: (not eligible[i], -round(scored[i][0], 9), -scored[i][1]))
    scored = [scored[i] for i in ranked]
    top = scored[0]
    choice = SurveyChoice(top[1], top[2], top[3], top[4], top[5], top[0],
                          tuple((s[1], s[2], s[3], round(s[0], 6)) for s in scored), top[6])
    log.info("survey: %s (share %.1f, %s), expected CES %.4f; portfolio %s", choice.design, choice.share,
             choice.objective, choice.expected_ces, choice.candidates)
    _CHOICES[key] = choice
    if len(_CHOICES) > _CHOICE_CACHE_SIZE:
        _CHOICES.popitem(last=False)
    return choice, values


def _design_first(committed: tuple[int, ...], plots: tuple[int, ...]) -> tuple[int, ...]:
    """A plan's photos in the order its options are drawn: the design's photos it kept first, in
    the design's order, then the rest in the plan's.

    The drawn scores draw a set's photos one after the other from the model's predictive, and
    any order draws from the same joint (up to BP's approximation): the values differ from the
    flight order's (other uniforms per class), not what they estimate. This way the options
    built on one design begin alike and share those draws (mrf.clamped.drawn_utilities)."""
    in_plan, in_design = set(plots), set(committed)
    out = tuple(p for p in committed if p in in_plan) + tuple(p for p in plots if p not in in_design)
    assert sorted(out) == sorted(plots)
    return out


def _drawn_portfolio(model: Any, sets: list[tuple[int, ...]], shares: list[float], draws: int,
                     margin: float) -> np.ndarray:
    """The options' drawn scores (:func:`designs.drawn_scores`), shape (options, draws).

    With two draws and ``margin >= 1`` an option is clear of the design only if it beats it on
    both draws (a mean above one standard error of two differences means both are positive),
    so an option that does not beat it on the first draw is not drawn again: its row repeats its
    first draw. The same choice as drawing every option twice, for half the draws of the options
    that lose at once (on a large field, most: the design's photos alone take ~1 s to draw)."""
    if draws != 2 or margin < 1.0 or 1.0 not in shares:
        return drawn_scores(model, sets, draws)
    design = shares.index(1.0)
    design_row = drawn_scores(model, [sets[design]], 2)[0]  # kept from the design's ranking
    others = [i for i in range(len(sets)) if i != design]
    first = np.empty(len(sets))
    first[design] = design_row[0]
    # one draw uses the first row of two draws' uniforms: the same values as the first column
    first[others] = drawn_scores(model, [sets[i] for i in others], 1)[:, 0]
    ahead = [i for i in others if first[i] > first[design]]
    out = np.repeat(first[:, None], 2, axis=1)
    out[design] = design_row
    if ahead:
        out[ahead] = drawn_scores(model, [sets[i] for i in ahead], 2)
    return out


def _clear_of_design(per_field: np.ndarray, shares: list[float], margin: float) -> list[bool]:
    """Which options may be flown: the best systematic design (share 1.0) always, another plan
    only if its mean advantage over the design, field by field, exceeds ``margin`` standard
    errors (every option when the portfolio has no design alone, or ``margin`` is 0)."""
    if margin <= 0 or 1.0 not in shares:
        return [True] * len(shares)
    design = per_field[shares.index(1.0)]
    n = per_field.shape[1]
    out = []
    for share, row in zip(shares, per_field, strict=True):
        if share >= 1.0:
            out.append(True)
            continue
        diff = row - design
        se = float(diff.std(ddof=1)) / np.sqrt(n) if n > 1 else np.inf
        out.append(bool(diff.mean() > margin * se))
    return out


def compile_large_field_kernels() -> None:
    """Run the kernels only a large field uses (shared windows, drawn utilities) once on a tiny
    field, so that numba compiles them (or loads them from its cache) before a mission's clock
    starts (see :func:`fieldscout.mission.warmup.compile_kernels`, which flies the rest)."""
    from ..mrf.clamped import drawn_utilities, photo_value_windows
    from ..mrf.model import m1

    post = m1(FieldGrid(6, 9)).posterior({0: 1})
    photo_value_windows(post, [10, 11, 30], (2, 2), reuse_tol=REUSE_TOL)
    drawn_utilities(post, [[5, 7]], np.full((1, post.grid.n_plots), 0.5))
