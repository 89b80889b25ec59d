"""Gibbs sampling of fields from a :class:`PairwiseMRF`, two-colour (checkerboard) updates.

Plots of one colour of the checkerboard are conditionally independent given the other colour,
so each half-sweep redraws half the field at once, for all fields in the batch together.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..errors import InputError
from ..validation import check_seed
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
    *,
    progress: Callable[[int, int], None] | None = None,
) -> NDArray[np.int8]:
    """Draw ``count`` independent fields, shape ``(count, rows, cols)``, dtype int8.

    Each field starts uniformly at random and runs ``sweeps`` full checkerboard sweeps
    (default :data:`DEFAULT_SWEEPS`); the last state is returned. Same seed, same fields.
    ``progress(done, sweeps)`` is called after each sweep (the fields do not depend on it).
    """
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 1:
        raise InputError(f"count must be a positive integer, got {count!r}")
    sweeps = DEFAULT_SWEEPS if sweeps is None else sweeps
    if isinstance(sweeps, bool) or not isinstance(sweeps, int | np.integer) or sweeps < 0:
        raise InputError(f"sweeps must be a non-negative integer, got {sweeps!r}")
    if model.n_classes > 127:
        raise InputError(f"int8 fields hold at most 127 classes, the model has {model.n_classes}")
    rng = check_seed(seed)
    rows, cols = model.grid.shape
    x = rng.integers(0, model.n_classes, size=(int(count), rows, cols))
    colour = (np.add.outer(np.arange(rows), np.arange(cols)) % 2).astype(bool)
    # each colour's plots in row-major order: the order of x[:, mask], which the draws follow
    plots = [np.flatnonzero(mask).astype(np.int64) for mask in (colour, ~colour)]
    # writable C-ordered copies: numba compiles read-only arrays as another signature, which
    # would then compile in flight after the warm-up
    unary = np.array(model.log_unary.reshape(rows, cols, model.n_classes), dtype=np.float64, order="C")
    inside = np.array(model.mask.reshape(rows, cols), dtype=np.bool_, order="C")
    along = np.array(model.log_along, dtype=np.float64, order="C")
    across = np.array(model.log_across, dtype=np.float64, order="C")
    for done in range(int(sweeps)):
        for half in plots:
            # Gumbel-max draws a class with probability softmax(logits)
            g = rng.gumbel(size=(x.shape[0], half.size, model.n_classes))
            _redraw(x, half, unary, along, across, inside, g)
        if progress is not None:
            progress(done + 1, int(sweeps))
    x[:, ~model.mask.reshape(rows, cols)] = 0  # outside the field: no weeds to speak of
    return x.astype(np.int8)


@njit(cache=True)
def _redraw(x: NDArray, plots: NDArray, unary: NDArray, along: NDArray, across: NDArray, inside: NDArray,
            gumbel: NDArray) -> None:  # pragma: no cover - compiled
    """Redraw ``plots`` (one colour: none neighbours another) of every field in place, each as
    ``argmax(logits + gumbel)``. The logits are :func:`conditional_logits`' to the bit: the same
    terms added in the same order (unary, left, right, above, below; a neighbour outside the
    mask adds nothing), and ties go to the lowest class as in ``np.argmax``."""
    n_fields, rows, cols = x.shape
    k = unary.shape[2]
    for f in range(n_fields):
        for j in range(plots.size):
            r, c = plots[j] // cols, plots[j] % cols
            best, best_value = 0, -np.inf
            for cls in range(k):
                v = unary[r, c, cls]
                if c > 0 and inside[r, c - 1]:
                    v += along[x[f, r, c - 1], cls]
                if c < cols - 1 and inside[r, c + 1]:
                    v += along[cls, x[f, r, c + 1]]
                if r > 0 and inside[r - 1, c]:
                    v += across[x[f, r - 1, c], cls]
                if r < rows - 1 and inside[r + 1, c]:
                    v += across[cls, x[f, r + 1, c]]
                v += gumbel[f, j, cls]
                if v > best_value or cls == 0:
                    best, best_value = cls, v
            x[f, r, c] = best
