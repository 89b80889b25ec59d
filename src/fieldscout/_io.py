"""Reading user files with errors that name the file and the fault."""

from __future__ import annotations

from pathlib import Path

from .errors import InputError

__all__ = ["read_text"]


def read_text(path: str | Path, what: str = "file", encoding: str = "utf-8") -> str:
    """The text of ``path``, or an :class:`InputError` naming it: missing, unreadable, not text."""
    p = Path(path)
    try:
        return p.read_text(encoding=encoding)
    except FileNotFoundError:
        raise InputError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: unreadable {what} ({exc})") from None
