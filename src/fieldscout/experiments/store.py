"""The campaign's result store: one SQLite row per finished mission, written in one transaction
as the mission completes, so that a killed campaign loses nothing it had finished."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

__all__ = ["ResultStore"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS missions (
    strategy TEXT NOT NULL,
    model TEXT NOT NULL,
    field INTEGER NOT NULL,
    record TEXT NOT NULL,
    PRIMARY KEY (strategy, model, field)
);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


class ResultStore:
    """Missions done, keyed by (strategy, model, field)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, timeout=30)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.executescript(_SCHEMA)
        self._db.commit()

    def meta(self, key: str) -> Any:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def set_meta(self, key: str, value: Any) -> None:
        with self._db:
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, json.dumps(value)))

    def done(self) -> set[tuple[str, str, int]]:
        return {(s, m, int(f)) for s, m, f in self._db.execute("SELECT strategy, model, field FROM missions")}

    def put(self, record: dict[str, Any]) -> None:
        with self._db:
            self._db.execute(
                "INSERT OR REPLACE INTO missions VALUES (?, ?, ?, ?)",
                (record["strategy"], record["model"], int(record["field"]), json.dumps(record)),
            )

    def records(self) -> list[dict[str, Any]]:
        rows = self._db.execute("SELECT record FROM missions ORDER BY model, strategy, field")
        return [json.loads(r[0]) for (r,) in ((x,) for x in rows)]

    def close(self) -> None:
        self._db.close()
