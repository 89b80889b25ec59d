"""The mission journal: an append-only JSON-lines file, flushed and synced line by line.

The first line is the mission's header: its configuration and the fingerprints of the field it
flies (the truth, when simulated) and of the prior, so that a journal is never replayed against
another field. Each further line is a plan (with the prior's parameters when the mission learns)
or an observation. A crash can only cut the last line short; :func:`read_journal` drops such a
line and a resumed :class:`Journal` cuts it off the file before appending again.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._io import open_output, read_text
from ..errors import InputError, JournalMismatchError
from .observers import ObservationEvent, PlanEvent, PriorEvent

__all__ = ["JOURNAL_VERSION", "Journal", "JournalContents", "JournalWriter", "ReplayedPlansCheck", "read_journal",
           "refuse_existing_journal"]

JOURNAL_VERSION = 2


class Journal:
    """Append records to ``path``; each :meth:`append` is on disk when it returns."""

    def __init__(self, path: str | Path, header: dict[str, Any] | None = None, *, resume: bool = False,
                 overwrite: bool = False):
        """``overwrite``: start a new journal even where a file is (see :func:`refuse_existing_journal`)."""
        self.path = Path(path)
        if not resume and not overwrite:
            refuse_existing_journal(self.path)
        if resume:
            _truncate_partial_line(self.path)
            self._fh = open_output(self.path, "a")
        else:
            if header is None:
                raise InputError("a new journal needs a header")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open_output(self.path, "w")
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


def refuse_existing_journal(path: str | Path) -> None:
    """A new journal does not replace a file that is already there: it may hold a flight's photos."""
    p = Path(path)
    if p.exists() and (not p.is_file() or p.stat().st_size):
        raise InputError(f"{p} exists already (a journal holds a flight's photos): resume it, write another, "
                         "or pass overwrite_journal=True to start it over")


def _truncate_partial_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)


@dataclass
class JournalContents:
    """A journal read back: its header, its plan records and its observation records."""

    header: dict[str, Any]
    observations: list[dict[str, Any]] = field(default_factory=list)
    plans: list[dict[str, Any]] = field(default_factory=list)
    priors: list[dict[str, Any]] = field(default_factory=list)


def read_journal(path: str | Path) -> JournalContents:
    """Read a journal; a truncated last line is ignored, anything else malformed is an error."""
    p = Path(path)
    text = read_text(p, "journal")
    # a last line without its newline was cut by a crash: it is ignored here and cut off by
    # Journal(resume=True), and that observation is made again
    complete = text.split("\n")[:-1]
    records = []
    for number, line in enumerate(complete, start=1):
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, RecursionError, ValueError):
            raise InputError(f"{p}: line {number} is not valid JSON; the journal is corrupt") from None
        if not isinstance(rec, dict):
            raise InputError(f"{p}: line {number} is not a journal record")
        records.append(rec)
    if not records or records[0].get("type") != "header":
        raise InputError(f"{p}: the journal has no header line")
    header = records[0]
    if header.get("version") != JOURNAL_VERSION:
        raise InputError(f"{p}: journal version {header.get('version')!r}, expected {JOURNAL_VERSION}")
    if not isinstance(header.get("mission"), dict):
        raise InputError(f"{p}: the journal header has no mission configuration")
    out = JournalContents(header)
    for number, r in enumerate(records[1:], start=2):
        kind = r.get("type")
        if kind == "observation":
            i = len(out.observations)
            ok = (r.get("step") == i and _is_int(r.get("plot")) and _is_int(r.get("observed"))
                  and _is_number(r.get("distance_m")) and _is_number(r.get("energy_j")))
            if not ok:
                step = r.get("step")
                if not isinstance(step, int) or isinstance(step, bool) or step == i:
                    why = "a field is missing or not a number"
                elif step < i:
                    why = f"it repeats step {step}"
                else:
                    why = f"it is step {step}, not {i} (a record is missing before it)"
                raise InputError(f"{p}: line {number}: observation record {i} is malformed: {why}")
            out.observations.append(r)
        elif kind == "plan":
            if not _is_int(r.get("step")) or not isinstance(r.get("plots"), list):
                raise InputError(f"{p}: line {number}: plan record is malformed")
            out.plans.append(r)
        elif kind == "prior":
            if not _is_int(r.get("step")) or not isinstance(r.get("prior"), dict):
                raise InputError(f"{p}: line {number}: prior record is malformed")
            out.priors.append(r)
        else:
            raise InputError(f"{p}: line {number}: unknown record type {kind!r}")
    return out


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and v == v


class JournalWriter:
    """A mission observer that journals each plan and observation as it happens.

    On resume it is given what the journal already holds, and does not write the replayed
    events again (:class:`ReplayedPlansCheck` checks them).
    """

    def __init__(self, journal: Journal, replayed: JournalContents | None = None):
        self.journal = journal
        self.skip_observations = len(replayed.observations) if replayed else 0
        self.skip_plans = len(replayed.plans) if replayed else 0
        # a final prior is learned again when the mission goes on: only mid-flight ones are skipped
        self.skip_priors = len([r for r in replayed.priors if not r.get("final")]) if replayed else 0
        self._priors = 0

    def on_plan(self, e: PlanEvent) -> None:
        if e.index < self.skip_plans:
            return
        self.journal.append({"type": "plan", "index": e.index, "step": e.step, "plots": list(e.plots),
                             "prior": e.prior})

    def on_observation(self, e: ObservationEvent) -> None:
        if e.step < self.skip_observations:
            return
        self.journal.append({"type": "observation", "step": e.step, "plot": e.plot, "observed": e.observed,
                             "expected": e.expected, "distance_m": e.distance_m, "energy_j": e.energy_j})

    def on_prior(self, e: PriorEvent) -> None:
        if not e.final:
            self._priors += 1
            if self._priors <= self.skip_priors:
                return
        self.journal.append({"type": "prior", "step": e.step, "final": e.final, "prior": e.prior})

    def close(self) -> None:
        self.journal.close()


class ReplayedPlansCheck:
    """A mission observer that compares each re-made plan with the journaled one: a resumed
    mission must plan after the same photos with exactly the same (re-learned) prior."""

    def __init__(self, plans: list[dict[str, Any]], priors: list[dict[str, Any]] | None = None):
        self.plans = plans
        self.priors = [r for r in (priors or []) if not r.get("final")]
        self._n_priors = 0

    def on_prior(self, e: PriorEvent) -> None:
        if e.final:
            return
        i = self._n_priors
        self._n_priors += 1
        if i < len(self.priors) and (self.priors[i].get("step") != e.step or self.priors[i].get("prior") != e.prior):
            raise JournalMismatchError(
                f"the journal re-estimated the prior after {self.priors[i].get('step')} photos as "
                f"{self.priors[i].get('prior')}; this mission after {e.step} as {e.prior}: "
                "it is not the journal of this mission")

    def on_plan(self, e: PlanEvent) -> None:
        if e.index >= len(self.plans):
            return
        old = self.plans[e.index]
        if old.get("step") != e.step or old.get("prior") != e.prior:
            raise JournalMismatchError(
                f"plan {e.index} of the journal was made after {old.get('step')} photos with prior "
                f"{old.get('prior')}; this mission plans after {e.step} with {e.prior}: "
                "it is not the journal of this mission")
