"""Atomic file writing: a temporary file in the target's folder, then a rename, so a reader never sees a
half-written file and a failure leaves the old file (if any) untouched."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO


def check_writable(path: str | Path) -> Path:
    """`path` as a Path whose folder exists and is writable: a `ValueError` naming it otherwise, so a command
    can check its output before doing any work."""
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"cannot write {path}: folder {path.parent} does not exist")
    if path.is_dir():
        raise ValueError(f"cannot write {path}: it is a folder")
    if not os.access(path.parent, os.W_OK):
        raise ValueError(f"cannot write {path}: folder {path.parent} is not writable")
    try:  # os.access says yes to root everywhere: a real probe also catches /proc, read-only mounts, quotas
        handle, probe = tempfile.mkstemp(prefix=".rilnav-probe-", dir=path.parent)
        os.close(handle)
        os.unlink(probe)
    except OSError as error:
        raise ValueError(f"cannot write {path}: folder {path.parent} is not writable ({error.strerror})") from None
    return path


def make_folder(path: str | Path, option: str = "--out") -> Path:
    """Create the output folder `path` (and its parents) for the command line option `option`; a file in its
    place, or a folder that cannot be made, is a `ValueError` naming the option."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option} {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"{option} {path}: cannot create the folder ({error.strerror})") from None
    return path


def _default_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextmanager
def atomic_write(path: str | Path) -> Iterator[BinaryIO]:
    """Yield a binary file; on success it replaces `path` (with the usual permissions), on error it is removed."""
    path = Path(path)
    try:
        handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as error:
        raise OSError(error.errno, f"cannot write {path}: {error.strerror or error}") from None
    try:
        with os.fdopen(handle, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, _default_mode())
        os.replace(temporary, path)
    except OSError as error:  # e.g. a full disk: the old file stays, the temporary goes
        Path(temporary).unlink(missing_ok=True)
        raise OSError(error.errno, f"cannot write {path}: {error.strerror or error}") from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
