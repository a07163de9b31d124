"""Threads over the samples of a batch, for compiled kernels that release the GIL (both targets).

`over_samples(n, run)` cuts samples 0..n-1 into one contiguous range per thread and calls
run(first, last) on each, in a pool kept for the process. Threads: SNN_DEPLOY_THREADS, else the
cores this process may use.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

THREADS_VARIABLE = "SNN_DEPLOY_THREADS"
_pool: ThreadPoolExecutor | None = None


def _forget_pool() -> None:
    """In a forked child: the parent's pool threads do not exist there, so work handed to them would
    never run (a forked simulate worker waited forever); the child starts its own pool when it needs one."""
    global _pool
    _pool = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def count() -> int:
    """Threads a batch is cut into."""
    value = os.environ.get(THREADS_VARIABLE, "")
    if value.strip():
        return max(1, int(value))
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def over_samples(n: int, run: Callable[[int, int], None]) -> None:
    """run(first, last) on contiguous ranges covering 0..n-1, one per thread, and wait for all."""
    global _pool
    parts = min(count(), n)
    if parts <= 1:
        run(0, n)
        return
    if _pool is None or _pool._max_workers < parts:
        _pool = ThreadPoolExecutor(max_workers=parts, thread_name_prefix="snn-deploy-sim")
    bounds = [n * i // parts for i in range(parts + 1)]
    for future in [_pool.submit(run, a, b) for a, b in zip(bounds[:-1], bounds[1:])]:
        future.result()
