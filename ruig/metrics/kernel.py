"""The C kernel of the metrics' per-pixel passes (``metric_kernel.c``): its build and its
typed entry points.

It serves the default conventions (UIQM ``paper``, UCIQE ``matlab``, CCF ``matlab`` with
Octave's Canny) on CPU tensors: each entry point reduces one 8-bit image to what the torch
code in :mod:`ruig.metrics` needs to finish the metric, so both paths share every formula
after the pixels. On a 1280x720 photograph the three metrics together measured 7-8x faster
than the torch code (``scripts/bench_metrics.py`` prints both). Work is split over torch's
intra-op thread count (:mod:`ruig.threads`). Compiled when RUIG is installed and
loaded by :mod:`ruig.native`; where it was not built, the metrics' ``backend="auto"`` uses the
torch code, with one warning.
"""

from __future__ import annotations

import ctypes
import threading
from functools import lru_cache
from pathlib import Path

import torch

from ruig import build_flags
from ruig.threads import in_parallel, parallel_parts, spans
from ruig import native

#: The conventions' Canny and FADE sums are ordered (docs/metrics.md §A): no fused multiply-adds
#: (setup.py builds the kernel with this flag too).
EXTRA_FLAGS = build_flags.KERNELS["ruig.metrics._metric_kernel"][1]  # as setup.py builds it
#: Working memory kept per thread between images (FADE needs 7 float64 planes: 52 MB at 1280x720).
SCRATCH_KEPT_BYTES = 256 << 20


def kernel_source() -> str:
    return native.kernel_source("ruig.metrics", "metric_kernel")


def _ptr(t: torch.Tensor | None):
    return None if t is None else t.data_ptr()


def _ok(status: int, what: str) -> None:
    if status != 0:
        raise MemoryError(f"{what}: out of memory")


