"""Reading `.npz` files from untrusted sources: no pickle, no allocation larger than the file says, and any
corruption reported as one `NpzError` instead of whatever the zip, zlib or NumPy layer happens to raise."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np


class NpzError(ValueError):
    """An `.npz` file that cannot be read safely; the message names the file and the problem."""


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
        else:
            raise NpzError(f"unsupported .npy version {version}")
        if dtype.hasobject:
            raise NpzError("it holds Python objects, which would need unpickling (refused)")
        data_bytes = math.prod(shape) * dtype.itemsize
        if member.tell() + data_bytes != info.file_size:
            raise NpzError(f"its header claims shape {shape} of {dtype}, which does not match its size")
    with archive.open(info) as member:  # read again from the start; the zip layer checks the CRC at the end
        return np.lib.format.read_array(member, allow_pickle=False)


def read_npz(path: str | Path, what: str = "data") -> dict[str, np.ndarray]:
    """All arrays of the `.npz` at `path`; raises `NpzError` (naming `what` the file should be) on any problem."""
    path = Path(path)
    if path.is_dir():
        raise NpzError(f"{what} file {path} is a folder, not a file")
    if not path.is_file():
        raise NpzError(f"{what} file {path} does not exist")
    if not zipfile.is_zipfile(path):
        raise NpzError(f"{path} is not a readable {what} file (not an .npz archive; truncated?)")
    try:
        with zipfile.ZipFile(path) as archive:
            arrays = {}
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    raise NpzError(f"unexpected member {info.filename!r}")
                try:
                    arrays[info.filename[:-4]] = _read_member(archive, info)
                except NpzError as error:
                    raise NpzError(f"member {info.filename!r}: {error}") from None
            return arrays
    except NpzError as error:
        raise NpzError(f"{path} is not a readable {what} file: {error}") from None
    except Exception as error:  # zip, zlib, tokenizer, memory: a hostile or corrupt file must not crash us
        raise NpzError(f"{path} is not a readable {what} file (truncated or corrupt?): "
                       f"{type(error).__name__}: {error}") from None
