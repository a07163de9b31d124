"""Atomic output directories: a directory appears complete or not at all.

Everything is written into a temporary sibling (`.NAME.XXXX.tmp` in the same parent, so the
final rename stays on one file system) and renamed into place only after the body finished.
An existing directory is refused unless `force`; with `force` it is replaced only once the
new one is complete, and restored if the swap fails.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from toolchain.errors import ToolchainError


def check_target(out: Path, force: bool) -> None:
    """Refuse an existing `out` without force, or a non-directory in its place."""
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise ToolchainError(f"{out} exists and is not a directory; remove it or choose another --out")
        if not force:
            raise ToolchainError(f"{out} already exists; pass --force to replace it")


@contextmanager
def atomic_directory(out: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield an empty temporary directory that becomes `out` when the block succeeds."""
    out = Path(out)
    check_target(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; the result is an ordinary directory
        yield tmp
        check_target(out, force)  # something may have appeared meanwhile
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _swap_into_place(tmp: Path, out: Path) -> None:
    if not out.exists():
        os.rename(tmp, out)
        return
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".old"))
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
