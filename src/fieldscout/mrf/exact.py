"""Exact marginals on small grids by variable elimination, row by row (the test oracle).

A whole row (or column, whichever is shorter) is one variable with ``K**width`` states; the
field is then a chain of such variables, and forward-backward on the chain is exact. This is
feasible for ``K**width`` up to a few thousand (e.g. K = 4 and width <= 6).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from .belief_propagation import _evidence, normalise_observations
from .model import PairwiseMRF

__all__ = ["MAX_ROW_STATES", "exact_marginals"]

MAX_ROW_STATES = 4096


def exact_marginals(
    model: PairwiseMRF,
    observed: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
    likelihoods: Mapping[int, ArrayLike] | None = None,
) -> NDArray[np.float64]:
    """Exact ``P(X_i = k | evidence)``, shape (N, K)."""
    k = model.n_classes
    rows, cols = model.grid.shape
    if model.is_masked:
        raise InputError("exact inference supports unmasked grids only")
    obs = normalise_observations(model.grid, k, observed)
    phi = _evidence(model, obs, dict(likelihoods or {})).reshape(rows, cols, k)
    psi_row, psi_step = model.psi_along, model.psi_across
    transposed = cols > rows
    if transposed:  # eliminate column by column: the along-row potential links the chain
        phi = phi.transpose(1, 0, 2)
        psi_row, psi_step = model.psi_across, model.psi_along
    length, width = phi.shape[:2]
    if k**width > MAX_ROW_STATES:
        raise InputError(
            f"exact inference needs K**min(rows, cols) <= {MAX_ROW_STATES}; got {k}**{width}"
        )
    states = np.array(np.unravel_index(np.arange(k**width), (k,) * width)).T  # (S, width)
    within = np.prod(psi_row[states[:, :-1], states[:, 1:]], axis=1)  # (S,)
    step = np.prod(psi_step[states[:, None, :], states[None, :, :]], axis=2)  # (S, S)
    cols_idx = np.arange(width)
    local = np.stack([within * np.prod(phi[t][cols_idx, states], axis=1) for t in range(length)])
    alpha = np.empty_like(local)
    beta = np.empty_like(local)
    alpha[0] = local[0] / local[0].sum()
    for t in range(1, length):
        a = (alpha[t - 1] @ step) * local[t]
        alpha[t] = a / a.sum()
    beta[-1] = 1.0
    for t in range(length - 2, -1, -1):
        b = step @ (beta[t + 1] * local[t + 1])
        beta[t] = b / b.sum()
    post = alpha * beta
    post /= post.sum(axis=1, keepdims=True)  # (length, S)
    onehot = states[None, :, :, None] == np.arange(k)  # (1, S, width, K)
    marg = np.einsum("ts,tswk->twk", post, np.broadcast_to(onehot, (1, *onehot.shape[1:])).astype(float))
    if transposed:
        marg = marg.transpose(1, 0, 2)
    return marg.reshape(rows * cols, k)
