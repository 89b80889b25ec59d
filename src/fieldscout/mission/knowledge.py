"""What the mission knows about the field: the prior, the photos, and the beliefs they give.

:class:`MapKnowledge` is the knowledge model of the paper's loop: each photo updates the
posterior (loopy BP, re-run only around the new plot), and, when the mission learns the field,
the prior itself is re-estimated from all the photos before each (re)plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..mrf.belief_propagation import Posterior, infer
from ..mrf.fitting import AVERAGE_MIN_WEIGHT, FitResult, ParameterPrior, fit_parameters
from ..mrf.model import PairwiseMRF

__all__ = ["LOCAL_UPDATE_HALF", "Learner", "MapKnowledge", "PriorLearner", "describe_prior"]

#: Half-width (plots) of the window in which BP reruns after one observation: the paper's
#: models move max-marginals by < 1 % beyond 4-9 plots.
LOCAL_UPDATE_HALF = 10

#: Re-estimates a prior from the photos: ``learner(model, observed, likelihoods) -> model``.
Learner = Callable[[PairwiseMRF, dict[int, int], dict[int, NDArray[np.float64]]], PairwiseMRF]


class PriorLearner:
    """Re-estimates the prior's class frequencies and couplings from every photo so far
    (:func:`fieldscout.mrf.fit_parameters`), started from its previous estimate.

    A fit is due once ``min_photos`` photos are in and the photos have grown by ``growth`` (a
    fraction, at least one photo) since the last fit: 8, 10, 13, 17, 22, 28, 35, 44, 55, 69...
    photos with the defaults (fewer than 8 photos tell too little), about nine fits in a 60-photo
    mission, each on noticeably more evidence than the last. The sequence of fits depends on the
    photos only, so a resumed mission re-learns exactly the same parameters.

    Parameters
    ----------
    prior : ParameterPrior, optional
        The weak prior on the parameters (default: centred on beta = 1, uniform classes).
    min_photos : int
    growth : float
    pair_form : {"linear", "potts"}, optional
        Default the start model's form (the paper's linear one).
    average_map : bool
        Land with the map averaged over the couplings' posterior (:meth:`MapKnowledge.land`,
        :meth:`~fieldscout.mrf.fitting.FitResult.averaged_posterior`) rather than taken at its mode.
    """

    def __init__(self, prior: ParameterPrior | None = None, *, min_photos: int = 8, growth: float = 0.25,
                 pair_form: str | None = None, average_map: bool = True):
        self.prior = prior
        self.average_map = bool(average_map)
        self.min_photos = int(min_photos)
        self.growth = float(growth)
        self.pair_form = pair_form
        self.last: FitResult | None = None
        self.last_n = 0
        self.fits = 0

    def due(self, n_photos: int) -> bool:
        return n_photos >= self.min_photos and n_photos >= self.last_n + max(1, math.ceil(self.growth * self.last_n))

    def __call__(self, model: PairwiseMRF, observed: dict[int, int],
                 likelihoods: dict[int, NDArray[np.float64]]) -> PairwiseMRF:
        # the previous parameters start the next fit, and of its kept state only what continues
        # exactly (the prequential pass): a chain of fully warm fits drifted from what a fresh
        # fit of the same photos gives (larvae field, 10 fits to 67 photos: u1 +0.20 against
        # -0.25, the map CES 0.29 against 0.58)
        warm: PairwiseMRF | FitResult = self.last.exact_warm_start() if self.last is not None else model
        options: dict[str, Any] = {}
        if self.prior is not None:
            options["prior"] = self.prior
        if self.pair_form is not None:
            options["pair_form"] = self.pair_form
        self.last = fit_parameters(model, observed, likelihoods=likelihoods, warm_start=warm, **options)
        self.last_n = len(observed) + len(likelihoods)
        self.fits += 1
        return self.last.model


class MapKnowledge:
    """The prior, the observations and the posterior of one mission.

    Parameters
    ----------
    model : PairwiseMRF
        The prior at take-off.
    learner : callable, optional
        When given, :meth:`relearn` replaces the prior by ``learner(prior, observed, likelihoods)``
        and recomputes the beliefs from every photo under it.
    """

    def __init__(self, model: PairwiseMRF, learner: Learner | None = None):
        self.initial_model = model
        self.model = model
        self.learner = learner
        self.posterior: Posterior = model.posterior()
        self.landed_points = 0

    @property
    def n_classes(self) -> int:
        return self.model.n_classes

    def expected_class(self, plot: int) -> int:
        """The MPM class of ``plot`` before it is observed (what Algorithm 2 compares with)."""
        return int(np.argmax(self.posterior.marginals[plot]))

    def is_observed(self, plot: int) -> bool:
        return plot in self.posterior.observed or plot in self.posterior.likelihoods

    def observe(self, plot: int, seen: int, likelihood: NDArray[np.float64] | None) -> Posterior:
        """Add one photo: clamped for an exact camera, soft evidence for a noisy one."""
        if not 0 <= seen < self.n_classes:
            raise InputError(f"the sensor reported class {seen} at plot {plot}, outside 0..{self.n_classes - 1}")
        if likelihood is None:
            self.posterior = self.posterior.observe({plot: seen}, local_half=LOCAL_UPDATE_HALF)
        else:
            self.posterior = self.posterior.observe(likelihoods={plot: likelihood}, local_half=LOCAL_UPDATE_HALF)
        return self.posterior

    @property
    def n_photos(self) -> int:
        return len(self.posterior.observed) + len(self.posterior.likelihoods)

    def learner_behind(self) -> bool:
        """Whether photos came in since the learner's last fit."""
        return self.learner is not None and getattr(self.learner, "last_n", -1) != self.n_photos

    def relearn(self, force: bool = False) -> dict[str, Any] | None:
        """Re-estimate the prior from every photo so far when the learner says a fit is due (or
        ``force``); return the new prior's parameters, ``None`` when nothing changed."""
        if self.learner is None or self.n_photos == 0:
            return None
        due = getattr(self.learner, "due", None)
        if not force and due is not None and not due(self.n_photos):
            return None
        post = self.posterior
        model = self.learner(self.model, dict(post.observed), dict(post.likelihoods))
        if model is self.model:
            return None
        self.model = model
        self.posterior = infer(model, post.observed, likelihoods=post.likelihoods, warm_start=post)
        return describe_prior(self.model)

    def land(self) -> int:
        """The map the mission lands with: when the learner asks for it (``average_map``), the
        beliefs averaged over its last fit's coupling posterior; return how many couplings were
        averaged (0: the beliefs stay at the fitted prior's). Call after the last photo's re-fit."""
        last = getattr(self.learner, "last", None)
        if not getattr(self.learner, "average_map", False) or not isinstance(last, FitResult):
            return 0
        points = int(np.count_nonzero(last.coupling_weights >= AVERAGE_MIN_WEIGHT))  # those averaged
        if last.model is not self.model or points == 0:  # not the prior the beliefs are under; no grid
            return 0
        self.posterior = last.averaged_posterior(self.posterior, min_weight=AVERAGE_MIN_WEIGHT)
        self.landed_points = points
        return points


def describe_prior(model: PairwiseMRF) -> dict[str, Any]:
    """The prior's name and parameters, as JSON-able plain numbers."""
    return {"name": model.name, **{k: float(v) for k, v in model.params.items()}}
