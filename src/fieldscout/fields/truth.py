"""Truth fields with what it takes to score against them: K, the class rule, the mask, the plot size.

The file format is a NumPy ``.npz`` (written compressed, read with ``allow_pickle=False``) with
named arrays:

========== ================================ ==================================================
name       dtype, shape                     meaning
========== ================================ ==================================================
``classes`` int8 ``(F, rows, cols)``        class 0..K-1 of each plot, -1 where not surveyed
``mask``    bool ``(F, rows, cols)``        True where the plot was surveyed (known)
``values``  float64 ``(F, rows, cols)``     the counts or scores (NaN where not surveyed)
``meta``    0-d str                         JSON: ``format``, ``version``, ``n_classes``,
                                            ``class_rule`` (kind, cuts, labels), ``plot_width_m``,
                                            ``plot_length_m``, ``source``, ``provenance``
========== ================================ ==================================================

Plain ``.npy`` files of classes (what ``fieldscout generate`` writes) are still read: every plot
known, no rule, and K as given (or the largest class + 1, with a warning).

``plot_length_m`` is a plot's extent along the rows (the tillage direction: from one column to
the next), ``plot_width_m`` its extent across them (from one row to the next); a field trial's
15 m x 1.8 m drill plots laid side by side across the rows have length 15 and width 1.8.
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..grid import MAX_PLOT_SIDE_M
from .classes import MAX_CLASSES, UNKNOWN, ClassRule, check_classes

__all__ = ["FORMAT", "MAX_CELLS", "MAX_PLOTS", "TruthFields", "load_truth", "save_truth", "truth_from_classes"]

log = logging.getLogger(__name__)

FORMAT = "fieldscout-truth"
_VERSION = 1
#: Most plots in one field (a 2000 x 2000 grid); checked before anything is allocated.
MAX_PLOTS = 4_000_000
#: Most plots in one file, all fields together (64 Mi plots: 64 MiB of classes).
MAX_CELLS = 64 * 2**20
_ARRAYS = ("classes", "mask", "values", "meta")


def _positive_or_none(x: object, name: str) -> float | None:
    if x is None:
        return None
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating) or not (
            math.isfinite(x) and 0 < x <= MAX_PLOT_SIDE_M):
        raise InputError(f"{name} must be a positive number of metres, at most {MAX_PLOT_SIDE_M:g}; got {x!r}")
    return float(x)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class TruthFields:
    """One or more ``(rows, cols)`` truth fields that share K and a class rule.

    Parameters
    ----------
    classes : ndarray of int8, shape (F, rows, cols)
        Classes 0..K-1, :data:`~fieldscout.fields.UNKNOWN` (-1) where ``mask`` is False.
    mask : ndarray of bool, shape (F, rows, cols)
        True where the plot was surveyed; the model's mask for a mission over field ``i`` is
        ``mask[i]``.
    n_classes : int
        K.
    class_rule : ClassRule
        How the values became classes (``kind == "unstated"`` for legacy files).
    plot_width_m, plot_length_m : float or None
        Plot extent across and along the rows, in metres (None: not stated).
    source : str
        Where the data came from (file, data set, citation).
    values : ndarray of float64, shape (F, rows, cols), optional
        The counts or scores the classes came from, NaN where not surveyed.
    provenance : dict
        How the table was read (delimiter, filters, mapping, binning...), JSON-ready.

    All arrays are read-only copies; shapes and classes are checked on construction.
    """

    classes: NDArray[np.int8]
    mask: NDArray[np.bool_]
    n_classes: int
    class_rule: ClassRule
    plot_width_m: float | None = None
    plot_length_m: float | None = None
    source: str = ""
    values: NDArray[np.float64] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = check_classes(self.n_classes, "n_classes")
        if self.class_rule.n_classes != k:
            raise InputError(f"the class rule has {self.class_rule.n_classes} classes, the fields {k}")
        c = np.asarray(self.classes)
        if c.ndim == 2:
            c = c[None]
        if c.ndim != 3 or 0 in c.shape:
            raise InputError(f"classes must have shape (F, rows, cols), got {c.shape}")
        if not np.issubdtype(c.dtype, np.integer):
            raise InputError(f"classes must be integers, got dtype {c.dtype}")
        m = np.asarray(self.mask)
        if m.ndim == 2:
            m = np.broadcast_to(m, c.shape)
        if m.shape != c.shape or m.dtype != np.bool_:
            raise InputError(f"mask must be bool of shape {c.shape}, got {m.dtype} {m.shape}")
        if c[0].size > MAX_PLOTS or c.size > MAX_CELLS:
            raise InputError(f"{c.shape[0]} fields of {c.shape[1]} x {c.shape[2]} plots exceed the limits "
                             f"({MAX_PLOTS:,} plots a field, {MAX_CELLS:,} a file)")
        known = c[m]
        if known.size and (known.min() < 0 or known.max() >= k):
            raise InputError(f"classes must lie in 0..{k - 1} on surveyed plots, found {known.min()}..{known.max()}")
        if (c[~m] != UNKNOWN).any():
            raise InputError(f"plots outside the mask must hold {UNKNOWN} (unknown)")
        empty = np.flatnonzero(~m.reshape(m.shape[0], -1).any(axis=1))
        if empty.size:
            raise InputError(f"field {int(empty[0])} has no surveyed plot")
        object.__setattr__(self, "classes", _frozen(c.astype(np.int8)))
        object.__setattr__(self, "mask", _frozen(m))
        object.__setattr__(self, "n_classes", k)
        if self.values is not None:
            v = np.asarray(self.values, dtype=np.float64)
            if v.ndim == 2:
                v = v[None]
            if v.shape != c.shape:
                raise InputError(f"values must have shape {c.shape}, got {v.shape}")
            if (np.isnan(v) != ~m).any():
                raise InputError("values must be NaN exactly where the mask is False")
            object.__setattr__(self, "values", _frozen(v))
        object.__setattr__(self, "plot_width_m", _positive_or_none(self.plot_width_m, "plot_width_m"))
        object.__setattr__(self, "plot_length_m", _positive_or_none(self.plot_length_m, "plot_length_m"))
        object.__setattr__(self, "source", str(self.source))
        object.__setattr__(self, "provenance", dict(self.provenance))

    # ----------------------------------------------------------------- views
    @property
    def n_fields(self) -> int:
        """F."""
        return int(self.classes.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of each field."""
        return (int(self.classes.shape[1]), int(self.classes.shape[2]))

    @property
    def n_unknown(self) -> int:
        """Plots not surveyed, all fields together."""
        return int((~self.mask).sum())

    def class_shares(self) -> NDArray[np.float64]:
        """Share of each class among the surveyed plots (all fields), shape (K,)."""
        known = self.classes[self.mask].astype(np.int64)
        return np.bincount(known, minlength=self.n_classes) / known.size

    def describe(self) -> str:
        """One line: size, unknown plots, K, rule, shares, plot size."""
        f = f"{self.n_fields} fields" if self.n_fields > 1 else "a field"
        rows, cols = self.shape
        size = ""
        if self.plot_width_m or self.plot_length_m:
            length = "?" if self.plot_length_m is None else f"{self.plot_length_m:g}"
            width = "?" if self.plot_width_m is None else f"{self.plot_width_m:g}"
            size = f"; plots {length} m along the rows x {width} m across"
        return (f"{f} of {rows} x {cols} plots ({self.n_unknown} unknown); K = {self.n_classes}, class rule "
                f"{self.class_rule.describe()}; class shares {np.round(self.class_shares(), 3).tolist()}{size}")

    def meta(self) -> dict[str, Any]:
        """The JSON record stored beside the arrays."""
        return {"format": FORMAT, "version": _VERSION, "n_classes": self.n_classes,
                "class_rule": self.class_rule.to_dict(), "plot_width_m": self.plot_width_m,
                "plot_length_m": self.plot_length_m, "source": self.source, "provenance": self.provenance}


