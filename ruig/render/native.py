"""The fused CPU kernel of the grey-reflector render (``grey_kernel.c``), built on first use.

On a CPU the render's cost is its table lookups (T, k B/r and their slopes at each pixel's
range, the sRGB decode and encode tables); torch, eager or compiled, does them as separate
gathers per channel and pass. The portable build reads one 64-byte table row per pixel and
works on the three channels at once; where the compiler targets AVX-512 (or AVX2), 16 (or 8)
pixels share one window of table nodes in registers. On full 640x480 frames the portable
build measured about 2x faster than ``torch.compile`` and 4x faster than the eager torch
code; the AVX-512 and AVX2 builds render a frame in 1.0-1.4 ms on one core, against
1.9-2.3 ms for the portable loops (``scripts/bench_render.py``). It computes the same model as
:func:`ruig.render.functional._grey_pixels`, in float32, and is used for float32 renders on the
CPU when no gradient is wanted.

The library is compiled once per machine by :mod:`ruig.native` (the C compiler found as
``$CC``, ``cc``, ``gcc`` or ``clang``, ``-O3 -march=native`` where accepted, plain ``-O3``
otherwise) into ``$RUIG_CACHE_DIR`` (default ``$XDG_CACHE_HOME/ruig`` or ``~/.cache/ruig``),
keyed by the source, the compiler, the flags and the CPU, and written atomically, so that
DataLoader workers that build at once do not collide. Without a compiler, or with
``RUIG_NATIVE=0``, rendering uses the torch code: the same images except for rare values one
8-bit level apart.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from importlib import resources
from pathlib import Path

import torch

from ruig.native import ENV_SWITCH, build_library, cache_dir, find_compiler, flag_sets, load_library, load_or_warn

__all__ = ["ENV_SWITCH", "KERNEL_VERSION", "SCALARS", "Kernel", "build_kernel", "cache_dir", "find_compiler", "flag_sets",
           "kernel", "kernel_source", "load_kernel"]

#: ``ruig_grey_version()`` of the source this module speaks to.
KERNEL_VERSION = 6


def kernel_source() -> str:
    return resources.files("ruig.render").joinpath("grey_kernel.c").read_text()


def build_kernel(cc: str, flags: tuple[str, ...], out_dir: Path, source: str | None = None) -> Path | None:
    """Compile the kernel with ``cc flags`` into ``out_dir`` (reused when already there);
    returns the library's path, or None when the compiler refused."""
    return build_library(cc, flags, out_dir, "grey_kernel", kernel_source() if source is None else source)


#: Per-sample values of ``ruig_grey_render`` (its ``S_*`` order) and how many numbers each is:
#: range nodes per metre of the tables; k_veil; b_inf per channel (linear); the output scale
#: (ENCODE_TABLE_SIZE with the encode table, else 1); the auto-exposure target (mean linear
#: luminance, None: no auto-exposure); white-balance gains; the noise's shot factor and read
#: variance, both in output units.
SCALARS = (("nodes_per_m", 1), ("k_veil", 1), ("b_inf", 3), ("scale", 1), ("exposure_target", 1),
           ("wb_gains", 3), ("noise_shot", 1), ("noise_read_var", 1))


