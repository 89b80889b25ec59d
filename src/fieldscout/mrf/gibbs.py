"""Gibbs sampling of fields from a :class:`PairwiseMRF`, two-colour (checkerboard) updates.

Plots of one colour of the checkerboard are conditionally independent given the other colour,
so each half-sweep redraws half the field at once, for all fields in the batch together.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .model import PairwiseMRF

__all__ = ["DEFAULT_SWEEPS", "conditional_logits", "gibbs_sample"]

#: Default number of full sweeps from a uniformly random start. On the paper's 17 x 25 M1/M2
#: fields the class frequencies and the fraction of equal neighbours settle within about 50
#: sweeps (see tests/mrf/test_gibbs.py); 200 leaves a wide margin at ~3 s for 150 fields.
DEFAULT_SWEEPS = 200


def conditional_logits(model: PairwiseMRF, x: NDArray[np.int64]) -> NDArray[np.float64]:
    """``log P(X_i = k | neighbours)`` up to a constant, for every plot of every field.

    ``x`` has shape (F, rows, cols); the result (F, rows, cols, K).
    """
    k = model.n_classes
    f, rows, cols = x.shape
    logits = np.broadcast_to(model.log_unary.reshape(rows, cols, k), (f, rows, cols, k)).copy()
    # left neighbour a at (r, c-1) contributes log_along[a, :] to (r, c), and so on; plots
    # outside the field's mask link to nothing
    inside = model.mask.reshape(rows, cols)[None, :, :, None] if model.is_masked else None

    def add(target: NDArray, contribution: NDArray, sender: tuple[slice, slice]) -> None:
        target += contribution if inside is None else np.where(inside[:, sender[0], sender[1]], contribution, 0.0)

    every, head, tail = slice(None), slice(None, -1), slice(1, None)
    add(logits[:, :, 1:], model.log_along[x[:, :, :-1]], (every, head))
    add(logits[:, :, :-1], model.log_along.T[x[:, :, 1:]], (every, tail))
    add(logits[:, 1:, :], model.log_across[x[:, :-1, :]], (head, every))
    add(logits[:, :-1, :], model.log_across.T[x[:, 1:, :]], (tail, every))
    return logits


def gibbs_sample(
    model: PairwiseMRF,
    count: int = 1,
    seed: int | np.random.Generator | None = 0,
    sweeps: int | None = None,
) -> NDArray[np.int8]:
    """Draw ``count`` independent fields, shape ``(count, rows, cols)``, dtype int8.

    Each field starts uniformly at random and runs ``sweeps`` full checkerboard sweeps
    (default :data:`DEFAULT_SWEEPS`); the last state is returned. Same seed, same fields.
    """
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InputError(f"count must be a positive integer, got {count!r}")
    sweeps = DEFAULT_SWEEPS if sweeps is None else sweeps
    if isinstance(sweeps, bool) or not isinstance(sweeps, int | np.integer) or sweeps < 0:
        raise InputError(f"sweeps must be a non-negative integer, got {sweeps!r}")
    if model.n_classes > 127:
        raise InputError(f"int8 fields hold at most 127 classes, the model has {model.n_classes}")
    rng = np.random.default_rng(seed)
    rows, cols = model.grid.shape
    x = rng.integers(0, model.n_classes, size=(int(count), rows, cols))
    colour = (np.add.outer(np.arange(rows), np.arange(cols)) % 2).astype(bool)
    for _ in range(int(sweeps)):
        for mask in (colour, ~colour):
            logits = conditional_logits(model, x)[:, mask]  # (F, m, K)
            # Gumbel-max draws a class with probability softmax(logits)
            g = rng.gumbel(size=logits.shape)
            x[:, mask] = np.argmax(logits + g, axis=-1)
    x[:, ~model.mask.reshape(rows, cols)] = 0  # outside the field: no weeds to speak of
    return x.astype(np.int8)
