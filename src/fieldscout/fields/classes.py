"""Abundance classes from counts or scores: the class rule, how it is chosen, and how it reads.

A :class:`ClassRule` is ``K - 1`` ascending cut points: a value's class is the number of cut points
it reaches (``value >= cut``), so class 0 lies below the first cut and class ``K - 1`` at or above
the last. Three kinds of rule produce the cuts:

* ``"thresholds"``: given by the user (``--thresholds 1,2,4``: 0 | 1 | 2-3 | 4+ for counts);
* ``"quantiles"``: equal shares of the surveyed plots, each cut placed on an observed value so
  that tied values (many 1s, say) stay in one class and the shares come as close to ``1/K`` as the
  ties allow;
* ``"zero-aware"``: zero is class 0 on its own, and the positive values are split into ``K - 1``
  quantile classes. Zero-heavy counts need it: with 74 % zeros, four quantile classes put three
  cut points on zero and leave only two classes occupied.

``"auto"`` (the default) takes ``"zero-aware"`` when the values are non-negative and more than
``1/K`` of them are zero, ``"quantiles"`` otherwise; the rule that was used is returned, stored
with the field and printed by ``fieldscout import-table``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from numbers import Integral
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError

__all__ = ["MAX_CLASSES", "RULES", "UNKNOWN", "ClassRule", "check_classes", "class_rule", "discretise"]

#: The class of a plot that was not surveyed (a value of NaN).
UNKNOWN = -1
#: Most abundance classes a field may have: classes are ordinal abundance levels, and every
#: pairwise potential holds K^2 numbers (int8 storage alone would allow 127).
MAX_CLASSES = 32
#: Names of the class rules; ``"auto"`` chooses between the quantile kinds.
RULES = ("auto", "quantiles", "zero-aware", "thresholds")
_KINDS = ("quantiles", "zero-aware", "thresholds", "unstated")


def check_classes(classes: object, what: str = "classes") -> int:
    """``classes`` as an int in 2..:data:`MAX_CLASSES`, or an :class:`InputError` saying the range."""
    if isinstance(classes, bool) or not isinstance(classes, Integral) or not 2 <= int(classes) <= MAX_CLASSES:
        raise InputError(f"{what} must be an integer from 2 to {MAX_CLASSES}, got {classes!r}")
    return int(classes)


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


@dataclass(frozen=True)
class ClassRule:
    """How values became classes: ``kind``, ``K - 1`` ascending ``cuts`` (class = cuts reached).

    Parameters
    ----------
    kind : {"quantiles", "zero-aware", "thresholds", "unstated"}
        ``"unstated"`` marks a legacy field file that carries classes but no rule (``cuts`` empty).
    cuts : tuple of float
        ``n_classes - 1`` strictly increasing finite cut points.
    n_classes : int
        K.
    lowest : float or None
        The smallest value the rule was fitted on; it only makes the labels read better
        ("0" rather than "< 1").

    Examples
    --------
    >>> rule = ClassRule("thresholds", (1, 2, 4), 4, lowest=0)
    >>> rule.apply([0, 1, 3, 7, np.nan]).tolist()
    [0, 1, 2, 3, -1]
    >>> rule.describe()
    'thresholds: 0 | 1 | 2-3 | 4+'
    """

    kind: str
    cuts: tuple[float, ...]
    n_classes: int
    lowest: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise InputError(f"unknown class rule {self.kind!r}; known: {', '.join(_KINDS)}")
        k = check_classes(self.n_classes, "n_classes")
        cuts = tuple(float(c) for c in self.cuts)
        if self.kind == "unstated":
            if cuts:
                raise InputError("an 'unstated' class rule has no cut points")
        elif len(cuts) != k - 1:
            raise InputError(f"{k} classes need {k - 1} cut points, got {len(cuts)}")
        if not all(math.isfinite(c) for c in cuts) or any(b <= a for a, b in itertools.pairwise(cuts)):
            raise InputError(f"cut points must be finite and increase strictly, got {list(cuts)}")
        lowest = None if self.lowest is None else float(self.lowest)
        if lowest is not None and not math.isfinite(lowest):
            raise InputError(f"lowest must be finite, got {self.lowest!r}")
        object.__setattr__(self, "cuts", cuts)
        object.__setattr__(self, "n_classes", k)
        object.__setattr__(self, "lowest", lowest)

    def apply(self, values: ArrayLike) -> NDArray[np.int8]:
        """Classes of ``values`` (any shape), :data:`UNKNOWN` where a value is NaN."""
        if self.kind == "unstated":
            raise InputError("this field stores no class rule (a legacy file): its values cannot be re-classed")
        v = np.asarray(values, dtype=np.float64)
        out = np.searchsorted(np.asarray(self.cuts), v, side="right").astype(np.int8)
        out[np.isnan(v)] = UNKNOWN
        return out

    def labels(self) -> tuple[str, ...]:
        """One short label per class: integer ranges ("0", "2-3", "-3 to -1", "4+") when the cuts are
        integers, half-open intervals ("[0.25, 0.5)") otherwise."""
        c = self.cuts
        if not c:
            return tuple(f"class {i}" for i in range(self.n_classes))
        integral = all(x.is_integer() for x in c) and (self.lowest is None or self.lowest.is_integer())
        out = []
        for i in range(self.n_classes):
            lo = c[i - 1] if i > 0 else self.lowest
            if i == self.n_classes - 1:
                assert lo is not None  # the last class (i = len(c) >= 1) starts at a cut
                out.append(f"{_fmt(lo)}+" if integral else f">= {_fmt(lo)}")
                continue
            hi = c[i]
            if i == 0 and self.kind == "zero-aware":
                out.append("0")
            elif integral and lo is not None:
                dash = "-" if lo >= 0 else " to "  # "-3--1" would read as a subtraction
                out.append(_fmt(lo) if hi - 1 <= lo else f"{_fmt(lo)}{dash}{_fmt(hi - 1)}")
            elif lo is None or (i == 0 and lo >= hi):
                out.append(f"< {_fmt(hi)}")
            else:
                out.append(f"[{_fmt(lo)}, {_fmt(hi)})")
        return tuple(out)

    def describe(self) -> str:
        """The rule in one line, e.g. ``"zero-aware: 0 | 1 | 2-3 | 4+"``."""
        if self.kind == "unstated":
            return f"unstated ({self.n_classes} classes given as such: sampled fields, or a legacy file)"
        return f"{self.kind}: " + " | ".join(self.labels())

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record (the form stored in truth field files)."""
        return {"kind": self.kind, "cuts": list(self.cuts), "n_classes": self.n_classes, "lowest": self.lowest,
                "labels": list(self.labels())}

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> ClassRule:
        """Inverse of :meth:`to_dict`; an :class:`InputError` for a malformed record."""
        try:
            return cls(str(record["kind"]), tuple(record["cuts"]), record["n_classes"], record.get("lowest"))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"malformed class rule {record!r}"[:200]) from None


