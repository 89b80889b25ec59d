"""Reading survey tables as published: any common delimiter, quoted names, R row names, NA.

Everything here works on text and names the file and line of any fault; turning columns into
numbers and grids happens in :mod:`fieldscout.fields.importing`.
"""

from __future__ import annotations

import csv
import logging
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

__all__ = ["DELIMITERS", "MAX_TABLE_BYTES", "NA_TOKENS", "Table", "parse_delimiter", "read_table"]

log = logging.getLogger(__name__)

#: Largest table file read (128 MiB: a 4-million-plot table of row, column and count fits
#: several times over); reading stops there, so an endless stream such as /dev/zero cannot hang.
MAX_TABLE_BYTES = 128 * 2**20
#: Entries that mean "not surveyed" (R's NA, SAS's ".", GenStat's "*", empty cells...).
NA_TOKENS = frozenset({"", "NA", "N/A", "n/a", "na", "NaN", "nan", ".", "*"})
#: Delimiter names accepted by ``--delimiter`` (a single other character is taken as itself).
DELIMITERS = {"comma": ",", ",": ",", "semicolon": ";", ";": ";", "tab": "\t", "\\t": "\t", "\t": "\t",
              "pipe": "|", "|": "|", "whitespace": "whitespace", "space": "whitespace", " ": "whitespace"}
# sniffing tries these in order; whitespace last, since a tab or comma table splits on it too
_SNIFF_ORDER = ("\t", ";", ",", "|", "whitespace")
_SNIFF_LINES = 50
_CHUNK = 2**20
# a double-quoted token (with \" escapes, as R's write.table writes them) or a run of non-space
_WS_TOKEN = re.compile(r'"((?:[^"\\]|\\.)*)"|(\S+)')


def parse_delimiter(text: str | None) -> str | None:
    """The delimiter named by ``text`` (``None``: sniff); an :class:`InputError` for a bad name."""
    if text is None or text == "auto":
        return None
    if text in DELIMITERS:
        return DELIMITERS[text]
    if len(text) == 1 and text not in "\"'\r\n":
        return text
    raise InputError(f"unknown delimiter {text!r}: give one character, or one of auto, comma, semicolon, tab, "
                     "pipe, whitespace")


def _read_capped(p: Path) -> str:
    """The text of ``p``, refusing binary data and files over :data:`MAX_TABLE_BYTES` as it reads."""
    chunks: list[bytes] = []
    size = 0
    try:
        with p.open("rb") as f:
            while chunk := f.read(_CHUNK):
                if b"\0" in chunk:
                    raise InputError(f"{p}: not a text table (it holds NUL bytes)")
                size += len(chunk)
                if size > MAX_TABLE_BYTES:
                    raise InputError(f"{p}: larger than the {MAX_TABLE_BYTES // 2**20} MiB limit for tables")
                chunks.append(chunk)
    except FileNotFoundError:
        raise InputError(f"{p}: no such table") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a folder, not a table") from None
    except OSError as exc:
        raise InputError(f"{p}: unreadable table ({exc.strerror or exc})") from None
    data = b"".join(chunks)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        # spreadsheets on Windows save CSV in cp1252; latin-1 decodes anything, keeping the digits
        log.info("%s is not UTF-8; read as Latin-1", p)
        return data.decode("latin-1")


def _split_whitespace(line: str) -> list[str]:
    if '"' not in line:
        return line.split()
    return [re.sub(r"\\(.)", r"\1", m.group(1)) if m.group(1) is not None else m.group(2)
            for m in _WS_TOKEN.finditer(line)]


def _split(lines: list[str], delimiter: str) -> Iterable[list[str]]:
    if delimiter == "whitespace":
        return (_split_whitespace(line) for line in lines)
    return csv.reader(lines, delimiter=delimiter, skipinitialspace=True)


def _entry_counts(lines: list[str], delimiter: str) -> list[int]:
    """Entries per line with this delimiter ([0] where it splits no table)."""
    try:
        return [len(f) for f in _split(lines, delimiter)]
    except csv.Error:  # e.g. an entry beyond the csv module's field limit: no table with this delimiter
        return [0]


