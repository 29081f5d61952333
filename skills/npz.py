"""Reading `.npz` files that may be damaged or hostile (demonstration sets, pbdlib's data): never a
pickle, every member's size checked against the file before it is allocated, every failure a
`SkillFileError` that names the file and the key.

    with NpzReader(path, "a tpgp demonstration set") as data:
        if "n_demos" in data.files:
            n = data.whole("n_demos")
"""

from __future__ import annotations

import math
import os
import struct
import zipfile
import zlib

import numpy as np

from .checks import describe
from .errors import SkillFileError

#: the largest array a member may hold (bytes); a demonstration set is a few megabytes
MAX_ARRAY_BYTES = 1 << 30
# what a damaged zip member or .npy header raises while it is read
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, NotImplementedError, RuntimeError,
                struct.error, KeyError, SyntaxError, MemoryError, OverflowError)


def file_path(path, what: str) -> str:
    """`path` as text, or a SkillFileError if it is not a path (or it names no file)."""
    try:
        text = os.fspath(path)
    except TypeError:
        raise SkillFileError(f"{what}: {describe(path)} is not a file path; pass the path of a file") from None
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if "\0" in text:
        raise SkillFileError(f"{what} path {text!r} contains a NUL character; pass the path of a file")
    return text


class NpzReader:
    """The arrays of a `.npz` file, read one at a time: ``files`` (the keys) and ``reader[key]``."""

    def __init__(self, path, what: str):
        self.path, self.what = file_path(path, what), what
        try:
            self._zip = zipfile.ZipFile(self.path)
            infos = self._zip.infolist()
        except _READ_ERRORS as e:
            raise SkillFileError(f"{self.path} could not be read as {what} (not a .npz zip archive: {_reason(e)}); "
                                 "pass a file written by numpy.savez") from None
        self._members = {i.filename[:-4]: i for i in infos if i.filename.endswith(".npy")}
        self.files = set(self._members)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self._zip.close()

    def __getitem__(self, key: str) -> np.ndarray:
        info = self._members[key]
        try:
            with self._zip.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                else:
                    raise ValueError(f".npy format version {version[0]}.{version[1]} is not read here")
            if dtype.hasobject:
                raise SkillFileError(f"{self.path}: '{key}' holds Python objects, which only a pickle can restore; "
                                     f"tpgp reads numbers and text and never unpickles a file. Write {self.what} "
                                     "with numeric arrays")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes > min(info.file_size, MAX_ARRAY_BYTES):
                raise SkillFileError(f"{self.path}: '{key}' claims shape {shape} of {dtype} ({nbytes} bytes) but the "
                                     f"file holds {info.file_size} bytes for it; the file is truncated or damaged")
            with self._zip.open(info) as f:
                return np.lib.format.read_array(f, allow_pickle=False)
        except SkillFileError:
            raise
        except _READ_ERRORS as e:
            raise SkillFileError(f"{self.path}: '{key}' could not be read ({_reason(e)}); the file is damaged: "
                                 f"write {self.what} again") from None

    # -- typed reads of the members a schema names
    def whole(self, key: str) -> int:
        """Member `key` as one whole number."""
        arr = self[key]
        if arr.size != 1 or arr.ndim > 1 or arr.dtype.kind not in "iu":
            raise SkillFileError(f"{self.path}: '{key}' is {describe(arr)}; it must be one whole number")
        return int(arr.reshape(()))

    def real(self, key: str) -> float:
        """Member `key` as one real number."""
        arr = self[key]
        if arr.size != 1 or arr.ndim > 1 or arr.dtype.kind not in "iuf":
            raise SkillFileError(f"{self.path}: '{key}' is {describe(arr)}; it must be one real number")
        return float(arr.reshape(()))

    def text(self, key: str) -> str:
        """Member `key` as one text."""
        arr = self[key]
        if arr.size != 1 or arr.ndim > 1 or arr.dtype.kind not in "US":
            raise SkillFileError(f"{self.path}: '{key}' is {describe(arr)}; it must be one text")
        value = arr.reshape(()).item()
        return value.decode("latin1") if isinstance(value, bytes) else str(value)

    def texts(self, key: str) -> list[str]:
        """Member `key` as a list of texts (a 1-D array of strings)."""
        arr = self[key]
        if arr.ndim != 1 or arr.dtype.kind not in "US":
            raise SkillFileError(f"{self.path}: '{key}' is {describe(arr)}; it must be a 1-D array of texts")
        return [v.decode("latin1") if isinstance(v, bytes) else str(v) for v in arr.tolist()]

    def numbers(self, key: str, ndim: int) -> np.ndarray:
        """Member `key` as a float64 array of `ndim` dimensions."""
        arr = self[key]
        if arr.ndim != ndim or arr.dtype.kind not in "biuf":
            raise SkillFileError(f"{self.path}: '{key}' is {describe(arr)}; it must be a {ndim}-D array of real numbers")
        return arr.astype(float)


def _reason(e: BaseException) -> str:
    text = str(e).split("\n")[0][:200]
    return f"{type(e).__name__}: {text}" if text else type(e).__name__