def _quantile_cuts(v: NDArray[np.float64], n: int, what: str) -> list[float]:
    """``n`` cut points on observed values of ``v`` whose shares below come closest to j/(n+1).

    Cuts sit on distinct observed values (never the smallest), so ties stay in one class; each is
    chosen greedily, leaving room for the cuts after it, so all ``n + 1`` classes are occupied.
    """
    u, counts = np.unique(v, return_counts=True)
    if u.size < n + 1:
        shown = ", ".join(_fmt(x) for x in u[:6]) + (", ..." if u.size > 6 else "")
        raise InputError(f"{what} take only {u.size} distinct values ({shown}): {n + 1} quantile classes "
                         f"need at least {n + 1}; ask for fewer classes or give thresholds")
    below = np.cumsum(counts)[:-1] / v.size  # share of values below a cut at u[i + 1]
    chosen: list[int] = []
    lo = 0
    for j, target in enumerate(np.arange(1, n + 1) / (n + 1)):
        hi = below.size - (n - j)  # the later cuts still need a candidate each
        i = int(np.searchsorted(below, target))
        near = [k for k in (i - 1, i) if lo <= k <= hi] or [min(max(i, lo), hi)]
        k = min(near, key=lambda k: (abs(below[k] - target), k))
        chosen.append(k)
        lo = k + 1
    return [float(x) for x in u[np.asarray(chosen) + 1]]


