"""Reading user files and writing outputs, with errors that name the file and the fault.

Outputs are never written through a symbolic link planted in an output folder (``O_NOFOLLOW``):
a mission folder may be shared, and a link could point anywhere the user can write.
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import IO, Any

import numpy as np

from .errors import InputError

__all__ = ["FolderLock", "array_fingerprint", "open_output", "read_text", "save_npy", "write_bytes", "write_text"]

#: Largest text file read as a table, journal or boundary (a guard against /dev/zero and such).
MAX_TEXT_BYTES = 512 * 1024 * 1024


def read_text(path: str | Path, what: str = "file", encoding: str = "utf-8", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of ``path``, or an :class:`InputError` naming it: missing, unreadable, not text,
    not a regular file, or larger than ``max_bytes``."""
    p = Path(path)
    try:
        if p.is_dir():
            raise InputError(f"{p}: is a folder, not a {what}")
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except FileNotFoundError:
        raise InputError(f"{p}: no such {what}") from None
    except OSError as exc:
        raise InputError(f"{p}: unreadable {what} ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise InputError(f"{p}: the {what} is larger than the {max_bytes // 2**20} MiB fieldscout reads")
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise InputError(f"{p}: the {what} is not {encoding} text ({exc.reason} at byte {exc.start})") from None


def open_output(path: str | Path, mode: str = "w", encoding: str | None = "utf-8") -> IO[Any]:
    """Open ``path`` for writing (``"w"``, ``"wb"``, ``"a"``, ``"ab"``) without following a symlink."""
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
    flags |= os.O_APPEND if mode.startswith("a") else os.O_TRUNC
    try:
        fd = os.open(p, flags, 0o644)
    except OSError as exc:
        if p.is_symlink():
            raise InputError(f"{p}: is a symbolic link; fieldscout does not write through links") from None
        raise InputError(f"{p}: cannot be written ({exc.strerror or exc})") from None
    if "b" in mode:
        return os.fdopen(fd, mode)
    return os.fdopen(fd, mode, encoding=encoding, newline="")


def write_text(path: str | Path, text: str) -> Path:
    with open_output(path, "w") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    with open_output(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def save_npy(path: str | Path, array: np.ndarray) -> Path:
    """``np.save`` without following a symlink at ``path``."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return write_bytes(path, buf.getvalue())


def array_fingerprint(array: np.ndarray) -> str:
    """A short SHA-256 of an array's shape and int64 contents: ties a journal to its field."""
    a = np.ascontiguousarray(np.asarray(array), dtype=np.int64)
    h = hashlib.sha256(repr(a.shape).encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


class FolderLock:
    """An exclusive lock on an output folder for as long as a command writes it.

    Two missions (or campaigns) writing one folder would interleave their journals; the second
    is refused at once with a clear message instead. The lock is an ``flock`` on a hidden file,
    released by the operating system if the process dies.
    """

    def __init__(self, folder: str | Path, what: str = "output folder"):
        self.folder = Path(folder)
        self.what = what
        self._fd: int | None = None
        self._created = False

    def __enter__(self) -> FolderLock:
        import fcntl

        if self.folder.exists() and not self.folder.is_dir():
            raise InputError(f"{self.folder} is a file, not a folder: give another --out")
        self._created = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / ".fieldscout.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise InputError(f"{self.folder}: cannot lock the {self.what} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise InputError(f"{self.folder}: another fieldscout command is writing this {self.what}") from None
        self._fd = fd
        return self

    @staticmethod
    def refuse_if_held(folder: str | Path, what: str = "output folder") -> None:
        """Raise the lock's own error now if another command holds ``folder``'s lock: before a
        check that would misread the other command's half-written files."""
        import fcntl

        path = Path(folder) / ".fieldscout.lock"
        try:
            fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
        except OSError:
            return  # no lock file: nobody holds it (or it cannot be checked; the lock itself will say)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise InputError(f"{Path(folder)}: another fieldscout command is writing this {what}") from None
        finally:
            os.close(fd)

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None
            # a command refused before it wrote anything leaves no folder it made behind
            if self._created and [p.name for p in self.folder.iterdir()] == [".fieldscout.lock"]:
                try:
                    (self.folder / ".fieldscout.lock").unlink()
                    self.folder.rmdir()
                except OSError:
                    pass  # someone else is using it now: theirs
