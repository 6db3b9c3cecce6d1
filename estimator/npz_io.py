"""Reading ``.npz`` drives without copying them: stored members memory-mapped where they lie.

An ``.npz`` is a zip archive of ``.npy`` files [1]. ``numpy.load(path,
mmap_mode="r")`` memory-maps a plain ``.npy`` but not the members of an
``.npz``: each ``npz[key]`` reads the whole member into a new array. A
member written by ``numpy.savez`` is *stored* (zip method 0, no compression),
so its bytes lie contiguous in the file: after the zip local file header
(30 bytes, the name and the extra field [2]) comes the ``.npy`` header [1],
then the array's data. :func:`read_npz_arrays` maps that data with
``numpy.memmap``: opening costs the headers only, and a consumer that walks
the arrays in chunks (``roadahead process``) reads each page once, from the
page cache, without a second copy of the drive in memory.

Members written by ``numpy.savez_compressed`` (deflated) cannot be mapped;
they are read whole, as ``numpy.load`` does.

References
----------
.. [1] NumPy Enhancement Proposal 1, "A simple file format for NumPy arrays"
   (``numpy.lib.format``).
.. [2] PKWARE, APPNOTE.TXT - .ZIP File Format Specification, section 4.3.7
   (local file header).

Examples
--------
>>> import os, tempfile
>>> path = os.path.join(tempfile.mkdtemp(), "d.npz")
>>> np.savez(path, deflection_m=np.arange(10_000.0), sample_rate_hz=np.float64(500.0))
>>> arrays = read_npz_arrays(path)
>>> type(arrays["deflection_m"]).__name__, float(arrays["deflection_m"][3]), float(arrays["sample_rate_hz"])
('memmap', 3.0, 500.0)
"""

from __future__ import annotations

import os
import struct
import zipfile
from typing import Any

import numpy as np
from numpy.lib import format as npy_format

__all__ = ["NpzError", "npz_keys", "read_npz_arrays"]

#: The zip local file header's fixed part: signature, versions, flags, method, time, date, crc, sizes,
#: name length, extra length (APPNOTE 4.3.7). [bytes]
_LOCAL_HEADER = struct.Struct("<IHHHHHIIIHH")
_LOCAL_HEADER_SIGNATURE = 0x04034B50
#: Members smaller than this are read rather than mapped (a scalar's map would cost more than it saves). [bytes]
MAP_MIN_BYTES = 1 << 16


class NpzError(ValueError):
    """A file that is not a readable ``.npz`` archive of arrays."""


def _read_header(fh) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = npy_format.read_magic(fh)
    if version == (1, 0):
        return npy_format.read_array_header_1_0(fh)
    if version == (2, 0):
        return npy_format.read_array_header_2_0(fh)
    # version 3.0 is 2.0 with a UTF-8 header (field names); the reader of 2.0 parses it too
    return npy_format.read_array_header_2_0(fh)


def _mapped(path: str, raw, zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray | None:
    """The member as a read-only memmap, or None when it cannot be mapped (compressed, object, small)."""
    if info.compress_type != zipfile.ZIP_STORED or info.file_size < MAP_MIN_BYTES:
        return None
    with zf.open(info) as member:  # the member's own stream: the .npy header
        shape, fortran, dtype = _read_header(member)
        npy_header_bytes = member.tell()
    if dtype.hasobject:
        return None
    raw.seek(info.header_offset)
    fields = _LOCAL_HEADER.unpack(raw.read(_LOCAL_HEADER.size))
    if fields[0] != _LOCAL_HEADER_SIGNATURE:
        raise NpzError(f"{path}: member {info.filename} has no local file header at its offset")
    name_len, extra_len = fields[9], fields[10]
    offset = info.header_offset + _LOCAL_HEADER.size + name_len + extra_len + npy_header_bytes
    count = int(np.prod(shape, dtype=np.int64))
    if count == 0 or offset + count * dtype.itemsize > os.path.getsize(path):
        return None
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")


def read_npz_arrays(path: str | os.PathLike, keys: Any = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` by name; stored members memory-mapped (read-only), others read.

    Parameters
    ----------
    path : str or path-like
        The ``.npz`` file.
    keys : iterable of str, optional
        Only these names (the others are not touched). Default: all.

    Returns
    -------
    dict of str to numpy.ndarray
        ``numpy.memmap`` for stored members of at least ``MAP_MIN_BYTES``, plain arrays otherwise.

    Raises
    ------
    NpzError
        Not a zip archive, a member that is not an ``.npy`` array, or an array of Python objects
        (never unpickled).
    """
    path = os.fspath(path)
    wanted = None if keys is None else set(keys)
    out: dict[str, np.ndarray] = {}
    try:
        with open(path, "rb") as raw, zipfile.ZipFile(raw) as zf:
            for info in zf.infolist():
                name = info.filename.removesuffix(".npy")
                if wanted is not None and name not in wanted:
                    continue
                arr = _mapped(path, raw, zf, info)
                if arr is None:
                    with zf.open(info) as member:
                        arr = npy_format.read_array(member, allow_pickle=False)
                out[name] = arr
    except zipfile.BadZipFile as exc:
        raise NpzError(f"{path} is not an .npz (zip) archive: {exc}") from None
    except ValueError as exc:  # a bad .npy header, or object arrays (allow_pickle=False)
        if isinstance(exc, NpzError):
            raise
        raise NpzError(f"{path}: {exc}") from None
    return out


def npz_keys(path: str | os.PathLike) -> list[str]:
    """The array names an ``.npz`` holds (its members' names without ``.npy``), read from the zip directory."""
    try:
        with zipfile.ZipFile(os.fspath(path)) as zf:
            return [n.removesuffix(".npy") for n in zf.namelist()]
    except zipfile.BadZipFile as exc:
        raise NpzError(f"{os.fspath(path)} is not an .npz (zip) archive: {exc}") from None
