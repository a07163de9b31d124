"""Write-to-temporary-then-rename, so an interrupted run never leaves a file that looks complete.

The one implementation every package uses (data sets, checkpoints, NIR graphs, target files,
counter records, figures): the temporary file is a sibling of the target (same file system, so the
rename is atomic), ends in the target's suffix (so writers that pick a format by suffix still do),
gets the usual file mode, and is removed if the writer fails.
"""

from __future__ import annotations

import contextlib
import gzip
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from dvs_sim.errors import DataError


def check_writable_target(path: str | Path, force: bool = True) -> Path:
    """Fail early, with the path named, when `path` cannot be created."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise DataError(f"cannot write {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise DataError(f"cannot write {path}: directory {parent} is not writable")
    if path.is_dir():
        raise DataError(f"cannot write {path}: it is a directory")
    if path.exists() and not force:
        raise DataError(f"{path} exists; pass --force to overwrite")
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path; on success it replaces `path`, on failure it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())        # mkstemp makes 0600; the result is an ordinary file
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call write(temporary path), then rename it onto `path`."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def _plain(value: object) -> object:
    """A numpy scalar or array, byte string or path as a plain JSON value (json.dumps' hook: it is
    called only for what json cannot write itself); TypeError for anything else."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode("utf8", "replace")
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def json_ready(value: object) -> object:
    """`value` with numpy scalars and arrays, byte strings, tuples and paths made plain JSON values."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    try:
        return _plain(value)
    except TypeError:
        return value


def write_json(path: str | Path, data: object, indent: int | None = 2, sort_keys: bool = False) -> Path:
    """`data` as JSON (numpy values made plain); gzip-ed when the name ends in .gz; indent None: compact."""
    path = Path(path)
    separators = (",", ":") if indent is None else None
    options = dict(indent=indent, sort_keys=sort_keys, separators=separators)
    try:
        # the hook converts only what json cannot write: walking every element of a large nested
        # list in Python first (json_ready) took most of a TrueNorth export's time
        text = json.dumps(data, default=_plain, **options) + "\n"
    except TypeError:            # keys json refuses (numpy integers): convert everything first
        text = json.dumps(json_ready(data), **options) + "\n"
    if path.suffix == ".gz":
        payload = gzip.compress(text.encode(), compresslevel=6, mtime=0)
        return atomic_write(path, lambda tmp: tmp.write_bytes(payload))
    return write_text(path, text)


def read_json(path: str | Path) -> object:
    """A JSON file as written by `write_json` (gzip-ed by its .gz suffix)."""
    path = Path(path)
    raw = path.read_bytes()
    return json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
