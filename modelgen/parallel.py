"""Work spread over forked processes: each child runs the same code on a copy of the parent (its
memoised runs, compiled plants and demands included), so the results are those of the serial loop."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

_FORKED_JOB: Callable[[Any], Any] | None = None  # what a forked child of forked_map calls


def _forked_call(item: Any) -> Any:
    assert _FORKED_JOB is not None, "forked_map sets the job before it forks"
    return _FORKED_JOB(item)


def forked_map(fn: Callable[[Any], Any], items: list, workers: int | None = None) -> list:
    """``[fn(x) for x in items]``, the items spread over ``workers`` forked processes (default one
    per core); serial where fork is missing or there is one worker or one item."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    global _FORKED_JOB
    n = min(workers or os.cpu_count() or 1, len(items))
    if n <= 1 or "fork" not in mp.get_all_start_methods():
        return [fn(x) for x in items]
    _FORKED_JOB = fn
    try:
        with ProcessPoolExecutor(n, mp_context=mp.get_context("fork")) as pool:
            return list(pool.map(_forked_call, items))
    finally:
        _FORKED_JOB = None
