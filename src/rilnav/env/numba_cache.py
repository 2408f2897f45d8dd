"""Where Numba keeps rilnav's compiled kernels (`@njit(cache=True)`; measured in docs/BENCHMARKS.md, "Startup").

Numba writes them next to the sources (`__pycache__`) or, where that folder is read-only (a package installed
by root), in the user's cache folder (~/.cache/numba). Where neither can be written (a container that runs as
a user whose home is read-only), Numba refuses to import a module with a cached kernel ("cannot cache function
...: no locator available"). `ensure_cache_dir` then points NUMBA_CACHE_DIR at a private folder in the
temporary directory, so rilnav imports, and compiles its kernels once rather than in every process.

It runs when `rilnav.env` is imported, before any kernel module, and imports Numba only in that last case."""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent.parent
KERNEL_FOLDERS = ("env", "expert")  # the subpackages of rilnav with `cache=True` kernels


def writable(folder: str | Path) -> bool:
    """Numba's own test of a cache folder: it can be made, and a file created in it."""
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def numba_user_cache_dir() -> str:
    """The folder Numba falls back to when the sources' folder is read-only (`numba.misc.appdirs`'
    `user_cache_dir("numba")`), found without importing Numba except on Windows."""
    if sys.platform == "win32":
        from numba.misc.appdirs import user_cache_dir

        return user_cache_dir("numba", appauthor=False)
    if sys.platform == "darwin":
        return os.path.expanduser("~/Library/Caches/numba")
    return os.path.join(os.getenv("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "numba")


def _private_temp_dir() -> str:
    """A folder in the temporary directory that only this user can write (the cache holds pickles): the same
    one for every process of this user where possible, else a new one."""
    if hasattr(os, "getuid"):
        path = os.path.join(tempfile.gettempdir(), f"rilnav-numba-cache-{os.getuid()}")
        try:
            os.mkdir(path, 0o700)
        except FileExistsError:
            pass
        except OSError:
            return tempfile.mkdtemp(prefix="rilnav-numba-cache-")
        info = os.lstat(path)
        if stat.S_ISDIR(info.st_mode) and info.st_uid == os.getuid() and not info.st_mode & 0o022:
            return path
    return tempfile.mkdtemp(prefix="rilnav-numba-cache-")


def ensure_cache_dir(package_dir: str | Path = PACKAGE_DIR, user_dir: str | None = None) -> str | None:
    """Set NUMBA_CACHE_DIR to a private temporary folder when Numba could write the kernels neither next to
    rilnav's sources nor in `user_dir` (default: Numba's user cache folder); returns that folder, or None
    when nothing had to change (NUMBA_CACHE_DIR already set, or one of Numba's own folders writable)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    if all(writable(os.path.join(package_dir, folder, "__pycache__")) for folder in KERNEL_FOLDERS):
        return None
    if writable(user_dir if user_dir is not None else numba_user_cache_dir()):
        return None
    path = _private_temp_dir()
    os.environ["NUMBA_CACHE_DIR"] = path  # for this process's Numba (below) and the processes it spawns
    import numba.core.config

    numba.core.config.CACHE_DIR = path
    return path
