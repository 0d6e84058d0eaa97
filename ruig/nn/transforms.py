"""The affine restorer's transforms as tensor operations: the working resolution, 8-bit
images to tensors, the torch reference that applies (B, 3, 4, h, w) transforms at full
resolution and their blur over the grid. Imported by :mod:`ruig.nn.affine` (the network) and
:mod:`ruig.nn.affine_kernel` (its 8-bit C fast path), which imports nothing of the network.
Written by hand: no library applies a grid of colour transforms (HDRNet's slicing has a
bilateral grid; this one is bilinear over the image)."""

from __future__ import annotations

import math

import kornia
import torch
import torch.nn.functional as F

from ruig.render.functional import linear_to_srgb, srgb_to_linear


def work_shape(h: int, w: int, work_size: int, multiple: int = 16) -> tuple[int, int]:
    """The working resolution for an (h, w) image: short side ``work_size``, the aspect kept
    (at most 4:1), both sides multiples of ``multiple``."""
    short = min(h, w)
    scale = work_size / short
    hh, ww = (max(multiple, round(h * scale / multiple) * multiple), max(multiple, round(w * scale / multiple) * multiple))
    cap = max(multiple, 4 * work_size // multiple * multiple)
    return min(hh, cap), min(ww, cap)


def u8_to_tensor(image) -> torch.Tensor:
    """(H, W, 3) uint8 numpy -> (1, 3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(image).permute(2, 0, 1)[None].float().div_(255)


def apply_transforms(x: torch.Tensor, coeffs: torch.Tensor, band_pixels: int = 1 << 22) -> torch.Tensor:
    """Apply (B, 3, 4, h, w) transforms, upsampled bilinearly to x's size, to x's linear RGB
    and encode the result to sRGB; in bands of rows of about ``band_pixels`` (memory stays
    bounded: 12 upsampled coefficient planes per band), each sampled exactly as one
    ``F.interpolate`` of the whole image would (``align_corners=False``)."""
    b, _, H, W = x.shape
    planes = coeffs.flatten(1, 2)  # (B, 12, h, w)
    rows = max(1, band_pixels // W)
    xs = (torch.arange(W, device=x.device, dtype=planes.dtype) + 0.5) / W * 2 - 1
    out = torch.empty_like(x)
    for top in range(0, H, rows):
        ys = (torch.arange(top, min(H, top + rows), device=x.device, dtype=planes.dtype) + 0.5) / H * 2 - 1
        where = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), -1).expand(b, -1, -1, -1)
        m = F.grid_sample(planes, where, mode="bilinear", padding_mode="border", align_corners=False)
        m = m.view(b, 3, 4, *m.shape[-2:])
        lin = srgb_to_linear(x[..., top : top + rows, :].clamp(0, 1))
        out[..., top : top + rows, :] = linear_to_srgb(((m[:, :, :3] * lin[:, None]).sum(2) + m[:, :, 3]).clamp(0, 1))
    return out


def blur_transforms(coeffs: torch.Tensor, std_cells: float) -> torch.Tensor:
    """(B, 3, 4, h, w) transforms blurred over the grid by a Gaussian of ``std_cells`` (kornia,
    a kernel of +-3 std, replicated borders)."""
    k = 2 * math.ceil(3 * std_cells) + 1
    return kornia.filters.gaussian_blur2d(coeffs.flatten(1, 2), (k, k), (std_cells, std_cells),
                                          border_type="replicate").view_as(coeffs)
