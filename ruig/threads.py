"""Threads of the C kernels' calls (the metrics' and the affine restorer's): a pool of worker
threads (started afresh in a forked child), the part count each call may use, and torch held
to one thread meanwhile.

Written by hand because the kernel's functions are plain C called through ctypes, which
releases the GIL: torch's own intra-op threads cannot run them.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager

import torch


def spans(n: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` contiguous ranges covering 0..n."""
    cuts = [n * p // parts for p in range(parts + 1)]
    return list(zip(cuts[:-1], cuts[1:]))


_POOL: tuple[ThreadPoolExecutor, int] | None = None
_POOL_LOCK = threading.Lock()
_LOCAL = threading.local()


def _forget_pool_after_fork() -> None:
    """A forked child has none of the parent's threads: it starts a pool of its own."""
    global _POOL, _POOL_LOCK
    _POOL, _POOL_LOCK = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool_after_fork)


def parallel_parts() -> int:
    """How many threads the kernel's calls may use: torch's intra-op thread count (1 in
    DataLoader workers, which set it so), as it was when :func:`torch_single_threaded` was entered;
    1 inside a task already run by :func:`in_parallel`."""
    if getattr(_LOCAL, "in_task", False):
        return 1
    return getattr(_LOCAL, "parts", None) or max(1, torch.get_num_threads())


@contextmanager
def torch_single_threaded():
    """Torch on one thread inside: the metrics' own torch work is small, and after every
    parallel torch op OpenMP's idle workers spin for milliseconds on the cores that the
    kernel's threads need (measured: up to a fifth of the time of the three metrics)."""
    before, parts = getattr(_LOCAL, "parts", None), parallel_parts()
    threads = torch.get_num_threads()
    _LOCAL.parts = parts
    if threads > 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if threads > 1:
            torch.set_num_threads(threads)
        _LOCAL.parts = before


def _run_group(tasks: list) -> list:
    _LOCAL.in_task = True
    try:
        return [t() for t in tasks]
    finally:
        _LOCAL.in_task = False


def in_parallel(tasks: list) -> list:
    """Results of the callables ``tasks`` in order, run in up to :func:`parallel_parts`
    groups at once (this thread takes the first). The kernel's functions are reentrant and
    ctypes releases the GIL while they run; a task does not start threads of its own."""
    global _POOL
    n = min(len(tasks), parallel_parts())
    if n <= 1:
        return [t() for t in tasks]
    with _POOL_LOCK:
        if _POOL is None or _POOL[1] < n - 1:
            _POOL = (ThreadPoolExecutor(n - 1, thread_name_prefix="ruig-kernel"), n - 1)
        pool = _POOL[0]
    groups = [tasks[g::n] for g in range(n)]
    futures = [pool.submit(_run_group, group) for group in groups[1:]]
    done = [_run_group(groups[0])] + [f.result() for f in futures]
    out = [None] * len(tasks)
    for g, results in enumerate(done):
        out[g::n] = results
    return out


def per_image(fn, q8: torch.Tensor) -> list:
    """``fn(image, parts)`` for each image of ``q8``: the threads spread over the images of a
    batch, or within each image (``parts`` of them) when the batch is smaller."""
    t = parallel_parts()
    if len(q8) >= t:
        return in_parallel([lambda img=img: fn(img, 1) for img in q8])
    return [fn(img, t) for img in q8]