def _sniff(p: Path, lines: list[str]) -> tuple[str, bool]:
    """(delimiter, R row names) that split the first lines into a consistent table."""
    head = lines[:_SNIFF_LINES]
    counts = {d: _entry_counts(head, d) for d in _SNIFF_ORDER}
    shapes = {d: (c[0], set(c[1:])) for d, c in counts.items()}
    for d in _SNIFF_ORDER:  # header and rows agree
        h, rows = shapes[d]
        if h >= 2 and rows <= {h}:
            return d, False
    for d in _SNIFF_ORDER:  # R's write.table: a row-name column without a header entry
        h, rows = shapes[d]
        if h >= 2 and rows == {h + 1}:
            return d, True
    # one bad line among good ones: take the delimiter most lines agree on, so that the reader
    # names that line (a delimiter problem it is not)
    agree = {d: sum(n == c[0] for n in c[1:]) if c[0] >= 2 else -1 for d, c in counts.items()}
    best = max(_SNIFF_ORDER, key=lambda d: agree[d])
    if agree[best] > 0.5 * (len(head) - 1):
        return best, False
    comment = " (line 1 starts with '#': remove comment lines first)" if lines[0].lstrip().startswith("#") else ""
    raise InputError(f"{p}: cannot tell the delimiter (tried tab, semicolon, comma, pipe and whitespace on the "
                     f"first lines){comment}: give --delimiter")


@dataclass(frozen=True)
class Table:
    """A survey table as text: ``names`` (header) and one list of stripped entries per data row.

    ``lines[i]`` is the 1-based line number of data row ``i`` in the file, for messages.
    """

    path: Path
    names: tuple[str, ...]
    rows: list[list[str]]
    lines: list[int]
    delimiter: str
    row_names: bool

    def index(self, name: str, option: str = "column") -> int:
        """Position of column ``name``, or an :class:`InputError` listing the columns."""
        hits = [i for i, n in enumerate(self.names) if n == name]
        if len(hits) > 1:
            raise InputError(f"{self.path}: column {name!r} appears {len(hits)} times in the header")
        if not hits:
            raise InputError(f"{self.path}: no {option} {name!r} (columns: {', '.join(self.names) or 'none'})")
        return hits[0]

    def column(self, name: str, option: str = "column") -> NDArray[np.str_]:
        """The entries of column ``name``, one per data row."""
        i = self.index(name, option)
        return np.array([r[i] for r in self.rows], dtype=str)

    def select(self, keep: NDArray[np.bool_]) -> Table:
        """The table with only the data rows where ``keep`` is True."""
        idx = np.flatnonzero(keep)
        return Table(self.path, self.names, [self.rows[i] for i in idx], [self.lines[i] for i in idx],
                     self.delimiter, self.row_names)


def read_table(path: str | Path, delimiter: str | None = None) -> Table:
    """Read a survey table with a header line.

    Parameters
    ----------
    path : str or Path
        The table: at most :data:`MAX_TABLE_BYTES`, UTF-8 (or Latin-1) text.
    delimiter : str, optional
        ``","``, ``";"``, ``"\\t"``, ``"|"``, ``"whitespace"`` (runs of spaces or tabs, with
        double-quoted names) or any other single character; ``None`` sniffs it from the first
        lines, and recognises R's ``write.table`` output, whose rows carry one more entry (the
        row name) than the header: that column is dropped.

    Raises
    ------
    InputError
        A missing, binary, too large or empty file; an undecidable delimiter; a row with the
        wrong number of entries.
    """
    p = Path(path)
    text = _read_capped(p)
    numbered = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not numbered:
        raise InputError(f"{p}: the table is empty")
    lines = [line for _, line in numbered]
    if delimiter is None:
        delimiter, row_names = _sniff(p, lines)
        log.info("%s: delimiter %r%s", p, delimiter, " with R row names" if row_names else "")
    else:
        counts = _entry_counts(lines[:_SNIFF_LINES], delimiter)
        row_names = len(lines) > 1 and set(counts[1:]) == {counts[0] + 1}
    split = iter(_split(lines, delimiter))
    try:
        names = tuple(n.strip() for n in next(split))
        width = len(names) + row_names
        records: list[list[str]] = []
        for (n, _), fields in zip(numbered[1:], split, strict=True):
            if len(fields) != width:
                raise InputError(f"{p}: line {n} has {len(fields)} entries, the header {len(names)}"
                                 f"{' (+1 row name)' if row_names else ''}")
            records.append([f.strip() for f in fields[row_names:]])
    except InputError:
        raise
    except csv.Error as exc:
        raise InputError(f"{p}: not a readable table ({exc})") from None
    except ValueError:  # zip: csv joined lines, so a quoted entry ran over a line end
        raise InputError(f"{p}: a quoted entry runs over several lines (an unclosed quote?)") from None
    if len(names) < 2:
        raise InputError(f"{p}: the header has {len(names)} column; a survey table needs at least a position "
                         "and a value (give --delimiter?)")
    if not records:
        raise InputError(f"{p}: the table has no data rows")
    return Table(p, names, records, [n for n, _ in numbered[1:]], delimiter, row_names)
