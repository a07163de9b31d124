"""Arrays of an .npz archive, memory-mapped where numpy.savez stored them uncompressed.

`numpy.load` reads a member whole, so `simulate --input spikes.npz --limit 16` read every sample
of the file first (0.5 s and 180 MB for 600 samples of 2x144x128 over 8 steps). A stored member is
a plain .npy file at a known offset inside the zip, so it can be mapped like one: only the samples
a run touches are read, and they stay in the page cache instead of the process. Compressed members
(numpy.savez_compressed) are read whole, as numpy.load would.
"""

from __future__ import annotations

import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

_LOCAL_HEADER = struct.Struct("<4s5H3L2H")      # zip local file header: 30 bytes, then name and extra field
_CRC_BLOCK = 1 << 22


def _mapped_member(path: Path, info: zipfile.ZipInfo) -> np.ndarray | None:
    """The member as a read-only memmap, or None where it cannot be mapped (compressed, object dtype).
    ValueError for a damaged member: its CRC-32 is checked as zipfile checks it, reading the file in
    blocks (not through the map, so the check adds no resident memory)."""
    if info.compress_type != zipfile.ZIP_STORED:
        return None
    with open(path, "rb") as raw:
        raw.seek(info.header_offset)
        fields = _LOCAL_HEADER.unpack(raw.read(_LOCAL_HEADER.size))
        if fields[0] != b"PK\x03\x04":
            raise ValueError(f"member {info.filename!r}: no local file header")
        start = info.header_offset + _LOCAL_HEADER.size + fields[-2] + fields[-1]
        raw.seek(start)
        crc, left = 0, info.file_size
        while left > 0:
            block = raw.read(min(left, _CRC_BLOCK))
            if not block:
                raise ValueError(f"member {info.filename!r}: truncated")
            crc, left = zlib.crc32(block, crc), left - len(block)
        if crc != info.CRC:
            raise ValueError(f"member {info.filename!r}: CRC-32 mismatch (the file is damaged)")
        raw.seek(start)
        try:
            version = np.lib.format.read_magic(raw)
            header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else
                      np.lib.format.read_array_header_2_0)(raw)
        except Exception as exc:                      # numpy's header parser raises several kinds
            raise ValueError(f"member {info.filename!r}: not a .npy array ({exc})") from None
        shape, fortran, dtype = header
        offset = raw.tell()
    if dtype.hasobject:
        return None
    if offset + int(np.prod(shape)) * dtype.itemsize > start + info.file_size:
        raise ValueError(f"member {info.filename!r}: shape {list(shape)} needs more bytes than it holds")
    if int(np.prod(shape)) == 0:
        return np.zeros(shape, dtype)
    return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")


def load_arrays(path: str | Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """{name: array} of the archive's members (those in `keys` when given), mapped where stored.

    Raises what numpy.load raises for a file that is not a readable archive (zipfile.BadZipFile,
    ValueError, OSError), so callers keep one error path."""
    path = Path(path)
    arrays = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            if keys is not None and name not in keys:
                continue
            mapped = _mapped_member(path, info)
            if mapped is None:
                with archive.open(info) as member:
                    mapped = np.lib.format.read_array(member, allow_pickle=False)
            arrays[name] = mapped
    return arrays