# --------------------------------------------------------------------- saving
def save_truth(truth: TruthFields, path: str | Path) -> Path:
    """Write ``truth`` to ``path`` (must end in ``.npz``), atomically: an existing file is only
    replaced once the new one is complete.

    Raises
    ------
    InputError
        A path not ending in ``.npz`` or a folder that cannot be written.
    """
    p = Path(path)
    if p.suffix.lower() != ".npz":
        raise InputError(f"{p}: truth fields are saved as .npz (classes, mask, K, class rule, plot size, source); "
                         "name the output *.npz")
    # Any, not ndarray: numpy's stub would let ``**arrays`` fill savez_compressed's allow_pickle
    arrays: dict[str, Any] = {"classes": truth.classes, "mask": truth.mask,
                                     "meta": np.array(json.dumps(truth.meta()))}
    if truth.values is not None:
        arrays["values"] = truth.values
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, **arrays)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide the field from its other users
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise InputError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


# -------------------------------------------------------------------- loading
def _read_npy(f: IO[bytes], where: str, max_elems: int) -> np.ndarray:
    """One .npy array from ``f``, its header checked before anything is allocated."""
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"{where}: not a readable .npy array ({exc})") from None
    n = math.prod(shape)
    if n > max_elems:
        raise InputError(f"{where}: its header claims shape {shape} ({n:,} entries), above the limit of "
                         f"{max_elems:,}")
    if dtype.hasobject:
        raise InputError(f"{where}: holds Python objects, which are never loaded")
    want = n * dtype.itemsize
    try:
        data = f.read(want)
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{where}: damaged ({exc})") from None
    if len(data) != want:
        raise InputError(f"{where}: truncated ({len(data)} of {want} data bytes)")
    return np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C").copy()


