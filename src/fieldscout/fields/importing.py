"""Survey tables to truth fields: plots by row and column, or point samples binned onto a grid.

:func:`import_table` is the whole pipeline behind ``fieldscout import-table``: read the table
(:func:`~fieldscout.fields.read_table`), keep the rows that match ``where``, turn the value column
into numbers (``value_map`` for categories, NA tokens for plots not surveyed), place each record
on the grid (its row and column, or its ``x, y`` binned into cells), fit the class rule on the
surveyed plots and return :class:`~fieldscout.fields.TruthFields`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from .classes import UNKNOWN, check_classes, class_rule
from .tables import NA_TOKENS, Table, read_table
from .truth import MAX_PLOTS, TruthFields

__all__ = ["COMBINE", "from_table", "import_table"]

log = logging.getLogger(__name__)

#: How several records of one plot (or one cell) are combined.
COMBINE = ("mean", "sum", "max")


def _numbers(t: Table, name: str, entries: NDArray[np.str_], na: Collection[str], what: str,
             value_map: Mapping[str, float] | None = None) -> NDArray[np.float64]:
    """``entries`` of column ``name`` as floats, NaN for NA tokens; an error names the first bad line."""
    s = np.char.strip(entries.astype(str))
    out = np.full(s.shape, np.nan)
    todo = ~np.isin(s, list(na))
    if value_map:
        keys = np.array(list(value_map), dtype=str)
        mapped = np.isin(s, keys) & todo
        lookup = dict(value_map)
        out[mapped] = [lookup[x] for x in s[mapped]]
        todo &= ~mapped
    text = s[todo]
    if t.delimiter != ",":
        # a decimal comma ("0,5"), as written by spreadsheets where ";" separates the entries
        comma = (np.char.count(text, ",") == 1) & (np.char.count(text, ".") == 0)
        text = np.where(comma, np.char.replace(text, ",", "."), text)
    try:
        out[todo] = text.astype(np.float64)
    except ValueError:
        for j in np.flatnonzero(todo):
            try:
                float(str(s[j]).replace(",", ".") if t.delimiter != "," else s[j])
            except ValueError:
                hint = " (map categories with --map TEXT=NUMBER)" if what == "value" else ""
                raise InputError(f"{t.path}: line {t.lines[j]}: {what} column {name!r} holds {str(s[j])!r}, "
                                 f"not a number or NA{hint}") from None
    bad = np.isinf(out)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{t.path}: line {t.lines[i]}: {what} column {name!r} holds {str(s[i])!r}, not finite")
    return out


def _filter(t: Table, where: Mapping[str, Sequence[str]] | None) -> tuple[Table, list[str]]:
    """Rows of ``t`` matching every column of ``where`` (any of its values: text, or equal numbers)."""
    if not where:
        return t, []
    keep = np.ones(len(t.rows), dtype=bool)
    said = []
    for name, wanted in where.items():
        col = np.char.strip(t.column(name, "--where column"))
        wanted = [str(w).strip() for w in ([wanted] if isinstance(wanted, str) else wanted)]
        hit = np.isin(col, wanted)
        nums = []
        for w in wanted:
            try:
                nums.append(float(w))
            except ValueError:
                pass
        if nums:  # year=1990 also matches "1990.0"
            as_num = np.full(col.shape, np.nan)
            ok = np.char.str_len(col) > 0
            for i in np.flatnonzero(ok & ~hit):
                try:
                    as_num[i] = float(col[i])
                except ValueError:
                    pass
            hit |= np.isin(as_num, nums)
        if not (keep & hit).any():
            seen = list(dict.fromkeys(col.tolist()))
            shown = ", ".join(seen[:8]) + (", ..." if len(seen) > 8 else "")
            raise InputError(f"{t.path}: no row has {name} = {' or '.join(wanted)}"
                             f"{' besides the other --where conditions' if keep.sum() < keep.size else ''} "
                             f"(values of {name}: {shown})")
        keep &= hit
        said.append(f"{name}={'|'.join(wanted)}")
    return t.select(keep), said


def _combine(flat: NDArray[np.int64], v: NDArray[np.float64], size: int, how: str) -> NDArray[np.float64]:
    """Per-cell ``how`` of the finite ``v`` at ``flat`` (NaN where a cell has no finite value)."""
    ok = ~np.isnan(v)
    n = np.bincount(flat[ok], minlength=size)
    if how == "max":
        out = np.full(size, -np.inf)
        np.maximum.at(out, flat[ok], v[ok])
    else:
        out = np.bincount(flat[ok], weights=v[ok], minlength=size).astype(np.float64)  # int when empty
        if how == "mean":
            out = out / np.maximum(n, 1)
    out[n == 0] = np.nan
    return out


def _grid_shape(t: Table, spans: tuple[float, float], what: str) -> tuple[int, int]:
    rows, cols = (float(s) for s in spans)
    if rows * cols > MAX_PLOTS:
        raise InputError(f"{t.path}: the {what} span {rows:.0f} x {cols:.0f} = {rows * cols:.3g} plots, above the "
                         f"limit of {MAX_PLOTS:,} plots a field (a stray coordinate?)")
    return int(rows), int(cols)


def import_table(
    path: str | Path,
    row_col: tuple[str, str] = ("row", "col"),
    value: str = "count",
    classes: int = 4,
    thresholds: Sequence[float] | None = None,
    *,
    rule: str = "auto",
    delimiter: str | None = None,
    where: Mapping[str, Sequence[str] | str] | None = None,
    value_map: Mapping[str, float] | None = None,
    na_values: Collection[str] = (),
    xy: tuple[str, str] | None = None,
    cell: float | tuple[float, float] | None = None,
    combine: str | None = None,
    plot_width_m: float | None = None,
    plot_length_m: float | None = None,
    source: str | None = None,
) -> TruthFields:
    """Read a survey table into one truth field with its class rule, mask and plot size.

    Parameters
    ----------
    path : str or Path
        Table with a header line (see :func:`~fieldscout.fields.read_table` for the formats).
    row_col : (str, str)
        Names of the row and column columns: integer plot positions, any origin. Ignored with ``xy``.
    value : str
        Name of the count or score column. NA, empty, ``.``, ``*`` (and ``na_values``) mean the
        plot was not surveyed: it becomes unknown (masked), as does any plot the table omits.
    classes, thresholds, rule :
        K and the class rule, see :func:`~fieldscout.fields.class_rule` (default ``"auto"``:
        zero-aware for zero-heavy counts, quantiles otherwise).
    delimiter : str, optional
        See :func:`~fieldscout.fields.read_table`; default: sniffed.
    where : mapping of column name to value(s), optional
        Keep only the rows whose column equals one of the values (text, or the same number:
        ``{"year": "1990"}`` matches ``1990.0``), every column at once (AND).
    value_map : mapping of str to float, optional
        Categories of the value column as numbers, e.g. ``{"Y": 1, "N": 0}``; NaN maps to unknown.
    na_values : collection of str
        More entries of the value column that mean "not surveyed" (the position columns keep
        the usual NA tokens only).
    xy : (str, str), optional
        Names of x and y columns in metres: the samples are binned into cells (column
        ``floor((x - min x) / cell_x)``, row ``floor((y - min y) / cell_y)``); cells without a
        sample are unknown.
    cell : float or (float, float), optional
        Cell size for ``xy`` (one number: square; a pair: along x, along y). Default: the plot
        length along x and the plot width along y.
    combine : {"mean", "sum", "max"}, optional
        How several records in one plot or cell are combined. Default with ``xy``: ``"mean"``;
        without: none, a plot given twice is an error (a missing ``where`` filter, usually).
    plot_width_m, plot_length_m : float, optional
        Plot size across and along the rows, stored with the field; missions on it fly plots of
        that size (see :mod:`fieldscout.grid`).
    source : str, optional
        Stored with the field; default: the path.

    Returns
    -------
    TruthFields
        One field; what was done (delimiter, filters, NA count, cells combined) is in ``provenance``.

    Raises
    ------
    InputError
        Naming the file (and the line) and the fault.

    See Also
    --------
    from_table : the same, returning only the class map.
    """
    p = Path(path)
    check_classes(classes)  # before reading: a bad K is the caller's fault, not the table's
    if combine is not None and combine not in COMBINE:
        raise InputError(f"unknown combine {combine!r}; choose from {', '.join(COMBINE)}")
    plot_width_m = _size(plot_width_m, "plot width")
    plot_length_m = _size(plot_length_m, "plot length")
    t = read_table(p, delimiter)
    read = len(t.rows)
    t, said = _filter(t, {k: ([v] if isinstance(v, str) else v) for k, v in (where or {}).items()})
    na = set(NA_TOKENS) | {str(x).strip() for x in na_values}
    place_na = set(NA_TOKENS)  # --na 0 means "a zero is not surveyed", not "row 0 is unknown"
    vmap = {str(k).strip(): float(x) for k, x in (value_map or {}).items()}
    values = _numbers(t, value, t.column(value, "value column"), na, "value", vmap)
    prov: dict[str, Any] = {"table": str(p), "delimiter": t.delimiter, "value": value, "records": read}
    if t.row_names:
        prov["row_names_dropped"] = True
    if said:
        prov["where"] = said
        prov["kept"] = len(t.rows)
    if vmap:
        prov["map"] = vmap
    if xy is not None:
        cx, cy = _cell(cell, plot_length_m, plot_width_m)
        for given, binned, flag in ((plot_length_m, cx, "plot length (along x)"), (plot_width_m, cy,
                                                                                   "plot width (along y)")):
            if given is not None and not math.isclose(float(given), binned):
                raise InputError(f"the {flag} is {float(given):g} m but the samples are binned on {binned:g} m "
                                 "cells: give one of the two, or the same size")
        plot_length_m, plot_width_m = cx, cy  # the cells are the field's plots: stored with it
        x = _numbers(t, xy[0], t.column(xy[0], "x column"), place_na, "x")
        y = _numbers(t, xy[1], t.column(xy[1], "y column"), place_na, "y")
        _no_na_positions(t, (x, y), xy)
        x0, y0 = float(x.min()), float(y.min())
        shape = _grid_shape(t, (np.floor((y.max() - y0) / cy) + 1, np.floor((x.max() - x0) / cx) + 1),
                            f"samples on {cx:g} x {cy:g} m cells")
        c = np.minimum(np.floor((x - x0) / cx).astype(np.int64), shape[1] - 1)
        r = np.minimum(np.floor((y - y0) / cy).astype(np.int64), shape[0] - 1)
        combine = combine or "mean"
        prov.update(xy=list(xy), cell_m=[cx, cy], origin_m=[x0, y0])
    else:
        rc = [_numbers(t, n, t.column(n, "column"), place_na, "position") for n in row_col]
        _no_na_positions(t, rc, row_col)
        for name, a in zip(row_col, rc, strict=True):
            frac = (a != np.floor(a)) | (np.abs(a) > 2**53)
            if frac.any():
                i = int(np.flatnonzero(frac)[0])
                raise InputError(f"{p}: line {t.lines[i]}: {name} must be an integer, got {a[i]:g}")
        r0, c0 = rc[0].min(), rc[1].min()
        shape = _grid_shape(t, (rc[0].max() - r0 + 1, rc[1].max() - c0 + 1), f"{row_col[0]} and {row_col[1]}")
        r, c = (rc[0] - r0).astype(np.int64), (rc[1] - c0).astype(np.int64)
        _refuse_stray_position(t, rc, row_col, shape)
        prov.update(row_col=list(row_col), origin=[int(r0), int(c0)])
    flat = r * shape[1] + c
    size = shape[0] * shape[1]
    hits = np.bincount(flat, minlength=size)
    if combine is None and (hits > 1).any():
        cell_i = int(np.flatnonzero(hits > 1)[0])
        lines = [t.lines[i] for i in np.flatnonzero(flat == cell_i)[:3]]
        rr, cc = divmod(cell_i, shape[1])
        raise InputError(f"{p}: quadrat ({row_col[0]} {rr + prov['origin'][0]}, {row_col[1]} {cc + prov['origin'][1]})"
                         f" appears more than once (lines {', '.join(map(str, lines))}): filter with --where, or "
                         "combine with --combine mean")
    grid = _combine(flat, values, size, combine or "sum").reshape(shape)
    prov["not_surveyed"] = int(np.isnan(values).sum())
    prov["unknown_plots"] = int(np.isnan(grid).sum())
    if combine is not None:
        prov["combine"] = combine
        prov["plots_combined"] = int((np.bincount(flat[~np.isnan(values)], minlength=size) > 1).sum())
    if not (~np.isnan(grid)).any():
        raise InputError(f"{p}: no plot has a value (all {len(values)} entries of {value!r} are NA)")
    try:
        fitted = class_rule(grid, classes, thresholds, rule=rule)
    except InputError as exc:
        raise InputError(f"{p}: {value!r}: {exc}") from None
    out = fitted.apply(grid)
    log.info("%s: %d records, %d plots unknown, rule %s", p, len(values), prov["unknown_plots"], fitted.describe())
    return TruthFields(out[None], (out != UNKNOWN)[None], fitted.n_classes, fitted, plot_width_m, plot_length_m,
                       str(p) if source is None else source, grid[None], prov)


def _size(x: float | None, what: str) -> float | None:
    if x is None:
        return None
    if not (isinstance(x, int | float) and not isinstance(x, bool) and np.isfinite(x) and x > 0):
        raise InputError(f"{what} must be a positive number of metres, got {x!r}")
    return float(x)


def _cell(cell: float | tuple[float, float] | None, along_x: float | None,
          along_y: float | None) -> tuple[float, float]:
    if cell is None:
        if along_x is None or along_y is None:
            raise InputError("binning x, y samples needs a cell size (--cell, or --plot-length and --plot-width)")
        return along_x, along_y
    pair = (cell, cell) if isinstance(cell, int | float) else tuple(cell)
    if len(pair) != 2:
        raise InputError(f"cell must be one size or two (along x, along y), got {cell!r}")
    cx, cy = (_size(v, "cell size") for v in pair)
    return float(cx), float(cy)  # type: ignore[arg-type]


#: A plot table whose records fill less than this share of the rows x columns they span, on a
#: grid of more than STRAY_MIN_PLOTS plots, has a stray position (a typed 100000 for 10 made a
#: 100000-row field of unknown plots without a word).
STRAY_SHARE = 0.01
STRAY_MIN_PLOTS = 1000


def _refuse_stray_position(t: Table, rc: Sequence[NDArray[np.float64]], names: Sequence[str],
                           shape: tuple[int, int]) -> None:
    plots = shape[0] * shape[1]
    filled = len({(int(a), int(b)) for a, b in zip(*rc, strict=True)})
    if plots <= STRAY_MIN_PLOTS or filled >= STRAY_SHARE * plots:
        return
    # the record farthest from the others' middle, in plots along either axis
    far = np.maximum(*(np.abs(a - np.median(a)) for a in rc))
    i = int(np.argmax(far))
    raise InputError(f"{t.path}: the {names[0]} and {names[1]} span {shape[0]} x {shape[1]} plots but the "
                     f"{len(rc[0])} records fill only {filled} of them: line {t.lines[i]} ({names[0]} "
                     f"{rc[0][i]:g}, {names[1]} {rc[1][i]:g}) looks like a stray position; fix it or leave "
                     "it out")


def _no_na_positions(t: Table, arrays: Sequence[NDArray[np.float64]], names: Sequence[str]) -> None:
    for name, a in zip(names, arrays, strict=True):
        if np.isnan(a).any():
            i = int(np.flatnonzero(np.isnan(a))[0])
            raise InputError(f"{t.path}: line {t.lines[i]}: no {name} (a record needs its position)")


def from_table(
    path: str | Path,
    row_col: tuple[str, str] = ("row", "col"),
    value: str = "count",
    classes: int = 4,
    thresholds: Sequence[float] | None = None,
    **options: Any,
) -> NDArray[np.int8]:
    """The ``(rows, cols)`` class map of :func:`import_table` (``-1`` where not surveyed).

    Kept for scripts written before :func:`import_table`; it drops K, the class rule and the plot
    size, so prefer ``import_table(...)`` with :func:`~fieldscout.fields.save_truth`.
    """
    return np.array(import_table(path, row_col, value, classes, thresholds, **options).classes[0])
