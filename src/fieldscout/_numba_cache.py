"""Where numba keeps its compiled kernels, so that a read-only install still runs.

fieldscout's kernels are compiled with ``cache=True``. numba writes that cache next to the
source, or else in the user's cache folder; when neither is writable (a package installed
read-only for a service account with no writable home, a read-only container image) numba refuses
to decorate the kernels, and even ``fieldscout --help`` would fail. Before numba is imported we
check, and point ``NUMBA_CACHE_DIR`` at a private temporary folder when nothing else can be
written. A cache folder the user chose is always respected.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

__all__ = ["choose_cache_dir", "configure_numba_cache"]


def _writable(path: Path) -> bool:
    """``path`` (or, if it does not exist yet, its nearest existing parent) can be written."""
    p = path
    while not p.exists():
        if p.parent == p:
            return False
        p = p.parent
    return os.access(p, os.W_OK | os.X_OK)


def _user_cache(environ: Mapping[str, str]) -> Path:
    base = environ.get("XDG_CACHE_HOME") or os.path.join(environ.get("HOME", "~"), ".cache")
    return Path(os.path.expanduser(base)) / "numba"


def choose_cache_dir(package_dir: Path, environ: Mapping[str, str],
                     writable: Callable[[Path], bool] = _writable) -> str | None:
    """The ``NUMBA_CACHE_DIR`` to set, or ``None`` when numba's own choice will work."""
    if environ.get("NUMBA_CACHE_DIR"):
        return None
    if writable(package_dir) or writable(_user_cache(environ)):
        return None
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return str(Path(tempfile.gettempdir()) / f"fieldscout-numba-{uid}")


def configure_numba_cache() -> None:
    """Set ``NUMBA_CACHE_DIR`` if needed (call before numba is imported)."""
    chosen = choose_cache_dir(Path(__file__).parent, os.environ)
    if chosen is not None:
        os.environ["NUMBA_CACHE_DIR"] = chosen
        try:
            os.makedirs(chosen, mode=0o700, exist_ok=True)
        except OSError:
            pass
        import sys

        if "numba" in sys.modules:  # imported before us: make numba read the setting again
            from numba.core import config

            config.reload_config()