def _legacy(p: Path, arr: np.ndarray, n_classes: int | None) -> TruthFields:
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or 0 in arr.shape:
        raise InputError(f"{p}: expected fields of shape (count, rows, cols), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{p}: fields must hold integer classes, got dtype {arr.dtype}")
    if arr[0].size > MAX_PLOTS:
        raise InputError(f"{p}: {arr.shape[1]} x {arr.shape[2]} plots exceed the limit of {MAX_PLOTS:,} a field")
    lo, hi = int(arr.min()), int(arr.max())
    if n_classes is None:
        n_classes = max(2, hi + 1)
        if lo >= 0 and n_classes <= MAX_CLASSES:
            log.warning("%s stores no class count: taking K = %d (its largest class + 1, at least 2); pass the "
                        "class count (--classes) to be sure", p, n_classes)
    if lo < 0 or hi >= n_classes or n_classes > MAX_CLASSES:
        raise InputError(f"{p}: classes must lie in 0..{min(n_classes, MAX_CLASSES) - 1}, found {lo}..{hi}")
    return TruthFields(arr.astype(np.int8), np.ones(arr.shape, dtype=bool), n_classes,
                       ClassRule("unstated", (), n_classes), source=str(p), provenance={"legacy_npy": True})


def _from_npz(p: Path, n_classes: int | None) -> TruthFields:
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise InputError(f"{p}: not a readable .npz file ({exc})") from None
    with zf:
        members = {Path(n).stem: n for n in zf.namelist() if n.endswith(".npy")}
        missing = [n for n in ("classes", "mask", "meta") if n not in members]
        if missing:
            raise InputError(f"{p}: not a fieldscout truth file: no {', '.join(repr(m) for m in missing)} array "
                             f"(it holds: {', '.join(sorted(members)) or 'nothing'})")
        arrays = {}
        for name in _ARRAYS:
            if name not in members:
                continue
            try:
                with zf.open(members[name]) as f:
                    arrays[name] = _read_npy(f, f"{p}[{name}]", MAX_CELLS if name != "meta" else 1)
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError, RuntimeError) as exc:
                raise InputError(f"{p}: damaged .npz member {name!r} ({exc})") from None
    meta_arr = arrays["meta"]
    if meta_arr.dtype.kind != "U" or meta_arr.ndim != 0:
        raise InputError(f"{p}: 'meta' must be a JSON string, got {meta_arr.dtype} {meta_arr.shape}")
    try:
        meta = json.loads(str(meta_arr))
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: 'meta' is not valid JSON ({exc})") from None
    if not isinstance(meta, Mapping) or meta.get("format") != FORMAT:
        raise InputError(f"{p}: 'meta' does not name the {FORMAT!r} format")
    if meta.get("version") != _VERSION:
        raise InputError(f"{p}: {FORMAT} version {meta.get('version')!r}; this fieldscout reads version {_VERSION}")
    classes, mask = arrays["classes"], arrays["mask"]
    if classes.dtype != np.int8 or mask.dtype != np.bool_:
        raise InputError(f"{p}: 'classes' must be int8 and 'mask' bool, got {classes.dtype} and {mask.dtype}")
    if "values" in arrays and arrays["values"].dtype != np.float64:
        raise InputError(f"{p}: 'values' must be float64, got {arrays['values'].dtype}")
    try:
        stored = check_classes(meta.get("n_classes"), "the stored class count")
        record, provenance = meta.get("class_rule") or {}, meta.get("provenance") or {}
        for name, value in (("class_rule", record), ("provenance", provenance)):
            if not isinstance(value, Mapping):
                raise InputError(f"'meta' {name} must be a JSON object, got {type(value).__name__} {value!r}"[:200])
        rule = ClassRule.from_dict(record)
        truth = TruthFields(classes, mask, stored, rule, meta.get("plot_width_m"), meta.get("plot_length_m"),
                            str(meta.get("source", "")), arrays.get("values"), dict(provenance))
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None
    if n_classes is not None and n_classes != stored:
        how = "" if rule.kind == "unstated" else f" ({rule.describe()})"
        raise InputError(f"{p}: stored with K = {stored} classes{how}, not the {n_classes} asked for: pass "
                         f"--classes {stored}, or leave --classes out")
    return truth


