"""The fused CPU kernel of the grey-reflector render (``grey_kernel.c``), built on first use.

On a CPU the render's cost is its table lookups (T, k B/r and their slopes at each pixel's
range, the sRGB decode and encode tables); torch, eager or compiled, does them as separate
gathers per channel and pass. The portable build reads one 64-byte table row per pixel and
works on the three channels at once; where the compiler targets AVX-512, 16 pixels share one
window of table nodes in registers. On full 640x480 frames the portable build measured about
2x faster than ``torch.compile`` and 4x faster than the eager torch code, the AVX-512 build
2.4x faster again in its pixel loop (``scripts/bench_render.py``). It computes the same model as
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

__all__ = ["ENV_SWITCH", "KERNEL_VERSION", "Kernel", "build_kernel", "cache_dir", "find_compiler", "flag_sets",
           "kernel", "kernel_source", "load_kernel"]

#: ``ruig_grey_version()`` of the source this module speaks to.
KERNEL_VERSION = 4


def kernel_source() -> str:
    return resources.files("ruig.render").joinpath("grey_kernel.c").read_text()


def build_kernel(cc: str, flags: tuple[str, ...], out_dir: Path, source: str | None = None) -> Path | None:
    """Compile the kernel with ``cc flags`` into ``out_dir`` (reused when already there);
    returns the library's path, or None when the compiler refused."""
    return build_library(cc, flags, out_dir, "grey_kernel", kernel_source() if source is None else source)


class Kernel:
    """The loaded library with typed entry points."""

    def __init__(self, path: Path):
        lib = ctypes.CDLL(str(path))
        if lib.ruig_grey_version() != KERNEL_VERSION:
            raise OSError(f"{path}: kernel version {lib.ruig_grey_version()}, expected {KERNEL_VERSION}")
        i64, f32, ptr = ctypes.c_int64, ctypes.c_float, ctypes.c_void_p
        lib.ruig_grey_physics.argtypes = [i64, ptr, i64, i64, ptr, ptr, ptr, ptr, i64, f32, ptr, ptr, ptr]
        lib.ruig_grey_physics.restype = None
        lib.ruig_grey_camera.argtypes = [i64, ptr, f32, f32, f32, ptr, ptr, f32]
        lib.ruig_grey_camera.restype = None
        lib.ruig_grey_rows.argtypes = [i64, ptr, ptr, ptr]
        lib.ruig_grey_rows.restype = None
        lib.ruig_grey_table_floats.argtypes = [i64]
        lib.ruig_grey_table_floats.restype = i64
        self.path = path
        #: table layout of this build: "node-major" rows or "planes" (the AVX-512 loops)
        self.layout = ("node-major", "planes")[lib.ruig_grey_layout()]
        self._table_floats = lib.ruig_grey_table_floats
        self._physics = lib.ruig_grey_physics
        self._camera = lib.ruig_grey_camera
        self._rows = lib.ruig_grey_rows

    def rows(self, t: torch.Tensor, kb: torch.Tensor) -> torch.Tensor:
        """The tables (B, F) of the range tables ``t`` and ``kb`` (B, 3, n) float32 in this
        build's layout: values and slopes to the next node (0 at the last). "node-major": F =
        16 n, row j = [T 0 kB/r 0 dT 0 d(kB/r) 0] at node j; "planes": F = 12 (n + 32), the
        planes T0 T1 T2 K0 K1 K2 dT0 dT1 dT2 dK0 dK1 dK2 of n + 32 floats, zero-padded."""
        t, kb = t.contiguous(), kb.contiguous()
        b, _, n = t.shape
        rows = torch.empty(b, self._table_floats(n), dtype=torch.float32)
        for i in range(b):
            self._rows(n, t[i].data_ptr(), kb[i].data_ptr(), rows[i].data_ptr())
        return rows

    def physics(self, clean: torch.Tensor, decode: torch.Tensor | None, range_m: torch.Tensor, rows: torch.Tensor,
                n_nodes: int, nodes_per_m: list[float], veil: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Linear underwater images (B, 3, P) float32 and their channel sums (B, 3) float64.

        ``clean``: uint8 levels (B, 3, H, W) whose H and W collapse to one stride (``decode``
        their 256-entry table), or linear float32 (B, 3, P) contiguous; ``range_m`` (B, P)
        float32 contiguous; ``rows`` (B, F) from :meth:`rows` for ``n_nodes`` range nodes;
        ``nodes_per_m`` per sample; ``veil`` (B, 3) float32.
        """
        b, p = range_m.shape
        out = torch.empty(b, 3, p, dtype=torch.float32)
        sums = torch.zeros(b, 3, dtype=torch.float64)
        u8 = clean.dtype == torch.uint8
        for i in range(b):
            ci = clean[i]
            self._physics(p, ci.data_ptr() if u8 else None, ci.stride(0) if u8 else 0, ci.stride(2) if u8 else 0,
                          decode.data_ptr() if u8 else None, None if u8 else ci.data_ptr(), range_m[i].data_ptr(),
                          rows[i].data_ptr(), n_nodes, nodes_per_m[i], veil[i].data_ptr(), out[i].data_ptr(),
                          sums[i].data_ptr())
        return out, sums

    def camera(self, x: torch.Tensor, gain: list[list[float]], gain_shot: list[list[float]] | None,
               read_var: list[float] | None, noise: list[torch.Tensor] | None, encode: torch.Tensor | None) -> None:
        """In place on ``x`` (B, 3, P) float32: per-channel gains (B x 3), the noise (``gain_shot``
        B x 3, ``read_var`` per sample in output units, ``noise`` (3 P,) float32 per sample),
        then the encode table when given."""
        b, _, p = x.shape
        enc_last = float(encode.numel() - 1) if encode is not None else 0.0
        enc = None if encode is None else encode.data_ptr()
        for i in range(b):
            for c in range(3):
                nz = None if noise is None else noise[i][c * p:(c + 1) * p].data_ptr()
                self._camera(p, x[i, c].data_ptr(), gain[i][c], 0.0 if gain_shot is None else gain_shot[i][c],
                             0.0 if read_var is None else read_var[i], nz, enc, enc_last)


def load_kernel(out_dir: Path | None = None, cc: str | None = None,
                flags: list[tuple[str, ...]] | None = None) -> Kernel | None:
    """Build (or find) and load the kernel; None where no compiler or flag set works."""
    return load_library("grey_kernel", kernel_source(), Kernel, find_compiler() if cc is None else cc, out_dir, flags)


@lru_cache(maxsize=None)
def kernel() -> Kernel | None:
    """The process's kernel, built on first use; None when switched off or unavailable."""
    return load_or_warn(load_kernel, "the fused render kernel", "rendering uses the slower torch code")
