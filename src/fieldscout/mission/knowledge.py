"""What the mission knows about the field: the prior, the photos, and the beliefs they give.

:class:`MapKnowledge` is the knowledge model of the paper's loop: each photo updates the
posterior (loopy BP, re-run only around the new plot), and, when the mission learns the field,
the prior itself is re-estimated from all the photos before each (re)plan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..mrf.belief_propagation import Posterior, infer
from ..mrf.model import PairwiseMRF

__all__ = ["LOCAL_UPDATE_HALF", "Learner", "MapKnowledge"]

#: Half-width (plots) of the window in which BP reruns after one observation: the paper's
#: models move max-marginals by < 1 % beyond 4-9 plots.
LOCAL_UPDATE_HALF = 10

#: Re-estimates a prior from the photos: ``learner(model, observed, likelihoods) -> model``.
Learner = Callable[[PairwiseMRF, dict[int, int], dict[int, NDArray[np.float64]]], PairwiseMRF]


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

    def relearn(self) -> dict[str, Any] | None:
        """Re-estimate the prior from every photo so far (when learning); return its parameters."""
        if self.learner is None:
            return None
        post = self.posterior
        model = self.learner(self.model, dict(post.observed), dict(post.likelihoods))
        if model is not self.model:
            self.model = model
            self.posterior = infer(model, post.observed, likelihoods=post.likelihoods, warm_start=post)
        return dict(self.model.params)
