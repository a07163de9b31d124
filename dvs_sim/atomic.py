"""Write-to-temporary-then-rename, so an interrupted run never leaves a file that looks complete."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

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


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path; on success it replaces `path`, on failure it is removed."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
