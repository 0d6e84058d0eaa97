"""The affine restorer's full-resolution step for 8-bit images on the CPU (``affine_kernel.c``).

:func:`apply_u8` applies a grid of 3x4 transforms (:meth:`AffineRestorer.coefficients`) to an
8-bit (H, W, 3) image and returns 8-bit levels, in one pass over the pixels, with the rows
shared among threads (:mod:`ruig.threads`). The reference is
:meth:`AffineRestorer.apply_coefficients` followed by 8-bit rounding; the two agree within one
level (the encode table's cells; ``tests/test_restorer.py``). Where the library was not built,
the same function runs that torch reference (:func:`ruig.nn.transforms.apply_transforms`), after
one warning.
"""

from __future__ import annotations

import ctypes
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from ruig import native
from ruig.errors import InvalidParameterError
from ruig.nn.transforms import apply_transforms, u8_to_tensor
from ruig.render.functional import ENCODE_TABLE_SIZE, _decode_table, _encode_table
from ruig.threads import in_parallel, parallel_parts, spans

NAME = "affine_kernel"


class Kernel:
    """The loaded library with its tables (the sRGB decode of the 256 levels, and the
    render's encode-and-quantise table as 8-bit levels)."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib
        self.path = Path(lib._name)
        self.decode = _decode_table(torch.device("cpu"), torch.float32).contiguous()
        self.encode = _encode_table(torch.device("cpu"), torch.float64).mul(255).round().to(torch.uint8).contiguous()


@lru_cache(maxsize=None)
def kernel() -> Kernel | None:
    """The installed kernel; None, after one warning, where it was not built or is stale."""
    return native.load_kernel("ruig.nn", NAME, Kernel, "the affine restorer's 8-bit fast path",
                              "restoring uses the torch reference")


def load_kernel(path) -> Kernel:
    """The kernel in the library at ``path`` (another build, e.g. from :func:`ruig.native.compile_library`)."""
    return Kernel(native.open_library(path, native.kernel_source("ruig.nn", NAME)))


def kernel_layout(coeffs: torch.Tensor) -> torch.Tensor:
    """(3, 4, gh, gw) transforms -> the kernel's (gh, gw, 4, 4) float32: per cell the four
    columns (weights of R, G, B, offset), the three output channels in lanes 0-2."""
    if coeffs.dim() != 4 or tuple(coeffs.shape[:2]) != (3, 4):
        raise InvalidParameterError(f"coefficients must be (3, 4, gh, gw), got {tuple(coeffs.shape)}")
    out = torch.zeros(*coeffs.shape[2:], 4, 4, dtype=torch.float32)
    out[..., :3] = coeffs.detach().to("cpu", torch.float32).permute(2, 3, 1, 0)
    return out.contiguous()


def _torch_reference(image: np.ndarray, coeffs: torch.Tensor) -> np.ndarray:
    out = apply_transforms(u8_to_tensor(image), coeffs[None].float().cpu())
    return (out[0].permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)


def apply_u8(image: np.ndarray, coeffs: torch.Tensor, out: np.ndarray | None = None,
             library: Kernel | None = None) -> np.ndarray:
    """``image`` (H, W, 3) uint8 restored by the transforms ``coeffs`` (3, 4, gh, gw): (H, W, 3)
    uint8, into ``out`` where given. ``library``: another build (tests and benchmarks)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise InvalidParameterError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    lib = library or kernel()
    if lib is None:
        res = _torch_reference(image, coeffs)
        if out is None:
            return res
        out[...] = res
        return out
    image = np.ascontiguousarray(image)
    h, w = image.shape[:2]
    if out is None:
        out = np.empty_like(image)
    elif out.shape != image.shape or out.dtype != np.uint8 or not out.flags.c_contiguous:
        raise InvalidParameterError(f"out must be a C-contiguous uint8 array of shape {image.shape}")
    grid = kernel_layout(coeffs)
    gh, gw = grid.shape[:2]

    def rows(r0: int, r1: int) -> int:
        return lib.lib.ruig_affine_apply_u8(image.ctypes.data, out.ctypes.data, h, w, grid.data_ptr(), gh, gw,
                                            lib.decode.data_ptr(), lib.encode.data_ptr(), ENCODE_TABLE_SIZE, r0, r1)

    parts = min(parallel_parts(), max(1, h // 16))
    codes = in_parallel([lambda a=a, b=b: rows(a, b) for a, b in spans(h, parts)])
    if any(codes):
        raise MemoryError(f"the affine kernel could not allocate its row buffers for a {w}x{h} image")
    return out