def load_truth(path: str | Path, n_classes: int | None = None) -> TruthFields:
    """Read truth fields from a ``.npz`` written by :func:`save_truth`, or a legacy ``.npy``.

    Parameters
    ----------
    path : str or Path
    n_classes : int, optional
        The K the caller will use. For a ``.npz`` it must equal the stored K (``None``: take the
        stored one); for a legacy ``.npy`` it is K (``None``: the largest class + 1, with a
        warning).

    Returns
    -------
    TruthFields

    Raises
    ------
    InputError
        A missing, empty, damaged or oversized file (headers are checked before reading), a
        ``.npz`` of another layout, classes outside 0..K-1, or a K that differs from the stored one.
    """
    p = Path(path)
    if n_classes is not None:
        n_classes = check_classes(n_classes, "the class count")
    try:
        if p.is_dir():
            raise InputError(f"{p}: is a folder, not a truth file")
        with p.open("rb") as f:
            magic = f.read(6)
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except OSError as exc:
        raise InputError(f"{p}: unreadable ({exc.strerror or exc})") from None
    if not magic:
        raise InputError(f"{p}: empty file (0 bytes)")
    if magic.startswith(b"PK"):
        return _from_npz(p, n_classes)
    if magic == b"\x93NUMPY":
        with p.open("rb") as f:
            return _legacy(p, _read_npy(f, str(p), MAX_CELLS), n_classes)
    raise InputError(f"{p}: neither a .npz truth file nor a .npy array")


def truth_from_classes(classes: ArrayLike, n_classes: int, *, source: str = "") -> TruthFields:
    """Wrap a complete class array (no rule known) as :class:`TruthFields`, e.g. sampled fields."""
    c = np.asarray(classes)
    return TruthFields(c.astype(np.int8), np.ones(c.shape, dtype=bool), n_classes,
                       ClassRule("unstated", (), n_classes), source=source)