class Kernel:
    """The loaded library with typed entry points."""

    def __init__(self, path: Path):
        lib = ctypes.CDLL(str(path))
        if lib.ruig_grey_version() != KERNEL_VERSION:
            raise OSError(f"{path}: kernel version {lib.ruig_grey_version()}, expected {KERNEL_VERSION}")
        i64, f32, ptr = ctypes.c_int64, ctypes.c_float, ctypes.c_void_p
        lib.ruig_grey_render.argtypes = [i64, ptr, i64, i64, ptr, ptr, ptr, ptr, ptr, i64, ptr, ptr, ptr, f32, ptr]
        lib.ruig_grey_render.restype = ctypes.c_int
        lib.ruig_grey_rows.argtypes = [i64, ptr, ptr, f32, ptr]
        lib.ruig_grey_rows.restype = None
        lib.ruig_grey_table_floats.argtypes = [i64]
        lib.ruig_grey_table_floats.restype = i64
        self.path = path
        #: table layout of this build: "node-major" rows or "planes" (the AVX-512 loops)
        self.layout = ("node-major", "planes")[lib.ruig_grey_layout()]
        #: loops of this build: "portable", "avx2" or "avx512"
        self.loops = ("portable", "avx2", "avx512")[lib.ruig_grey_loops()]
        self._table_floats = lib.ruig_grey_table_floats
        self._render = lib.ruig_grey_render
        self._rows = lib.ruig_grey_rows
        self._scalars = ctypes.c_double * sum(count for _, count in SCALARS)

    def rows(self, t: torch.Tensor, kb: torch.Tensor, k_veil: list[float] | None = None) -> torch.Tensor:
        """The tables (B, F) of the range tables ``t`` and ``kb`` (B, 3, n) float32, ``kb``
        times ``k_veil`` (per sample, default 1), in this build's layout, as the render builds
        them: values and slopes to the next node (0 at the last). "node-major": F = 16 n, row
        j = [T 0 kB/r 0 dT 0 d(kB/r) 0] at node j; "planes": F = 12 (n + 32), the planes T0 T1
        T2 K0 K1 K2 dT0 dT1 dT2 dK0 dK1 dK2 of n + 32 floats, zero-padded."""
        t, kb = t.contiguous(), kb.contiguous()
        b, _, n = t.shape
        rows = torch.empty(b, self._table_floats(n), dtype=torch.float32)
        for i in range(b):
            self._rows(n, t[i].data_ptr(), kb[i].data_ptr(), 1.0 if k_veil is None else k_veil[i], rows[i].data_ptr())
        return rows

    def render(self, clean: torch.Tensor, decode: torch.Tensor | None, range_m: torch.Tensor, t: torch.Tensor,
               kb: torch.Tensor, scalars: list[dict], noise: list[torch.Tensor] | None,
               encode: torch.Tensor | None) -> torch.Tensor | None:
        """Underwater images (B, 3, P) float32, or None where a range is NaN, Inf or negative.

        ``clean``: uint8 levels (B, 3, H, W) whose H and W collapse to one stride (``decode``
        their 256-entry table), or linear float32 (B, 3, P) contiguous; ``range_m`` (B, P)
        float32 contiguous; ``t``, ``kb`` (B, 3, n) float32 contiguous range tables of T and
        B / r (before k_veil); ``scalars`` per sample, a dict of the :data:`SCALARS`;
        ``noise`` (3 P,) float32 standard normals per sample; ``encode`` the encode table.
        Linear output (times ``scale``) without ``encode``.
        """
        b, p = range_m.shape
        out = torch.empty(b, 3, p, dtype=torch.float32)
        u8 = clean.dtype == torch.uint8
        enc = None if encode is None else encode.data_ptr()
        enc_last = float(encode.numel() - 1) if encode is not None else 0.0
        n = t.shape[-1]
        for i in range(b):
            ci = clean[i]
            values = []
            for name, count in SCALARS:
                v = scalars[i][name]
                if name == "exposure_target" and v is None:
                    v = -1.0  # the kernel's "no auto-exposure"
                values.extend(v if count > 1 else (v,))
            rc = self._render(p, ci.data_ptr() if u8 else None, ci.stride(0) if u8 else 0, ci.stride(2) if u8 else 0,
                              decode.data_ptr() if u8 else None, None if u8 else ci.data_ptr(), range_m[i].data_ptr(),
                              t[i].data_ptr(), kb[i].data_ptr(), n, self._scalars(*values),
                              None if noise is None else noise[i].data_ptr(), enc, enc_last, out[i].data_ptr())
            if rc == 1:
                return None
            if rc:
                raise MemoryError(f"the render kernel could not allocate its {n}-node table")
        return out


def load_kernel(out_dir: Path | None = None, cc: str | None = None,
                flags: list[tuple[str, ...]] | None = None) -> Kernel | None:
    """Build (or find) and load the kernel; None where no compiler or flag set works."""
    return load_library("grey_kernel", kernel_source(), Kernel, find_compiler() if cc is None else cc, out_dir, flags)


@lru_cache(maxsize=None)
def kernel() -> Kernel | None:
    """The process's kernel, built on first use; None when switched off or unavailable."""
    return load_or_warn(load_kernel, "the fused render kernel", "rendering uses the slower torch code")
