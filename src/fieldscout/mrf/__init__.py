"""The knowledge model: pairwise MRF priors, Gibbs sampling, loopy BP posteriors, exact oracle,
and learning the prior's parameters from photos or a full map."""

from collections.abc import Callable

from .belief_propagation import BPOptions, Posterior, infer, pair_beliefs, pairwise_beliefs
from .exact import exact_marginals
from .fitting import (
    DEFAULT_PRIOR,
    FitResult,
    MRFParameters,
    ParameterPrior,
    bethe_log_evidence,
    fit,
    fit_full_map,
    fit_parameters,
    predictive_log_evidence,
)
from .gibbs import DEFAULT_SWEEPS, gibbs_sample
from .model import PairwiseMRF, from_potentials, m1, m2, pair_feature, parametric

__all__ = [
    "DEFAULT_PRIOR",
    "DEFAULT_SWEEPS",
    "BPOptions",
    "FitResult",
    "MRFParameters",
    "PairwiseMRF",
    "ParameterPrior",
    "Posterior",
    "bethe_log_evidence",
    "exact_marginals",
    "fit",
    "fit_full_map",
    "fit_parameters",
    "from_potentials",
    "gibbs_sample",
    "infer",
    "m1",
    "m2",
    "pair_beliefs",
    "pair_feature",
    "pairwise_beliefs",
    "parametric",
    "predictive_log_evidence",
]

#: Named models for the command line and campaigns.
MODELS: dict[str, Callable[..., PairwiseMRF]] = {"m1": m1, "m2": m2}
