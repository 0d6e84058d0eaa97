"""Process-level memory setting for RUIG's own processes (workers and command-line programs)."""

from __future__ import annotations

import ctypes


def retain_freed_memory() -> bool:
    """Ask glibc's malloc to keep freed memory for reuse instead of handing it back to the
    system after every large tensor (mallopt: no mmap below 32 MiB, trim only past 1 GiB).

    Rendering and the metrics allocate and free the same few large buffers over and over;
    with the defaults every one of them is a fresh mmap whose pages fault in again, which
    measured up to 2x slower rendering and 1.2-1.5x slower metrics. The process's memory
    stays near its peak. DataLoader workers and the command-line programs call this.
    Returns False where malloc is not glibc's (nothing changes).
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_top_pad, m_mmap_threshold = -1, -2, -3
        ok = libc.mallopt(m_mmap_threshold, 32 << 20) and libc.mallopt(m_trim_threshold, 1 << 30)
        return bool(ok and libc.mallopt(m_top_pad, 64 << 20))
    except (OSError, AttributeError):
        return False
