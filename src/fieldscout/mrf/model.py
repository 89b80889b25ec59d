"""Pairwise Markov random fields on a field grid (the paper's Eq. 1).

The model holds only the potentials, frozen; inference given observations lives in
:mod:`fieldscout.mrf.belief_propagation` and sampling in :mod:`fieldscout.mrf.gibbs`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..grid import FieldGrid
from ..validation import check_integer, check_mask, check_number

if TYPE_CHECKING:
    from .belief_propagation import Posterior

    class _MaskField:
        """How type checkers see :attr:`PairwiseMRF.mask` (nothing of it exists at run time).

        The constructor takes any boolean array-like or ``None`` (every plot); ``__post_init__``
        always stores a read-only ``(N,)`` bool array, so reading the attribute gives an array.
        """

        @overload
        def __get__(self, obj: None, owner: type) -> _MaskField: ...
        @overload
        def __get__(self, obj: object, owner: type) -> NDArray[np.bool_]: ...
        def __get__(self, obj: object, owner: type) -> NDArray[np.bool_] | _MaskField: ...
        def __set__(self, obj: object, value: ArrayLike | None) -> None: ...

__all__ = ["PAIR_FORMS", "PairForm", "PairwiseMRF", "from_potentials", "m1", "m2", "pair_feature", "parametric"]

#: The pair forms of the parametric family (see :func:`pair_feature`).
PairForm = Literal["linear", "potts"]
PAIR_FORMS: tuple[PairForm, ...] = ("linear", "potts")


def _readonly(a: NDArray) -> NDArray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PairwiseMRF:
    """A pairwise MRF over the plots of ``grid`` with ``n_classes`` abundance classes.

    ``P(x) ∝ exp(sum_i log_unary[i, x_i] + sum_(i,j) log_pair(x_i, x_j))``, where the pair
    log-potential is ``log_along[x_left, x_right]`` for neighbours in one row (tillage
    direction) and ``log_across[x_up, x_down]`` for neighbours in one column.

    Attributes
    ----------
    grid : FieldGrid
    n_classes : int
        K; classes are 0..K-1.
    log_along, log_across : ndarray, shape (K, K)
        Pair log-potentials, finite or ``-inf`` (a forbidden pair).
    log_unary : ndarray, shape (N, K)
        Order-1 log-potentials per plot (zeros in the paper's models).
    name : str
        A short label for tables and figures.
    mask : ndarray of bool, shape (N,)
        Plots inside the field (a field boundary laid over the grid's bounding box). Plots
        outside take no part in the model: no potentials link them, they are never observed,
        never targets, and no metric counts them. Default: every plot.
    """

    grid: FieldGrid
    n_classes: int
    log_along: NDArray[np.float64]
    log_across: NDArray[np.float64]
    log_unary: NDArray[np.float64]
    name: str = "user"
    params: Mapping[str, float] = field(default_factory=dict)
    if TYPE_CHECKING:
        mask: _MaskField = _MaskField()
    else:
        mask: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.grid, FieldGrid):
            raise InputError(f"grid must be a FieldGrid (e.g. FieldGrid(rows, cols)), got {type(self.grid).__name__}")
        k = self.n_classes
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 2:
            raise InputError(f"n_classes must be an integer >= 2, got {k!r}")
        object.__setattr__(self, "n_classes", int(k))
        for name in ("log_along", "log_across"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (k, k):
                raise InputError(f"{name} must have shape ({k}, {k}), got {a.shape}")
            if np.any(np.isnan(a)) or np.any(a == np.inf):
                raise InputError(f"{name} must hold finite values or -inf, got {a!r}")
            if not np.all(np.isfinite(a).any(axis=1)) or not np.all(np.isfinite(a).any(axis=0)):
                raise InputError(f"{name} forbids every partner of some class")
            object.__setattr__(self, name, _readonly(a))
        u = np.asarray(self.log_unary, dtype=np.float64)
        n = self.grid.n_plots
        if u.shape == (k,):
            u = np.broadcast_to(u, (n, k))
        if u.shape != (n, k):
            raise InputError(f"log_unary must have shape ({k},) or ({n}, {k}), got {u.shape}")
        if np.any(np.isnan(u)) or np.any(u == np.inf) or not np.all(np.isfinite(u).any(axis=1)):
            raise InputError("log_unary must be finite or -inf, with one allowed class per plot")
        object.__setattr__(self, "log_unary", _readonly(u))
        object.__setattr__(self, "params", dict(self.params))
        m = np.ones(n, dtype=bool) if self.mask is None else check_mask(self.mask, self.grid.shape)
        if not m.any():
            raise InputError("mask leaves no plot inside the field")
        m = m.copy()
        m.setflags(write=False)
        object.__setattr__(self, "mask", m)

    @property
    def is_masked(self) -> bool:
        """Whether some plots lie outside the field."""
        return not bool(self.mask.all())

    def with_mask(self, mask: ArrayLike) -> PairwiseMRF:
        """The same model restricted to the plots where ``mask`` is True."""
        import dataclasses

        return dataclasses.replace(self, mask=check_mask(mask, self.grid.shape))

    # --------------------------------------------------------------- potentials
    @property
    def psi_along(self) -> NDArray[np.float64]:
        """``exp(log_along)``, shifted so that its largest entry is 1."""
        return np.exp(self.log_along - self.log_along.max())

    @property
    def psi_across(self) -> NDArray[np.float64]:
        """``exp(log_across)``, shifted so that its largest entry is 1."""
        return np.exp(self.log_across - self.log_across.max())

    @property
    def unary(self) -> NDArray[np.float64]:
        """``exp(log_unary)`` per plot, each row scaled to a largest entry of 1, shape (N, K).

        Rows of plots outside the field are zero: such a plot sends only uniform messages in
        BP, which is the same as its absence.
        """
        u = self.log_unary
        out = np.exp(u - u.max(axis=1, keepdims=True))
        out[~self.mask] = 0.0
        return out

    def log_score(self, fields: ArrayLike) -> NDArray[np.float64]:
        """Unnormalised log-probability of each field in ``fields`` (shape ``(..., rows, cols)``)."""
        x = self._check_fields(fields)
        u = self.log_unary.reshape(*self.grid.shape, self.n_classes)
        rr, cc = np.indices(self.grid.shape)
        s = u[rr, cc, x].sum(axis=(-2, -1))
        s = s + self.log_along[x[..., :, :-1], x[..., :, 1:]].sum(axis=(-2, -1))
        s = s + self.log_across[x[..., :-1, :], x[..., 1:, :]].sum(axis=(-2, -1))
        return s

    def _check_fields(self, fields: ArrayLike) -> NDArray[np.int64]:
        x = np.asarray(fields)
        if x.shape[-2:] != self.grid.shape:
            raise InputError(f"fields must end in shape {self.grid.shape}, got {x.shape}")
        if not np.issubdtype(x.dtype, np.integer):
            raise InputError(f"fields must hold integer classes, got dtype {x.dtype}")
        if x.size and (x.min() < 0 or x.max() >= self.n_classes):
            raise InputError(
                f"field classes must lie in 0..{self.n_classes - 1}, got {x.min()}..{x.max()}"
            )
        return x.astype(np.int64)

    # ------------------------------------------------------------ entry points
    def sample(
        self,
        count: int = 1,
        seed: int | np.random.Generator | None = 0,
        sweeps: int | None = None,
    ) -> NDArray[np.int8]:
        """Draw ``count`` fields by Gibbs sampling; see :func:`fieldscout.mrf.gibbs.gibbs_sample`."""
        from .gibbs import gibbs_sample

        return gibbs_sample(self, count=count, seed=seed, sweeps=sweeps)

    def posterior(
        self,
        observed: Mapping[int, int] | tuple[ArrayLike, ArrayLike] | None = None,
        **options: Any,
    ) -> Posterior:
        """Marginals given the observed plots, by loopy belief propagation.

        ``observed`` maps plot index -> class (a dict, or a pair of arrays ``(plots, classes)``).
        Keyword options go to :func:`fieldscout.mrf.belief_propagation.infer`.
        """
        from .belief_propagation import infer

        return infer(self, observed, **options)

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
        g = self.grid
        return f"PairwiseMRF({self.name}, {g.rows}x{g.cols}, K={self.n_classes}{', ' if p else ''}{p})"


def _distance_potential(n_classes: int, beta: float) -> NDArray[np.float64]:
    d = np.abs(np.subtract.outer(np.arange(n_classes), np.arange(n_classes)))
    return beta * (1.0 - d / n_classes)


def _check_beta(name: str, value: float) -> float:
    # the paper's couplings are attractive (0: independent plots); other potentials: from_potentials
    return check_number(value, name, minimum=0.0)


def m1(grid: FieldGrid, n_classes: int = 4, beta: float = 2.0, mask: ArrayLike | None = None) -> PairwiseMRF:
    """The paper's isotropic model M1: ``log f_ij(xi, xj) = beta * (1 - |xi - xj| / K)``.

    Examples
    --------
    >>> m = m1(FieldGrid(2, 2), n_classes=4, beta=2.0)
    >>> m.log_along[0].tolist()
    [2.0, 1.5, 1.0, 0.5]
    """
    n_classes = check_integer(n_classes, "n_classes", minimum=2)
    beta = _check_beta("beta", beta)
    pot = _distance_potential(n_classes, beta)
    return PairwiseMRF(grid, n_classes, pot, pot, np.zeros(n_classes), "m1", {"beta": beta}, mask)


def m2(grid: FieldGrid, n_classes: int = 4, beta_t: float = 4.0, beta_o: float = 1.0,
       mask: ArrayLike | None = None) -> PairwiseMRF:
    """The paper's anisotropic model M2: ``beta_t`` along rows (tillage), ``beta_o`` across rows."""
    n_classes = check_integer(n_classes, "n_classes", minimum=2)
    beta_t = _check_beta("beta_t", beta_t)
    beta_o = _check_beta("beta_o", beta_o)
    return PairwiseMRF(
        grid,
        n_classes,
        _distance_potential(n_classes, beta_t),
        _distance_potential(n_classes, beta_o),
        np.zeros(n_classes),
        "m2",
        {"beta_t": beta_t, "beta_o": beta_o},
        mask,
    )


def from_potentials(
    grid: FieldGrid,
    log_along: ArrayLike,
    log_across: ArrayLike | None = None,
    log_unary: ArrayLike | None = None,
    name: str = "user",
    mask: ArrayLike | None = None,
) -> PairwiseMRF:
    """A model from user log-potentials.

    Parameters
    ----------
    log_along : array (K, K)
        Log-potential of ``(x_left, x_right)`` for neighbours in one row.
    log_across : array (K, K), optional
        Log-potential of ``(x_up, x_down)``; defaults to ``log_along`` (isotropic).
    log_unary : array (K,) or (N, K), optional
        Order-1 log-potentials, shared or per plot; defaults to zeros.
    """
    along = np.asarray(log_along, dtype=np.float64)
    if along.ndim != 2 or along.shape[0] != along.shape[1]:
        raise InputError(f"log_along must be a square (K, K) array, got shape {along.shape}")
    k = along.shape[0]
    across = along if log_across is None else np.asarray(log_across, dtype=np.float64)
    unary = np.zeros(k) if log_unary is None else np.asarray(log_unary, dtype=np.float64)
    return PairwiseMRF(grid, k, along, across, unary, name, {}, mask)


def pair_feature(n_classes: int, pair_form: PairForm = "linear") -> NDArray[np.float64]:
    """The pair feature ``F[xi, xj]`` of the parametric family, shape (K, K).

    ``"linear"`` is the paper's ``1 - |xi - xj| / K`` (Eq. 1, M1/M2); ``"potts"`` is
    ``[xi == xj]``. A pair log-potential of the family is ``beta * F``.

    Examples
    --------
    >>> pair_feature(3, "potts").tolist()
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    if isinstance(n_classes, bool) or not isinstance(n_classes, int | np.integer) or n_classes < 2:
        raise InputError(f"n_classes must be an integer >= 2, got {n_classes!r}")
    if pair_form == "linear":
        return _distance_potential(int(n_classes), 1.0)
    if pair_form == "potts":
        return np.eye(int(n_classes))
    raise InputError(f"pair_form must be one of {', '.join(PAIR_FORMS)}, got {pair_form!r}")


def parametric(
    grid: FieldGrid,
    log_unary: ArrayLike,
    beta_t: float,
    beta_o: float,
    pair_form: PairForm = "linear",
    mask: ArrayLike | None = None,
    name: str | None = None,
) -> PairwiseMRF:
    """A model of the parametric family: class log-potentials and two couplings.

    ``log P(x) = sum_i log_unary[x_i] + beta_t * sum_(along) F(xi, xj) + beta_o * sum_(across) F(xi, xj)``
    with ``F = pair_feature(K, pair_form)``. ``m2(grid, K, bt, bo)`` is
    ``parametric(grid, zeros(K), bt, bo)`` up to its name. The model's ``params`` carry the
    parameters (``beta_t``, ``beta_o``, ``u1``..``u{K-1}``, the class log-potentials relative to
    class 0); its name is ``"learned"`` (linear) or ``"learned-potts"`` unless ``name`` is given.
    """
    u = np.asarray(log_unary, dtype=np.float64)
    if u.ndim != 1 or u.size < 2 or not np.all(np.isfinite(u)):
        raise InputError(f"log_unary must be K >= 2 finite numbers, got {log_unary!r}")
    beta_t = _check_beta("beta_t", beta_t)
    beta_o = _check_beta("beta_o", beta_o)
    feature = pair_feature(u.size, pair_form)
    params = {"beta_t": beta_t, "beta_o": beta_o}
    params.update({f"u{k}": float(u[k] - u[0]) for k in range(1, u.size)})
    if name is None:
        name = "learned" if pair_form == "linear" else f"learned-{pair_form}"
    return PairwiseMRF(grid, int(u.size), beta_t * feature, beta_o * feature, u, name, params, mask)
