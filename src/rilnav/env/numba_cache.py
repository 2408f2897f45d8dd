"""Where Numba keeps rilnav's compiled kernels (`@njit(cache=True)`; measured in docs/BENCHMARKS.md, "Startup").

Numba's own cache checks only the file that holds a kernel: a kernel of `env/core.py` that inlines a helper of
`env/counter_rng.py` stays cached after the helper changes, and an updated editable install would run the old
kernel. So rilnav keys the cache folder itself on a hash of every source file of its kernel folders and of
Numba's version (`kernel_key`): `ensure_cache_dir` points NUMBA_CACHE_DIR at `rilnav-<key>` inside Numba's user
cache folder (~/.cache/numba), or, where that cannot be written (a container whose home is read-only, where Numba
would refuse to import a module with a cached kernel: "no locator available"), inside a private folder of the
temporary directory. Any change to a kernel source, or another Numba, gets a fresh folder: stale kernels are never
loaded. A NUMBA_CACHE_DIR the user set is kept as it is.

It runs when `rilnav.env` is imported, before any kernel module, and does not import Numba."""

from __future__ import annotations

import hashlib
import os
import stat
import sys
import tempfile
from importlib import metadata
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
        from numba.misc.appdirs import user_cache_dir  # lazy: only on Windows, where it is needed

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


def kernel_sources(package_dir: str | Path = PACKAGE_DIR) -> list[Path]:
    """Every Python source of the kernel folders (helpers without `cache=True` are inlined into kernels too)."""
    return sorted(path for folder in KERNEL_FOLDERS for path in (Path(package_dir) / folder).glob("*.py"))


def kernel_key(package_dir: str | Path = PACKAGE_DIR) -> str:
    """A hash of the kernel sources (their names and bytes) and of Numba's version: what the compiled kernels
    depend on."""
    digest = hashlib.sha256()
    try:
        digest.update(metadata.version("numba").encode())
    except metadata.PackageNotFoundError:
        digest.update(b"numba ?")
    for path in kernel_sources(package_dir):
        digest.update(str(path.relative_to(package_dir)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def ensure_cache_dir(package_dir: str | Path = PACKAGE_DIR, user_dir: str | None = None) -> str | None:
    """Point NUMBA_CACHE_DIR at `rilnav-<kernel_key>` in `user_dir` (default: Numba's user cache folder), or in a
    private temporary folder where that cannot be written; returns that folder, or None when NUMBA_CACHE_DIR was
    set already (by the user, or by this process's parent with the same sources)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    base = user_dir if user_dir is not None else numba_user_cache_dir()
    path = os.path.join(base, f"rilnav-{kernel_key(package_dir)}")
    if not writable(path):
        path = os.path.join(_private_temp_dir(), f"rilnav-{kernel_key(package_dir)}")
        os.makedirs(path, mode=0o700, exist_ok=True)
    os.environ["NUMBA_CACHE_DIR"] = path  # for this process's Numba and the processes it spawns
    numba_config = sys.modules.get("numba.core.config")
    if numba_config is not None:  # Numba came first (read its settings already): tell it too
        numba_config.CACHE_DIR = path
    return path
