"""Row strips (or Bayer phases) of an image processed on all cores.

NumPy and OpenCV release the GIL in their array loops, so threads over disjoint strips use
every core, and the result is the same bit for bit as processing the strips in turn."""

from __future__ import annotations

import contextlib
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterable, Iterator

__all__ = ["run_strips", "library_threads"]


@contextlib.contextmanager
def library_threads(torch_threads: int | None = None, opencv_threads: int | None = None) -> Iterator[None]:
    """Run the block with torch's and / or OpenCV's own thread counts set (None: left alone), then
    restore them.  Both counts are process-wide: code that runs its own worker threads sets them
    to 1, and code whose bits depend on the count fixes it; two such blocks running in threads of
    one process can undo each other's setting, so concurrent runs that must match bit for bit
    belong in separate processes."""
    restore = []
    try:
        if torch_threads is not None:
            import torch

            restore.append((torch.set_num_threads, torch.get_num_threads()))
            torch.set_num_threads(int(torch_threads))
        if opencv_threads is not None:
            import cv2

            restore.append((cv2.setNumThreads, cv2.getNumThreads()))
            cv2.setNumThreads(int(opencv_threads))
        yield
    finally:
        for set_count, previous in reversed(restore):
            set_count(previous)


def run_strips(func: Callable[[int], None], starts: Iterable[int], workers: int | None = None) -> None:
    """``func(start)`` for every start, on ``workers`` threads (default: all cores).

    The strips write disjoint rows and NumPy releases the GIL in its array loops, so the
    results are the same as one after the other, bit for bit."""
    starts = list(starts)
    n = max(1, min(int(workers or os.cpu_count() or 1), len(starts)))
    if n == 1:
        for start in starts:
            func(start)
        return
    with ThreadPoolExecutor(n) as pool:
        for _ in pool.map(func, starts):
            pass
