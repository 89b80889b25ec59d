"""The mission journal: an append-only JSON-lines file, flushed and synced line by line.

The first line is the mission's header (its configuration), each further line one
observation. A crash can only cut the last line short; :func:`read_journal` drops such a line
and :meth:`Journal.open_for_resume` cuts it off the file before appending again.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from .._io import read_text
from ..errors import InputError

__all__ = ["Journal", "read_journal"]

JOURNAL_VERSION = 1


class Journal:
    """Append records to ``path``; each :meth:`append` is on disk when it returns."""

    def __init__(self, path: str | Path, header: dict[str, Any] | None = None, *, resume: bool = False):
        self.path = Path(path)
        if resume:
            _truncate_partial_line(self.path)
            self._fh = open(self.path, "a", encoding="utf-8")
        else:
            if header is None:
                raise InputError("a new journal needs a header")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "w", encoding="utf-8")
            self.append({"type": "header", "version": JOURNAL_VERSION, **header})

    def append(self, record: dict[str, Any]) -> None:
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _truncate_partial_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)


def read_journal(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(header, observation records)`` of a journal; a truncated last line is ignored."""
    p = Path(path)
    text = read_text(p, "journal")
    # a last line without its newline was cut by a crash: it is ignored here and cut off by
    # Journal(resume=True), and that observation is made again
    complete = text.split("\n")[:-1]
    records = []
    for number, line in enumerate(complete, start=1):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            raise InputError(f"{p}: line {number} is not valid JSON; the journal is corrupt") from None
    if not records or records[0].get("type") != "header":
        raise InputError(f"{p}: the journal has no header line")
    header = records[0]
    if header.get("version") != JOURNAL_VERSION:
        raise InputError(f"{p}: journal version {header.get('version')!r}, expected {JOURNAL_VERSION}")
    obs = [r for r in records[1:] if r.get("type") == "observation"]
    for i, r in enumerate(obs):
        if r.get("step") != i or not isinstance(r.get("plot"), int) or not isinstance(r.get("observed"), int):
            raise InputError(f"{p}: observation record {i} is malformed")
    return header, obs
