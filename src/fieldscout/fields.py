"""Truth fields from real survey tables: counts or cover per quadrat, discretised into classes.

Surveys of weeds or pests are often published as a table with one row per quadrat: its grid
row, its grid column, and a count or a cover score (for instance the ``agridat`` collection's
pest larvae counts on a 65 x 20 quadrat grid). :func:`from_table` turns such a table into the
``(rows, cols)`` class map that a simulated mission flies over::

    truth = from_table("larvae.csv", row_col=("row", "col"), value="count", classes=4)
    np.save("larvae.npy", truth[None])          # then: fieldscout mission --truth larvae.npy
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ._io import read_text
from .errors import InputError

__all__ = ["discretise", "from_table"]


def discretise(values: NDArray[np.float64], classes: int, thresholds: Sequence[float] | None = None) -> NDArray:
    """Abundance classes 0..classes-1 of ``values``: by the given ascending ``thresholds``
    (class = how many thresholds the value reaches), or by quantiles (equal shares of plots;
    tied values, e.g. many zero counts, stay in one class)."""
    v = np.asarray(values, dtype=np.float64)
    if isinstance(classes, bool) or not isinstance(classes, int) or classes < 2:
        raise InputError(f"classes must be an integer >= 2, got {classes!r}")
    if thresholds is None:
        cuts = np.quantile(v, np.arange(1, classes) / classes)
        # a cut equal to the minimum would put nothing below it: classes start above it
        cuts = np.where(cuts <= v.min(), np.nextafter(v.min(), np.inf), cuts)
    else:
        cuts = np.asarray(thresholds, dtype=np.float64)
        if cuts.shape != (classes - 1,):
            raise InputError(f"{classes} classes need {classes - 1} thresholds, got {len(cuts)}")
        if np.any(np.diff(cuts) <= 0):
            raise InputError(f"thresholds must increase strictly, got {cuts.tolist()}")
    return np.searchsorted(cuts, v, side="right").astype(np.int8)


def from_table(
    path: str | Path,
    row_col: tuple[str, str] = ("row", "col"),
    value: str = "count",
    classes: int = 4,
    thresholds: Sequence[float] | None = None,
) -> NDArray[np.int8]:
    """Read a quadrat table (CSV or TSV, header line) into a ``(rows, cols)`` class map.

    Parameters
    ----------
    path : CSV/TSV file with a header
    row_col : names of the row and column columns (integer positions, any origin)
    value : name of the count or cover column
    classes : K
    thresholds : K - 1 ascending cut points; default: quantiles

    Raises
    ------
    InputError
        Naming the file and the fault: a missing column, a non-numeric entry, a duplicate or
        missing quadrat.
    """
    p = Path(path)
    text = read_text(p, "table", encoding="utf-8-sig")
    delimiter = "\t" if p.suffix.lower() in (".tsv", ".tab") or ("\t" in text.split("\n", 1)[0]) else ","
    reader = csv.DictReader(text.splitlines(), delimiter=delimiter)
    names = [n.strip() for n in (reader.fieldnames or [])]
    reader.fieldnames = names
    for col in (*row_col, value):
        if col not in names:
            raise InputError(f"{p}: no column {col!r} (columns: {', '.join(names) or 'none'})")
    rows, cols, vals = [], [], []
    for line, rec in enumerate(reader, start=2):
        try:
            r = float(rec[row_col[0]])
            c = float(rec[row_col[1]])
            v = float(rec[value])
        except (TypeError, ValueError):
            raise InputError(f"{p}: line {line}: row, column and {value!r} must be numbers") from None
        if not (r.is_integer() and c.is_integer()) or not np.isfinite(v):
            raise InputError(f"{p}: line {line}: row and column must be integers and {value!r} finite")
        rows.append(int(r))
        cols.append(int(c))
        vals.append(v)
    if not vals:
        raise InputError(f"{p}: the table has no data rows")
    r = np.asarray(rows) - min(rows)
    c = np.asarray(cols) - min(cols)
    shape = (int(r.max()) + 1, int(c.max()) + 1)
    seen = np.zeros(shape, dtype=int)
    np.add.at(seen, (r, c), 1)
    if (seen > 1).any():
        rr, cc = np.argwhere(seen > 1)[0]
        raise InputError(f"{p}: quadrat (row {rr + min(rows)}, col {cc + min(cols)}) appears more than once")
    if (seen == 0).any():
        rr, cc = np.argwhere(seen == 0)[0]
        raise InputError(f"{p}: quadrat (row {rr + min(rows)}, col {cc + min(cols)}) is missing; "
                         f"{int((seen == 0).sum())} of {seen.size} are")
    out = np.zeros(shape, dtype=np.int8)
    out[r, c] = discretise(np.asarray(vals), classes, thresholds)
    return out
