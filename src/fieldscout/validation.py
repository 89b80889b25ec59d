"""One way to check a scalar argument (a field's mask, an array of classes), used by every room and by the CLI.

The ``name`` is what the user typed: the library passes its parameter name, the command line
its flag (``--budget``), so that the one-line error names what the user can fix. NumPy scalars
(``np.float32(3.0)``, ``np.int64(2)``) are numbers like any other.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import InputError

__all__ = ["check_bool", "check_integer", "check_mask", "check_number", "check_seed", "check_whole_numbers"]


def check_number(value: object, name: str, *, minimum: float | None = None, maximum: float | None = None,
                 include_minimum: bool = True, include_maximum: bool = True, allow_inf: bool = False) -> float:
    """``value`` as a float, or an :class:`InputError` naming ``name`` and the allowed range.

    >>> check_number(np.float32(2.5), "budget", minimum=0)
    2.5
    >>> check_number(-1, "budget", minimum=0)
    Traceback (most recent call last):
    ...
    fieldscout.errors.InputError: budget must be a number >= 0, got -1
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a number{_range(minimum, maximum, include_minimum, include_maximum)}, "
                         f"got {value!r}")
    v = float(value)
    ok = not math.isnan(v) and (allow_inf or math.isfinite(v))
    if ok and minimum is not None:
        ok = v >= minimum if include_minimum else v > minimum
    if ok and maximum is not None:
        ok = v <= maximum if include_maximum else v < maximum
    if not ok:
        raise InputError(f"{name} must be a {'finite ' if not allow_inf and not math.isfinite(v) else ''}number"
                         f"{_range(minimum, maximum, include_minimum, include_maximum)}, got {value!r}")
    return v


def check_integer(value: object, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int (a float with an integer value is not accepted: it is usually a mistake).

    >>> check_integer(np.int64(3), "count", minimum=1)
    3
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer{_range(minimum, maximum, True, True)}, got {value!r}")
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        raise InputError(f"{name} must be an integer{_range(minimum, maximum, True, True)}, got {value!r}")
    return v


def check_bool(value: object, name: str) -> bool:
    """``value`` as a bool (``True``/``False`` or a NumPy bool; not 0/1, not a word).

    >>> check_bool(np.True_, "learn")
    True
    """
    if not isinstance(value, bool | np.bool_):
        raise InputError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def _range(lo: float | None, hi: float | None, lo_in: bool, hi_in: bool) -> str:
    def fmt(x: float) -> str:
        return f"{x:g}"

    if lo is not None and hi is not None:
        return f" in {'[' if lo_in else '('}{fmt(lo)}, {fmt(hi)}{']' if hi_in else ')'}"
    if lo is not None:
        return f" {'>=' if lo_in else '>'} {fmt(lo)}"
    if hi is not None:
        return f" {'<=' if hi_in else '<'} {fmt(hi)}"
    return ""


def check_mask(mask: object, shape: tuple[int, int], name: str = "mask") -> np.ndarray:
    """``mask`` as a flat bool array over a grid of ``shape`` (rows, cols): given flat (one entry a
    plot) or as the grid (rows, cols), of booleans or 0/1; any other shape or value is refused
    (a transposed mask flattens without an error into a wrong field)."""
    rows, cols = shape
    a = np.asarray(mask)
    if a.shape not in ((rows * cols,), (rows, cols)):
        raise InputError(f"{name} has shape {a.shape}; the grid is {rows} x {cols}: give ({rows}, {cols}) or "
                         f"({rows * cols},)")
    if a.dtype != np.bool_:
        if a.dtype.kind not in "iuf" or not np.isin(a, (0, 1)).all():
            raise InputError(f"{name} must be booleans (or 0/1), got {a.dtype} values")
    return a.astype(bool).ravel()


def check_seed(seed: object, name: str = "seed") -> np.random.Generator:
    """A seed (an integer >= 0, or ``None`` for fresh entropy) or a Generator, as a Generator."""
    if isinstance(seed, np.random.Generator):
        return seed
    if seed is not None:
        seed = check_integer(seed, name, minimum=0)
    return np.random.default_rng(seed)


def check_whole_numbers(values: object, name: str, what: str = "integers") -> np.ndarray:
    """``values`` as an int64 array, refusing what a cast would silently change (1.5, NaN, text,
    booleans); ``what`` says what they are to the user ("integers", "a map of classes")."""
    try:
        a = np.asarray(values)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be {what}") from None
    if a.dtype == np.bool_ or a.dtype.kind not in "iuf":
        raise InputError(f"{name} must be {what}, got {a.dtype} values")
    if a.dtype.kind == "f":
        odd = ~(np.isfinite(a) & (a == np.round(a)))
        if odd.any():
            raise InputError(f"{name} must be {what}, got {a[odd].flat[0].item()!r}")
    return a.astype(np.int64)