class MetricKernel:
    """The loaded library; every method takes one image's 8-bit planes (3, H, W) uint8, contiguous."""

    def __init__(self, lib: ctypes.CDLL):
        """``lib``: the library opened by :func:`ruig.native.open_library` (entry points typed
        from the C prototypes)."""
        self.path = Path(lib._name)
        self.level = native.level_of(self.path)  # the x86-64 level it was built for
        self._lib = lib
        self._local = threading.local()

    @staticmethod
    def _planes(q: torch.Tensor):
        h, w = q.shape[-2:]
        return h, w, q[0].data_ptr(), q[1].data_ptr(), q[2].data_ptr()

    def levels(self, x: torch.Tensor) -> torch.Tensor | None:
        """(B, 3, H, W) float32 in [0, 1] -> uint8 levels ``clip(round_half_even(255 x))``;
        None when a value is not finite (the torch code then decides)."""
        x = x.contiguous()
        out = torch.empty(x.shape, dtype=torch.uint8)
        n = x.numel()
        bad = in_parallel([lambda a=a, e=e: self._lib.ruig_levels_f32(e - a, x.data_ptr() + 4 * a, out.data_ptr() + a)
                           for a, e in spans(n, parallel_parts())])
        return None if any(bad) else out

    def uiqm_paper(self, q: torch.Tensor, block: int, parts: int = 1) -> tuple[torch.Tensor, ...]:
        """Histograms of R-G (511) and R+G-2B (1021), block maxima/minima (3, kr, kc) of
        |Sobel C| C and (kr, kc) of the luma; in ``parts`` row ranges at once."""
        h, w, r, g, b = self._planes(q)
        kr, kc = h // block, w // block
        hists = torch.zeros(parts, 511 + 1021, dtype=torch.int64)
        emax, emin = torch.empty(3, kr, kc, dtype=torch.float64), torch.empty(3, kr, kc, dtype=torch.float64)
        ymax, ymin = torch.empty(kr, kc, dtype=torch.float64), torch.empty(kr, kc, dtype=torch.float64)
        outs = [t.data_ptr() for t in (emax, emin, ymax, ymin)]

        def part(p, rows, brows):
            hp = hists[p]
            _ok(self._lib.ruig_uiqm_paper(h, w, r, g, b, block, *rows, *brows, hp.data_ptr(), hp.data_ptr() + 8 * 511,
                                          *outs), f"UIQM of a {h}x{w} image")

        in_parallel([lambda p=p, rows=rows, brows=brows: part(p, rows, brows)
                     for p, (rows, brows) in enumerate(zip(spans(h, parts), spans(kr, parts)))])
        hist = hists.sum(0)
        return hist[:511], hist[511:], emax, emin, ymax, ymin

    def uciqe_matlab(self, q: torch.Tensor, lin: torch.Tensor, matrix: torch.Tensor, white: torch.Tensor,
                     eps: float, parts: int = 1) -> tuple[torch.Tensor, torch.Tensor, float]:
        """Histogram of L8 (256), joint histogram of (a8, b8) (256, 256), sum of the saturation;
        in ``parts`` pixel ranges at once."""
        h, w, r, g, b = self._planes(q)
        hists = torch.zeros(parts, 256 + 65536, dtype=torch.int64)
        totals = (ctypes.c_double * parts)()

        def part(p, a, e):
            hp = hists[p]
            self._lib.ruig_uciqe_matlab(e - a, r + a, g + a, b + a, *map(_ptr, (lin, matrix, white)), eps, hp.data_ptr(),
                                        hp.data_ptr() + 8 * 256, ctypes.addressof(totals) + 8 * p)

        in_parallel([lambda p=p, a=a, e=e: part(p, a, e) for p, (a, e) in enumerate(spans(h * w, parts))])
        hist = hists.sum(0)
        return hist[:256], hist[256:].reshape(256, 256), sum(totals)

    def ccf_ci(self, q: torch.Tensor, log_table: torch.Tensor) -> torch.Tensor:
        """(mean alpha, mean beta, var of column variances of alpha, the same of beta)."""
        h, w, r, g, b = self._planes(q)
        out = torch.empty(4, dtype=torch.float64)
        _ok(self._lib.ruig_ccf_ci(h, w, r, g, b, log_table.data_ptr(), out.data_ptr()), f"CI of a {h}x{w} image")
        return out

    def octave_gray(self, q: torch.Tensor, gray_tables: torch.Tensor, parts: int = 1) -> torch.Tensor:
        """Octave's rgb2gray levels (H, W) uint8, in ``parts`` pixel ranges at once."""
        h, w, r, g, b = self._planes(q)
        out = torch.empty(h, w, dtype=torch.uint8)
        in_parallel([lambda a=a, e=e: self._lib.ruig_octave_gray(e - a, r + a, g + a, b + a, gray_tables.data_ptr(),
                                                                 out.data_ptr() + a) for a, e in spans(h * w, parts)])
        return out

    def coni_octave(self, gray: torch.Tensor, gauss: torch.Tensor, enough: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Per 64x64 block of the grey levels (kr * kc,): the Canny edge count (exact below
        ``enough``, some number >= enough otherwise) and the standard deviation."""
        h, w = gray.shape
        n = (h // 64) * (w // 64)
        edges, rms = torch.empty(n, dtype=torch.int64), torch.empty(n, dtype=torch.float64)
        self._lib.ruig_coni_octave(h, w, gray.data_ptr(), gauss.data_ptr(), enough, edges.data_ptr(), rms.data_ptr())
        return edges, rms

    def fade_features(self, q: torch.Tensor, gray: torch.Tensor, tables: dict, tie: float) -> torch.Tensor:
        """FADE's (P, 12) patch features of the top-left 8-multiple crop."""
        h, w, r, g, b = self._planes(q)
        hc, wc = 8 * (h // 8), 8 * (w // 8)
        feats = torch.empty((hc // 8) * (wc // 8), 12, dtype=torch.float64)
        scratch = self._scratch(self._lib.ruig_fade_scratch(hc, wc))
        self._lib.ruig_fade_features(hc, wc, w, r, g, b, gray.data_ptr(), *(tables[k].data_ptr() for k in
                                     ("u7", "w49", "ce", "tau", "plogp")), tie, scratch.data_ptr(), feats.data_ptr())
        return feats

    def _scratch(self, n: int) -> torch.Tensor:
        """n float64 of working memory for this thread, kept for the next image of up to
        SCRATCH_KEPT_BYTES bytes (a fresh buffer of this size costs its page faults again: about
        as much as the work at 1280x720)."""
        kept = getattr(self._local, "scratch", None)
        if kept is not None and kept.numel() >= n:
            return kept
        buf = torch.empty(n, dtype=torch.float64)
        self._local.scratch = buf if 8 * n <= SCRATCH_KEPT_BYTES else None
        return buf


def load_kernel(path: Path) -> MetricKernel:
    """The kernel in the library at ``path`` (another build, e.g. from
    :func:`ruig.native.compile_library` with :data:`EXTRA_FLAGS`)."""
    return MetricKernel(native.open_library(path, kernel_source()))


@lru_cache(maxsize=None)
def kernel() -> MetricKernel | None:
    """The installed kernel; None, after one warning, where it was not built or is stale."""
    return native.load_kernel("ruig.metrics", "metric_kernel", MetricKernel, "the metric kernel",
                              "UIQM, UCIQE and CCF use the slower torch code")
