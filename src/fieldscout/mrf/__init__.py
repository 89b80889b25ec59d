"""The knowledge model: pairwise MRF priors, Gibbs sampling, loopy BP posteriors, exact oracle."""

from .belief_propagation import BPOptions, Posterior, infer
from .exact import exact_marginals
from .gibbs import DEFAULT_SWEEPS, gibbs_sample
from .model import PairwiseMRF, from_potentials, m1, m2

__all__ = [
    "DEFAULT_SWEEPS",
    "BPOptions",
    "PairwiseMRF",
    "Posterior",
    "exact_marginals",
    "from_potentials",
    "gibbs_sample",
    "infer",
    "m1",
    "m2",
]

#: Named models for the command line and campaigns.
MODELS = {"m1": m1, "m2": m2}