def class_rule(
    values: ArrayLike,
    classes: int,
    thresholds: Sequence[float] | None = None,
    *,
    rule: str = "auto",
) -> ClassRule:
    """Fit a :class:`ClassRule` with ``classes`` classes to the surveyed ``values`` (NaN ignored).

    Parameters
    ----------
    values : array_like of float
        Counts or scores; NaN marks a plot that was not surveyed.
    classes : int
        K, from 2 to :data:`MAX_CLASSES`.
    thresholds : sequence of float, optional
        ``K - 1`` strictly increasing cut points; implies ``rule="thresholds"``.
    rule : {"auto", "quantiles", "zero-aware", "thresholds"}
        See the module docstring; ``"auto"`` is zero-aware for zero-heavy non-negative data.

    Returns
    -------
    ClassRule

    Raises
    ------
    InputError
        For a bad K or rule, infinite values, no surveyed value, negative values with the
        zero-aware rule, or too few distinct values to fill K quantile classes.

    Examples
    --------
    >>> class_rule([0, 0, 0, 0, 0, 0, 1, 2, 2, 5], 4).describe()
    'zero-aware: 0 | 1 | 2-4 | 5+'
    >>> class_rule([0, 1, 3, 5, 8, 13, 21, 40], 4).describe()
    'quantiles: 0-2 | 3-7 | 8-20 | 21+'
    """
    k = check_classes(classes)
    if rule not in RULES:
        raise InputError(f"unknown class rule {rule!r}; choose from {', '.join(RULES)}")
    v = np.asarray(values, dtype=np.float64).ravel()
    if np.isinf(v).any():
        raise InputError("values must be finite (NaN marks a plot not surveyed), found an infinity")
    v = v[~np.isnan(v)]
    if v.size == 0:
        raise InputError("no surveyed value to class (every value is missing)")
    lowest = float(v.min())
    if thresholds is not None or rule == "thresholds":
        if thresholds is None:
            raise InputError("the 'thresholds' class rule needs the thresholds")
        if rule not in ("auto", "thresholds"):
            raise InputError(f"give either thresholds or the {rule!r} rule, not both")
        cuts = [float(t) for t in thresholds]
        if len(cuts) != k - 1:
            raise InputError(f"{k} classes need {k - 1} thresholds, got {len(cuts)}")
        if not all(math.isfinite(c) for c in cuts) or any(b <= a for a, b in itertools.pairwise(cuts)):
            raise InputError(f"thresholds must be finite and increase strictly, got {cuts}")
        return ClassRule("thresholds", tuple(cuts), k, lowest)
    zeros = float(np.mean(v == 0))
    if rule == "auto":
        rule = "zero-aware" if lowest >= 0 and zeros > 1 / k else "quantiles"
    if rule == "quantiles":
        return ClassRule("quantiles", tuple(_quantile_cuts(v, k - 1, "the values")), k, lowest)
    if lowest < 0:
        raise InputError(f"the zero-aware class rule needs values >= 0, found {_fmt(lowest)}")
    if zeros == 0:
        raise InputError("the zero-aware class rule needs some zero values, found none (use quantiles)")
    positive = v[v > 0]
    if positive.size == 0:
        raise InputError(f"every value is zero: {k} classes cannot be told apart")
    cuts = [float(positive.min())]
    if k > 2:
        cuts += _quantile_cuts(positive, k - 2, "the positive values")
    return ClassRule("zero-aware", tuple(cuts), k, lowest)


def discretise(
    values: ArrayLike,
    classes: int,
    thresholds: Sequence[float] | None = None,
    *,
    rule: str = "auto",
) -> NDArray[np.int8]:
    """Abundance classes 0..classes-1 of ``values`` (:data:`UNKNOWN` where NaN).

    Shorthand for ``class_rule(values, classes, thresholds, rule=rule).apply(values)``; use
    :func:`class_rule` to learn which rule and cut points were used.

    Examples
    --------
    >>> discretise([0, 0, 0, 0, 0, 0, 2, 9], 3).tolist()
    [0, 0, 0, 0, 0, 0, 1, 2]
    """
    return class_rule(values, classes, thresholds, rule=rule).apply(values)
