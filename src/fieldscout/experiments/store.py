"""The campaign's result store: one SQLite row per finished mission, written in one transaction
as the mission completes, so that a killed campaign loses nothing it had finished.

A mission is keyed by :data:`KEY`: ``(strategy, model, field_set, field, launch, budget)``, the
strategy as its canonical spec (``"lattice(rule=densest-whole)"``).
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from ..errors import InputError

__all__ = ["KEY", "ResultStore", "record_key"]

#: The record fields that identify a mission.
KEY = ("strategy", "model", "field_set", "field", "launch", "budget")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS missions (
    strategy TEXT NOT NULL,
    model TEXT NOT NULL,
    field_set TEXT NOT NULL,
    field INTEGER NOT NULL,
    launch INTEGER NOT NULL,
    budget REAL NOT NULL,
    record TEXT NOT NULL,
    PRIMARY KEY (strategy, model, field_set, field, launch, budget)
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def record_key(record: dict[str, Any]) -> tuple[str, str, str, int, int, float]:
    """The :data:`KEY` of a record, typed as the store returns it."""
    return (str(record["strategy"]), str(record["model"]), str(record["field_set"]), int(record["field"]),
            int(record["launch"]), float(record["budget"]))


class ResultStore:
    """Missions done, keyed by :data:`KEY`.

    Raises
    ------
    InputError
        The file is not an SQLite database, or holds the store of an earlier fieldscout (keyed
        by strategy, model and field only).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, timeout=30)
        except sqlite3.Error as exc:  # a folder of that name, no permission, a full disk
            raise InputError(f"{self.path}: cannot open the campaign store ({exc})") from None
        try:
            cols = {row[1] for row in self._db.execute("PRAGMA table_info(missions)")}
            if cols and not {"field_set", "launch", "budget"} <= cols:
                raise InputError(f"{self.path}: a campaign store of an earlier fieldscout (no launches or budgets); "
                                 "use another --out")
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.executescript(_SCHEMA)
            self._db.commit()
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise InputError(f"{self.path}: not a campaign store ({exc})") from None
        except InputError:
            self._db.close()
            raise

    def meta(self, key: str) -> Any:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def set_meta(self, key: str, value: Any) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def done(self) -> set[tuple[str, str, str, int, int, float]]:
        """Keys of the missions stored."""
        rows = self._db.execute("SELECT strategy, model, field_set, field, launch, budget FROM missions")
        return {(s, m, fs, int(f), int(la), float(b)) for s, m, fs, f, la, b in rows}

    def put(self, record: dict[str, Any]) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO missions VALUES (?, ?, ?, ?, ?, ?, ?)",
                             (*record_key(record), json.dumps(record)))

    def records(self) -> list[dict[str, Any]]:
        """Every record, in key order (model, field set, field, launch, budget, strategy)."""
        rows = self._db.execute(
            "SELECT record FROM missions ORDER BY model, field_set, field, launch, budget, strategy")
        return [json.loads(r) for (r,) in rows]

    def close(self) -> None:
        self._db.close()
